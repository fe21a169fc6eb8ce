"""Cross-station quality (station.office.quality) on synthetic office payloads, numbers checked by hand."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest

from model.cg import analyse_tilt, rigid_tilt_high_low
from station.office import quality as q

T0 = datetime(2026, 12, 1, 8, 0, tzinfo=UTC)
DEG = math.pi / 180


def payload(
    station: str,
    seq: int,
    plate: str | None,
    at: datetime,
    loads: dict[str, float],
    *,
    cg: dict[str, float] | None = None,
    zs3: float | None = None,
    threshold: float | None = None,
    rest_deg: float | None = None,
    tilt_fits: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """An inspection bundle payload as station.fleet.bundle builds it (only what the report reads is filled)."""
    groups: list[dict[str, Any]] = [
        {
            "id": 10 * seq + k,
            "name": name,
            "position": k,
            "geometry": [],
            "zero_high_n": w / 2,
            "zero_low_n": w / 2,
            "skipped_reason": None,
        }
        for k, (name, w) in enumerate(loads.items())
    ]
    rows: dict[str, list[list[Any]]] = {}
    if rest_deg is not None:
        gid = str(groups[0]["id"])
        rows[gid] = [
            [i, i, 0.01 * i, 0.01 * i, rest_deg + 0.001 * (i % 3 - 1), 1, 1, 1, 1, "static"] for i in range(30)
        ]
        rows[gid] += [
            [30 + i, 30 + i, 0.3 + 0.01 * i, 0.3 + 0.01 * i, 0.5 + 0.1 * i, 1, 1, 1, 1, "up"] for i in range(9)
        ]
    analysis = {
        "cg": [{"group": g, "apparent_z_m": z} for g, z in (cg or {}).items()],
        "zs3_model_m": zs3,
        "threshold_g": threshold,
        "tilt_fits": tilt_fits or [],
    }
    content = {
        "inspection": {
            "id": seq,
            "station_id": station,
            "plate": plate,
            "closed_at": at.isoformat(),
            "outcome": "PASS",
        },
        "groups": groups,
        "results": [{"id": seq, "analysis": analysis}],
        "sample_rows": rows,
    }
    return {"format": 1, "station_id": station, "seq": seq, "seal": {"kind": "inspection"}, "content": content}


def summaries(payloads: list[dict[str, Any]]) -> list[q.InspectionSummary]:
    return [q.InspectionSummary.from_payload(p) for p in payloads]


def fleet(stations: dict[str, float], vehicles: int, seed: int = 1, noise_rel: float = 0.002) -> list[dict[str, Any]]:
    """Every vehicle crosses every station within an hour; each station's loads are its scale x the true load
    x (1 + noise)."""
    rng = np.random.default_rng(seed)
    out = []
    seq = 0
    for v in range(vehicles):
        true = {"front": 55e3 + 1e3 * v, "tractor_rear": 150e3 + 3e3 * v, "trailer": 160e3 + 5e3 * v}
        for k, (sid, scale) in enumerate(stations.items()):
            seq += 1
            loads = {g: w * scale * (1 + noise_rel * rng.standard_normal()) for g, w in true.items()}
            out.append(
                payload(
                    sid,
                    seq,
                    f"ab-{v:03d}",
                    T0 + timedelta(days=v, minutes=20 * k),
                    loads,
                    cg={"trailer": 2.0 + 0.01 * v},
                    rest_deg=0.0,
                )
            )
    return out


def test_one_drifting_station_among_three_is_flagged_alone() -> None:
    r = q.quality_report(summaries(fleet({"A": 1.0, "B": 1.0, "C": 1.03}, vehicles=8)))
    assert r.flagged == ["C"]
    load = {s.station_id: next(d for d in s.drift if d.quantity == "load_scale") for s in r.stations}
    assert load["C"].value == pytest.approx(1.03, abs=0.002)
    assert load["C"].n == 24  # 8 vehicles x 3 groups
    assert "loads x1.0" in load["C"].evidence and "24 shared vehicle group(s)" in load["C"].evidence
    for sid in ("A", "B"):
        assert load[sid].value == pytest.approx(1.0, abs=0.002)
        assert not load[sid].flagged
    assert r.occasions == 8


def test_two_stations_disagreeing_are_both_flagged_as_a_pair() -> None:
    r = q.quality_report(summaries(fleet({"A": 1.0, "B": 1.03}, vehicles=6)))
    assert r.flagged == ["A", "B"]
    for s in r.stations:
        d = next(d for d in s.drift if d.quantity == "load_scale")
        assert "cannot tell which" in d.evidence
    a = next(d for d in r.station("A").drift if d.quantity == "load_scale")
    b = next(d for d in r.station("B").drift if d.quantity == "load_scale")
    assert b.value / a.value == pytest.approx(1.03, abs=0.002)  # the pair's ratio is what is known
    assert r.pair("A", "B").load_ratio["trailer"].mean == pytest.approx(0.03, abs=0.003)


def test_no_drift_no_flag() -> None:
    r = q.quality_report(summaries(fleet({"A": 1.0, "B": 1.0, "C": 1.0, "D": 1.004}, vehicles=8)))
    assert r.flagged == []  # 0.4% is within the 1% tolerance


def test_pair_report_numbers_by_hand() -> None:
    """Three vehicles at A then B. Trailer loads (kN): A 100, 200, 300; B 101, 203, 302 -> differences 1, 3, 2 kN:
    mean 2 kN, sd sqrt(((1-2)^2 + (3-2)^2 + 0) / 2) = 1 kN. Ratios 1%, 1.5%, 0.6667%: mean 1.05556%.
    CG trailer: A 2.0, 2.1, 2.2; B 2.05, 2.1, 2.2 -> 0.05, 0, 0: mean 0.016667, sd 0.028868 (= 0.05/sqrt(3))."""
    a = [100e3, 200e3, 300e3]
    b = [101e3, 203e3, 302e3]
    za, zb = [2.0, 2.1, 2.2], [2.05, 2.1, 2.2]
    ps = []
    for v in range(3):
        at = T0 + timedelta(days=v)
        ps.append(payload("A", 1 + v, f"XY {v}", at, {"trailer": a[v]}, cg={"trailer": za[v]}, zs3=1.8, threshold=0.4))
        ps.append(
            payload(
                "B",
                11 + v,
                f"xy-{v}",
                at + timedelta(hours=3),
                {"trailer": b[v]},
                cg={"trailer": zb[v]},
                zs3=1.9,
                threshold=0.39,
            )
        )
    r = q.quality_report(summaries(ps))
    p = r.pair("A", "B")
    assert (p.a, p.b, p.vehicles) == ("A", "B", 3)
    d = p.load_diff_n["trailer"]
    assert d.n == 3 and d.mean == pytest.approx(2000.0) and d.sd == pytest.approx(1000.0)
    assert p.load_ratio["trailer"].mean == pytest.approx((0.01 + 0.015 + 1 / 150) / 3)
    c = p.cg_diff_m["trailer"]
    assert c.n == 3 and c.mean == pytest.approx(0.05 / 3) and c.sd == pytest.approx(0.05 / math.sqrt(3))
    assert p.zs3_diff_m.mean == pytest.approx(0.1) and p.zs3_diff_m.sd == pytest.approx(0.0, abs=1e-12)
    assert p.threshold_diff_g.mean == pytest.approx(-0.01)
    text = q.render_text(r)
    assert "A vs B: 3 vehicle(s)" in text and "+2.00" in text


def test_outside_the_window_is_another_occasion() -> None:
    ps = [
        payload("A", 1, "P1", T0, {"trailer": 100e3}),
        payload("B", 2, "P1", T0 + timedelta(hours=13), {"trailer": 150e3}),  # a new load, next day
    ]
    r = q.quality_report(summaries(ps))
    assert r.occasions == 0 and r.pairs == ()
    r = q.quality_report(summaries(ps), window_s=14 * 3600)
    assert r.occasions == 1
    assert r.pair("A", "B").excluded == 1  # 50% more: a changed load, not a scale


def test_station_effects_agree_with_a_dense_least_squares() -> None:
    """The reduced normal equations against the full design matrix (stations + vehicles, one station fixed)."""
    rng = np.random.default_rng(7)
    stations = ["A", "B", "C", "D"]
    truth = {"A": 0.0, "B": 0.01, "C": -0.02, "D": 0.03}
    obs = []
    for v in range(12):
        seen = [s for s in stations if rng.random() < 0.7] or ["A", "B"]
        if len(seen) < 2:
            seen.append("A" if seen[0] != "A" else "B")
        for s in seen:
            obs.append((s, v, 5.0 + 0.1 * v + truth[s] + 0.001 * rng.standard_normal()))
    eff = q.station_effects(obs)
    items = sorted({o[1] for o in obs})
    x = np.zeros((len(obs), len(stations) - 1 + len(items)))
    y = np.array([o[2] for o in obs])
    for r_, (s, v, _) in enumerate(obs):
        if s != "A":
            x[r_, stations.index(s) - 1] = 1.0
        x[r_, len(stations) - 1 + items.index(v)] = 1.0
    coef = np.linalg.lstsq(x, y, rcond=None)[0]
    dense = {"A": 0.0, **{s: float(coef[i]) for i, s in enumerate(stations[1:])}}
    # both are the same up to a common shift (the centring)
    shift = eff["A"].value - dense["A"]
    for s in stations:
        assert eff[s].value == pytest.approx(dense[s] + shift, abs=1e-9)
        assert eff[s].value - eff["A"].value == pytest.approx(truth[s], abs=0.003)


def test_inclinometer_rest_offset_is_flagged() -> None:
    ps = []
    for k in range(4):
        for sid, rest in (("A", 0.01), ("B", -0.02), ("C", 0.25)):
            ps.append(payload(sid, 100 * k + ord(sid), f"R{k}", T0 + timedelta(days=k), {"front": 50e3}, rest_deg=rest))
    r = q.quality_report(summaries(ps))
    assert r.flagged == ["C"]
    d = next(d for d in r.station("C").drift if d.quantity == "inclinometer_rest")
    assert d.value == pytest.approx(0.25, abs=0.002) and d.n == 4
    assert "+0.250 deg" in d.evidence


def test_intercept_offset_agrees_with_the_cg_fit_of_a_rigid_body() -> None:
    """A rigid body tilted up and down with the inclinometer reading 0.3 deg high: model.cg's vi fits (which this
    module did not write) give intercepts whose mean over the passes, over the slope, is minus the offset."""
    offset = 0.3 * DEG
    up = np.linspace(0, 6 * DEG, 300)
    theta = np.concatenate([np.zeros(40), up, up[::-1]])
    hi, lo = rigid_tilt_high_low(theta, 100e3, 0.5, 0.8)
    direction = ["hold"] * 40 + ["up"] * 300 + ["down"] * 300
    a = analyse_tilt(theta + offset, hi, lo, 1.8, direction=direction)
    fits = [
        {
            "group": "trailer",
            "passes": [
                {
                    "direction": n,
                    "slope": a.passes[n].methods["vi"].z_over_t,
                    "intercept": a.passes[n].methods["vi"].intercept,
                }
                for n in ("up", "down")
            ],
        }
    ]
    got = q.intercept_offset_deg({"tilt_fits": fits})
    assert got == pytest.approx(0.3, rel=0.05)
    assert q.intercept_offset_deg({"tilt_fits": []}) is None


def test_last_calibration_per_station() -> None:
    def cal(sid: str, seq: int, kind: str, at: datetime) -> dict[str, Any]:
        return {
            "station_id": sid,
            "seq": seq,
            "content": {
                "id": seq,
                "station_id": sid,
                "kind": kind,
                "channel": None,
                "value": 0.0,
                "operator": "sup",
                "recorded_at": at.isoformat(),
            },
        }

    cals = [
        q.CalibrationEntry.from_payload(cal("A", 1, "zero", T0)),
        q.CalibrationEntry.from_payload(cal("A", 2, "inclinometer-zero", T0 + timedelta(days=2))),
        q.CalibrationEntry.from_payload(cal("A", 3, "zero", T0 + timedelta(days=5))),
        q.CalibrationEntry.from_payload(cal("B", 4, "zero", T0)),
    ]
    r = q.quality_report([], cals, now=T0 + timedelta(days=6))
    a, b = r.station("A"), r.station("B")
    assert a.calibrations["zero"] == T0 + timedelta(days=5)
    assert a.last_calibrated == T0 + timedelta(days=2)  # the older of the latest zero and inclinometer zero
    assert b.last_calibrated is None  # never zeroed its inclinometer
    assert "never" in q.render_text(r)


def test_bad_payloads_say_what_is_wrong() -> None:
    with pytest.raises(q.QualityError, match="not a record bundle"):
        q.InspectionSummary.from_payload({"seq": 1})
    with pytest.raises(q.QualityError, match="no inspection"):
        q.InspectionSummary.from_payload({"station_id": "A", "seq": 1, "content": {}})
    with pytest.raises(q.QualityError, match="no time"):
        q.CalibrationEntry.from_payload({"station_id": "A", "seq": 1, "content": {"kind": "zero"}})
    # an inspection never weighed nor analysed: nothing to compare, no error
    p = payload("A", 1, None, T0, {})
    p["content"]["results"] = []
    s = q.InspectionSummary.from_payload(p)
    assert s.loads_n == {} and s.threshold_g is None and s.plate is None


def test_json_report_is_plain_data() -> None:
    import json

    r = q.quality_report(summaries(fleet({"A": 1.0, "B": 1.0, "C": 1.03}, vehicles=4)))
    doc = json.loads(json.dumps(r.to_dict()))
    assert doc["flagged"] == ["C"]
    assert doc["thresholds"]["load_scale_tol_rel"] == q.LOAD_SCALE_TOL_REL
    assert {p["stations"][0] + p["stations"][1] for p in doc["pairs"]} == {"AB", "AC", "BC"}


# --- against the real office (PostgreSQL): sealed station logs uploaded by the Syncer -------------------------
def test_quality_report_from_a_real_office(tmp_path: Any, office_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Three stations measure the same three plates; ST-C's load cells read x1.03. Uploaded with station sync,
    the office's quality command flags ST-C alone, with the pair numbers and each station's last calibration."""
    import json

    from station.cli import main
    from station.fleet.sync import Syncer
    from station.log import signing
    from station.office.db import make_office_engine
    from station.office.ingest import register_station
    from tests.fleet_util import make_station_log

    engine = make_office_engine(office_url)
    try:
        for sid, scale in (("ST-A", 1.0), ("ST-B", 1.0), ("ST-C", 1.03)):
            (tmp_path / sid).mkdir()
            db = make_station_log(tmp_path / sid / "log.db", sid, load_scale=scale)
            register_station(engine, sid, signing.read_public(db.parent / signing.PUBLIC_FILE))
            with Syncer(db, office_url, sid) as syncer:
                r = syncer.sync_once()
            assert r.error is None and r.pending == 0, r.error
    finally:
        engine.dispose()
    assert main(["office", "quality", "--office", office_url, "--json"]) == 1  # 1: a station is flagged
    doc = json.loads(capsys.readouterr().out)
    assert doc["flagged"] == ["ST-C"]
    assert doc["occasions"] == 3
    c = next(s for s in doc["stations"] if s["station_id"] == "ST-C")
    load = next(d for d in c["drift"] if d["quantity"] == "load_scale")
    assert load["value"] == pytest.approx(1.03, abs=1e-6) and load["flagged"]
    assert c["calibrations"]["span"] is not None and c["last_calibrated"] is None  # a span, never a zero
    ab = next(p for p in doc["pairs"] if p["stations"] == ["ST-A", "ST-C"])
    # fleet_util's trailer: 100 + 101 kN; at ST-C x1.03: +6.03 kN on each of the 3 vehicles, no spread
    assert ab["vehicles"] == 3
    assert ab["load_diff_n"]["trailer"]["mean"] == pytest.approx(0.03 * 201e3)
    assert ab["load_diff_n"]["trailer"]["sd"] == pytest.approx(0.0, abs=1e-6)
    assert main(["office", "quality", "--office", office_url]) == 1
    text = capsys.readouterr().out
    assert "ST-C: FLAGGED" in text and "ST-A: ok" in text


def test_quality_on_a_database_that_is_not_an_office(pg_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    from station.cli import main

    assert main(["office", "quality", "--office", pg_url]) == 2
    err = capsys.readouterr().err
    assert "not an office database" in err and "Traceback" not in err


def test_inclinometer_offset_from_the_tilt_fits_is_flagged_against_the_fleet() -> None:
    """Intercepts b = -(Z/T) d per pass (a lag adds +-0.02 to up/down and cancels): C's d = 0.3 deg stands out of
    a fleet at about 0.05 deg (friction biases every station alike)."""
    ps = []
    for k in range(4):
        for sid, d_deg in (("A", 0.05), ("B", 0.06 + 0.002 * k), ("C", 0.30), ("D", 0.04)):
            zt, d = 0.7, (d_deg + 0.003 * (k - 1.5)) * DEG
            fits = [
                {
                    "group": "trailer",
                    "passes": [
                        {"direction": "up", "slope": zt, "intercept": -zt * d + 0.02},
                        {"direction": "down", "slope": zt, "intercept": -zt * d - 0.02},
                    ],
                }
            ]
            ps.append(payload(sid, 10 * k + ord(sid), f"F{k}", T0 + timedelta(days=k), {"front": 5e4}, tilt_fits=fits))
    r = q.quality_report(summaries(ps))
    assert r.flagged == ["C"]
    drift = next(x for x in r.station("C").drift if x.quantity == "inclinometer_intercept")
    assert drift.value == pytest.approx(0.30, abs=0.005) and drift.flagged and "fleet median" in drift.evidence


def test_bad_options_say_what_to_give(capsys: pytest.CaptureFixture[str]) -> None:
    from station.cli import main

    url = "postgresql+psycopg://office@127.0.0.1:1/office"  # never reached: the options are checked first
    assert main(["office", "quality", "--office", url, "--since", "last tuesday"]) == 2
    assert "give a date as YYYY-MM-DD" in capsys.readouterr().err
    assert main(["office", "quality", "--office", url, "--window-h", "0"]) == 2
    assert "positive number of hours" in capsys.readouterr().err
