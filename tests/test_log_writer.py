"""The raw-sample writer: batching, flushing, failures, and a SIGKILL in the middle of a stream."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import text

from station.log.db import LogError
from station.log.repository import LogRepository
from station.log.writer import Sample, SampleWriter

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def repo(tmp_path: Path) -> Iterator[LogRepository]:
    r = LogRepository.open(tmp_path / "log.db")
    yield r
    r.close()


@pytest.fixture
def ids(repo: LogRepository) -> tuple[int, int]:
    iid = repo.create_inspection("ST-01", operator="x")
    return iid, repo.add_group(iid, "trailer")


def _sample(iid: int, gid: int, i: int, direction: str = "up") -> Sample:
    return Sample(iid, gid, i, i * 0.01, 1000.0 + i * 0.01, i * 1e-3, 1.0 * i, 2.0 * i, 3.0 * i, 4.0 * i, direction)


def _rows(repo: LogRepository) -> list[tuple[int, float]]:
    with repo.engine.connect() as c:
        return [(r[0], r[1]) for r in c.execute(text("SELECT seq, low_rear_n FROM raw_samples ORDER BY id"))]


def _wait_for(pred, limit_s: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_every_sample_is_written_in_order_in_batches(repo: LogRepository, ids: tuple[int, int]) -> None:
    iid, gid = ids
    with SampleWriter(repo.engine, batch_size=100, flush_interval_s=5.0) as w:
        for i in range(1050):
            w.put(_sample(iid, gid, i))
        w.flush()
        assert w.rows_written == 1050
        assert w.batches_written >= 11  # never more than batch_size rows per transaction
    rows = _rows(repo)
    assert [r[0] for r in rows] == list(range(1050))
    assert rows[7][1] == pytest.approx(28.0)


def test_a_partial_batch_is_written_after_the_flush_interval(repo: LogRepository, ids: tuple[int, int]) -> None:
    iid, gid = ids
    with SampleWriter(repo.engine, batch_size=10_000, flush_interval_s=0.05) as w:
        for i in range(5):
            w.put(_sample(iid, gid, i))
        assert _wait_for(lambda: len(_rows(repo)) == 5)


def test_samples_from_several_threads_all_arrive(repo: LogRepository, ids: tuple[int, int]) -> None:
    iid, gid = ids
    with SampleWriter(repo.engine, batch_size=37) as w:

        def produce(k: int) -> None:
            for i in range(200):
                w.put(_sample(iid, gid, k * 1000 + i))

        threads = [threading.Thread(target=produce, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert sorted(r[0] for r in _rows(repo)) == sorted(k * 1000 + i for k in range(4) for i in range(200))


def test_bad_direction_is_refused_at_put(repo: LogRepository, ids: tuple[int, int]) -> None:
    with SampleWriter(repo.engine) as w, pytest.raises(LogError, match="direction"):
        w.put(_sample(*ids, 0, direction="sideways"))


def test_a_failed_batch_is_reported_not_swallowed(repo: LogRepository, ids: tuple[int, int]) -> None:
    iid, _ = ids
    w = SampleWriter(repo.engine, batch_size=10)
    w.put(_sample(iid, 9999, 0))  # no such group: the foreign key refuses the batch
    with pytest.raises(LogError, match="could not be written") as exc:
        w.flush()
    assert "no longer being recorded" in exc.value.user_message
    with pytest.raises(LogError):
        w.put(_sample(iid, 9999, 1))
    with pytest.raises(LogError):
        w.close()
    w.close()  # idempotent


def test_a_failed_writer_is_reopened_and_writes_again(repo: LogRepository, ids: tuple[int, int]) -> None:
    """A failed batch stays lost; after reopen() the writer takes samples again, on a new thread."""
    iid, gid = ids
    w = SampleWriter(repo.engine, batch_size=10)
    assert not w.reopen()  # nothing to reopen
    w.put(_sample(iid, 9999, 0))
    with pytest.raises(LogError):
        w.flush()
    assert w.reopen() and w.error is None and w.reopened == 1
    for i in range(1, 26):
        w.put(_sample(iid, gid, i))
    w.flush()
    w.close()
    assert [s for s, _ in _rows(repo)] == list(range(1, 26))
    with pytest.raises(LogError, match="closed"):
        w.put(_sample(iid, gid, 99))


def test_kept_events_survive_in_the_fallback_file_and_go_in_with_their_time(tmp_path: Path) -> None:
    """PendingEvents: kept in memory and in the file; a new instance (the next start) loads them, a cut line is
    skipped; written in order with their original time, then the file is removed."""
    from datetime import UTC, datetime

    from station.log.pending import PendingEvent, PendingEvents, fallback_path

    path = fallback_path(str(tmp_path / "log.db"))
    assert path is not None and fallback_path(":memory:") is None
    p = PendingEvents(path)
    at = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    p.keep(PendingEvent(7, 1.5, "trip", "the log cannot take samples", at), "database or disk is full")
    p.keep(PendingEvent(None, None, "info", "second", at), "database or disk is full")
    with path.open("a") as f:
        f.write('{"inspection_id": 7, "kind": "tr')  # a line a full disk cut short
    assert path.stat().st_mode & 0o007 == 0  # owner and group only
    again = PendingEvents(path)
    assert [e.text for e in again.events()] == ["the log cannot take samples", "second"]
    got: list[PendingEvent] = []

    def refuse(ev: PendingEvent) -> None:
        raise OSError("disk full")

    assert again.write(refuse, lambda exc: isinstance(exc, OSError)) == "disk full" and len(again) == 2
    assert again.write(got.append, lambda exc: False) is None
    assert got[0].at == at and got[0].t_s == 1.5 and got[0].inspection_id == 7 and not path.exists()


def test_put_after_close_is_refused(repo: LogRepository, ids: tuple[int, int]) -> None:
    w = SampleWriter(repo.engine)
    w.close()
    with pytest.raises(LogError, match="closed"):
        w.put(_sample(*ids, 0))


def test_bad_settings_are_refused(repo: LogRepository) -> None:
    with pytest.raises(LogError, match="batch_size"):
        SampleWriter(repo.engine, batch_size=0)


CHILD = r"""
import sys
from station.log.repository import LogRepository
from station.log.writer import Sample, SampleWriter
repo = LogRepository.open(sys.argv[1])
iid = repo.create_inspection("ST-01", operator="crash test")
gid = repo.add_group(iid, "trailer")
w = SampleWriter(repo.engine, batch_size=50, flush_interval_s=60.0)
i = 0
while True:
    w.put(Sample(iid, gid, i, i * 0.01, 0.0, 0.001 * i, 1.0, 2.0, 3.0, 4.0, "up"))
    i += 1
    if i % 50 == 0:
        w.flush()
        print("flushed", i, flush=True)
"""


def test_sigkill_mid_stream_leaves_a_consistent_log_with_every_flushed_batch(tmp_path: Path) -> None:
    db = tmp_path / "crash.db"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(db)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        last = 0
        for line in proc.stdout:
            last = int(line.split()[1])
            if last >= 2000:
                break
        assert last >= 2000, "the writer process ended before it was killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    repo = LogRepository.open(db)  # the station's start-up: upgrade() on the crashed file
    try:
        with repo.engine.connect() as c:
            assert c.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
            seqs = [r[0] for r in c.execute(text("SELECT seq FROM raw_samples ORDER BY id"))]
        assert len(seqs) >= last  # everything reported flushed is there
        assert seqs == list(range(len(seqs)))  # nothing missing in between
        assert len(seqs) % 50 == 0  # batches are all or nothing
        assert repo.open_inspections() == [1]  # the inspection is left open for the recovery step
    finally:
        repo.close()
