"""Station log models and repository: pragmas, the inspection's life, export as a recording, filters."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from sqlalchemy import text

from model.recording import AxleGeometry, OperatorEntries, loads_recording
from station.log.db import LogError, UnknownInspectionError
from station.log.repository import LogRepository
from station.log.writer import Sample, SampleWriter

TRAILER_AXLES = (AxleGeometry(2.05, 0.33, 2, 0.86), AxleGeometry(2.05, 0.33, 2, 0.86, 1.3))
FRONT_AXLES = (AxleGeometry(2.03, 0.0, 1, 1.015),)


def samples(iid: int, gid: int, n: int, start_seq: int = 0) -> Iterator[Sample]:
    """A deterministic up/hold/down tilt; loads in N, angle in deg."""
    for k in range(n):
        i = start_seq + k
        phase = k / max(n - 1, 1)
        direction = "up" if phase < 0.45 else ("hold" if phase < 0.55 else "down")
        theta = 6.0 * (min(phase, 0.5) * 2 if phase < 0.5 else (1 - phase) * 2)
        yield Sample(
            iid,
            gid,
            i,
            0.01 * i,
            1.7e9 + 0.01 * i,
            theta,
            25e3 - 300 * theta,
            25e3 - 310 * theta,
            25e3 + 300 * theta,
            25e3 + 310 * theta + 0.125 * k,
            direction,
        )


def populate(
    repo: LogRepository,
    *,
    plate: str = "AB 123",
    n: int = 200,
    close: str | None = "PASS",
    started_at: datetime | None = None,
) -> tuple[int, dict[str, int]]:
    """One inspection with two groups, samples, entries, events and a result; closed unless close is None."""
    iid = repo.create_inspection(
        "ST-01",
        operator="J. Smith",
        vehicle_id="VIN123",
        plate=plate,
        permit="P-77",
        vehicle_class="general",
        station_snapshot={"id": "ST-01", "name": "North", "software_version": "0.1", "pad_tare_n": 1200.0},
        started_at=started_at,
    )
    gids = {
        "front": repo.add_group(iid, "front", FRONT_AXLES, zero_high_n=30e3, zero_low_n=31e3),
        "trailer": repo.add_group(iid, "trailer", TRAILER_AXLES),
    }
    repo.set_group_zero(gids["trailer"], 100e3, 101e3)
    repo.add_event(iid, "transition", "identify -> front_on_strip", cause="operator confirmed", state="identify")
    with SampleWriter(repo.engine, batch_size=64) as w:
        for s in samples(iid, gids["trailer"], n):
            w.put(s)
        w.put(Sample(iid, gids["front"], 0, 0.0, 1.7e9, 0.0, 15e3, 15e3, 15.5e3, 15.5e3, "static"))
    repo.set_entries(
        iid,
        OperatorEntries(
            tyres={"front": "295/75R22.5", "trailer": "11R22.5"},
            suspensions={"trailer": "air-low"},
            front_axle_capacity_kg=6000.0,
        ),
    )
    repo.add_result(
        iid,
        {"threshold_g": 0.37, "cg": {"trailer_zs3_m": 1.95}},
        software_version="0.1",
        config_hash="c0ffee" * 10 + "abcd",
    )
    if close:
        repo.close_inspection(iid, close, None if close in ("PASS", "FAIL", "REFER") else "group too long")
    return iid, gids


@pytest.fixture
def repo(tmp_path: Path) -> Iterator[LogRepository]:
    r = LogRepository.open(tmp_path / "log.db")
    yield r
    r.close()


def test_sqlite_connections_get_wal_normal_sync_foreign_keys_and_busy_timeout(repo: LogRepository) -> None:
    with repo.engine.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("PRAGMA synchronous").scalar() == 1  # NORMAL
        assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert c.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 1000


def test_inspection_detail_holds_everything_written(repo: LogRepository) -> None:
    iid, gids = populate(repo, n=150)
    d = repo.get_inspection(iid)
    assert d.summary.outcome == "PASS" and d.summary.closed_at is not None and d.summary.state == "done"
    assert [g.name for g in d.groups] == ["front", "trailer"]
    trailer = d.groups[1]
    assert trailer.sample_count == 150 and trailer.zero_high_n == 100e3 and trailer.axles == TRAILER_AXLES
    assert d.entries["tyres"]["trailer"] == "11R22.5"
    assert d.events[0].cause == "operator confirmed"
    assert d.results[0].analysis["cg"]["trailer_zs3_m"] == 1.95
    assert d.summary.started_at.tzinfo is not None


def test_export_is_a_recording_that_round_trips_with_the_tilt_samples_in_order(repo: LogRepository) -> None:
    iid, _ = populate(repo, n=120)
    rec = repo.export_recording(iid)
    again = loads_recording(rec.dumps(), "export")
    trailer = again.group("trailer")
    assert trailer is not None and trailer.tilt is not None
    expected = list(samples(iid, 0, 120))
    assert trailer.tilt.theta_deg == tuple(s.theta_deg for s in expected)
    assert trailer.tilt.low_rear_n == tuple(s.low_rear_n for s in expected)
    assert trailer.tilt.direction == tuple(s.direction for s in expected)
    assert trailer.load_n == pytest.approx(201e3)
    front = again.group("front")
    assert front is not None and front.tilt is None  # static samples are not tilt samples
    assert again.entries.front_axle_capacity_kg == 6000.0
    assert again.station["pad_tare_n"] == 1200.0
    assert again.inspection["id"] == iid


def test_unweighed_group_is_left_out_of_the_recording(repo: LogRepository) -> None:
    iid = repo.create_inspection("ST-01", operator="x")
    repo.add_group(iid, "front", FRONT_AXLES, zero_high_n=1.0, zero_low_n=1.0)
    repo.add_group(iid, "trailer", TRAILER_AXLES)
    assert [g.name for g in repo.export_recording(iid).groups] == ["front"]


def test_list_filters_by_date_plate_and_verdict(repo: LogRepository) -> None:
    old = datetime(2024, 1, 5, 12, tzinfo=UTC)
    a, _ = populate(repo, plate="AB 123", n=5, started_at=old)
    b, _ = populate(repo, plate="XY9", n=5, close="FAIL")
    c, _ = populate(repo, plate="ab123", n=5, close=None)
    assert [s.id for s in repo.list_inspections()] == [c, b, a]
    assert [s.id for s in repo.list_inspections(plate="AB123")] == [c, a]
    assert [s.id for s in repo.list_inspections(verdict="fail")] == [b]
    assert [s.id for s in repo.list_inspections(since=old + timedelta(days=1))] == [c, b]
    with pytest.raises(LogError, match="unknown outcome"):
        repo.list_inspections(verdict="MAYBE")


def test_not_assessed_and_aborted_need_a_reason(repo: LogRepository) -> None:
    iid = repo.create_inspection("ST-01", operator="x")
    with pytest.raises(LogError, match="reason"):
        repo.close_inspection(iid, "NOT_ASSESSED")
    repo.close_inspection(iid, "aborted", "operator abort: driver left")
    assert repo.get_inspection(iid).summary.outcome == "ABORTED"


def test_sealed_inspection_is_read_only(repo: LogRepository) -> None:
    iid, gids = populate(repo, n=5)
    repo.seal(iid)
    with pytest.raises(LogError, match="sealed") as exc:
        repo.add_event(iid, "note", "late")
    assert "sealed" in exc.value.user_message
    with pytest.raises(LogError, match="sealed"):
        repo.set_group_zero(gids["trailer"], 1.0, 1.0)
    repo.add_event(None, "note", "station-level events are still fine", station_id="ST-01")


def test_unknown_ids_and_bad_names_get_clear_errors(repo: LogRepository) -> None:
    with pytest.raises(UnknownInspectionError, match="no inspection 99") as exc:
        repo.get_inspection(99)
    assert "station review list" in exc.value.user_message
    iid = repo.create_inspection("ST-01", operator="x")
    with pytest.raises(LogError, match="unknown axle group"):
        repo.add_group(iid, "dolly")
    repo.add_group(iid, "front")
    with pytest.raises(LogError, match="already has a group"):
        repo.add_group(iid, "front")
    with pytest.raises(LogError, match="unknown calibration kind"):
        repo.add_calibration("ST-01", "offset", "high_front", 0.0, "x")


def test_open_inspections_lists_the_unclosed_ones(repo: LogRepository) -> None:
    a, _ = populate(repo, n=3)
    b, _ = populate(repo, n=3, close=None)
    assert repo.open_inspections() == [b]
    assert a not in repo.open_inspections()


def test_foreign_keys_are_enforced(repo: LogRepository) -> None:
    from sqlalchemy.exc import IntegrityError

    with pytest.raises(IntegrityError), repo.engine.begin() as c:
        c.execute(
            text("INSERT INTO axle_groups (inspection_id, name, position, geometry) VALUES (999, 'front', 0, '[]')")
        )


def test_a_recording_stored_whole_exports_back_unchanged(repo: LogRepository) -> None:
    src, _ = populate(repo, n=60)
    rec = repo.export_recording(src)
    iid = repo.create_inspection("ST-01", operator="J. Smith", vehicle_id="VIN123")
    ids = repo.store_recording(iid, rec)
    assert set(ids) == {"front", "trailer"}
    again = repo.export_recording(iid)
    assert again.groups == rec.groups and again.entries == rec.entries and again.station == rec.station
