"""Record bundles: self-contained, byte-stable, verifiable without the station's database; tampering caught."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from sqlalchemy import select

from station.fleet.bundle import build_bundle, canonical_bytes, verify_bundle
from station.log import signing
from station.log.db import make_engine, session_factory
from station.log.models import Seal
from station.log.seal import GENESIS_HASH
from tests.fleet_util import make_station_log
from tests.test_log_tamper import reseal_from


def bundles(db: Path, station_id: str = "ST-01") -> list:
    engine = make_engine(db)
    try:
        with session_factory(engine)() as s:
            return [build_bundle(s, x, station_id) for x in s.scalars(select(Seal).order_by(Seal.id))]
    finally:
        engine.dispose()


@pytest.fixture(scope="module")
def log_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_station_log(tmp_path_factory.mktemp("bundle") / "log.db")


def _key(db: Path) -> str:
    return signing.read_public(db.parent / signing.PUBLIC_FILE)


def test_every_link_verifies_alone_and_chains(log_db: Path) -> None:
    bs = bundles(log_db)
    kinds = {b.kind for b in bs}
    assert {"inspection", "ticket", "calibration", "event", "station"} <= kinds
    prev = GENESIS_HASH
    for b in bs:
        assert verify_bundle(b.payload, prev_hash=prev, public_hex=_key(log_db)) == []
        prev = b.hash
    insp = json.loads(next(b for b in bs if b.kind == "inspection").payload)
    rows = insp["content"]["sample_rows"]
    assert sum(len(r) for r in rows.values()) == 31  # 30 tilt samples + 1 static, raw values carried
    assert len(rows[next(iter(rows))][0]) == 10
    ticket = json.loads(next(b for b in bs if b.kind == "ticket").payload)
    assert ticket["content"]["pdf"]  # the PDF travels (base64)


def test_bundles_are_byte_stable_and_canonical(log_db: Path) -> None:
    a, b = bundles(log_db), bundles(log_db)
    assert [x.payload for x in a] == [x.payload for x in b]
    for x in a:
        assert canonical_bytes(json.loads(x.payload)) == x.payload


def test_a_changed_sample_in_the_payload_is_named(log_db: Path) -> None:
    b = next(x for x in bundles(log_db) if x.kind == "inspection")
    body = json.loads(b.payload)
    rows = body["content"]["sample_rows"]
    gid = max(rows, key=lambda g: len(rows[g]))
    rows[gid][5][4] += 0.5  # theta_deg of one sample
    problems = verify_bundle(canonical_bytes(body), prev_hash=b.prev_hash, public_hex=_key(log_db))
    assert any("raw sample rows do not match" in p for p in problems)


def test_wrong_chain_and_wrong_key_are_reported(log_db: Path, tmp_path: Path) -> None:
    bs = bundles(log_db)
    other = signing.load_or_create(tmp_path)
    assert other is not None
    problems = verify_bundle(bs[2].payload, prev_hash=bs[0].hash, public_hex=other.public_hex)
    assert any("chain broken" in p for p in problems)
    assert any("not the station key's" in p for p in problems)
    assert verify_bundle(b"{not json", prev_hash=None, public_hex=None)[0].startswith("not a record bundle")
    assert (
        "not in canonical form"
        in verify_bundle(json.dumps(json.loads(bs[0].payload), indent=1).encode(), prev_hash=None, public_hex=None)[0]
    )


def test_a_record_edited_at_the_station_and_resealed_is_caught_by_its_signature(tmp_path: Path) -> None:
    db = make_station_log(tmp_path / "log.db", plates=("A1", "B2"))
    key = _key(db)
    con = sqlite3.connect(db)
    first = con.execute("SELECT MIN(id) FROM seals WHERE kind = 'inspection'").fetchone()[0]
    con.execute("UPDATE raw_samples SET theta_deg = theta_deg * 0.9")
    con.commit()
    con.close()
    reseal_from(db, first)  # the project's own functions, without the station key
    forged = [b for b in bundles(db) if b.seq >= first]
    prev = None
    for b in forged:
        problems = verify_bundle(b.payload, prev_hash=prev, public_hex=key)
        assert problems and all("signature" in p for p in problems), problems  # sound chain, no valid signature
        prev = b.hash
    thief = signing.load_or_create(_fresh_dir(tmp_path / "elsewhere"))
    reseal_from(db, first, signer=thief)  # signed, but with a key that is not the station's
    b = next(x for x in bundles(db) if x.seq == first)
    assert any("not the station key's" in p for p in verify_bundle(b.payload, prev_hash=None, public_hex=key))


def _fresh_dir(path: Path) -> Path:
    path.mkdir()
    return path


def test_a_format_1_seal_from_older_software_travels_and_verifies(tmp_path: Path) -> None:
    from station.log.models import utcnow
    from station.log.seal import canonical_record, record_parts, seal_hash

    db = make_station_log(tmp_path / "log.db", "ST-01", plates=("A1",))
    engine = make_engine(db)
    try:
        with session_factory(engine).begin() as s:
            iid = s.scalars(select(Seal.inspection_id).where(Seal.kind == "inspection")).one()
            for x in s.scalars(select(Seal)).all():
                s.delete(x)
            s.flush()
            record = canonical_record(s, iid)
            h = seal_hash(GENESIS_HASH, record)
            s.add(
                Seal(
                    id=1,
                    inspection_id=iid,
                    prev_hash=GENESIS_HASH,
                    hash=h,
                    parts=record_parts(record),
                    sealed_at=utcnow(),
                    kind="inspection",
                    subject=None,
                    format=1,
                    signature=None,
                )
            )
        with session_factory(engine)() as s:
            b = build_bundle(s, s.get(Seal, 1), "ST-01")  # type: ignore[arg-type]
    finally:
        engine.dispose()
    assert verify_bundle(b.payload, prev_hash=GENESIS_HASH, public_hex=None) == []
    body = json.loads(b.payload)
    body["content"]["inspection"]["outcome"] = "FAIL"
    assert any(
        "hash does not match" in p for p in verify_bundle(canonical_bytes(body), prev_hash=None, public_hex=None)
    )
