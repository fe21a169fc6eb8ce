"""Fault tests of the upload (issue 13): the link cut at random bytes by a loopback proxy, the office server
restarted in the middle of a batch, `station sync` SIGKILLed mid-sync. After recovery the office holds every
sealed record exactly once, byte-identical to the station's bundles, verified; the station log is intact."""

from __future__ import annotations

import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, event, func, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from station.fleet.sync import Syncer
from station.log import signing
from station.office.db import make_office_engine
from station.office.ingest import register_station
from station.office.models import OfficeRecord
from tests.fleet_util import make_station_log
from tests.net_proxy import CuttingProxy
from tests.pg_cluster import PgCluster
from tests.test_fleet_bundle import bundles
from tests.test_fleet_sync import assert_office_equals_station

SEED = int(os.environ.get("FLEET_FAULT_SEED", "1913"))


@pytest.fixture
def office(office_url: str):
    engine = make_office_engine(office_url)
    yield engine
    engine.dispose()


def _station(tmp_path: Path, office: Engine, plates: tuple[str, ...]) -> Path:
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=plates)
    register_station(office, "ST-01", signing.read_public(db.parent / signing.PUBLIC_FILE))
    return db


def _intact(db: Path) -> None:
    con = sqlite3.connect(db)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        con.close()


def _until_done(syncer: Syncer, before_round: Any, max_rounds: int = 400) -> int:
    """Sync rounds until every record is at the office; returns how many rounds failed."""
    for failed in range(max_rounds):
        before_round()
        r = syncer.sync_once()
        if r.ok and r.pending == 0:
            return failed
        assert r.error is not None and not r.refused, r  # a dropped link is an error, never a refusal
    raise AssertionError(f"not synced after {max_rounds} rounds")


def test_link_cut_at_random_bytes_loses_and_duplicates_nothing(
    pg_cluster: PgCluster, office: Engine, office_url: str, tmp_path: Path
) -> None:
    db = _station(tmp_path, office, ("A1", "B2", "C3"))
    rng = random.Random(SEED)

    def arm() -> None:  # a cut early in the conversation (connect, registry check) or anywhere in a batch
        proxy.arm(rng.randint(1, 2000) if rng.random() < 0.3 else rng.randint(2000, 60000))

    with CuttingProxy(pg_cluster.port) as proxy:
        url = make_url(office_url).set(port=proxy.port).render_as_string(hide_password=False)
        with Syncer(db, url, batch_records=2) as syncer:
            failed = _until_done(syncer, arm)
        assert proxy.cuts >= 3 and failed >= 3, (proxy.cuts, failed, SEED)  # the link did drop, mid-upload
    assert_office_equals_station(office, db, "ST-01")
    _intact(db)


def test_answer_lost_after_the_office_committed_is_answered_already_held(
    pg_cluster: PgCluster, office: Engine, office_url: str, tmp_path: Path
) -> None:
    db = _station(tmp_path, office, ("A1", "B2"))
    with CuttingProxy(pg_cluster.port) as proxy:
        url = make_url(office_url).set(port=proxy.port).render_as_string(hide_password=False)
        with Syncer(db, url, batch_records=3) as syncer:
            proxy.arm_answer_lost(b"COMMIT\x00")  # the batch's commit reaches the office, its answer is lost
            lost = syncer.sync_once()
            assert lost.error is not None and lost.sent == 0 and proxy.cuts == 1, lost
            _wait_until(lambda: _office_idle(office))  # the office has carried out the COMMIT it was sent (load)
            assert _held(office) == 3  # committed at the office, not marked sent at the station
            again = syncer.sync_once()
    assert again.ok and again.already_held == 3 and again.pending == 0, again
    assert_office_equals_station(office, db, "ST-01")


def test_office_restarted_mid_batch(pg_cluster: PgCluster, office: Engine, office_url: str, tmp_path: Path) -> None:
    db = _station(tmp_path, office, ("A1", "B2", "C3"))
    rng = random.Random(SEED + 1)
    plan = {"statements_left": -1, "restarts": 0}

    with Syncer(db, office_url, batch_records=3) as syncer:

        @event.listens_for(syncer.office_engine, "before_cursor_execute")
        def _crash(*_: Any) -> None:
            if plan["statements_left"] == 0 and plan["restarts"] < 3:
                plan["restarts"] += 1
                pg_cluster.restart("immediate")  # like a crash: the open transaction is lost
            plan["statements_left"] -= 1

        def arm() -> None:
            plan["statements_left"] = rng.randint(2, 14)  # past the registry check: inside a batch

        failed = _until_done(syncer, arm)
    assert plan["restarts"] == 3 and failed >= 3
    assert_office_equals_station(office, db, "ST-01")


# `station sync` itself (its own parser and run: the other commands' imports would only slow the child's start)
CHILD = (
    "import argparse, sys; from station.cli import sync; p = argparse.ArgumentParser(); sync.add_arguments(p); "
    "sys.exit(sync.run(p.parse_args(sys.argv[1:])))"
)


def _held(office: Engine) -> int:
    with Session(office) as s:
        return int(s.scalar(select(func.count()).select_from(OfficeRecord)) or 0)


def _kill(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(60)
    assert proc.returncode == -signal.SIGKILL


def _wait(pred: Any, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 120  # a generous bound on a predicate, not a speed assertion
    while not pred() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert pred() and proc.poll() is None, "station sync ended or stalled by itself"


def _wait_until(pred: Any) -> None:
    deadline = time.monotonic() + 120  # a generous bound on a predicate, not a speed assertion
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert pred()


def _office_idle(office: Engine) -> bool:
    """No other session of the office database is inside a statement or a transaction (a COMMIT it was sent has
    been carried out)."""
    with office.connect() as c:
        busy = c.scalar(
            text(
                "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() "
                "AND pid <> pg_backend_pid() AND state IS DISTINCT FROM 'idle'"
            )
        )
    return int(busy or 0) == 0


@pytest.mark.timeout(600)
def test_sync_sigkilled_mid_sync(pg_cluster: PgCluster, office: Engine, office_url: str, tmp_path: Path) -> None:
    db = _station(tmp_path, office, ("A1", "B2", "C3"))
    total = len(bundles(db))
    rng = random.Random(SEED + 2)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}

    def child(url: str) -> subprocess.Popen[bytes]:
        argv = [sys.executable, "-c", CHILD, "--db", str(db), "--office", url, "--batch", "1", "--loop"]
        return subprocess.Popen([*argv, "--interval", "3600"], env=env, stdout=subprocess.DEVNULL)

    # 1: killed inside the office's transaction of its first-th batch (the record sent, not committed); where it
    # stops is set by the proxy, not by how fast the host runs the child
    first = rng.randint(1, total // 2)
    with CuttingProxy(pg_cluster.port) as proxy:
        proxy.stall_after(b"INSERT INTO office_records", first)
        proc = child(make_url(office_url).set(port=proxy.port).render_as_string(hide_password=False))
        try:
            _wait(proxy.stalled.is_set, proc)
        finally:
            _kill(proc)
    _intact(db)
    _wait_until(lambda: _office_idle(office))  # the office rolled the cut transaction back
    assert _held(office) == first - 1
    # 2: killed at the worst point: the office committed its k-th record, the answer has not reached the station
    with CuttingProxy(pg_cluster.port) as proxy:
        done = _held(office)
        k = rng.randint(1, max(1, total - done - 1))
        proxy.stall_after(b"COMMIT\x00", k)
        proc = child(make_url(office_url).set(port=proxy.port).render_as_string(hide_password=False))
        try:
            _wait(proxy.stalled.is_set, proc)
            # the k-th batch reached the office and was committed there (a batch re-offering a record the first
            # kill left unanswered commits too, so the count of records alone cannot say when) ...
            _wait(lambda: _office_idle(office), proc)
        finally:
            _kill(proc)  # ... and the station dies before it hears so
    _intact(db)
    assert _held(office) < total  # killed mid-sync
    with Syncer(db, office_url) as syncer:  # the next run completes it
        r = syncer.sync_once()
    assert r.ok and r.pending == 0 and r.already_held >= 1, r  # the unanswered record: held, not duplicated
    assert_office_equals_station(office, db, "ST-01")
