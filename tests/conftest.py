"""Shared fixtures. The PostgreSQL ones start one throwaway cluster per session, only when a test asks for it."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.pg_cluster import PgCluster, PgUnavailable

_db_numbers = itertools.count(1)


def pytest_configure(config: pytest.Config) -> None:
    """Before any test process starts (in xdist's controller, or the one process): compile the roll model's numba
    kernels into their cache where nothing was compiled since model/kernel.py last changed (~30 s of CPU, once per
    checkout), so that no worker, and no station subprocess a test starts, compiles them within a test's budget."""
    if hasattr(config, "workerinput"):
        return
    from model.rollmodel import kernels_compiled
    from model.rollover import compile_kernels
    from model.vehicle import load_vehicle_toml

    if not kernels_compiled():
        compile_kernels(load_vehicle_toml(Path(__file__).resolve().parents[1] / "config" / "vehicles" / "test1.toml"))


@pytest.fixture(scope="session", autouse=True)
def _station_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Every test process gets its own station data directory (PIN, keys), never ~/.local/share/tiltdeck."""
    mp = pytest.MonkeyPatch()
    mp.setenv("TILTDECK_DATA_DIR", str(tmp_path_factory.mktemp("station-data")))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[PgCluster]:
    """The session's PostgreSQL cluster (loopback + Unix socket). Fails, not skips, where PostgreSQL is missing."""
    try:
        cluster = PgCluster()
        cluster.start()
    except PgUnavailable as exc:
        pytest.fail(str(exc), pytrace=False)
    try:
        yield cluster
    finally:
        cluster.destroy()


@pytest.fixture
def pg_url(pg_cluster: PgCluster) -> Iterator[str]:
    """A fresh, empty database in the session cluster: its SQLAlchemy URL (``postgresql+psycopg://...``)."""
    name = f"t{next(_db_numbers)}"
    url = pg_cluster.create_database(name)
    yield url
    if pg_cluster.running:
        pg_cluster.drop_database(name)


@pytest.fixture(scope="session")
def office_template(pg_cluster: PgCluster) -> str:
    """A database with the office schema migrated once per session: the template of ``office_url``."""
    from station.office.db import make_office_engine
    from station.office.migrate import upgrade

    name = "office_template"
    url = pg_cluster.create_database(name)
    engine = make_office_engine(url)
    try:
        upgrade(engine)
    finally:
        engine.dispose()
    return name


@pytest.fixture
def office_url(pg_cluster: PgCluster, office_template: str) -> Iterator[str]:
    """A fresh office database (the schema at head, no stations): its SQLAlchemy URL."""
    name = f"office{next(_db_numbers)}"
    url = pg_cluster.create_database(name, template=office_template)
    yield url
    if pg_cluster.running:
        pg_cluster.drop_database(name)
