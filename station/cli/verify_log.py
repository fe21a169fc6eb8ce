"""`station verify-log`: recompute the seal chain and report every broken or altered record (exit 1 if any)."""

from __future__ import annotations

import argparse
import json
import sys

from station.log.repository import LogRepository

HELP = "Verify the station log's seals: reports every broken or altered record; exit status 1 if any."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db",
        metavar="URL_OR_PATH",
        default=None,
        help="station log: a file path or an SQLAlchemy URL (default: $STATION_DB or ./station-log.sqlite)",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    with LogRepository.open(args.db, create=False) as repo:
        report = repo.verify()
    if args.json:
        json.dump(
            {
                "ok": report.ok,
                "seals_checked": report.seals_checked,
                "problems": [
                    {"inspection_id": p.inspection_id, "seal_id": p.seal_id, "what": p.what} for p in report.problems
                ],
            },
            sys.stdout,
            indent=1,
        )
        sys.stdout.write("\n")
    elif report.ok:
        print(f"log OK: {report.seals_checked} sealed inspection(s), chain intact")
    else:
        print(f"log FAILED verification: {len(report.problems)} problem(s) in {report.seals_checked} seal(s)")
        for p in report.problems:
            print(f"  {p}")
    return 0 if report.ok else 1
