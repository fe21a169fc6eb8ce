"""`station review` and `station verify-log` through the CLI entry point: output, exports, clear errors."""

from __future__ import annotations

import csv
import io
import json
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import pytest

from model.recording import loads_recording
from station.cli import main
from station.log.repository import LogRepository
from station.ticket import TicketData, issue_ticket
from tests.test_log_models import populate


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "log.db"
    with LogRepository.open(path) as repo:
        a, _ = populate(repo, plate="AB 123", n=30, started_at=datetime(2024, 3, 1, 10, tzinfo=UTC), close=None)
        data = TicketData(
            "ST-01",
            "North",
            datetime(2024, 3, 1, 10, 30, tzinfo=UTC),
            "J. Smith",
            "VIN123",
            "PASS",
            threshold_g=0.38,
            threshold_lo_g=0.36,
            threshold_hi_g=0.40,
            limit_g=0.35,
            limit_source="NZ VDAM Rule",
        )
        issue_ticket(repo, a, data)
        b, _ = populate(repo, plate="XY 9", n=10, close="NOT_ASSESSED")
        repo.seal(b)
    return path


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_list_shows_both_and_filters(db: Path, capsys) -> None:
    code, out, _ = _run(capsys, "review", "list", "--db", str(db))
    assert code == 0 and "AB 123" in out and "XY 9" in out and "NOT_ASSESSED" in out
    code, out, _ = _run(capsys, "review", "list", "--db", str(db), "--verdict", "pass", "--json")
    rows = json.loads(out)
    assert code == 0 and [r["plate"] for r in rows] == ["AB 123"] and len(rows[0]["seal_hash"]) == 64
    code, out, _ = _run(capsys, "review", "list", "--db", str(db), "--since", "2024-06-01", "--json")
    assert [r["plate"] for r in json.loads(out)] == ["XY 9"]
    code, out, _ = _run(capsys, "review", "list", "--db", "sqlite:///" + str(db), "--plate", "xy9", "--json")
    assert [r["plate"] for r in json.loads(out)] == ["XY 9"]


def test_show_prints_groups_events_and_the_ticket(db: Path, capsys) -> None:
    code, out, _ = _run(capsys, "review", "show", "1", "--db", str(db))
    assert code == 0
    assert "trailer" in out and "samples 30" in out and "identify -> front_on_strip" in out
    assert "VERDICT: PASS" in out
    code, out, _ = _run(capsys, "review", "show", "1", "--db", str(db), "--json")
    d = json.loads(out)
    assert d["outcome"] == "PASS" and d["groups"][1]["sample_count"] == 30 and d["tickets"][0]["has_pdf"]


def test_export_json_is_a_replayable_recording(db: Path, tmp_path: Path, capsys) -> None:
    out_file = tmp_path / "rec.json"
    code, _, err = _run(capsys, "review", "export", "1", "--format", "json", "--out", str(out_file), "--db", str(db))
    assert code == 0 and "exported" in err
    rec = loads_recording(out_file.read_text(), str(out_file))
    trailer = rec.group("trailer")
    assert trailer is not None and trailer.tilt is not None and len(trailer.tilt) == 30
    assert rec.inspection["vehicle_id"] == "VIN123"


def test_export_csv_has_one_row_per_raw_sample(db: Path, capsys) -> None:
    code, out, _ = _run(capsys, "review", "export", "2", "--format", "csv", "--db", str(db))
    rows = list(csv.DictReader(io.StringIO(out)))
    assert code == 0 and len(rows) == 11  # 10 trailer + 1 static front sample
    assert set(rows[0]) == {
        "group",
        "seq",
        "t_s",
        "host_time_s",
        "theta_deg",
        "high_front_n",
        "high_rear_n",
        "low_front_n",
        "low_rear_n",
        "direction",
    }
    assert rows[0]["group"] == "front" and rows[0]["direction"] == "static"
    assert [r["direction"] for r in rows[1:3]] == ["up", "up"]
    assert float(rows[2]["t_s"]) == pytest.approx(0.01)


def test_reprint_writes_the_stored_ticket_and_pdf(db: Path, tmp_path: Path, capsys) -> None:
    out_dir = tmp_path / "tickets"
    argv = ("review", "reprint", "1", "--backend", "file", "--dir", str(out_dir), "--db", str(db), "--who", "A. Clerk")
    code, out, _ = _run(capsys, *argv)
    assert code == 0 and "printed (the original" in out  # issued without a printer: this is its first print
    txt = (out_dir / "ticket-000001.txt").read_text()
    with sqlite3.connect(db) as con:
        stored, seal = con.execute("SELECT t.text, s.hash FROM tickets t JOIN seals s USING (inspection_id)").fetchone()
    assert txt == stored and seal[:16] in txt
    assert (out_dir / "ticket-000001.pdf").read_bytes().startswith(b"%PDF")
    code, out, _ = _run(capsys, *argv)
    assert code == 0 and "reprinted as REPRINT 1" in out
    again = (out_dir / "ticket-000001-reprint-1.txt").read_text()
    assert again.startswith("*** REPRINT 1 ") and "by A. Clerk" in again.splitlines()[0]
    assert again.split("\n", 1)[1] == stored and (out_dir / "ticket-000001.txt").read_text() == txt
    assert (out_dir / "ticket-000001-reprint-1.pdf").read_bytes().startswith(b"%PDF")
    code, out, _ = _run(capsys, "verify-log", "--db", str(db))
    assert code == 0  # prints are logged and sealed; the sealed record is unchanged


def test_reprint_without_a_ticket_says_so(db: Path, tmp_path: Path, capsys) -> None:
    code, _, err = _run(capsys, "review", "reprint", "2", "--dir", str(tmp_path), "--db", str(db))
    assert code == 2 and "has no ticket" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["review", "show", "42"], "no inspection 42"),
        (["review", "export", "42", "--format", "csv"], "no inspection 42"),
        (["review", "list", "--since", "last tuesday"], "is not a date"),
    ],
)
def test_bad_requests_get_a_message_not_a_traceback(db: Path, capsys, argv: list[str], message: str) -> None:
    code, _, err = _run(capsys, *argv, "--db", str(db))
    assert code == 2 and message in err and "Traceback" not in err


def test_missing_and_foreign_databases_get_clear_messages(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "nope.db"
    code, _, err = _run(capsys, "review", "list", "--db", str(missing))
    assert code == 2 and "no station database" in err and not missing.exists()
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"\x00garbage" * 100)
    code, _, err = _run(capsys, "verify-log", "--db", str(junk))
    assert code == 2 and "not a readable database" in err
    other = tmp_path / "other.db"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE recipes (id INTEGER)")
    con.close()
    code, _, err = _run(capsys, "review", "list", "--db", str(other))
    assert code == 2 and "is not a station database" in err
    code, _, err = _run(capsys, "review", "list", "--db", "nosuchdialect://x")
    assert code == 2 and "not a usable database URL" in err


def test_verify_log_json(db: Path, capsys) -> None:
    code, out, _ = _run(capsys, "verify-log", "--db", str(db), "--json")
    d = json.loads(out)
    assert code == 0 and d["ok"] and d["inspections_sealed"] == 2
    assert d["outcomes"] == {"PASS": 1, "NOT_ASSESSED": 1} and d["anchored"] == d["seals_checked"]
