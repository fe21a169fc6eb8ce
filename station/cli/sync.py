"""`station sync`: upload the station log's sealed records to the office database (docs/fleet.md).

Once (default) or in a loop until interrupted. Exit status 0: every record is at the office; 1: some are still
pending (office unreachable, station not registered, records refused: the report says which and why); 2: bad
arguments (URL, log). A record is marked sent only after the office committed it, so the command can be
interrupted or killed at any point and run again.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from typing import Any

from station.cli import UsageError
from station.fleet.sync import DEFAULT_INTERVAL_S, Syncer, SyncReport

HELP = "Upload sealed records (raw samples included) to the office database; safe to interrupt and repeat."

OFFICE_ENV = "STATION_OFFICE"


def add_office_argument(p: argparse.ArgumentParser) -> None:
    """``--office URL`` (default $STATION_OFFICE)."""
    p.add_argument(
        "--office",
        metavar="URL",
        default=None,
        help=f"the office database, postgresql+psycopg://USER:PASSWORD@HOST:PORT/DB (default: ${OFFICE_ENV})",
    )


def office_url(args: argparse.Namespace) -> str:
    url = getattr(args, "office", None) or os.environ.get(OFFICE_ENV)
    if not url:
        raise UsageError(f"no office database: give --office postgresql+psycopg://USER@HOST/DB or set ${OFFICE_ENV}")
    return str(url)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--db", metavar="URL_OR_PATH", default=None, help="station log (default: $STATION_DB or ./station-log.sqlite)"
    )
    add_office_argument(p)
    p.add_argument("--station", metavar="ID", help="the station's id at the office (default: the log's station)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="take the log, the office ([fleet] office_url) and the station id ([station] id) from this station "
        "config when not given",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--once", action="store_true", help="offer every pending record once, then stop (default)")
    g.add_argument("--loop", action="store_true", help="keep syncing until interrupted (Ctrl-C, SIGTERM)")
    p.add_argument(
        "--interval", type=float, default=DEFAULT_INTERVAL_S, metavar="S", help="seconds between rounds in --loop"
    )
    p.add_argument("--batch", type=int, default=50, metavar="N", help="records per office transaction (default 50)")
    p.add_argument(
        "--reconcile",
        action="store_true",
        help="first compare the outbox with the office (after an office restore): what it lacks is sent again",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def _print(report: SyncReport, as_json: bool, office: str) -> None:
    if as_json:
        print(json.dumps(report.to_json(), sort_keys=True))
        return
    line = f"sync to {office}: {report.sent} stored, {report.already_held} already held, {report.pending} pending"
    print(line)
    for r in report.refused:
        print(f"  seal #{r.seq} {r.status}: {r.reason}")
    if report.error:
        print(f"  not done: {report.error}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from station.log.db import resolve_url

    if not (0 < args.interval <= 86400):
        raise UsageError(f"--interval {args.interval}: give a number of seconds from 0 to 86400 (one day)")
    if args.batch < 1:
        raise UsageError(f"--batch {args.batch}: give at least 1")
    db, station = args.db, args.station
    if args.config:
        from station.config import load_station_config
        from station.session import log_url

        cfg = load_station_config(args.config)
        db, station = log_url(cfg, db), station or cfg.station.id
        args.office = args.office or os.environ.get(OFFICE_ENV) or cfg.fleet.office_url or None
    syncer = Syncer(resolve_url(db), office_url(args), station, batch_records=args.batch)
    try:
        syncer.station_id()  # a missing or foreign log is a usage error (exit 2), not a pending upload
        office = syncer.status().office
        if args.reconcile:
            n = syncer.reconcile()
            print(f"reconciled with {office}: {n} record(s) the office lacks are pending again", file=sys.stderr)
        if not args.loop:
            report = syncer.sync_once()
            _print(report, args.json, office)
            return 0 if report.ok and report.pending == 0 else 1
        stop = threading.Event()
        previous: Any = signal.signal(signal.SIGTERM, lambda *_: stop.set())
        try:
            syncer.run(stop, args.interval, lambda r: _print(r, args.json, office))
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
        return 0
    finally:
        syncer.close()
