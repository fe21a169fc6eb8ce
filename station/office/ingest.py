"""Ingest: one batch of a station's record bundles into the office, in one transaction (docs/fleet.md).

Per bundle, in seq order: held already with the same bytes -> ``already_held`` (a retry after a lost answer);
held under the same (station, seq) or (station, hash) with other bytes -> ``refused`` (reported, never
overwritten); from an unregistered station, naming another station, or failing verification (parts, link hash,
chain against the records held before and after it, the registered key's signature) -> ``quarantined`` (kept
in office_quarantine, not merged); otherwise ``stored``. The batch commits as a whole: a station marks a
record sent only once it has an answer stored / already_held from a committed batch.

Concurrent uploads of one station serialise on its registry row (``SELECT ... FOR UPDATE``); different
stations do not wait for each other.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import Engine, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session

from station.fleet.bundle import BundleError, parse_payload, verify_bundle
from station.log.seal import GENESIS_HASH

from .db import OfficeError, unreachable
from .models import OfficeInspection, OfficeQuarantine, OfficeRecord, OfficeStation, utcnow

log = logging.getLogger(__name__)

STORED = "stored"
ALREADY_HELD = "already_held"
REFUSED = "refused"
QUARANTINED = "quarantined"


@dataclass(frozen=True)
class Upload:
    """One bundle as sent: the station's id, the link's seq and the canonical payload bytes."""

    station_id: str
    seq: int
    payload: bytes

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.payload).hexdigest()


@dataclass(frozen=True)
class Outcome:
    seq: int
    status: str  # STORED | ALREADY_HELD | REFUSED | QUARANTINED
    reason: str = ""
    received_at: datetime | None = None  # when the office first committed it (stored / already held)

    @property
    def held(self) -> bool:
        """The office holds this very record (the station may mark it sent once the batch committed)."""
        return self.status in (STORED, ALREADY_HELD)


def _quarantine(s: Session, up: Upload, seq: int | None, seal_hash: str | None, reason: str) -> None:
    stmt = (
        pg_insert(OfficeQuarantine)
        .values(
            station_id=up.station_id[:64],
            seq=seq if seq is not None and 0 < seq < 2**31 else None,
            hash=None if seal_hash is None else str(seal_hash)[:64],
            payload=up.payload,
            payload_sha256=up.sha256,
            reason=reason,
            received_at=utcnow(),
        )
        .on_conflict_do_nothing(constraint="uq_office_quarantine_payload")
    )
    s.execute(stmt)


def inspection_summary(body: dict[str, Any]) -> dict[str, Any]:
    """The headline of an inspection payload: per group the zero-tilt loads (N), the CG heights (m), threshold."""
    content = body.get("content") or {}
    insp = content.get("inspection") or {}
    results = content.get("results") or []
    analysis = (results[-1].get("analysis") if results else None) or {}
    groups = [
        {
            "id": g.get("id"),
            "name": g.get("name"),
            "zero_high_n": g.get("zero_high_n"),
            "zero_low_n": g.get("zero_low_n"),
            "load_n": None
            if g.get("zero_high_n") is None or g.get("zero_low_n") is None
            else float(g["zero_high_n"]) + float(g["zero_low_n"]),
            "skipped_reason": g.get("skipped_reason"),
        }
        for g in content.get("groups") or []
    ]
    cg = [
        {"group": c.get("group"), "apparent_z_m": c.get("apparent_z_m"), "model_z_m": c.get("model_z_m")}
        for c in analysis.get("cg") or []
        if isinstance(c, dict)
    ]
    return {
        "plate": insp.get("plate"),
        "vehicle_id": insp.get("vehicle_id"),
        "vehicle_class": insp.get("vehicle_class"),
        "groups": groups,
        "cg": cg,
        "zs3_model_m": analysis.get("zs3_model_m"),
        "threshold_g": analysis.get("threshold_g"),
        "verdict": analysis.get("verdict"),
    }


def _add_inspection(s: Session, station_id: str, seq: int, body: dict[str, Any]) -> None:
    insp = (body.get("content") or {}).get("inspection") or {}
    summary = inspection_summary(body)
    closed = insp.get("closed_at")
    threshold = summary.get("threshold_g")
    s.add(
        OfficeInspection(
            station_id=station_id,
            inspection_id=int(insp["id"]),
            seq=seq,
            plate=insp.get("plate"),
            closed_at=None if closed is None else datetime.fromisoformat(closed),
            outcome=insp.get("outcome"),
            threshold_g=None if not isinstance(threshold, int | float) else float(threshold),
            summary=summary,
        )
    )


def _one(s: Session, station: OfficeStation | None, station_id: str, up: Upload) -> Outcome:
    try:
        body = parse_payload(up.payload)
    except BundleError as exc:
        _quarantine(s, up, up.seq, None, exc.user_message)
        return Outcome(up.seq, QUARANTINED, exc.user_message)
    seq: int = body["seq"]
    seal = body["seal"]
    if not 0 < seq < 2**31 or not 0 < up.seq < 2**31:
        reason = f"seq {seq} is out of range"
        _quarantine(s, up, None, None, reason)
        return Outcome(up.seq, QUARANTINED, reason)
    if seq != up.seq or body["station_id"] != station_id:
        reason = (
            f"the record names station {body['station_id']!r} seq {seq}, but was sent as station {station_id!r} "
            f"seq {up.seq}"
        )
        _quarantine(s, up, seq, seal["hash"], reason)
        return Outcome(up.seq, QUARANTINED, reason)
    held = s.get(OfficeRecord, (station_id, seq))
    if held is not None:
        if held.payload_sha256 == up.sha256 and held.payload == up.payload:
            return Outcome(seq, ALREADY_HELD, received_at=held.received_at)
        reason = (
            f"refused: the office already holds a different record as {station_id} seal #{seq} "
            f"(held {held.hash[:16]}, sent {seal['hash'][:16]}); the held record is kept"
        )
        _quarantine(s, up, seq, seal["hash"], reason)
        return Outcome(seq, REFUSED, reason)
    same_hash = s.scalar(
        select(OfficeRecord.seq).where(OfficeRecord.station_id == station_id, OfficeRecord.hash == seal["hash"])
    )
    if same_hash is not None:
        reason = f"refused: the office holds this seal's hash as {station_id} seal #{same_hash}, not #{seq}"
        _quarantine(s, up, seq, seal["hash"], reason)
        return Outcome(seq, REFUSED, reason)
    if station is None:
        reason = f"station {station_id!r} is not registered at the office (register its public key first)"
        _quarantine(s, up, seq, seal["hash"], reason)
        return Outcome(seq, QUARANTINED, reason)
    if seq == 1:
        prev: str | None = GENESIS_HASH
    else:
        prev = s.scalar(
            select(OfficeRecord.hash).where(OfficeRecord.station_id == station_id, OfficeRecord.seq == seq - 1)
        )
    problems = verify_bundle(up.payload, prev_hash=prev, public_hex=station.public_key)
    after = s.scalar(
        select(OfficeRecord.prev_hash).where(OfficeRecord.station_id == station_id, OfficeRecord.seq == seq + 1)
    )
    if after is not None and after != seal["hash"]:
        problems.append(f"seal #{seq}: chain broken: the held seal #{seq + 1} does not follow it")
    for k, n in (("hash", 64), ("prev_hash", 64), ("kind", 16), ("subject", 64), ("signature", 160)):
        if len(str(seal.get(k) or "")) > n:
            problems.append(f"seal #{seq}: {k} is longer than {n} characters")
    try:
        sealed_at = datetime.fromisoformat(seal["sealed_at"])
    except ValueError:
        problems.append(f"seal #{seq}: sealed_at {seal['sealed_at'][:40]!r} is not an ISO 8601 time")
    if problems:
        reason = "; ".join(problems)
        _quarantine(s, up, seq, seal["hash"], reason)
        return Outcome(seq, QUARANTINED, reason)
    now = utcnow()
    s.add(
        OfficeRecord(
            station_id=station_id,
            seq=seq,
            hash=seal["hash"],
            prev_hash=seal["prev_hash"],
            kind=seal["kind"],
            subject=seal.get("subject"),
            sealed_at=sealed_at,
            signature=seal.get("signature"),
            payload=up.payload,
            payload_sha256=up.sha256,
            received_at=now,
        )
    )
    s.flush()
    if seal["kind"] == "inspection" and isinstance(body.get("content"), dict):
        try:
            with s.begin_nested():
                _add_inspection(s, station_id, seq, body)
        except (KeyError, TypeError, ValueError, IntegrityError) as exc:  # the record is sound: keep it
            log.warning("%s seal #%d: no inspection headline (%s)", station_id, seq, exc)
    return Outcome(seq, STORED, received_at=now)


def ingest_batch(engine: Engine, station_id: str, uploads: Sequence[Upload]) -> list[Outcome]:
    """Ingest one station's bundles (any order; processed by seq) in one transaction; the outcomes by seq.

    Raises OfficeUnreachable when the link or server fails (nothing of the batch is then committed, or all of it
    if the failure came after the commit: a retry answers already_held)."""
    if any(u.station_id != station_id for u in uploads):
        raise ValueError("ingest_batch: every upload of a batch must come from the one station")
    ordered = sorted(uploads, key=lambda u: u.seq)
    try:
        with Session(engine) as s, s.begin():
            station = s.scalar(select(OfficeStation).where(OfficeStation.station_id == station_id).with_for_update())
            return [_one(s, station, station_id, u) for u in ordered]
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None


def register_station(
    engine: Engine, station_id: str, public_key: str, *, name: str = "", registered_by: str = ""
) -> bool:
    """Register a station's public key (hex); True if new. Re-registering with another key is refused."""
    key = public_key.strip().lower()
    if len(key) != 64 or any(c not in "0123456789abcdef" for c in key):
        raise OfficeError(f"{public_key[:80]!r} is not a station public key", "give station-seal.pub (64 hex digits)")
    if not station_id or len(station_id) > 64:
        raise OfficeError(f"station id {station_id!r} must be 1 to 64 characters")
    try:
        with Session(engine) as s, s.begin():
            # a seal's signature does not name its station: one key under two ids would let a record of one
            # pass as the other's (a cloned station image); each station needs its own key
            other = s.scalar(
                select(OfficeStation.station_id).where(
                    OfficeStation.public_key == key, OfficeStation.station_id != station_id
                )
            )
            if other is not None:
                raise OfficeError(
                    f"key id {_kid(key)} is already registered to station {other!r}",
                    "each station needs its own key: make one on that station (station supervisor key) and "
                    "register its station-seal.pub",
                )
            st = s.get(OfficeStation, station_id, with_for_update=True)
            if st is not None:
                if st.public_key != key:
                    raise OfficeError(
                        f"station {station_id!r} is registered with another key (key id {_kid(st.public_key)}, "
                        f"given {_kid(key)})",
                        "a station's key is not replaced silently: check the key file, or register the station "
                        "under a new id",
                    )
                if name and st.name != name:
                    st.name = name
                return False
            s.add(
                OfficeStation(
                    station_id=station_id,
                    name=name,
                    public_key=key,
                    registered_at=utcnow(),
                    registered_by=registered_by,
                )
            )
            return True
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None


def _kid(key: str) -> str:
    from station.log.signing import key_id

    return key_id(key)
