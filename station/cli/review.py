"""`station review`: list, show, export and reprint the inspections in the station log."""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any, TextIO

from model.units import G0
from station.errors import InputError
from station.log.models import Outcome
from station.log.repository import SAMPLE_COLUMNS, InspectionDetail, LogRepository

HELP = "Review the station log: list, show, export (json|csv) and reprint inspections."

CSV_HEADER = ("group", *SAMPLE_COLUMNS)


def _db_parent() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument(
        "--db",
        metavar="URL_OR_PATH",
        default=None,
        help="station log: a file path or an SQLAlchemy URL (default: $STATION_DB or ./station-log.sqlite)",
    )
    return p


MAX_ID = 2**63 - 1  # SQLite INTEGER


def inspection_id(text: str) -> int:
    """An inspection number for argparse: a whole number 1..2**63-1 (a larger one cannot be in the log)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:30]!r} is not an inspection number") from None
    if not 1 <= n <= MAX_ID:
        raise argparse.ArgumentTypeError(f"{text[:30]} is not an inspection number (1 to {MAX_ID})")
    return n


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common = _db_parent()
    sub = parser.add_subparsers(dest="review_command", metavar="ACTION", required=True)
    p = sub.add_parser("list", parents=[common], help="list inspections, newest first")
    p.add_argument("--since", metavar="DATE", help="started on or after DATE (YYYY-MM-DD, ISO time, or e.g. 7d)")
    p.add_argument("--plate", metavar="P", help="this registration plate (case and spaces ignored)")
    p.add_argument(
        "--verdict",
        metavar="V",
        type=str.upper,
        choices=[o.value for o in Outcome],
        help="only this outcome: " + ", ".join(o.value for o in Outcome),
    )
    p.add_argument("--limit", type=inspection_id, default=None, help="at most this many")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = sub.add_parser("show", parents=[common], help="show one inspection in full")
    p.add_argument("id", type=inspection_id, metavar="ID")
    p.add_argument("--json", action="store_true", help="print JSON")
    p = sub.add_parser("export", parents=[common], help="export one inspection (json: the recording format)")
    p.add_argument("id", type=inspection_id, metavar="ID")
    p.add_argument("--format", choices=("json", "csv"), default="json", help="json (for station replay) or csv")
    p.add_argument("--out", metavar="FILE", help="write here instead of standard output")
    p = sub.add_parser("reprint", parents=[common], help="print the stored ticket of an inspection again")
    p.add_argument("id", type=inspection_id, metavar="ID")
    p.add_argument("--backend", choices=("file", "lp", "escpos"), default="file")
    p.add_argument("--dir", default="tickets", help="file backend: folder for the .txt and .pdf (default tickets)")
    p.add_argument("--printer", help="lp backend: CUPS printer name (default: the CUPS default)")
    p.add_argument("--device", help="escpos backend: usb:VID:PID, network:HOST[:PORT], serial:DEV[:BAUD], file:PATH")
    p.add_argument("--who", metavar="NAME", help="who reprints (logged and printed on the reprint; default: login)")


def parse_since(text: str, now: datetime | None = None) -> datetime:
    """DATE / ISO datetime (local time when no zone is given) or ``Nd`` / ``Nh`` ago; returns an aware datetime."""
    now = now or datetime.now().astimezone()
    m = re.fullmatch(r"\s*(\d+)\s*([dh])\s*", text)
    if m:
        n = int(m.group(1))
        try:
            return now - (timedelta(days=n) if m.group(2) == "d" else timedelta(hours=n))
        except OverflowError:
            raise InputError(f"--since {text.strip()[:30]} reaches before year 1", "give a shorter time") from None
    try:
        t = datetime.fromisoformat(text.strip())
    except ValueError:
        raise InputError(
            f"--since {text!r} is not a date", "use YYYY-MM-DD, an ISO date and time, or e.g. 7d for a week ago"
        ) from None
    return t if t.tzinfo is not None else t.astimezone()


def _local(t: datetime | None) -> str:
    return "-" if t is None else t.astimezone().strftime("%Y-%m-%d %H:%M:%S")


def _list(repo: LogRepository, args: argparse.Namespace, out: TextIO) -> int:
    since = parse_since(args.since) if args.since else None
    rows = repo.list_inspections(since=since, plate=args.plate, verdict=args.verdict, limit=args.limit)
    if args.json:
        json.dump([r.to_json() for r in rows], out, indent=1)
        out.write("\n")
        return 0
    if not rows:
        print("no inspections match", file=out)
        return 0
    print(f"{'ID':>6}  {'STARTED':<19}  {'PLATE':<12} {'VEHICLE':<14} {'CLASS':<10} {'OUTCOME':<12} SEAL", file=out)
    for r in rows:
        print(
            f"{r.id:>6}  {_local(r.started_at):<19}  {(r.plate or '-')[:12]:<12} {(r.vehicle_id or '-')[:14]:<14} "
            f"{r.vehicle_class[:10]:<10} {(r.outcome or 'open: ' + r.state)[:12]:<12} "
            f"{r.seal_hash[:16] if r.seal_hash else '-'}",
            file=out,
        )
    return 0


def _show_text(d: InspectionDetail, out: TextIO) -> None:
    s = d.summary
    w = out.write
    w(f"Inspection {s.id}   station {s.station_id}\n")
    w(f"  started   {_local(s.started_at)}   closed {_local(s.closed_at)}\n")
    w(f"  operator  {s.operator or '-'}\n")
    w(
        f"  vehicle   id {s.vehicle_id or '-'}   plate {s.plate or '-'}   permit {s.permit or '-'}   "
        f"class {s.vehicle_class}\n"
    )
    reason = f" ({s.outcome_reason})" if s.outcome_reason else ""
    w(f"  state     {s.state}   outcome {s.outcome or '-'}{reason}\n")
    seq = f"#{d.seal_seq} " if d.seal_seq is not None else ""
    w(f"  seal      {seq}{s.seal_hash or 'not sealed'}\n")
    w("Axle groups\n")
    for g in d.groups:
        hi = "-" if g.zero_high_n is None else f"{g.zero_high_n / G0:,.0f}"
        lo = "-" if g.zero_low_n is None else f"{g.zero_low_n / G0:,.0f}"
        tracks = ", ".join(f"{a.track_m:.3f}" for a in g.axles) or "-"
        w(
            f"  {g.name:<13} axles {len(g.axles)}  track m {tracks}  high {hi} kg  low {lo} kg  "
            f"samples {g.sample_count}" + (f"  skipped: {g.skipped_reason}" if g.skipped_reason else "") + "\n"
        )
    if d.entries:
        w("Operator entries\n")
        for k, v in d.entries.items():
            if v not in ({}, [], None, ""):
                w(f"  {k}: {json.dumps(v)}\n")
    w(f"Events ({len(d.events)})\n")
    for e in d.events:
        extra = f"  [{e.cause}]" if e.cause else ""
        w(f"  {_local(e.at)}  {e.severity:<7} {e.kind:<12} {e.state or '':<14} {e.message}{extra}\n")
    w(f"Results ({len(d.results)})\n")
    for r in d.results:
        w(f"  #{r.id} {_local(r.created_at)}  software {r.software_version}  config {r.config_hash[:16]}\n")
        w(f"    {json.dumps(r.analysis, sort_keys=True)[:400]}\n")
    for t in d.tickets:
        prints = [p for p in d.prints if p.ticket_id == t.id]
        if prints:
            ok = sum(1 for p in prints if p.ok)
            state = f"printed {ok} time(s)" if ok else "not printed"
        elif t.printed_at:
            state = f"printed {_local(t.printed_at)} via {t.backend} (before revision 0003: not sealed)"
        else:
            state = "not printed"
        if t.print_error:
            state += f", last error: {t.print_error}"
        w(f"Ticket #{t.id} ({state})\n")
        for p in prints:
            what = "original" if p.number == 0 else f"REPRINT {p.number}"
            result = "ok" if p.ok else f"FAILED: {p.message}"
            files = f"  {', '.join(p.paths)}" if p.paths else ""
            w(f"  print {what:<11} {_local(p.at)}  by {p.who or '-'}  via {p.backend}: {result}{files}\n")
        w(t.text if t.text.endswith("\n") else t.text + "\n")


def _export(repo: LogRepository, args: argparse.Namespace, out: TextIO) -> int:
    if args.format == "json":
        text = repo.export_recording(args.id).dumps() + "\n"
    else:
        buf = io.StringIO()
        wr = csv.writer(buf, lineterminator="\n")
        wr.writerow(CSV_HEADER)
        for group, row in repo.iter_samples(args.id):
            wr.writerow((group, *(repr(x) if isinstance(x, float) else x for x in row)))
        text = buf.getvalue()
    if args.out:
        try:
            Path(args.out).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot write {args.out}: {exc.strerror}") from None
        print(f"inspection {args.id} exported to {args.out} ({args.format})", file=sys.stderr)
    else:
        out.write(text)
    return 0


def _reprint(repo: LogRepository, args: argparse.Namespace, out: TextIO) -> int:
    from station.ticket import make_backend, reprint

    opts: dict[str, Any] = {}
    if args.backend == "file":
        opts["directory"] = args.dir
    elif args.backend == "lp":
        opts["printer"] = args.printer
    else:
        if not args.device:
            raise InputError("the escpos backend needs --device (usb:VID:PID, network:HOST, serial:DEV or file:PATH)")
        opts["device"] = args.device
    outcome = reprint(repo, args.id, make_backend(args.backend, **opts), who=args.who)
    if not outcome.ok:
        print(f"station review reprint: error: {outcome.message}", file=sys.stderr)
        return 1
    n = repo.get_inspection(args.id).prints[-1].number
    what = (
        "ticket printed (the original: it had not been printed before)"
        if n == 0
        else f"ticket reprinted as REPRINT {n}"
    )
    print(f"inspection {args.id}: {what} ({outcome.backend}: {outcome.message})", file=out)
    return 0


def run(args: argparse.Namespace) -> int:
    out = sys.stdout
    cmd = args.review_command
    # a reprint writes (it is logged and sealed): it takes the log's writer lock, the others only read
    with LogRepository.open(args.db, create=False, writer=cmd == "reprint") as repo:
        if cmd == "list":
            return _list(repo, args, out)
        if cmd == "show":
            detail = repo.get_inspection(args.id)
            if args.json:
                d: dict[str, Any] = detail.to_json()
                json.dump(d, out, indent=1)
                out.write("\n")
            else:
                _show_text(detail, out)
            return 0
        if cmd == "export":
            return _export(repo, args, out)
        if cmd == "reprint":
            return _reprint(repo, args, out)
    raise InputError(f"unknown review action {cmd!r}")
