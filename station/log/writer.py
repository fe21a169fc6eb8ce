"""The raw-sample writer: the hot path from acquisition to the log.

Samples are queued by the acquisition thread (``put`` never touches the database) and written by the writer's
own thread in batches: one core ``executemany`` INSERT in one transaction per batch, every ``batch_size``
samples or every ``flush_interval_s``, whichever comes first. A crash therefore loses at most the batch being
collected. ``flush()`` blocks until everything queued so far is committed; ``close()`` flushes and stops. A writer that
failed (the database locked beyond the bound, the disk full) takes no more samples until ``reopen()`` gives it a
new thread and queue, once the database is writable again (station.inspection.Inspection.recover_log).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import Engine, Table, insert
from sqlalchemy.exc import SQLAlchemyError

from .db import LogError
from .models import SAMPLE_DIRECTIONS, RawSample

log = logging.getLogger(__name__)

DEFAULT_BATCH_SIZE = 500
DEFAULT_FLUSH_INTERVAL_S = 0.25
LOCK_RETRY_S = 10.0  # a locked database is retried this long (host s) before the writer fails
LOCK_RETRY_PAUSE_S = 0.1


def is_locked(text: str) -> bool:
    """An SQLite lock (another connection holds the database): worth retrying."""
    return "locked" in text or "busy" in text


@dataclass(frozen=True, slots=True)
class Sample:
    """One sample on the station's timebase. Loads in N, angle in deg, times in s."""

    inspection_id: int
    group_id: int
    seq: int
    t_s: float  # device timebase
    host_time_s: float  # host receive time
    theta_deg: float
    high_front_n: float
    high_rear_n: float
    low_front_n: float
    low_rear_n: float
    direction: str  # up | down | hold | static


_FIELDS = Sample.__slots__


class _Flush:
    __slots__ = ("done",)

    def __init__(self) -> None:
        self.done = threading.Event()


_STOP = object()


class SampleWriter:
    """Batched writer of raw samples on its own thread. Use as a context manager or call close()."""

    def __init__(
        self,
        engine: Engine,
        *,
        batch_size: int = DEFAULT_BATCH_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        name: str = "sample-writer",
    ):
        if batch_size < 1:
            raise LogError(f"sample writer: batch_size must be >= 1, got {batch_size}")
        if not flush_interval_s > 0:
            raise LogError(f"sample writer: flush_interval_s must be > 0 s, got {flush_interval_s}")
        self._engine = engine
        self._batch_size = batch_size
        self._interval_s = flush_interval_s
        self._q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self.rows_written = 0
        self.lock_retries = 0
        self.batches_written = 0
        self.reopened = 0  # how often a failed writer was reopened
        self._name = name
        self._stmt = insert(cast(Table, RawSample.__table__))
        self._thread = self._start(self._q)

    # --- producer side -------------------------------------------------------------------
    def put(self, sample: Sample) -> None:
        """Queue one sample (never blocks on the database). Raises LogError if the writer has failed."""
        if self._error is not None:
            raise self._failure()
        if self._closed:
            raise LogError("sample writer is closed; samples can no longer be logged")
        if sample.direction not in SAMPLE_DIRECTIONS:
            raise LogError(
                f"sample {sample.seq}: direction must be one of {', '.join(SAMPLE_DIRECTIONS)}, "
                f"got {sample.direction!r}"
            )
        self._q.put(sample)

    def flush(self, timeout_s: float = 10.0) -> None:
        """Block until every sample queued before this call is committed."""
        if self._closed:
            if self._error is not None:
                raise self._failure()
            return
        marker = _Flush()
        self._q.put(marker)
        if not marker.done.wait(timeout_s):
            raise LogError(f"sample writer: flush did not finish within {timeout_s:g} s", "the database may be locked")
        if self._error is not None:
            raise self._failure()

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, then stop the thread. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._q.put(_STOP)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error("sample writer thread did not stop within %.1f s", timeout_s)
        if self._error is not None:
            raise self._failure()

    def reopen(self, timeout_s: float = 10.0) -> bool:
        """Give a failed writer a new thread and queue (the caller has checked the database is writable again);
        the samples it could not write stay lost. False when it had not failed. LogError when it is closed or its
        failed thread does not stop."""
        if self._error is None:
            return False
        if self._closed:
            raise LogError("sample writer is closed; it cannot be reopened")
        old_q, old_thread = self._q, self._thread
        old_q.put(_STOP)  # a failed thread writes nothing more: it only drains its queue and stops
        old_thread.join(timeout_s)
        if old_thread.is_alive():
            raise LogError(f"the failed sample writer did not stop within {timeout_s:g} s", "restart the station")
        self._q = queue.SimpleQueue()  # before the error is cleared: a put that sees no error queues here
        self._error = None
        self.reopened += 1
        self._thread = self._start(self._q)
        return True

    def _start(self, q: queue.SimpleQueue[Any]) -> threading.Thread:
        t = threading.Thread(target=self._run, args=(q,), name=self._name, daemon=True)
        t.start()
        return t

    @property
    def error(self) -> BaseException | None:
        return self._error

    @property
    def engine(self) -> Engine:
        return self._engine

    def __enter__(self) -> SampleWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _failure(self) -> LogError:
        return LogError(
            f"the raw-sample log failed: {self._error}",
            "samples are no longer being recorded; stop the inspection and check the database",
        )

    # --- writer thread -------------------------------------------------------------------
    def _run(self, q: queue.SimpleQueue[Any]) -> None:
        batch: list[dict[str, Any]] = []
        waiting: list[_Flush] = []
        deadline = time.monotonic() + self._interval_s
        stop = False
        while not stop:
            timeout = max(0.0, deadline - time.monotonic())
            try:
                item = q.get(timeout=timeout)
            except queue.Empty:
                item = None
            if isinstance(item, Sample):
                batch.append({f: getattr(item, f) for f in _FIELDS})
                # drain what is already queued without waking up per sample
                while len(batch) < self._batch_size:
                    try:
                        item = q.get_nowait()
                    except queue.Empty:
                        item = None
                        break
                    if not isinstance(item, Sample):
                        break
                    batch.append({f: getattr(item, f) for f in _FIELDS})
                    item = None
            if isinstance(item, _Flush):
                waiting.append(item)
            elif item is _STOP:
                stop = True
            due = time.monotonic() >= deadline
            if batch and (len(batch) >= self._batch_size or due or waiting or stop):
                self._write(batch)
                batch = []
            if due or not batch:
                deadline = time.monotonic() + self._interval_s
            for w in waiting:
                w.done.set()
            waiting.clear()

    def _write(self, rows: list[dict[str, Any]]) -> None:
        if self._error is not None:
            return
        # a database another process holds locked is retried for a bounded time (each try already waits the
        # connection's busy timeout); anything else, or a lock that outlasts the bound, fails the writer
        give_up = time.monotonic() + LOCK_RETRY_S
        while True:
            try:
                with self._engine.begin() as conn:
                    conn.execute(self._stmt, rows)
                break
            except SQLAlchemyError as exc:
                orig = getattr(exc, "orig", None)
                text = str(orig or exc).splitlines()[0]
                if is_locked(text) and time.monotonic() < give_up:
                    self.lock_retries += 1
                    log.warning("raw-sample log locked (%s): retrying", text)
                    time.sleep(LOCK_RETRY_PAUSE_S)
                    continue
                self._error = LogError(f"{len(rows)} samples could not be written: {text}")
                log.error("raw-sample batch of %d rows lost: %s", len(rows), exc)
                return
        self.rows_written += len(rows)
        self.batches_written += 1
