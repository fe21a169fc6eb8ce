"""SQLAlchemy 2 models of the station log (schema: docs/log.md).

Times are stored as UTC (``UTCDateTime``: aware datetimes in, aware UTC datetimes out). Loads in N, angles in
deg (as the devices give them), device and host times in s. The schema is created and changed only by the
Alembic migrations in station/migrations; these models describe the head revision.
"""

from __future__ import annotations

import enum
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from model.verdict import Verdict

Outcome = Verdict  # how an inspection ended: the one verdict enum (model.verdict), by the log's name


class CalibrationKind(enum.StrEnum):
    ZERO = "zero"
    SPAN = "span"
    INCLINOMETER_ZERO = "inclinometer-zero"


SAMPLE_DIRECTIONS = ("up", "down", "hold", "static")  # "static": weighing at zero tilt


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp stored as naive UTC; naive inputs are taken as UTC, results are aware (UTC)."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is not None:
            value = value.astimezone(UTC)
        return value.replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        return None if value is None else value.replace(tzinfo=UTC)


class Base(DeclarativeBase):
    type_annotation_map = {datetime: UTCDateTime(), dict[str, Any]: JSON(), list[Any]: JSON()}


class Station(Base):
    __tablename__ = "stations"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    software_version: Mapped[str] = mapped_column(String(64), default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    calibrations: Mapped[list[Calibration]] = relationship(back_populates="station", order_by="Calibration.id")


class Calibration(Base):
    """One calibration record: a zero, a span or the inclinometer zero of one channel."""

    __tablename__ = "station_calibrations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    station_id: Mapped[str] = mapped_column(ForeignKey("stations.id"), index=True)
    kind: Mapped[str] = mapped_column(String(32))  # CalibrationKind
    channel: Mapped[str] = mapped_column(String(64))
    value: Mapped[float] = mapped_column(Float)  # SI: N for zero, N per count (or ratio) for span, rad for angle
    operator: Mapped[str | None] = mapped_column(String(200))  # added in revision 0002
    recorded_at: Mapped[datetime] = mapped_column(default=utcnow)

    station: Mapped[Station] = relationship(back_populates="calibrations")


class Inspection(Base):
    __tablename__ = "inspections"
    __table_args__ = (Index("ix_inspections_permit", "permit"),)  # added in revision 0002

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    station_id: Mapped[str] = mapped_column(ForeignKey("stations.id"), index=True)
    started_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    closed_at: Mapped[datetime | None] = mapped_column()
    operator: Mapped[str] = mapped_column(String(200), default="")
    vehicle_id: Mapped[str] = mapped_column(String(100), default="")
    plate: Mapped[str | None] = mapped_column(String(32), index=True)
    permit: Mapped[str | None] = mapped_column(String(100))
    vehicle_class: Mapped[str] = mapped_column(String(64), default="general")
    state: Mapped[str] = mapped_column(String(64), default="identify")
    outcome: Mapped[str | None] = mapped_column(String(16), index=True)  # Outcome, set when closed
    outcome_reason: Mapped[str | None] = mapped_column(Text)
    station_snapshot: Mapped[dict[str, Any]] = mapped_column(default=dict)  # Recording.station at the time
    strip_events: Mapped[list[Any]] = mapped_column(default=list)
    truth: Mapped[dict[str, Any] | None] = mapped_column(JSON)  # simulated inspections only

    entries: Mapped[Entries | None] = relationship(back_populates="inspection", cascade="all, delete-orphan")
    groups: Mapped[list[AxleGroup]] = relationship(
        back_populates="inspection", order_by="AxleGroup.position", cascade="all, delete-orphan"
    )
    events: Mapped[list[Event]] = relationship(back_populates="inspection", order_by="Event.id")
    results: Mapped[list[Result]] = relationship(back_populates="inspection", order_by="Result.id")
    tickets: Mapped[list[Ticket]] = relationship(back_populates="inspection", order_by="Ticket.id")
    prints: Mapped[list[Print]] = relationship(back_populates="inspection", order_by="Print.id")
    seal: Mapped[Seal | None] = relationship(back_populates="inspection")


class Entries(Base):
    """The operator's entries (model.recording.OperatorEntries as a dict) and free vehicle details."""

    __tablename__ = "inspection_entries"

    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id"), primary_key=True)
    entries: Mapped[dict[str, Any]] = mapped_column(default=dict)
    vehicle: Mapped[dict[str, Any]] = mapped_column(default=dict)  # make, model, notes ... (not analysed)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    inspection: Mapped[Inspection] = relationship(back_populates="entries")


class AxleGroup(Base):
    __tablename__ = "axle_groups"
    __table_args__ = (UniqueConstraint("inspection_id", "name", name="uq_axle_groups_inspection_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id"), index=True)
    name: Mapped[str] = mapped_column(String(32))  # model.recording.GROUP_NAMES
    position: Mapped[int] = mapped_column(Integer, default=0)  # order over the scale
    geometry: Mapped[list[Any]] = mapped_column(default=list)  # list of AxleGeometry dicts
    zero_high_n: Mapped[float | None] = mapped_column(Float)
    zero_low_n: Mapped[float | None] = mapped_column(Float)
    skipped_reason: Mapped[str | None] = mapped_column(Text)
    # every tilt of the group: [{attempt, t_start_s, t_end_s, ended_by, used, reason}]; the raw samples of all of
    # them are kept, and the analysis (live and replay alike) reads the samples of the one marked used
    tilt_attempts: Mapped[list[Any]] = mapped_column(default=list)

    inspection: Mapped[Inspection] = relationship(back_populates="groups")


class RawSample(Base):
    """One sample on the station's timebase: deck angle and the four pad loads."""

    __tablename__ = "raw_samples"
    __table_args__ = (Index("ix_raw_samples_inspection_group_t", "inspection_id", "group_id", "t_s"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id"))
    group_id: Mapped[int] = mapped_column(ForeignKey("axle_groups.id"))
    seq: Mapped[int] = mapped_column(Integer)
    t_s: Mapped[float] = mapped_column(Float)  # device timebase
    host_time_s: Mapped[float] = mapped_column(Float)  # host receive time (time.time())
    theta_deg: Mapped[float] = mapped_column(Float)
    high_front_n: Mapped[float] = mapped_column(Float)
    high_rear_n: Mapped[float] = mapped_column(Float)
    low_front_n: Mapped[float] = mapped_column(Float)
    low_rear_n: Mapped[float] = mapped_column(Float)
    direction: Mapped[str] = mapped_column(String(8))  # SAMPLE_DIRECTIONS


class Event(Base):
    __tablename__ = "events"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    inspection_id: Mapped[int | None] = mapped_column(ForeignKey("inspections.id"), index=True)
    station_id: Mapped[str | None] = mapped_column(String(64))
    at: Mapped[datetime] = mapped_column(default=utcnow)
    t_s: Mapped[float | None] = mapped_column(Float)  # device time of the cause, if any
    kind: Mapped[str] = mapped_column(String(64))  # transition, trip, ack, operator, device, ...
    severity: Mapped[str] = mapped_column(String(16), default="info")  # info | warning | trip | error
    message: Mapped[str] = mapped_column(Text, default="")
    cause: Mapped[str | None] = mapped_column(Text)
    state: Mapped[str | None] = mapped_column(String(64))  # the sequencer state when it happened

    inspection: Mapped[Inspection | None] = relationship(back_populates="events")


class Result(Base):
    __tablename__ = "results"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id"), index=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    analysis: Mapped[dict[str, Any]] = mapped_column(default=dict)
    software_version: Mapped[str] = mapped_column(String(64), default="")
    config_hash: Mapped[str] = mapped_column(String(64), default="")  # sha256 of config + catalogues

    inspection: Mapped[Inspection] = relationship(back_populates="results")


class Ticket(Base):
    __tablename__ = "tickets"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id"), index=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    text: Mapped[str] = mapped_column(Text)
    pdf: Mapped[bytes | None] = mapped_column(LargeBinary)
    pdf_path: Mapped[str | None] = mapped_column(Text)
    backend: Mapped[str | None] = mapped_column(String(32))
    printed_at: Mapped[datetime | None] = mapped_column()  # the latest print (mirrors the prints table)
    print_error: Mapped[str | None] = mapped_column(Text)

    inspection: Mapped[Inspection] = relationship(back_populates="tickets")


class Print(Base):
    """One print (or failed attempt) of a ticket: the original is number 0, reprints 1, 2 ... (revision 0003)."""

    __tablename__ = "prints"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    ticket_id: Mapped[int] = mapped_column(ForeignKey("tickets.id"), index=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id"), index=True)
    number: Mapped[int] = mapped_column(Integer)  # 0: the original; n: REPRINT n
    at: Mapped[datetime] = mapped_column(default=utcnow)
    who: Mapped[str] = mapped_column(String(200), default="")
    backend: Mapped[str] = mapped_column(String(32))
    ok: Mapped[bool] = mapped_column(Boolean)
    message: Mapped[str] = mapped_column(Text, default="")
    paths: Mapped[list[Any]] = mapped_column(default=list)  # files written (file backend)
    mark: Mapped[str] = mapped_column(Text, default="")  # the REPRINT line printed above the ticket

    inspection: Mapped[Inspection] = relationship(back_populates="prints")


class Seal(Base):
    """One link of the seal chain; seals.id is the chain order (docs/log.md, "Sealing").

    ``kind``: ``inspection`` (a closed record), ``ticket`` (a ticket with its seal and PDF), ``print``,
    ``event`` (station level), ``calibration`` or ``station``; ``subject`` names the sealed row (``ticket:7``).
    ``format`` 1: hash = sha256(prev_hash + canonical record), inspections only (before revision 0003);
    format 2: hash = sha256(prev_hash + canonical {format, kind, subject, sealed_at, parts}).
    """

    __tablename__ = "seals"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    inspection_id: Mapped[int | None] = mapped_column(ForeignKey("inspections.id"), unique=True)  # kind inspection
    prev_hash: Mapped[str] = mapped_column(String(64), unique=True)  # unique: the chain cannot fork
    hash: Mapped[str] = mapped_column(String(64), unique=True)
    parts: Mapped[dict[str, Any]] = mapped_column(default=dict)  # digest per part, to name what changed
    sealed_at: Mapped[datetime] = mapped_column(default=utcnow)
    kind: Mapped[str] = mapped_column(String(16), default="inspection", server_default="inspection")
    subject: Mapped[str | None] = mapped_column(String(64))
    format: Mapped[int] = mapped_column(Integer, default=2, server_default="1")
    signature: Mapped[str | None] = mapped_column(String(160))  # Ed25519 over the seal, hex (station key)

    inspection: Mapped[Inspection | None] = relationship(back_populates="seal")


class OutboxEntry(Base):
    """The fleet outbox (revision 0005): a sealed link the office has committed (station.fleet.sync).

    Written only after the office's transaction committed; a seal with no row here (or whose hash differs from
    the row's) is pending."""

    __tablename__ = "uploads"

    seq: Mapped[int] = mapped_column(Integer, primary_key=True)  # seals.id (no foreign key: the outbox never blocks)
    station_id: Mapped[str] = mapped_column(String(64))
    hash: Mapped[str] = mapped_column(String(64))
    sent_at: Mapped[datetime] = mapped_column(default=utcnow)
    office_received_at: Mapped[datetime | None] = mapped_column()
