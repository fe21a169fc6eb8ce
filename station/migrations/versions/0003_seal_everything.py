"""Seal everything: seals become a chain of links of several kinds (inspection, ticket, print, event,
calibration, station) with a format number and a signature; every print of a ticket is a row of its own.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Seals written before this revision are format 1 (an inspection's record hashed whole) and stay valid.
    with op.batch_alter_table("seals") as batch:
        batch.alter_column("inspection_id", existing_type=sa.Integer(), nullable=True)
        batch.add_column(sa.Column("kind", sa.String(16), nullable=False, server_default="inspection"))
        batch.add_column(sa.Column("subject", sa.String(64), nullable=True))
        batch.add_column(sa.Column("format", sa.Integer(), nullable=False, server_default="1"))
        batch.add_column(sa.Column("signature", sa.String(160), nullable=True))
    op.create_table(
        "prints",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("ticket_id", sa.Integer(), sa.ForeignKey("tickets.id"), nullable=False),
        sa.Column("inspection_id", sa.Integer(), sa.ForeignKey("inspections.id"), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("who", sa.String(200), nullable=False),
        sa.Column("backend", sa.String(32), nullable=False),
        sa.Column("ok", sa.Boolean(), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        sa.Column("paths", sa.JSON(), nullable=False),
        sa.Column("mark", sa.Text(), nullable=False),
    )
    op.create_index("ix_prints_ticket_id", "prints", ["ticket_id"])
    op.create_index("ix_prints_inspection_id", "prints", ["inspection_id"])
    # Prints made before this revision are known only from the ticket row (printed_at, backend, pdf_path):
    # they are not moved here, and review shows them as the old software kept them (unsealed).


def downgrade() -> None:
    op.drop_index("ix_prints_inspection_id", table_name="prints")
    op.drop_index("ix_prints_ticket_id", table_name="prints")
    op.drop_table("prints")
    op.execute("DELETE FROM seals WHERE kind != 'inspection' OR format != 1")
    with op.batch_alter_table("seals") as batch:
        batch.drop_column("signature")
        batch.drop_column("format")
        batch.drop_column("subject")
        batch.drop_column("kind")
        batch.alter_column("inspection_id", existing_type=sa.Integer(), nullable=False)
