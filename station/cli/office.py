"""`station office ...`: the fleet office database (PostgreSQL >= 15; docs/fleet.md).

init      create or upgrade the office schema (Alembic)
register  register a station and its public key (station-seal.pub)
list      the stations (records, inspections, quarantined), or one station's records, or the quarantine
show      one record: its seal, its verification, its content (or the exact bytes with --raw)
export    records as JSON Lines, each line the record's bytes exactly as the station sealed them
verify    every station's chain, signatures and parts, from the payloads (exit 1 on any problem)
quality   cross-station quality (station.office.quality)
"""

from __future__ import annotations

import argparse
import getpass
import json
import sys
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, func, select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from station.cli import UsageError
from station.cli.sync import add_office_argument, office_url

HELP = "The fleet office: init, register, list, show, export and verify records across stations; quality."


def _sub(sub: Any, name: str, help_: str) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(name, help=help_, description=help_)
    add_office_argument(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="office_command", metavar="SUBCOMMAND")
    _sub(sub, "init", "create the office schema, or upgrade it to this software's revision")
    r = _sub(sub, "register", "register a station and its public key")
    r.add_argument("--station", required=True, metavar="ID", help="the station's id (as its log names it)")
    r.add_argument("--public-key", required=True, metavar="FILE_OR_HEX", help="station-seal.pub, or its 64 hex digits")
    r.add_argument("--name", default="", help="the station's name")
    r.add_argument("--by", default=None, help="who registers it (default: the login name)")
    ls = _sub(sub, "list", "the stations; with --station its records; with --quarantine what was not merged")
    ls.add_argument("--station", metavar="ID")
    ls.add_argument("--kind", help="only records of this kind (inspection, ticket, print, event, calibration, station)")
    ls.add_argument("--quarantine", action="store_true", help="list the quarantined uploads instead")
    ls.add_argument("--limit", type=int, default=200, help="at most this many rows (default 200)")
    ls.add_argument("--json", action="store_true")
    sh = _sub(sub, "show", "one record: seal, verification and content")
    sh.add_argument("--station", required=True, metavar="ID")
    sh.add_argument("--seq", required=True, type=int, metavar="N", help="the seal's number (printed on the ticket)")
    sh.add_argument("--raw", action="store_true", help="write the record's exact bytes to stdout")
    sh.add_argument("--json", action="store_true")
    ex = _sub(sub, "export", "records as JSON Lines (each line: one record's exact bytes)")
    ex.add_argument("--station", metavar="ID", help="one station (default: every station)")
    ex.add_argument("--kind", help="only records of this kind")
    ex.add_argument("--out", required=True, metavar="FILE", help="the file to write ('-': stdout)")
    v = _sub(sub, "verify", "verify every station's chain and signatures (exit 1 on any problem)")
    v.add_argument("--station", metavar="ID")
    v.add_argument(
        "--ticket",
        metavar="FILE",
        action="append",
        default=[],
        help="a printed ticket (.txt) to check against the office copy (needs --station)",
    )
    v.add_argument("--json", action="store_true")
    from station.office import quality

    q = _sub(sub, "quality", quality.HELP)
    quality.add_arguments(q)


def run(args: argparse.Namespace) -> int:
    cmd = getattr(args, "office_command", None)
    if not cmd:
        raise UsageError("give a subcommand: init, register, list, show, export, verify or quality")
    if cmd == "quality":
        from station.office import quality

        args.office = office_url(args)
        return int(quality.run_cli(args) or 0)
    from station.office.db import make_office_engine

    engine = make_office_engine(office_url(args))
    try:
        if cmd == "init":
            return _init(engine)
        from station.office.db import check_office

        check_office(engine)
        return int(
            {"register": _register, "list": _list, "show": _show, "export": _export, "verify": _verify}[cmd](
                engine, args
            )
        )
    except DBAPIError as exc:
        from station.office.db import unreachable

        raise unreachable(engine, exc) from None
    finally:
        engine.dispose()


def _init(engine: Engine) -> int:
    from station.office.migrate import current, upgrade

    before = current(engine)
    after = upgrade(engine)
    where = engine.url.render_as_string(hide_password=True)
    state = "created" if before is None else ("already" if before == after else f"upgraded from {before}")
    print(f"office schema at {where}: {state} at revision {after}")
    return 0


def _read_key(text: str) -> str:
    from station.log.db import LogError
    from station.log.signing import read_public

    t = text.strip()
    if len(t) == 64 and all(c in "0123456789abcdefABCDEF" for c in t):
        return t.lower()
    if not Path(t).exists():
        raise UsageError(f"--public-key {text!r}: no such file, and not 64 hex digits")
    try:
        return read_public(t)
    except LogError as exc:
        raise UsageError(exc.user_message) from None


def _register(engine: Engine, args: argparse.Namespace) -> int:
    from station.log.signing import key_id
    from station.office.ingest import register_station

    key = _read_key(args.public_key)
    by = args.by if args.by is not None else getpass.getuser()
    new = register_station(engine, args.station, key, name=args.name, registered_by=by)
    print(f"station {args.station}: {'registered' if new else 'already registered'} (key id {key_id(key)})")
    return 0


def _list(engine: Engine, args: argparse.Namespace) -> int:
    from station.office.models import OfficeInspection, OfficeQuarantine, OfficeRecord, OfficeStation

    rows: list[dict[str, Any]] = []
    with Session(engine) as s:
        if args.quarantine:
            stmt = select(OfficeQuarantine).order_by(OfficeQuarantine.id.desc()).limit(args.limit)
            if args.station:
                stmt = stmt.where(OfficeQuarantine.station_id == args.station)
            rows = [
                {
                    "id": q.id,
                    "station_id": q.station_id,
                    "seq": q.seq,
                    "received_at": q.received_at.isoformat(),
                    "reason": q.reason,
                }
                for q in s.scalars(stmt)
            ]
            cols: tuple[str, ...] = ("id", "station_id", "seq", "received_at", "reason")
        elif args.station:
            stmt2 = (
                select(
                    OfficeRecord.seq,
                    OfficeRecord.kind,
                    OfficeRecord.subject,
                    OfficeRecord.sealed_at,
                    OfficeRecord.received_at,
                    OfficeRecord.hash,
                )
                .where(OfficeRecord.station_id == args.station)
                .order_by(OfficeRecord.seq)
                .limit(args.limit)
            )
            if args.kind:
                stmt2 = stmt2.where(OfficeRecord.kind == args.kind)
            rows = [
                {
                    "seq": r.seq,
                    "kind": r.kind,
                    "subject": r.subject,
                    "sealed_at": r.sealed_at.isoformat(),
                    "received_at": r.received_at.isoformat(),
                    "hash": r.hash[:16],
                }
                for r in s.execute(stmt2)
            ]
            cols = ("seq", "kind", "subject", "sealed_at", "received_at", "hash")
        else:
            counts = _pairs(s.execute(select(OfficeRecord.station_id, func.count()).group_by(OfficeRecord.station_id)))
            last = _pairs(
                s.execute(
                    select(OfficeRecord.station_id, func.max(OfficeRecord.received_at)).group_by(
                        OfficeRecord.station_id
                    )
                )
            )
            insp = _pairs(
                s.execute(select(OfficeInspection.station_id, func.count()).group_by(OfficeInspection.station_id))
            )
            quar = _pairs(
                s.execute(select(OfficeQuarantine.station_id, func.count()).group_by(OfficeQuarantine.station_id))
            )
            for st in s.scalars(select(OfficeStation).order_by(OfficeStation.station_id)):
                lr = last.get(st.station_id)
                rows.append(
                    {
                        "station_id": st.station_id,
                        "name": st.name,
                        "records": counts.get(st.station_id, 0),
                        "inspections": insp.get(st.station_id, 0),
                        "quarantined": quar.get(st.station_id, 0),
                        "last_received": None if lr is None else lr.isoformat(),
                        "key": st.public_key[:16],
                    }
                )
            unknown = sorted(set(quar) - {r["station_id"] for r in rows})
            for sid in unknown:
                rows.append(
                    {
                        "station_id": sid,
                        "name": "(not registered)",
                        "records": 0,
                        "inspections": 0,
                        "quarantined": quar[sid],
                        "last_received": None,
                        "key": "",
                    }
                )
            cols = ("station_id", "name", "records", "inspections", "quarantined", "last_received", "key")
    if args.json:
        json.dump(rows, sys.stdout, indent=2, sort_keys=True)
        print()
        return 0
    if not rows:
        print("(none)")
        return 0
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols[:-1]}
    print("  ".join(c.ljust(widths[c]) for c in cols[:-1]) + "  " + cols[-1])
    for r in rows:
        print("  ".join(str(r[c]).ljust(widths[c]) for c in cols[:-1]) + "  " + str(r[cols[-1]]))
    return 0


def _record(s: Session, station_id: str, seq: int) -> Any:
    from station.office.models import OfficeRecord

    r = s.get(OfficeRecord, (station_id, seq))
    if r is None:
        raise UsageError(
            f"the office holds no record {station_id} seal #{seq}",
        )
    return r


def _show(engine: Engine, args: argparse.Namespace) -> int:
    from station.fleet.bundle import verify_bundle
    from station.log.seal import GENESIS_HASH
    from station.office.models import OfficeRecord, OfficeStation

    with Session(engine) as s:
        r = _record(s, args.station, args.seq)
        if args.raw:
            sys.stdout.buffer.write(r.payload)
            sys.stdout.buffer.flush()
            return 0
        st = s.get(OfficeStation, args.station)
        prev = (
            GENESIS_HASH
            if args.seq == 1
            else s.scalar(
                select(OfficeRecord.hash).where(
                    OfficeRecord.station_id == args.station, OfficeRecord.seq == args.seq - 1
                )
            )
        )
        problems = verify_bundle(r.payload, prev_hash=prev, public_hex=None if st is None else st.public_key)
        body = json.loads(r.payload)
    if args.json:
        json.dump(
            {"problems": problems, "received_at": r.received_at.isoformat(), "record": body},
            sys.stdout,
            indent=2,
            sort_keys=True,
        )
        print()
        return 1 if problems else 0
    seal = body["seal"]
    print(f"{args.station} seal #{args.seq}: {seal['kind']} {seal.get('subject')}")
    print(f"  sealed at {seal['sealed_at']}, received {r.received_at.isoformat()}")
    print(f"  hash {seal['hash']}\n  prev {seal['prev_hash']}")
    print(
        f"  signature {'present' if seal.get('signature') else 'none'}; "
        f"payload {len(r.payload)} bytes, sha256 {r.payload_sha256}"
    )
    print(
        "  verified: "
        + ("ok" if not problems else "; ".join(problems))
        + ("" if prev is not None else " (the record before it is not held: chain not checked)")
    )
    content = body.get("content") or {}
    if seal["kind"] == "inspection":
        insp = content.get("inspection") or {}
        rows = content.get("sample_rows") or {}
        print(
            f"  inspection {insp.get('id')}: plate {insp.get('plate')}, outcome {insp.get('outcome')}, "
            f"closed {insp.get('closed_at')}"
        )
        for g in content.get("groups") or []:
            n = len(rows.get(str(g.get("id")), []))
            print(
                f"    group {g.get('name')}: zero loads {g.get('zero_high_n')} N / {g.get('zero_low_n')} N, "
                f"{n} raw samples"
            )
    else:
        shown = {k: v for k, v in content.items() if k != "pdf"} if isinstance(content, dict) else content
        print("  " + json.dumps(shown, sort_keys=True)[:2000])
    return 1 if problems else 0


def _export(engine: Engine, args: argparse.Namespace) -> int:
    from station.office.models import OfficeRecord

    stmt = select(OfficeRecord).order_by(OfficeRecord.station_id, OfficeRecord.seq)
    if args.station:
        stmt = stmt.where(OfficeRecord.station_id == args.station)
    if args.kind:
        stmt = stmt.where(OfficeRecord.kind == args.kind)
    n = 0
    out = sys.stdout.buffer if args.out == "-" else None
    try:
        f = out or open(args.out, "wb")  # noqa: SIM115 - stdout or a file
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror}") from None
    try:
        with Session(engine) as s:
            for r in s.scalars(stmt.execution_options(yield_per=100)):
                f.write(r.payload + b"\n")  # canonical JSON has no raw newline: one record per line
                n += 1
                s.expunge(r)
    finally:
        if out is None:
            f.close()
        else:
            f.flush()
    if args.out != "-":
        print(f"exported {n} record(s) to {args.out}")
    return 0


def _verify(engine: Engine, args: argparse.Namespace) -> int:
    from station.office.verify import check_ticket, missing_text, verify_office

    if args.ticket and not args.station:
        raise UsageError("--ticket needs --station ID: the station that printed it")
    tickets = [(t, *check_ticket(engine, args.station, _read_text(t))) for t in args.ticket]
    checks = verify_office(engine, args.station)
    if args.station and not checks:
        raise UsageError(f"station {args.station!r} is not registered at the office")
    bad = [c for c in checks if not c.ok]
    bad_tickets = [t for t in tickets if not t[1]]
    if args.json:
        json.dump(
            {
                "ok": not bad and not bad_tickets,
                "stations": [c.to_json() for c in checks],
                "tickets": [{"file": f, "ok": ok, "what": what} for f, ok, what in tickets],
            },
            sys.stdout,
            indent=2,
            sort_keys=True,
        )
        print()
        return 1 if bad or bad_tickets else 0
    for c in checks:
        head = f"{c.station_id}: {c.records} record(s) up to seal #{c.max_seq}"
        extra = []
        if c.missing:
            extra.append(f"not received yet: {missing_text(c.missing)}")
        if c.quarantined:
            extra.append(f"{c.quarantined} upload(s) quarantined (station office list --quarantine)")
        print(
            head + (", " + ", ".join(extra) if extra else "") + (": ok" if c.ok else f": {len(c.problems)} problem(s)")
        )
        for p in c.problems:
            print(f"  {p}")
    if not checks:
        print("no stations registered")
    for f, ok, what in tickets:
        print(f"ticket {f}: {what}" if ok else f"ticket {f}: PROBLEM: {what}")
    print("office: " + ("ok" if not bad else f"{len(bad)} station(s) with problems"))
    return 1 if bad or bad_tickets else 0


def _read_text(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read the ticket {path}: {getattr(exc, 'strerror', None) or exc}") from None


def _pairs(result: Any) -> dict[Any, Any]:
    """(key, value) rows as a dict."""
    return {k: v for k, v in result}
