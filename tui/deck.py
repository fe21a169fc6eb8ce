"""The Deck screen: live angle, loads, drive and health, the switch strip, the current step and the events.

Everything here is drawn from one InspectionView per refresh (the app calls ``show(view)`` at 10-20 Hz).
"""

from __future__ import annotations

from datetime import UTC
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.screen import Screen

from .keys import ACTION_HELP, ACTION_KEYS, SIM_KEYS
from .widgets import (
    Panel,
    disabled_reasons,
    render_actions,
    render_angle,
    render_axles,
    render_drive,
    render_events,
    render_loads,
    render_strip,
)


def status_line(view: Any, station: str) -> str:
    """The top line: station, step, state, vehicle and inspection id."""
    vid = view.vehicle_id or "-"
    iid = f"#{view.inspection_id}" if view.inspection_id is not None else ""
    if len(station) > 22:  # cut at a word, never inside "(...)"
        station = station[:22].rsplit(" ", 1)[0].split("(")[0].rstrip()
    return f"{station} | {view.step} ({view.state}) | vehicle {vid} {iid}"


def _hhmm(t: Any) -> str:
    return "-" if t is None else t.astimezone(UTC).strftime("%H:%M UTC")


def sync_text(sync: Any) -> str:
    """The upload in a few words (a station.fleet.sync.SyncStatus): records pending, the last success or error."""
    pending = "? pending" if sync.pending is None else ("all sent" if sync.pending == 0 else f"{sync.pending} pending")
    if sync.last_attempt_at is None:
        return f"office: connecting{'' if sync.running else ' (stopped)'}"
    if sync.last_error:
        return f"office: {pending}, ERROR {_hhmm(sync.last_attempt_at)} (last ok {_hhmm(sync.last_ok_at)})"
    return f"office: {pending}, ok {_hhmm(sync.last_ok_at)}"


def fault_text(view: Any) -> str:
    """The FAULT instruction: the trip, then what to do with the keys that do it."""
    text = f"FAULT: {view.fault}"
    keys = []
    if any(a.name == "reset_drive_fault" and a.enabled for a in view.actions):
        keys.append("F11 resets the drive once its cause is gone")
    keys.append("F9 acknowledges when safe")
    return f"{text}. {'; '.join(keys)}"


def device_errors_line(view: Any) -> str:
    """Explains the e<N> counters of the drive panel: the device's errors counted by its driver (CRC errors,
    lost or bad frames, timeouts) since the console started, with the last one."""
    bad = [h for h in view.health if h.errors]
    if not bad:
        return ""
    h = max(bad, key=lambda d: d.errors)
    return f"{h.name} e{h.errors} = errors its driver counted: {h.message or 'bad or lost frames, timeouts'}"


class DeckScreen(Screen[None]):
    """The operator's main screen."""

    BINDINGS = [
        Binding("space", "app.estop", "E-STOP", show=False),
        Binding("g", "app.sim_next_group", "sim: next group onto the scale", show=False),
        Binding("f", "app.sim_forward", "sim: forward", show=False),
        Binding("s", "app.sim_stop", "sim: stop", show=False),
    ]
    HELP_TITLE = "Deck"

    def help_keys(self) -> list[tuple[str, str]]:
        keys = [(k.upper(), ACTION_HELP[n]) for n, k in ACTION_KEYS.items()]
        keys.append(("space", "E-STOP (as F12)"))
        if getattr(self.app, "session", None) is not None and self.app.session.is_sim:  # type: ignore[attr-defined]
            keys += list(SIM_KEYS)
        return keys

    def __init__(self, max_angle_rad: float, strip_switches: int = 256) -> None:
        super().__init__(name="deck")
        self.max_angle_rad = max_angle_rad
        self.strip_switches = strip_switches

    def compose(self) -> ComposeResult:
        yield Panel(id="deck-status", classes="status")
        yield Panel(id="deck-instruction", classes="instruction")
        with Horizontal(id="deck-panels"):
            yield Panel("angle", id="deck-angle")
            yield Panel("loads", id="deck-loads")
            yield Panel("drive", id="deck-drive")
        yield Panel("strip", id="deck-strip")
        yield Panel("events", id="deck-events")
        yield Panel(id="deck-reasons", classes="reasons")
        yield Panel(id="deck-actions", classes="actions")

    def show(self, view: Any, station: str, message: str = "", sync: Any = None) -> None:
        """Redraw from ``view`` (an InspectionView); ``message``: the last error or notice for the operator;
        ``sync``: the upload's state (station.fleet.sync.SyncStatus), None without an office."""
        self.query_one("#deck-status", Panel).show(status_line(view, station))
        text = view.instruction if not view.fault else fault_text(view)
        instruction = self.query_one("#deck-instruction", Panel)
        instruction.set_class(bool(view.fault), "fault")  # three lines: the whole instruction fits at 80x24
        instruction.show(text)
        self.query_one("#deck-angle", Panel).show(render_angle(view, self.max_angle_rad, 22))
        self.query_one("#deck-loads", Panel).show(render_loads(view))
        self.query_one("#deck-drive", Panel).show(render_drive(view))
        strip = render_strip(view.strip_closed, self.strip_switches, 64)
        self.query_one("#deck-strip", Panel).show(strip + "\n" + render_axles(view.axles, 2))
        events = self.query_one("#deck-events", Panel)
        title = "events" if sync is None else f"events | {sync_text(sync)}"  # the upload: on the events' rule
        if events.border_title != title:
            events.border_title = title
        rows = max(1, events.content_region.height or 1)
        events.show(render_events(view.events, rows, max(40, events.content_region.width or 80)))
        reasons = disabled_reasons(view)
        line = message or ("disabled: " + reasons[0] if reasons else "")
        if not line:
            line = device_errors_line(view)
        if not line and sync is not None and sync.last_error:
            line = f"office upload: {sync.last_error} (inspections go on; records wait in the outbox)"
        if not line and getattr(getattr(self.app, "session", None), "is_sim", False):
            line = "simulated deck: g next group onto the scale, f forward, s stop; F1 help"
        self.query_one("#deck-reasons", Panel).show(line[:200])
        self.query_one("#deck-actions", Panel).show(render_actions(view))
