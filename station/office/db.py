"""The office database's engine, with clear messages for a bad URL, an unreachable server or a wrong database."""

from __future__ import annotations

from sqlalchemy import Engine, create_engine, inspect, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError, OperationalError

from station.errors import StationError

MIN_SERVER_VERSION = 150000  # PostgreSQL 15
OFFICE_TABLES = ("office_stations", "office_records", "office_quarantine", "office_inspections")


class OfficeError(StationError):
    """The office database cannot be used; the message says what is wrong and what to do."""


class OfficeUnreachable(OfficeError):  # noqa: N818 - reads as what happened
    """The office server did not answer (network, server down): the station keeps its outbox and retries."""


def safe_url(url: str) -> str:
    """The URL without its password (for messages and the console)."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return "<not a database URL>"


def make_office_engine(url: str, *, pool_size: int = 2) -> Engine:
    """An engine for the office database (``postgresql+psycopg://user:pw@host:port/db``)."""
    try:
        u = make_url(url)
    except ArgumentError:
        raise OfficeError(
            "the office URL is not a database URL", "give the office as postgresql+psycopg://USER:PASSWORD@HOST:PORT/DB"
        ) from None
    if u.get_backend_name() != "postgresql":
        raise OfficeError(
            f"the office database must be PostgreSQL (>= 15), not {u.get_backend_name()!r} ({safe_url(url)})",
            "give the office as postgresql+psycopg://USER:PASSWORD@HOST:PORT/DB",
        )
    if u.drivername == "postgresql":
        u = u.set(drivername="postgresql+psycopg")
    try:
        return create_engine(
            u,
            pool_size=pool_size,
            max_overflow=2,
            pool_pre_ping=True,
            # keepalives: a link that dies without a reset is noticed in about a minute, not hours
            connect_args={
                "connect_timeout": 10,
                "application_name": "tiltdeck",
                "keepalives": 1,
                "keepalives_idle": 30,
                "keepalives_interval": 10,
                "keepalives_count": 3,
            },
        )
    except (ArgumentError, NoSuchModuleError, ImportError) as exc:
        raise OfficeError(
            f"cannot use the office URL {safe_url(url)}: {exc}", "install psycopg (it is in the station's requirements)"
        ) from None


def describe(exc: DBAPIError) -> str:
    """The first line of a driver error."""
    return (str(exc.orig) or exc.__class__.__name__).strip().splitlines()[0]


def unreachable(engine: Engine, exc: DBAPIError) -> OfficeError:
    """The error to raise for a failed connection or statement (OfficeUnreachable when the link is the cause)."""
    where = engine.url.render_as_string(hide_password=True)
    msg = describe(exc)
    if isinstance(exc, OperationalError) or getattr(exc, "connection_invalidated", False):
        return OfficeUnreachable(
            f"cannot reach the office database {where}: {msg}",
            "check the network and that the office server runs; records stay in the outbox and are sent later",
        )
    return OfficeError(f"the office database {where} failed: {msg}")


def check_office(engine: Engine) -> None:
    """Raise OfficeError unless the server is PostgreSQL >= 15 and holds the office schema."""
    where = engine.url.render_as_string(hide_password=True)
    try:
        with engine.connect() as conn:
            version = int(conn.execute(text("SHOW server_version_num")).scalar_one())
            names = set(inspect(conn).get_table_names())
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None
    if version < MIN_SERVER_VERSION:
        raise OfficeError(f"the office server {where} runs PostgreSQL {version // 10000}; the office needs 15 or newer")
    missing = [t for t in OFFICE_TABLES if t not in names]
    if missing:
        raise OfficeError(
            f"{where} is not an office database (missing tables: {', '.join(missing)})",
            "create the schema with `station office init --office URL`",
        )
