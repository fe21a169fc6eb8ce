"""Alembic configured from code (no alembic.ini): ``upgrade(url)`` at start, ``current(url)``, ``head()``.

The migration scripts live in station/migrations (found beside this package, so an editable install works).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util.exc import CommandError
from sqlalchemy import Engine
from sqlalchemy.exc import DBAPIError

from .db import LogError, make_engine

log = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).resolve().parent.parent / "migrations"


def alembic_config(engine: Engine | None = None, scripts: Path = MIGRATIONS_DIR) -> Config:
    """An Alembic Config pointing at ``scripts`` (default station/migrations); the engine is handed to env.py
    directly."""
    cfg = Config()
    cfg.set_main_option("script_location", str(scripts))
    cfg.attributes["engine"] = engine
    return cfg


def head(scripts: Path = MIGRATIONS_DIR) -> str:
    """The newest revision id of the migration scripts in ``scripts``."""
    rev = ScriptDirectory.from_config(alembic_config(scripts=scripts)).get_current_head()
    assert rev is not None
    return rev


def _engine(target: Engine | str | os.PathLike[str] | None) -> tuple[Engine, bool]:
    if isinstance(target, Engine):
        return target, False
    return make_engine(target), True


def upgrade(target: Engine | str | os.PathLike[str] | None = None, revision: str = "head") -> str | None:
    """Bring the log to ``revision`` (default the newest); creates the database if needed. Returns the revision."""
    engine, own = _engine(target)
    try:
        before = current(engine)
        try:
            command.upgrade(alembic_config(engine), revision)
        except CommandError as exc:
            raise LogError(
                f"the station database is at revision {before!r}, which this software does not know ({exc})",
                "update the station software, or use the database with the version that wrote it",
            ) from None
        except DBAPIError as exc:
            raise LogError(
                f"cannot upgrade the station database {engine.url.render_as_string(hide_password=True)}: "
                f"{str(exc.orig).splitlines()[0]}",
                "check that the file is a station database and is writable",
            ) from None
        after = current(engine)
        if after != before:
            log.info("station log upgraded from %s to %s", before, after)
        return after
    finally:
        if own:
            engine.dispose()


def current(target: Engine | str | os.PathLike[str] | None = None) -> str | None:
    """The revision the database is at (None: not under Alembic / empty)."""
    engine, own = _engine(target)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    except DBAPIError as exc:
        raise LogError(
            f"{engine.url.render_as_string(hide_password=True)} is not a readable database "
            f"({str(exc.orig).splitlines()[0]})"
        ) from None
    finally:
        if own:
            engine.dispose()
