"""Events the log could not take (disk full, database locked beyond the bound): kept, then written late.

An event that cannot be inserted is kept in memory and appended to a fallback file beside the SQLite log
(``<log file>.pending-events.jsonl``, one JSON object a line, owner and group only). A full disk usually refuses
the fallback file too: the event is then held in memory only, and lost if the station stops before the log is
writable again. The kept events are written, in order and with their original time, as soon as the log takes
writes again (the next event, the station reopening the log, the next start); the file is removed once all are in.
The replay is idempotent: a kept event is identified by its kind, wall time and text, and the log refuses one it
holds already (``LogRepository.has_event``), so a crash in the middle of the replay writes none twice at the next
start. Only an SQLite log file has a fallback file; the events kept for another database (PostgreSQL) are held
in memory only, and lost if the station stops before that database takes writes again.
docs/log.md: "Events the log could not take".
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SUFFIX = ".pending-events.jsonl"


@dataclass(frozen=True)
class PendingEvent:
    """One event as the station meant to log it: inspection id, data time (s), kind, text, wall time (aware)."""

    inspection_id: int | None
    t_s: float | None
    kind: str
    text: str
    at: datetime

    def to_json(self) -> str:
        d = {"inspection_id": self.inspection_id, "t_s": self.t_s, "kind": self.kind, "text": self.text}
        return json.dumps({**d, "at": self.at.isoformat()}, allow_nan=False)

    @staticmethod
    def from_json(line: str) -> PendingEvent:
        d = json.loads(line)
        iid, t = d.get("inspection_id"), d.get("t_s")
        return PendingEvent(
            None if iid is None else int(iid),
            None if t is None else float(t),
            str(d["kind"]),
            str(d["text"]),
            datetime.fromisoformat(str(d["at"])),
        )


def fallback_path(database: str | None) -> Path | None:
    """The fallback file of an SQLite log file (None: in memory or another database)."""
    if not database or database == ":memory:":
        return None
    return Path(database + SUFFIX)


class PendingEvents:
    """The events kept while the log fails, oldest first; thread-safe. ``path``: the fallback file (None: memory
    only). Events a previous run left in the file are loaded at construction."""

    def __init__(self, path: Path | None):
        self.path = path
        self._lock = threading.Lock()
        self._events: list[PendingEvent] = []
        self.file_failed = False  # the fallback file could not be written (a full disk): memory only
        self.written_late = 0
        if path is not None and path.exists():
            self._events = self._load(path)

    def __len__(self) -> int:
        with self._lock:
            return len(self._events)

    def events(self) -> list[PendingEvent]:
        with self._lock:
            return list(self._events)

    def keep(self, ev: PendingEvent, why: str) -> None:
        """Keep ``ev`` (the log refused it for ``why``): in memory, and appended to the fallback file."""
        with self._lock:
            first = not self._events
            self._events.append(ev)
            on_file = self._append(ev)
        if first:
            no_file = "" if self.path else ": no fallback file for this database"
            where = (
                f"in memory and in {self.path}" if on_file else f"in memory only (lost if the station stops{no_file})"
            )
            log.error("event not logged (%s): kept %s until the log takes writes again", why, where)

    def write(self, insert: Callable[[PendingEvent], Any], is_retryable: Callable[[BaseException], bool]) -> str | None:
        """Insert the kept events in order with ``insert``; stop at the first that fails with an error
        ``is_retryable`` (the log still fails): its reason, or None once all are in (the fallback file removed).
        ``insert`` must skip an event the log holds already: the file keeps them all until the end."""
        with self._lock:
            while self._events:
                try:
                    insert(self._events[0])
                except Exception as exc:
                    if not is_retryable(exc):
                        raise
                    return str(getattr(exc, "orig", None) or exc).splitlines()[0]
                self._events.pop(0)
                self.written_late += 1
            self._remove_file()
            self.file_failed = False
        return None

    # --- the fallback file ------------------------------------------------------------------------
    def _append(self, ev: PendingEvent) -> bool:
        if self.path is None:
            return False
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o640)
            try:
                os.write(fd, (ev.to_json() + "\n").encode())
                os.fsync(fd)
            finally:
                os.close(fd)
        except (OSError, ValueError) as exc:
            if not self.file_failed:
                log.error("the fallback event file %s cannot be written either (%s): kept in memory", self.path, exc)
            self.file_failed = True
            return False
        return True

    def _remove_file(self) -> None:
        if self.path is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        except OSError as exc:  # replayed at the next start: the log refuses the events it holds already
            log.error("the fallback event file %s could not be removed: %s", self.path, exc)

    @staticmethod
    def _load(path: Path) -> list[PendingEvent]:
        out: list[PendingEvent] = []
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            log.error("the fallback event file %s cannot be read: %s", path, exc)
            return out
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                out.append(PendingEvent.from_json(line))
            except (ValueError, KeyError, TypeError) as exc:  # a line cut by a full disk or a crash
                log.error("%s line %d is not an event (%s): skipped", path, n, exc)
        if out:
            log.warning("%d event(s) a previous run could not log are in %s: written now", len(out), path)
        return out
