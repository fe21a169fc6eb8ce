"""Engine and session factory of the station log.

The URL is configurable (a path or an SQLAlchemy URL); the default is an SQLite file. SQLite connections get
WAL journalling, synchronous=NORMAL (a process crash loses nothing committed), foreign keys and a busy timeout.
"""

from __future__ import annotations

import logging
import os
import re
import sqlite3
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, inspect
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

from station.errors import StationError

log = logging.getLogger(__name__)

DEFAULT_DB_PATH = Path("station-log.sqlite")  # the default [log] url of config/station.toml
DB_ENV = "STATION_DB"  # overrides the default path or URL
BUSY_TIMEOUT_MS = 5000


class LogError(StationError):
    """The station log cannot be opened, read or written; the message says what to do."""


class UnknownInspectionError(LogError):
    """No inspection with that id."""


def default_url() -> str:
    return os.environ.get(DB_ENV) or str(DEFAULT_DB_PATH)


def resolve_url(url_or_path: str | os.PathLike[str] | None) -> str:
    """An SQLAlchemy URL from a URL or a file path (None: $STATION_DB or ./station-log.sqlite)."""
    s = os.fspath(url_or_path) if url_or_path is not None else default_url()
    if "://" in s:
        return s
    return "sqlite:///" + str(Path(s).expanduser().resolve())


def sqlite_path(url: str) -> Path | None:
    """The file of an SQLite URL, None for other databases or in-memory SQLite."""
    if not url.startswith("sqlite"):
        return None
    rest = url.split("://", 1)[1]
    if rest in ("", "/", "/:memory:") or ":memory:" in rest:
        return None
    return Path(rest[1:]) if rest.startswith("/") else Path(rest)


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    try:
        cur.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        cur.execute("PRAGMA journal_mode = WAL")
        cur.execute("PRAGMA synchronous = NORMAL")
        cur.execute("PRAGMA foreign_keys = ON")
    finally:
        cur.close()


def make_engine(url_or_path: str | os.PathLike[str] | None = None, *, must_exist: bool = False) -> Engine:
    """An engine for the log. ``must_exist``: refuse to create a new SQLite file (review, verify)."""
    url = resolve_url(url_or_path)
    path = sqlite_path(url)
    if must_exist and url.startswith("sqlite") and (path is None or not path.is_file()):
        raise LogError(
            f"no station database at {path or url}",
            "give the log with --db PATH or --db URL, or set STATION_DB",
        )
    kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000}
        if path is None:
            kwargs["poolclass"] = StaticPool  # one shared in-memory database
        elif not path.parent.is_dir():
            raise LogError(f"cannot create the station database {path}: folder {path.parent} does not exist")
    try:
        engine = create_engine(url, **kwargs)
    except (ArgumentError, NoSuchModuleError) as exc:
        shown = re.sub(r"(?<=:)[^:/@]*(?=@)", "***", f"{url!r} ({exc})")  # never echo a password
        raise LogError(f"not a usable database URL: {shown}", "use a path or e.g. sqlite:///x.db") from None
    except ImportError as exc:  # e.g. postgresql:// without psycopg installed
        raise LogError(
            f"the database driver for {url.split(':', 1)[0]}:// is not installed (no module {exc.name!r})",
            "install it in the station's environment, or use a path or sqlite:///x.db",
        ) from None
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    return engine


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


STATION_TABLES = ("inspections", "raw_samples", "seals", "alembic_version")


def check_station_database(engine: Engine) -> None:
    """Raise LogError unless the database holds the station log's tables."""
    where = engine.url.render_as_string(hide_password=True)
    try:
        names = set(inspect(engine).get_table_names())
    except (DBAPIError, sqlite3.DatabaseError) as exc:
        raise LogError(f"{where} is not a readable database ({exc.__class__.__name__}: {_first_line(exc)})") from None
    missing = [t for t in STATION_TABLES if t not in names]
    if missing:
        raise LogError(
            f"{where} is not a station database (missing tables: {', '.join(missing)})",
            "check the --db path; the station creates its log on first start",
        )


def _first_line(exc: BaseException) -> str:
    orig = getattr(exc, "orig", None)
    return str(orig or exc).splitlines()[0]
