"""Sealing: the hash chain over closed inspections, and verify-log naming every broken or altered record."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import pytest

from station.cli import main
from station.log.db import LogError
from station.log.repository import LogRepository
from station.log.seal import GENESIS_HASH, SEAL_PREFIX_LEN
from station.ticket import TicketData, issue_ticket
from tests.test_log_models import populate


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "log.db"


@pytest.fixture
def repo(db: Path) -> Iterator[LogRepository]:
    r = LogRepository.open(db)
    yield r
    r.close()


def _three_sealed(repo: LogRepository) -> list[int]:
    ids = []
    for plate in ("A1", "B2", "C3"):
        iid, _ = populate(repo, plate=plate, n=40)
        repo.seal(iid)
        ids.append(iid)
    return ids


def _sql(db: Path, statement: str, *params: object) -> None:
    con = sqlite3.connect(db)  # a tamperer's connection: no foreign keys, no station code
    try:
        con.execute(statement, params)
        con.commit()
    finally:
        con.close()


def _verify(db: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["verify-log", "--db", str(db)])
    return code, capsys.readouterr().out


def test_seals_chain_each_to_the_previous_and_verify_ok(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    with sqlite3.connect(db) as con:
        rows = con.execute("SELECT inspection_id, prev_hash, hash, kind FROM seals ORDER BY id").fetchall()
    assert [r[0] for r in rows if r[3] == "inspection"] == ids
    assert rows[0][1] == GENESIS_HASH and rows[0][3] == "station"  # the station row is sealed first
    assert all(rows[k][1] == rows[k - 1][2] for k in range(1, len(rows)))
    assert len({r[2] for r in rows}) == len(rows) == 4
    code, out = _verify(db, capsys)
    assert code == 0 and "3 sealed" in out


def test_a_sample_changed_by_raw_sql_is_named(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "UPDATE raw_samples SET high_front_n = high_front_n + 50 WHERE inspection_id = ? AND seq = 7", ids[1])
    code, out = _verify(db, capsys)
    assert code == 1
    assert f"inspection {ids[1]}: altered: raw samples of group 'trailer'" in out
    assert f"inspection {ids[0]}" not in out and f"inspection {ids[2]}" not in out


def test_a_deleted_sample_is_named_with_the_counts(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "DELETE FROM raw_samples WHERE inspection_id = ? AND seq = 3", ids[0])
    code, out = _verify(db, capsys)
    assert code == 1 and "40 sealed, 39 now" in out and f"inspection {ids[0]}" in out


def test_a_result_changed_by_raw_sql_is_named(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "UPDATE results SET analysis = '{\"threshold_g\": 0.45}' WHERE inspection_id = ?", ids[2])
    code, out = _verify(db, capsys)
    assert code == 1 and f"inspection {ids[2]}: altered: the results" in out


def test_a_changed_verdict_is_named(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "UPDATE inspections SET outcome = 'FAIL' WHERE id = ?", ids[0])
    code, out = _verify(db, capsys)
    assert code == 1 and f"inspection {ids[0]}: altered: the inspection row" in out


def test_a_deleted_inspection_breaks_the_chain_at_the_next_one(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    for table, col in (
        ("raw_samples", "inspection_id"),
        ("events", "inspection_id"),
        ("results", "inspection_id"),
        ("axle_groups", "inspection_id"),
        ("inspection_entries", "inspection_id"),
        ("seals", "inspection_id"),
        ("inspections", "id"),
    ):
        _sql(db, f"DELETE FROM {table} WHERE {col} = ?", ids[1])
    code, out = _verify(db, capsys)
    assert code == 1
    assert f"inspection {ids[2]}: chain broken" in out and f"follow inspection {ids[0]}" in out


def test_a_deleted_inspection_whose_seal_remains_is_named(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "DELETE FROM inspections WHERE id = ?", ids[0])
    code, out = _verify(db, capsys)
    assert code == 1 and f"inspection {ids[0]}: sealed (seal #2) but missing from the log" in out
    assert "raw samples belong to no inspection" in out


def test_reordered_seals_are_detected(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "UPDATE seals SET id = 100 WHERE inspection_id = ?", ids[0])  # now last in the chain
    code, out = _verify(db, capsys)
    assert code == 1 and "chain broken" in out and f"inspection {ids[1]}" in out


def test_a_removed_last_seal_is_reported_as_unsealed(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "DELETE FROM seals WHERE inspection_id = ?", ids[2])
    code, out = _verify(db, capsys)
    assert code == 1 and f"inspection {ids[2]}: closed (PASS) but not sealed" in out
    assert "seal(s) #4 are in the anchor file but not in the log" in out


def _ticket(iid: int) -> TicketData:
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


def test_the_ticket_shows_its_own_seal_and_a_reworded_ticket_is_detected(repo: LogRepository, db: Path, capsys):
    iid, _ = populate(repo, n=10, close=None)
    issued = issue_ticket(repo, iid, _ticket(iid))
    assert issued.seal_hash[:SEAL_PREFIX_LEN] in issued.text
    assert repo.get_inspection(iid).tickets[0].text == issued.text
    repo.mark_printed(issued.ticket_id, "file")  # printing later is not part of the sealed record
    assert _verify(db, capsys)[0] == 0
    _sql(db, "UPDATE tickets SET text = replace(text, 'PASS', 'FAIL') WHERE inspection_id = ?", iid)
    code, out = _verify(db, capsys)
    assert code == 1 and f"inspection {iid}: altered: the ticket text" in out


def test_a_forged_seal_hash_is_detected(repo: LogRepository, db: Path, capsys) -> None:
    ids = _three_sealed(repo)
    _sql(db, "UPDATE seals SET hash = ? WHERE inspection_id = ?", "f" * 64, ids[2])
    code, out = _verify(db, capsys)
    assert code == 1 and f"inspection {ids[2]}: seal #4 altered" in out


def test_only_closed_inspections_are_sealed_and_only_once(repo: LogRepository) -> None:
    iid, _ = populate(repo, n=3, close=None)
    with pytest.raises(LogError, match="not closed"):
        repo.seal(iid)
    repo.close_inspection(iid, "REFER")
    repo.seal(iid)
    with pytest.raises(LogError, match="already sealed"):
        repo.seal(iid)
