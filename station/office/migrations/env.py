"""Alembic environment of the office schema: uses the engine handed over by station.office.migrate."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Engine

from station.office.migrate import VERSION_TABLE
from station.office.models import OfficeBase

config = context.config
engine = config.attributes.get("engine")
assert isinstance(engine, Engine), "run the office migrations through station.office.migrate.upgrade"
with engine.connect() as connection:
    context.configure(connection=connection, target_metadata=OfficeBase.metadata, version_table=VERSION_TABLE)
    with context.begin_transaction():
        context.run_migrations()
