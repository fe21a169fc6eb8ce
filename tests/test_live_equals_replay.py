"""The live station and `station replay` analyse the same data: an inspection on the simulated deck whose trailer
tilt is repeated, exported from its log, gives exactly the threshold, interval and verdict the station sealed, and
the recording marks which attempt the verdict used."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from model.analysis import analyse
from model.recording import loads_recording
from model.rollover import first_lift_many
from model.units import DEG
from sim.scenarios import load_scenario
from station.cli.inspect import SimSession, inspection_config_from
from station.config import load_station_config
from station.log.repository import LogRepository

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.timeout(900)


def test_a_repeated_tilt_replays_to_the_sealed_numbers(tmp_path: Path) -> None:
    cfg = load_station_config(ROOT / "config" / "station.toml")
    base = inspection_config_from(cfg)
    quick = replace(
        base,
        tilt_angle_rad=3.0 * DEG,
        tilt_rate_rad_s=1.0 * DEG,
        lower_rate_rad_s=1.0 * DEG,
        hold_s=0.5,
        safety=replace(base.safety, heartbeat_devices=(), heartbeat_timeout_host_s=2.0),
    )
    db = tmp_path / "log.sqlite"
    with SimSession(
        cfg, "test2", db=str(db), ticket_dir=str(tmp_path / "tickets"), time_scale=20.0, inspection_config=quick
    ) as ses:
        summary = ses.run(step_timeout_s=300, repeat_tilts={"trailer": 1})
        live = ses.inspection.recording()
        inspection_id = ses.inspection.inspection_id
    a = summary["analysis"]
    assert a["assessed"], a["reason"]

    trailer = live.group("trailer")
    assert trailer is not None and [x["used"] for x in trailer.tilt_attempts] == [False, True]
    assert "replaced by the repeated tilt" in trailer.tilt_attempts[0]["reason"]
    first, second = trailer.tilt_attempts
    assert trailer.tilt is not None and min(trailer.tilt.t_s) >= second["t_start_s"] > first["t_end_s"]

    sealed = LogRepository.open_read_only(str(db)).get_inspection(int(inspection_id)).results
    assert len(sealed[-1].config_hash) == 64  # the config and catalogues that produced the verdict are named
    exported = LogRepository.open_read_only(str(db)).export_recording(int(inspection_id))
    # through the file format, as `review export` then `station replay` would
    rec = loads_recording(exported.dumps())
    g = rec.group("trailer")
    assert g is not None and g.tilt == trailer.tilt and g.tilt_attempts == trailer.tilt_attempts
    assert rec.group("tractor_rear").tilt == live.group("tractor_rear").tilt  # type: ignore[union-attr]

    r = analyse(rec).to_dict()
    assert r["threshold_g"] == a["threshold_g"]
    assert r["interval_g"] == a["interval_g"]
    assert r["verdict"] == a["verdict"]
    # and the repeated tilt measures the truth within 3% (issue 10)
    truth_g = float(first_lift_many([load_scenario("test2").vehicle], conventions=a["conventions"]).ay_g[0])
    assert a["threshold_g"] == pytest.approx(truth_g, rel=0.03), (a["threshold_g"], truth_g)
