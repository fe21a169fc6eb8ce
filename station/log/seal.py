"""The seal chain over everything the log shows, and its verification (docs/log.md, "Sealing").

Every sealed row is one link of one chain (``seals``, in id order, ``prev_hash`` the hash of the link before;
the first chains to GENESIS_HASH). Link kinds: ``inspection`` (a closed record: its row, entries, groups, a
digest of the raw samples, events, results, the tickets' text), ``ticket`` (a ticket with its printed seal and
its PDF), ``print`` (one print or failed attempt), and station level ``event``, ``calibration`` and
``station`` (the station row, again each time it changes).

Format 2 (revision 0003): each link keeps a digest per part; ``hash = sha256(prev_hash + canonical {format,
kind, subject, sealed_at, parts})``; verification recomputes the parts from the rows (naming what changed) and
the hash from the parts. Format 1 (older seals, inspections only): ``hash = sha256(prev_hash + canonical
record)``, verified as before. The chain alone cannot tell a re-sealed log from a true one: the anchor file,
the printed tickets and the station's signatures can (station.log.anchor, station.log.signing).

A ticket shows its own seal (the first SEAL_PREFIX_LEN hex digits and the link's number); it is stored with
placeholders before sealing and filled in afterwards, so the canonical text puts the placeholders back.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from . import signing
from .anchor import AnchorContents
from .db import LogError, UnknownInspectionError
from .models import (
    AxleGroup,
    Calibration,
    Entries,
    Event,
    Inspection,
    Outcome,
    Print,
    RawSample,
    Result,
    Seal,
    Station,
    Ticket,
    utcnow,
)

log = logging.getLogger(__name__)

GENESIS_HASH = "0" * 64
SEAL_PREFIX_LEN = 16
SEAL_PLACEHOLDER = "<<SEAL-PENDING>>"  # same width as the printed prefix
SEQ_PLACEHOLDER = "#pending"
assert len(SEAL_PLACEHOLDER) == SEAL_PREFIX_LEN
FORMAT = 2

PARTS = ("inspection", "entries", "groups", "samples", "events", "results", "tickets")
KINDS = ("inspection", "ticket", "print", "event", "calibration", "station")
_SAMPLE = struct.Struct("<qq7d")


def _iso(t: datetime | None) -> str | None:
    return None if t is None else t.isoformat()


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def seal_text(seal_hash: str | None, seq: int | None) -> str:
    """What a ticket prints as its seal: ``sha256 <prefix>  log seal #<seq>`` (placeholders before sealing)."""
    if not seal_hash:
        return f"sha256 {SEAL_PLACEHOLDER}  log seal {SEQ_PLACEHOLDER}"
    if seq is None:
        return f"sha256 {seal_hash[:SEAL_PREFIX_LEN]}"
    return f"sha256 {seal_hash[:SEAL_PREFIX_LEN]}  log seal #{seq}"


TICKET_SEAL_RE = re.compile(rf"sha256 ([0-9a-f]{{{SEAL_PREFIX_LEN}}})(?:  log seal #(\d+))?")  # seal_text, printed


def ticket_text_for_seal(text: str, seal_hash: str | None, seq: int | None = None) -> str:
    """The ticket text as sealed: its printed seal (and link number) put back to the placeholders."""
    if not seal_hash:
        return text
    if seq is not None:
        text = text.replace(seal_text(seal_hash, seq), seal_text(None, None))
    return text.replace(seal_hash[:SEAL_PREFIX_LEN], SEAL_PLACEHOLDER)


def sample_bytes(
    seq: int,
    row_id: int,
    t_s: float,
    host_time_s: float,
    theta_deg: float,
    high_front_n: float,
    high_rear_n: float,
    low_front_n: float,
    low_rear_n: float,
    direction: str,
) -> bytes:
    """What one raw sample adds to its group's digest."""
    packed = _SAMPLE.pack(seq, row_id, t_s, host_time_s, theta_deg, high_front_n, high_rear_n, low_front_n, low_rear_n)
    return packed + direction.encode("ascii", "replace")


def samples_digest_of_rows(rows_by_group: dict[str, list[Any]]) -> dict[str, dict[str, Any]]:
    """The samples part from the rows themselves (per group id: [seq, id, t_s, host_time_s, theta_deg, four pad
    loads N, direction] in (seq, id) order), as ``samples_digest`` computes it from the log."""
    out: dict[str, dict[str, Any]] = {}
    for gid in sorted(rows_by_group, key=int):
        h = hashlib.sha256()
        for r in rows_by_group[gid]:
            h.update(sample_bytes(*r))
        out[str(gid)] = {"count": len(rows_by_group[gid]), "sha256": h.hexdigest()}
    return out


def sample_rows(session: Session, inspection_id: int) -> dict[str, list[list[Any]]]:
    """Per group id: the raw samples as [seq, id, t_s, host_time_s, theta_deg, four pad loads N, direction], in
    (seq, id) order (what a record bundle carries, and what the samples part digests)."""
    cols = (
        RawSample.group_id,
        RawSample.seq,
        RawSample.id,
        RawSample.t_s,
        RawSample.host_time_s,
        RawSample.theta_deg,
        RawSample.high_front_n,
        RawSample.high_rear_n,
        RawSample.low_front_n,
        RawSample.low_rear_n,
        RawSample.direction,
    )
    stmt = (
        select(*cols)
        .where(RawSample.inspection_id == inspection_id)
        .order_by(RawSample.group_id, RawSample.seq, RawSample.id)
    )
    out: dict[str, list[list[Any]]] = {}
    for row in session.execute(stmt):
        out.setdefault(str(row[0]), []).append(list(row[1:]))
    return out


def samples_digest(session: Session, inspection_id: int) -> dict[str, dict[str, Any]]:
    """Per group id: the count and sha256 of the raw samples in (seq, id) order."""
    return samples_digest_of_rows(sample_rows(session, inspection_id))


def _event_json(e: Event) -> dict[str, Any]:
    return {
        "id": e.id,
        "at": _iso(e.at),
        "t_s": e.t_s,
        "kind": e.kind,
        "severity": e.severity,
        "message": e.message,
        "cause": e.cause,
        "state": e.state,
    }


def canonical_record(
    session: Session, inspection_id: int, seal_hash: str | None = None, seq: int | None = None
) -> dict[str, Any]:
    """The canonical record of one inspection (``seal_hash``/``seq``: its seal, to normalise the tickets' text)."""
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
                # sealed when present (groups logged before revision 0004 have none: their seals stay valid)
                **({"tilt_attempts": g.tilt_attempts} if g.tilt_attempts else {}),
            }
            for g in groups
        ],
        "samples": samples_digest(session, inspection_id),
        "events": [_event_json(e) for e in events],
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
        "tickets": [{"id": t.id, "text": ticket_text_for_seal(t.text, seal_hash, seq)} for t in tickets],
    }


def record_parts(record: dict[str, Any]) -> dict[str, Any]:
    """The part digests of an inspection's canonical record."""
    return _parts(record)


def _parts(record: dict[str, Any]) -> dict[str, Any]:
    parts: dict[str, Any] = {k: _sha(canonical_json(record[k])) for k in PARTS if k != "samples"}
    parts["samples"] = record["samples"]  # per group: count + digest, to name the group
    return parts


def seal_hash(prev_hash: str, record: dict[str, Any]) -> str:
    """Format 1: the hash over the whole canonical record."""
    return _sha(prev_hash + canonical_json(record))


def link_hash(prev_hash: str, kind: str, subject: str | None, sealed_at: datetime, parts: dict[str, Any]) -> str:
    """Format 2: the hash over the link's kind, subject, time and part digests."""
    return link_hash_iso(prev_hash, kind, subject, _iso(sealed_at), parts)


def link_hash_iso(prev_hash: str, kind: str, subject: str | None, sealed_at: str | None, parts: dict[str, Any]) -> str:
    """``link_hash`` with the time as its ISO text (as a record bundle carries it)."""
    body = {"format": FORMAT, "kind": kind, "subject": subject, "sealed_at": sealed_at, "parts": parts}
    return _sha(prev_hash + canonical_json(body))


# --- the content of each kind of link -------------------------------------------------------------
def ticket_json(t: Ticket) -> dict[str, Any]:
    return {"id": t.id, "inspection_id": t.inspection_id, "created_at": _iso(t.created_at), "text": t.text}


def print_json(p: Print) -> dict[str, Any]:
    return {
        "id": p.id,
        "ticket_id": p.ticket_id,
        "inspection_id": p.inspection_id,
        "number": p.number,
        "at": _iso(p.at),
        "who": p.who,
        "backend": p.backend,
        "ok": bool(p.ok),
        "message": p.message,
        "paths": p.paths,
        "mark": p.mark,
    }


def station_json(st: Station) -> dict[str, Any]:
    return {"id": st.id, "name": st.name, "software_version": st.software_version, "created_at": _iso(st.created_at)}


def calibration_json(c: Calibration) -> dict[str, Any]:
    return {
        "id": c.id,
        "station_id": c.station_id,
        "kind": c.kind,
        "channel": c.channel,
        "value": c.value,
        "operator": c.operator,
        "recorded_at": _iso(c.recorded_at),
    }


def subject_of(kind: str, key: int | str) -> str:
    return f"{kind}:{key}"


def _split(subject: str | None) -> tuple[str, str]:
    kind, _, key = (subject or "").partition(":")
    return kind, key


def link_content(session: Session, kind: str, key: str, seal: Seal | None = None) -> dict[str, Any] | None:
    """What a link seals, as the row is now (None when the row is gone): an inspection's canonical record, a
    ticket's JSON with its PDF bytes (``{"ticket", "pdf"}``), or the row's JSON for the other kinds."""
    if kind == "inspection":
        iid = int(key)
        if session.get(Inspection, iid) is None:
            return None
        return canonical_record(session, iid, seal.hash if seal else None, seal.id if seal else None)
    if kind == "ticket":
        t = session.get(Ticket, int(key))
        return None if t is None else {"ticket": ticket_json(t), "pdf": t.pdf}
    if kind == "print":
        p = session.get(Print, int(key))
        return None if p is None else print_json(p)
    if kind == "event":
        e = session.get(Event, int(key))
        return None if e is None else {**_event_json(e), "inspection_id": e.inspection_id, "station_id": e.station_id}
    if kind == "calibration":
        c = session.get(Calibration, int(key))
        return None if c is None else calibration_json(c)
    if kind == "station":
        st = session.get(Station, key)
        return None if st is None else station_json(st)
    raise LogError(f"unknown seal kind {kind!r}")


def content_parts(kind: str, content: dict[str, Any]) -> dict[str, Any]:
    """The part digests of a link's content (``link_content``): pure, so the office can recompute them."""
    if kind == "inspection":
        return _parts(content)
    if kind == "ticket":
        pdf = content["pdf"]
        return {
            "ticket": _sha(canonical_json(content["ticket"])),
            "pdf": None if pdf is None else hashlib.sha256(pdf).hexdigest(),
        }
    if kind in ("print", "event", "calibration", "station"):
        return {kind: _sha(canonical_json(content))}
    raise LogError(f"unknown seal kind {kind!r}")


def link_parts(session: Session, kind: str, key: str, seal: Seal | None = None) -> dict[str, Any] | None:
    """The part digests of the row a link seals, as the row is now; None when the row is gone."""
    content = link_content(session, kind, key, seal)
    return None if content is None else content_parts(kind, content)


def last_seal(session: Session) -> Seal | None:
    return session.scalars(select(Seal).order_by(Seal.id.desc()).limit(1)).first()


def append_link(
    session: Session,
    kind: str,
    key: int | str,
    *,
    signer: signing.SealSigner | None = None,
    extra: dict[str, Any] | None = None,
) -> Seal:
    """Seal one row onto the end of the chain (in the caller's transaction); ``extra``: more parts (e.g. late)."""
    subject = subject_of(kind, key)
    prev = last_seal(session)
    seq = 1 if prev is None else prev.id + 1
    prev_hash = GENESIS_HASH if prev is None else prev.hash
    if kind == "inspection":
        # the tickets' text is normalised with the seal it will get: placeholders in, placeholders out
        parts = _parts(canonical_record(session, int(key)))
    else:
        got = link_parts(session, kind, str(key))
        if got is None:
            raise LogError(f"cannot seal {subject}: no such row")
        parts = got
    if extra:
        parts = {**parts, **extra}
    at = utcnow()
    h = link_hash(prev_hash, kind, subject, at, parts)
    seal = Seal(
        id=seq,
        inspection_id=int(key) if kind == "inspection" else None,
        prev_hash=prev_hash,
        hash=h,
        parts=parts,
        sealed_at=at,
        kind=kind,
        subject=subject,
        format=FORMAT,
        signature=None if signer is None else signer.sign(signing.seal_message(seq, h)).hex(),
    )
    session.add(seal)
    session.flush()
    log.debug("sealed %s as #%d: %s", subject, seq, h)
    return seal


def seal_inspection(session: Session, inspection_id: int, *, signer: signing.SealSigner | None = None) -> Seal:
    """Seal a closed inspection onto the end of the chain (in the caller's transaction)."""
    insp = session.get(Inspection, inspection_id)
    if insp is None:
        raise UnknownInspectionError(f"no inspection {inspection_id} in the log")
    if insp.closed_at is None or insp.outcome is None:
        raise LogError(f"inspection {inspection_id} is not closed; close it with its outcome before sealing")
    existing = session.scalars(select(Seal).where(Seal.inspection_id == inspection_id)).first()
    if existing is not None:
        raise LogError(f"inspection {inspection_id} is already sealed ({existing.hash[:SEAL_PREFIX_LEN]})")
    seal = append_link(session, "inspection", inspection_id, signer=signer)
    log.info("inspection %d sealed: #%d %s", inspection_id, seal.id, seal.hash)
    return seal


def ticket_print_state(prints: Sequence[Print]) -> dict[str, Any]:
    """The ticket row's summary of its prints: backend, print_error, printed_at, pdf_path (of the latest)."""
    if not prints:
        return {"backend": None, "print_error": None, "printed_at": None, "pdf_path": None}
    last = prints[-1]
    ok = [p for p in prints if p.ok]
    pdf = next((x for p in reversed(ok) for x in p.paths if str(x).endswith(".pdf")), None)
    return {
        "backend": last.backend,
        "print_error": None if last.ok else last.message,
        "printed_at": ok[-1].at if ok else None,
        "pdf_path": pdf,
    }


# --- verification ---------------------------------------------------------------------------------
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
    notes: tuple[str, ...] = ()
    outcomes: dict[str, int] = field(default_factory=dict)  # sealed inspections by outcome
    inspections_sealed: int = 0
    anchored: int = 0  # seals found in the anchor file
    signatures_checked: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "seals_checked": self.seals_checked,
            "inspections_sealed": self.inspections_sealed,
            "outcomes": self.outcomes,
            "anchored": self.anchored,
            "signatures_checked": self.signatures_checked,
            "problems": [
                {"inspection_id": p.inspection_id, "seal_id": p.seal_id, "what": p.what} for p in self.problems
            ],
            "notes": list(self.notes),
        }


_PART_NAMES = {
    "inspection": "the inspection row (times, operator, vehicle, outcome ...)",
    "entries": "the operator entries",
    "groups": "the axle groups (geometry, zero loads)",
    "events": "the events",
    "results": "the results (analysis)",
    "tickets": "the ticket text",
    "ticket": "the ticket text (as printed, with its seal)",
    "pdf": "the ticket PDF",
    "print": "the print record (time, who, backend, files, mark)",
    "event": "the station-level event",
    "calibration": "the calibration record",
    "station": "the station row (name, software version)",
}
_META_PARTS = ("late",)


def diff_parts(sealed: dict[str, Any], now: dict[str, Any], group_names: dict[str, str]) -> list[str]:
    """What differs between sealed and recomputed part digests, naming the part (and the group of samples)."""
    return _diff_parts(sealed, now, group_names)


def _diff_parts(sealed: dict[str, Any], now: dict[str, Any], group_names: dict[str, str]) -> list[str]:
    out: list[str] = []
    for k in now:
        if k == "samples":
            continue
        if sealed.get(k) != now[k]:
            out.append(f"{_PART_NAMES.get(k, k)} differ from the sealed record")
    if "samples" not in now:
        return out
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


def _ranges(nums: Iterable[int]) -> str:
    s = sorted(nums)
    out: list[str] = []
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[j] + 1:
            j += 1
        out.append(f"#{s[i]}" if i == j else f"#{s[i]}-#{s[j]}")
        i = j + 1
    return ", ".join(out)


def _inspection_of(session: Session, s: Seal) -> int | None:
    kind, key = _split(s.subject)
    if s.kind == "inspection" or s.format == 1:
        return s.inspection_id
    try:
        if kind == "ticket":
            t = session.get(Ticket, int(key))
            return None if t is None else t.inspection_id
        if kind == "print":
            p = session.get(Print, int(key))
            return None if p is None else p.inspection_id
    except ValueError:
        return None
    return None


def verify(
    session: Session,
    *,
    anchor: AnchorContents | None = None,
    public_key: str | None = None,
    require_signatures: bool = False,
) -> VerifyReport:
    """Recompute the whole chain; every problem names the record and what differs.

    ``anchor``: the anchor file's contents to compare with (None: not checked). ``public_key``: the station's
    Ed25519 public key (hex) to check the signatures with; ``require_signatures``: a format-2 seal without a
    signature is a problem (the key was given by the office, so every seal must carry one).
    """
    problems: list[Problem] = []
    notes: list[str] = []
    expected_prev = GENESIS_HASH
    prev_label: str | None = None
    seals = list(session.scalars(select(Seal).order_by(Seal.id)).all())
    newest_station_link: dict[str, int] = {}
    for s in seals:
        if s.kind == "station":
            newest_station_link[_split(s.subject)[1]] = s.id
    outcomes: dict[str, int] = {}
    sealed_rows: dict[str, set[str]] = {k: set() for k in KINDS}
    late: list[int] = []
    sig_checked = 0
    unsigned = 0
    seen_signed = False
    for s in seals:
        iid = _inspection_of(session, s)
        label = f"inspection {s.inspection_id}" if s.kind == "inspection" else (s.subject or f"seal #{s.id}")
        if s.prev_hash != expected_prev:
            after = prev_label if prev_label is not None else "the start of the chain"
            problems.append(
                Problem(
                    iid,
                    s.id,
                    f"chain broken before seal #{s.id}: it does not follow {after} "
                    "(a sealed record was deleted, or seals were reordered or altered)",
                )
            )
        expected_prev, prev_label = s.hash, label
        if public_key is not None and s.format >= 2:
            if s.signature is None:
                unsigned += 1
                if require_signatures or seen_signed:
                    problems.append(Problem(iid, s.id, f"seal #{s.id} carries no signature of the station key"))
            else:
                seen_signed = True
                sig_checked += 1
                if not signing.verify_signature(public_key, signing.seal_message(s.id, s.hash), s.signature):
                    problems.append(
                        Problem(
                            iid,
                            s.id,
                            f"seal #{s.id} ({label}): its signature is not the station key's "
                            "(re-sealed without the key, or the seal was altered)",
                        )
                    )
        if s.format == 1:
            _verify_format1(session, s, problems, outcomes, sealed_rows)
            continue
        kind, key = _split(s.subject)
        if kind != s.kind or kind not in KINDS:
            problems.append(Problem(iid, s.id, f"seal #{s.id} altered: kind {s.kind!r}, subject {s.subject!r}"))
            continue
        sealed_rows[kind].add(key)
        if (s.parts or {}).get("late"):
            late.append(s.id)
        stored = {k: v for k, v in (s.parts or {}).items() if k not in _META_PARTS}
        if link_hash(s.prev_hash, s.kind, s.subject, s.sealed_at, s.parts or {}) != s.hash:
            problems.append(Problem(iid, s.id, f"seal #{s.id} altered: its hash does not match its record"))
        if kind == "station" and newest_station_link.get(key) != s.id:
            continue  # an older state of the station row: kept in the chain, not in the table
        try:
            now = link_parts(session, kind, key, s)
        except (ValueError, LogError):
            now = None
        if now is None:
            what = f"sealed (seal #{s.id}) but missing from the log: deleted"
            problems.append(Problem(iid, s.id, what if kind == "inspection" else f"{s.subject} {what}"))
            continue
        names: dict[str, str] = {}
        if kind == "inspection":
            insp = session.get(Inspection, int(key))
            assert insp is not None
            outcomes[str(insp.outcome)] = outcomes.get(str(insp.outcome), 0) + 1
            names = {str(g.id): g.name for g in insp.groups}
        for d in _diff_parts(stored, now, names):
            where = "" if kind == "inspection" else f"{s.subject}: "
            problems.append(Problem(iid, s.id, f"altered: {where}{d}"))
    _verify_coverage(session, sealed_rows, seals, problems, notes)
    anchored = 0
    if anchor is not None:
        anchored = _verify_anchor(anchor, seals, public_key, problems, notes)
    if late:
        notes.append(
            f"sealed late, at a station start (closed or written while the station was not running, or before "
            f"revision 0003 sealed them): seals {_ranges(late)}; review them"
        )
    if public_key is None and any(s.signature for s in seals):
        notes.append(
            "signatures not checked: no public key (give --public-key, or keep the station key beside the log)"
        )
    elif unsigned and not require_signatures:
        notes.append(f"{unsigned} seal(s) carry no signature (cryptography was not installed when they were made)")
    return VerifyReport(
        len(seals),
        tuple(problems),
        tuple(notes),
        outcomes,
        sum(outcomes.values()),
        anchored,
        sig_checked,
    )


def _verify_format1(
    session: Session, s: Seal, problems: list[Problem], outcomes: dict[str, int], sealed_rows: dict[str, set[str]]
) -> None:
    if s.inspection_id is None:
        problems.append(Problem(None, s.id, f"seal #{s.id} altered: a format-1 seal names no inspection"))
        return
    sealed_rows["inspection"].add(str(s.inspection_id))
    insp = session.get(Inspection, s.inspection_id)
    if insp is None:
        problems.append(Problem(s.inspection_id, s.id, f"sealed (seal #{s.id}) but missing from the log: deleted"))
        return
    outcomes[str(insp.outcome)] = outcomes.get(str(insp.outcome), 0) + 1
    record = canonical_record(session, s.inspection_id, s.hash)
    names = {str(g["id"]): g["name"] for g in record["groups"]}
    diffs = _diff_parts(s.parts or {}, _parts(record), names)
    for d in diffs:
        problems.append(Problem(s.inspection_id, s.id, f"altered: {d}"))
    if seal_hash(s.prev_hash, record) != s.hash and not diffs:
        problems.append(Problem(s.inspection_id, s.id, f"seal #{s.id} altered: its hash does not match the record"))
    for t in insp.tickets:
        sealed_rows["ticket"].add(str(t.id))  # a format-1 inspection seal covers its ticket text (not the PDF)


def _verify_coverage(
    session: Session, sealed_rows: dict[str, set[str]], seals: list[Seal], problems: list[Problem], notes: list[str]
) -> None:
    """Rows the log shows that no seal covers."""
    sealed_insp = {int(k) for k in sealed_rows["inspection"]}
    for iid, outcome in session.execute(
        select(Inspection.id, Inspection.outcome).where(Inspection.closed_at.is_not(None)).order_by(Inspection.id)
    ):
        if iid not in sealed_insp:
            problems.append(
                Problem(
                    iid,
                    None,
                    f"closed ({outcome}) but not sealed (its seal was deleted, or sealing failed; software before "
                    "revision 0003 did not seal aborted records: a station start seals them late)",
                )
            )
    open_ids = list(session.scalars(select(Inspection.id).where(Inspection.closed_at.is_(None))))
    if open_ids:
        notes.append(
            f"open, not sealed yet: inspection(s) {', '.join(map(str, open_ids))} (in progress, or the station "
            "stopped: the next start closes them as ABORTED and seals them)"
        )
    for t in session.scalars(select(Ticket).order_by(Ticket.id)):
        if str(t.id) in sealed_rows["ticket"]:
            if _has_link(seals, "ticket", t.id):
                _check_ticket_prints(session, t, problems)
            continue
        if t.pdf is not None or t.printed_at is not None:
            problems.append(
                Problem(t.inspection_id, None, f"ticket #{t.id} is not sealed (its seal was deleted, or it was added)")
            )
        else:
            notes.append(f"ticket #{t.id} (inspection {t.inspection_id}) was never completed with its seal")
    for p in session.scalars(select(Print).order_by(Print.id)):
        if str(p.id) not in sealed_rows["print"]:
            problems.append(Problem(p.inspection_id, None, f"print #{p.id} of ticket #{p.ticket_id} is not sealed"))
    for kind, model, cond in (
        ("event", Event, Event.inspection_id.is_(None)),
        ("calibration", Calibration, None),
    ):
        stmt = select(model.id) if cond is None else select(model.id).where(cond)
        missing = [i for i in session.scalars(stmt) if str(i) not in sealed_rows[kind]]
        if missing:
            problems.append(
                Problem(
                    None,
                    None,
                    f"{len(missing)} station-level {kind}(s) not sealed ({kind} id {_ranges(missing)}): added behind "
                    "the station's back, or written by older software (a station start seals them late)",
                )
            )
    for sid in session.scalars(select(Station.id)):
        if sid not in sealed_rows["station"]:
            problems.append(Problem(None, None, f"station {sid!r}: its row is not sealed"))
    orphans = session.scalar(
        select(func.count()).select_from(RawSample).where(RawSample.inspection_id.not_in(select(Inspection.id)))
    )
    if orphans:
        problems.append(Problem(None, None, f"{orphans} raw samples belong to no inspection (one was deleted)"))


def _has_link(seals: list[Seal], kind: str, key: int | str) -> bool:
    subject = subject_of(kind, key)
    return any(s.subject == subject for s in seals)


def _check_ticket_prints(session: Session, t: Ticket, problems: list[Problem]) -> None:
    prints = list(session.scalars(select(Print).where(Print.ticket_id == t.id).order_by(Print.id)))
    want = ticket_print_state(prints)
    have = {"backend": t.backend, "print_error": t.print_error, "printed_at": t.printed_at, "pdf_path": t.pdf_path}
    if want != have:
        bad = ", ".join(k for k in want if want[k] != have[k])
        problems.append(
            Problem(
                t.inspection_id, None, f"altered: ticket #{t.id}'s print details ({bad}) differ from its sealed prints"
            )
        )


def _verify_anchor(
    anchor: AnchorContents, seals: list[Seal], public_key: str | None, problems: list[Problem], notes: list[str]
) -> int:
    by_id = {s.id: s for s in seals}
    if anchor.header is None:
        problems.append(Problem(None, None, "the anchor file has no header line: it was replaced or truncated"))
    elif public_key and anchor.header.get("public_key") not in (None, public_key):
        notes.append("the anchor file was started with another station key than the one checked against")
    for n in anchor.bad_lines:
        problems.append(Problem(None, None, f"anchor file line {n} is not an anchor entry (the file was edited)"))
    missing: list[int] = []
    anchored = 0
    for seq, entries in sorted(anchor.by_seq.items()):
        hashes = {e["hash"] for e in entries}
        if len(hashes) > 1:
            problems.append(Problem(None, seq, f"the anchor file holds {len(hashes)} different hashes for seal #{seq}"))
        s = by_id.get(seq)
        if s is None:
            missing.append(seq)
            continue
        anchored += 1
        if s.hash not in hashes:
            problems.append(
                Problem(
                    _insp_from_subject(s),
                    seq,
                    f"seal #{seq} ({s.subject or 'inspection ' + str(s.inspection_id)}) differs from the anchor file: "
                    "the log was re-sealed from here on (records changed, removed or inserted after it was anchored)",
                )
            )
        if public_key:
            for e in entries:
                sig = e.get("sig")
                if sig and not signing.verify_signature(public_key, signing.seal_message(seq, e["hash"]), sig):
                    problems.append(
                        Problem(None, seq, f"anchor entry of seal #{seq}: signature is not the station key's")
                    )
    if missing:
        problems.append(
            Problem(
                None,
                None,
                f"seal(s) {_ranges(missing)} are in the anchor file but not in the log: the log was truncated or "
                "records were deleted with their seals",
            )
        )
    top = max(anchor.by_seq, default=0)
    unanchored = [s.id for s in seals if s.id not in anchor.by_seq]
    if unanchored:
        after = [i for i in unanchored if i > top]
        inside = [i for i in unanchored if i <= top]
        if inside:
            problems.append(Problem(None, None, f"seal(s) {_ranges(inside)} are missing from the anchor file"))
        if after:
            problems.append(
                Problem(
                    None,
                    None,
                    f"seal(s) {_ranges(after)} are not in the anchor file: appended behind the station's back, or the "
                    "station stopped between sealing and anchoring (its next start anchors them, marked late)",
                )
            )
    return anchored


def _insp_from_subject(s: Seal) -> int | None:
    return s.inspection_id


def outcome_counts_text(outcomes: dict[str, int]) -> str:
    order = [o.value for o in Outcome]
    items = sorted(outcomes.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order))
    return ", ".join(f"{k} {v}" for k, v in items)
