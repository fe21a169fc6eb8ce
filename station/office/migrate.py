"""Alembic for the office schema, configured from code (scripts in station/office/migrations; version table
``office_alembic_version``, so an office schema can share a database with other tables)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.util.exc import CommandError
from sqlalchemy import Engine, text
from sqlalchemy.exc import DBAPIError

from station.log import migrate as log_migrate

from .db import MIN_SERVER_VERSION, OfficeError, unreachable

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
VERSION_TABLE = "office_alembic_version"


def alembic_config(engine: Engine | None = None) -> Config:
    return log_migrate.alembic_config(engine, MIGRATIONS_DIR)


def head() -> str:
    return log_migrate.head(MIGRATIONS_DIR)


def current(engine: Engine) -> str | None:
    """The office schema's revision (None: no office schema yet)."""
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn, opts={"version_table": VERSION_TABLE}).get_current_revision()
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None


def upgrade(engine: Engine, revision: str = "head") -> str | None:
    """Create or bring the office schema to ``revision``; returns the revision reached."""
    try:
        with engine.connect() as conn:
            version = int(conn.execute(text("SHOW server_version_num")).scalar_one())
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None
    if version < MIN_SERVER_VERSION:
        raise OfficeError(f"the office needs PostgreSQL 15 or newer; this server runs {version // 10000}")
    before = current(engine)
    try:
        command.upgrade(alembic_config(engine), revision)
    except CommandError as exc:
        raise OfficeError(
            f"the office database is at revision {before!r}, which this software does not know ({exc})",
            "update the station software on this machine",
        ) from None
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None
    return current(engine)
