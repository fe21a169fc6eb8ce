"""One writer per log file: an exclusive lock on ``<log file>.lock`` held while a station program writes.

``flock`` locks go with the process: a killed station leaves no stale lock. Within one process the lock is
shared (the console's threads and its review screen write through one repository). Readers (review, verify-log)
take no lock. Databases other than SQLite files are not locked here (docs/log.md).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import threading
from datetime import UTC, datetime
from pathlib import Path

from .db import LogError

LOCK_SUFFIX = ".lock"
_held: dict[str, list[int]] = {}  # real path -> [fd, users]
_guard = threading.Lock()


class LogBusyError(LogError):
    """Another process writes this log."""


def lock_path_for(db_path: str | os.PathLike[str]) -> Path:
    p = Path(db_path)
    return p.with_name(p.name + LOCK_SUFFIX)


class WriterLock:
    """The writer lock of one log file; ``release()`` (or close of the repository) gives it back."""

    def __init__(self, db_path: str | os.PathLike[str]):
        self.path = lock_path_for(db_path)
        self.key = os.path.realpath(self.path)
        self._released = False
        with _guard:
            held = _held.get(self.key)
            if held is not None:
                held[1] += 1
                return
            fd = self._acquire()
            _held[self.key] = [fd, 1]

    def _acquire(self) -> int:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o640)
        except OSError as exc:
            raise LogError(
                f"cannot create the log's lock file {self.path}: {exc.strerror}",
                "check the data directory's owner and permissions",
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            with contextlib.suppress(OSError):
                holder = os.pread(fd, 400, 0).decode("utf-8", "replace").strip()
            os.close(fd)
            raise LogBusyError(
                f"the station log is already being written by another station program ({holder or 'unknown'})",
                "one program writes a log at a time: close the other console or inspection first; "
                "`station review list|show|export` and `station verify-log` only read and can run beside it",
            ) from None
        info = f"pid {os.getpid()}, since {datetime.now(UTC).isoformat(timespec='seconds')}: {' '.join(sys.argv)[:200]}"
        os.ftruncate(fd, 0)
        os.pwrite(fd, (info + "\n").encode("utf-8"), 0)
        return fd

    def release(self) -> None:
        if self._released:
            return
        self._released = True
        with _guard:
            held = _held.get(self.key)
            if held is None:
                return
            held[1] -= 1
            if held[1] == 0:
                del _held[self.key]
                try:
                    fcntl.flock(held[0], fcntl.LOCK_UN)
                finally:
                    os.close(held[0])
