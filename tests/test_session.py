"""The composition root (issue 12 item 2): ``station.session.open_station`` closes what it opened in reverse order,
on a normal exit, when a part fails to close, and when building fails half way; the config's ticket backend is
the one the inspection's tickets go to.

The hardware, the port and the Inspection are doubles here (no devices, no threads of the deck): what is under
test is the order in which the real log, writer and event store and the doubles are opened and closed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

import station.deck_port
import station.hardware
import station.inspection
from station.config import load_station_config
from station.errors import InputError
from station.inspection import RepositoryLog
from station.log.repository import LogRepository
from station.log.writer import SampleWriter
from station.session import open_station
from station.ticket import FileBackend, LpBackend


class Journal(list[str]):
    def closer(self, what: str, fail: bool = False) -> Any:
        def close(*_: Any) -> None:
            self.append(what)
            if fail:
                raise RuntimeError(f"{what} failed")

        return close


@pytest.fixture
def journal(monkeypatch: pytest.MonkeyPatch) -> Journal:
    """Doubles for the hardware, the port and the Inspection; every close (real or double) is written down."""
    j = Journal()
    for cls, method, what in (
        (LogRepository, "close", "repo"),
        (SampleWriter, "close", "writer"),
        (RepositoryLog, "stop", "store"),
    ):
        real = getattr(cls, method)

        def wrapped(self: Any, *a: Any, _real: Any = real, _what: str = what, **kw: Any) -> Any:
            j.append(_what)
            return _real(self, *a, **kw)

        monkeypatch.setattr(cls, method, wrapped)

    class Hardware:
        clock = type("Clock", (), {"now_s": staticmethod(lambda: 0.0)})()
        close = j.closer("hw")

    class Port:
        def __init__(self, hw: Any, **kw: Any) -> None:
            j.append("port opened")

        close = j.closer("port")

    class Inspection:
        def __init__(self, port: Any, config: Any, **kw: Any) -> None:
            self.config = config
            self.start_checks: list[Any] = []

        def open(self) -> None:
            j.append("inspection opened")

        close = j.closer("inspection")

    def build_hardware(cfg: Any, **kw: Any) -> Hardware:
        j.append("hw opened")
        return Hardware()

    monkeypatch.setattr(station.hardware, "build_hardware", build_hardware)
    monkeypatch.setattr(station.deck_port, "HardwareDeckPort", Port)
    monkeypatch.setattr(station.inspection, "Inspection", Inspection)
    j.Hardware, j.Port, j.Inspection = Hardware, Port, Inspection  # type: ignore[attr-defined]
    return j


def closes(j: Journal) -> list[str]:
    return [e for e in j if not e.endswith("opened")]


def test_the_station_closes_in_reverse_order(journal: Journal, tmp_path: Path) -> None:
    cfg = load_station_config(None)
    with open_station(cfg, sim=False, db=str(tmp_path / "log.sqlite"), ticket_dir=tmp_path / "t") as st:
        assert journal == ["hw opened", "port opened", "inspection opened"]
        assert st.deck is None and st.training is None and not st.is_sim
        assert st.inspection.start_checks == [st.calibration.start_refusal]  # the calibration policy applies
    assert closes(journal) == ["inspection", "port", "hw", "store", "writer", "repo"]


def test_a_part_that_fails_to_close_does_not_keep_the_others_open(
    journal: Journal, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(journal.Hardware, "close", journal.closer("hw", fail=True))  # type: ignore[attr-defined]
    cfg = load_station_config(None)
    with open_station(cfg, sim=False, db=str(tmp_path / "log.sqlite"), ticket_dir=tmp_path / "t"):
        pass
    assert closes(journal) == ["inspection", "port", "hw", "store", "writer", "repo"]


def test_a_failure_in_the_middle_of_building_closes_what_was_opened(
    journal: Journal, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_inspection(*a: Any, **kw: Any) -> None:
        raise InputError("the inspection cannot start", "a double says so")

    monkeypatch.setattr(station.inspection, "Inspection", no_inspection)
    cfg = load_station_config(None)
    with (
        pytest.raises(InputError, match="cannot start"),
        open_station(cfg, sim=False, db=str(tmp_path / "log.sqlite"), ticket_dir=tmp_path / "t"),
    ):
        pytest.fail("the station must not open")
    assert journal == ["hw opened", "port opened", "port", "hw", "store", "writer", "repo"]
    # the log is free again: another station opens it (its writer lock was released)
    LogRepository.open(str(tmp_path / "log.sqlite")).close()


def test_a_bad_ticket_folder_is_refused_before_anything_opens(journal: Journal, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a folder", encoding="utf-8")
    cfg = load_station_config(None)
    with (
        pytest.raises(InputError, match="cannot write there"),
        open_station(cfg, sim=False, db=str(tmp_path / "log.sqlite"), ticket_dir=tmp_path / "file" / "t"),
    ):
        pass
    assert journal == []


def test_the_ticket_goes_to_the_configured_backend(journal: Journal, tmp_path: Path) -> None:
    cfg = load_station_config(None)
    with open_station(cfg, sim=False, db=str(tmp_path / "a.sqlite"), ticket_dir=tmp_path / "t") as st:
        assert isinstance(st.store.printer, FileBackend) and st.store.printer.directory == tmp_path / "t"
    lp = replace(cfg, ticket=replace(cfg.ticket, backend="lp"))
    with open_station(lp, sim=False, db=str(tmp_path / "b.sqlite"), ticket_dir=tmp_path / "t") as st:
        assert isinstance(st.store.printer, LpBackend)
    escpos = replace(cfg, ticket=replace(cfg.ticket, backend="escpos"))
    with (
        pytest.raises(InputError, match="escpos"),
        open_station(escpos, sim=False, db=str(tmp_path / "c.sqlite"), ticket_dir=tmp_path / "t"),
    ):
        pass


def test_the_simulated_deck_gets_the_watchdog_floors_training_controls_and_its_clock(
    journal: Journal, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What the console missed when it assembled the station itself: the host floors of the data-time watchdogs."""
    import argparse

    from station.hardware import SIM_HOST_FLOOR_S

    built: list[dict[str, Any]] = []

    def build_sim_deck(cfg: Any, **kw: Any) -> Any:
        built.append(kw)
        return argparse.Namespace(world=argparse.Namespace(vehicle=None))  # an empty deck

    monkeypatch.setattr(station.hardware, "build_sim_deck", build_sim_deck)
    cfg = load_station_config(None)
    for virtual_time in (None, True):
        db, tickets = str(tmp_path / "log.sqlite"), tmp_path / "t"
        with open_station(cfg, sim=True, time_scale=20.0, virtual_time=virtual_time, db=db, ticket_dir=tickets) as st:
            assert st.is_sim and st.mover is None and st.scenario is None and st.training is not None
            assert st.training.drive_forward() == "no simulated vehicle on this deck"
            floored = st.config.safety.heartbeat_timeout_ms >= SIM_HOST_FLOOR_S * 20.0 * 1000.0
            assert floored is not virtual_time  # a wall-paced deck gets the host floors, virtual time needs none
    plain = {"time_scale": 20.0, "scenario": None}
    assert built == [plain, {**plain, "virtual_time": True}]  # None leaves the deck's own default
