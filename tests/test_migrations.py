"""Alembic migrations, configured from code: empty database, a 0001 database with data, unknown revisions."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from station.log.db import LogError, make_engine
from station.log.migrate import MIGRATIONS_DIR, current, head, upgrade
from station.log.models import Base
from station.log.repository import LogRepository


def test_scripts_are_found_beside_the_package_without_an_ini_file() -> None:
    assert (MIGRATIONS_DIR / "env.py").is_file()
    assert (MIGRATIONS_DIR / "versions" / "0001_initial.py").is_file()
    assert head() == "0005"


def test_an_empty_database_upgrades_to_a_schema_equal_to_the_models(tmp_path: Path) -> None:
    db = tmp_path / "new.db"
    assert current(db) is None
    assert upgrade(db) == head()
    engine = make_engine(db)
    try:
        with engine.connect() as conn:
            assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    finally:
        engine.dispose()
    assert upgrade(db) == head()  # a second start changes nothing


def test_a_0001_database_with_data_upgrades_and_keeps_its_data(tmp_path: Path) -> None:
    db = tmp_path / "old.db"
    assert upgrade(db, "0001") == "0001"
    con = sqlite3.connect(db)
    try:
        cols = [r[1] for r in con.execute("PRAGMA table_info(station_calibrations)")]
        assert "operator" not in cols
        con.execute("INSERT INTO stations VALUES ('ST-01', 'North', '0.0.9', '2024-01-01 00:00:00')")
        con.execute(
            "INSERT INTO station_calibrations (station_id, kind, channel, value, recorded_at) "
            "VALUES ('ST-01', 'span', 'high_front', 1.0021, '2024-01-01 08:00:00')"
        )
        con.execute(
            "INSERT INTO inspections (station_id, started_at, operator, vehicle_id, plate, permit, vehicle_class, "
            "state, outcome, station_snapshot, strip_events) VALUES ('ST-01', '2024-01-02 09:00:00', 'old op', "
            "'V1', 'OLD1', 'PRM-9', 'general', 'done', 'PASS', '{}', '[]')"
        )
        con.commit()
    finally:
        con.close()
    assert upgrade(db) == head()
    engine = make_engine(db)
    try:
        insp = inspect(engine)
        assert "operator" in [c["name"] for c in insp.get_columns("station_calibrations")]
        assert "ix_inspections_permit" in [i["name"] for i in insp.get_indexes("inspections")]
    finally:
        engine.dispose()
    with LogRepository.open(db, create=False) as repo:
        cals = repo.calibrations("ST-01")
        assert cals[0]["value"] == 1.0021 and cals[0]["operator"] is None
        repo.add_calibration("ST-01", "inclinometer-zero", "deck", 0.0012, "A. Tech")
        assert repo.calibrations("ST-01")[1]["operator"] == "A. Tech"
        (old,) = repo.list_inspections(plate="OLD1")
        assert old.permit == "PRM-9" and old.operator == "old op"


def test_a_database_from_newer_software_gets_a_clear_message(tmp_path: Path) -> None:
    db = tmp_path / "future.db"
    upgrade(db)
    con = sqlite3.connect(db)
    con.execute("UPDATE alembic_version SET version_num = '0099'")
    con.commit()
    con.close()
    with pytest.raises(LogError, match="0099") as exc:
        upgrade(db)
    assert "update the station software" in exc.value.user_message


def test_a_file_that_is_not_a_database_gets_a_clear_message(tmp_path: Path) -> None:
    bad = tmp_path / "notes.db"
    bad.write_text("these are not the tables you are looking for\n" * 20)
    with pytest.raises(LogError, match="not a readable database"):
        upgrade(bad)
