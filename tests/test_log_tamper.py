"""The tamper suite (issue 14 item 8): every attack on the log, by an attacker who can edit the database only,
one who can also rewrite the anchor file, and one who also holds the station key; each is detected or is listed
in docs/log.md as outside the guarantee (and then this suite shows what still catches it).

Re-sealing uses the project's own functions (station.log.seal.append_link), as the attack was reported.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import pytest
from sqlalchemy import select

from station.cli import main
from station.log import signing
from station.log.anchor import anchor_path_for
from station.log.db import make_engine, session_factory
from station.log.models import Seal
from station.log.repository import LogRepository
from station.log.seal import append_link
from station.ticket import FileBackend, TicketData, issue_ticket
from tests.test_log_models import populate


def _ticket() -> TicketData:
    return TicketData(
        "ST-01",
        "North",
        datetime(2025, 6, 1, 12, tzinfo=UTC),
        "J. Smith",
        "VIN123",
        "PASS",
        threshold_g=0.37,
        threshold_lo_g=0.35,
        threshold_hi_g=0.39,
        limit_g=0.35,
        limit_source="test",
    )


@pytest.fixture
def db(tmp_path: Path) -> Iterator[Path]:
    """Three inspections with printed tickets, a calibration and a station-level event, all sealed and anchored."""
    path = tmp_path / "log.db"
    with LogRepository.open(path) as repo:
        for plate in ("A1", "B2", "C3"):
            iid, _ = populate(repo, plate=plate, n=40, close=None)
            issued = issue_ticket(repo, iid, _ticket(), FileBackend(tmp_path / "tickets"))
            assert issued.printing is not None and issued.printing.result(30).ok
        repo.add_calibration("ST-01", "span", "high_front", 1.0021, "A. Tech")
        repo.add_event(None, "note", "station-level note", station_id="ST-01")
        assert repo.verify().ok
    yield path


def _sql(db: Path, *statements: str) -> None:
    con = sqlite3.connect(db)  # a tamperer's connection: no foreign keys, no station code
    try:
        for st in statements:
            con.execute(st)
        con.commit()
    finally:
        con.close()


def _verify(capsys: pytest.CaptureFixture[str], db: Path, *extra: str) -> tuple[int, str]:
    code = main(["verify-log", "--db", str(db), *extra])
    return code, capsys.readouterr().out


def _seal_id(db: Path, subject: str) -> int:
    con = sqlite3.connect(db)
    try:
        return int(con.execute("SELECT id FROM seals WHERE subject = ?", (subject,)).fetchone()[0])
    finally:
        con.close()


def reseal_from(db: Path, first: int, signer: signing.SealSigner | None = None) -> None:
    """The attack: drop every seal from #first on and seal again, in order, what is still there."""
    engine = make_engine(db)
    try:
        with session_factory(engine).begin() as s:
            later = s.scalars(select(Seal).where(Seal.id >= first).order_by(Seal.id)).all()
            todo = [(x.kind, (x.subject or "").partition(":")[2]) for x in later]
            for x in later:
                s.delete(x)
            s.flush()
            for kind, key in todo:
                try:
                    append_link(s, kind, key, signer=signer)
                except Exception:  # noqa: BLE001 - the row was deleted by the attack: leave it out
                    continue
    finally:
        engine.dispose()


def rewrite_anchor(db: Path) -> None:
    """An attacker who can also write the anchor file: make it agree with the forged chain."""
    path = anchor_path_for(db)
    header = path.read_text().splitlines()[0]
    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT id, hash, kind, subject, sealed_at, signature FROM seals ORDER BY id").fetchall()
    finally:
        con.close()
    lines = [header] + [
        json.dumps(
            {"seq": r[0], "hash": r[1], "kind": r[2], "subject": r[3], "sealed_at": r[4], "sig": r[5], "late": False}
        )
        for r in rows
    ]
    path.write_text("\n".join(lines) + "\n")


# --- an attacker who can edit the database only ------------------------------------------------
def test_changed_outcome_resealed_is_detected_by_the_anchor_and_the_signatures(db: Path, capsys) -> None:
    _sql(db, "UPDATE inspections SET outcome = 'FAIL' WHERE id = 2")
    reseal_from(db, _seal_id(db, "inspection:2"))
    code, out = _verify(capsys, db)
    assert code == 1 and "differs from the anchor file: the log was re-sealed" in out
    assert "signature is not the station key's" in out or "carries no signature" in out
    code, out = _verify(capsys, db, "--no-anchor")  # a copy of the database alone, with the station's public key
    assert code == 1 and "carries no signature of the station key" in out


def test_changed_outcome_resealed_passes_the_chain_alone(db: Path, capsys, tmp_path: Path) -> None:
    _sql(db, "UPDATE inspections SET outcome = 'FAIL' WHERE id = 2")
    reseal_from(db, _seal_id(db, "inspection:2"))
    for f in (signing.PUBLIC_FILE, signing.KEY_FILE):
        (tmp_path / f).unlink()  # no key to check against either
    code, out = _verify(capsys, db, "--no-anchor")
    assert code == 0  # documented: the chain alone cannot tell a re-sealed log from a true one


def test_deleted_middle_inspection_resealed_is_detected(db: Path, capsys) -> None:
    first = _seal_id(db, "inspection:2")
    _sql(
        db,
        "DELETE FROM prints WHERE inspection_id = 2",
        "DELETE FROM tickets WHERE inspection_id = 2",
        "DELETE FROM raw_samples WHERE inspection_id = 2",
        "DELETE FROM events WHERE inspection_id = 2",
        "DELETE FROM results WHERE inspection_id = 2",
        "DELETE FROM axle_groups WHERE inspection_id = 2",
        "DELETE FROM inspection_entries WHERE inspection_id = 2",
        "DELETE FROM inspections WHERE id = 2",
    )
    reseal_from(db, first)
    code, out = _verify(capsys, db)
    assert code == 1 and f"seal #{first} (" in out and "differs from the anchor file" in out


def test_samples_scaled_by_0_9_resealed_are_detected(db: Path, capsys) -> None:
    _sql(db, "UPDATE raw_samples SET high_front_n = high_front_n * 0.9, low_front_n = low_front_n * 0.9")
    reseal_from(db, 1)
    code, out = _verify(capsys, db)
    assert code == 1 and "differs from the anchor file" in out and "carries no signature of the station key" in out


def test_invented_appended_inspection_is_detected(db: Path, capsys) -> None:
    forger = LogRepository(make_engine(db))  # the project's code, without the station's anchor and key
    try:
        iid, _ = populate(forger, plate="ZZ 999", n=20, close="PASS")
        forger.seal(iid)
    finally:
        forger.close()
    code, out = _verify(capsys, db)
    assert code == 1 and "are not in the anchor file: appended behind the station's back" in out
    assert "carries no signature" in out  # the station's key is beside the log: every seal must be signed


def test_deleted_last_inspection_with_its_seals_is_detected(db: Path, capsys) -> None:
    con = sqlite3.connect(db)
    first = con.execute("SELECT min(id) FROM seals WHERE subject = 'inspection:3'").fetchone()[0]
    con.close()
    _sql(
        db,
        f"DELETE FROM seals WHERE id >= {first}",
        "DELETE FROM station_calibrations",
        "DELETE FROM events WHERE inspection_id IS NULL OR inspection_id = 3",
        "DELETE FROM prints WHERE inspection_id = 3",
        "DELETE FROM tickets WHERE inspection_id = 3",
        "DELETE FROM raw_samples WHERE inspection_id = 3",
        "DELETE FROM results WHERE inspection_id = 3",
        "DELETE FROM axle_groups WHERE inspection_id = 3",
        "DELETE FROM inspection_entries WHERE inspection_id = 3",
        "DELETE FROM inspections WHERE id = 3",
    )
    code, out = _verify(capsys, db)
    assert code == 1 and "are in the anchor file but not in the log: the log was truncated" in out


def test_wiping_every_table_is_detected(db: Path, capsys) -> None:
    con = sqlite3.connect(db)
    tables = [
        r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'") if r[0] != "alembic_version"
    ]
    con.close()
    _sql(db, *(f"DELETE FROM {t}" for t in tables))
    code, out = _verify(capsys, db)
    assert code == 1 and "in the anchor file but not in the log" in out and "0 seal(s)" in out


def test_forged_pdf_blob_is_detected_and_the_reprint_says_so(db: Path, capsys, tmp_path: Path) -> None:
    con = sqlite3.connect(db)
    con.execute("UPDATE tickets SET pdf = ? WHERE inspection_id = 1", (b"%PDF-1.4 forged verdict FAIL",))
    con.commit()
    con.close()
    code, out = _verify(capsys, db)
    assert code == 1 and "ticket:1: the ticket PDF differ" in out
    reseal_from(db, _seal_id(db, "ticket:1"))
    code, out = _verify(capsys, db)
    assert code == 1 and "differs from the anchor file" in out


def test_pdf_path_sealed_at_and_station_rows_are_sealed(db: Path, capsys) -> None:
    _sql(db, "UPDATE tickets SET pdf_path = '/tmp/elsewhere.pdf' WHERE inspection_id = 1")
    code, out = _verify(capsys, db)
    assert code == 1 and "print details (pdf_path) differ" in out
    _sql(
        db,
        "UPDATE tickets SET pdf_path = (SELECT json_extract(paths, '$[1]') FROM prints WHERE ticket_id = 1) "
        "WHERE id = 1",
    )
    assert _verify(capsys, db)[0] == 0
    _sql(db, "UPDATE seals SET sealed_at = '2020-01-01 00:00:00.000000' WHERE subject = 'inspection:1'")
    code, out = _verify(capsys, db)
    assert code == 1 and "hash does not match its record" in out


@pytest.mark.parametrize(
    ("statement", "message"),
    [
        ("UPDATE stations SET name = 'Elsewhere'", "the station row (name, software version) differ"),
        ("UPDATE station_calibrations SET value = 1.2", "the calibration record differ"),
        ("UPDATE events SET message = 'nothing happened' WHERE inspection_id IS NULL", "station-level event differ"),
        ("UPDATE prints SET who = 'someone else'", "the print record (time, who, backend, files, mark) differ"),
        ("INSERT INTO station_calibrations (station_id, kind, channel, value, recorded_at) "
         "VALUES ('ST-01', 'zero', 'low_rear', 5.0, '2025-01-01 00:00:00')", "station-level calibration(s) not sealed"),
    ],
)  # fmt: skip
def test_station_level_rows_are_sealed(db: Path, capsys, statement: str, message: str) -> None:
    _sql(db, statement)
    code, out = _verify(capsys, db)
    assert code == 1 and message in out


# --- an attacker who can also rewrite the anchor file ---------------------------------------------
def test_rewritten_anchor_without_the_key_is_caught_by_the_office_public_key(db: Path, capsys, tmp_path: Path) -> None:
    office = tmp_path / "office-copy.pub"
    shutil.copy(tmp_path / signing.PUBLIC_FILE, office)
    _sql(db, "UPDATE inspections SET outcome = 'FAIL' WHERE id = 2")
    reseal_from(db, _seal_id(db, "inspection:2"))
    rewrite_anchor(db)
    code, out = _verify(capsys, db, "--public-key", str(office))
    assert code == 1 and "carries no signature of the station key" in out


def test_with_the_key_too_only_the_printed_ticket_catches_it(db: Path, capsys, tmp_path: Path) -> None:
    paper = tmp_path / "tickets" / "ticket-000002.txt"
    code, out = _verify(capsys, db, "--ticket", str(paper))
    assert code == 0 and "matches inspection 2" in out
    stolen = signing.load_or_create(tmp_path)  # the data directory's key
    _sql(db, "UPDATE inspections SET outcome = 'FAIL' WHERE id = 2")
    reseal_from(db, _seal_id(db, "inspection:2"), signer=stolen)
    rewrite_anchor(db)
    assert _verify(capsys, db)[0] == 0  # outside the guarantee (docs/log.md): the paper is what is left
    code, out = _verify(capsys, db, "--ticket", str(paper))
    assert code == 1 and "the log has no seal #" in out


def test_a_ticket_changed_on_paper_is_detected(db: Path, capsys, tmp_path: Path) -> None:
    paper = tmp_path / "tickets" / "ticket-000001.txt"
    forged = tmp_path / "forged.txt"
    forged.write_text(paper.read_text().replace("J. Smith", "A. Nother"))
    code, out = _verify(capsys, db, "--ticket", str(forged))
    assert code == 1 and "its text differs from the ticket the log holds" in out


def test_a_late_seal_after_a_station_start_is_flagged(db: Path, capsys) -> None:
    """A seal deleted and the station restarted: the record is sealed again, late, and the anchor disagrees."""
    first = _seal_id(db, "inspection:3")
    _sql(db, f"DELETE FROM seals WHERE id >= {first}")
    with LogRepository.open(db) as repo:
        counts = repo.recover_seals()
        assert counts == {}  # already sealed late by the start
    code, out = _verify(capsys, db)
    assert code == 1 and "differs from the anchor file" in out and "sealed late" in out
