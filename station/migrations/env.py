"""Alembic environment: uses the engine handed over by station.log.migrate (no alembic.ini)."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Engine

from station.log.db import make_engine
from station.log.models import Base

config = context.config
target_metadata = Base.metadata


def run_migrations_online() -> None:
    engine = config.attributes.get("engine")
    own = not isinstance(engine, Engine)
    if own:
        engine = make_engine(config.get_main_option("sqlalchemy.url"))
    assert isinstance(engine, Engine)
    try:
        with engine.connect() as connection:
            context.configure(
                connection=connection,
                target_metadata=target_metadata,
                render_as_batch=connection.dialect.name == "sqlite",  # SQLite cannot ALTER most things
            )
            with context.begin_transaction():
                context.run_migrations()
    finally:
        if own:
            engine.dispose()


if context.is_offline_mode():
    context.configure(url=config.get_main_option("sqlalchemy.url"), target_metadata=target_metadata)
    with context.begin_transaction():
        context.run_migrations()
else:
    run_migrations_online()
