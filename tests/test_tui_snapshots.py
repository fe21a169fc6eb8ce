"""Snapshot tests of the Deck, Vehicle, Result and Review screens at 80x24 with every live value frozen
(scripted inspection view, fixed result dict, a log stand-in with fixed dates). Regenerate with
`pytest tests/test_tui_snapshots.py --snapshot-update` after a deliberate change of the screens."""

from __future__ import annotations

from dataclasses import replace
from datetime import datetime
from typing import Any

from textual.widgets import Input

from station.log.repository import EventInfo, GroupInfo, InspectionDetail, InspectionSummary, ResultInfo
from tests.test_tui_fakes import RESULT, fake_session, ready_view
from tui.app import StationConsole

SIZE = (80, 24)


class FrozenLog:
    """The two LogRepository queries the review screen makes, with fixed records."""

    def __init__(self) -> None:
        t = datetime(2026, 3, 2, 9, 30)
        self.summaries = [
            InspectionSummary(2, "station-1", t, t, "ann", "BBB222", "BBB222", None, "general", "closed", "FAIL", None,
                              "9f2c" * 16),
            InspectionSummary(1, "station-1", t.replace(day=1), t.replace(day=1), "ann", "AAA111", "AAA111", None,
                              "general", "closed", "PASS", None, "11ab" * 16),
        ]  # fmt: skip

    def list_inspections(self, **kw: Any) -> list[InspectionSummary]:
        return list(self.summaries)

    def get_inspection(self, inspection_id: int) -> InspectionDetail:
        s = next(x for x in self.summaries if x.id == inspection_id)
        at = s.started_at
        return InspectionDetail(
            summary=s,
            entries={},
            vehicle={},
            groups=(
                GroupInfo(1, "front", (), 25500.0, 25700.0, None, 300),
                GroupInfo(2, "tractor_rear", (), 40100.0, 40300.0, None, 5400),
                GroupInfo(3, "trailer", (), None, None, "does not fit the scale", 0),
            ),
            events=(
                EventInfo(1, at, 1.0, "transition", "info", "idle -> approach: start", None, None),
                EventInfo(2, at, 60.0, "trip", "warning", "high-side load below 10%: lowering", None, None),
            ),
            results=(ResultInfo(1, at, dict(RESULT), "0.1.0", "abc"),),
            tickets=(),
            station={},
        )


async def _settle(pilot: Any) -> None:
    await pilot.app.workers.wait_for_complete()
    for field in pilot.app.screen.query(Input):  # a blinking cursor is on or off at the moment of the snapshot
        field.cursor_blink = False
    await pilot.pause()
    await pilot.pause()


def test_deck_screen(snap_compare: Any) -> None:
    view = ready_view(strip_closed=frozenset({40, 41, 42, 210, 211}))
    assert snap_compare(StationConsole(fake_session(view), live=False), terminal_size=SIZE, run_before=_settle)


def test_vehicle_screen_with_an_error_beside_a_field(snap_compare: Any) -> None:
    app = StationConsole(fake_session(replace(ready_view(), state="entries", step="Entries")), live=False)

    async def run_before(pilot: Any) -> None:
        # the console goes to the entries by itself; wait until that screen is composed
        while app.screen.name != "vehicle" or not app.screen.query("#tyre_front"):
            await pilot.pause(0.01)
        app.screen.query_one("#tyre_front").focus()
        await pilot.press(*"11R22.5", "tab", *"12Q99", "ctrl+s")
        await _settle(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=run_before)


def test_result_screen(snap_compare: Any) -> None:
    app = StationConsole(fake_session(result=RESULT), live=False)

    async def run_before(pilot: Any) -> None:
        await pilot.press("r")
        await _settle(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=run_before)


def test_review_screen(snap_compare: Any) -> None:
    app = StationConsole(fake_session(repo=FrozenLog()), live=False)

    async def run_before(pilot: Any) -> None:
        await pilot.press("l")
        await _settle(pilot)
        await _settle(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=run_before)
