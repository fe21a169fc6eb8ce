"""The record bundle: one sealed link of a station's chain, self-contained, as canonical bytes (docs/fleet.md).

The payload is canonical JSON (sorted keys, no whitespace, UTF-8)::

    {"format": 1, "station_id", "seq", "seal": {prev_hash, hash, parts, sealed_at, kind, subject, format,
     signature}, "content": ...}

``content`` is what the link seals, complete enough to recompute the link's part digests and hash without the
station's database: an inspection's canonical record plus ``sample_rows`` (per group id, the raw sample rows
[seq, id, t_s, host_time_s, theta_deg, high_front_n, high_rear_n, low_front_n, low_rear_n, direction] in
(seq, id) order); a ticket's JSON with its PDF (base64 or null); the row's JSON for the other kinds. A station
link whose row has changed since (an older state of the station row) carries ``content: null``: its hash and
signature are still checked, its parts cannot be.

The same link always gives the same bytes, so the office can compare uploads by their SHA-256.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from station.errors import UserFacingError
from station.log import seal as sealing
from station.log import signing
from station.log.models import Seal

BUNDLE_FORMAT = 1
_META_PARTS = ("late",)  # parts a link may carry that its content does not produce


@dataclass(frozen=True)
class RecordBundle:
    """One sealed link ready to upload; ``payload`` is the canonical JSON bytes, ``payload_sha256`` their hash."""

    station_id: str
    seq: int
    hash: str
    prev_hash: str
    kind: str
    subject: str | None
    sealed_at: str  # ISO 8601, UTC, as sealed
    signature: str | None
    payload: bytes
    payload_sha256: str


def canonical_bytes(obj: Any) -> bytes:
    """Canonical JSON (sorted keys, no whitespace) as UTF-8."""
    return sealing.canonical_json(obj).encode("utf-8")


def _content(session: Session, s: Seal) -> Any:
    kind, _, key = (s.subject or "").partition(":")
    if s.format == 1:
        # format 1 (before revision 0003): inspections only, tickets normalised without the link number
        assert s.inspection_id is not None
        record = sealing.canonical_record(session, s.inspection_id, s.hash)
        return {**record, "sample_rows": sealing.sample_rows(session, s.inspection_id)}
    content = sealing.link_content(session, kind, key, s)
    if content is None:
        return None
    if kind == "inspection":
        return {**content, "sample_rows": sealing.sample_rows(session, int(key))}
    if kind == "ticket":
        pdf = content["pdf"]
        return {"ticket": content["ticket"], "pdf": None if pdf is None else base64.b64encode(pdf).decode("ascii")}
    if kind == "station":
        now = sealing.content_parts(kind, content)
        stored = {k: v for k, v in (s.parts or {}).items() if k not in _META_PARTS}
        if now != stored:
            return None  # an older state of the station row: its content is gone, the link stays in the chain
    return content


def seal_json(s: Seal) -> dict[str, Any]:
    """The seal row as the bundle carries it."""
    return {
        "prev_hash": s.prev_hash,
        "hash": s.hash,
        "parts": s.parts or {},
        "sealed_at": s.sealed_at.isoformat(),
        "kind": s.kind,
        "subject": s.subject,
        "format": s.format,
        "signature": s.signature,
    }


def build_bundle(session: Session, seal: Seal, station_id: str) -> RecordBundle:
    """The bundle of one sealed link of the station ``station_id`` (reads the rows it seals in ``session``)."""
    body = {
        "format": BUNDLE_FORMAT,
        "station_id": station_id,
        "seq": seal.id,
        "seal": seal_json(seal),
        "content": _content(session, seal),
    }
    payload = canonical_bytes(body)
    return RecordBundle(
        station_id=station_id,
        seq=seal.id,
        hash=seal.hash,
        prev_hash=seal.prev_hash,
        kind=seal.kind,
        subject=seal.subject,
        sealed_at=seal.sealed_at.isoformat(),
        signature=seal.signature,
        payload=payload,
        payload_sha256=hashlib.sha256(payload).hexdigest(),
    )


class BundleError(ValueError, UserFacingError):
    """A payload that is not a record bundle at all (not JSON, wrong shape)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


def parse_payload(payload: bytes) -> dict[str, Any]:
    """The bundle's JSON; BundleError if it is not canonical bundle JSON."""
    try:
        body = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BundleError(f"not a record bundle: not UTF-8 JSON ({exc})") from None
    if not isinstance(body, dict) or body.get("format") != BUNDLE_FORMAT:
        raise BundleError(f"not a record bundle of format {BUNDLE_FORMAT}")
    seal = body.get("seal")
    if (
        not isinstance(seal, dict)
        or not isinstance(body.get("seq"), int)
        or not isinstance(body.get("station_id"), str)
    ):
        raise BundleError("not a record bundle: seq, station_id or seal missing")
    for k, t in (
        ("prev_hash", str),
        ("hash", str),
        ("parts", dict),
        ("sealed_at", str),
        ("kind", str),
        ("format", int),
    ):
        if not isinstance(seal.get(k), t):
            raise BundleError(f"not a record bundle: seal.{k} missing or of the wrong type")
    if canonical_bytes(body) != payload:
        raise BundleError("not a record bundle: the JSON is not in canonical form")
    return body


def _inspection_parts(content: dict[str, Any], problems: list[str]) -> dict[str, Any] | None:
    rows = content.get("sample_rows")
    if not isinstance(rows, dict):
        problems.append("the inspection carries no raw sample rows")
        return None
    record = {k: v for k, v in content.items() if k != "sample_rows"}
    try:
        digest = sealing.samples_digest_of_rows(rows)
    except Exception as exc:  # noqa: BLE001 - a malformed row of an untrusted upload (struct, type errors)
        problems.append(f"the raw sample rows are malformed ({exc.__class__.__name__})")
        return None
    if digest != record.get("samples"):
        problems.append("the raw sample rows do not match the record's sample digest")
    record["samples"] = digest
    try:
        return sealing.record_parts(record)
    except KeyError as exc:
        problems.append(f"the inspection record has no part {exc}")
        return None


def content_parts(kind: str, content: dict[str, Any], problems: list[str]) -> dict[str, Any] | None:
    """The part digests recomputed from a bundle's content (None, with a problem, when it cannot be)."""
    if kind == "inspection":
        return _inspection_parts(content, problems)
    if kind == "ticket":
        pdf = content.get("pdf")
        try:
            raw = None if pdf is None else base64.b64decode(pdf, validate=True)
        except (binascii.Error, TypeError):
            problems.append("the ticket PDF is not base64")
            return None
        return sealing.content_parts("ticket", {"ticket": content.get("ticket"), "pdf": raw})
    if kind in sealing.KINDS:
        return sealing.content_parts(kind, content)
    problems.append(f"unknown link kind {kind!r}")
    return None


def verify_bundle(payload: bytes, *, prev_hash: str | None, public_hex: str | None) -> list[str]:
    """The problems of one bundle (empty: sound): parts recomputed from the content, the link's hash, the chain
    (its prev_hash equals ``prev_hash`` when given) and the signature (when ``public_hex`` is given)."""
    try:
        body = parse_payload(payload)
    except BundleError as exc:
        return [exc.user_message]
    seq: int = body["seq"]
    s: dict[str, Any] = body["seal"]
    kind = s["kind"]
    label = f"seal #{seq} ({s.get('subject') or kind})"
    problems: list[str] = []
    if prev_hash is not None and s["prev_hash"] != prev_hash:
        problems.append(f"{label}: chain broken: it does not follow the record held before it (seal #{seq - 1})")
    stored = {k: v for k, v in s["parts"].items() if k not in _META_PARTS}
    content = body.get("content")
    if s["format"] == 1:
        if kind != "inspection" or not isinstance(content, dict):
            problems.append(f"{label}: a format-1 seal must carry an inspection record")
        else:
            sub: list[str] = []
            parts = _inspection_parts(content, sub)
            problems += [f"{label}: {p}" for p in sub]
            if parts is not None:
                record = {k: v for k, v in content.items() if k != "sample_rows"}
                if sealing.seal_hash(s["prev_hash"], record) != s["hash"]:
                    problems.append(f"{label}: altered: its hash does not match the record")
    else:
        if (s.get("subject") or "").partition(":")[0] != kind:
            problems.append(f"{label}: altered: kind {kind!r} does not match subject {s.get('subject')!r}")
        if sealing.link_hash_iso(s["prev_hash"], kind, s.get("subject"), s["sealed_at"], s["parts"]) != s["hash"]:
            problems.append(f"{label}: altered: its hash does not match its parts")
        if content is None:
            if kind != "station":
                problems.append(f"{label}: carries no content")
        elif not isinstance(content, dict):
            problems.append(f"{label}: its content is not a JSON object")
        else:
            sub = []
            try:
                parts = content_parts(kind, content, sub)
            except (KeyError, TypeError, AttributeError) as exc:
                sub.append(f"the content is malformed ({exc.__class__.__name__}: {exc})")
                parts = None
            problems += [f"{label}: {p}" for p in sub]
            if parts is not None:
                names = {
                    str(g.get("id")): str(g.get("name")) for g in content.get("groups") or [] if isinstance(g, dict)
                }
                problems += [f"{label}: altered: {d}" for d in sealing.diff_parts(stored, parts, names)]
    if public_hex is not None:
        sig = s.get("signature")
        if not sig:
            problems.append(f"{label}: carries no signature of the station key")
        elif not signing.verify_signature(public_hex, signing.seal_message(seq, s["hash"]), sig):
            problems.append(f"{label}: its signature is not the station key's")
    return problems
