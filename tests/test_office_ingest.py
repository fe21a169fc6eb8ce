"""The office against a real PostgreSQL: migrations, ingest (stored / already held / refused / quarantined),
verification of every station's chain and signatures, tamper and replay."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from sqlalchemy import Engine, func, select, text
from sqlalchemy.orm import Session

from station.fleet.bundle import canonical_bytes
from station.log import signing
from station.office.db import OfficeError, check_office, make_office_engine
from station.office.ingest import (
    ALREADY_HELD,
    QUARANTINED,
    REFUSED,
    STORED,
    Upload,
    ingest_batch,
    register_station,
)
from station.office.migrate import current, head
from station.office.models import OfficeInspection, OfficeQuarantine, OfficeRecord
from station.office.verify import verify_office
from tests.fleet_util import make_station_log
from tests.test_fleet_bundle import bundles


@pytest.fixture(scope="module")
def station_a(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_station_log(tmp_path_factory.mktemp("a") / "log.db", "ST-A")


@pytest.fixture(scope="module")
def station_b(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_station_log(tmp_path_factory.mktemp("b") / "log.db", "ST-B", plates=("A1",))


@pytest.fixture
def office(office_url: str):
    engine = make_office_engine(office_url)
    yield engine
    engine.dispose()


def _key(db: Path) -> str:
    return signing.read_public(db.parent / signing.PUBLIC_FILE)


def uploads(db: Path, station_id: str) -> list[Upload]:
    return [Upload(station_id, b.seq, b.payload) for b in bundles(db, station_id)]


def _count(engine: Engine, model: type) -> int:
    with Session(engine) as s:
        return int(s.scalar(select(func.count()).select_from(model)) or 0)


def test_schema_is_at_head_and_checked(office: Engine) -> None:
    assert current(office) == head()
    check_office(office)


def test_ingest_is_idempotent_and_byte_identical(office: Engine, station_a: Path) -> None:
    register_station(office, "ST-A", _key(station_a), name="North")
    ups = uploads(station_a, "ST-A")
    first = ingest_batch(office, "ST-A", ups[:5])
    assert [o.status for o in first] == [STORED] * 5
    again = ingest_batch(office, "ST-A", ups)  # a retry after a lost answer, plus the rest
    assert [o.status for o in again] == [ALREADY_HELD] * 5 + [STORED] * (len(ups) - 5)
    with Session(office) as s:
        held = {r.seq: r.payload for r in s.scalars(select(OfficeRecord))}
        insp = s.scalars(select(OfficeInspection).order_by(OfficeInspection.inspection_id)).all()
    assert held == {u.seq: u.payload for u in ups}
    assert [i.plate for i in insp] == ["A1", "B2", "C3"] and insp[0].threshold_g == pytest.approx(0.37)
    trailer = next(g for g in insp[0].summary["groups"] if g["name"] == "trailer")
    assert trailer["load_n"] == pytest.approx(201e3)
    [check] = verify_office(office)
    assert check.ok and check.records == len(ups) and not check.missing, check.problems


def test_different_content_under_the_same_keys_is_refused_never_overwritten(office: Engine, station_a: Path) -> None:
    register_station(office, "ST-A", _key(station_a))
    ups = uploads(station_a, "ST-A")
    ingest_batch(office, "ST-A", ups)
    body = json.loads(ups[3].payload)
    body["content"]["_note"] = "changed"
    [out] = ingest_batch(office, "ST-A", [Upload("ST-A", ups[3].seq, canonical_bytes(body))])
    assert out.status == REFUSED and "already holds a different record" in out.reason
    with Session(office) as s:
        assert s.get(OfficeRecord, ("ST-A", ups[3].seq)).payload == ups[3].payload  # type: ignore[union-attr]


def test_unregistered_station_is_quarantined_then_accepted_once_registered(office: Engine, station_a: Path) -> None:
    ups = uploads(station_a, "ST-A")
    outs = ingest_batch(office, "ST-A", ups[:2])
    assert {o.status for o in outs} == {QUARANTINED} and "not registered" in outs[0].reason
    assert _count(office, OfficeRecord) == 0 and _count(office, OfficeQuarantine) == 2
    ingest_batch(office, "ST-A", ups[:2])  # retried: the quarantine keeps one copy
    assert _count(office, OfficeQuarantine) == 2
    register_station(office, "ST-A", _key(station_a))
    assert {o.status for o in ingest_batch(office, "ST-A", ups)} == {STORED}


def test_one_key_cannot_be_registered_to_two_stations(office: Engine, station_a: Path) -> None:
    """A signature does not name its station: the same key under a second id (a cloned station image) would let
    one station's records pass as the other's, so the office refuses it."""
    register_station(office, "ST-A", _key(station_a))
    with pytest.raises(OfficeError, match="already registered to station 'ST-A'"):
        register_station(office, "ST-B", _key(station_a))
    assert register_station(office, "ST-A", _key(station_a)) is False  # re-registering the same pair is fine


def test_replay_of_a_record_under_another_station_is_refused(office: Engine, station_a: Path, station_b: Path) -> None:
    register_station(office, "ST-A", _key(station_a))
    register_station(office, "ST-B", _key(station_b))
    a = uploads(station_a, "ST-A")
    b = uploads(station_b, "ST-B")
    assert {o.status for o in ingest_batch(office, "ST-B", b)} == {STORED}
    # replay A's next-seq record as B's: first as it is (names ST-A), then with the station id rewritten
    seq = len(b) + 1
    replay = next(u for u in a if u.seq == seq)
    [o1] = ingest_batch(office, "ST-B", [Upload("ST-B", seq, replay.payload)])
    assert o1.status == QUARANTINED and "names station 'ST-A'" in o1.reason
    body = json.loads(replay.payload)
    body["station_id"] = "ST-B"
    [o2] = ingest_batch(office, "ST-B", [Upload("ST-B", seq, canonical_bytes(body))])
    assert o2.status == QUARANTINED and "signature is not the station key's" in o2.reason
    with Session(office) as s:
        assert s.get(OfficeRecord, ("ST-B", seq)) is None
    assert all(c.ok for c in verify_office(office))


def test_a_record_edited_and_resealed_at_the_station_is_quarantined(office: Engine, tmp_path: Path) -> None:
    import sqlite3

    from tests.test_log_tamper import reseal_from

    db = make_station_log(tmp_path / "log.db", "ST-T", plates=("A1", "B2"))
    register_station(office, "ST-T", _key(db))
    ups = uploads(db, "ST-T")
    con = sqlite3.connect(db)
    first = con.execute("SELECT MAX(id) FROM seals WHERE kind = 'inspection'").fetchone()[0]
    con.execute("UPDATE results SET analysis = json_set(analysis, '$.threshold_g', 0.5)")
    con.commit()
    con.close()
    reseal_from(db, first)
    forged = [u for u in uploads(db, "ST-T") if u.seq >= first]
    outs = ingest_batch(office, "ST-T", [u for u in ups if u.seq < first] + forged)
    by_seq = {o.seq: o for o in outs}
    assert all(by_seq[u.seq].status == STORED for u in ups if u.seq < first)
    assert all(by_seq[u.seq].status == QUARANTINED and "signature" in by_seq[u.seq].reason for u in forged)


def test_a_record_altered_at_the_office_is_found_by_verify(office: Engine, station_a: Path) -> None:
    register_station(office, "ST-A", _key(station_a))
    ingest_batch(office, "ST-A", uploads(station_a, "ST-A"))
    with office.begin() as c:
        c.execute(
            text(
                "UPDATE office_records SET payload = convert_to(replace(convert_from(payload, 'UTF8'), "
                ":old, :new), 'UTF8') WHERE kind = 'inspection'"
            ),
            {"old": '"threshold_g":0.37', "new": '"threshold_g":0.47'},
        )
    [check] = verify_office(office)
    assert not check.ok and any("altered" in p for p in check.problems), check.problems


def test_bad_urls_and_keys_get_clear_messages(pg_cluster) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(OfficeError, match="not a database URL"):
        make_office_engine("nonsense")
    with pytest.raises(OfficeError, match="must be PostgreSQL"):
        make_office_engine("sqlite:///x.db")
    engine = make_office_engine(f"postgresql+psycopg://postgres@127.0.0.1:{pg_cluster.port}/postgres")
    try:
        with pytest.raises(OfficeError, match="not an office database"):
            check_office(engine)
        with pytest.raises(OfficeError, match="not a station public key"):
            register_station(engine, "X", "abc")
    finally:
        engine.dispose()


def test_malformed_uploads_are_quarantined_and_the_rest_of_the_batch_is_stored(office: Engine, station_a: Path) -> None:
    register_station(office, "ST-A", _key(station_a))
    ups = uploads(station_a, "ST-A")
    odd = json.loads(ups[1].payload)
    odd["seal"]["subject"] = "x" * 300
    batch = [
        ups[0],
        Upload("ST-A", 2, canonical_bytes(odd)),
        Upload("ST-A", 3, b"\xff not json"),
        Upload("ST-A", 2**40, ups[3].payload),
    ]
    outs = {o.seq: o for o in ingest_batch(office, "ST-A", batch)}
    assert outs[1].status == STORED
    assert outs[2].status == QUARANTINED and "longer than 64" in outs[2].reason
    assert outs[3].status == QUARANTINED and "not a record bundle" in outs[3].reason
    assert outs[2**40].status == QUARANTINED
    assert _count(office, OfficeRecord) == 1 and _count(office, OfficeQuarantine) == 3
