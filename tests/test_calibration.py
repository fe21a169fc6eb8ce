"""Calibration for real (issue 11 item 5): on the simulated deck the load-cell zero (the indicator's ZERO: its
readings then exclude the pads), the span refused without a reference weight, the inclinometer zero checked
against the jack angle, each recorded in the log with who and when, the last calibration date for the ticket;
and the supervisor PIN set by `station supervisor set-pin`, salted and hashed in the data directory.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from model.units import DEG
from station.calibration import CalibrationError
from tests.test_tui_live import TIME_SCALE, fast_config
from tui.session import ConsoleSession, build_session

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def empty_deck(tmp_path: Path) -> Iterator[ConsoleSession]:
    pytest.importorskip("sim.scenarios")
    s = build_session(
        fast_config(tmp_path),
        sim=True,
        db=str(tmp_path / "log.sqlite"),
        time_scale=TIME_SCALE,
        ticket_dir=tmp_path / "tickets",
        data_dir=tmp_path,
        analyse=lambda rec: None,
    )
    try:
        yield s
    finally:
        s.close()


def wait(pred, what: str, timeout_s: float = 60.0) -> None:  # type: ignore[no-untyped-def]
    import time

    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_zero_span_and_inclinometer_zero_on_the_simulated_deck_are_logged(empty_deck: ConsoleSession) -> None:
    s = empty_deck
    svc = s.calibration
    insp: Any = s.inspection
    wait(lambda: insp.started_up and insp.snapshot().state == "idle", "the idle deck")
    st = svc.status()
    assert st.overdue and "never" in st.text()
    with pytest.raises(CalibrationError, match="supervisor's name is missing"):
        svc.zero_loadcells("")
    with pytest.raises(CalibrationError, match="not zeroed in this session"):
        svc.span_loadcell("high_front", 2000 * 9.80665, "sue")
    before = svc.zero_loadcells("sue")
    assert set(before) == {"high_front", "high_rear", "low_front", "low_rear"}
    assert all(3000 < n < 5000 for n in before.values())  # each cell carried half of a 8000 N pad
    wait(lambda: abs(insp.snapshot().loads.total_n) < 200, "the zeroed scale reading about 0")
    with pytest.raises(CalibrationError, match="reference weight is not on that pad"):
        svc.span_loadcell("high_front", 2000 * 9.80665, "sue")
    offset = svc.zero_inclinometer("sue")
    assert abs(offset) < 0.5 * DEG
    v = insp.snapshot()
    assert abs(v.angle_rad - v.jack_angle_rad) < 0.05 * DEG
    rows = s.repo.calibrations(s.station_id)
    assert [(r["kind"], r["operator"]) for r in rows] == [("zero", "sue")] * 4 + [("inclinometer-zero", "sue")]
    st = svc.status()
    assert not st.overdue and st.text().startswith("last calibration ")


def test_a_tilted_or_busy_deck_is_not_calibrated(empty_deck: ConsoleSession) -> None:
    s = empty_deck
    insp: Any = s.inspection
    wait(lambda: insp.started_up and insp.snapshot().state == "idle", "the idle deck")
    insp.start("CAL1", "general", "sue")
    with pytest.raises(CalibrationError, match="an inspection is under way"):
        s.calibration.zero_inclinometer("sue")
    insp.abort("calibration test")


def test_set_pin_stores_a_salted_hash_in_the_data_directory_not_the_cwd(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from station.cli import main
    from station.supervisor import PinStore, station_data_dir

    data = tmp_path / "data"
    cwd = tmp_path / "checkout"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("TILTDECK_DATA_DIR", str(data))
    assert station_data_dir() == data
    monkeypatch.setattr("sys.stdin", io.StringIO("2468\n"))
    assert main(["supervisor", "set-pin", "--pin-stdin"]) == 0
    assert list(cwd.iterdir()) == []  # nothing lands in the working directory
    f = data / "supervisor-pin"
    record = json.loads(f.read_text())
    assert record["scheme"] == "scrypt" and "2468" not in f.read_text() and len(bytes.fromhex(record["salt"])) == 16
    assert (os.stat(f).st_mode & 0o777) == 0o600
    other = tmp_path / "other"
    PinStore(other).set_pin("2468")
    assert json.loads((other / "supervisor-pin").read_text())["hash"] != record["hash"]  # salted
    monkeypatch.setattr("sys.stdin", io.StringIO("1357\n"))
    assert main(["supervisor", "set-pin", "--pin-stdin"]) == 2  # a PIN is set: --force to replace it
    assert "give --force" in capsys.readouterr().err
    monkeypatch.setattr("sys.stdin", io.StringIO("12\n"))
    assert main(["supervisor", "set-pin", "--pin-stdin", "--force"]) == 2
    assert "4 to 12 digits" in capsys.readouterr().err
    assert main(["supervisor", "status"]) == 0
    assert str(f) in capsys.readouterr().out
    store = PinStore(data)
    assert store.check("2468")
    assert not store.check("1111") and not store.check("1111") and not store.check("1111")
    with pytest.raises(ValueError, match="too many wrong PINs"):
        store.check("2468")  # locked, even with the right PIN
