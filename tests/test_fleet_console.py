"""The console's background upload (issue 13 item 2): open_station starts it when an office is configured, it
uploads while the log is written, an unreachable office never stops the station, and the Deck screen shows its
state (pending, last ok, last error)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from station.config import load_station_config
from station.fleet.sync import SyncStatus
from station.log import signing
from station.log.repository import LogRepository
from station.office.db import make_office_engine
from station.office.ingest import register_station
from station.office.models import OfficeRecord
from station.session import open_station
from tests.fleet_util import add_inspection
from tests.test_session import Journal, journal  # noqa: F401 - the hardware doubles (a fixture)
from tests.test_tui_fakes import fake_session, ready_view
from tests.test_tui_screens import SIZE, settle
from tui.app import StationConsole

T = datetime(2026, 12, 17, 12, 3, tzinfo=UTC)


def wait_for(pred: Callable[[], Any], timeout_s: float = 120.0) -> Any:
    """Poll ``pred`` until it is true (a generous bound on a busy host, not a speed requirement)."""
    end = time.monotonic() + timeout_s
    while True:
        got = pred()
        if got:
            return got
        assert time.monotonic() < end, "timed out waiting"
        time.sleep(0.05)


def held(office_url: str, station_id: str) -> int:
    engine = make_office_engine(office_url)
    try:
        with Session(engine) as s:
            n = s.scalar(select(func.count()).select_from(OfficeRecord).where(OfficeRecord.station_id == station_id))
            return int(n or 0)
    finally:
        engine.dispose()


def test_the_station_uploads_in_the_background_while_it_logs(
    journal: Journal,  # noqa: F811
    tmp_path: Path,
    office_url: str,
) -> None:
    cfg = load_station_config(None)
    cfg = replace(cfg, fleet=replace(cfg.fleet, interval_s=0.2))
    db = tmp_path / "log.sqlite"
    with open_station(cfg, sim=False, db=str(db), ticket_dir=tmp_path / "t", office="") as st:
        assert st.sync is None  # "" : no office, no upload
        key = signing.read_public(tmp_path / signing.PUBLIC_FILE)
    engine = make_office_engine(office_url)
    try:
        register_station(engine, cfg.station.id, key)
    finally:
        engine.dispose()
    with open_station(cfg, sim=False, db=str(db), ticket_dir=tmp_path / "t", office=office_url) as st:
        assert st.sync is not None
        first = wait_for(lambda: (s := st.sync.status()).last_ok_at is not None and s.pending == 0 and s)
        assert first.last_error is None and first.running
        before = held(office_url, cfg.station.id)
        assert before >= 1  # the station row's link at least
        # the station goes on logging (as an inspection does) while the upload runs beside it
        add_inspection(st.repo, cfg.station.id, "BG1", n_samples=20)
        wait_for(lambda: held(office_url, cfg.station.id) > before and st.sync.status().pending == 0)
        sync = st.sync
    assert not sync.running  # stopped with the station
    with LogRepository.open_read_only(db) as repo:
        assert repo.verify().ok


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_unreachable_office_never_stops_the_station(
    journal: Journal,  # noqa: F811
    tmp_path: Path,
) -> None:
    cfg = load_station_config(None)
    cfg = replace(cfg, fleet=replace(cfg.fleet, interval_s=0.2))
    office = f"postgresql+psycopg://station:secret@127.0.0.1:{_closed_port()}/office"
    with open_station(cfg, sim=False, db=str(tmp_path / "log.sqlite"), ticket_dir=tmp_path / "t", office=office) as st:
        status = wait_for(lambda: (s := st.sync.status()).last_error and s)
        assert "cannot reach the office" in status.last_error and status.last_ok_at is None
        assert "secret" not in status.office  # the URL is shown without its password
        add_inspection(st.repo, cfg.station.id, "OFF1", n_samples=20)  # the log is written regardless
        wait_for(lambda: (st.sync.status().pending or 0) >= 3)  # station row, inspection, ticket: all waiting


class FakeSync:
    def __init__(self, status: SyncStatus):
        self.value = status

    def status(self) -> SyncStatus:
        return self.value


async def test_the_deck_screen_shows_the_upload() -> None:
    ok = SyncStatus("postgresql+psycopg://st@office/db", "station-1", 3, T, None, T, running=True)
    sync = FakeSync(ok)
    quiet = replace(ready_view(), health=())  # no device errors: they would have the reasons line first
    app = StationConsole(fake_session(quiet, sync=sync), live=False)
    async with app.run_test(size=SIZE) as pilot:
        events = app.screen.query_one("#deck-events")
        await settle(pilot, lambda: "office" in str(events.border_title))
        assert events.border_title == "events | office: 3 pending, ok 12:03 UTC"
        sync.value = replace(ok, last_error="cannot reach the office database ...", last_attempt_at=T.replace(minute=9))
        app.refresh_view()  # live=False: the test redraws
        await settle(pilot, lambda: "ERROR" in str(events.border_title))
        assert events.border_title == "events | office: 3 pending, ERROR 12:09 UTC (last ok 12:03 UTC)"
        reasons = app.screen.query_one("#deck-reasons")
        assert "office upload: cannot reach the office database" in reasons.text  # type: ignore[attr-defined]
        sync.value = replace(ok, pending=0)
        app.refresh_view()
        await settle(pilot, lambda: "all sent" in str(events.border_title))


async def test_no_office_no_upload_state() -> None:
    app = StationConsole(fake_session(), live=False)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        assert app.screen.query_one("#deck-events").border_title == "events"
