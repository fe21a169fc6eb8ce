"""The Training screen (simulated deck only): the scenario, driving the vehicle from the keyboard, the
instructor's fault panel (sim/faults.py kinds, injected live) and, afterwards, the trainee's measurements
against the scenario's truth. Loads in kN, lengths in m.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.screen import Screen
from textual.widgets import OptionList, Static
from textual.widgets.option_list import Option

from model.units import G0

from .keys import SIM_KEYS

# (fault kind, target) the instructor can inject; targets follow sim/faults.py
FAULTS: tuple[tuple[str, str], ...] = (
    ("vehicle_creep", "vehicle"),
    ("cargo_shift", "vehicle"),
    ("device_silent", "drive"),
    ("device_silent", "inclinometer"),
    ("device_silent", "loadcells"),
    ("drive_fault", "drive"),
    ("inclinometer_stuck", "inclinometer"),
    ("inclinometer_jump", "inclinometer"),
    ("loadcell_dead", "high_front"),
    ("loadcell_noisy", "low_rear"),
    ("serial_crc_errors", "loadcells"),
)


def compare_with_truth(view: Any, truth: Mapping[str, Any] | None, verdict: str | None) -> str:
    """The trainee's group loads (kN) and tracks (m) against the scenario's truth, and the verdicts."""
    if not truth:
        return "no scenario truth (start the console with --sim --scenario NAME)"
    loads = truth.get("group_loads_kg") or {}
    axles = truth.get("axles") or {}
    lines = ["group        measured kN  true kN   err %  track m (true)"]
    for g in view.groups:
        true_n = float(loads.get(g.name, math.nan)) * G0
        meas = g.load_n
        err = "   -  " if meas is None or not true_n else f"{(meas - true_n) / true_n * 100:+6.2f}"
        ta = axles.get(g.name) or []
        true_track = f"{ta[0]['track_m']:.3f}" if ta else "-"
        m = "-" if meas is None else f"{meas / 1000:.1f}"
        lines.append(f"{g.name:12s} {m:>11s} {true_n / 1000:8.1f} {err:>7s}  ({true_track})")
    lines.append(f"verdict: trainee {verdict or '-'}, expected {truth.get('expected_verdict') or '-'}")
    return "\n".join(lines)


class TrainingScreen(Screen[None]):
    """Instructor and trainee controls for the simulated deck."""

    BINDINGS = [
        Binding("g", "app.sim_next_group", "next group onto the scale", show=False),
        Binding("f", "app.sim_forward", "drive forward", show=False),
        Binding("s", "app.sim_stop", "stop the vehicle", show=False),
        Binding("x", "clear_faults", "clear all faults", show=False),
    ]
    HELP_TITLE = "Training"

    def help_keys(self) -> list[tuple[str, str]]:
        return [*SIM_KEYS, ("enter", "inject the highlighted fault"), ("x", "clear every injected fault")]

    def __init__(self, session: Any) -> None:
        super().__init__(name="training")
        self.session = session

    def compose(self) -> ComposeResult:
        sc = self.session.scenario
        title = f"scenario {sc.name}: {sc.title}" if sc is not None else "no scenario (empty deck)"
        if not self.session.is_sim:
            title = "Training needs the simulated deck: start the console with --sim"
        yield Static(f"Training  {title}"[:80], classes="status")
        with Horizontal(id="training-top"):
            yield OptionList(*(Option(f"{k} @ {t}", id=f"{k}:{t}") for k, t in FAULTS), id="training-faults")
            yield Static("g next group, f forward, s stop\nenter inject fault, x clear", id="training-help")
        yield Static("", id="training-compare")
        yield Static("", id="training-message", classes="reasons")

    def set_message(self, text: str) -> None:
        self.query_one("#training-message", Static).update(text[:160])

    def show(self, view: Any) -> None:
        truth = self.session.truth()
        self.query_one("#training-compare", Static).update(compare_with_truth(view, truth, view.verdict))

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        if not self.session.is_sim:
            self.set_message("! faults can only be injected on the simulated deck")
            return
        kind, target = str(event.option.id).split(":", 1)
        try:
            self.set_message(self.session.inject_fault(kind, target))
        except Exception as exc:  # noqa: BLE001 - shown to the instructor
            self.set_message(f"! {getattr(exc, 'user_message', exc)}")

    def action_clear_faults(self) -> None:
        self.set_message(self.session.clear_faults())
