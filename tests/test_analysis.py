"""From a recording to a verdict: model-consistent CG, uncertainty with coverage, verdict, what would pass."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from model.analysis import (
    AnalysisError,
    AnalysisOptions,
    _group_cg,
    _uncertain_parameters,
    analyse,
    invert_zs3,
    limit_for,
    measured_slope,
    threshold_intervals,
    verdict_for,
)
from model.estimate import (
    FIFTH_WHEEL_AHEAD_PREC_M,
    FIFTH_WHEEL_AHEAD_TYPICAL_M,
    WHEELBASE_PREC_M,
    WHEELBASE_TYPICAL_M,
    estimate_vehicle,
)
from model.recording import OperatorEntries, Recording, loads_recording
from model.rollover import first_lift_many
from model.synthetic import SensorErrors, simulate_recording, with_friction_on_lowering
from model.units import DEG
from model.vehicle import Vehicle, load_vehicle_toml

VEHICLES = Path(__file__).resolve().parents[1] / "config" / "vehicles"
ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
    front_axle_capacity_kg=5500,
    axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
)
THETAS = np.linspace(0.5, 6.0, 8) * DEG
TILTED = ("tractor_rear", "trailer")


@pytest.fixture(scope="module", params=["test1", "test2"])
def truth(request: pytest.FixtureRequest) -> Vehicle:
    return load_vehicle_toml(VEHICLES / f"{request.param}.toml")


def measured_slopes(rec: Recording) -> dict[str, tuple[float, float]]:
    out = {}
    for g in ("tractor_rear", "trailer"):
        group = rec.group(g)
        assert group is not None
        c = _group_cg(rec, group, AnalysisOptions())
        out[g] = (c.best.z_over_t, c.best.stderr_z_over_t)
    return out


def test_inversion_recovers_zs3_from_noisy_tilt_mode_data(truth: Vehicle) -> None:
    rec = simulate_recording(truth, ENTRIES, errors=SensorErrors(load_noise_fs=0.0005), seed=3)
    start = truth.with_values(ZS3=truth.ZS3 * 1.15)
    inv = invert_zs3(start, measured_slopes(rec), THETAS)
    assert inv.zs3 == pytest.approx(truth.ZS3, rel=0.01)
    assert 0 < inv.se < 0.01 * truth.ZS3


def test_offset_and_lag_do_not_bias_the_model_consistent_height(truth: Vehicle) -> None:
    # 0.2 deg offset and a first-order lag of 1.2 s (0.3 deg behind at 0.25 deg/s)
    rec = simulate_recording(truth, ENTRIES, errors=SensorErrors(tilt_offset_deg=0.2, tilt_lag_s=1.2), seed=4)
    inv = invert_zs3(truth.with_values(ZS3=truth.ZS3 * 0.9), measured_slopes(rec), THETAS)
    assert inv.zs3 == pytest.approx(truth.ZS3, rel=0.01)


def test_rigid_height_counts_the_compliance_twice_the_model_consistent_does_not(truth: Vehicle) -> None:
    """The apparent height of the rigid methods is well above ZS3; given to the model it biases the threshold
    low. The whole analysis (catalogue suspensions, estimated parameters) recovers both within a few percent."""
    rec = simulate_recording(truth, ENTRIES, seed=5)
    r = analyse(rec, options=AnalysisOptions(mc_samples=200))
    assert r.assessed and r.estimate is not None and r.zs3_model_m is not None
    true_a = first_lift_many([truth]).ay_g[0]
    assert r.estimate.vehicle.ZS3 > 1.05 * truth.ZS3  # rigid-body estimate (apparent height)
    # Test #1's WS3 rule (fifth wheel load all on the tractor rear group, section 3.3) is 9% low: the inversion
    # compensates through WS3 x ZS3, so ZS3 is a few percent high and the threshold stays close
    assert r.zs3_model_m == pytest.approx(truth.ZS3, rel=0.05)
    assert r.threshold_g == pytest.approx(true_a, rel=0.04)
    assert r.interval_g[0] <= true_a <= r.interval_g[1]
    assert r.threshold_rigid_cg_g is not None and r.threshold_rigid_cg_g < 0.95 * true_a
    lo, hi = r.interval_g
    assert lo < r.threshold_g < hi
    assert r.consistency is not None
    if r.consistency.consistent:
        assert r.worst_case_g[0] < lo and hi < r.worst_case_g[1]  # the report's worst-case sum is wider
    else:  # the catalogue springs are not Test #1's: the groups disagree and the interval spans both readings
        assert lo <= min(r.consistency.single_thresholds_g) and max(r.consistency.single_thresholds_g) <= hi
    effects = [t.effect_g for t in r.tornado if math.isfinite(t.effect_g)]
    assert effects == sorted(effects, reverse=True) and len(effects) >= len(r.tornado) - 2  # largest first


def _imperfect_truth(
    station_vehicle: Vehicle, params: list[tuple[str, float]], ws3_base_rel: float, rng: np.random.Generator
) -> Vehicle:
    """A true vehicle around what the station estimates: every uncertain input drawn from its stated precision
    (so its springs within their catalogue precision), ZS3 within 5%, and the fifth-wheel load split between the
    tractor axles by the statics of a kingpin and wheelbase drawn from their typical entries (so a frame-carried
    load WFR of its own; WS3 keeps the rest of its precision)."""
    sig = np.array([p for _, p in params]) / 1.96
    kw: dict[str, object] = {}
    for (k, _), e in zip(params, rng.standard_normal(len(params)) * sig, strict=True):
        x = getattr(station_vehicle, k)
        kw[k] = x.scaled(1 + e) if hasattr(x, "scaled") else x * (1 + e)
    e_ahead = FIFTH_WHEEL_AHEAD_TYPICAL_M + FIFTH_WHEEL_AHEAD_PREC_M / 1.96 * rng.standard_normal()
    wheelbase = WHEELBASE_TYPICAL_M + WHEELBASE_PREC_M / 1.96 * rng.standard_normal()
    w5 = (kw["WAXL2"] - kw["WU2"] - kw["WS2"]) / (1 - e_ahead / wheelbase)  # type: ignore[operator]
    kw["WS3"] = (w5 + kw["WAXL3"] - kw["WU3"]) * (1 + ws3_base_rel / 1.96 * rng.standard_normal())  # type: ignore[operator]
    kw["ZS3"] = station_vehicle.ZS3 * (1 + 0.05 * rng.standard_normal())
    return station_vehicle.with_values(**kw)


COVERAGE_TRIALS = 400


def coverage_study(n: int) -> tuple[int, int, int]:
    """(trials whose interval contains the true threshold, trials whose groups disagreed, trials with friction on
    the lowering pass) of `n` trials of the coverage study (the test below)."""
    base = load_vehicle_toml(VEHICLES / "test2.toml")
    rec = simulate_recording(base, ENTRIES, seed=1)
    est = estimate_vehicle(rec.groups, ENTRIES, {"trailer": 2.5, "tractor_rear": 1.9})
    station_vehicle = est.vehicle.with_values(ZS3=base.ZS3)
    params = _uncertain_parameters(est)
    ws3 = est.parameters["WS3"]
    share_rel = station_vehicle.W5 * est.parameters["fifth_wheel_rear_share"].precision_rel / station_vehicle.WS3
    ws3_base_rel = math.sqrt(max(ws3.precision_rel**2 - share_rel**2, 0.0))
    opts = AnalysisOptions(mc_samples=120)
    rng = np.random.default_rng(2026)
    truths: list[Vehicle] = []
    measured: list[dict[str, tuple[float, float]]] = []
    friction = 0
    while len(truths) < n:
        try:
            truth = _imperfect_truth(station_vehicle, params, ws3_base_rel, rng)
        except ValueError:
            continue
        err = SensorErrors(tilt_offset_deg=float(rng.normal(0.0, 0.15)), tilt_lag_s=float(rng.uniform(0.0, 1.2)))
        rec = simulate_recording(truth, ENTRIES, errors=err, seed=len(truths))
        if rng.random() < 0.5:
            rec = with_friction_on_lowering(rec, float(rng.uniform(0.0, 0.08)))
            friction += 1
        slopes = {g: measured_slope(_group_cg(rec, rec.group(g), opts)) for g in TILTED}  # type: ignore[arg-type]
        measured.append({g: (m.value, m.se) for g, m in slopes.items()})
        truths.append(truth)
    true_a = first_lift_many(truths).ay_g
    intervals = []
    for k in range(0, len(measured), 10):  # ten trials' draws to a batch solve
        intervals += threshold_intervals(station_vehicle, params, measured[k : k + 10], THETAS, opts, rng)
    covered = sum(r.interval_g[0] <= a <= r.interval_g[1] for r, a in zip(intervals, true_a, strict=True))
    flagged = sum(r.consistency is not None and not r.consistency.consistent for r in intervals)
    return covered, flagged, friction


@pytest.mark.timeout(900)
def test_interval_covers_the_truth_in_about_95_percent_of_trials() -> None:
    """400 true vehicles drawn around what the station estimates (_imperfect_truth), each inspected with a deck's
    imperfections at realistic rates: load noise (0.05% FS a cell), a tilt-sensor offset (0.15 deg, 1 sigma), a
    first-order lag of 0-1.2 s (up to 0.3 deg at 0.25 deg/s), and in half of the trials friction on the lowering
    pass (a band of 0-8% of the load transfer: down slope up to ~5% low). The station's own code measures each
    tilt's slopes (model.cg, measured_slope) and computes the interval as `analyse` does (threshold_intervals: the
    groups' consistency test and its widening included); the interval contains the true threshold in 92-98%."""
    covered, flagged, friction = coverage_study(COVERAGE_TRIALS)
    assert 0.92 * COVERAGE_TRIALS <= covered <= 0.98 * COVERAGE_TRIALS, (covered, flagged, friction)


def test_the_limits_the_station_applied_come_with_the_recording(truth: Vehicle) -> None:
    """A station's configured thresholds travel in the recording (station.thresholds), so the verdict and a later
    replay judge by the same limit; a malformed entry is an error, not a silent default."""
    from dataclasses import replace

    rec = simulate_recording(truth, ENTRIES, seed=7)
    station = dict(rec.station, thresholds={"general": {"threshold_g": 0.55, "source": "test rule 7"}})
    r = analyse(replace(rec, station=station), options=AnalysisOptions(mc_samples=40))
    assert r.limit is not None and r.limit.limit_g == 0.55 and r.limit.source == "test rule 7"
    assert r.verdict == "FAIL"  # both test vehicles are below 0.55 g
    bad = dict(rec.station, thresholds={"general": {"source": "no number"}})
    with pytest.raises(AnalysisError, match="threshold_g"):
        analyse(replace(rec, station=bad), options=AnalysisOptions(mc_samples=40))


def test_verdict_policy() -> None:
    assert verdict_for((0.36, 0.40), 0.35) == "PASS"
    assert verdict_for((0.30, 0.34), 0.35) == "FAIL"
    assert verdict_for((0.33, 0.37), 0.35) == "REFER"
    assert limit_for("dangerous_goods").limit_g == 0.40
    with pytest.raises(AnalysisError, match="unknown vehicle class"):
        limit_for("spaceship")


def test_what_would_pass_lowers_the_cg_below_the_measured_one() -> None:
    truth = load_vehicle_toml(VEHICLES / "test2.toml")
    r = analyse(simulate_recording(truth, ENTRIES, seed=6), options=AnalysisOptions(mc_samples=150))
    assert r.verdict == "FAIL"  # 0.31 g against 0.35 g
    assert r.would_pass_zs3_m is not None and r.zs3_model_m is not None
    assert r.would_pass_zs3_m < r.zs3_model_m
    assert r.would_pass_lower_load_by_m is not None and r.would_pass_lower_load_by_m > 0
    # at that height the threshold's lower bound reaches the limit
    v = r.vehicle.with_values(ZS3=r.would_pass_zs3_m)  # type: ignore[union-attr]
    a = first_lift_many([v]).ay_g[0]
    assert a - (r.threshold_g - r.interval_g[0]) == pytest.approx(0.35, abs=0.005)


def test_group_without_tilt_data_is_not_assessed_and_says_why() -> None:
    truth = load_vehicle_toml(VEHICLES / "test1.toml")
    rec = simulate_recording(truth, ENTRIES, seed=7)
    d = rec.to_json_dict()
    for g in d["groups"]:
        if g["name"] == "trailer":
            g["tilt"] = None
            g["skipped_reason"] = "load shifting, driver refused"
    import json

    r = analyse(loads_recording(json.dumps(d)))
    assert r.verdict == "NOT_ASSESSED"
    assert r.reason is not None and "load shifting" in r.reason


def test_a_straight_truck_is_not_covered() -> None:
    truth = load_vehicle_toml(VEHICLES / "test1.toml")
    rec = simulate_recording(truth, ENTRIES, seed=8)
    d = rec.to_json_dict()
    d["groups"] = [g for g in d["groups"] if g["name"] != "trailer"]
    import json

    r = analyse(loads_recording(json.dumps(d)))
    assert r.verdict == "NOT_ASSESSED" and "tractor-semitrailers" in (r.reason or "")


def test_result_json_has_the_keys_the_console_and_ticket_read() -> None:
    truth = load_vehicle_toml(VEHICLES / "test1.toml")
    d = analyse(simulate_recording(truth, ENTRIES, seed=9), options=AnalysisOptions(mc_samples=100)).to_dict()
    for key in (
        "verdict",
        "threshold_g",
        "interval_g",
        "limit_g",
        "limit_source",
        "cg",
        "tilt_fits",
        "tornado",
        "would_pass",
        "parameters",
        "worst_case_g",
    ):
        assert key in d
    assert d["cg"][0]["group"] == "tractor_rear" and d["cg"][1]["model_z_m"] is not None
    assert all(math.isfinite(x) for x in d["interval_g"])
    up = d["tilt_fits"][1]["passes"][0]
    assert up["direction"] == "up" and len(up["x"]) == len(up["y"]) > 20
