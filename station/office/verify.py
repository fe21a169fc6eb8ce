"""Verify what the office holds: every station's chain, signatures and parts, from the payloads alone."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Engine, func, select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from station.fleet.bundle import BundleError, parse_payload, verify_bundle
from station.log.seal import GENESIS_HASH, TICKET_SEAL_RE, ticket_text_for_seal

from .db import unreachable
from .models import OfficeQuarantine, OfficeRecord, OfficeStation


@dataclass
class StationCheck:
    station_id: str
    records: int = 0
    max_seq: int = 0
    problems: list[str] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)  # seqs not received (yet): the station may still send them
    quarantined: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        return {
            "station_id": self.station_id,
            "ok": self.ok,
            "records": self.records,
            "max_seq": self.max_seq,
            "missing": self.missing,
            "quarantined": self.quarantined,
            "problems": self.problems,
        }


def _ranges(nums: list[int]) -> str:
    out: list[str] = []
    i = 0
    while i < len(nums):
        j = i
        while j + 1 < len(nums) and nums[j + 1] == nums[j] + 1:
            j += 1
        out.append(f"#{nums[i]}" if i == j else f"#{nums[i]}-#{nums[j]}")
        i = j + 1
    return ", ".join(out)


def missing_text(missing: list[int]) -> str:
    return _ranges(missing)


def verify_station(s: Session, station: OfficeStation) -> StationCheck:
    """One station's records, in seq order: each verified with the registered key, chained to the one before."""
    check = StationCheck(station.station_id)
    check.quarantined = int(
        s.scalar(
            select(func.count()).select_from(OfficeQuarantine).where(OfficeQuarantine.station_id == station.station_id)
        )
        or 0
    )
    prev_seq, prev_hash = 0, GENESIS_HASH
    stmt = select(OfficeRecord).where(OfficeRecord.station_id == station.station_id).order_by(OfficeRecord.seq)
    rows = s.scalars(stmt.execution_options(yield_per=50))  # streamed: payloads with raw samples are large
    for r in rows:
        check.records += 1
        if r.seq != prev_seq + 1:
            check.missing += list(range(prev_seq + 1, r.seq))
        chained = prev_hash if r.seq == prev_seq + 1 else None
        if hashlib.sha256(r.payload).hexdigest() != r.payload_sha256:
            check.problems.append(
                f"seal #{r.seq}: the stored payload does not match its SHA-256 (altered at the office)"
            )
        check.problems += verify_bundle(r.payload, prev_hash=chained, public_hex=station.public_key)
        try:
            body = parse_payload(r.payload)
        except BundleError:
            body = None
        if body is not None:
            seal = body["seal"]
            cols = {"hash": r.hash, "prev_hash": r.prev_hash, "kind": r.kind, "subject": r.subject}
            if (
                body["station_id"] != station.station_id
                or body["seq"] != r.seq
                or any(seal.get(k) != v for k, v in cols.items())
            ):
                check.problems.append(
                    f"seal #{r.seq}: the record's columns differ from its payload (altered at the office)"
                )
        prev_seq, prev_hash = r.seq, r.hash
        s.expunge(r)  # payloads can be large: keep one at a time
    check.max_seq = prev_seq
    return check


def verify_office(engine: Engine, station_id: str | None = None) -> list[StationCheck]:
    """Verify every registered station (or one)."""
    try:
        with Session(engine) as s:
            stmt = select(OfficeStation).order_by(OfficeStation.station_id)
            if station_id is not None:
                stmt = stmt.where(OfficeStation.station_id == station_id)
            return [verify_station(s, st) for st in s.scalars(stmt).all()]
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None


def check_ticket(engine: Engine, station_id: str, text: str) -> tuple[bool, str]:
    """A printed ticket (or reprint) against the office copy: its seal must be a record the office holds, sound
    and signed by the station's registered key, and its text must be that record's ticket. (ok, what was found)."""
    m = TICKET_SEAL_RE.search(text)
    if m is None:
        return False, "no seal found on it (not a station ticket?)"
    prefix, seq_text = m.group(1), m.group(2)
    body_text = text.split("\n", 1)[1] if text.startswith("*** REPRINT") else text
    try:
        with Session(engine) as s:
            station = s.get(OfficeStation, station_id)
            if station is None:
                return False, f"station {station_id!r} is not registered at the office"
            stmt = select(OfficeRecord).where(
                OfficeRecord.station_id == station_id,
                OfficeRecord.kind == "inspection",
                OfficeRecord.hash.startswith(prefix),
            )
            if seq_text:
                stmt = stmt.where(OfficeRecord.seq == int(seq_text))
            rec = s.scalars(stmt).first()
            if rec is None:
                where = f"seal #{seq_text}" if seq_text else f"an inspection seal starting {prefix}"
                return False, f"the office holds no {station_id} {where} with this hash (not received yet, or forged)"
            problems = verify_bundle(rec.payload, prev_hash=None, public_hex=station.public_key)
            body = parse_payload(rec.payload)
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None
    if problems:
        return False, f"the office copy of seal #{rec.seq} does not verify: " + "; ".join(problems)
    fmt1 = body["seal"]["format"] == 1
    normalised = ticket_text_for_seal(body_text, rec.hash, None if fmt1 else rec.seq)
    content = body.get("content") or {}
    if not any(t.get("text") == normalised for t in content.get("tickets") or []):
        return False, f"its text differs from the ticket the office holds for {station_id} seal #{rec.seq}"
    iid = (content.get("inspection") or {}).get("id")
    return True, f"matches {station_id} inspection {iid}, seal #{rec.seq} {prefix} (office copy, signature verified)"
