"""`station office init|register|list|show|export|verify` against a real PostgreSQL: output and exit codes,
clear messages (never a traceback) for a bad URL, an unreachable office and an unknown record."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from station.cli import main
from station.log import signing
from tests.fleet_util import make_station_log
from tests.test_fleet_bundle import bundles


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return code, out.out, out.err


def test_office_from_init_to_export(pg_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1", "B2"))
    pub = str(db.parent / signing.PUBLIC_FILE)
    code, out, _ = run(capsys, "office", "list", "--office", pg_url)
    assert code == 2  # no schema yet: says what to do
    code, _, err = run(capsys, "office", "verify", "--office", pg_url)
    assert code == 2 and "station office init" in err
    assert run(capsys, "office", "init", "--office", pg_url)[1].count("created at revision office_0001") == 1
    assert "already at revision" in run(capsys, "office", "init", "--office", pg_url)[1]
    code, out, _ = run(capsys, "office", "register", "--office", pg_url, "--station", "ST-01", "--public-key", pub)
    assert code == 0 and "registered" in out
    other = signing.load_or_create(_fresh_dir(tmp_path / "k"))
    assert other is not None
    code, _, err = run(
        capsys, "office", "register", "--office", pg_url, "--station", "ST-01", "--public-key", other.public_hex
    )
    assert code == 2 and "registered with another key" in err
    assert run(capsys, "sync", "--db", str(db), "--office", pg_url)[0] == 0
    code, out, _ = run(capsys, "office", "list", "--office", pg_url, "--json")
    [st] = json.loads(out)
    assert st["station_id"] == "ST-01" and st["records"] == len(bundles(db)) and st["inspections"] == 2
    code, out, _ = run(capsys, "office", "list", "--office", pg_url, "--station", "ST-01", "--kind", "inspection")
    assert code == 0 and out.count("inspection:") == 2
    seq = next(b.seq for b in bundles(db) if b.kind == "inspection")
    code, out, _ = run(capsys, "office", "show", "--office", pg_url, "--station", "ST-01", "--seq", str(seq))
    assert code == 0 and "verified: ok" in out and "plate A1" in out and "raw samples" in out
    code, _, err = run(capsys, "office", "show", "--office", pg_url, "--station", "ST-01", "--seq", "999")
    assert code == 2 and "no record ST-01 seal #999" in err
    out_file = tmp_path / "export.jsonl"
    assert run(capsys, "office", "export", "--office", pg_url, "--out", str(out_file))[0] == 0
    assert out_file.read_bytes().split(b"\n")[:-1] == [b.payload for b in bundles(db)]
    code, out, _ = run(capsys, "office", "verify", "--office", pg_url)
    assert code == 0 and "ST-01:" in out and "office: ok" in out
    code, out, _ = run(capsys, "office", "list", "--office", pg_url, "--quarantine")
    assert code == 0 and "(none)" in out
    code, out, _ = run(capsys, "office", "quality", "--office", pg_url)  # dispatched to station.office.quality
    assert code in (0, 1) and out
    # a printed ticket checked against the office copy (not the station's log)
    import sqlite3

    con = sqlite3.connect(db)
    text = con.execute("SELECT text FROM tickets ORDER BY id LIMIT 1").fetchone()[0]
    con.close()
    paper = tmp_path / "ticket.txt"
    paper.write_text(text)
    code, out, _ = run(capsys, "office", "verify", "--office", pg_url, "--station", "ST-01", "--ticket", str(paper))
    assert code == 0 and "matches ST-01 inspection" in out and "signature verified" in out
    paper.write_text(text.replace("plate A1", "plate A7"))
    code, out, _ = run(capsys, "office", "verify", "--office", pg_url, "--station", "ST-01", "--ticket", str(paper))
    assert code == 1 and "its text differs" in out
    code, _, err = run(capsys, "office", "verify", "--office", pg_url, "--ticket", str(paper))
    assert code == 2 and "--station" in err


def test_supervisor_key_is_made_once_and_shown(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "log.sqlite"
    code, out, _ = run(capsys, "supervisor", "key", "--db", str(log), "--station", "ST-07")
    assert code == 0 and "made" in out and "--station ST-07" in out
    key = tmp_path / signing.KEY_FILE
    assert key.stat().st_mode & 0o777 == 0o600
    pub = signing.read_public(tmp_path / signing.PUBLIC_FILE)
    code, out, _ = run(capsys, "supervisor", "key", "--db", str(log))
    assert code == 0 and "kept" in out and pub in out
    code, _, err = run(capsys, "supervisor", "key", "--db", str(tmp_path / "no" / "log.sqlite"))
    assert code == 2 and "does not exist" in err


def test_office_bad_urls(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "office", "verify", "--office", "not a url")
    assert code == 2 and "not a database URL" in err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = run(capsys, "office", "list", "--office", f"postgresql+psycopg://u:secret@127.0.0.1:{port}/o")
    assert code == 2 and "cannot reach the office database" in err and "secret" not in err
    code, _, err = run(capsys, "office", "verify")
    assert code == 2 and "--office" in err


def _fresh_dir(path: Path) -> Path:
    path.mkdir()
    return path
