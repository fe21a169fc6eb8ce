"""Who did a calibration (station_calibrations.operator) and an index to find inspections by permit.

Revision ID: 0002
Revises: 0001
Create Date: 2025-01-02
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Calibrations made before this revision have no recorded operator: NULL, shown as "unknown".
    with op.batch_alter_table("station_calibrations") as batch:
        batch.add_column(sa.Column("operator", sa.String(200), nullable=True))
    op.create_index("ix_inspections_permit", "inspections", ["permit"])


def downgrade() -> None:
    op.drop_index("ix_inspections_permit", table_name="inspections")
    with op.batch_alter_table("station_calibrations") as batch:
        batch.drop_column("operator")
