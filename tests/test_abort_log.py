"""An abort never makes the acquisition thread wait for the database (issue 14, the abort path): the flush of the
raw samples and the close of the record run on a thread of their own, and the samples are stored or their loss is
recorded. End to end on the simulated deck (a database another process holds locked while the deck lowers), and
on the fake deck for a flush that fails. Every wait is a predicate with a generous bound (no timing is asserted).
"""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path
from typing import Any

import pytest

from model.units import DEG
from station.log.db import LogError
from station.sequencer import State
from tests.test_faults_sim import Station, wait
from tests.test_log_recovery import _lock_by_another_process
from tests.test_sequencer import TRAILER, FakeDeck, make_inspection, tilt_group, to_ready, to_tractor_ready

pytestmark = pytest.mark.timeout(600)


def _rows(db: Path, iid: int) -> int:
    con = sqlite3.connect(db, timeout=30)
    try:
        return int(con.execute("select count(*) from raw_samples where inspection_id = ?", (iid,)).fetchone()[0])
    finally:
        con.close()


def test_an_abort_ending_at_level_goes_on_while_the_log_is_locked(tmp_path: Path, monkeypatch: Any) -> None:
    """Abort in mid-tilt; another program locks the database while the deck lowers. The abort completes at
    level and the acquisition goes on while the lock holds (before: the acquisition thread waited in the flush,
    then for the events, and the deck never reported ABORTED); once the lock is released the record is sealed
    ABORTED with every sample the station put to the log for it."""
    import station.log.db as logdb
    import station.log.writer as logwriter

    monkeypatch.setattr(logdb, "BUSY_TIMEOUT_MS", 200)
    monkeypatch.setattr(logwriter, "LOCK_RETRY_S", 1e6)  # the writer waits for the lock: no log-failure trip
    st = Station(tmp_path)
    try:
        insp = st.insp
        st.ses.store.event_lock_retry_s = 1e6  # the events wait for it too
        st.to_tilting_tractor()
        iid = insp.inspection_id
        assert iid is not None
        wait(lambda: st.deck.world.deck_angle_rad > 1.0 * DEG, "the tilt under way")
        insp.abort("the driver asked to leave")
        assert insp.state is State.ABORTING
        locker = _lock_by_another_process(st.db)
        try:
            wait(lambda: insp.state is State.ABORTED, "the abort done at level while the log is locked")
            assert abs(st.deck.world.deck_angle_rad) < 0.2 * DEG
            wait(st.drive_stopped, "the drive disabled on the level deck")
            n0 = insp.daq.counters.samples["angle"]
            wait(lambda: insp.daq.counters.samples["angle"] > n0 + 50, "the angle stream processed meanwhile")
            assert not insp.wait_record_closed(0.0)  # the close waits for the lock, on its own thread
            assert not insp.monitor.trips  # the deck stayed safe: nothing tripped
        finally:
            assert locker.stdin is not None
            locker.stdin.close()
            locker.wait(30)
            if locker.stdout is not None:
                locker.stdout.close()
        assert insp.wait_record_closed(300.0), "the aborted record was never closed"
        d = st.ses.repo.get_inspection(iid)
        assert d.summary.outcome == "ABORTED" and d.summary.seal_hash is not None
        assert "the driver asked to leave" in (d.summary.outcome_reason or "")
        assert "raw samples lost" not in (d.summary.outcome_reason or "")
        sink: Any = insp.daq.sink
        with sink._logged_lock:
            put = sum(len(v) for v in sink._logged.values()) if sink._logged_inspection == iid else -1
        assert put > 0 and _rows(st.db, iid) == put  # every sample put for it is stored
        st.ses.store.flush()
        report = st.ses.repo.verify()
        assert report.ok, [p.what for p in report.problems]
    finally:
        st.close()


class _FailingFlushSink:
    """A raw sink whose flush fails (the writer lost the last batch)."""

    context: Any = None

    def write(self, sample: Any) -> None:
        pass

    def flush(self) -> None:
        raise LogError("12 samples could not be written: database or disk is full")


class _Log:
    """An InspectionLog double that records the calls and the threads they came on."""

    def __init__(self) -> None:
        self.events: list[tuple[int, str, str]] = []
        self.closed: list[tuple[int, dict[str, Any], str]] = []

    def begin(self, meta: Any) -> int:
        return 7

    def event(self, inspection_id: int, t_s: float, kind: str, text: str) -> None:
        self.events.append((inspection_id, kind, text))

    def group(self, inspection_id: int, name: str) -> int:
        return {"front": 1, "tractor_rear": 2, "trailer": 3}.get(name, 9)

    def group_weighed(self, *a: Any) -> None:
        pass

    def group_skipped(self, *a: Any) -> None:
        pass

    def tilt_attempts(self, *a: Any) -> None:
        pass

    def close(self, inspection_id: int, recording: Any, summary: Any) -> None:
        self.closed.append((inspection_id, dict(summary), threading.current_thread().name))


def test_an_abort_whose_samples_cannot_be_flushed_records_the_loss(deck: FakeDeck) -> None:
    """The abort ends at level on the sample thread; the flush fails: the record is closed off that thread, with
    an event and the loss in its reason."""
    store = _Log()
    insp = make_inspection(deck, sink=_FailingFlushSink(), log_store=store)
    try:
        to_tractor_ready(deck, insp)
        insp.tilt()
        deck.step(80)
        insp.abort("driver asked to stop")
        assert insp.state is State.ABORTING
        deck.step_until(lambda: insp.state is State.ABORTED)
        assert insp.wait_record_closed(60.0)
        assert len(store.closed) == 1
        iid, summary, thread = store.closed[0]
        assert iid == 7 and thread.startswith("close-inspection-") and thread != threading.current_thread().name
        assert summary["outcome"] == "aborted"
        assert "driver asked to stop" in summary["reason"] and "raw samples lost" in summary["reason"]
        assert any(i == 7 and k == "log" and "database or disk is full" in t for i, k, t in store.events)
    finally:
        insp.close()


def test_a_verdict_waits_for_its_record_closed(deck: FakeDeck) -> None:
    """submit_entries (the console's thread) returns with the record closed."""
    from model.recording import OperatorEntries
    from tests.test_sequencer import AnalysisDouble

    store = _Log()
    insp = make_inspection(deck, analyse=AnalysisDouble(), log_store=store)
    try:
        to_tractor_ready(deck, insp)
        tilt_group(deck, insp)
        insp.next_group()
        to_ready(deck, insp, TRAILER)
        tilt_group(deck, insp)
        insp.next_group()
        insp.submit_entries(OperatorEntries(tyres={"tractor_rear": "11R22.5"}, front_axle_capacity_kg=5400))
        assert insp.state is State.DONE and len(store.closed) == 1 and store.closed[0][1]["outcome"] == "done"
    finally:
        insp.close()


@pytest.fixture
def deck() -> FakeDeck:
    return FakeDeck()
