"""docs/fleet-roles.sql on a real PostgreSQL: a station's role uploads, but cannot change, delete or read another
station's records; the office role reads everything."""

from __future__ import annotations

import itertools
from pathlib import Path

import psycopg
import pytest
from sqlalchemy.engine import make_url

from station.fleet.sync import Syncer
from station.log import signing
from station.office.db import make_office_engine
from station.office.ingest import register_station
from station.office.quality import load_from_office
from tests.fleet_util import make_station_log

ROLES_SQL = Path(__file__).resolve().parents[1] / "docs" / "fleet-roles.sql"
_n = itertools.count(1)


def _dsn(url: str, user: str | None = None) -> str:
    u = make_url(url)
    if user is not None:
        u = u.set(username=user)
    return u.set(drivername="postgresql").render_as_string(hide_password=False)


def test_station_role_can_only_insert_its_own(tmp_path: Path, office_url: str) -> None:
    k = next(_n)
    a, b = f"ST-RA{k}", f"ST-RB{k}"  # roles are cluster-wide: names of this test only
    with psycopg.connect(_dsn(office_url), autocommit=True) as conn:
        conn.execute(ROLES_SQL.read_text())
        conn.execute(ROLES_SQL.read_text())  # idempotent
        for role in (a, b):
            conn.execute(f'CREATE ROLE "{role}" LOGIN IN ROLE tiltdeck_station')
    engine = make_office_engine(office_url)
    try:
        for sid in (a, b):
            (tmp_path / sid).mkdir()
            db = make_station_log(tmp_path / sid / "log.db", sid, plates=("P1",))
            register_station(engine, sid, signing.read_public(db.parent / signing.PUBLIC_FILE))
            as_station = make_url(office_url).set(username=sid).render_as_string(hide_password=False)
            with Syncer(db, as_station, sid) as syncer:
                r = syncer.sync_once()
            assert r.error is None and r.pending == 0 and r.sent > 0, r.error
        # the office role sees both stations
        insp, _, _ = load_from_office(office_url)
        assert sorted({i.station_id for i in insp}) == [a, b]
    finally:
        engine.dispose()
    with psycopg.connect(_dsn(office_url, a), autocommit=True) as conn:
        own = conn.execute("SELECT count(*) FROM office_records").fetchone()
        assert own is not None and own[0] > 0
        other = conn.execute("SELECT count(*) FROM office_records WHERE station_id = %s", (b,)).fetchone()
        assert other == (0,)  # row level security: another station's records are invisible
        for stmt in (
            "UPDATE office_records SET kind = 'x'",
            "DELETE FROM office_records",
            "DELETE FROM office_inspections",
            "TRUNCATE office_records",
            "UPDATE office_stations SET public_key = repeat('0', 64)",
        ):
            with pytest.raises(psycopg.errors.InsufficientPrivilege):
                conn.execute(stmt)
        with pytest.raises(psycopg.errors.InsufficientPrivilege):  # a row under another station's id
            conn.execute(
                "INSERT INTO office_records (station_id, seq, hash, prev_hash, kind, sealed_at, payload, "
                "payload_sha256) VALUES (%s, 999, 'h', 'p', 'event', now(), 'x', 's')",
                (b,),
            )
