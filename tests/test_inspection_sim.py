"""End to end on the simulated deck (SimDeck through build_hardware, the real drivers, HardwareDeckPort, the
real analysis): a full automatic inspection of every scenario, and a SIGKILL during a tilt followed by a restart.

The tilt is shortened (3 deg at 1 deg/s, half a second of hold) so the file stays fast; the procedure is the same.
Every scenario runs in a child process, two at a time, so one's analysis overlaps the other's inspection (the
analysis runs at a lower priority: the other inspection keeps its real time); each test then checks one.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from model.analysis import analyse
from model.recording import loads_recording
from model.rollover import first_lift_many
from model.units import DEG, G0
from sim.scenarios import load_scenario, scenario_names
from station.cli.inspect import SimSession, inspection_config_from
from station.config import load_station_config
from station.inspection import InspectionConfig
from station.log.repository import LogRepository

ROOT = Path(__file__).resolve().parents[1]
TIME_SCALE = 20.0
QUICK_TILT_DEG = 3.0
LANES = 2  # scenarios run at once
SCENARIO_TIMEOUT_S = 600.0
# the longest first, so the short ones fill the other lane: the simulated pads are slow past a snap-through,
# and test1's analysis takes the longest
SLOW_FIRST = ("lifts_below_max", "test1")
# the first test to ask for a result waits for its scenario's whole run (1 to 3 minutes on a busy 2-core machine)
# one worker runs the whole module (make test: --dist loadgroup): its tests share one station
pytestmark = [pytest.mark.timeout(SCENARIO_TIMEOUT_S + 60), pytest.mark.xdist_group("test_inspection_sim")]


def quick_config(cfg) -> InspectionConfig:  # type: ignore[no-untyped-def]
    base = inspection_config_from(cfg)
    # Watchdogs are covered deterministically in test_safety.py. Here, on a shared CI machine at x20, a host
    # stall would trip them and end a tilt early, which is not what this test is about: the drivers' heartbeat
    # verdicts are left out and the data-age watchdog allows 2 s of host time.
    safety = replace(base.safety, heartbeat_devices=(), heartbeat_timeout_host_s=2.0)
    return replace(
        base,
        tilt_angle_rad=QUICK_TILT_DEG * DEG,
        tilt_rate_rad_s=1.0 * DEG,
        lower_rate_rad_s=1.0 * DEG,
        hold_s=0.5,
        safety=safety,
    )


def run_scenario(name: str, db: str, ticket_dir: str) -> dict[str, Any]:
    """One whole automatic inspection of scenario ``name`` (in a child process); its result as plain data."""
    from station.inspection import _analyse

    def analyse_at_low_priority(recording: Any) -> Any:
        os.nice(10)  # the process ends after its analysis: the other lane's inspection keeps the CPU
        return _analyse(recording)

    cfg = load_station_config(ROOT / "config" / "station.toml")
    with SimSession(
        cfg,
        name,
        db=db,
        ticket_dir=ticket_dir,
        time_scale=TIME_SCALE,
        inspection_config=quick_config(cfg),
        analyse=analyse_at_low_priority,
    ) as ses:
        summary = ses.run(step_timeout_s=240)
        lost = ses.inspection.daq.lost_samples
    return {"summary": summary, "lost_samples": lost}


CHILD_RUN = "import json, sys; from tests.test_inspection_sim import run_scenario; " + (
    "print(json.dumps(run_scenario(*sys.argv[1:4]), default=str))"
)


def _launch(name: str, tmp: Path) -> dict[str, Any]:
    db, tickets = tmp / f"{name}.db", tmp / f"tickets-{name}"
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD_RUN, name, str(db), str(tickets)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=SCENARIO_TIMEOUT_S,
    )
    if proc.returncode != 0:
        raise AssertionError(f"scenario {name} failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out.update(db=str(db), wall_s=time.monotonic() - t0, stderr=proc.stderr)
    return out


@pytest.fixture(scope="module")
def scenario_runs(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The inspection of every scenario a selected test asks for, started at once on LANES workers;
    name -> Future of its result."""
    wanted = {
        item.callspec.params["name"]
        for item in request.session.items
        if "scenario_runs" in getattr(item, "fixturenames", ()) and hasattr(item, "callspec")
    }
    tmp = tmp_path_factory.mktemp("scenarios")
    with ThreadPoolExecutor(LANES) as pool:
        names = sorted(wanted, key=lambda n: (n not in SLOW_FIRST, n))
        futures: dict[str, Future[dict[str, Any]]] = {n: pool.submit(_launch, n, tmp) for n in names}
        yield futures
        for f in futures.values():
            f.cancel()


@pytest.fixture(scope="module")
def station_cfg():  # type: ignore[no-untyped-def]
    return load_station_config(ROOT / "config" / "station.toml")


def _events(db: str) -> list[tuple[str, str]]:
    con = sqlite3.connect(db)
    try:
        return [(k, m) for k, m in con.execute("select kind, message from events order by id")]
    finally:
        con.close()


def _max_up_angle_deg(db: str, group_id: int) -> float:
    con = sqlite3.connect(db)
    try:
        q = "select max(theta_deg) from raw_samples where group_id = ? and direction = 'up'"
        return float(con.execute(q, (group_id,)).fetchone()[0])
    finally:
        con.close()


# lifts_below_max: the trailer group's body snaps over on its soft springs at 2.27 and 2.34 deg (its high-side
# share falls 0.364 -> 0.339 -> 0.299) in a vehicle whose trend reaches lift inside the deck's range: the monitor
# calls it a wheel lift (high-side load), not a cargo shift (station.safety.shift_or_lift), and the deck's own FAIL
# is given. The tractor group snaps at the same angles by far less (0.370 -> 0.365 -> 0.354, a third of the 0.03
# cargo-shift step each) with its lift far beyond the deck's range: it tilts to the angle (its tilt data give an
# apparent CG no vehicle has, so the model does not assess it; the trailer's stop decides). The old xfail here was
# a simulator problem since fixed (its pads put the tractor's whole load on the high side after the snap:
# sim/pad_loads.py, model.tilt's path-following solver); this test now holds it to the deterministic outcome.
SCENARIO_PARAMS = list(scenario_names())


@pytest.mark.parametrize("name", SCENARIO_PARAMS)
def test_full_auto_inspection_of_every_scenario(name: str, scenario_runs, station_cfg) -> None:  # type: ignore[no-untyped-def]
    run = scenario_runs[name].result(timeout=SCENARIO_TIMEOUT_S)
    summary, db = run["summary"], run["db"]
    scenario = load_scenario(name)
    assert scenario.expected_verdict is not None, f"{name}: the scenario must say which verdict it expects"
    truth_kg = {
        "front": scenario.vehicle.WAXL1,
        "tractor_rear": scenario.vehicle.WAXL2,
        "trailer": scenario.vehicle.WAXL3,
    }
    truth_axles = scenario.true_axles()
    pitch = station_cfg.strip.pitch_m  # the strip knows a track and a dual spacing to better than one pitch
    groups = {g["name"]: g for g in summary["groups"]}
    assert set(groups) == set(truth_kg)
    for gname, kg in truth_kg.items():
        g = groups[gname]
        assert g["skipped_reason"] is None, (gname, g["skipped_reason"])
        assert g["load_n"] / G0 == pytest.approx(kg, rel=0.005), gname
        assert len(g["axles"]) == len(truth_axles[gname]), gname
        for a, t in zip(g["axles"], truth_axles[gname], strict=True):
            assert a["tyres_per_side"] == t.tyres_per_side, gname
            assert abs(a["track_m"] - t.track_m) <= pitch, (gname, a["track_m"], t.track_m)
            assert abs(a["dual_spacing_m"] - t.dual_spacing_m) <= pitch, (gname, a["dual_spacing_m"])
    assert groups["front"]["tilt_samples"] == 0
    events = _events(db)
    guard_trips = [m for k, m in events if k == "trip"]
    if name == "lifts_below_max":
        # The trailer's body snaps over below the tilt angle: the high-side guard stops its tilt (a wheel lifting,
        # station.safety.shift_or_lift), the deck lowers, the samples up to the stop are the measurement and the
        # verdict is FAIL. The tractor's small snap is no lift: it tilts to the angle (see SCENARIO_PARAMS).
        assert len(guard_trips) == 1 and guard_trips[0].startswith("high-side load"), guard_trips
        assert "a wheel lifting" in guard_trips[0], guard_trips
        assert _max_up_angle_deg(db, 3) < QUICK_TILT_DEG - 0.2  # the trailer stopped well short of the angle
        assert groups["trailer"]["tilt_samples"] > 100  # ... and its samples kept
        assert _max_up_angle_deg(db, 2) > QUICK_TILT_DEG - 0.05  # the tractor tilted to the angle
        assert groups["tractor_rear"]["tilt_samples"] > 300
    else:
        assert guard_trips == [], guard_trips  # an ordinary vehicle tilts to the angle without a trip
        for gname in ("tractor_rear", "trailer"):
            assert groups[gname]["tilt_samples"] > 300, gname
    # the verdict the scenario expects, from the real analysis, with its threshold and interval
    analysis = summary["analysis"]
    if analysis["assessed"]:
        lo, hi = analysis["interval_g"]
        assert lo <= analysis["threshold_g"] <= hi
        # the measured threshold within 3% of the scenario's truth (issue 10; docs/measurement.md, "Scenarios")
        truth_g = float(first_lift_many([scenario.vehicle], conventions=analysis["conventions"]).ay_g[0])
        assert analysis["threshold_g"] == pytest.approx(truth_g, rel=0.03), (analysis["threshold_g"], truth_g)
    else:  # the snap-through tilts: the deck's own measurement decides (test_threshold_is_a_physical_acceleration)
        assert name == "lifts_below_max", analysis["reason"]
    assert summary["verdict"].upper() == scenario.expected_verdict, (summary["verdict"], analysis["threshold_g"])
    # the replay of the logged inspection (review export, then station replay) gives the station's numbers exactly
    exported = LogRepository.open_read_only(db).export_recording(int(summary["inspection_id"]))
    replayed = analyse(loads_recording(exported.dumps())).to_dict()
    for key in ("assessed", "threshold_g", "interval_g", "verdict"):
        assert replayed[key] == analysis[key], (key, replayed[key], analysis[key])
    assert summary["not_assessed"] == []
    ticket = Path(summary["ticket_path"])
    text = ticket.read_text(encoding="utf-8")
    assert f"SIM-{name}" in text and scenario.expected_verdict in text.upper()
    # the log: closed, sealed, with its raw samples and transitions
    assert run["lost_samples"] == 0
    con = sqlite3.connect(db)
    try:
        closed = con.execute("select count(*) from inspections where closed_at is not null").fetchone()[0]
        dirs = dict(con.execute("select direction, count(*) from raw_samples group by direction").fetchall())
        n_seal = con.execute("select count(*) from seals where kind = 'inspection'").fetchone()[0]
    finally:
        con.close()
    n_trans = sum(1 for k, _ in events if k == "transition")
    assert closed == 1 and n_seal == 1 and n_trans >= 15
    assert dirs.get("up", 0) > 100 and dirs.get("down", 0) > 100 and dirs.get("static", 0) > 100
    if not guard_trips:
        # a normal run is quiet: sound channels are not reported noisy (a real fault still is: test_loadcells.py)
        noisy = [ln for ln in run["stderr"].splitlines() if "is noisy" in ln]
        assert noisy == [], noisy[:5]


@pytest.mark.parametrize("name", SCENARIO_PARAMS)
def test_threshold_is_a_physical_acceleration(name: str, scenario_runs) -> None:  # type: ignore[no-untyped-def]
    """The threshold and its 95% interval are lateral accelerations at which a wheel lifts: above zero. Tilt data
    that give no such vehicle (a snap-through before the guard stopped the tilt) are not assessed by the model,
    with the reason, and a vehicle the guard stopped near lift far below the limit fails on the deck's word."""
    summary = scenario_runs[name].result(timeout=SCENARIO_TIMEOUT_S)["summary"]
    analysis = summary["analysis"]
    if analysis["assessed"]:
        lo, hi = analysis["interval_g"]
        assert 0 < lo <= analysis["threshold_g"] <= hi < 1.0, (lo, analysis["threshold_g"], hi)
        return
    assert name == "lifts_below_max", analysis["reason"]
    assert "CG heights no vehicle has" in analysis["reason"] or "unstable at rest" in analysis["reason"]
    assert summary["verdict"] == "FAIL"
    assert any("neared wheel lift on the deck" in n for n in summary.get("verdict_notes", []))


def _true_fifth_wheel(name: str) -> tuple[float, float]:
    """The scenario's kingpin offset ahead of the drive group's centre and its tractor wheelbase, m: the entries an
    operator who taped them would make (from the true vehicle's WFR = W5 e / L and its axle layout)."""
    s = load_scenario(name)
    rear = [s.layout.axles[k].behind_front_m for k in s.layout.group_axles("tractor_rear")]
    front = [s.layout.axles[k].behind_front_m for k in s.layout.group_axles("front")]
    L = sum(rear) / len(rear) - sum(front) / len(front)
    return L * s.vehicle.WFR / s.vehicle.W5, L


# ZS3 error at the quick tilt with the scenario's entries alone (the typical fifth-wheel position): Test #2 carries
# no fifth-wheel load forward (WFR = 0), the typical kingpin 0.3 m ahead makes its WS3 3.5% high, and the tilt
# measures WS3 x ZS3: -2.1% (-0.5% with the true position entered). docs/measurement.md, "Scenarios".
ZS3_TYPICAL_FIFTH_WHEEL_TOL = {"test2": 0.03}


@pytest.mark.parametrize("name", SCENARIO_PARAMS)
def test_trailer_cg_height_within_2_percent_where_the_operator_entered_the_truth(name: str, scenario_runs) -> None:  # type: ignore[no-untyped-def]
    """The model-consistent ZS3 of every assessed scenario within 2% of its truth with the true entries (the
    scenario's, plus the taped fifth-wheel position it leaves blank), re-analysed from the logged inspection; and
    as the station ran it (the typical fifth-wheel position) within 2% but where that position is far off."""
    run = scenario_runs[name].result(timeout=SCENARIO_TIMEOUT_S)
    summary, db = run["summary"], run["db"]
    if not summary["analysis"]["assessed"]:
        assert name == "lifts_below_max", summary["analysis"]["reason"]
        return
    true_zs3 = load_scenario(name).vehicle.ZS3
    as_run = summary["analysis"]["zs3_model_m"] / true_zs3 - 1
    assert abs(as_run) <= ZS3_TYPICAL_FIFTH_WHEEL_TOL.get(name, 0.02), (name, as_run)
    rec = loads_recording(LogRepository.open_read_only(db).export_recording(int(summary["inspection_id"])).dumps())
    e, L = _true_fifth_wheel(name)
    entered = analyse(replace(rec, entries=replace(rec.entries, fifth_wheel_ahead_m=e, tractor_wheelbase_m=L)))
    assert entered.zs3_model_m is not None
    err = entered.zs3_model_m / true_zs3 - 1
    assert abs(err) <= 0.02, (name, err, as_run)
    # the station's procedure stops with the front axle on the pads before the drive axles cross the strip: the
    # strip's timing cannot measure the wheelbase across that stop; the pads do (open_station gives the port
    # where they are, HardwareDeckPort strip_to_scale_m)
    wb = summary["analysis"]["parameters"]["tractor_wheelbase"]
    assert wb["source"] == "measured", (name, wb)
    assert wb["value"] == pytest.approx(L, abs=0.03), (name, wb["value"], L)
    assert wb["precision_rel"] * wb["value"] < 0.1


CHILD = textwrap.dedent(
    """
    import sys
    from dataclasses import replace
    from model.units import DEG
    from station.cli.inspect import SimSession, inspection_config_from
    from station.config import load_station_config
    cfg = load_station_config(sys.argv[1])
    base = inspection_config_from(cfg)
    ic = replace(base, tilt_angle_rad=3.0 * DEG, tilt_rate_rad_s=0.25 * DEG, hold_s=0.5,
                 safety=replace(base.safety, heartbeat_devices=(), heartbeat_timeout_host_s=2.0))
    with SimSession(cfg, "test1", db=sys.argv[2], ticket_dir=sys.argv[3], time_scale=10.0,
                    inspection_config=ic) as ses:
        ses.run(step_timeout_s=120)
    """
)


def _count_up(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1)
        try:
            return int(con.execute("select count(*) from raw_samples where direction = 'up'").fetchone()[0])
        finally:
            con.close()
    except sqlite3.OperationalError:
        return 0


def test_sigkill_during_a_tilt_leaves_a_consistent_log(tmp_path: Path, station_cfg) -> None:  # type: ignore[no-untyped-def]
    db = tmp_path / "log.db"
    cfg_path = str(ROOT / "config" / "station.toml")
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, cfg_path, str(db), str(tmp_path / "t")],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while _count_up(db) < 300:  # well into the tractor group's tilt (written batch by batch)
            assert proc.poll() is None, "the inspection ended before the tilt"
            assert time.monotonic() < deadline, "no tilt samples reached the log"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    con = sqlite3.connect(db)
    try:
        assert con.execute("pragma integrity_check").fetchone()[0] == "ok"
        open_ids = [r[0] for r in con.execute("select id from inspections where closed_at is null")]
        n_up = con.execute("select count(*) from raw_samples where direction = 'up'").fetchone()[0]
        orphans = con.execute(
            "select count(*) from raw_samples r left join axle_groups g on r.group_id = g.id where g.id is null"
        ).fetchone()[0]
        rows = con.execute("select t_s, seq, theta_deg from raw_samples where direction = 'up' order by id").fetchall()
    finally:
        con.close()
    assert len(open_ids) == 1 and n_up >= 300 and orphans == 0
    t = [r[0] for r in rows]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))  # every batch that landed is whole and in order
    seqs = [r[1] for r in rows if r[1] is not None]
    assert all((b - a) % 65536 == 1 for a, b in zip(seqs, seqs[1:], strict=False))  # no frame missing before the cut
    last_deg = rows[-1][2]
    assert last_deg > 0.3  # killed mid-tilt
    # restart with the deck where the jacks held it: the open inspection is closed as aborted (its samples kept),
    # and the station enters recovery, asking before it lowers
    with SimSession(
        station_cfg,
        "test1",
        db=str(db),
        ticket_dir=str(tmp_path / "t"),
        time_scale=TIME_SCALE,
        inspection_config=quick_config(station_cfg),
        deck_angle_rad=last_deg * DEG,
    ) as ses:
        assert ses.recovered == open_ids
        detail = ses.repo.get_inspection(open_ids[0])
        assert detail.summary.outcome == "ABORTED"
        insp = ses.inspection
        deadline = time.monotonic() + 30
        while not insp.started_up:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert insp.state.value == "recovery"
        time.sleep(0.5)
        assert ses.hw.sim.world.deck_angle_rad == pytest.approx(last_deg * DEG, abs=0.01 * DEG)  # nothing moved
        insp.confirm_lowering()
        deadline = time.monotonic() + 60
        while insp.state.value != "idle":
            assert time.monotonic() < deadline, insp.state
            time.sleep(0.02)
        assert abs(ses.hw.sim.world.deck_angle_rad) < 0.1 * DEG
    con = sqlite3.connect(db)
    try:
        assert con.execute("select count(*) from raw_samples where direction = 'up'").fetchone()[0] == n_up
    finally:
        con.close()
