"""The Calibration screen (supervisor only): zero the load cells on the empty deck, span one cell with a
reference weight (kg), zero the inclinometer on a level deck (checked against the jack angle). The work is done
by the station's calibration service (station.calibration.CalibrationService), which records each calibration
in the log with who and when; this screen asks, unlocks and shows.

The supervisor PIN (station.supervisor.PinStore: salted scrypt hash in the station's data directory, retry
limit) is set with `station supervisor set-pin`; the console never sets it.
"""

from __future__ import annotations

import math
from typing import Any

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.screen import Screen
from textual.widgets import Input, Label, Static

from model.units import DEG, G0
from station.supervisor import MAX_TRIES, PinError, PinStore

from .widgets import post_call

PADS = ("high_front", "high_rear", "low_front", "low_rear")

__all__ = ["PADS", "CalibrationScreen", "PinError", "PinStore", "MAX_TRIES"]


class CalibrationScreen(Screen[None]):
    """Locked until the supervisor's name and PIN are entered. No field has the focus at first: the screen
    letters work until Tab enters the fields (Esc leaves them again)."""

    BINDINGS = [
        Binding("ctrl+o", "zero_cells", "zero the load cells", show=False),
        Binding("ctrl+n", "span", "span one cell", show=False),
        Binding("ctrl+t", "zero_incl", "zero the inclinometer", show=False),
        Binding("ctrl+l", "lock", "lock", show=False),
    ]
    HELP_TITLE = "Calibration"
    AUTO_FOCUS = ""  # none ("" disables it; None would inherit the app's "*")

    def help_keys(self) -> list[tuple[str, str]]:
        return [
            ("tab", "into the fields: name, PIN (Esc leaves them)"),
            ("enter", "in the PIN field: unlock"),
            ("ctrl+o", "zero the four load cells (empty, level deck)"),
            ("ctrl+n", "span the pad entered with the reference weight entered (kg)"),
            ("ctrl+t", "zero the inclinometer (deck on the lower limit switch)"),
            ("ctrl+l", "lock the screen again"),
        ]

    def __init__(self, session: Any) -> None:
        super().__init__(name="calibration")
        self.session = session
        self.pins = PinStore(session.data_dir)
        self.unlocked = False
        self.supervisor = ""

    def session_changed(self) -> None:
        self.pins = PinStore(self.session.data_dir)
        self.action_lock()

    def compose(self) -> ComposeResult:
        yield Static("Calibration (supervisor)  Tab: fields, Esc: leave them, F1: help", classes="status")
        yield Static("", id="cal-last")
        with Horizontal(classes="field-row"):
            yield Label("Supervisor", classes="field-label")
            yield Input(placeholder="name or badge", id="cal-name", classes="field-input")
        with Horizontal(classes="field-row"):
            yield Label("PIN", classes="field-label")
            yield Input(password=True, id="cal-pin", classes="field-input", restrict=r"[0-9]*", max_length=12)
            yield Static("", id="cal-pin-why", classes="field-why")
        with Horizontal(classes="field-row"):
            yield Label("Span pad", classes="field-label")
            yield Input(placeholder="high_front", id="cal-pad", classes="field-input")
            yield Static(", ".join(PADS), classes="field-why")
        with Horizontal(classes="field-row"):
            yield Label("Reference weight kg", classes="field-label")
            yield Input(placeholder="2000", id="cal-known", classes="field-input", restrict=r"[0-9.,]*")
            yield Static("the certified weight on that pad, kg", classes="field-why")
        yield Static("", id="cal-status")
        yield Static("", id="cal-log")

    def on_mount(self) -> None:
        self._lock_text()

    def on_screen_resume(self) -> None:
        self._lock_text()

    def _last_text(self) -> str:
        svc = self.session.calibration
        if svc is None:
            return "calibration: no station calibration service in this session"
        try:
            st = svc.status()
        except Exception as exc:  # noqa: BLE001 - shown
            return f"! calibration status unavailable: {getattr(exc, 'user_message', exc)}"
        parts = [st.text()]
        for k in ("zero", "span", "inclinometer-zero"):
            t = st.latest.get(k)
            parts.append(f"{k} {t:%Y-%m-%d %H:%M}" if t else f"{k} never")
        return "; ".join(parts)[:160]

    def _lock_text(self) -> None:
        for w in self.query("#cal-pin-why").results(Static):
            if self.unlocked:
                w.update(f"unlocked for {self.supervisor}")
            elif self.pins.is_set:
                w.update("Tab to the name, then the PIN and Enter")
            else:
                w.update("no PIN set: `station supervisor set-pin`")
        for w in self.query("#cal-status").results(Static):
            w.update(
                "UNLOCKED: ctrl+o zero cells, ctrl+n span, ctrl+t zero inclinometer, ctrl+l lock"
                if self.unlocked
                else "LOCKED: enter the supervisor's name and PIN"
            )
        for w in self.query("#cal-last").results(Static):
            w.update(self._last_text())

    def set_status(self, text: str) -> None:
        self.query_one("#cal-log", Static).update(text)
        self.query_one("#cal-last", Static).update(self._last_text())

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "cal-pin":
            self.unlock(event.value)

    def unlock(self, pin: str) -> bool:
        name = self.query_one("#cal-name", Input).value.strip()
        why = self.query_one("#cal-pin-why", Static)
        if not name:
            why.update("! enter the supervisor's name first")
            return False
        self.query_one("#cal-pin", Input).value = ""
        try:
            ok = self.pins.check(pin)
            left = self.pins.tries_left()
        except PinError as exc:
            why.update(f"! {exc.user_message}"[:60])
            self.set_status(f"! {exc.user_message}")
            return False
        if not ok:
            msg = f"wrong PIN: {left} tries left" if left < MAX_TRIES else "wrong PIN: locked for a while"
            why.update(f"! {msg}")
            return False
        self.unlocked, self.supervisor = True, name
        self._lock_text()
        return True

    def action_lock(self) -> None:
        self.unlocked = False
        self.supervisor = ""
        self._lock_text()

    def _ready(self) -> Any:
        if not self.unlocked:
            if not self.pins.is_set:
                self.set_status(f"! locked: no supervisor PIN is set ({self.pins.path}): `station supervisor set-pin`")
            else:
                self.set_status("! locked: enter the supervisor's name and PIN first (Tab)")
            return None
        svc = self.session.calibration
        if svc is None:
            self.set_status("! calibration is not available in this session (no station calibration service)")
            return None
        return svc

    def action_zero_cells(self) -> None:
        svc = self._ready()
        if svc is not None:
            self.set_status("zeroing the load cells (empty deck)...")
            self._run("zero", "load cells", lambda: _zero_text(svc.zero_loadcells(self.supervisor)))

    def action_zero_incl(self) -> None:
        svc = self._ready()
        if svc is not None:
            self.set_status("zeroing the inclinometer (level deck)...")
            self._run(
                "inclinometer zero",
                "inclinometer",
                lambda: f"offset {svc.zero_inclinometer(self.supervisor) / DEG:+.3f} deg; agrees with the jacks",
            )

    def action_span(self) -> None:
        svc = self._ready()
        if svc is None:
            return
        pad = self.query_one("#cal-pad", Input).value.strip()
        if pad not in PADS:
            self.set_status(f"! span pad must be one of {', '.join(PADS)}")
            return
        try:
            known_kg = float(self.query_one("#cal-known", Input).value.replace(",", "."))
        except ValueError:
            known_kg = math.nan
        if not (math.isfinite(known_kg) and known_kg > 0):
            self.set_status("! enter the reference weight in kg (a positive number)")
            return
        self.set_status(f"span {pad} with {known_kg:.1f} kg...")
        self._run("span", pad, lambda: f"factor {svc.span_loadcell(pad, known_kg * G0, self.supervisor):.5f}")

    @work(thread=True, group="calibration")
    def _run(self, kind: str, channel: str, fn: Any) -> None:
        try:
            msg = f"{kind} {channel} done by {self.supervisor}: {fn()} (logged)"
        except Exception as exc:  # noqa: BLE001 - shown to the supervisor
            msg = f"! {kind} {channel} refused: {getattr(exc, 'user_message', exc)}"
        post_call(self.app, self.set_status, msg)


def _zero_text(before: dict[str, float]) -> str:
    return "removed " + ", ".join(f"{p} {n / G0:.0f} kg" for p, n in before.items())
