"""The console on the simulated deck, driven only by key presses through App.run_test() (80x24).

A station config with a short, fast tilt (3 deg at 1 deg/s) keeps the data time small; the deck runs at x20.
Every wait is on a predicate with a deadline; the session (sim threads, pty, bus, database) is closed by the
fixture.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from model.analysis import AnalysisOptions
from station.config import DEFAULT_PATH
from station.log.repository import LogRepository
from tui.app import StationConsole
from tui.session import ConsoleSession, build_session
from tui.widgets import Panel

pytestmark = pytest.mark.timeout(180)

TIME_SCALE = float(os.environ.get("TUI_LIVE_TIME_SCALE", "20"))
DEADLINE_S = 60.0  # wall seconds for one step


def fast_config(tmp: Path) -> Path:
    text = DEFAULT_PATH.read_text(encoding="utf-8")
    text = re.sub(r"(?m)^target_deg = .*$", "target_deg = 3.0", text)
    text = re.sub(r"(?m)^rate_deg_s = .*$", "rate_deg_s = 1.0", text)
    text = re.sub(r"(?m)^hold_s = .*$", "hold_s = 0.5", text)
    # data-time watchdogs at x20: 300 ms of data time is 15 ms of wall time, less than one busy screen refresh on
    # a loaded test machine; the test config gives them 1 s of data time and leaves the drive's consumer off
    text = re.sub(r"(?m)^heartbeat_timeout_ms = .*$", "heartbeat_timeout_ms = 1000", text)
    text = re.sub(r"(?m)^master_node_id = .*$", "", text).replace("[drive]\n", "[drive]\nmaster_node_id = 0\n", 1)
    p = tmp / "station.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(autouse=True)
def _keys_do_not_wait_for_an_idle_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """Textual's pilot waits after each key until the process CPU is idle (at most 1 s); the simulated deck's
    threads in this process are never idle, so each key would cost a second. The screen is still awaited."""
    import asyncio

    import textual.app
    import textual.pilot

    async def short_wait(min_sleep: float = 0.0, max_sleep: float = 1.0) -> None:
        await asyncio.sleep(0.01)

    monkeypatch.setattr(textual.app, "wait_for_idle", short_wait)
    monkeypatch.setattr(textual.pilot, "wait_for_idle", short_wait)


@pytest.fixture
def live(tmp_path: Path) -> Iterator[ConsoleSession]:
    pytest.importorskip("sim.scenarios")
    s = build_session(
        fast_config(tmp_path),
        sim=True,
        db=str(tmp_path / "log.sqlite"),
        scenario="test1",
        time_scale=TIME_SCALE,
        ticket_dir=tmp_path / "tickets",
        data_dir=tmp_path,
        # the console's flow is under test, not the interval's precision (tests/test_analysis.py): 100 Monte
        # Carlo draws instead of 600 cut the analysis (in its own process) from ~30 to ~11 CPU seconds
        analysis_options=AnalysisOptions(mc_samples=100),
    )
    try:
        yield s
    finally:
        s.close()


async def wait_for(pilot, pred: Callable[[], bool], what: str, timeout_s: float = DEADLINE_S) -> None:
    end = time.monotonic() + timeout_s
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() > end:
            v = pilot.app.session.inspection.snapshot()
            pytest.fail(f"timed out waiting for {what}: state {v.state}, fault {v.fault}, last {v.events[-3:]}")
        await pilot.pause(0.02)
    if os.environ.get("TUI_LIVE_TRACE"):
        print(f"{time.strftime('%X')} {what}: {time.monotonic() - t0:.1f} s", flush=True)


def state(app: StationConsole) -> str:
    return app.session.inspection.snapshot().state


def enabled(app: StationConsole, action: str) -> bool:
    return any(a.name == action and a.enabled for a in app.session.inspection.snapshot().actions)


async def press_until(pilot, key: str, pred: Callable[[], bool], what: str) -> None:
    """Press ``key`` until ``pred`` holds (the operator presses again when the step was not ready yet)."""
    end = time.monotonic() + DEADLINE_S
    while not pred():
        if time.monotonic() > end:
            v = pilot.app.session.inspection.snapshot()
            why = [(a.name, a.reason) for a in v.actions if not a.enabled]
            pytest.fail(f"{key} never gave {what}: state {v.state}, refused {why}, last {v.events[-3:]}")
        await pilot.press(key)
        t = time.monotonic() + 1.0
        while not pred() and time.monotonic() < t:
            await pilot.pause(0.02)


async def identify(pilot, plate: str = "TST001", operator: str = "ann") -> None:
    app = pilot.app
    await wait_for(pilot, lambda: state(app) == "idle", "the idle deck")
    await pilot.press("v")
    await wait_for(pilot, lambda: app.screen.name == "vehicle", "the vehicle screen")
    # the screen takes the keys once its first field has the focus (a loaded host composes it slowly)
    await wait_for(pilot, lambda: app.focused is not None and app.focused.id == "vehicle_id", "the plate field")
    await pilot.press(*plate, "tab", "tab", *operator, "ctrl+s")
    await wait_for(pilot, lambda: state(app) == "approach", "the inspection to start")
    await wait_for(pilot, lambda: app.screen.name == "deck", "back on the deck screen")


async def group_on_scale(pilot) -> None:
    app = pilot.app
    await pilot.press("g")
    await wait_for(pilot, lambda: state(app) in ("ready", "settling") and enabled(app, "weigh"), "standstill")


async def tilt_group(pilot) -> None:
    app = pilot.app
    await group_on_scale(pilot)
    await press_until(pilot, "f3", lambda: state(app) in ("tilting", "holding", "lowering", "tilted"), "a tilt")
    await wait_for(pilot, lambda: state(app) in ("tilted", "tripped"), "the tilt to finish")
    assert state(app) == "tilted", app.session.inspection.snapshot().fault


async def select_first(pilot) -> None:
    """In a suspension Select: open it, take the first catalogue entry, close it."""
    await pilot.press("enter", "down", "enter")


async def test_complete_inspection_by_key_presses_ends_with_ticket_and_record(live: ConsoleSession) -> None:
    app = StationConsole(live, refresh_hz=10.0)
    async with app.run_test(size=(80, 24)) as pilot:
        await identify(pilot)
        await group_on_scale(pilot)
        await press_until(pilot, "f2", lambda: state(app) == "weighed", "the front axle weighed")
        await pilot.press("f5")
        await wait_for(pilot, lambda: state(app) == "approach", "the next group")
        await tilt_group(pilot)
        await pilot.press("f5")
        await wait_for(pilot, lambda: state(app) == "approach", "the trailer")
        await tilt_group(pilot)
        await pilot.press("f5")
        await wait_for(pilot, lambda: state(app) == "entries" and app.screen.name == "vehicle", "the entries")
        await wait_for(pilot, lambda: app.focused is not None and app.focused.id == "tyre_front", "the first tyre")
        # the entries start with the focus on the first tyre: tab on through them in screen order
        await pilot.press(*"11R22.5", "tab", *"11R22.5", "tab", *"11R22.5", "tab")
        await select_first(pilot)
        await pilot.press("tab", *"1.016", "tab", *"9071.85", "tab", "tab")
        await select_first(pilot)
        await pilot.press("tab", *"0.965", "tab", *"9071.85", "tab", "tab", *"5443", "ctrl+s")
        await wait_for(pilot, lambda: state(app) == "done" and app.screen.name == "result", "the result", 120)
        await wait_for(pilot, lambda: not app.busy, "the action thread")
        view = live.inspection.snapshot()
        assert view.ticket_path is not None and Path(view.ticket_path).is_file()
        assert "TST001" in Path(view.ticket_path).read_text(encoding="utf-8")
        iid = view.inspection_id
    assert iid is not None
    repo = live.repo
    assert isinstance(repo, LogRepository)
    d = repo.get_inspection(iid)
    assert d.summary.vehicle_id == "TST001" and d.summary.operator == "ann"
    assert d.summary.closed_at is not None and d.summary.seal_hash
    assert d.entries.get("tyres", {}).get("trailer") == "11R22.5"
    assert d.tickets, "the ticket is stored with the record"
    if d.summary.outcome == "NOT_ASSESSED" and "analysis" in (d.summary.outcome_reason or ""):
        pytest.xfail(f"the analysis did not give a verdict: {d.summary.outcome_reason}")
    assert d.summary.outcome in ("PASS", "FAIL", "REFER")
    assert d.results and d.results[-1].analysis.get("verdict") == d.summary.outcome


async def test_estop_key_during_a_tilt_ends_in_the_safe_state(live: ConsoleSession) -> None:
    app = StationConsole(live, refresh_hz=10.0)
    async with app.run_test(size=(80, 24)) as pilot:
        await identify(pilot, "TST002")
        await group_on_scale(pilot)
        await press_until(pilot, "f2", lambda: state(app) == "weighed", "the front axle weighed")
        await pilot.press("f5")
        await wait_for(pilot, lambda: state(app) == "approach", "the next group")
        await group_on_scale(pilot)
        await press_until(pilot, "f3", lambda: state(app) == "tilting", "the tilt")
        await wait_for(pilot, lambda: live.inspection.snapshot().angle_rad > 0.01, "the deck rising (0.6 deg)")
        await pilot.press("f12")
        await wait_for(pilot, lambda: state(app) == "tripped", "the trip")
        v = live.inspection.snapshot()
        assert v.fault is not None and "stop" in v.fault.lower()
        assert v.drive_state in ("quick stop", "disabled")
        # the deck stays where it stopped: no further rise
        a0 = v.angle_rad
        sim = live.sim_deck
        assert sim is not None
        t_end = sim.clock.now_s() + 1.0  # one second of data time, waited without blocking the screen
        await wait_for(pilot, lambda: sim.clock.now_s() >= t_end, "1 s of data time after the trip")
        assert live.inspection.snapshot().angle_rad <= a0 + 0.1 * 3.14159 / 180
        assert abs(sim.truth().jack_velocity_m_s) < 1e-4
        panel = app.screen.query_one("#deck-instruction", Panel)
        await wait_for(pilot, lambda: panel.text.startswith("FAULT"), "the fault on the deck screen", 5.0)
        assert "stop" in panel.text.lower()
