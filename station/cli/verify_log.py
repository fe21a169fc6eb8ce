"""`station verify-log`: recompute the seal chain and report every broken or altered record (exit 1 if any).

Read only: the log is opened without writing (a read-only copy can be verified). The chain is checked against
the anchor file beside the log (or ``--anchor FILE``), the station's signatures (``--public-key FILE``, default
the key in the log's folder) and printed tickets (``--ticket FILE``). Aborted and not-assessed inspections are
sealed outcomes like any other: they are counted, never reported as broken.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from station.errors import InputError
from station.log.anchor import AnchorFile
from station.log.repository import LogRepository
from station.log.seal import TICKET_SEAL_RE, Problem, VerifyReport, outcome_counts_text

HELP = "Verify the station log's seals: reports every broken or altered record; exit status 1 if any."

_TICKET_SEAL = TICKET_SEAL_RE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db",
        metavar="URL_OR_PATH",
        default=None,
        help="station log: a file path or an SQLAlchemy URL (default: $STATION_DB or ./station-log.sqlite)",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--anchor", metavar="FILE", help="the anchor file to check against (default: LOG.anchor beside it)")
    g.add_argument("--no-anchor", action="store_true", help="check the database alone (truncation goes unseen)")
    parser.add_argument(
        "--public-key",
        metavar="FILE",
        help="the station's public key (station-seal.pub, e.g. the office's copy): every seal must be signed by it",
    )
    parser.add_argument(
        "--ticket", metavar="FILE", action="append", default=[], help="a printed ticket (.txt) to check against the log"
    )


def _check_ticket(repo: LogRepository, path: str) -> Problem | str:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the ticket {path}: {getattr(exc, 'strerror', None) or exc}") from None
    m = _TICKET_SEAL.search(text)
    if m is None:
        return Problem(None, None, f"ticket {path}: no seal found on it (not a station ticket?)")
    prefix, seq = m.group(1), m.group(2)
    found = repo.find_seal(prefix, int(seq) if seq else None)
    if found is None:
        where = f"seal #{seq}" if seq else f"a seal starting {prefix}"
        return Problem(
            None, None, f"ticket {path}: the log has no {where} with this hash: the log was re-sealed or truncated"
        )
    iid, stored = found
    body = text.split("\n", 1)[1] if text.startswith("*** REPRINT") else text
    if stored is None or body != stored:
        return Problem(iid, None, f"ticket {path}: its text differs from the ticket the log holds for its seal")
    return f"ticket {path}: matches inspection {iid}, seal #{seq or '?'} {prefix}"


def run(args: argparse.Namespace) -> int:
    public_key = None
    repo = LogRepository.open_read_only(args.db)
    try:
        if args.public_key:
            from station.log.signing import read_public

            public_key = read_public(args.public_key)
        anchor: Any = False if args.no_anchor else (args.anchor or True)
        if args.anchor and not AnchorFile(args.anchor).exists():
            raise InputError(f"no anchor file {args.anchor}", "give the station's LOG.anchor file")
        report = repo.verify(anchor=anchor, public_key=public_key, require_signatures=public_key is not None)
        ticket_lines: list[str] = []
        extra: list[Problem] = []
        for t in args.ticket:
            r = _check_ticket(repo, t)
            (extra.append(r) if isinstance(r, Problem) else ticket_lines.append(r))
    finally:
        repo.close()
    if extra:
        report = VerifyReport(
            report.seals_checked,
            report.problems + tuple(extra),
            report.notes,
            report.outcomes,
            report.inspections_sealed,
            report.anchored,
            report.signatures_checked,
        )
    if args.json:
        d = report.to_json()
        d["tickets"] = ticket_lines
        json.dump(d, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0 if report.ok else 1
    outcomes = f" ({outcome_counts_text(report.outcomes)})" if report.outcomes else ""
    checks = [f"{report.seals_checked} seal(s) in the chain"]
    if report.anchored:
        checks.append(f"{report.anchored} anchored")
    if report.signatures_checked:
        checks.append(f"{report.signatures_checked} signature(s) checked")
    if report.ok:
        print(f"log OK: {report.inspections_sealed} sealed inspection(s){outcomes}, {', '.join(checks)}, chain intact")
    else:
        print(
            f"log FAILED verification: {len(report.problems)} problem(s) in {report.seals_checked} seal(s); "
            f"{report.inspections_sealed} sealed inspection(s){outcomes}"
        )
        for p in report.problems:
            print(f"  {p}")
    for line in ticket_lines:
        print(f"  {line}")
    for n in report.notes:
        print(f"  note: {n}")
    return 0 if report.ok else 1
