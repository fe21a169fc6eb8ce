"""Initial station log: stations, calibrations, inspections, entries, groups, raw samples, events, results,
tickets, seals.

Revision ID: 0001
Revises:
Create Date: 2025-01-01
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "stations",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("software_version", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
    )
    op.create_table(
        "station_calibrations",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("station_id", sa.String(64), sa.ForeignKey("stations.id"), nullable=False),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("channel", sa.String(64), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.Column("recorded_at", sa.DateTime(), nullable=False),
    )
    op.create_index("ix_station_calibrations_station_id", "station_calibrations", ["station_id"])
    op.create_table(
        "inspections",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("station_id", sa.String(64), sa.ForeignKey("stations.id"), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("closed_at", sa.DateTime(), nullable=True),
        sa.Column("operator", sa.String(200), nullable=False),
        sa.Column("vehicle_id", sa.String(100), nullable=False),
        sa.Column("plate", sa.String(32), nullable=True),
        sa.Column("permit", sa.String(100), nullable=True),
        sa.Column("vehicle_class", sa.String(64), nullable=False),
        sa.Column("state", sa.String(64), nullable=False),
        sa.Column("outcome", sa.String(16), nullable=True),
        sa.Column("outcome_reason", sa.Text(), nullable=True),
        sa.Column("station_snapshot", sa.JSON(), nullable=False),
        sa.Column("strip_events", sa.JSON(), nullable=False),
        sa.Column("truth", sa.JSON(), nullable=True),
    )
    op.create_index("ix_inspections_station_id", "inspections", ["station_id"])
    op.create_index("ix_inspections_started_at", "inspections", ["started_at"])
    op.create_index("ix_inspections_plate", "inspections", ["plate"])
    op.create_index("ix_inspections_outcome", "inspections", ["outcome"])
    op.create_table(
        "inspection_entries",
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), primary_key=True),
        sa.Column("entries", sa.JSON(), nullable=False),
        sa.Column("vehicle", sa.JSON(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
    )
    op.create_table(
        "axle_groups",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=False),
        sa.Column("name", sa.String(32), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("geometry", sa.JSON(), nullable=False),
        sa.Column("zero_high_n", sa.Float(), nullable=True),
        sa.Column("zero_low_n", sa.Float(), nullable=True),
        sa.Column("skipped_reason", sa.Text(), nullable=True),
        sa.UniqueConstraint("inspection_id", "name", name="uq_axle_groups_inspection_name"),
    )
    op.create_index("ix_axle_groups_inspection_id", "axle_groups", ["inspection_id"])
    op.create_table(
        "raw_samples",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=False),
        sa.Column("group_id", sa.Integer(), sa.ForeignKey("axle_groups.id"), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("t_s", sa.Float(), nullable=False),
        sa.Column("host_time_s", sa.Float(), nullable=False),
        sa.Column("theta_deg", sa.Float(), nullable=False),
        sa.Column("high_front_n", sa.Float(), nullable=False),
        sa.Column("high_rear_n", sa.Float(), nullable=False),
        sa.Column("low_front_n", sa.Float(), nullable=False),
        sa.Column("low_rear_n", sa.Float(), nullable=False),
        sa.Column("direction", sa.String(8), nullable=False),
    )
    op.create_index("ix_raw_samples_inspection_group_t", "raw_samples", ["inspection_id", "group_id", "t_s"])
    op.create_table(
        "events",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=True),
        sa.Column("station_id", sa.String(64), nullable=True),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("t_s", sa.Float(), nullable=True),
        sa.Column("kind", sa.String(64), nullable=False),
        sa.Column("severity", sa.String(16), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        sa.Column("cause", sa.Text(), nullable=True),
        sa.Column("state", sa.String(64), nullable=True),
    )
    op.create_index("ix_events_inspection_id", "events", ["inspection_id"])
    op.create_table(
        "results",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("analysis", sa.JSON(), nullable=False),
        sa.Column("software_version", sa.String(64), nullable=False),
        sa.Column("config_hash", sa.String(64), nullable=False),
    )
    op.create_index("ix_results_inspection_id", "results", ["inspection_id"])
    op.create_table(
        "tickets",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("text", sa.Text(), nullable=False),
        sa.Column("pdf", sa.LargeBinary(), nullable=True),
        sa.Column("pdf_path", sa.Text(), nullable=True),
        sa.Column("backend", sa.String(32), nullable=True),
        sa.Column("printed_at", sa.DateTime(), nullable=True),
        sa.Column("print_error", sa.Text(), nullable=True),
    )
    op.create_index("ix_tickets_inspection_id", "tickets", ["inspection_id"])
    op.create_table(
        "seals",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=False, unique=True),
        sa.Column("prev_hash", sa.String(64), nullable=False, unique=True),
        sa.Column("hash", sa.String(64), nullable=False, unique=True),
        sa.Column("parts", sa.JSON(), nullable=False),
        sa.Column("sealed_at", sa.DateTime(), nullable=False),
    )


def downgrade() -> None:
    for table in (
        "seals",
        "tickets",
        "results",
        "events",
        "raw_samples",
        "axle_groups",
        "inspection_entries",
        "inspections",
        "station_calibrations",
        "stations",
    ):
        op.drop_table(table)
