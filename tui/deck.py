"""The Deck screen: live angle, loads, drive and health, the switch strip, the current step and the events.

Everything here is drawn from one InspectionView per refresh (the app calls ``show(view)`` at 10-20 Hz).
"""

from __future__ import annotations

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

    def show(self, view: Any, station: str, message: str = "") -> None:
        """Redraw from ``view`` (an InspectionView); ``message``: the last error or notice for the operator."""
        self.query_one("#deck-status", Panel).show(status_line(view, station))
        text = view.instruction if not view.fault else f"FAULT: {view.fault}"
        self.query_one("#deck-instruction", Panel).show(text)
        self.query_one("#deck-angle", Panel).show(render_angle(view, self.max_angle_rad, 22))
        self.query_one("#deck-loads", Panel).show(render_loads(view))
        self.query_one("#deck-drive", Panel).show(render_drive(view))
        strip = render_strip(view.strip_closed, self.strip_switches, 64)
        self.query_one("#deck-strip", Panel).show(strip + "\n" + render_axles(view.axles, 2))
        self.query_one("#deck-events", Panel).show(render_events(view.events, 3))
        reasons = disabled_reasons(view)
        line = message or ("disabled: " + reasons[0] if reasons else "")
        if not line and getattr(getattr(self.app, "session", None), "is_sim", False):
            line = "simulated deck: g next group onto the scale, f forward, s stop; F1 help"
        self.query_one("#deck-reasons", Panel).show(line[:200])
        self.query_one("#deck-actions", Panel).show(render_actions(view))
