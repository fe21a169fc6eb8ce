"""Honest verdicts from imperfect recordings: friction on one pass, lag, a misidentified spring, a frame-carried load.

The recordings come from the roll model's tilt mode (model.synthetic) with the imperfections added here, and the
operator enters the truth (the vehicle's own spring curves and taped spacings) unless a test says otherwise.
"""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest

from model.analysis import AnalysisOptions, Threshold, analyse
from model.recording import OperatorEntries
from model.rollover import first_lift_many
from model.synthetic import SensorErrors, simulate_recording, with_friction_on_lowering
from model.vehicle import Vehicle, load_vehicle_toml

VEHICLES = Path(__file__).resolve().parents[1] / "config" / "vehicles"
OPTS = AnalysisOptions(mc_samples=200)


WHEELBASE_M = 4.3


def truth_entries(v: Vehicle, **kw: object) -> OperatorEntries:
    """What a careful operator enters for `v`: its spring curves, taped spacings (centre to centre), the kingpin's
    offset ahead of the rear group that puts the vehicle's WFR on the front axle, and the wheelbase."""
    curves = {
        g: {"deflection_m": [float(x) for x in sp.deflection], "force_n": [float(x) for x in sp.force]}
        for g, sp in (("tractor_rear", v.spring2), ("trailer", v.spring3))
    }
    e = OperatorEntries(
        tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
        suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
        spring_spacing_m={"tractor_rear": 2 * v.S2, "trailer": 2 * v.S3},
        front_axle_capacity_kg=5500,
        axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
        spring_curves=curves,
        fifth_wheel_ahead_m=v.WFR / v.W5 * WHEELBASE_M,
        tractor_wheelbase_m=WHEELBASE_M,
    )
    return dataclasses.replace(e, **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def test2() -> Vehicle:
    return load_vehicle_toml(VEHICLES / "test2.toml")


def true_threshold(v: Vehicle) -> float:
    return float(first_lift_many([v]).ay_g[0])


def test_the_tilt_plots_travel_with_the_result_across_processes(test2: Vehicle) -> None:
    rec = simulate_recording(test2, truth_entries(test2), seed=11)
    r = pickle.loads(pickle.dumps(analyse(rec, options=AnalysisOptions(mc_samples=60))))
    fits = r.to_dict()["tilt_fits"]
    assert [f["group"] for f in fits] == ["tractor_rear", "trailer"]
    for f in fits:
        assert {p["direction"] for p in f["passes"]} == {"up", "down"}
        for p in f["passes"]:
            assert 20 <= len(p["x"]) == len(p["y"]) <= 300
            assert max(p["x"]) > 0.09  # tan(6 deg) = 0.105: the whole pass is plotted


def test_friction_on_the_lowering_pass_is_noted_and_the_interval_still_covers(test2: Vehicle) -> None:
    truth = true_threshold(test2)
    rec = with_friction_on_lowering(simulate_recording(test2, truth_entries(test2), seed=12), band_rel=0.08)
    r = analyse(rec, options=OPTS)
    assert r.assessed
    for g in r.cg:
        assert g.slope is not None and g.slope.source == "up"
        assert g.slope.down is not None and g.slope.up is not None and g.slope.down < g.slope.up
        assert g.slope.passes_disagree
    assert any("tilting and lowering passes" in n for n in r.notes)
    assert r.zs3_model_m == pytest.approx(test2.ZS3, rel=0.02)
    assert r.threshold_g == pytest.approx(truth, rel=0.03)
    assert r.interval_g[0] <= truth <= r.interval_g[1]


def test_a_clean_recording_raises_no_pass_or_group_alarm(test2: Vehicle) -> None:
    r = analyse(simulate_recording(test2, truth_entries(test2), seed=13), options=OPTS)
    assert not any("passes" in n for n in r.notes)
    assert r.consistency is not None and r.consistency.consistent and r.consistency.scale == 1.0
    assert all(g.slope is not None and not g.slope.passes_disagree for g in r.cg)


def test_the_passes_measure_the_inclinometer_lag_and_it_does_not_bias_the_height(test2: Vehicle) -> None:
    # a first-order lag of 1.2 s at 0.25 deg/s: 0.3 deg behind on each ramp
    rec = simulate_recording(test2, truth_entries(test2), errors=SensorErrors(tilt_lag_s=1.2), seed=14)
    r = analyse(rec, options=OPTS)
    for g in r.cg:
        assert g.slope is not None and g.slope.lag_deg == pytest.approx(0.3, abs=0.08)
    assert r.zs3_model_m == pytest.approx(test2.ZS3, rel=0.02)
    truth = true_threshold(test2)
    assert r.threshold_g == pytest.approx(truth, rel=0.03)
    assert r.interval_g[0] <= truth <= r.interval_g[1]


def test_the_fifth_wheel_position_splits_the_fifth_wheel_load_by_statics() -> None:
    """Test #1 carries part of the fifth-wheel load forward to the front axle (WFR); with the kingpin offset and
    wheelbase entered, the trailer sprung mass comes out of the statics of the tractor frame."""
    v = load_vehicle_toml(VEHICLES / "test1.toml")
    assert v.WFR > 0.1 * v.W5
    L = WHEELBASE_M
    e = v.WFR / v.W5 * L
    from model.estimate import estimate_vehicle

    rec = simulate_recording(v, truth_entries(v, fifth_wheel_ahead_m=None, tractor_wheelbase_m=None), seed=15)
    default = estimate_vehicle(rec.groups, rec.entries, {"trailer": 2.0, "tractor_rear": 1.5})
    entered = estimate_vehicle(rec.groups, truth_entries(v), {"trailer": 2.0, "tractor_rear": 1.5})
    # the remaining error is the tractor rear's typical sprung and unsprung masses (docs/measurement.md)
    ev = entered.vehicle
    tractor_constants = (v.WS2 + v.WU2) - (ev.WS2 + ev.WU2)
    expected = v.WS3 + tractor_constants / (1 - e / L) + (v.WU3 - ev.WU3)
    ws3 = ev.WS3
    assert ws3 == pytest.approx(expected, rel=1e-3)
    assert abs(entered.vehicle.WS3 - v.WS3) < abs(default.vehicle.WS3 - v.WS3)
    # entered to 5 cm, the share is known far better than the typical default, and WS3's precision says so
    assert entered.parameters["WS3"].precision_rel < default.parameters["WS3"].precision_rel
    assert entered.parameters["fifth_wheel_rear_share"].source == "operator"


def test_out_of_range_fifth_wheel_entries_are_refused_with_the_key() -> None:
    from model.recording import RecordingError, entries_from_mapping

    with pytest.raises(RecordingError, match="fifth_wheel_ahead_m"):
        entries_from_mapping({"fifth_wheel_ahead_m": 4.0})
    with pytest.raises(RecordingError, match="tractor_wheelbase_m"):
        entries_from_mapping({"tractor_wheelbase_m": "long"})


@pytest.mark.parametrize(("name", "factor"), [("test1", 0.7), ("test1", 1.3), ("test2", 0.7), ("test2", 1.3)])
def test_a_misidentified_tractor_spring_is_flagged_or_harmless(name: str, factor: float) -> None:
    """The tractor's rear spring is 30% off the one entered. Where that moves the groups' slopes beyond what the
    entries' stated precision explains, the result says the groups disagree, names a suspect entry and widens the
    interval so it still covers the truth; where it does not, the threshold moves by less than 3%."""
    v = load_vehicle_toml(VEHICLES / f"{name}.toml")
    real = v.with_values(spring2=v.spring2.scaled(factor))
    r = analyse(simulate_recording(real, truth_entries(v), seed=16), options=OPTS)
    truth = true_threshold(real)
    assert r.consistency is not None
    if r.consistency.consistent:
        assert r.threshold_g == pytest.approx(truth, rel=0.03)
        return
    assert r.consistency.suspect is not None and r.consistency.scale > 1.0
    assert any("tilted groups disagree" in n and "check the" in n for n in r.notes)
    assert r.interval_g[0] <= truth <= r.interval_g[1]


def test_the_softer_tractor_spring_of_test1_is_caught() -> None:
    v = load_vehicle_toml(VEHICLES / "test1.toml")
    real = v.with_values(spring2=v.spring2.scaled(0.7))
    r = analyse(simulate_recording(real, truth_entries(v), seed=16), options=OPTS)
    assert r.consistency is not None and not r.consistency.consistent
    d = r.to_dict()["consistency"]
    assert d["suspect"] and d["suspect_change_rel"] is not None and d["single_thresholds_g"]


UNCHECKED = "not checked by the tilt"


def test_an_unchecked_tractor_spring_is_said_and_carried_into_the_interval(test2: Vehicle) -> None:
    """Test #2's 6 deg tilt does not take up its fifth-wheel lash, so a 30% error of the tractor rear spring moves
    the true threshold 0.287..0.301 g and the slopes by ~1.4%: the result says so, the interval holds the thresholds
    of the spring at x0.7 and x1.3 (ZS3 from the same slopes), and the verdict REFERs when the limit is inside."""
    real = test2.with_values(spring2=test2.spring2.scaled(0.7))
    rec = simulate_recording(real, truth_entries(test2), seed=16)
    r = analyse(rec, options=OPTS)
    (note,) = [n for n in r.notes if UNCHECKED in n]
    assert "fifth-wheel lash" in note and "tractor rear suspension" in note and "30% misidentification" in note
    truth = true_threshold(real)
    assert r.interval_g[0] <= truth <= r.interval_g[1]
    assert r.interval_g[0] < truth - 0.003  # the softer spring's threshold, not just the edge of the interval
    # a limit between the nominal lower bound and the widened one: the tilt cannot decide, so REFER
    (entry,) = r.to_dict()["unchecked_entries"]  # the same, for the ticket, the console and the office to query
    assert entry["parameter"] == "spring2" and entry["description"] == "tractor rear spring table"
    lo, hi = entry["threshold_range_g"]
    assert lo < r.threshold_g < hi and not entry["decides_verdict"]
    limits = {"general": Threshold("general", round(r.interval_g[0] + 0.004, 3), "test")}
    refer = analyse(rec, thresholds=limits, options=OPTS)
    assert refer.verdict.value == "REFER" and refer.unchecked_entries[0].decides_verdict


def test_no_unchecked_note_where_the_tilt_checks_the_tractor_spring_or_there_is_no_lash(test2: Vehicle) -> None:
    test1 = load_vehicle_toml(VEHICLES / "test1.toml")  # no lash in truth; the station assumes 1.5 deg, and the
    r1 = analyse(simulate_recording(test1, truth_entries(test1), seed=18), options=OPTS)  # slopes resolve the spring
    assert not any(UNCHECKED in n for n in r1.notes)
    no_lash = test2.with_values(LASH5=0.0)
    known = {"LASH5": {"value": 0.0, "source": "fifth wheel inspected: no free play"}}
    r2 = analyse(simulate_recording(no_lash, truth_entries(test2, known_values=known), seed=18), options=OPTS)
    assert r2.estimate is not None and r2.estimate.vehicle.LASH5 == 0.0
    assert not any(UNCHECKED in n for n in r2.notes)
    assert r1.to_dict()["unchecked_entries"] == [] and r2.unchecked_entries == ()


LIMIT_G = 0.35  # the general class's limit (the verdict a trial is judged by)
STUDY_TRIALS = 30  # per case
STUDY_OPTS = AnalysisOptions(mc_samples=60, tornado=False)


def random_vehicle(base: Vehicle, rng: np.random.Generator) -> Vehicle:
    """A vehicle around `base`: its CG height, spacings, roll centres and trailer spring off by a few percent (the
    station's catalogue roll centres are then off by that much plus what they already are)."""
    n = rng.standard_normal
    return base.with_values(
        ZS3=base.ZS3 * (1 + 0.06 * n()),
        S2=base.S2 * (1 + 0.03 * n()),
        S3=base.S3 * (1 + 0.03 * n()),
        HR2=base.HR2 * (1 + 0.025 * n()),
        HR3=base.HR3 * (1 + 0.025 * n()),
        spring3=base.spring3.scaled(1 + 0.07 * n()),
    )


def misidentified_spring_trials(name: str, factor: float, n: int, seed: int) -> list[dict[str, object]]:
    """`n` inspections of random vehicles around `name` whose tractor rear spring is `factor` x the one the
    operator enters (everything else entered true), with load noise, a tilt offset (0.1 deg, 1 sigma) and a lag
    (0-1.2 s), each analysed by the station. Per trial: flagged (the groups disagree and a suspect entry is named,
    or the result says the tractor rear suspension is not checked by the tilt; and the interval covers the truth),
    harmless (no flag, the threshold within 3% of the truth and no verdict the
    truth contradicts: PASS only at a true threshold >= the limit, FAIL only below it; REFER is never wrong)."""
    base = load_vehicle_toml(VEHICLES / f"{name}.toml")
    rng = np.random.default_rng(seed)
    results, reals = [], []
    for _ in range(n):
        v = random_vehicle(base, rng)
        real = v.with_values(spring2=v.spring2.scaled(factor))
        err = SensorErrors(tilt_offset_deg=float(rng.normal(0.0, 0.1)), tilt_lag_s=float(rng.uniform(0.0, 1.2)))
        rec = simulate_recording(real, truth_entries(v), errors=err, seed=int(rng.integers(1 << 30)))
        results.append(analyse(rec, options=STUDY_OPTS))
        reals.append(real)
    out = []
    for r, truth in zip(results, first_lift_many(reals).ay_g, strict=True):  # one batch solve for the truths
        assert r.assessed and r.consistency is not None, r.reason
        covers = r.interval_g[0] <= truth <= r.interval_g[1]
        wrong = (r.verdict == "PASS" and truth < LIMIT_G) or (r.verdict == "FAIL" and truth >= LIMIT_G)
        alarm = not r.consistency.consistent and r.consistency.suspect is not None
        unchecked = any(UNCHECKED in note for note in r.notes)
        flagged = (alarm or unchecked) and covers
        harmless = not alarm and not unchecked and abs(r.threshold_g / truth - 1) <= 0.03 and not wrong
        out.append({"flagged": flagged, "harmless": harmless, "covers": covers, "wrong": wrong, "alarm": alarm,
                    "unchecked": unchecked, "error": float(r.threshold_g / truth - 1)})  # fmt: skip
    return out


@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    ("name", "factor"),
    [
        ("test1", 0.7),
        ("test1", 1.3),
        ("test2", 1.3),
        ("test2", 0.7),
    ],
)
def test_a_misidentified_tractor_spring_is_caught_in_95_percent_of_trials(name: str, factor: float) -> None:
    """The trial-rate study of issue 10: flagged or harmless (misidentified_spring_trials) in >= 95% of trials."""
    n = STUDY_TRIALS
    trials = misidentified_spring_trials(name, factor, n, seed=int(100 * factor) + len(name) + int(name[-1]))
    caught = sum(bool(t["flagged"] or t["harmless"]) for t in trials)
    assert not any(t["wrong"] and not t["flagged"] for t in trials)  # no unflagged wrong verdict
    assert caught >= 0.95 * n, (caught, n, [round(100 * float(t["error"]), 1) for t in trials])  # type: ignore[arg-type]


def test_a_supervisor_replaces_an_assumption_with_a_known_value_and_its_source(test2: Vehicle) -> None:
    from model.estimate import estimate_vehicle
    from model.recording import RecordingError, entries_from_mapping

    rec = simulate_recording(test2, truth_entries(test2), seed=17)
    known = {"HR2": {"value": test2.HR2, "source": "manufacturer data sheet 4711"}}
    est = estimate_vehicle(rec.groups, dataclasses.replace(rec.entries, known_values=known), {"trailer": 2.3})
    p = est.parameters["HR2"]
    assert est.vehicle.HR2 == test2.HR2 and p.source == "supervisor" and "data sheet 4711" in p.rule
    assert p.precision_rel == pytest.approx(0.02)
    with pytest.raises(RecordingError, match="not an assumption"):
        entries_from_mapping({"known_values": {"WAXL2": {"value": 1.0, "source": "x"}}})
    with pytest.raises(RecordingError, match="source"):
        entries_from_mapping({"known_values": {"HR2": {"value": 0.8}}})
