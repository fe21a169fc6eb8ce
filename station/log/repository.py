"""Typed access to the station log for the sequencer, review and the console.

Every method runs in its own short transaction. A sealed inspection is read-only: changing it raises LogError.
Loads in N, lengths in m, times as aware UTC datetimes (naive ones are taken as UTC).
"""

from __future__ import annotations

import logging
import os
import shutil
import sqlite3
import tempfile
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import ColumnElement, Engine, create_engine, event, func, insert, or_, select
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from model.recording import GROUP_NAMES, AxleGeometry, GroupRecord, OperatorEntries, Recording, TiltSamples

from . import seal as sealing
from . import signing
from .anchor import AnchorFile, anchor_path_for
from .db import (
    BUSY_TIMEOUT_MS,
    LogError,
    UnknownInspectionError,
    check_station_database,
    make_engine,
    resolve_url,
    session_factory,
    sqlite_path,
)
from .lock import WriterLock
from .models import (
    SAMPLE_DIRECTIONS,
    AxleGroup,
    Calibration,
    CalibrationKind,
    Entries,
    Event,
    Inspection,
    Outcome,
    Print,
    RawSample,
    Result,
    Seal,
    Station,
    Ticket,
    utcnow,
)

log = logging.getLogger(__name__)
T = TypeVar("T")

DB_FILE_MODE = 0o640  # owner writes, the station's group reads, others nothing
SEAL_RETRIES = 5
TILT_DIRECTIONS = ("up", "down", "hold")
_SEAL_LOCKS: dict[str, threading.RLock] = {}
_SEAL_LOCKS_GUARD = threading.Lock()
SAMPLE_COLUMNS = (
    "seq",
    "t_s",
    "host_time_s",
    "theta_deg",
    "high_front_n",
    "high_rear_n",
    "low_front_n",
    "low_rear_n",
    "direction",
)


@dataclass(frozen=True)
class InspectionSummary:
    id: int
    station_id: str
    started_at: datetime
    closed_at: datetime | None
    operator: str
    vehicle_id: str
    plate: str | None
    permit: str | None
    vehicle_class: str
    state: str
    outcome: str | None
    outcome_reason: str | None
    seal_hash: str | None

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["started_at"] = self.started_at.isoformat()
        d["closed_at"] = None if self.closed_at is None else self.closed_at.isoformat()
        return d


@dataclass(frozen=True)
class GroupInfo:
    id: int
    name: str
    axles: tuple[AxleGeometry, ...]
    zero_high_n: float | None
    zero_low_n: float | None
    skipped_reason: str | None
    sample_count: int


@dataclass(frozen=True)
class EventInfo:
    id: int
    at: datetime
    t_s: float | None
    kind: str
    severity: str
    message: str
    cause: str | None
    state: str | None


@dataclass(frozen=True)
class ResultInfo:
    id: int
    created_at: datetime
    analysis: dict[str, Any]
    software_version: str
    config_hash: str


@dataclass(frozen=True)
class TicketInfo:
    id: int
    created_at: datetime
    text: str
    pdf: bytes | None
    pdf_path: str | None
    backend: str | None
    printed_at: datetime | None
    print_error: str | None


@dataclass(frozen=True)
class PrintInfo:
    """One print of a ticket (number 0: the original; n: REPRINT n), or a failed attempt."""

    id: int
    ticket_id: int
    number: int
    at: datetime
    who: str
    backend: str
    ok: bool
    message: str
    paths: tuple[str, ...]
    mark: str

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "at": self.at.isoformat(), "paths": list(self.paths)}


@dataclass(frozen=True)
class SealInfo:
    """A link of the seal chain: its number (printed on the ticket) and hash."""

    seq: int
    hash: str
    ticket_id: int | None = None


@dataclass(frozen=True)
class InspectionDetail:
    summary: InspectionSummary
    entries: dict[str, Any]
    vehicle: dict[str, Any]
    groups: tuple[GroupInfo, ...]
    events: tuple[EventInfo, ...]
    results: tuple[ResultInfo, ...]
    tickets: tuple[TicketInfo, ...]
    station: dict[str, Any]
    prints: tuple[PrintInfo, ...] = ()
    seal_seq: int | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            **self.summary.to_json(),
            "station": self.station,
            "entries": self.entries,
            "vehicle": self.vehicle,
            "groups": [
                {
                    "id": g.id,
                    "name": g.name,
                    "axles": [asdict(a) for a in g.axles],
                    "zero_high_n": g.zero_high_n,
                    "zero_low_n": g.zero_low_n,
                    "skipped_reason": g.skipped_reason,
                    "sample_count": g.sample_count,
                }
                for g in self.groups
            ],
            "events": [{**asdict(e), "at": e.at.isoformat()} for e in self.events],
            "results": [{**asdict(r), "created_at": r.created_at.isoformat()} for r in self.results],
            "tickets": [
                {
                    "id": t.id,
                    "created_at": t.created_at.isoformat(),
                    "backend": t.backend,
                    "printed_at": None if t.printed_at is None else t.printed_at.isoformat(),
                    "print_error": t.print_error,
                    "has_pdf": t.pdf is not None,
                    "text": t.text,
                }
                for t in self.tickets
            ],
            "prints": [p.to_json() for p in self.prints],
            "seal_seq": self.seal_seq,
        }


def _outcome(value: Outcome | str) -> Outcome:
    try:
        return Outcome.parse(value)
    except ValueError:
        raise LogError(f"unknown outcome {value!r}", f"use one of {', '.join(o.value for o in Outcome)}") from None


def _summary(i: Inspection, seal_hash: str | None) -> InspectionSummary:
    return InspectionSummary(
        id=i.id,
        station_id=i.station_id,
        started_at=i.started_at,
        closed_at=i.closed_at,
        operator=i.operator,
        vehicle_id=i.vehicle_id,
        plate=i.plate,
        permit=i.permit,
        vehicle_class=i.vehicle_class,
        state=i.state,
        outcome=i.outcome,
        outcome_reason=i.outcome_reason,
        seal_hash=seal_hash,
    )


class LogRepository:
    """The station log's queries and writes. Build with ``LogRepository.open(url)`` or from an engine."""

    def __init__(
        self,
        engine: Engine,
        sessions: sessionmaker[Session] | None = None,
        *,
        anchor: AnchorFile | None = None,
        signer: signing.SealSigner | None = None,
        writer_lock: WriterLock | None = None,
        data_dir: Path | None = None,
        read_only: bool = False,
        cleanup: Callable[[], None] | None = None,
        source_path: Path | None = None,
    ):
        self.engine = engine
        self.sessions = sessions or session_factory(engine)
        self.anchor = anchor
        self.signer = signer
        self.data_dir = data_dir
        self.read_only = read_only
        self._writer_lock = writer_lock
        self._cleanup = cleanup
        self.source_path = source_path if source_path is not None else sqlite_path(str(engine.url))
        # one sealing at a time per log in this process, whichever repository object does it (chain and anchor)
        key = str(self.source_path) if self.source_path is not None else str(engine.url)
        with _SEAL_LOCKS_GUARD:
            self._seal_lock = _SEAL_LOCKS.setdefault(key, threading.RLock())
        self._anchored_upto = 0
        if anchor is not None and not read_only:
            self._anchored_upto = anchor.last_seq()

    @classmethod
    def open(
        cls,
        url_or_path: str | os.PathLike[str] | None = None,
        *,
        create: bool = True,
        writer: bool | None = None,
        data_dir: str | os.PathLike[str] | None = None,
    ) -> LogRepository:
        """Open the log, bringing its schema to the newest revision (``create=False``: it must exist already).

        ``writer`` (default: ``create``): this program writes the log: it takes the log's writer lock (one writer
        per log file), keeps the files owner-and-group only, signs seals with the station key and appends them to
        the anchor file, both in ``data_dir`` (default: the SQLite file's folder), and at start seals what was
        left unsealed and anchors what was left unanchored (marked late)."""
        from .migrate import upgrade  # alembic only when opening, not for every import

        writer = create if writer is None else writer
        url = resolve_url(url_or_path)
        path = sqlite_path(url)
        lock = None
        if writer and path is not None:
            if create and not path.exists() and path.parent.is_dir():
                _create_private(path)
            lock = WriterLock(path)
        try:
            engine = make_engine(url, must_exist=not create)
        except BaseException:
            if lock is not None:
                lock.release()
            raise
        try:
            if not create:
                check_station_database(engine)
            upgrade(engine)
            anchor = signer = None
            ddir = Path(data_dir) if data_dir is not None else (path.parent if path is not None else None)
            if writer:
                if path is not None:
                    restrict_permissions(path)
                if ddir is not None:
                    signer = signing.load_or_create(ddir)
                    anchor_at = anchor_path_for(path) if path is not None else ddir / "station-log.anchor"
                    anchor = AnchorFile(anchor_at, signer.public_hex if signer else None)
                else:
                    log.warning("no data directory for %s: seals are neither anchored nor signed", url)
            repo = cls(engine, anchor=anchor, signer=signer, writer_lock=lock, data_dir=ddir, source_path=path)
            if writer:
                repo.recover_seals()
                if path is not None:
                    restrict_permissions(path)
        except BaseException:
            engine.dispose()
            if lock is not None:
                lock.release()
            raise
        return repo

    @classmethod
    def open_read_only(
        cls, url_or_path: str | os.PathLike[str] | None = None, *, data_dir: str | os.PathLike[str] | None = None
    ) -> LogRepository:
        """Open an existing log without writing to it (verify-log, a read-only copy).

        SQLite files are opened read only (``mode=ro``; ``immutable=1`` when even the shared-memory file cannot be
        made, e.g. a copy on read-only media). A log of an older revision is copied to a temporary file and
        upgraded there: the original stays as it is."""
        url = resolve_url(url_or_path)
        path = sqlite_path(url)
        if path is None:
            repo = cls.open(url, create=False, writer=False, data_dir=data_dir)
            repo.read_only = True
            return repo
        if not path.is_file():
            raise LogError(
                f"no station database at {path}", "give the log with --db PATH or --db URL, or set STATION_DB"
            )
        from .migrate import current, head, upgrade

        ddir = Path(data_dir) if data_dir is not None else path.parent
        engine = _read_only_engine(path)
        try:
            check_station_database(engine)
            if current(engine) == head():
                return cls(engine, data_dir=ddir, read_only=True, source_path=path)
            tmpdir = tempfile.mkdtemp(prefix="station-verify-")
            copy = Path(tmpdir) / path.name
            raw = engine.raw_connection()
            try:
                dst = sqlite3.connect(copy)
                try:
                    raw.driver_connection.backup(dst)  # type: ignore[union-attr]
                finally:
                    dst.close()
            finally:
                raw.close()
            engine.dispose()
            upgrade(copy)
            engine = make_engine(copy)
            log.info("verifying an upgraded temporary copy of %s (revision %s)", path, current(path))
            return cls(
                engine,
                data_dir=ddir,
                read_only=True,
                cleanup=lambda: shutil.rmtree(tmpdir, ignore_errors=True),
                source_path=path,
            )
        except BaseException:
            engine.dispose()
            raise

    def close(self) -> None:
        self.engine.dispose()
        if self._writer_lock is not None:
            self._writer_lock.release()
            self._writer_lock = None
        if self._cleanup is not None:
            self._cleanup()
            self._cleanup = None

    def __enter__(self) -> LogRepository:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- helpers ----------------------------------------------------------------------------
    @staticmethod
    def _get(s: Session, inspection_id: int) -> Inspection:
        insp = s.get(Inspection, inspection_id)
        if insp is None:
            raise UnknownInspectionError(
                f"no inspection {inspection_id} in the log", "list the inspections with `station review list`"
            )
        return insp

    @classmethod
    def _writable(cls, s: Session, inspection_id: int) -> Inspection:
        insp = cls._get(s, inspection_id)
        if s.scalar(select(Seal.id).where(Seal.inspection_id == inspection_id)) is not None:
            raise LogError(
                f"inspection {inspection_id} is sealed; its record can no longer change",
                "log later events without an inspection id",
            )
        return insp

    def _append(self, work: Callable[[Session], T]) -> T:
        """Run ``work`` (which appends seal links) in one transaction, serialised with every other sealing
        in this process; retried when another writer sealed at the same time; then anchored."""
        if self.read_only:
            raise LogError("this log was opened read only", "open it as the station does to write")
        with self._seal_lock:
            for attempt in range(SEAL_RETRIES):
                try:
                    with self.sessions.begin() as s:
                        if self.engine.dialect.name == "sqlite":
                            # take the write lock first: reading the chain's end and appending are one step
                            s.connection().exec_driver_sql("BEGIN IMMEDIATE")
                        out = work(s)
                    break
                except IntegrityError as exc:
                    if "seals" not in str(exc.orig) or attempt == SEAL_RETRIES - 1:
                        raise LogError(
                            f"could not seal: another seal was added at the same time ({_first(exc)})",
                            "only one station program may write a log; try again",
                        ) from None
                    log.warning("seal raced with another writer; retrying (%d)", attempt + 1)
            self._anchor_new()
        return out

    def _anchor_new(self, *, late: bool = False) -> None:
        """Append every seal not yet in the anchor file (an unwritable file is logged and retried next time)."""
        if self.anchor is None:
            return
        # another repository of this process (same writer lock) may have anchored since: the file says how far
        self._anchored_upto = max(self._anchored_upto, self.anchor.last_seq())
        with self.sessions() as s:
            rows = s.scalars(select(Seal).where(Seal.id > self._anchored_upto).order_by(Seal.id)).all()
            entries = [
                {
                    "seq": r.id,
                    "hash": r.hash,
                    "kind": r.kind,
                    "subject": r.subject or f"inspection:{r.inspection_id}",
                    "sealed_at": r.sealed_at.isoformat(),
                    "sig": r.signature,
                    "late": late,
                }
                for r in rows
            ]
        if not entries:
            return
        try:
            self.anchor.append(entries)
        except LogError as exc:
            log.error("seals #%d-#%d not anchored: %s", entries[0]["seq"], entries[-1]["seq"], exc.user_message)
            return
        self._anchored_upto = int(entries[-1]["seq"] or 0)

    def _link(self, s: Session, kind: str, key: int | str, **extra: Any) -> Seal:
        return sealing.append_link(s, kind, key, signer=self.signer, extra=extra or None)

    def recover_seals(self) -> dict[str, int]:
        """At a writer's start: seal what was left unsealed (closed records, station rows, calibrations,
        station-level events, prints: older software, or written while no station ran), marked late, and anchor
        the seals not yet anchored (also marked late). Returns counts by kind."""
        counts: dict[str, int] = {}

        def work(s: Session) -> None:
            sealed = {
                (r.kind if r.format >= 2 else "inspection", r.subject or f"inspection:{r.inspection_id}")
                for r in s.execute(select(Seal.kind, Seal.subject, Seal.format, Seal.inspection_id))
            }

            def todo(kind: str, keys: Iterator[Any]) -> None:
                for k in keys:
                    if (kind, sealing.subject_of(kind, k)) not in sealed:
                        self._link(s, kind, k, late=True)
                        counts[kind] = counts.get(kind, 0) + 1

            todo("station", iter(s.scalars(select(Station.id).order_by(Station.id)).all()))
            todo("calibration", iter(s.scalars(select(Calibration.id).order_by(Calibration.id)).all()))
            todo(
                "event",
                iter(s.scalars(select(Event.id).where(Event.inspection_id.is_(None)).order_by(Event.id)).all()),
            )
            closed = s.scalars(select(Inspection.id).where(Inspection.closed_at.is_not(None)).order_by(Inspection.id))
            todo("inspection", iter(closed.all()))
            todo("print", iter(s.scalars(select(Print.id).order_by(Print.id)).all()))

        if self.read_only:
            return counts
        with self._seal_lock:
            self._anchor_new(late=True)
            self._append(work)
        if counts:
            log.warning("sealed late at start: %s", counts)
        return counts

    # --- station ----------------------------------------------------------------------------
    def ensure_station(self, station_id: str, name: str = "", software_version: str = "") -> None:
        """Create the station row, or update its name and software version (each state sealed)."""

        def work(s: Session) -> None:
            st = s.get(Station, station_id)
            if st is None:
                s.add(Station(id=station_id, name=name, software_version=software_version, created_at=utcnow()))
            else:
                new = (name or st.name, software_version or st.software_version)
                if new == (st.name, st.software_version):
                    return
                st.name, st.software_version = new
            s.flush()
            self._link(s, "station", station_id)

        self._append(work)

    def add_calibration(
        self,
        station_id: str,
        kind: CalibrationKind | str,
        channel: str,
        value: float,
        operator: str | None,
        at: datetime | None = None,
    ) -> int:
        """Record a calibration (value SI: N for a zero, a dimensionless factor for a span, rad for an angle)."""
        try:
            k = CalibrationKind(kind)
        except ValueError:
            raise LogError(
                f"unknown calibration kind {kind!r}", f"use one of {', '.join(c.value for c in CalibrationKind)}"
            ) from None

        def work(s: Session) -> int:
            if s.get(Station, station_id) is None:
                raise LogError(f"unknown station {station_id!r}: register it first (ensure_station)")
            c = Calibration(
                station_id=station_id,
                kind=k.value,
                channel=channel,
                value=float(value),
                operator=operator,
                recorded_at=at or utcnow(),
            )
            s.add(c)
            s.flush()
            self._link(s, "calibration", c.id)
            return c.id

        return self._append(work)

    def calibrations(self, station_id: str) -> list[dict[str, Any]]:
        with self.sessions() as s:
            rows = s.scalars(select(Calibration).where(Calibration.station_id == station_id).order_by(Calibration.id))
            return [
                {
                    "id": c.id,
                    "kind": c.kind,
                    "channel": c.channel,
                    "value": c.value,
                    "operator": c.operator,
                    "recorded_at": c.recorded_at.isoformat(),
                }
                for c in rows
            ]

    # --- inspection life ----------------------------------------------------------------------
    def create_inspection(
        self,
        station_id: str,
        *,
        operator: str,
        vehicle_id: str = "",
        plate: str | None = None,
        permit: str | None = None,
        vehicle_class: str = "general",
        station_snapshot: Mapping[str, Any] | None = None,
        started_at: datetime | None = None,
        state: str = "identify",
    ) -> int:
        """Open a new inspection; returns its id. ``station_snapshot``: the Recording.station dict."""
        if not self._station_known(station_id):
            self.ensure_station(station_id, station_id)
        with self.sessions.begin() as s:
            insp = Inspection(
                station_id=station_id,
                started_at=started_at or utcnow(),
                operator=operator,
                vehicle_id=vehicle_id,
                plate=plate,
                permit=permit,
                vehicle_class=vehicle_class,
                state=state,
                station_snapshot=dict(station_snapshot or {"id": station_id}),
                strip_events=[],
            )
            s.add(insp)
            s.flush()
            return insp.id

    def _station_known(self, station_id: str) -> bool:
        with self.sessions() as s:
            return s.get(Station, station_id) is not None

    def set_strip_events(self, inspection_id: int, events: Sequence[Mapping[str, Any]]) -> None:
        """Keep the raw switch-strip events (t_s, closed) of the inspection."""
        with self.sessions.begin() as s:
            self._writable(s, inspection_id).strip_events = [dict(e) for e in events]

    def set_entries(
        self, inspection_id: int, entries: OperatorEntries, vehicle: Mapping[str, Any] | None = None
    ) -> None:
        """Store the operator's entries (replacing earlier ones)."""
        with self.sessions.begin() as s:
            self._writable(s, inspection_id)
            row = s.get(Entries, inspection_id)
            data = asdict(entries)
            if row is None:
                s.add(Entries(inspection_id=inspection_id, entries=data, vehicle=dict(vehicle or {})))
            else:
                row.entries = data
                if vehicle is not None:
                    row.vehicle = dict(vehicle)

    def add_group(
        self,
        inspection_id: int,
        name: str,
        axles: Sequence[AxleGeometry] = (),
        *,
        zero_high_n: float | None = None,
        zero_low_n: float | None = None,
    ) -> int:
        """Add an axle group (``name`` one of model.recording.GROUP_NAMES); returns its id for the samples."""
        if name not in GROUP_NAMES:
            raise LogError(f"unknown axle group {name!r}", f"use one of {', '.join(GROUP_NAMES)}")
        with self.sessions.begin() as s:
            self._writable(s, inspection_id)
            n = s.scalar(select(func.count()).select_from(AxleGroup).where(AxleGroup.inspection_id == inspection_id))
            g = AxleGroup(
                inspection_id=inspection_id,
                name=name,
                position=int(n or 0),
                geometry=[asdict(a) for a in axles],
                zero_high_n=zero_high_n,
                zero_low_n=zero_low_n,
            )
            s.add(g)
            try:
                s.flush()
            except IntegrityError:
                raise LogError(f"inspection {inspection_id} already has a group {name!r}") from None
            return g.id

    def _group(self, s: Session, group_id: int) -> AxleGroup:
        g = s.get(AxleGroup, group_id)
        if g is None:
            raise LogError(f"no axle group {group_id} in the log")
        self._writable(s, g.inspection_id)
        return g

    def set_group_geometry(self, group_id: int, axles: Sequence[AxleGeometry]) -> None:
        with self.sessions.begin() as s:
            self._group(s, group_id).geometry = [asdict(a) for a in axles]

    def set_group_zero(self, group_id: int, zero_high_n: float, zero_low_n: float) -> None:
        """The group's zero-tilt pad loads (tare removed), N."""
        with self.sessions.begin() as s:
            g = self._group(s, group_id)
            g.zero_high_n, g.zero_low_n = float(zero_high_n), float(zero_low_n)

    def set_tilt_attempts(self, group_id: int, attempts: Sequence[Mapping[str, Any]]) -> None:
        """Every tilt of the group: attempt, t_start_s, t_end_s (device timebase), ended_by, used, reason."""
        if sum(1 for a in attempts if a.get("used")) > 1:
            raise LogError("at most one tilt attempt of a group can be the one analysed")
        with self.sessions.begin() as s:
            self._group(s, group_id).tilt_attempts = [dict(a) for a in attempts]

    def skip_group(self, group_id: int, reason: str) -> None:
        if not reason.strip():
            raise LogError("skipping a group needs a reason on the record")
        with self.sessions.begin() as s:
            self._group(s, group_id).skipped_reason = reason

    def add_event(
        self,
        inspection_id: int | None,
        kind: str,
        message: str,
        *,
        severity: str = "info",
        cause: str | None = None,
        state: str | None = None,
        t_s: float | None = None,
        at: datetime | None = None,
        station_id: str | None = None,
    ) -> int:
        """Log an event (a transition, a trip, an acknowledgement ...); ``inspection_id`` None: station level,
        sealed at once (an inspection's events are sealed with it)."""

        def work(s: Session) -> int:
            e = make(s)
            self._link(s, "event", e.id)
            return e.id

        def make(s: Session) -> Event:
            sid = station_id
            if inspection_id is not None:
                sid = sid or self._writable(s, inspection_id).station_id
            e = Event(
                inspection_id=inspection_id,
                station_id=sid,
                at=at or utcnow(),
                t_s=t_s,
                kind=kind,
                severity=severity,
                message=message,
                cause=cause,
                state=state,
            )
            s.add(e)
            s.flush()
            return e

        if inspection_id is None:
            return self._append(work)
        # under the seal lock: the "not sealed yet" check and the insert must not straddle a seal (pysqlite begins
        # the transaction only at the INSERT, so the check alone would race an inspection being sealed)
        with self._seal_lock, self.sessions.begin() as s:
            return make(s).id

    def add_result(
        self, inspection_id: int, analysis: Mapping[str, Any], *, software_version: str, config_hash: str
    ) -> int:
        """Store the analysis (JSON-able dict) with the software version and the config+catalogue hash."""
        with self.sessions.begin() as s:
            self._writable(s, inspection_id)
            r = Result(
                inspection_id=inspection_id,
                created_at=utcnow(),
                analysis=dict(analysis),
                software_version=software_version,
                config_hash=config_hash,
            )
            s.add(r)
            s.flush()
            return r.id

    def close_inspection(
        self,
        inspection_id: int,
        outcome: Outcome | str,
        reason: str | None = None,
        *,
        closed_at: datetime | None = None,
        state: str = "done",
    ) -> None:
        """Close with the outcome; NOT_ASSESSED and ABORTED need a reason."""
        with self.sessions.begin() as s:
            self._close(s, inspection_id, outcome, reason, closed_at, state)

    @classmethod
    def _close(
        cls,
        s: Session,
        inspection_id: int,
        outcome: Outcome | str,
        reason: str | None,
        closed_at: datetime | None,
        state: str,
    ) -> Inspection:
        o = _outcome(outcome)
        if o in (Outcome.NOT_ASSESSED, Outcome.ABORTED) and not (reason and reason.strip()):
            raise LogError(f"an inspection ending {o.value} needs its reason on the record")
        insp = cls._writable(s, inspection_id)
        insp.outcome, insp.outcome_reason = o.value, reason
        insp.closed_at = closed_at or utcnow()
        insp.state = state
        return insp

    def close_and_seal(
        self,
        inspection_id: int,
        outcome: Outcome | str | None,
        reason: str | None = None,
        *,
        ticket_text: str | None = None,
        finish: Callable[[str, int], tuple[str, bytes | None]] | None = None,
        closed_at: datetime | None = None,
        state: str = "done",
    ) -> SealInfo:
        """Close (``outcome`` None: it is closed already), store the ticket, seal, and fill the ticket's seal in,
        all in one transaction: a crash leaves the record either open (recovered at the next start) or sealed.

        ``ticket_text``: the ticket with the seal placeholders; ``finish(seal_hash, seq)`` gives its final text
        (only the placeholders may differ) and PDF, sealed as a ticket link of its own."""

        def work(s: Session) -> SealInfo:
            insp = self._get(s, inspection_id)
            if outcome is not None and insp.closed_at is None:
                self._close(s, inspection_id, outcome, reason, closed_at, state)
            tid = None
            if ticket_text is not None:
                self._writable(s, inspection_id)
                t = Ticket(inspection_id=inspection_id, created_at=utcnow(), text=ticket_text)
                s.add(t)
                s.flush()
                tid = t.id
            seal = sealing.seal_inspection(s, inspection_id, signer=self.signer)
            if tid is not None and finish is not None:
                row = s.get(Ticket, tid)
                assert row is not None
                text, pdf = finish(seal.hash, seal.id)
                if sealing.ticket_text_for_seal(text, seal.hash, seal.id) != row.text:
                    raise LogError(f"ticket {tid}: only the seal placeholders may change after sealing")
                row.text, row.pdf = text, pdf
                s.flush()
                self._link(s, "ticket", tid)
            return SealInfo(seal.id, seal.hash, tid)

        return self._append(work)

    def has_event(self, inspection_id: int | None, kind: str, at: datetime, messages: Sequence[str]) -> bool:
        """Whether the log holds an event of ``kind`` at ``at`` (wall time, as stored) with one of ``messages``,
        of ``inspection_id`` or at station level: an event kept while the log failed is written late once,
        however often its replay is cut short (station.log.pending)."""
        where: ColumnElement[bool] = Event.inspection_id.is_(None)
        if inspection_id is not None:
            where = or_(Event.inspection_id == inspection_id, where)
        with self.sessions() as s:
            q = select(Event.id).where(where, Event.kind == kind, Event.at == at, Event.message.in_(list(messages)))
            return s.execute(q.limit(1)).first() is not None

    def open_inspections(self) -> list[int]:
        """Inspections never closed (e.g. after a crash), oldest first."""
        with self.sessions() as s:
            return list(s.scalars(select(Inspection.id).where(Inspection.closed_at.is_(None)).order_by(Inspection.id)))

    def record_print(
        self,
        ticket_id: int,
        backend: str,
        *,
        ok: bool,
        message: str = "",
        paths: Sequence[str] = (),
        who: str = "",
        mark: str = "",
        number: int | None = None,
        at: datetime | None = None,
    ) -> PrintInfo:
        """Log one print of a ticket (or a failed attempt) and seal it. ``number``: 0 the original, n REPRINT n
        (default: the next one). The ticket row's backend/printed_at/print_error/pdf_path follow its prints."""

        def work(s: Session) -> PrintInfo:
            t = s.get(Ticket, ticket_id)
            if t is None:
                raise LogError(f"no ticket {ticket_id} in the log")
            prior = list(s.scalars(select(Print).where(Print.ticket_id == ticket_id).order_by(Print.id)))
            n = number if number is not None else next_print_number(prior)
            p = Print(
                ticket_id=ticket_id,
                inspection_id=t.inspection_id,
                number=n,
                at=at or utcnow(),
                who=who,
                backend=backend,
                ok=ok,
                message=message,
                paths=[str(x) for x in paths],
                mark=mark,
            )
            s.add(p)
            s.flush()
            state = sealing.ticket_print_state([*prior, p])
            t.backend, t.print_error = state["backend"], state["print_error"]
            t.printed_at, t.pdf_path = state["printed_at"], state["pdf_path"]
            s.flush()
            self._link(s, "print", p.id)
            return _print_info(p)

        return self._append(work)

    def next_print_number(self, ticket_id: int) -> int:
        with self.sessions() as s:
            return next_print_number(list(s.scalars(select(Print).where(Print.ticket_id == ticket_id))))

    def mark_printed(
        self, ticket_id: int, backend: str, *, error: str | None = None, pdf_path: str | None = None
    ) -> None:
        """Record a print (or its failure): ``record_print`` with what older callers know."""
        self.record_print(
            ticket_id,
            backend,
            ok=error is None,
            message=error or "printed",
            paths=() if pdf_path is None else (pdf_path,),
        )

    # --- sealing ----------------------------------------------------------------------------
    def seal(self, inspection_id: int) -> str:
        """Seal the closed inspection; returns its hash (hex)."""
        return self.seal_info(inspection_id).hash

    def seal_info(self, inspection_id: int) -> SealInfo:
        """Seal the closed inspection; its link number and hash."""
        return self.close_and_seal(inspection_id, None)

    def verify(
        self,
        *,
        anchor: str | os.PathLike[str] | None | bool = True,
        public_key: str | None = None,
        require_signatures: bool = False,
    ) -> sealing.VerifyReport:
        """Verify the chain, against the anchor file (``True``: the log's own, beside it; a path; ``False``: not
        checked) and the station's signatures (``public_key`` hex; default: the key in the data directory)."""
        contents = None
        extra: list[sealing.Problem] = []
        notes: list[str] = []
        if anchor is not False:
            af = self.anchor_file() if anchor is True or anchor is None else AnchorFile(anchor)
            if af is None:
                notes.append("no anchor file for this database: re-sealing and truncation are not detected")
            elif af.exists():
                contents = af.read()
            else:
                with self.sessions() as s:
                    n = s.scalar(select(func.count()).select_from(Seal).where(Seal.format >= 2)) or 0
                if n:
                    extra.append(
                        sealing.Problem(
                            None,
                            None,
                            f"the anchor file {af.path} is missing (deleted?) though the log has {n} anchored seal(s); "
                            "give it with --anchor FILE, or --no-anchor to check the database alone",
                        )
                    )
                else:
                    notes.append(f"no anchor file yet ({af.path}): the log was written by software before 0003")
        key = public_key if public_key is not None else self.public_key()
        with self.sessions() as s:
            # a station with a key signs every seal it makes: an unsigned one was made without the key
            rep = sealing.verify(s, anchor=contents, public_key=key, require_signatures=key is not None)
        if not extra and not notes:
            return rep
        return sealing.VerifyReport(
            rep.seals_checked,
            tuple(extra) + rep.problems,
            tuple(notes) + rep.notes,
            rep.outcomes,
            rep.inspections_sealed,
            rep.anchored,
            rep.signatures_checked,
        )

    def find_seal(self, prefix: str, seq: int | None = None) -> tuple[int | None, str | None] | None:
        """The inspection sealed by the seal a ticket prints (hash prefix, and its number when printed) and the
        text of its ticket in the log; None when no seal matches."""
        with self.sessions() as s:
            stmt = select(Seal).where(Seal.hash.startswith(prefix), Seal.kind == "inspection")
            if seq is not None:
                stmt = stmt.where(Seal.id == seq)
            seal = s.scalars(stmt).first()
            if seal is None:
                return None
            text = s.scalar(
                select(Ticket.text).where(Ticket.inspection_id == seal.inspection_id).order_by(Ticket.id.desc())
            )
            return seal.inspection_id, text

    def anchor_file(self) -> AnchorFile | None:
        if self.anchor is not None:
            return self.anchor
        if self.source_path is not None:
            return AnchorFile(anchor_path_for(self.source_path))
        return None

    def public_key(self) -> str | None:
        """The station's public key (hex): the signer's, else station-seal.pub / the key in the data directory."""
        if self.signer is not None:
            return self.signer.public_hex
        if self.data_dir is None:
            return None
        for name in (signing.PUBLIC_FILE, signing.KEY_FILE):
            p = self.data_dir / name
            if p.is_file():
                try:
                    return signing.read_public(p)
                except LogError:
                    continue
        return None

    # --- queries ----------------------------------------------------------------------------
    def list_inspections(
        self,
        *,
        since: datetime | None = None,
        plate: str | None = None,
        verdict: Outcome | str | None = None,
        limit: int | None = None,
    ) -> list[InspectionSummary]:
        """Newest first. ``plate``: the tractor's or the trailer's (entries' vehicle ``trailer_plate``),
        case-insensitive, ignoring spaces; ``verdict``: an Outcome."""
        stmt = select(Inspection, Seal.hash).outerjoin(Seal, Seal.inspection_id == Inspection.id)
        if since is not None:
            stmt = stmt.where(Inspection.started_at >= since)
        if plate:
            norm = plate.replace(" ", "").upper()
            trailer = func.upper(func.replace(Entries.vehicle["trailer_plate"].as_string(), " ", ""))
            stmt = stmt.outerjoin(Entries, Entries.inspection_id == Inspection.id).where(
                or_(func.upper(func.replace(Inspection.plate, " ", "")) == norm, trailer == norm)
            )
        if verdict is not None:
            stmt = stmt.where(Inspection.outcome == _outcome(verdict).value)
        stmt = stmt.order_by(Inspection.started_at.desc(), Inspection.id.desc())
        if limit:
            stmt = stmt.limit(limit)
        with self.sessions() as s:
            return [_summary(i, h) for i, h in s.execute(stmt)]

    def get_inspection(self, inspection_id: int) -> InspectionDetail:
        with self.sessions() as s:
            insp = self._get(s, inspection_id)
            seal = s.scalars(select(Seal).where(Seal.inspection_id == inspection_id)).first()
            h = None if seal is None else seal.hash
            counts: dict[int, int] = {
                gid: n
                for gid, n in s.execute(
                    select(RawSample.group_id, func.count())
                    .where(RawSample.inspection_id == inspection_id)
                    .group_by(RawSample.group_id)
                )
            }
            entries = insp.entries
            return InspectionDetail(
                summary=_summary(insp, h),
                entries={} if entries is None else dict(entries.entries),
                vehicle={} if entries is None else dict(entries.vehicle),
                groups=tuple(
                    GroupInfo(
                        id=g.id,
                        name=g.name,
                        axles=tuple(AxleGeometry(**a) for a in g.geometry),
                        zero_high_n=g.zero_high_n,
                        zero_low_n=g.zero_low_n,
                        skipped_reason=g.skipped_reason,
                        sample_count=int(counts.get(g.id, 0)),
                    )
                    for g in insp.groups
                ),
                events=tuple(
                    EventInfo(e.id, e.at, e.t_s, e.kind, e.severity, e.message, e.cause, e.state) for e in insp.events
                ),
                results=tuple(
                    ResultInfo(r.id, r.created_at, dict(r.analysis), r.software_version, r.config_hash)
                    for r in insp.results
                ),
                tickets=tuple(
                    TicketInfo(t.id, t.created_at, t.text, t.pdf, t.pdf_path, t.backend, t.printed_at, t.print_error)
                    for t in insp.tickets
                ),
                station=dict(insp.station_snapshot),
                prints=tuple(_print_info(p) for p in insp.prints),
                seal_seq=None if seal is None or seal.format < 2 else seal.id,
            )

    def iter_samples(self, inspection_id: int) -> Iterator[tuple[str, tuple[Any, ...]]]:
        """(group name, row in SAMPLE_COLUMNS order) for every raw sample, by group order then seq."""
        with self.sessions() as s:
            self._get(s, inspection_id)
            stmt = (
                select(AxleGroup.name, *(getattr(RawSample, c) for c in SAMPLE_COLUMNS))
                .join(AxleGroup, AxleGroup.id == RawSample.group_id)
                .where(RawSample.inspection_id == inspection_id)
                .order_by(AxleGroup.position, RawSample.seq, RawSample.id)
            )
            for row in s.execute(stmt).yield_per(5000):
                yield row[0], tuple(row[1:])

    def export_recording(self, inspection_id: int) -> Recording:
        """The inspection as a model.recording.Recording (what `station replay` reads)."""
        with self.sessions() as s:
            insp = self._get(s, inspection_id)
            groups: list[GroupRecord] = []
            for g in insp.groups:
                if g.zero_high_n is None or g.zero_low_n is None or not g.geometry:
                    log.warning("inspection %d: group %s not weighed or no geometry; not exported", insp.id, g.name)
                    continue
                groups.append(
                    GroupRecord(
                        name=g.name,
                        axles=tuple(AxleGeometry(**a) for a in g.geometry),
                        zero_high_n=g.zero_high_n,
                        zero_low_n=g.zero_low_n,
                        tilt=self._tilt(s, g.id, used_tilt_window(g.tilt_attempts)),
                        skipped_reason=g.skipped_reason,
                        tilt_attempts=tuple(dict(a) for a in g.tilt_attempts or ()),
                    )
                )
            e = insp.entries
            entries = OperatorEntries(**e.entries) if e is not None else OperatorEntries()
            station = dict(insp.station_snapshot)
            station.setdefault("id", insp.station_id)
            return Recording(
                station=station,
                inspection={
                    "id": insp.id,
                    "started_at": insp.started_at.isoformat(),
                    "operator": insp.operator,
                    "vehicle_id": insp.vehicle_id,
                    "vehicle_class": insp.vehicle_class,
                    "plate": insp.plate,
                    "permit": insp.permit,
                    "outcome": insp.outcome,
                    "outcome_reason": insp.outcome_reason,
                },
                groups=tuple(groups),
                entries=entries,
                strip_events=tuple(insp.strip_events),
                truth=insp.truth,
            )

    def store_recording(self, inspection_id: int, recording: Recording) -> dict[str, int]:
        """Store a whole Recording's groups, tilt samples, entries, strip events and truth into an open
        inspection (for runners that do not stream samples through SampleWriter). Returns group name -> id."""
        ids: dict[str, int] = {}
        with self.sessions.begin() as s:
            self._writable(s, inspection_id)
            existing = {g.name: g for g in s.scalars(select(AxleGroup).where(AxleGroup.inspection_id == inspection_id))}
            for k, g in enumerate(recording.groups):
                row = existing.get(g.name)
                if row is None:
                    row = AxleGroup(inspection_id=inspection_id, name=g.name, position=len(existing) + k)
                    s.add(row)
                row.geometry = [asdict(a) for a in g.axles]
                row.zero_high_n, row.zero_low_n, row.skipped_reason = g.zero_high_n, g.zero_low_n, g.skipped_reason
                row.tilt_attempts = [dict(a) for a in g.tilt_attempts]
                s.flush()
                ids[g.name] = row.id
                if g.tilt is not None:
                    tl = g.tilt
                    rows = [
                        {
                            "inspection_id": inspection_id,
                            "group_id": row.id,
                            "seq": i,
                            "t_s": tl.t_s[i],
                            "host_time_s": tl.t_s[i],  # a recording keeps only the device time
                            "theta_deg": tl.theta_deg[i],
                            "high_front_n": tl.high_front_n[i],
                            "high_rear_n": tl.high_rear_n[i],
                            "low_front_n": tl.low_front_n[i],
                            "low_rear_n": tl.low_rear_n[i],
                            "direction": tl.direction[i],
                        }
                        for i in range(len(tl))
                    ]
                    if rows:
                        s.execute(insert(RawSample), rows)
            insp = self._get(s, inspection_id)
            insp.strip_events = [dict(e) for e in recording.strip_events]
            insp.truth = None if recording.truth is None else dict(recording.truth)
            if recording.station:
                insp.station_snapshot = dict(recording.station)
            entry = s.get(Entries, inspection_id)
            if entry is None:
                s.add(Entries(inspection_id=inspection_id, entries=asdict(recording.entries), vehicle={}))
            else:
                entry.entries = asdict(recording.entries)
        return ids

    @staticmethod
    def _tilt(s: Session, group_id: int, window: tuple[float, float] | None = None) -> TiltSamples | None:
        """The group's tilt samples: those of the attempt the verdict used (``window``, device time, inclusive),
        or every tilt sample where no attempt is marked (groups logged before revision 0004)."""
        cond = [RawSample.group_id == group_id, RawSample.direction.in_(TILT_DIRECTIONS)]
        if window is not None:
            cond += [RawSample.t_s >= window[0], RawSample.t_s <= window[1]]
        rows = s.execute(
            select(
                RawSample.t_s,
                RawSample.theta_deg,
                RawSample.high_front_n,
                RawSample.high_rear_n,
                RawSample.low_front_n,
                RawSample.low_rear_n,
                RawSample.direction,
            )
            .where(*cond)
            .order_by(RawSample.seq, RawSample.id)
        ).all()
        return TiltSamples.from_rows(rows) if rows else None


def used_tilt_window(attempts: Sequence[Mapping[str, Any]] | None) -> tuple[float, float] | None:
    """(t_start_s, t_end_s) of the tilt attempt marked used, or None when none is."""
    for a in attempts or ():
        if a.get("used"):
            return float(a["t_start_s"]), float(a["t_end_s"])
    return None


def next_print_number(prior: Sequence[Print]) -> int:
    """0 for the first successful print (the original), then 1, 2 ...: REPRINT n (failed attempts do not count)."""
    return sum(1 for p in prior if p.ok)


def _print_info(p: Print) -> PrintInfo:
    return PrintInfo(p.id, p.ticket_id, p.number, p.at, p.who, p.backend, bool(p.ok), p.message, tuple(p.paths), p.mark)


def _first(exc: DBAPIError) -> str:
    return str(exc.orig or exc).splitlines()[0]


def _create_private(path: Path) -> None:
    """Create an empty database file with the log's mode (SQLite gives its -wal and -shm files the same)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, DB_FILE_MODE)
    except FileExistsError:
        return
    except OSError as exc:
        raise LogError(f"cannot create the station database {path}: {exc.strerror}") from None
    os.close(fd)
    os.chmod(path, DB_FILE_MODE)


def restrict_permissions(path: Path) -> None:
    """The log and its -wal/-shm files: owner and group only (others' bits removed, logged)."""
    for p in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        try:
            mode = p.stat().st_mode & 0o777
            if mode & 0o007:
                os.chmod(p, mode & 0o770)
                log.warning("%s was readable by everyone (%o): now %o", p, mode, mode & 0o770)
        except FileNotFoundError:
            continue
        except OSError as exc:
            log.warning("cannot restrict the permissions of %s: %s", p, exc.strerror)


def _read_only_engine(path: Path) -> Engine:
    """An engine that never writes the file: mode=ro, or immutable=1 when the -shm file cannot be made."""
    for flags in ("mode=ro", "immutable=1"):
        engine = create_engine(
            f"sqlite:///file:{path}?{flags}&uri=true",
            connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000},
        )
        event.listen(engine, "connect", _ro_pragmas)
        try:
            with engine.connect() as c:
                c.exec_driver_sql("SELECT count(*) FROM sqlite_master").scalar()
        except DBAPIError:
            engine.dispose()
            continue
        if flags.startswith("immutable"):
            wal = path.with_name(path.name + "-wal")
            if wal.exists() and wal.stat().st_size:
                log.warning("%s opened immutable: its -wal file is ignored (copy a log with sqlite3 .backup)", path)
        return engine
    raise LogError(f"{path} is not a readable database", "check the path and its permissions")


def _ro_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    try:
        cur.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        cur.execute("PRAGMA query_only = ON")
    finally:
        cur.close()


__all__ = [
    "SAMPLE_COLUMNS",
    "SAMPLE_DIRECTIONS",
    "EventInfo",
    "GroupInfo",
    "InspectionDetail",
    "InspectionSummary",
    "LogRepository",
    "PrintInfo",
    "ResultInfo",
    "SealInfo",
    "TicketInfo",
]
