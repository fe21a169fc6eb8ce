"""The office schema: station registry with public keys, records, quarantine, inspection headlines.

Revision ID: office_0001
Revises:
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "office_0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TS = sa.DateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "office_stations",
        sa.Column("station_id", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(200), nullable=False, server_default=""),
        sa.Column("public_key", sa.String(64), nullable=False),
        sa.Column("registered_at", TS, nullable=False, server_default=sa.func.now()),
        sa.Column("registered_by", sa.String(200), nullable=False, server_default=""),
    )
    op.create_table(
        "office_records",
        sa.Column("station_id", sa.String(64), sa.ForeignKey("office_stations.station_id"), primary_key=True),
        sa.Column("seq", sa.Integer, primary_key=True),
        sa.Column("hash", sa.String(64), nullable=False),
        sa.Column("prev_hash", sa.String(64), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("subject", sa.String(64)),
        sa.Column("sealed_at", TS, nullable=False),
        sa.Column("signature", sa.String(160)),
        sa.Column("payload", sa.LargeBinary, nullable=False),
        sa.Column("payload_sha256", sa.String(64), nullable=False),
        sa.Column("received_at", TS, nullable=False, server_default=sa.func.now()),
        sa.UniqueConstraint("station_id", "hash", name="uq_office_records_station_hash"),
    )
    op.create_index("ix_office_records_kind", "office_records", ["station_id", "kind"])
    op.create_table(
        "office_quarantine",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("station_id", sa.String(64), nullable=False),
        sa.Column("seq", sa.Integer),
        sa.Column("hash", sa.String(64)),
        sa.Column("payload", sa.LargeBinary, nullable=False),
        sa.Column("payload_sha256", sa.String(64), nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("received_at", TS, nullable=False, server_default=sa.func.now()),
        sa.UniqueConstraint("station_id", "payload_sha256", name="uq_office_quarantine_payload"),
    )
    op.create_table(
        "office_inspections",
        sa.Column("station_id", sa.String(64), primary_key=True),
        sa.Column("inspection_id", sa.Integer, primary_key=True),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("plate", sa.String(32)),
        sa.Column("closed_at", TS),
        sa.Column("outcome", sa.String(16)),
        sa.Column("threshold_g", sa.Float),
        sa.Column("summary", postgresql.JSONB, nullable=False, server_default="{}"),
    )
    op.create_index("ix_office_inspections_plate", "office_inspections", ["plate"])


def downgrade() -> None:
    op.drop_table("office_inspections")
    op.drop_table("office_quarantine")
    op.drop_table("office_records")
    op.drop_table("office_stations")
