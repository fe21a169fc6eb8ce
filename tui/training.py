"""The Training screen (simulated deck only): the scenario and its vehicle data sheet (tyres, suspensions, ratings:
what the trainee enters), choosing another scenario (``o``), the instructor's fault panel (sim/faults.py kinds,
injected live through the station's TrainingControls) with the faults active now, and the debrief: the trainee's
loads, tracks, CG height and threshold against the scenario's truth. Loads in kg, lengths in m, thresholds in g.
"""

from __future__ import annotations

import math
import textwrap
import threading
from collections.abc import Mapping
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import OptionList, Static
from textual.widgets.option_list import Option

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
SHORT = {"front": "front", "tractor_rear": "tractor", "trailer": "trailer"}


SHEET_WIDTH = 38  # characters beside the fault list at 80 columns


def data_sheet(scenario: Any, width: int = SHEET_WIDTH) -> str:
    """The scenario vehicle's data sheet: what the trainee reads off the vehicle and enters, every value whole
    (a line longer than ``width`` wraps, indented; the scenario's title is the screen's title)."""
    if scenario is None:
        return "no vehicle (empty deck): o chooses a scenario"
    e = scenario.entries
    lines = ["data sheet (enter these):"]
    for g in ("front", "tractor_rear", "trailer"):
        rating = e.front_axle_capacity_kg if g == "front" else e.axle_rating_kg.get(g)
        label = "capacity" if g == "front" else "rated"
        kg = f" {label} {rating:.0f} kg" if rating else ""
        lines.append(f" {SHORT[g]:8s}{e.tyres.get(g, '-')}{kg}")
        susp, spacing = e.suspensions.get(g, ""), e.spring_spacing_m.get(g)
        if susp or spacing:
            lines.append(f"   {susp or '-'}, spacing {'typical' if spacing is None else f'{spacing:g} m'}")
    return "\n".join(
        wrapped for line in lines for wrapped in textwrap.wrap(line, width, subsequent_indent="     ") or [""]
    )


def active_faults(session: Any) -> str:
    """The line of faults active now on the simulated deck (the station's training controls)."""
    active = session.active_faults()
    if active is None:
        return "faults: -"
    return ("active faults: " + ", ".join(active)) if active else "active faults: none"


def compare_with_truth(
    view: Any,
    truth: Mapping[str, Any] | None,
    verdict: str | None,
    result: Mapping[str, Any] | None = None,
    true_threshold_g: float | None = None,
) -> str:
    """The trainee's group loads (kg) and tracks (m) against the scenario's truth; after the analysis, the
    threshold and the trailer CG height against the true ones, and the verdicts (the debrief)."""
    if not truth:
        return "no scenario truth (o chooses a scenario)"
    loads = truth.get("group_loads_kg") or {}
    axles = truth.get("axles") or {}
    lines = ["group      measured kg   true kg  err %  track m (true)"]
    for g in view.groups:
        true_kg = float(loads.get(g.name, math.nan))
        meas = g.load_n
        meas_kg = None if meas is None else meas / 9.80665
        err = "   -  " if meas_kg is None or not true_kg else f"{(meas_kg - true_kg) / true_kg * 100:+6.2f}"
        ta = axles.get(g.name) or []
        true_track = f"{ta[0]['track_m']:.3f}" if ta else "-"
        m = "-" if meas_kg is None else f"{meas_kg:,.0f}"
        lines.append(f"{g.name:12s} {m:>9s} {true_kg:9,.0f} {err:>7s}  ({true_track})")
    r = result or {}
    veh = truth.get("vehicle") or {}
    zs3 = veh.get("ZS3")
    th = r.get("threshold_g")
    model_z = next((c.get("model_z_m") for c in r.get("cg") or [] if c.get("group") == "trailer"), None)
    if isinstance(th, (int, float)) or model_z is not None:
        tt = "-" if true_threshold_g is None else f"{true_threshold_g:.3f}"
        lines.append(f"threshold g: trainee {th if th is None else f'{th:.3f}'}, true {tt}")
        zt = "-" if not isinstance(zs3, (int, float)) else f"{zs3:.2f}"
        lines.append(f"trailer CG m: model {'-' if model_z is None else f'{model_z:.2f}'}, true {zt}")
    lines.append(f"verdict: trainee {verdict or '-'}, expected {truth.get('expected_verdict') or '-'}")
    return "\n".join(lines)


class TrainingScreen(Screen[None]):
    """Instructor and trainee controls for the simulated deck."""

    BINDINGS = [
        Binding("g", "app.sim_next_group", "next group onto the scale", show=False),
        Binding("f", "app.sim_forward", "drive forward", show=False),
        Binding("s", "app.sim_stop", "stop the vehicle", show=False),
        Binding("x", "clear_faults", "clear all faults", show=False),
        Binding("o", "app.pick_scenario", "choose the scenario", show=False),
    ]
    HELP_TITLE = "Training"
    AUTO_FOCUS = "#training-faults"

    def help_keys(self) -> list[tuple[str, str]]:
        return [
            *SIM_KEYS,
            ("o", "choose the scenario (the vehicle on the simulated deck)"),
            ("up/down", "highlight a fault; enter injects it"),
            ("x", "clear every injected fault (the cause is gone)"),
        ]

    def __init__(self, session: Any) -> None:
        super().__init__(name="training")
        self.session = session
        self._truth_for: object = None
        self._truth: dict[str, Any] | None = None
        self._true_threshold: float | None = None

    def compose(self) -> ComposeResult:
        yield Static(self._title(), id="training-title", classes="status")
        with Horizontal(id="training-top"):
            yield OptionList(*(Option(f"{k} @ {t}", id=f"{k}:{t}") for k, t in FAULTS), id="training-faults")
            with Vertical(id="training-side"):
                yield Static("", id="training-sheet")
                yield Static("g next group  f fwd  s stop\nenter inject  x clear  o scenario", id="training-help")
        yield Static("", id="training-active")
        yield Static("", id="training-compare")
        yield Static("", id="training-message", classes="reasons")

    def _title(self) -> str:
        sc = self.session.scenario
        if not self.session.is_sim:
            return "Training needs the simulated deck: start the console with --sim"
        title = f"scenario {sc.name}: {sc.title}" if sc is not None else "no scenario (empty deck): o chooses one"
        return f"Training  {title}"[:80]

    def on_mount(self) -> None:
        self.session_changed()

    def on_screen_resume(self) -> None:
        ol = self.query_one("#training-faults", OptionList)
        if ol.highlighted is None:
            ol.highlighted = 0
        ol.focus()

    def session_changed(self) -> None:
        """A new session (another scenario): title, data sheet and truth follow it."""
        self._truth_for = None
        self._true_threshold = None
        for w in self.query("#training-title").results(Static):
            w.update(self._title())
        for w in self.query("#training-sheet").results(Static):
            w.update(data_sheet(self.session.scenario))

    def set_message(self, text: str) -> None:
        self.query_one("#training-message", Static).update(text[:160])

    def _truth_now(self) -> dict[str, Any] | None:
        sc = self.session.scenario
        if self._truth_for is not sc:
            self._truth_for = sc
            self._truth = self.session.truth()
            self._true_threshold = None
            solve = getattr(sc, "true_threshold_g", None)
            if callable(solve):  # the true vehicle solved once, off the screen's thread

                def work() -> None:
                    try:
                        self._true_threshold = float(solve())
                    except Exception:  # noqa: BLE001 - the debrief shows '-' then
                        self._true_threshold = None

                threading.Thread(target=work, name="training-truth", daemon=True).start()
        return self._truth

    def show(self, view: Any) -> None:
        truth = self._truth_now()
        result = self.session.result_dict() if view.verdict else None
        self.query_one("#training-compare", Static).update(
            compare_with_truth(view, truth, view.verdict, result, self._true_threshold)
        )
        self.query_one("#training-active", Static).update(active_faults(self.session)[:80])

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
