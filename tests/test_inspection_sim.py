"""End to end on the simulated deck (SimDeck through build_hardware, the real drivers, HardwareDeckPort):
a full automatic inspection of a scenario, and a SIGKILL during a tilt followed by a restart.

The tilt is shortened (3 deg at 1 deg/s) so the file stays fast; the procedure is the same.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import pytest

from model.units import DEG, G0
from station.cli.inspect import SimSession, inspection_config_from
from station.config import load_station_config
from station.inspection import InspectionConfig

ROOT = Path(__file__).resolve().parents[1]
TIME_SCALE = 10.0


def quick_config(cfg) -> InspectionConfig:  # type: ignore[no-untyped-def]
    base = inspection_config_from(cfg)
    # The drivers' own heartbeat verdicts are in data time: at x10 on a loaded CI machine they flap, so this
    # test watches data age only (the heartbeat-verdict trip is covered against the scripted deck).
    safety = replace(base.safety, heartbeat_devices=())
    return replace(
        base, tilt_angle_rad=3.0 * DEG, tilt_rate_rad_s=1.0 * DEG, lower_rate_rad_s=1.0 * DEG, hold_s=0.5, safety=safety
    )


@pytest.fixture(scope="module")
def station_cfg():  # type: ignore[no-untyped-def]
    return load_station_config(ROOT / "config" / "station.toml")


def test_full_auto_inspection_of_a_scenario(tmp_path: Path, station_cfg) -> None:  # type: ignore[no-untyped-def]
    db = tmp_path / "log.db"
    with SimSession(
        station_cfg,
        "test1",
        db=str(db),
        ticket_dir=str(tmp_path / "tickets"),
        time_scale=TIME_SCALE,
        inspection_config=quick_config(station_cfg),
    ) as ses:
        ses.mover.speed_mps = 3.0  # a brisk driver: the approach is not what this test is about
        summary = ses.run(step_timeout_s=60)
        scenario = ses.scenario
        insp = ses.inspection
        detail = ses.repo.get_inspection(summary["inspection_id"])
    truth_axles = scenario.true_axles()
    truth_kg = {
        "front": scenario.vehicle.WAXL1,
        "tractor_rear": scenario.vehicle.WAXL2,
        "trailer": scenario.vehicle.WAXL3,
    }
    groups = {g["name"]: g for g in summary["groups"]}
    for name, kg in truth_kg.items():
        g = groups[name]
        assert g["skipped_reason"] is None, g["skipped_reason"]
        assert g["load_n"] / G0 == pytest.approx(kg, rel=0.005), name
        assert len(g["axles"]) == len(truth_axles[name])
        for a, t in zip(g["axles"], truth_axles[name], strict=True):
            assert a["track_m"] == pytest.approx(t.track_m, rel=0.01)
            assert a["tyres_per_side"] == t.tyres_per_side
    assert groups["tractor_rear"]["tilt_samples"] > 300 and groups["trailer"]["tilt_samples"] > 300
    assert groups["front"]["tilt_samples"] == 0
    # the verdict: the scenario's when the analysis is installed, otherwise "not assessed" with the reason
    try:
        import model.analysis  # noqa: F401
    except ModuleNotFoundError:
        assert summary["verdict"] == "not assessed"
        assert any("analysis" in r for r in summary["not_assessed"])
    else:
        if scenario.expected_verdict:
            assert summary["verdict"].upper() == scenario.expected_verdict.upper()
    ticket = Path(summary["ticket_path"])
    assert ticket.is_file() and "SIM-test1" in ticket.read_text(encoding="utf-8")
    # the log: closed, sealed, with its raw samples and transitions
    assert detail.summary.closed_at is not None
    assert insp.daq.lost_samples == 0
    con = sqlite3.connect(db)
    try:
        dirs = dict(con.execute("select direction, count(*) from raw_samples group by direction").fetchall())
        n_seal = con.execute("select count(*) from seals").fetchone()[0]
        n_trans = con.execute("select count(*) from events where kind = 'transition'").fetchone()[0]
    finally:
        con.close()
    assert dirs.get("up", 0) > 100 and dirs.get("down", 0) > 100 and dirs.get("static", 0) > 100
    assert n_seal == 1 and n_trans >= 15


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
                 safety=replace(base.safety, heartbeat_devices=()))
    with SimSession(cfg, "test1", db=sys.argv[2], ticket_dir=sys.argv[3], time_scale=10.0,
                    inspection_config=ic) as ses:
        ses.run(step_timeout_s=60)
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
        deadline = time.monotonic() + 60
        while _count_up(db) < 200:  # well into the tractor group's tilt (written batch by batch)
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
        t = [r[0] for r in con.execute("select t_s from raw_samples order by id")]
    finally:
        con.close()
    assert len(open_ids) == 1 and n_up >= 200 and orphans == 0
    assert all(b > a for a, b in zip(t, t[1:], strict=False))  # every batch that landed is whole and in order
    # restart: the open inspection is closed as aborted (its samples kept), the station starts again
    with SimSession(
        station_cfg,
        "test1",
        db=str(db),
        ticket_dir=str(tmp_path / "t"),
        time_scale=TIME_SCALE,
        inspection_config=quick_config(station_cfg),
    ) as ses:
        assert ses.recovered == open_ids
        detail = ses.repo.get_inspection(open_ids[0])
        assert detail.summary.outcome == "ABORTED"
        deadline = time.monotonic() + 20
        while not ses.inspection.started_up:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        # an in-process simulated deck restarts level; a tilted deck would enter recovery (test_sequencer)
        assert ses.inspection.state.value in ("idle", "recovery")
    con = sqlite3.connect(db)
    try:
        assert con.execute("select count(*) from raw_samples where direction = 'up'").fetchone()[0] == n_up
    finally:
        con.close()
