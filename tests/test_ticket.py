"""The ticket: 80-column text, a one-page PDF, the printer backends and asynchronous printing."""

from __future__ import annotations

import importlib.util
import os
import stat
from collections.abc import Iterator
from concurrent.futures import Future
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model.units import G0
from station.log.repository import LogRepository
from station.ticket import (
    EscPosBackend,
    FileBackend,
    LpBackend,
    PrintError,
    PrintJob,
    PrintOutcome,
    TicketCg,
    TicketData,
    TicketError,
    TicketGroup,
    build_pdf,
    issue_ticket,
    make_backend,
    print_async,
    render_pdf,
    render_text,
    reprint,
)
from tests.test_log_models import populate

HASH = "0123456789abcdef" * 4


def _data(**over: object) -> TicketData:
    base = TicketData(
        station_id="ST-01",
        station_name="Waikato north",
        time=datetime(2025, 6, 1, 14, 3, 22, tzinfo=UTC),
        operator="J. Smith",
        vehicle_id="VIN-1HGBH41",
        verdict="REFER",
        plate="AB 123",
        permit="P-77",
        vehicle_class="dangerous-goods tanker",
        groups=(
            TicketGroup("front", 1, 30_000.0, 31_000.0, 2.03),
            TicketGroup("tractor_rear", 2, 70_000.0, 72_000.0, 1.83),
            TicketGroup("trailer", 3, 100_000.0, 103_000.0, 1.84, note="lowering pass repeated once"),
        ),
        cg=(TicketCg("trailer", 2.214, 2.031), TicketCg("tractor", 1.402, None)),
        threshold_g=0.384,
        threshold_lo_g=0.361,
        threshold_hi_g=0.407,
        limit_g=0.40,
        limit_source="dangerous goods tankers and buses (NZ VDAM Rule)",
        would_pass_cg_m=1.93,
        would_pass_lower_by_m=0.10,
        seal_hash=HASH,
    )
    return replace(base, **over)  # type: ignore[arg-type]


def test_the_ticket_carries_what_the_officer_acts_on() -> None:
    t = render_text(_data())
    for needle in (
        "ST-01",
        "Waikato north",
        "2025-06-01 14:03:22 UTC",
        "J. Smith",
        "AB 123",
        "VIN-1HGBH41",
        "P-77",
        "dangerous-goods tanker",
        "0.384 g",
        "0.361 to 0.407 g",
        "0.400 g",
        "NZ VDAM Rule",
        "VERDICT: REFER",
        "at most 1.93 m",
        "lowered by 0.10 m",
        HASH[:16],
    ):
        assert needle in t, needle
    assert HASH[16:] not in t  # only the prefix is printed
    trailer = next(
        line for line in t.splitlines() if line.strip().startswith("trailer") and "kg" not in line and "1.84" in line
    )
    assert f"{203_000.0 / G0:,.0f}" in trailer and f"{100_000.0 / G0:,.0f}" in trailer
    cg_line = next(line for line in t.splitlines() if "2.21" in line)
    assert "2.03" in cg_line  # apparent and model-consistent side by side


def test_every_line_fits_80_columns() -> None:
    assert max(len(line) for line in render_text(_data()).splitlines()) <= 80


@settings(max_examples=60, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    operator=st.text(min_size=0, max_size=200),
    reason=st.text(min_size=1, max_size=400).filter(str.strip),
    plate=st.text(max_size=40),
    source=st.text(max_size=300),
)
def test_any_text_still_fits_80_columns_and_one_pdf_page(operator: str, reason: str, plate: str, source: str):
    d = _data(operator=operator, verdict="NOT_ASSESSED", reason=reason, plate=plate, limit_source=source)
    text = render_text(d)
    assert all(len(line) <= 80 for line in text.splitlines())
    assert build_pdf(d).pages_count == 1


def test_not_assessed_and_aborted_tickets_carry_the_reason() -> None:
    with pytest.raises(TicketError, match="reason"):
        _data(verdict="ABORTED")
    t = render_text(
        _data(
            verdict="NOT_ASSESSED",
            reason="trailer group longer than the scale (14.2 m)",
            threshold_g=None,
            threshold_lo_g=None,
            threshold_hi_g=None,
        )
    )
    assert "NOT ASSESSED" in t and "longer than the scale" in t and "Threshold" not in t


def test_a_verdict_without_its_threshold_is_refused() -> None:
    with pytest.raises(TicketError, match="threshold_lo_g"):
        _data(verdict="PASS", threshold_lo_g=None)
    with pytest.raises(TicketError, match="unknown verdict"):
        _data(verdict="OK")


def test_pdf_is_one_page_even_with_a_long_reason() -> None:
    d = _data(verdict="ABORTED", reason="e-stop pressed; " * 200)
    assert build_pdf(d).pages_count == 1
    assert render_pdf(d).startswith(b"%PDF")


def test_unsealed_tickets_show_the_placeholder_not_a_hash() -> None:
    assert "<<SEAL-PENDING>>" in render_text(_data(seal_hash=None))


# --- backends ------------------------------------------------------------------------------
def test_file_backend_writes_text_and_pdf(tmp_path: Path) -> None:
    out = FileBackend(tmp_path / "t").print_ticket(PrintJob("ticket-000007", "hello\n", b"%PDF-1.4"))
    assert out.ok and (tmp_path / "t" / "ticket-000007.txt").read_text() == "hello\n"
    assert (tmp_path / "t" / "ticket-000007.pdf").read_bytes() == b"%PDF-1.4"


def test_file_backend_error_is_clear(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(PrintError, match="cannot write the ticket"):
        FileBackend(blocker / "sub").print_ticket(PrintJob("t", "x"))


def _fake_lp(tmp_path: Path, body: str) -> str:
    exe = tmp_path / "fake-lp"
    exe.write_text("#!/bin/sh\n" + body + "\n")
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    return str(exe)


def test_lp_backend_sends_the_text_on_stdin(tmp_path: Path) -> None:
    sink = tmp_path / "printed.txt"
    lp = _fake_lp(tmp_path, f'cat > "{sink}"; echo "request id is deck-1 ($*)"')
    out = LpBackend("deskjet", command=lp).print_ticket(PrintJob("ticket-000001", "TICKET\n"))
    assert out.ok and "deck-1" in out.message and "-d deskjet" in out.message
    assert sink.read_text() == "TICKET\n"


def test_lp_backend_failures_are_clear(tmp_path: Path) -> None:
    with pytest.raises(PrintError, match="not installed") as exc:
        LpBackend(command="lp-that-does-not-exist").print_ticket(PrintJob("t", "x"))
    assert "cups" in exc.value.user_message.lower()
    refuse = _fake_lp(tmp_path, 'cat >/dev/null; echo "lp: The printer or class does not exist." >&2; exit 1')
    with pytest.raises(PrintError, match="does not exist"):
        LpBackend("nope", command=refuse).print_ticket(PrintJob("t", "x"))
    hang = _fake_lp(tmp_path, "exec sleep 30")
    with pytest.raises(PrintError, match="did not answer"):
        LpBackend(command=hang, timeout_s=0.2).print_ticket(PrintJob("t", "x"))


@pytest.mark.skipif(importlib.util.find_spec("escpos") is not None, reason="python-escpos is installed here")
def test_escpos_without_the_package_says_how_to_install_it() -> None:
    with pytest.raises(PrintError) as exc:
        EscPosBackend("network:10.0.0.9").print_ticket(PrintJob("t", "x"))
    assert "pip install python-escpos" in exc.value.user_message


def test_backends_by_name() -> None:
    assert isinstance(make_backend("file", directory="x"), FileBackend)
    with pytest.raises(PrintError, match="unknown ticket printer backend"):
        make_backend("fax")
    with pytest.raises(PrintError, match="bad options"):
        make_backend("file", folder="x")


class _Boom:
    name = "boom"

    def print_ticket(self, job: PrintJob) -> PrintOutcome:
        raise RuntimeError("paper on fire")


def test_print_async_reports_the_outcome_and_never_raises(tmp_path: Path) -> None:
    seen: list[PrintOutcome] = []
    fut: Future[PrintOutcome] = print_async(FileBackend(tmp_path), PrintJob("a", "x"), seen.append)
    assert fut.result(10).ok and seen[0].ok
    bad = print_async(_Boom(), PrintJob("b", "x")).result(10)
    assert not bad.ok and "paper on fire" in bad.message


# --- with the log ------------------------------------------------------------------------
@pytest.fixture
def repo(tmp_path: Path) -> Iterator[LogRepository]:
    r = LogRepository.open(tmp_path / "log.db")
    yield r
    r.close()


def test_issue_ticket_closes_seals_stores_and_prints(repo: LogRepository, tmp_path: Path) -> None:
    iid, _ = populate(repo, n=10, close=None)
    issued = issue_ticket(repo, iid, _data(seal_hash=None), FileBackend(tmp_path / "out"))
    assert issued.printing is not None and issued.printing.result(10).ok
    d = repo.get_inspection(iid)
    assert d.summary.outcome == "REFER" and d.summary.seal_hash == issued.seal_hash
    assert issued.seal_hash[:16] in d.tickets[0].text and d.tickets[0].pdf == issued.pdf
    assert (tmp_path / "out" / f"ticket-{iid:06d}.txt").read_text() == issued.text
    assert repo.get_inspection(iid).tickets[0].printed_at is not None
    assert repo.verify().ok


def test_issue_ticket_refuses_a_verdict_that_contradicts_the_log(repo: LogRepository) -> None:
    iid, _ = populate(repo, n=3, close="FAIL")
    with pytest.raises(TicketError, match="closed as FAIL"):
        issue_ticket(repo, iid, _data())


def test_a_failed_print_is_recorded_and_reprint_works(repo: LogRepository, tmp_path: Path) -> None:
    iid, _ = populate(repo, n=3, close=None)
    issued = issue_ticket(repo, iid, _data(), LpBackend(command="lp-that-does-not-exist"))
    assert issued.printing is not None and not issued.printing.result(10).ok
    t = repo.get_inspection(iid).tickets[0]
    assert t.printed_at is None and t.print_error is not None and "not installed" in t.print_error
    out = reprint(repo, iid, FileBackend(tmp_path))
    assert out.ok and repo.get_inspection(iid).tickets[0].printed_at is not None
    assert os.path.exists(tmp_path / f"ticket-{iid:06d}.pdf")  # the original never came out: this is it
    assert repo.verify().ok
