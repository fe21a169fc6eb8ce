"""The operator's day at the station layer (issue 11): entries checked before the analysis and sent back after it
with the measurements kept, no start with a vehicle still on the deck, the drive fault reset with its EMCY code,
the calibration state on the start and the ticket, `station inspect` exit codes, the enforcement ticket.

Real Inspection, Daq, SafetyMonitor and Sequencer over tests.test_sequencer.FakeDeck (deterministic steps).
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest

from model.recording import OperatorEntries
from station.errors import InputError, SafetyTrip, SequenceError
from station.inspection import EntriesRejected, Inspection, entries_problem
from station.ports import DriveState
from station.sequencer import State
from tests.test_sequencer import FRONT, TRACTOR, TRAILER, AnalysisDouble, FakeDeck, make_inspection, tilt_group
from tests.test_sequencer import to_ready as ready

GOOD = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "steel-multileaf", "trailer": "steel-multileaf"},
    axle_rating_kg={"tractor_rear": 9071.85, "trailer": 9071.85},
    front_axle_capacity_kg=5443.0,
)


def measured(deck: FakeDeck, insp: Inspection) -> None:
    """Every group weighed (front) or tilted (rear groups): the inspection is at the entries."""
    insp.start("ABC123", "general", "ann")
    ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    ready(deck, insp, TRACTOR)
    tilt_group(deck, insp)
    insp.next_group()
    ready(deck, insp, TRAILER)
    tilt_group(deck, insp)
    insp.next_group()
    assert insp.state is State.ENTRIES


# --- item 2: an entry the analysis needs is checked before submit; found later: back to the entries ----------
def test_a_missing_axle_rating_is_refused_before_the_analysis_and_the_measurements_stay() -> None:
    deck = FakeDeck()
    analysis = AnalysisDouble()
    insp = make_inspection(deck, analyse=analysis, entries_check=entries_problem)
    measured(deck, insp)
    blank = OperatorEntries(**{**GOOD.__dict__, "axle_rating_kg": {"tractor_rear": 9071.85}})
    with pytest.raises(EntriesRejected) as err:
        insp.submit_entries(blank)
    assert "trailer axle rating is missing" in err.value.user_message
    assert err.value.field == "rating_trailer"
    assert insp.state is State.ENTRIES and analysis.recordings == []  # nothing analysed, nothing closed
    assert all(g.zero_high_n is not None for g in insp._groups) and insp._groups[2].tilt is not None
    insp.submit_entries(GOOD)
    assert insp.state is State.DONE and len(analysis.recordings) == 1
    assert insp.recording().group("trailer").tilt is not None  # type: ignore[union-attr]


def test_an_entry_problem_the_analysis_finds_later_returns_to_the_entries() -> None:
    deck = FakeDeck()
    calls: list[OperatorEntries] = []

    def analysis(rec: Any) -> dict[str, Any]:
        calls.append(rec.entries)
        if len(calls) == 1:
            return {"assessed": False, "verdict": "NOT_ASSESSED", "reason": "the vehicle description is incomplete: X"}
        return {"assessed": True, "verdict": "PASS", "limit_g": 0.35}

    insp = make_inspection(deck, analyse=analysis)
    measured(deck, insp)
    with pytest.raises(EntriesRejected, match="vehicle description is incomplete"):
        insp.submit_entries(GOOD)
    assert insp.state is State.ENTRIES and insp.verdict is None and not insp.not_assessed
    assert any("back to the entries" in e.text for e in insp.snapshot().events)
    insp.submit_entries(GOOD)
    assert insp.state is State.DONE and insp.verdict == "PASS" and len(calls) == 2


def test_the_pre_check_passes_complete_entries_and_names_the_field_of_a_bad_one() -> None:
    deck = FakeDeck()
    insp = make_inspection(deck, analyse=AnalysisDouble())
    measured(deck, insp)
    groups = insp.recording().groups
    assert entries_problem(groups, GOOD) is None
    no_susp = OperatorEntries(**{**GOOD.__dict__, "suspensions": {"tractor_rear": "steel-multileaf"}})
    problem = entries_problem(groups, no_susp)
    assert problem is not None and "trailer suspension is not identified" in problem.user_message
    assert problem.field == "susp_trailer"


# --- item 9: no start while the scale or the strip is occupied ------------------------------------------------
def test_start_is_refused_while_the_last_vehicle_is_on_the_scale_or_the_strip() -> None:
    deck = FakeDeck()
    insp = make_inspection(deck, analyse=AnalysisDouble())
    deck.drive_on(TRAILER)
    deck.step(5)
    with pytest.raises(SequenceError, match="scale is occupied"):
        insp.start("NEW1", "general", "ann")
    deck.drive_off()
    deck.strip(frozenset({40, 41}))
    deck.step(2)
    with pytest.raises(SequenceError, match="strip is occupied"):
        insp.start("NEW1", "general", "ann")
    deck.strip(frozenset())
    deck.step(2)
    insp.start("NEW1", "general", "ann")
    assert insp.state is State.APPROACH


# --- item 4: the CiA 402 fault reset, with the EMCY code shown and logged ---------------------------------------
class FaultyDeck(FakeDeck):
    """A deck whose drive faults (EMCY 0x2310) and can be reset once the cause is gone."""

    def __init__(self) -> None:
        super().__init__()
        self.cause_present = True
        self.resets = 0

    def fault_reset(self) -> None:
        self.resets += 1
        if self.cause_present:
            raise InputError("fault reset: drive is in FAULT", "clear the cause, then fault reset")
        self.drive = DriveState.DISABLED

    def drive_emcy(self) -> str:
        return "EMCY 0x2310 (current)"


def test_a_drive_fault_is_reset_once_its_cause_is_gone_and_then_acknowledged() -> None:
    deck = FaultyDeck()
    insp = make_inspection(deck, analyse=AnalysisDouble())
    deck.drive = DriveState.FAULT
    deck.step(3)
    assert insp.state is State.TRIPPED
    view = insp.snapshot()
    reset = next(a for a in view.actions if a.name == "reset_drive_fault")
    assert reset.enabled
    with pytest.raises(SafetyTrip, match="drive fault"):
        insp.acknowledge_fault()
    with pytest.raises(InputError, match="stays in fault .EMCY 0x2310"):
        insp.reset_drive_fault()
    deck.cause_present = False
    insp.reset_drive_fault()
    deck.step(3)
    insp.acknowledge_fault()
    assert insp.state is State.IDLE and deck.resets == 2
    texts = [e.text for e in insp.snapshot().events]
    assert any("drive fault reset requested (EMCY 0x2310 (current))" in t for t in texts)
    assert any("drive fault reset done" in t for t in texts)
    assert not next(a for a in insp.snapshot().actions if a.name == "reset_drive_fault").enabled


# --- item 5: an overdue calibration warns or refuses; the ticket carries the date --------------------------------
class Calibrations:
    def __init__(self, rows: list[dict[str, Any]]):
        self.rows = rows

    def calibrations(self, station_id: str) -> list[dict[str, Any]]:
        return self.rows


def test_calibration_status_overdue_after_the_interval_and_refuse_policy() -> None:
    from station.calibration import CalibrationService, calibration_status

    now = datetime(2026, 12, 17, 12, 0, tzinfo=UTC)
    fresh = [
        {"kind": "zero", "recorded_at": (now - timedelta(days=3)).isoformat()},
        {"kind": "inclinometer-zero", "recorded_at": (now - timedelta(days=5)).isoformat()},
    ]
    st = calibration_status(Calibrations(fresh), "s", 30.0, "warn", now)
    assert not st.overdue and st.text() == "last calibration 2026-12-12"
    st = calibration_status(Calibrations(fresh[:1]), "s", 30.0, "warn", now)
    assert st.overdue and "inclinometer-zero never done" in st.text()
    old = calibration_status(Calibrations(fresh), "s", 30.0, "refuse", now + timedelta(days=40))
    assert old.overdue and "CALIBRATION OVERDUE: last 2026-12-12" in old.text()

    deck = FakeDeck()
    insp = make_inspection(deck, analyse=AnalysisDouble())
    svc = CalibrationService(None, None, insp, Calibrations([]), "s", interval_days=30.0, policy="refuse")
    insp.start_checks.append(svc.start_refusal)
    with pytest.raises(SequenceError, match="CALIBRATION OVERDUE"):
        insp.start("NEW1", "general", "ann")
    svc.policy = "warn"
    insp.start("NEW1", "general", "ann")


# --- item 17: the ticket an officer can act on ------------------------------------------------------------------
def test_the_ticket_carries_location_local_time_tyres_suspensions_action_software_and_calibration() -> None:
    from station import ticket as tk
    from station.inspection import ticket_data

    deck = FakeDeck()
    insp = make_inspection(deck, analyse=lambda rec: {"assessed": True, "verdict": "FAIL"})
    measured(deck, insp)
    insp.entries = GOOD
    summary = insp.result_summary() | {"verdict": "FAIL"}
    summary["analysis"] = {"threshold_g": 0.30, "interval_g": [0.28, 0.32], "limit_g": 0.35, "limit_source": "VDAM"}
    rec = insp.recording()
    extras = {
        "location": "SH1 Bombay",
        "timezone": "Pacific/Auckland",
        "last_calibration": "last calibration 2026-12-12",
    }
    text = tk.render_text(ticket_data(rec, summary, extras))
    for needle in (
        "Location   : SH1 Bombay",
        "NZDT",  # local time with its zone (December: daylight time) ...
        "UTC)",  # ... and UTC beside it
        "Tyres      : front 11R22.5",
        "tractor rear steel-multileaf @ 9072 kg/axle",
        "GROSS WEIGHT",
        "ACTION     : HOLD",
        "Calibration: last calibration 2026-12-12",
        "Officer    : ann",
    ):
        assert needle in text, needle
    assert max(len(line) for line in text.splitlines()) <= 80


# --- item 15: `station inspect` exit codes ---------------------------------------------------------------------
def test_station_inspect_exit_codes_tell_not_assessed_and_aborted_apart(monkeypatch: pytest.MonkeyPatch) -> None:
    from station.cli import inspect as cli
    from station.errors import StationError

    class FakeSession:
        def __init__(self, *a: Any, **kw: Any) -> None:
            self.recovered: list[int] = []
            self.scenario = argparse.Namespace(name="x", expected_verdict=None)
            self.inspection = argparse.Namespace(abort=lambda reason: None)

        def __enter__(self) -> FakeSession:
            return self

        def __exit__(self, *exc: object) -> None:
            pass

        def run(self, step_timeout_s: float) -> dict[str, Any]:
            if VERDICT == "timeout":
                raise StationError("timed out waiting for the tilt", "try a lower --time-scale")
            return {"inspection_id": 1, "verdict": VERDICT, "groups": [], "not_assessed": [], "ticket_path": None}

    monkeypatch.setattr(cli, "SimSession", FakeSession)
    args = argparse.Namespace(
        sim=True, auto=True, scenario="x", time_scale=None, config=None, db=None, ticket_dir=None, timeout=1, json=False
    )
    codes = {}
    for VERDICT in ("PASS", "FAIL", "REFER", "not assessed", "timeout"):  # noqa: B007 - read by FakeSession.run
        codes[VERDICT] = cli.run(args)
    assert codes == {"PASS": 0, "FAIL": 0, "REFER": 0, "not assessed": 3, "timeout": 4}
    assert "3 NOT ASSESSED" in cli.EXIT_CODES_HELP and "4 aborted" in cli.EXIT_CODES_HELP


# --- item 7: plates (tractor and trailer, normalised) and unit numbers are logged and found ---------------------
def test_plates_and_unit_numbers_are_logged_normalised_and_found_by_either_plate(tmp_path: Any) -> None:
    from station.inspection import RepositoryLog
    from station.log.repository import LogRepository
    from tui.vehicle import vehicle_details

    repo = LogRepository.open(tmp_path / "log.sqlite")
    store = RepositoryLog(repo, "station-1")
    try:
        deck = FakeDeck()
        insp = make_inspection(deck, analyse=AnalysisDouble(), log_store=store)
        details = vehicle_details({"vehicle_id": "ab 123 c", "trailer_plate": " t 4567", "units": "412, T88"})
        assert details == {"plate": "AB123C", "trailer_plate": "T4567", "tractor_unit": "412", "trailer_unit": "T88"}
        insp.start("AB123C", "general", "ann", vehicle=details)
        iid = insp.inspection_id
        assert iid is not None
        for query in ("ab123c", "AB 123 C", "t4567", "T 4567"):
            assert [s.id for s in repo.list_inspections(plate=query)] == [iid], query
        assert repo.list_inspections(plate="ZZZ999") == []
        assert repo.get_inspection(iid).vehicle == details
        assert insp.recording().inspection["trailer_plate"] == "T4567"
        insp.close()
    finally:
        store.stop()
        repo.close()


# --- item 20: `station cg` reads the CSV that `station review export --format csv` writes ----------------------
def test_station_cg_reads_a_log_export_and_asks_for_the_group(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    import math

    from station.cli import main

    lines = ["group,seq,t_s,host_time_s,theta_deg,high_front_n,high_rear_n,low_front_n,low_rear_n,direction"]
    w, zt = 100_000.0, 0.8  # rigid: H = W (cos/2 - Z/T sin)
    for i in range(400):
        up = i < 200
        th = (i if up else 399 - i) * 0.025
        c, s = math.cos(math.radians(th)), math.sin(math.radians(th))
        high = w * (0.5 * c - zt * s)
        low = w * c - high
        d = "up" if up else "down"
        lines.append(f"trailer,{i},{i * 0.1},{i},{th},{high / 2},{high / 2},{low / 2},{low / 2},{d}")
        lines.append(f"front,{i},{i * 0.1},{i},0.0,1000,1000,1000,1000,static")
    f = tmp_path / "export.csv"
    f.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert main(["cg", str(f), "--track", "2.0"]) == 2
    assert "choose one with --group NAME" in capsys.readouterr().err
    assert main(["cg", str(f), "--track", "2.0", "--group", "trailer"]) == 0
    out = capsys.readouterr().out
    assert "CG height (method vi with intercept, both passes): 1.600 m" in out  # Z = 0.8 x 2.0 m


def test_a_closed_pipe_ends_a_command_quietly(monkeypatch: pytest.MonkeyPatch) -> None:
    """`station review show 5 | head`: the reader closes the pipe; the command ends with status 0, no traceback."""
    from station.cli import catalog, main

    def run(args: Any) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(catalog, "run", run)
    monkeypatch.setattr("station.cli._silence_stdout", lambda: None)  # pytest's captured stdout stays
    assert main(["catalog", "list"]) == 0
