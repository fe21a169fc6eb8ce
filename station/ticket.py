"""The inspection ticket: plain text for an 80-column line printer, a one-page PDF, and printer backends.

The sequencer fills a TicketData (SI inside: N, m; the threshold as a fraction of g) and calls
``issue_ticket``, which closes the inspection with the ticket's verdict if needed, seals it, prints the seal on
the ticket, stores text and PDF in the log and hands them to a printer backend on a worker thread.

Backends, chosen by name: ``file`` (writes .txt and .pdf into a directory), ``lp`` (CUPS, subprocess with a
timeout), ``escpos`` (receipt printer via python-escpos, imported only when used).
"""

from __future__ import annotations

import getpass
import logging
import os
import re
import shutil
import subprocess
import textwrap
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, Protocol

from model.inputs import escape_control
from model.units import G0
from station.errors import StationError
from station.log.models import Outcome
from station.log.repository import LogRepository
from station.log.seal import seal_text

log = logging.getLogger(__name__)

WIDTH = 80
LP_TIMEOUT_S = 20.0


class TicketError(StationError):
    """The ticket cannot be made from the data given; the message names the field."""


class PrintError(StationError):
    """The ticket could not be printed; the message says what to do."""


@dataclass(frozen=True)
class TicketGroup:
    """One axle group as weighed. Loads in N (shown in kg), track in m."""

    name: str
    axles: int
    high_n: float | None
    low_n: float | None
    track_m: float | None = None
    note: str | None = None  # e.g. why it was not tilted

    @property
    def load_n(self) -> float | None:
        return None if self.high_n is None or self.low_n is None else self.high_n + self.low_n


@dataclass(frozen=True)
class TicketCg:
    """CG height of one unit (m above ground): apparent (rigid-body, from the tilt) and model-consistent."""

    label: str
    apparent_m: float | None
    model_m: float | None


@dataclass(frozen=True)
class TicketData:
    """Everything a ticket shows. Thresholds are lateral acceleration at first wheel lift, in g (fraction)."""

    station_id: str
    station_name: str
    time: datetime
    operator: str
    vehicle_id: str
    verdict: Outcome | str
    reason: str | None = None  # required for NOT_ASSESSED and ABORTED
    inspection_id: int | None = None
    plate: str | None = None
    permit: str | None = None
    vehicle_class: str = "general"
    groups: tuple[TicketGroup, ...] = ()
    cg: tuple[TicketCg, ...] = ()
    threshold_g: float | None = None
    threshold_lo_g: float | None = None  # 95 % interval
    threshold_hi_g: float | None = None
    limit_g: float | None = None
    limit_source: str | None = None
    would_pass_cg_m: float | None = None  # highest trailer CG height that meets the limit
    would_pass_lower_by_m: float | None = None  # equivalent lowering of the load
    would_pass_note: str | None = None
    seal_hash: str | None = None
    seal_seq: int | None = None  # the seal's number in the log's chain (printed beside it)
    # for enforcement (all optional: a ticket without them prints as before)
    location: str | None = None  # where the station stands
    trailer_plate: str | None = None
    units: str | None = None  # fleet unit numbers, e.g. "tractor 412, trailer T88"
    tyres: str | None = None  # the tyres used by the analysis, per group
    suspensions: str | None = None  # the suspensions used, per group
    action: str | None = None  # what the officer does: release / hold / refer (default: from the verdict)
    software_version: str | None = None
    last_calibration: str | None = None  # e.g. "last calibration 2026-12-01" or "CALIBRATION OVERDUE ..."

    def __post_init__(self) -> None:
        try:
            v = Outcome.parse(self.verdict)
        except ValueError:
            raise TicketError(
                f"ticket: unknown verdict {self.verdict!r}", f"use one of {', '.join(o.value for o in Outcome)}"
            ) from None
        object.__setattr__(self, "verdict", v)
        if v in (Outcome.NOT_ASSESSED, Outcome.ABORTED) and not (self.reason and self.reason.strip()):
            raise TicketError(f"ticket: a {v.value} ticket must carry the reason")
        # a FAIL the deck decided (the guard stopped the tilt near lift far below the limit) has no modelled
        # threshold: its reason says what was measured instead
        deck_fail = v is Outcome.FAIL and self.threshold_g is None and bool(self.reason and self.reason.strip())
        if v in (Outcome.PASS, Outcome.FAIL, Outcome.REFER):
            needed = ("limit_g",) if deck_fail else ("threshold_g", "threshold_lo_g", "threshold_hi_g", "limit_g")
            missing = [n for n in needed if getattr(self, n) is None]
            if missing:
                raise TicketError(f"ticket: a {v.value} verdict needs {', '.join(missing)}")
        if self.time.tzinfo is None:
            object.__setattr__(self, "time", self.time.replace(tzinfo=UTC))


# --- text ------------------------------------------------------------------------------------
def _kg(n: float | None) -> str:
    return "-" if n is None else f"{n / G0:,.0f}"


def _m(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _field(label: str, value: str, width: int) -> list[str]:
    head = f"{label:<11}: "
    return textwrap.wrap(
        escape_control(re.sub(r"[\t\n\r]+", " ", value or "-")),  # no escape sequence or cut command from a value
        width,
        initial_indent=head,
        subsequent_indent=" " * len(head),
        break_long_words=True,
        break_on_hyphens=False,
    ) or [head.rstrip()]


ACTION_TEXT = {
    Outcome.PASS: "RELEASE: the vehicle may continue",
    Outcome.FAIL: "HOLD: the vehicle may not continue until the load is lowered or reduced and it passes",
    Outcome.REFER: "REFER to a full tilt-table test before the vehicle continues",
    Outcome.NOT_ASSESSED: "REFER: no verdict; inspect again or refer to a tilt-table test",
    Outcome.ABORTED: "REFER: inspection aborted; inspect again",
}

_VERDICT_TEXT = {
    Outcome.PASS: "PASS - meets the rollover threshold limit",
    Outcome.FAIL: "FAIL - below the rollover threshold limit",
    Outcome.REFER: "REFER - marginal: send for a full tilt-table test",
    Outcome.NOT_ASSESSED: "NOT ASSESSED",
    Outcome.ABORTED: "ABORTED",
}


def render_text(data: TicketData, width: int = WIDTH) -> str:
    """The ticket as plain text, no line longer than ``width`` (>= 60) characters."""
    if width < 60:
        raise TicketError(f"ticket width must be at least 60 columns, got {width}")
    rule, thin = "=" * width, "-" * width
    out = [rule, "TILT-DECK ROLLOVER SCREENING - INSPECTION TICKET".center(width).rstrip(), rule]
    out += _field("Station", f"{data.station_id}  {data.station_name}".strip(), width)
    if data.location:
        out += _field("Location", data.location, width)
    when = data.time.strftime("%Y-%m-%d %H:%M:%S %Z").strip()
    if data.time.utcoffset() != timedelta(0):
        when += data.time.astimezone(UTC).strftime("  (%Y-%m-%d %H:%M:%S UTC)")
    out += _field("Date, time", when, width)
    out += _field("Inspection", "-" if data.inspection_id is None else str(data.inspection_id), width)
    out += _field("Operator", data.operator, width)
    veh = [f"plate {data.plate}" if data.plate else "", f"id {data.vehicle_id}" if data.vehicle_id else ""]
    veh.append(f"trailer plate {data.trailer_plate}" if data.trailer_plate else "")
    veh.append(f"permit {data.permit}" if data.permit else "")
    out += _field("Vehicle", "   ".join(x for x in veh if x) or "-", width)
    if data.units:
        out += _field("Unit nos", data.units, width)
    out += _field("Class", data.vehicle_class, width)
    if data.tyres:
        out += _field("Tyres", data.tyres, width)
    if data.suspensions:
        out += _field("Suspension", data.suspensions, width)
    out.append(thin)
    if data.groups:
        out.append(f"{'AXLE GROUP LOADS':<22}{'axles':>6}{'track m':>9}{'high kg':>11}{'low kg':>11}{'total kg':>11}")
        for g in data.groups:
            out.append(
                f"  {escape_control(g.name)[:20]:<20}{g.axles:>6}{_m(g.track_m):>9}{_kg(g.high_n):>11}"
                f"{_kg(g.low_n):>11}{_kg(g.load_n):>11}"
            )
            if g.note:
                out += textwrap.wrap(
                    escape_control(g.note), width, initial_indent="    note: ", subsequent_indent=" " * 10
                )
        loads = [g.load_n for g in data.groups]
        if loads and all(x is not None for x in loads):
            out.append(f"  {'GROSS WEIGHT':<20}{'':>6}{'':>9}{'':>11}{'':>11}{_kg(sum(x for x in loads if x)):>11}")
        out.append(thin)
    if data.cg:
        out.append(f"{'CG HEIGHT (m above ground)':<30}{'measured (apparent)':>22}{'model-consistent':>20}")
        for c in data.cg:
            out.append(f"  {escape_control(c.label)[:28]:<28}{_m(c.apparent_m):>22}{_m(c.model_m):>20}")
        out.append(thin)
    if data.threshold_g is not None:
        out += _field(
            "Threshold",
            f"{_g(data.threshold_g)} g lateral acceleration at first wheel lift "
            f"(95% interval {_g(data.threshold_lo_g)} to {_g(data.threshold_hi_g)} g)",
            width,
        )
    if data.limit_g is not None:
        out += _field("Limit", f"{_g(data.limit_g)} g   source: {data.limit_source or 'not stated'}", width)
    out.append(rule)
    verdict = Outcome(data.verdict)
    out += textwrap.wrap(f"VERDICT: {_VERDICT_TEXT[verdict]}", width)
    if data.reason:
        out += _field("Reason", data.reason, width)
    wp: list[str] = []
    if data.would_pass_cg_m is not None:
        wp.append(f"trailer CG height at most {_m(data.would_pass_cg_m)} m")
    if data.would_pass_lower_by_m is not None and data.would_pass_lower_by_m > 0.005:
        wp.append(f"i.e. the load lowered by {_m(data.would_pass_lower_by_m)} m")
    if data.would_pass_note:
        wp.append(data.would_pass_note)
    if wp:
        out += _field("Margin" if verdict is Outcome.PASS else "Would pass", ", ".join(wp), width)
    if data.action or data.location or data.software_version or data.last_calibration:
        out += _field("ACTION", data.action or ACTION_TEXT[verdict], width)
    out.append(rule)
    if data.software_version:
        out += _field("Software", f"tiltdeck {data.software_version}", width)
    if data.last_calibration:
        out += _field("Calibration", data.last_calibration, width)
    out += _field("Officer", f"{data.operator}   signature: ____________________", width)
    # the seal on a line of its own: filling it in never re-wraps the text around it
    out.append(f"{'Seal':<11}: {seal_text(data.seal_hash, data.seal_seq)}")
    out.append(" " * 13 + "check it against the log: station verify-log --ticket FILE")
    return "\n".join(line.rstrip() for line in out) + "\n"


# --- PDF -------------------------------------------------------------------------------------
def _latin1(s: str) -> str:
    return s.encode("latin-1", "replace").decode("latin-1")  # the PDF core fonts are Latin-1 only


def build_pdf(data: TicketData) -> Any:
    """The one-page PDF as an fpdf.FPDF document (call .output() for bytes)."""
    from fpdf import FPDF

    lines = render_text(data).splitlines()[3:]  # the title is drawn separately
    pdf = FPDF(orientation="P", unit="mm", format="A4")
    pdf.set_auto_page_break(False)
    pdf.set_margins(15, 15, 15)
    pdf.add_page()
    pdf.set_title(_latin1(f"Inspection ticket {data.inspection_id or ''}".strip()))
    pdf.set_font("Helvetica", "B", 15)
    pdf.cell(0, 9, "Tilt-deck rollover screening - inspection ticket", new_x="LMARGIN", new_y="NEXT")
    pdf.set_font("Helvetica", "B", 13)
    pdf.cell(0, 8, _latin1(f"Verdict: {_VERDICT_TEXT[Outcome(data.verdict)]}"), border=1, new_x="LMARGIN", new_y="NEXT")
    pdf.ln(3)
    avail_mm = pdf.h - pdf.get_y() - 15
    size_pt = 9.0
    # shrink the body so that it always fits on the one page
    while size_pt > 4 and len(lines) * size_pt * 0.3528 * 1.25 > avail_mm:
        size_pt -= 0.5
    pdf.set_font("Courier", "", size_pt)
    line_h = size_pt * 0.3528 * 1.25
    for line in lines:
        pdf.cell(0, line_h, _latin1(line), new_x="LMARGIN", new_y="NEXT")
    return pdf


def render_pdf(data: TicketData) -> bytes:
    return bytes(build_pdf(data).output())


# --- printers --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PrintJob:
    name: str  # file-name safe job name, e.g. "ticket-000042"
    text: str
    pdf: bytes | None = None


@dataclass(frozen=True)
class PrintOutcome:
    ok: bool
    backend: str
    message: str
    paths: tuple[str, ...] = ()


class PrinterBackend(Protocol):
    name: str

    def print_ticket(self, job: PrintJob) -> PrintOutcome:
        """Print the job or raise PrintError."""
        ...


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name) or "ticket"


TICKET_FILE_MODE = 0o640  # owner and group only: a ticket names the driver and the vehicle
TICKET_DIR_MODE = 0o750


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, TICKET_FILE_MODE)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.chmod(path, TICKET_FILE_MODE)


class FileBackend:
    """Writes NAME.txt (and NAME.pdf) into a directory (files 0640, a new directory 0750)."""

    name = "file"

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)

    def print_ticket(self, job: PrintJob) -> PrintOutcome:
        base = _safe_name(job.name)
        try:
            if not self.directory.is_dir():
                self.directory.mkdir(parents=True, exist_ok=True)
                os.chmod(self.directory, TICKET_DIR_MODE)
            paths = [self.directory / f"{base}.txt"]
            _write_private(paths[0], job.text.encode("utf-8"))
            if job.pdf is not None:
                paths.append(self.directory / f"{base}.pdf")
                _write_private(paths[1], job.pdf)
        except OSError as exc:
            raise PrintError(
                f"cannot write the ticket into {self.directory}: {exc.strerror}", "check the ticket folder"
            ) from None
        return PrintOutcome(True, self.name, f"written to {paths[0]}", tuple(str(p) for p in paths))


class LpBackend:
    """CUPS ``lp``: sends the text (or the PDF) to a printer, waiting at most ``timeout_s``."""

    name = "lp"

    def __init__(
        self, printer: str | None = None, *, send: str = "text", timeout_s: float = LP_TIMEOUT_S, command: str = "lp"
    ):
        if send not in ("text", "pdf"):
            raise PrintError(f"lp backend: send must be 'text' or 'pdf', got {send!r}")
        self.printer, self.send, self.timeout_s, self.command = printer, send, timeout_s, command

    def print_ticket(self, job: PrintJob) -> PrintOutcome:
        exe = shutil.which(self.command)
        if exe is None:
            raise PrintError(
                f"the CUPS command '{self.command}' is not installed",
                "install the CUPS client (apt install cups-client) or configure the file backend",
            )
        argv = [exe, "-t", job.name]
        if self.printer:
            argv += ["-d", self.printer]
        data = job.pdf if self.send == "pdf" and job.pdf is not None else job.text.encode("utf-8")
        argv.append("-")
        try:
            proc = subprocess.run(argv, input=data, capture_output=True, timeout=self.timeout_s, check=False)
        except subprocess.TimeoutExpired:
            raise PrintError(
                f"lp did not answer within {self.timeout_s:g} s", "check the printer and the CUPS queue (lpstat -p)"
            ) from None
        except OSError as exc:
            raise PrintError(f"cannot run {exe}: {exc.strerror}") from None
        if proc.returncode != 0:
            err = proc.stderr.decode("utf-8", "replace").strip() or f"exit status {proc.returncode}"
            raise PrintError(f"lp refused the ticket: {err}", "check the printer name and the CUPS queue (lpstat -p)")
        return PrintOutcome(True, self.name, proc.stdout.decode("utf-8", "replace").strip() or "sent to lp")


class EscPosBackend:
    """ESC/POS receipt printer through python-escpos (imported only here).

    ``device``: ``usb:VID:PID`` (hex), ``network:HOST[:PORT]``, ``serial:DEVICE[:BAUD]`` or ``file:PATH``.
    Lines are re-wrapped to the paper's ``width`` in characters.
    """

    name = "escpos"

    def __init__(self, device: str, *, width: int = 48, cut: bool = True):
        self.device, self.width, self.cut = device, width, cut

    def _open(self) -> Any:
        try:
            from escpos import printer  # type: ignore[import-not-found]
        except ImportError:
            raise PrintError(
                "the ESC/POS backend needs the python-escpos package, which is not installed",
                "pip install python-escpos, or configure the file or lp backend",
            ) from None
        kind, _, rest = self.device.partition(":")
        try:
            if kind == "usb":
                vid, pid = rest.split(":")
                return printer.Usb(int(vid, 16), int(pid, 16))
            if kind == "network":
                host, _, port = rest.partition(":")
                return printer.Network(host, port=int(port or 9100))
            if kind == "serial":
                dev, _, baud = rest.partition(":")
                return printer.Serial(dev, baudrate=int(baud or 9600))
            if kind == "file":
                return printer.File(rest)
        except ValueError:
            pass
        raise PrintError(
            f"ESC/POS device {self.device!r} not understood",
            "use usb:VID:PID, network:HOST[:PORT], serial:DEVICE[:BAUD] or file:PATH",
        )

    def print_ticket(self, job: PrintJob) -> PrintOutcome:
        p = self._open()
        lines: list[str] = []
        for line in job.text.splitlines():  # escaped again: a stored ticket may predate the escaping in _field
            lines += textwrap.wrap(escape_control(line), self.width) or [""]
        try:
            p.text("\n".join(lines) + "\n")
            if self.cut:
                p.cut()
            p.close()
        except Exception as exc:  # noqa: BLE001 - python-escpos raises many unrelated types
            raise PrintError(f"ESC/POS printer {self.device}: {exc}", "check the printer's cable and paper") from None
        return PrintOutcome(True, self.name, f"printed on {self.device}")


BACKENDS: dict[str, Callable[..., PrinterBackend]] = {"file": FileBackend, "lp": LpBackend, "escpos": EscPosBackend}


def make_backend(name: str, **options: Any) -> PrinterBackend:
    """A backend by name with its options (file: directory; lp: printer, send, timeout_s; escpos: device, width)."""
    factory = BACKENDS.get(name)
    if factory is None:
        raise PrintError(f"unknown ticket printer backend {name!r}", f"use one of {', '.join(BACKENDS)}")
    try:
        return factory(**options)
    except TypeError as exc:
        raise PrintError(f"printer backend {name!r}: bad options ({exc})") from None


def print_now(backend: PrinterBackend, job: PrintJob) -> PrintOutcome:
    """Print and report; never raises (the outcome says what went wrong)."""
    try:
        return backend.print_ticket(job)
    except PrintError as exc:
        log.warning("ticket %s not printed on %s: %s", job.name, backend.name, exc.user_message)
        return PrintOutcome(False, backend.name, exc.user_message)
    except Exception as exc:  # noqa: BLE001 - a printer must never take the station down
        log.exception("ticket %s: printer backend %s failed", job.name, backend.name)
        return PrintOutcome(False, backend.name, f"printer backend failed: {exc}")


def print_async(
    backend: PrinterBackend, job: PrintJob, on_done: Callable[[PrintOutcome], None] | None = None
) -> Future[PrintOutcome]:
    """Print on a worker thread; the future (and ``on_done``, called on that thread) gets the outcome."""
    fut: Future[PrintOutcome] = Future()

    def work() -> None:
        outcome = print_now(backend, job)
        if on_done is not None:
            try:
                on_done(outcome)
            except Exception:  # noqa: BLE001
                log.exception("ticket %s: print callback failed", job.name)
        fut.set_result(outcome)

    threading.Thread(target=work, name=f"print-{job.name}", daemon=True).start()
    return fut


# --- the log's side --------------------------------------------------------------------------
@dataclass(frozen=True)
class IssuedTicket:
    inspection_id: int
    ticket_id: int
    seal_hash: str
    text: str
    pdf: bytes
    printing: Future[PrintOutcome] | None  # None when no backend was given
    seal_seq: int | None = None


def job_name(inspection_id: int, suffix: str = "") -> str:
    return f"ticket-{inspection_id:06d}{suffix}"


def issue_ticket(
    repo: LogRepository, inspection_id: int, data: TicketData, backend: PrinterBackend | None = None
) -> IssuedTicket:
    """Close (with the ticket's verdict, if still open), store the ticket, seal, fill its seal in (one
    transaction), and print it; the print is logged and sealed as print 0 (the original)."""
    data = replace(data, inspection_id=inspection_id, seal_hash=None, seal_seq=None)
    detail = repo.get_inspection(inspection_id)
    verdict = Outcome(data.verdict)
    if detail.summary.closed_at is not None and detail.summary.outcome != verdict.value:
        raise TicketError(
            f"inspection {inspection_id} closed as {detail.summary.outcome} but the ticket says {verdict.value}"
        )
    done_pdf: list[bytes] = []

    def finish(seal_hash: str, seq: int) -> tuple[str, bytes | None]:
        sealed = replace(data, seal_hash=seal_hash, seal_seq=seq)
        pdf = render_pdf(sealed)
        done_pdf.append(pdf)
        return render_text(sealed), pdf

    info = repo.close_and_seal(inspection_id, verdict, data.reason, ticket_text=render_text(data), finish=finish)
    assert info.ticket_id is not None
    ticket_id = info.ticket_id
    sealed = replace(data, seal_hash=info.hash, seal_seq=info.seq)
    text, pdf = render_text(sealed), done_pdf[-1]
    fut = None
    if backend is not None:
        who = data.operator

        def done(outcome: PrintOutcome) -> None:
            repo.record_print(
                ticket_id, outcome.backend, ok=outcome.ok, message=outcome.message, paths=outcome.paths, who=who
            )

        fut = print_async(backend, PrintJob(job_name(inspection_id), text, pdf), done)
    return IssuedTicket(inspection_id, ticket_id, info.hash, text, pdf, fut, info.seq)


def record_data(repo: LogRepository, inspection_id: int, outcome: Outcome | str, reason: str) -> TicketData:
    """A ticket from what the log holds of an inspection that ends without a verdict (aborted, not assessed):
    who, which vehicle, the groups weighed with their loads, and why it ended."""
    d = repo.get_inspection(inspection_id)
    s = d.summary
    groups = tuple(
        TicketGroup(
            name=g.name,
            axles=len(g.axles),
            high_n=g.zero_high_n,
            low_n=g.zero_low_n,
            track_m=g.axles[0].track_m if g.axles else None,
            note=g.skipped_reason or (f"{g.sample_count} samples recorded" if g.sample_count else None),
        )
        for g in d.groups
    )
    return TicketData(
        station_id=s.station_id,
        station_name=str(d.station.get("name", "")),
        time=datetime.now(UTC),
        operator=s.operator,
        vehicle_id=s.vehicle_id,
        verdict=outcome,
        reason=reason,
        inspection_id=inspection_id,
        plate=s.plate,
        permit=s.permit,
        vehicle_class=s.vehicle_class,
        groups=groups,
    )


def close_with_record(repo: LogRepository, inspection_id: int, outcome: Outcome | str, reason: str) -> IssuedTicket:
    """Close an inspection that ends without a verdict and seal it, with a ticket (not printed) that records what
    was measured; print it later with ``reprint``. An inspection closed already is sealed with its own outcome."""
    d = repo.get_inspection(inspection_id)
    if d.summary.closed_at is not None and d.summary.outcome is not None:
        outcome, reason = d.summary.outcome, d.summary.outcome_reason or reason
    return issue_ticket(repo, inspection_id, record_data(repo, inspection_id, outcome, reason), None)


def reprint_mark(number: int, at: datetime, who: str) -> str:
    """The line printed above a reprint: REPRINT n, when (UTC) and by whom."""
    return f"*** REPRINT {number}  {at.astimezone(UTC):%Y-%m-%d %H:%M:%S} UTC  by {who or 'unknown'} ***"


def reprint_pdf(text: str, mark: str) -> bytes:
    """A reprint as a one-page PDF: the mark in a box, then the stored ticket text."""
    from fpdf import FPDF

    lines = text.splitlines()
    pdf = FPDF(orientation="P", unit="mm", format="A4")
    pdf.set_auto_page_break(False)
    pdf.set_margins(15, 15, 15)
    pdf.add_page()
    pdf.set_font("Helvetica", "B", 13)
    pdf.cell(0, 9, _latin1(mark), border=1, new_x="LMARGIN", new_y="NEXT")
    pdf.ln(3)
    size_pt = 9.0
    while size_pt > 4 and len(lines) * size_pt * 0.3528 * 1.25 > pdf.h - pdf.get_y() - 15:
        size_pt -= 0.5
    pdf.set_font("Courier", "", size_pt)
    for line in lines:
        pdf.cell(0, size_pt * 0.3528 * 1.25, _latin1(line), new_x="LMARGIN", new_y="NEXT")
    return bytes(pdf.output())


def reprint(
    repo: LogRepository, inspection_id: int, backend: PrinterBackend, *, who: str | None = None
) -> PrintOutcome:
    """Print the stored (sealed) ticket of an inspection again, marked REPRINT n with the time and ``who``
    (default: the login name); waits for the backend. Every print is logged and sealed, files are never
    overwritten (``ticket-NNNNNN-reprint-N``). A ticket never printed before prints as the original."""
    detail = repo.get_inspection(inspection_id)
    if not detail.tickets:
        if detail.summary.closed_at is None:
            raise TicketError(f"inspection {inspection_id} is still open: close it before printing its record")
        raise TicketError(
            f"inspection {inspection_id} has no ticket (closed by older software without one)",
            "`station review show` and `review export` give what was measured",
        )
    t = detail.tickets[-1]
    if who is None:
        try:
            who = getpass.getuser()
        except (OSError, KeyError):
            who = "unknown"
    number = repo.next_print_number(t.id)
    at = datetime.now(UTC)
    if number == 0:
        mark, job = "", PrintJob(job_name(inspection_id), t.text, t.pdf)
    else:
        mark = reprint_mark(number, at, who)
        job = PrintJob(job_name(inspection_id, f"-reprint-{number}"), f"{mark}\n{t.text}", reprint_pdf(t.text, mark))
    outcome = print_now(backend, job)
    repo.record_print(
        t.id,
        outcome.backend,
        ok=outcome.ok,
        message=outcome.message,
        paths=outcome.paths,
        who=who,
        mark=mark,
        number=number,
        at=at,
    )
    return outcome
