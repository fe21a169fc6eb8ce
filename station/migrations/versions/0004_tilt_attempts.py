"""Tilt attempts: every tilt of an axle group with its time window, how it ended and whether the verdict used it,
so the replay analyses the very samples the station analysed.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # groups logged before this revision have no attempts: their replay reads every tilt sample, as before
    with op.batch_alter_table("axle_groups") as batch:
        batch.add_column(sa.Column("tilt_attempts", sa.JSON(), nullable=False, server_default="[]"))


def downgrade() -> None:
    with op.batch_alter_table("axle_groups") as batch:
        batch.drop_column("tilt_attempts")
