"""Typed access to the station log for the sequencer, review and the console.

Every method runs in its own short transaction. A sealed inspection is read-only: changing it raises LogError.
Loads in N, lengths in m, times as aware UTC datetimes (naive ones are taken as UTC).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import Engine, func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from model.recording import GROUP_NAMES, AxleGeometry, GroupRecord, OperatorEntries, Recording, TiltSamples

from . import seal as sealing
from .db import LogError, UnknownInspectionError, check_station_database, make_engine, session_factory
from .models import (
    SAMPLE_DIRECTIONS,
    AxleGroup,
    Calibration,
    CalibrationKind,
    Entries,
    Event,
    Inspection,
    Outcome,
    RawSample,
    Result,
    Seal,
    Station,
    Ticket,
    utcnow,
)

log = logging.getLogger(__name__)

TILT_DIRECTIONS = ("up", "down", "hold")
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
class InspectionDetail:
    summary: InspectionSummary
    entries: dict[str, Any]
    vehicle: dict[str, Any]
    groups: tuple[GroupInfo, ...]
    events: tuple[EventInfo, ...]
    results: tuple[ResultInfo, ...]
    tickets: tuple[TicketInfo, ...]
    station: dict[str, Any]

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
        }


def _outcome(value: Outcome | str) -> Outcome:
    try:
        return Outcome(str(value).upper())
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

    def __init__(self, engine: Engine, sessions: sessionmaker[Session] | None = None):
        self.engine = engine
        self.sessions = sessions or session_factory(engine)

    @classmethod
    def open(cls, url_or_path: str | os.PathLike[str] | None = None, *, create: bool = True) -> LogRepository:
        """Open the log, bringing its schema to the newest revision (``create=False``: it must exist already)."""
        from .migrate import upgrade  # alembic only when opening, not for every import

        engine = make_engine(url_or_path, must_exist=not create)
        try:
            if not create:
                check_station_database(engine)
            upgrade(engine)
        except BaseException:
            engine.dispose()
            raise
        return cls(engine)

    def close(self) -> None:
        self.engine.dispose()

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

    # --- station ----------------------------------------------------------------------------
    def ensure_station(self, station_id: str, name: str = "", software_version: str = "") -> None:
        """Create the station row, or update its name and software version."""
        with self.sessions.begin() as s:
            st = s.get(Station, station_id)
            if st is None:
                s.add(Station(id=station_id, name=name, software_version=software_version, created_at=utcnow()))
            else:
                st.name, st.software_version = name or st.name, software_version or st.software_version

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
        with self.sessions.begin() as s:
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
            return c.id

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
        with self.sessions.begin() as s:
            if s.get(Station, station_id) is None:
                s.add(Station(id=station_id, name=station_id, software_version="", created_at=utcnow()))
                s.flush()  # no ORM relationship orders the two inserts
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

    def update_vehicle(
        self,
        inspection_id: int,
        *,
        vehicle_id: str | None = None,
        plate: str | None = None,
        permit: str | None = None,
        vehicle_class: str | None = None,
    ) -> None:
        with self.sessions.begin() as s:
            insp = self._writable(s, inspection_id)
            if vehicle_id is not None:
                insp.vehicle_id = vehicle_id
            if plate is not None:
                insp.plate = plate
            if permit is not None:
                insp.permit = permit
            if vehicle_class is not None:
                insp.vehicle_class = vehicle_class

    def set_state(self, inspection_id: int, state: str) -> None:
        with self.sessions.begin() as s:
            self._writable(s, inspection_id).state = state

    def set_strip_events(self, inspection_id: int, events: Sequence[Mapping[str, Any]]) -> None:
        """Keep the raw switch-strip events (t_s, closed) of the inspection."""
        with self.sessions.begin() as s:
            self._writable(s, inspection_id).strip_events = [dict(e) for e in events]

    def set_truth(self, inspection_id: int, truth: Mapping[str, Any] | None) -> None:
        """Simulated inspections only: the scenario's true values."""
        with self.sessions.begin() as s:
            self._writable(s, inspection_id).truth = None if truth is None else dict(truth)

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
        """Log an event (a transition, a trip, an acknowledgement ...); ``inspection_id`` None: station level."""
        with self.sessions.begin() as s:
            if inspection_id is not None:
                station_id = station_id or self._writable(s, inspection_id).station_id
            e = Event(
                inspection_id=inspection_id,
                station_id=station_id,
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
            return e.id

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
        o = _outcome(outcome)
        if o in (Outcome.NOT_ASSESSED, Outcome.ABORTED) and not (reason and reason.strip()):
            raise LogError(f"an inspection ending {o.value} needs its reason on the record")
        with self.sessions.begin() as s:
            insp = self._writable(s, inspection_id)
            insp.outcome, insp.outcome_reason = o.value, reason
            insp.closed_at = closed_at or utcnow()
            insp.state = state

    def open_inspections(self) -> list[int]:
        """Inspections never closed (e.g. after a crash), oldest first."""
        with self.sessions() as s:
            return list(s.scalars(select(Inspection.id).where(Inspection.closed_at.is_(None)).order_by(Inspection.id)))

    def add_ticket(
        self,
        inspection_id: int,
        text: str,
        *,
        pdf: bytes | None = None,
        pdf_path: str | None = None,
        backend: str | None = None,
    ) -> int:
        with self.sessions.begin() as s:
            self._writable(s, inspection_id)
            t = Ticket(
                inspection_id=inspection_id, created_at=utcnow(), text=text, pdf=pdf, pdf_path=pdf_path, backend=backend
            )
            s.add(t)
            s.flush()
            return t.id

    def fill_ticket_seal(self, ticket_id: int, text: str, pdf: bytes | None = None) -> None:
        """After sealing: store the ticket's text with its seal printed (only the placeholder may change)."""
        with self.sessions.begin() as s:
            t = s.get(Ticket, ticket_id)
            if t is None:
                raise LogError(f"no ticket {ticket_id} in the log")
            h = s.scalar(select(Seal.hash).where(Seal.inspection_id == t.inspection_id))
            if h is None:
                raise LogError(f"inspection {t.inspection_id} is not sealed yet; seal it before printing its seal")
            if sealing.ticket_text_for_seal(text, h) != t.text:
                raise LogError(f"ticket {ticket_id}: only the seal placeholder may change after sealing")
            t.text = text
            if pdf is not None:
                t.pdf = pdf

    def mark_printed(
        self, ticket_id: int, backend: str, *, error: str | None = None, pdf_path: str | None = None
    ) -> None:
        """Record a print (or its failure); not part of the sealed record."""
        with self.sessions.begin() as s:
            t = s.get(Ticket, ticket_id)
            if t is None:
                raise LogError(f"no ticket {ticket_id} in the log")
            t.backend = backend
            t.print_error = error
            if error is None:
                t.printed_at = utcnow()
            if pdf_path is not None:
                t.pdf_path = pdf_path

    # --- sealing ----------------------------------------------------------------------------
    def seal(self, inspection_id: int) -> str:
        """Seal the closed inspection; returns its hash (hex)."""
        try:
            with self.sessions.begin() as s:
                return sealing.seal_inspection(s, inspection_id).hash
        except IntegrityError:
            raise LogError(
                f"inspection {inspection_id} could not be sealed: another seal was added at the same time",
                "try again",
            ) from None

    def verify(self) -> sealing.VerifyReport:
        with self.sessions() as s:
            return sealing.verify(s)

    # --- queries ----------------------------------------------------------------------------
    def list_inspections(
        self,
        *,
        since: datetime | None = None,
        plate: str | None = None,
        verdict: Outcome | str | None = None,
        limit: int | None = None,
    ) -> list[InspectionSummary]:
        """Newest first. ``plate``: case-insensitive, ignoring spaces; ``verdict``: an Outcome."""
        stmt = select(Inspection, Seal.hash).outerjoin(Seal, Seal.inspection_id == Inspection.id)
        if since is not None:
            stmt = stmt.where(Inspection.started_at >= since)
        if plate:
            norm = plate.replace(" ", "").upper()
            stmt = stmt.where(func.upper(func.replace(Inspection.plate, " ", "")) == norm)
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
            h = s.scalar(select(Seal.hash).where(Seal.inspection_id == inspection_id))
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
                        tilt=self._tilt(s, g.id),
                        skipped_reason=g.skipped_reason,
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
    def _tilt(s: Session, group_id: int) -> TiltSamples | None:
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
            .where(RawSample.group_id == group_id, RawSample.direction.in_(TILT_DIRECTIONS))
            .order_by(RawSample.seq, RawSample.id)
        ).all()
        if not rows:
            return None
        cols = list(zip(*rows, strict=True))
        return TiltSamples(
            t_s=tuple(cols[0]),
            theta_deg=tuple(cols[1]),
            high_front_n=tuple(cols[2]),
            high_rear_n=tuple(cols[3]),
            low_front_n=tuple(cols[4]),
            low_rear_n=tuple(cols[5]),
            direction=tuple(cols[6]),
        )


__all__ = [
    "SAMPLE_COLUMNS",
    "SAMPLE_DIRECTIONS",
    "EventInfo",
    "GroupInfo",
    "InspectionDetail",
    "InspectionSummary",
    "LogRepository",
    "ResultInfo",
    "TicketInfo",
]
