"""The throwaway PostgreSQL cluster itself: reachable on loopback and on its Unix socket, survives a restart."""

from __future__ import annotations

import pytest
import sqlalchemy as sa

from tests.pg_cluster import PgCluster, PgUnavailable, find_bindir


def _version(url: str) -> int:
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return int(conn.execute(sa.text("SHOW server_version_num")).scalar_one())
    finally:
        engine.dispose()


def test_cluster_loopback_and_socket(pg_cluster: PgCluster, pg_url: str) -> None:
    assert pg_url.startswith("postgresql+psycopg://") and "127.0.0.1" in pg_url
    assert _version(pg_url) >= 150000
    assert _version(pg_cluster.socket_url()) >= 150000


def test_missing_binaries_give_a_clear_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PG_BINDIR", "/nonexistent/bin")
    with pytest.raises(PgUnavailable, match="PG_BINDIR=/nonexistent/bin holds no initdb"):
        find_bindir()


def test_restart_keeps_committed_data(pg_cluster: PgCluster, pg_url: str) -> None:
    engine = sa.create_engine(pg_url, pool_pre_ping=True)
    try:
        with engine.begin() as conn:
            conn.execute(sa.text("CREATE TABLE t (x int)"))
            conn.execute(sa.text("INSERT INTO t VALUES (42)"))
        pg_cluster.restart("immediate")  # like a crash: a commit the client saw must survive
        with engine.connect() as conn:
            assert conn.execute(sa.text("SELECT x FROM t")).scalar_one() == 42
    finally:
        engine.dispose()
