"""Every outcome sealed (abort, crash recovery, not assessed), one writer per log, owner-and-group files, a
read-only copy verified, every print logged and marked (issue 14 items 9-10, issue 11 items 6 and 8)."""

from __future__ import annotations

import os
import shutil
import sqlite3
import stat
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from station.cli import main
from station.inspection import RepositoryLog
from station.log import signing
from station.log.anchor import anchor_path_for
from station.log.lock import LogBusyError
from station.log.migrate import upgrade
from station.log.repository import LogRepository
from station.ticket import FileBackend, issue_ticket, reprint
from tests.test_log_models import FRONT_AXLES, populate
from tests.test_log_tamper import _ticket

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "log.db"


@pytest.fixture
def repo(db: Path) -> Iterator[LogRepository]:
    r = LogRepository.open(db)
    yield r
    r.close()


def _verify(capsys: pytest.CaptureFixture[str], db: Path, *extra: str) -> tuple[int, str]:
    code = main(["verify-log", "--db", str(db), *extra])
    return code, capsys.readouterr().out


def _store(repo: LogRepository) -> RepositoryLog:
    return RepositoryLog(repo, "ST-01", None, software_version="test")


def _weighed(store: RepositoryLog) -> int:
    iid = store.begin({"operator": "J. Smith", "vehicle_id": "VIN9", "vehicle_class": "general"})
    gid = store.group(iid, "front")
    store.group_weighed(gid, 30e3, 31e3, FRONT_AXLES)
    store.event(iid, 1.0, "transition", "weighing -> ready")
    return iid


# --- every outcome is sealed ---------------------------------------------------------------------
def test_an_operator_abort_is_sealed_with_a_record_of_what_was_measured(repo: LogRepository, db: Path, capsys):
    store = _store(repo)
    try:
        iid = _weighed(store)
        store.close(iid, None, {"outcome": "aborted", "reason": "operator abort (F8): driver left"})
    finally:
        store.stop()
    d = repo.get_inspection(iid)
    assert d.summary.outcome == "ABORTED" and d.summary.seal_hash is not None
    (t,) = d.tickets
    assert "VERDICT: ABORTED" in t.text and "driver left" in t.text and "3,059" in t.text  # 30 kN high pads, kg
    assert d.summary.seal_hash[:16] in t.text and f"log seal #{d.seal_seq}" in t.text and not d.prints
    code, out = _verify(capsys, db)
    assert code == 0 and "ABORTED 1" in out and "not sealed" not in out


def test_not_assessed_without_a_ticket_is_sealed(repo: LogRepository, db: Path, capsys) -> None:
    store = _store(repo)
    try:
        iid = _weighed(store)
        store.close(iid, None, {"outcome": "done", "not_assessed": ["trailer not measured: too long"]})
    finally:
        store.stop()
    assert repo.get_inspection(iid).summary.outcome == "NOT_ASSESSED"
    code, out = _verify(capsys, db)
    assert code == 0 and "NOT_ASSESSED 1" in out


def test_crash_recovery_seals_the_open_inspection(db: Path, capsys) -> None:
    with LogRepository.open(db) as repo:
        store = _store(repo)
        iid = _weighed(store)
        store.flush()
        store.stop()  # the station "dies" here: the inspection stays open
    code, out = _verify(capsys, db)
    assert code == 0 and f"open, not sealed yet: inspection(s) {iid}" in out  # open is not broken
    with LogRepository.open(db) as repo:
        store = _store(repo)
        try:
            assert store.recover_open() == [iid]
        finally:
            store.stop()
        d = repo.get_inspection(iid)
        assert d.summary.outcome == "ABORTED" and "restart" in (d.summary.outcome_reason or "")
        assert any(e.kind == "recovery" for e in d.events) and d.tickets
    code, out = _verify(capsys, db)
    assert code == 0 and "ABORTED 1" in out, out


def test_an_aborted_record_prints_on_request_as_the_original(repo: LogRepository, tmp_path: Path) -> None:
    store = _store(repo)
    try:
        iid = _weighed(store)
        store.close(iid, None, {"outcome": "aborted", "reason": "E-STOP"})
    finally:
        store.stop()
    out = reprint(repo, iid, FileBackend(tmp_path / "t"), who="J. Smith")
    assert out.ok and "VERDICT: ABORTED" in (tmp_path / "t" / f"ticket-{iid:06d}.txt").read_text()
    (p,) = repo.get_inspection(iid).prints
    assert p.number == 0 and p.who == "J. Smith" and p.ok
    assert repo.verify().ok


def test_a_legacy_log_with_unsealed_aborted_records_is_sealed_late_at_start(tmp_path: Path, capsys) -> None:
    db = tmp_path / "old.db"
    upgrade(db, "0002")
    con = sqlite3.connect(db)
    con.execute("INSERT INTO stations VALUES ('ST-01', 'North', '0.0.9', '2024-01-01 00:00:00')")
    con.execute(
        "INSERT INTO inspections (station_id, started_at, closed_at, operator, vehicle_id, vehicle_class, state, "
        "outcome, outcome_reason, station_snapshot, strip_events) VALUES ('ST-01', '2024-01-02 09:00:00', "
        "'2024-01-02 09:05:00', 'op', 'V1', 'general', 'done', 'ABORTED', 'operator abort', '{}', '[]')"
    )
    con.execute(
        "INSERT INTO events (station_id, at, kind, severity, message) VALUES ('ST-01', '2024-01-02', 'x', 'info', 'y')"
    )
    con.commit()
    con.close()
    code, out = _verify(capsys, db)
    assert code == 1 and "closed (ABORTED) but not sealed" in out  # what older software left behind
    LogRepository.open(db).close()  # a station start
    code, out = _verify(capsys, db)
    assert code == 0 and "ABORTED 1" in out and "sealed late" in out


def test_two_writers_racing_in_one_process_seal_every_record(db: Path, capsys) -> None:
    a, b = LogRepository.open(db), LogRepository.open(db)  # two repositories, one lock (same process)
    errors: list[BaseException] = []

    def run(repo: LogRepository) -> None:
        try:
            for _ in range(12):
                iid = repo.create_inspection("ST-01", operator="x", vehicle_id="V")
                issue_ticket(repo, iid, _ticket(), None)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(r,)) for r in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    a.close()
    b.close()
    assert not errors
    code, out = _verify(capsys, db)
    assert code == 0 and "24 sealed inspection(s) (PASS 24)" in out


# --- one writer per log file ---------------------------------------------------------------------
HOLDER = textwrap.dedent(
    """
    import sys
    from station.log.repository import LogRepository
    repo = LogRepository.open(sys.argv[1])
    print("ready", flush=True)
    sys.stdin.read()
    repo.close()
    """
)


def test_a_second_writer_is_refused_with_a_clear_message(db: Path, tmp_path: Path, capsys) -> None:
    with LogRepository.open(db) as repo:
        iid, _ = populate(repo, n=3, close=None)
        issue_ticket(repo, iid, _ticket(), None)
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(db)], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        with pytest.raises(LogBusyError) as exc:
            LogRepository.open(db)
        assert f"pid {proc.pid}" in exc.value.user_message and "close the other console" in exc.value.user_message
        code = main(["review", "reprint", str(iid), "--dir", str(tmp_path / "t"), "--db", str(db)])
        err = capsys.readouterr().err
        assert code == 2 and "already being written by another station program" in err and "Traceback" not in err
        # readers are not writers: review and verify-log work beside the station
        assert main(["review", "show", str(iid), "--db", str(db)]) == 0
        assert _verify(capsys, db)[0] == 0
    finally:
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.close()
        proc.wait(30)
        proc.stdout.close()
    LogRepository.open(db).close()  # released when the holder ends (a killed holder releases it too)


def test_a_killed_writer_leaves_no_stale_lock(db: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(db)], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        proc.kill()
        proc.wait(30)
    finally:
        for f in (proc.stdin, proc.stdout):
            if f is not None:
                f.close()
    LogRepository.open(db).close()


# --- permissions and a read-only copy ------------------------------------------------------------
def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_database_anchor_key_and_tickets_are_owner_and_group_only(db: Path, tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        with LogRepository.open(db) as repo:
            iid, _ = populate(repo, n=3, close=None)
            issued = issue_ticket(repo, iid, _ticket(), FileBackend(tmp_path / "tickets"))
            assert issued.printing is not None and issued.printing.result(30).ok
            assert _mode(db) == 0o640
            for p in (db.with_name("log.db-wal"), db.with_name("log.db-shm")):
                assert not p.exists() or _mode(p) == 0o640
        assert _mode(anchor_path_for(db)) == 0o640 and _mode(tmp_path / signing.KEY_FILE) == 0o600
        assert _mode(tmp_path / "tickets") == 0o750
        assert {_mode(p) for p in (tmp_path / "tickets").iterdir()} == {0o640}
        os.chmod(db, 0o644)  # a log made by older software
        LogRepository.open(db).close()
        assert _mode(db) == 0o640
    finally:
        os.umask(old)


def test_a_read_only_copy_of_the_log_can_be_verified(db: Path, tmp_path: Path, capsys) -> None:
    with LogRepository.open(db) as repo:
        for _ in range(2):
            iid, _ = populate(repo, n=5, close=None)
            issue_ticket(repo, iid, _ticket(), None)
    copy = tmp_path / "office"
    copy.mkdir()
    for f in (db, anchor_path_for(db), tmp_path / signing.PUBLIC_FILE):
        shutil.copy(f, copy / f.name)
    for f in copy.iterdir():
        os.chmod(f, 0o444)
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    os.chmod(copy, 0o555)
    try:
        code, out = _verify(capsys, copy / db.name, "--public-key", str(copy / signing.PUBLIC_FILE))
        assert code == 0 and "2 sealed inspection(s)" in out and "signature(s) checked" in out
        assert {p.name: p.read_bytes() for p in copy.iterdir() if p.name in before} == before
    finally:
        os.chmod(copy, 0o755)


def test_an_older_revision_copy_is_verified_without_upgrading_it(tmp_path: Path, capsys) -> None:
    db = tmp_path / "old.db"
    upgrade(db, "0002")
    before = db.read_bytes()
    code, out = _verify(capsys, db)
    assert code == 0 and db.read_bytes() == before


# --- every print logged and marked ---------------------------------------------------------------
def test_every_print_is_logged_marked_and_kept(repo: LogRepository, db: Path, tmp_path: Path, capsys) -> None:
    iid, _ = populate(repo, n=3, close=None)
    out_dir = tmp_path / "t"
    issued = issue_ticket(repo, iid, _ticket(), FileBackend(out_dir))
    assert issued.printing is not None and issued.printing.result(30).ok
    assert reprint(repo, iid, FileBackend(out_dir), who="A. Clerk").ok
    assert reprint(repo, iid, FileBackend(out_dir), who="B. Officer").ok
    files = sorted(p.name for p in out_dir.iterdir())
    stem = f"ticket-{iid:06d}"
    assert files == sorted(f"{stem}{s}.{e}" for s in ("", "-reprint-1", "-reprint-2") for e in ("txt", "pdf"))
    original = (out_dir / f"{stem}.txt").read_text()
    r2 = (out_dir / f"{stem}-reprint-2.txt").read_text()
    assert original == issued.text and r2.splitlines()[0].startswith("*** REPRINT 2 ") and "B. Officer" in r2
    prints = repo.get_inspection(iid).prints
    assert [(p.number, p.who) for p in prints] == [(0, "J. Smith"), (1, "A. Clerk"), (2, "B. Officer")]
    code = main(["review", "show", str(iid), "--db", str(db)])
    out = capsys.readouterr().out
    assert code == 0 and "print original" in out and "print REPRINT 1" in out and "print REPRINT 2" in out
    assert "by B. Officer" in out
    assert _verify(capsys, db)[0] == 0


def test_a_failed_print_is_logged_and_does_not_count_as_a_print(repo: LogRepository, tmp_path: Path) -> None:
    iid, _ = populate(repo, n=3, close=None)
    issue_ticket(repo, iid, _ticket(), None)
    blocked = tmp_path / "file-not-dir"
    blocked.write_text("x")
    assert not reprint(repo, iid, FileBackend(blocked), who="x").ok
    assert reprint(repo, iid, FileBackend(tmp_path / "ok"), who="x").ok
    prints = repo.get_inspection(iid).prints
    assert [(p.number, p.ok) for p in prints] == [(0, False), (0, True)]
    assert repo.verify().ok


def test_station_events_and_calibrations_are_sealed_as_they_are_written(repo: LogRepository) -> None:
    repo.ensure_station("ST-01", "North", "0.1")
    repo.add_calibration("ST-01", "zero", "high_front", 12.5, "A. Tech")
    repo.add_event(None, "note", "deck cleaned", station_id="ST-01")
    repo.ensure_station("ST-01", "North", "0.2")  # a software update: the station row sealed again
    rep = repo.verify()
    assert rep.ok and rep.seals_checked == 4 and rep.anchored == 4 and rep.signatures_checked == 4


def test_a_sim_inspection_aborted_mid_way_is_sealed(tmp_path: Path, capsys) -> None:
    from station.cli.inspect import SimSession
    from station.config import load_station_config
    from station.inspection import State
    from tests.test_inspection_sim import TIME_SCALE, quick_config

    cfg = load_station_config(ROOT / "config" / "station.toml")
    db = tmp_path / "sim.db"
    with SimSession(
        cfg,
        "test1",
        db=str(db),
        ticket_dir=str(tmp_path / "t"),
        time_scale=TIME_SCALE,
        inspection_config=quick_config(cfg),
    ) as ses:
        insp = ses.inspection
        deadline = time.monotonic() + 60
        while not (insp.started_up and insp.state is State.IDLE):
            assert time.monotonic() < deadline
            time.sleep(0.02)
        insp.start("SIM-ABORT", "general", "J. Smith")
        iid = insp.inspection_id
        insp.abort("driver left the scale")
        deadline = time.monotonic() + 60
        while ses.repo.get_inspection(iid).summary.seal_hash is None:
            assert time.monotonic() < deadline, "the aborted inspection was never sealed"
            time.sleep(0.05)
        d = ses.repo.get_inspection(iid)
        assert d.summary.outcome == "ABORTED" and "driver left" in (d.summary.outcome_reason or "")
    code, out = _verify(capsys, db)
    assert code == 0 and "ABORTED 1" in out, out
