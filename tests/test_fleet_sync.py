"""`station sync` and the outbox against a real PostgreSQL office: every record once, byte-identical, verified;
clear messages for an unregistered station, an unreachable office and bad URLs."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path

import pytest
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from station.cli import main
from station.fleet.sync import Syncer
from station.log import signing
from station.log.repository import LogRepository
from station.office.db import make_office_engine
from station.office.ingest import register_station
from station.office.models import OfficeRecord
from station.office.verify import verify_office
from tests.fleet_util import add_inspection, make_station_log
from tests.test_fleet_bundle import bundles


def _key(db: Path) -> str:
    return signing.read_public(db.parent / signing.PUBLIC_FILE)


def held(engine: Engine, station_id: str) -> dict[int, bytes]:
    with Session(engine) as s:
        rows = s.scalars(select(OfficeRecord).where(OfficeRecord.station_id == station_id))
        return {r.seq: r.payload for r in rows}


def assert_office_equals_station(engine: Engine, db: Path, station_id: str) -> None:
    """Every sealed record exactly once, byte-identical to the station's bundles, verified."""
    want = {b.seq: b.payload for b in bundles(db, station_id)}
    assert held(engine, station_id) == want
    checks = {c.station_id: c for c in verify_office(engine, station_id)}
    assert checks[station_id].ok and not checks[station_id].missing, checks[station_id].problems


@pytest.fixture
def office(office_url: str):
    engine = make_office_engine(office_url)
    yield engine
    engine.dispose()


def test_sync_sends_everything_once_and_then_only_what_is_new(office: Engine, office_url: str, tmp_path: Path):
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1", "B2"))
    register_station(office, "ST-01", _key(db))
    with Syncer(db, office_url, batch_records=4) as syncer:
        first = syncer.sync_once()
        assert first.ok and first.sent == len(bundles(db)) and first.pending == 0, first
        again = syncer.sync_once()
        assert again.ok and again.sent == 0 and again.already_held == 0
        with LogRepository.open(db) as repo:
            add_inspection(repo, "ST-01", "C3")
        assert syncer.pending_count() == 2  # the inspection and its ticket
        third = syncer.sync_once()
        assert third.sent == 2 and third.pending == 0
        st = syncer.status()
        assert st.last_error is None and st.last_ok_at is not None and st.pending == 0 and st.station_id == "ST-01"
    assert_office_equals_station(office, db, "ST-01")


def test_outbox_lost_answer_is_answered_already_held(office: Engine, office_url: str, tmp_path: Path) -> None:
    import sqlite3

    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1",))
    register_station(office, "ST-01", _key(db))
    with Syncer(db, office_url) as syncer:
        n = syncer.sync_once().sent
    con = sqlite3.connect(db)
    con.execute("DELETE FROM uploads")  # as if the office's answer had been lost after its commit
    con.commit()
    con.close()
    with Syncer(db, office_url) as syncer:
        r = syncer.sync_once()
    assert r.ok and r.sent == 0 and r.already_held == n and r.pending == 0
    assert_office_equals_station(office, db, "ST-01")


def test_unregistered_station_and_unreachable_office_are_clear_messages(office_url: str, tmp_path: Path) -> None:
    db = make_station_log(tmp_path / "log.db", "ST-09", plates=("A1",))
    with Syncer(db, office_url) as syncer:
        r = syncer.sync_once()
    assert r.error is not None and "not registered" in r.error and "station office register" in r.error
    assert r.pending > 0
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    with Syncer(db, f"postgresql+psycopg://postgres@127.0.0.1:{port}/office") as syncer:
        r = syncer.sync_once()
        assert r.error is not None and r.error.startswith("cannot reach the office database"), r.error
        assert "password" not in r.error and syncer.status().last_error == r.error


def test_sync_cli_reports_and_exit_codes(
    office: Engine, office_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1",))
    assert main(["sync", "--db", str(db), "--office", office_url, "--once"]) == 1
    err = capsys.readouterr()
    assert "not registered" in err.out + err.err and "Traceback" not in err.err
    pub = str(db.parent / signing.PUBLIC_FILE)
    assert main(["office", "register", "--office", office_url, "--station", "ST-01", "--public-key", pub]) == 0
    capsys.readouterr()
    assert main(["sync", "--db", str(db), "--office", office_url, "--once", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["sent"] > 0 and out["pending"] == 0
    assert main(["sync", "--db", str(db), "--office", "mysql://x@y/z", "--once"]) == 2
    assert "must be PostgreSQL" in capsys.readouterr().err
    assert main(["sync", "--db", str(tmp_path / "none.db"), "--office", office_url, "--once"]) == 2
    assert "no station database" in capsys.readouterr().err
    assert_office_equals_station(office, db, "ST-01")


def test_run_loop_stops_on_request(office: Engine, office_url: str, tmp_path: Path) -> None:
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1",))
    register_station(office, "ST-01", _key(db))
    stop = threading.Event()
    with Syncer(db, office_url) as syncer:
        t = threading.Thread(target=syncer.run, args=(stop, 3600.0), daemon=True)
        t.start()
        deadline = threading.Event()
        for _ in range(600):  # a generous bound, not a speed assertion
            if syncer.status().pending == 0:
                break
            deadline.wait(0.1)
        assert syncer.status().pending == 0 and syncer.status().running
        stop.set()
        t.join(60)
        assert not t.is_alive() and not syncer.status().running
    assert_office_equals_station(office, db, "ST-01")


def test_two_syncers_of_one_station_at_once_store_each_record_once(
    office: Engine, office_url: str, tmp_path: Path
) -> None:
    """The console's background task and a `station sync` run side by side: the office serialises them."""
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1", "B2"))
    register_station(office, "ST-01", _key(db))
    reports: list = []
    barrier = threading.Barrier(2)

    def one() -> None:
        with Syncer(db, office_url, batch_records=2) as syncer:
            barrier.wait(60)
            reports.append(syncer.sync_once())

    threads = [threading.Thread(target=one) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(reports) == 2 and all(r.error is None for r in reports), reports
    assert sum(r.sent for r in reports) == len(bundles(db))  # each stored once, by one or the other
    assert_office_equals_station(office, db, "ST-01")


def test_sync_takes_log_office_and_station_from_the_config(
    office: Engine, office_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1",))
    register_station(office, "ST-01", _key(db))
    cfg = tmp_path / "station.toml"
    cfg.write_text(f'[station]\nid = "ST-01"\n[log]\nurl = "sqlite:///{db}"\n[fleet]\noffice_url = "{office_url}"\n')
    assert main(["sync", "--config", str(cfg), "--json"]) == 0, capsys.readouterr()
    assert json.loads(capsys.readouterr().out)["pending"] == 0
    assert_office_equals_station(office, db, "ST-01")


def test_the_station_seals_while_a_batch_is_on_its_way(office: Engine, office_url: str, tmp_path: Path) -> None:
    """The upload holds no lock on the station log while it talks to the office: an inspection closes and seals
    in the middle of a batch (the writer keeps its own lock), and is sent in the same round."""
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1",))
    register_station(office, "ST-01", _key(db))
    repo = LogRepository.open(db)
    added: list[int] = []

    def mid_batch(batch: list) -> None:
        if not added:
            added.append(add_inspection(repo, "ST-01", "Z9"))

    try:
        with Syncer(db, office_url, batch_records=2, on_batch=mid_batch) as syncer:
            r = syncer.sync_once()
    finally:
        repo.close()
    assert added and r.ok and r.pending == 0, r
    assert_office_equals_station(office, db, "ST-01")


def test_reconcile_after_an_office_restore_sends_what_the_office_lost(
    office: Engine, office_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sqlalchemy import text

    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1", "B2"))
    register_station(office, "ST-01", _key(db))
    assert main(["sync", "--db", str(db), "--office", office_url]) == 0
    with office.begin() as c:  # the office restored from a backup older than the last records
        c.execute(text("DELETE FROM office_inspections WHERE seq >= 5"))
        c.execute(text("DELETE FROM office_records WHERE seq >= 5"))
    capsys.readouterr()
    assert main(["sync", "--db", str(db), "--office", office_url, "--reconcile", "--json"]) == 0
    out = capsys.readouterr()
    lost = len(bundles(db)) - 4
    assert f"{lost} record(s) the office lacks are pending again" in out.err
    assert json.loads(out.out)["sent"] == lost
    assert_office_equals_station(office, db, "ST-01")
