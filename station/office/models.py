"""SQLAlchemy models of the office database (PostgreSQL >= 15; docs/fleet.md, "The office").

``office_records`` holds each station's sealed links as the record bundles' canonical bytes (the station's
own, byte for byte) with the seal's fields as columns for queries; ``office_inspections`` is filled from the
inspection payloads at ingest for queries (loads in N, CG heights in m, threshold in g). The schema is created
and changed only by the migrations in station/office/migrations.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


def utcnow() -> datetime:
    return datetime.now(UTC)


class OfficeBase(DeclarativeBase):
    type_annotation_map = {
        datetime: DateTime(timezone=True),
        dict[str, Any]: JSON().with_variant(JSONB(), "postgresql"),
    }


class OfficeStation(OfficeBase):
    """A registered station and its Ed25519 public key (hex of the 32 raw bytes)."""

    __tablename__ = "office_stations"

    station_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    public_key: Mapped[str] = mapped_column(String(64))
    registered_at: Mapped[datetime] = mapped_column(default=utcnow)
    registered_by: Mapped[str] = mapped_column(String(200), default="")


class OfficeRecord(OfficeBase):
    """One sealed link of one station, exactly as the station bundled it."""

    __tablename__ = "office_records"
    __table_args__ = (
        UniqueConstraint("station_id", "hash", name="uq_office_records_station_hash"),
        Index("ix_office_records_kind", "station_id", "kind"),
    )

    station_id: Mapped[str] = mapped_column(ForeignKey("office_stations.station_id"), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    hash: Mapped[str] = mapped_column(String(64))
    prev_hash: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(16))
    subject: Mapped[str | None] = mapped_column(String(64))
    sealed_at: Mapped[datetime] = mapped_column()
    signature: Mapped[str | None] = mapped_column(String(160))
    payload: Mapped[bytes] = mapped_column(LargeBinary)
    payload_sha256: Mapped[str] = mapped_column(String(64))
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class OfficeQuarantine(OfficeBase):
    """An upload not merged: unknown station or key, broken chain, bad signature or parts, or refused content."""

    __tablename__ = "office_quarantine"
    __table_args__ = (UniqueConstraint("station_id", "payload_sha256", name="uq_office_quarantine_payload"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    station_id: Mapped[str] = mapped_column(String(64))  # as claimed by the upload
    seq: Mapped[int | None] = mapped_column(Integer)
    hash: Mapped[str | None] = mapped_column(String(64))
    payload: Mapped[bytes] = mapped_column(LargeBinary)
    payload_sha256: Mapped[str] = mapped_column(String(64))
    reason: Mapped[str] = mapped_column(Text)
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class OfficeInspection(OfficeBase):
    """An inspection record's headline, for queries; ``summary``: per-group loads (N) and CG heights (m)."""

    __tablename__ = "office_inspections"
    __table_args__ = (Index("ix_office_inspections_plate", "plate"),)

    station_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    inspection_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    seq: Mapped[int] = mapped_column(Integer)
    plate: Mapped[str | None] = mapped_column(String(32))
    closed_at: Mapped[datetime | None] = mapped_column()
    outcome: Mapped[str | None] = mapped_column(String(16))
    threshold_g: Mapped[float | None] = mapped_column(Float)
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)
