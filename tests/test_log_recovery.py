"""A failed raw-sample log comes back without a restart (issue 14, the log items): end to end on the simulated deck.

One simulated station for the module, three inspections in order, each test going on from where the one before
left the deck:
1. another process holds the database locked mid-tilt: trip, the deck lowered and stopped; acknowledging is refused
   while the lock holds; once it is released the acknowledgement reopens the log (an event says so), the inspection
   whose samples were lost cannot tilt again and its ticket is NOT ASSESSED with the reason;
2. the disk fills mid-tilt (a 64 MB tmpfs filled by another file when this host lets the test mount one: a real
   ENOSPC; else SQLite's page limit on every connection): trip, the trip's event cannot be inserted and is kept;
   once the disk has room the acknowledgement writes it with its original time, reopens the log, the chain verifies;
3. the next inspection runs to its verdict with its samples in the log.
Every wait is a predicate with a generous bound (no timing is asserted).
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest

from model.units import DEG
from model.verdict import Verdict
from station.errors import SafetyTrip, SequenceError
from station.sequencer import State
from tests.test_faults_sim import TILT_DEG, Station, retry, wait

# one worker runs the whole module (make test: --dist loadgroup): its tests share one station
pytestmark = [pytest.mark.timeout(900), pytest.mark.xdist_group("test_log_recovery")]
TILT_RATE_DEG_S = 0.1  # slow, so a log failure (bounded lock retry, then the trip) lands in mid-tilt


class Disk:
    """The log's file system. A 64 MB tmpfs when this host lets the test mount one: ``fill`` writes a ballast file
    until ENOSPC (after emptying the WAL, so the next commit must grow it). Otherwise every connection of the
    station's engine gets SQLite's page limit at its current size (SQLITE_FULL, no root needed)."""

    def __init__(self, where: Path):
        where.mkdir()
        self.dir = where
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=64m,mode=0700", "tmpfs", str(where)], check=False, capture_output=True
        )
        self.real = done.returncode == 0
        self.full = False
        self._pages = 0
        self._engine: Any = None

    def fill(self, engine: Any, db: Path) -> None:
        if self.real:
            con = sqlite3.connect(db, timeout=10)
            try:
                for _ in range(200):  # the writer commits every quarter second: retry until the WAL is empty
                    busy, _frames, _done = con.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
                    if not busy:
                        break
            finally:
                con.close()
            fd = os.open(self.dir / "ballast", os.O_WRONLY | os.O_CREAT, 0o600)
            try:
                for size in (1 << 20, 4096, 1):
                    try:
                        while os.write(fd, b"\0" * size):
                            pass
                    except OSError:
                        pass  # ENOSPC: next, the smaller pieces
            finally:
                os.close(fd)
        else:
            from sqlalchemy import event

            with engine.connect() as conn:
                self._pages = int(conn.exec_driver_sql("PRAGMA page_count").scalar() or 0)
            if self._engine is None:
                event.listen(engine, "checkout", self._limit)
                self._engine = engine
        self.full = True

    def _limit(self, dbapi_conn: Any, record: Any, proxy: Any) -> None:
        dbapi_conn.execute(f"PRAGMA max_page_count = {self._pages + 1 if self.full else 1 << 30}")

    def free(self) -> None:
        self.full = False
        if self.real:
            (self.dir / "ballast").unlink(missing_ok=True)

    def close(self) -> None:
        if self.real:
            subprocess.run(["umount", "-l", str(self.dir)], check=False, capture_output=True)


class Inspections(Station):
    """test_faults_sim's station, for one inspection after another."""

    def begin(self) -> None:
        insp = self.insp
        wait(lambda: insp.started_up and insp.state in (State.IDLE, State.DONE, State.ABORTED), "the deck free")
        insp.start("SIM-LOG", "general", "test")


class Rig:
    def __init__(self, tmp: Path):
        self.disk = Disk(tmp / "data")
        self.st = Inspections(self.disk.dir, tilt_rate_deg_s=TILT_RATE_DEG_S)
        self.x0_m = float(self.st.ses.mover.vehicle.x_front_m)

    def close(self) -> None:
        try:
            self.st.close()
        finally:
            self.disk.close()

    def vehicle_back(self) -> None:
        """The vehicle reverses off the scale to where it started (the next inspection is of it again)."""
        v = self.st.ses.mover.vehicle
        v.stop()
        v.x_front_m = self.x0_m
        wait(lambda: self.st.insp.guard_may_start() is None, f"a free deck ({self.st.insp.guard_may_start()})")

    def events(self) -> list[tuple[int | None, str, str, datetime]]:
        self.st.ses.store.flush()
        con = sqlite3.connect(self.st.db, timeout=10)
        try:
            rows = con.execute("select inspection_id, kind, message, at from events order by id").fetchall()
        finally:
            con.close()
        return [(i, k, m, datetime.fromisoformat(a)) for i, k, m, a in rows]

    def samples(self, inspection_id: int) -> int:
        con = sqlite3.connect(self.st.db, timeout=10)
        try:
            return int(
                con.execute("select count(*) from raw_samples where inspection_id = ?", (inspection_id,)).fetchone()[0]
            )
        finally:
            con.close()

    def tripped_on_the_log(self) -> None:
        """The trip's truth: the log-failure cause, the deck stopped in mid-tilt and lowered, the drive stopped."""
        st, insp = self.st, self.st.insp
        wait(lambda: insp.monitor.latched is not None and insp.state is State.TRIPPED, "the trip")
        trip = insp.monitor.latched
        assert trip is not None and trip.cause.value == "the log cannot take samples", trip
        st.level_after_trip()  # lowered to level, the drive stopped there
        assert st.max_angle_rad < TILT_DEG * DEG  # stopped in mid-tilt
        g = insp.group
        assert g is not None and g.tilt is None  # nothing measured from samples the log does not hold
        assert insp.daq.sink_not_ready() is not None  # no new tilt may start


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    import station.log.db as logdb

    mp = pytest.MonkeyPatch()
    mp.setattr(logdb, "BUSY_TIMEOUT_MS", 200)  # the station's engine waits 0.2 s for a lock before each retry
    r = Rig(tmp_path_factory.mktemp("log-recovery"))
    try:
        yield r
    finally:
        r.close()
        mp.undo()


def _lock_by_another_process(db: Path) -> subprocess.Popen[str]:
    """Another program takes the database's write lock and holds it until its stdin closes."""
    code = textwrap.dedent(
        f"""
        import sqlite3, sys
        con = sqlite3.connect({str(db)!r}, timeout=30, isolation_level=None)
        con.execute("BEGIN IMMEDIATE")
        print("locked", flush=True)
        sys.stdin.read()
        con.execute("ROLLBACK")
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "locked"
    return p


def test_a_locked_log_trips_then_recovers_without_a_restart(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    import station.log.writer as logwriter

    st, insp = rig.st, rig.st.insp
    st.to_tilting_tractor()
    first = insp.inspection_id
    assert first is not None
    wait(lambda: st.deck.world.deck_angle_rad > 0.3 * DEG, "the tilt under way")
    # the writer's bound on a locked database, short for this fault only (a seal elsewhere in the test holds the
    # lock for longer than this on a busy machine)
    monkeypatch.setattr(logwriter, "LOCK_RETRY_S", 0.5)
    locker = _lock_by_another_process(st.db)
    try:
        rig.tripped_on_the_log()
        assert st.ses.writer.lock_retries > 0  # retried for its bound before it failed
        with pytest.raises(SafetyTrip, match="log cannot take samples yet"):
            insp.acknowledge_fault()  # still locked: the trip stays
        assert insp.monitor.latched is not None
    finally:
        assert locker.stdin is not None
        locker.stdin.close()
        locker.wait(30)
        if locker.stdout is not None:
            locker.stdout.close()
        monkeypatch.undo()
    retry(insp.acknowledge_fault, "acknowledge once the lock is released")
    assert insp.monitor.latched is None and insp.daq.log_error == "" and st.ses.writer.reopened == 1
    texts = [(k, m) for i, k, m, _ in rig.events() if i == first]
    assert any(k == "trip" and "log cannot take samples" in m for k, m in texts), texts
    assert any(k == "log" and "recovered" in m and "gets no verdict" in m for k, m in texts), texts
    # the inspection that lost samples gets no verdict: no new tilt, and its ticket says why
    wait(lambda: insp.state is State.READY, "standstill after the acknowledgement")
    why = insp.guard_tilt_allowed()
    assert why is not None and "lost samples" in why, why
    with pytest.raises(SequenceError, match="lost samples"):
        insp.tilt()
    insp.skip_group("the log failed during its tilt")
    insp.skip_group("the log failed during the tractor's tilt")
    from model.recording import OperatorEntries

    insp.submit_entries(OperatorEntries())
    wait(lambda: insp.state is State.DONE, "the ticket")
    assert insp.verdict is Verdict.NOT_ASSESSED
    assert insp.ticket_path is not None
    ticket = Path(insp.ticket_path).read_text()
    assert "NOT ASSESSED" in ticket and "log" in ticket and "lost samples" in ticket, ticket
    d = st.ses.repo.get_inspection(first)
    assert d.summary.seal_hash is not None and d.summary.outcome == "NOT_ASSESSED"


def test_a_full_disk_keeps_the_trip_event_and_writes_it_once_there_is_room(rig: Rig) -> None:
    st, insp, store = rig.st, rig.st.insp, rig.st.ses.store
    rig.vehicle_back()
    st.to_tilting_tractor()
    second = insp.inspection_id
    wait(lambda: st.deck.world.deck_angle_rad > 0.3 * DEG, "the tilt under way")
    rig.disk.fill(st.ses.repo.engine, st.db)
    try:
        rig.tripped_on_the_log()
        assert "full" in insp.monitor.trips[-1].detail, insp.monitor.trips[-1]

        def trip_event() -> Any:
            return next((e for e in store.pending.events() if e.kind == "trip"), None)

        if rig.disk.real:  # every commit must grow the emptied WAL: the trip's event cannot go in
            wait(lambda: trip_event() is not None, "the trip event kept")
            assert not any(k == "trip" and i == second for i, k, _, _ in rig.events())  # not in the log
            assert store.pending.file_failed  # a full disk refuses the fallback file too: held in memory
        else:  # the page limit lets a row into a page with room: the event is kept, or it went in
            store.flush()
            if trip_event() is not None:
                assert "log cannot take samples" in store.pending.path.read_text()
        kept = trip_event()
        with pytest.raises(SafetyTrip, match="log cannot take samples yet"):
            insp.acknowledge_fault()
    finally:
        rig.disk.free()
    retry(insp.acknowledge_fault, "acknowledge once the disk has room")
    assert insp.monitor.latched is None and insp.daq.log_error == ""
    assert len(store.pending) == 0 and not store.pending.path.exists()
    events = rig.events()
    trip = [e for e in events if e[1] == "trip" and "log cannot take samples" in e[2] and e[0] == second]
    assert len(trip) == 1, trip  # in the log once
    if kept is not None:  # written late, with its original time
        assert "logged late" in trip[0][2] and trip[0][3] == kept.at.replace(tzinfo=None), (trip, kept)
    recovered = [e for e in events if e[1] == "log" and "recovered" in e[2] and e[0] == second]
    assert recovered and recovered[0][3] >= trip[0][3]
    insp.abort("the log failed during the tilt")
    wait(lambda: insp.state is State.ABORTED, "the abort")
    assert insp.verdict is None
    assert insp.wait_record_closed(300.0)  # the record is closed off the acquisition thread
    st.ses.store.flush()  # the abort's events are in
    report = st.ses.repo.verify()
    assert report.ok, [p.what for p in report.problems]


def test_the_next_inspection_after_a_recovery_is_logged_and_gets_its_verdict(rig: Rig) -> None:
    st, insp = rig.st, rig.st.insp
    rig.vehicle_back()
    summary = st.ses.run(step_timeout_s=300.0)
    assert summary["verdict"] in ("PASS", "FAIL", "REFER"), summary.get("not_assessed")
    third = summary["inspection_id"]
    assert rig.samples(third) > 0
    assert insp.monitor.trips[-1].cause.value == "the log cannot take samples"  # no trip since the recovery
    assert st.ses.repo.get_inspection(third).summary.seal_hash is not None
    st.ses.store.flush()
    report = st.ses.repo.verify()
    assert report.ok, [p.what for p in report.problems]
