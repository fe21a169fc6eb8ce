"""Sealing closed inspections and verifying the chain (docs/log.md, "Sealing").

The canonical record of an inspection is a JSON object (sorted keys, no whitespace) of its row, operator
entries, axle groups, a digest of its raw samples in order, its events, results and tickets' text. The seal's
hash is ``sha256(prev_hash + canonical)`` where ``prev_hash`` is the hash of the previous seal (seals.id order;
the first one chains to GENESIS_HASH). A digest per part is kept beside the hash so that verification can say
*what* changed, not only that something did.

A ticket shows its own seal (the first SEAL_PREFIX_LEN hex digits); it is stored with SEAL_PLACEHOLDER before
sealing and filled in afterwards, so the canonical text replaces the prefix by the placeholder again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import struct
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from .db import LogError, UnknownInspectionError
from .models import AxleGroup, Entries, Event, Inspection, RawSample, Result, Seal, Ticket, utcnow

log = logging.getLogger(__name__)

GENESIS_HASH = "0" * 64
SEAL_PREFIX_LEN = 16
SEAL_PLACEHOLDER = "<<SEAL-PENDING>>"  # same width as the printed prefix
assert len(SEAL_PLACEHOLDER) == SEAL_PREFIX_LEN

PARTS = ("inspection", "entries", "groups", "samples", "events", "results", "tickets")
_SAMPLE = struct.Struct("<qq7d")


def _iso(t: datetime | None) -> str | None:
    return None if t is None else t.isoformat()


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def ticket_text_for_seal(text: str, seal_hash: str | None) -> str:
    """The ticket text as sealed: its printed seal prefix put back to the placeholder."""
    if seal_hash:
        return text.replace(seal_hash[:SEAL_PREFIX_LEN], SEAL_PLACEHOLDER)
    return text


def samples_digest(session: Session, inspection_id: int) -> dict[str, dict[str, Any]]:
    """Per group id: the count and sha256 of the raw samples in (seq, id) order."""
    cols = (
        RawSample.group_id,
        RawSample.seq,
        RawSample.t_s,
        RawSample.host_time_s,
        RawSample.theta_deg,
        RawSample.high_front_n,
        RawSample.high_rear_n,
        RawSample.low_front_n,
        RawSample.low_rear_n,
        RawSample.direction,
        RawSample.id,
    )
    stmt = (
        select(*cols)
        .where(RawSample.inspection_id == inspection_id)
        .order_by(RawSample.group_id, RawSample.seq, RawSample.id)
    )
    out: dict[str, dict[str, Any]] = {}
    h: Any = None
    current: int | None = None
    n = 0
    for row in session.execute(stmt):
        gid = row[0]
        if gid != current:
            if h is not None:
                out[str(current)] = {"count": n, "sha256": h.hexdigest()}
            h, current, n = hashlib.sha256(), gid, 0
        h.update(_SAMPLE.pack(row[1], row[10], *row[2:9]))
        h.update(row[9].encode("ascii", "replace"))
        n += 1
    if h is not None:
        out[str(current)] = {"count": n, "sha256": h.hexdigest()}
    return out


def canonical_record(session: Session, inspection_id: int, seal_hash: str | None = None) -> dict[str, Any]:
    """The canonical record of one inspection (``seal_hash``: its seal, to normalise the tickets' text)."""
    insp = session.get(Inspection, inspection_id)
    if insp is None:
        raise UnknownInspectionError(f"no inspection {inspection_id} in the log", "see `station review list`")
    entries = session.get(Entries, inspection_id)
    groups = session.scalars(
        select(AxleGroup).where(AxleGroup.inspection_id == inspection_id).order_by(AxleGroup.id)
    ).all()
    events = session.scalars(select(Event).where(Event.inspection_id == inspection_id).order_by(Event.id)).all()
    results = session.scalars(select(Result).where(Result.inspection_id == inspection_id).order_by(Result.id)).all()
    tickets = session.scalars(select(Ticket).where(Ticket.inspection_id == inspection_id).order_by(Ticket.id)).all()
    return {
        "inspection": {
            "id": insp.id,
            "station_id": insp.station_id,
            "started_at": _iso(insp.started_at),
            "closed_at": _iso(insp.closed_at),
            "operator": insp.operator,
            "vehicle_id": insp.vehicle_id,
            "plate": insp.plate,
            "permit": insp.permit,
            "vehicle_class": insp.vehicle_class,
            "state": insp.state,
            "outcome": insp.outcome,
            "outcome_reason": insp.outcome_reason,
            "station_snapshot": insp.station_snapshot,
            "strip_events": insp.strip_events,
            "truth": insp.truth,
        },
        "entries": None if entries is None else {"entries": entries.entries, "vehicle": entries.vehicle},
        "groups": [
            {
                "id": g.id,
                "name": g.name,
                "position": g.position,
                "geometry": g.geometry,
                "zero_high_n": g.zero_high_n,
                "zero_low_n": g.zero_low_n,
                "skipped_reason": g.skipped_reason,
            }
            for g in groups
        ],
        "samples": samples_digest(session, inspection_id),
        "events": [
            {
                "id": e.id,
                "at": _iso(e.at),
                "t_s": e.t_s,
                "kind": e.kind,
                "severity": e.severity,
                "message": e.message,
                "cause": e.cause,
                "state": e.state,
            }
            for e in events
        ],
        "results": [
            {
                "id": r.id,
                "created_at": _iso(r.created_at),
                "analysis": r.analysis,
                "software_version": r.software_version,
                "config_hash": r.config_hash,
            }
            for r in results
        ],
        "tickets": [{"id": t.id, "text": ticket_text_for_seal(t.text, seal_hash)} for t in tickets],
    }


def _parts(record: dict[str, Any]) -> dict[str, Any]:
    parts: dict[str, Any] = {k: _sha(canonical_json(record[k])) for k in PARTS if k != "samples"}
    parts["samples"] = record["samples"]  # per group: count + digest, to name the group
    return parts


def seal_hash(prev_hash: str, record: dict[str, Any]) -> str:
    return _sha(prev_hash + canonical_json(record))


def last_seal(session: Session) -> Seal | None:
    return session.scalars(select(Seal).order_by(Seal.id.desc()).limit(1)).first()


def seal_inspection(session: Session, inspection_id: int) -> Seal:
    """Seal a closed inspection onto the end of the chain (in the caller's transaction)."""
    insp = session.get(Inspection, inspection_id)
    if insp is None:
        raise UnknownInspectionError(f"no inspection {inspection_id} in the log")
    if insp.closed_at is None or insp.outcome is None:
        raise LogError(f"inspection {inspection_id} is not closed; close it with its outcome before sealing")
    existing = session.scalars(select(Seal).where(Seal.inspection_id == inspection_id)).first()
    if existing is not None:
        raise LogError(f"inspection {inspection_id} is already sealed ({existing.hash[:SEAL_PREFIX_LEN]})")
    prev = last_seal(session)
    prev_hash = GENESIS_HASH if prev is None else prev.hash
    record = canonical_record(session, inspection_id)
    seal = Seal(
        inspection_id=inspection_id,
        prev_hash=prev_hash,
        hash=seal_hash(prev_hash, record),
        parts=_parts(record),
        sealed_at=utcnow(),
    )
    session.add(seal)
    session.flush()
    log.info("inspection %d sealed: %s", inspection_id, seal.hash)
    return seal


@dataclass(frozen=True)
class Problem:
    """One broken or altered record found by verify()."""

    inspection_id: int | None
    seal_id: int | None
    what: str

    def __str__(self) -> str:
        who = f"inspection {self.inspection_id}" if self.inspection_id is not None else "log"
        return f"{who}: {self.what}"


@dataclass(frozen=True)
class VerifyReport:
    seals_checked: int
    problems: tuple[Problem, ...]

    @property
    def ok(self) -> bool:
        return not self.problems


_PART_NAMES = {
    "inspection": "the inspection row (times, operator, vehicle, outcome ...)",
    "entries": "the operator entries",
    "groups": "the axle groups (geometry, zero loads)",
    "events": "the events",
    "results": "the results (analysis)",
    "tickets": "the ticket text",
}


def _diff_parts(sealed: dict[str, Any], now: dict[str, Any], group_names: dict[str, str]) -> list[str]:
    out: list[str] = []
    for k in PARTS:
        if k == "samples":
            continue
        if sealed.get(k) != now[k]:
            out.append(f"{_PART_NAMES[k]} differ from the sealed record")
    s_old: dict[str, Any] = sealed.get("samples") or {}
    s_new: dict[str, Any] = now["samples"]
    for gid in sorted(set(s_old) | set(s_new), key=lambda x: int(x)):
        a, b = s_old.get(gid), s_new.get(gid)
        if a != b:
            name = group_names.get(gid, f"id {gid}")
            na = 0 if a is None else a["count"]
            nb = 0 if b is None else b["count"]
            detail = "values changed" if na == nb else f"{na} sealed, {nb} now"
            out.append(f"raw samples of group '{name}' differ from the sealed record ({detail})")
    return out


def verify(session: Session) -> VerifyReport:
    """Recompute the whole chain; every problem names the inspection and what differs."""
    problems: list[Problem] = []
    expected_prev = GENESIS_HASH
    prev_insp: int | None = None
    seals = session.scalars(select(Seal).order_by(Seal.id)).all()
    for s in seals:
        if s.prev_hash != expected_prev:
            after = f"inspection {prev_insp}" if prev_insp is not None else "the start of the chain"
            problems.append(
                Problem(
                    s.inspection_id,
                    s.id,
                    f"chain broken before seal #{s.id}: it does not follow {after} "
                    "(a sealed inspection was deleted, or seals were reordered or altered)",
                )
            )
        expected_prev, prev_insp = s.hash, s.inspection_id
        if session.get(Inspection, s.inspection_id) is None:
            problems.append(Problem(s.inspection_id, s.id, f"sealed (seal #{s.id}) but missing from the log: deleted"))
            continue
        record = canonical_record(session, s.inspection_id, s.hash)
        names = {str(g["id"]): g["name"] for g in record["groups"]}
        diffs = _diff_parts(s.parts or {}, _parts(record), names)
        for d in diffs:
            problems.append(Problem(s.inspection_id, s.id, f"altered: {d}"))
        if seal_hash(s.prev_hash, record) != s.hash and not diffs:
            problems.append(Problem(s.inspection_id, s.id, f"seal #{s.id} altered: its hash does not match the record"))
    sealed_ids = {s.inspection_id for s in seals}
    closed = session.scalars(select(Inspection.id).where(Inspection.closed_at.is_not(None)).order_by(Inspection.id))
    for iid in closed:
        if iid not in sealed_ids:
            problems.append(Problem(iid, None, "closed but not sealed (its seal was deleted, or sealing failed)"))
    orphans = session.scalar(
        select(func.count()).select_from(RawSample).where(RawSample.inspection_id.not_in(select(Inspection.id)))
    )
    if orphans:
        problems.append(Problem(None, None, f"{orphans} raw samples belong to no inspection (one was deleted)"))
    return VerifyReport(len(seals), tuple(problems))
