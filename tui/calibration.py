"""The Calibration screen (supervisor only): zero the load cells on the empty deck, span-calibrate one channel
with a known weight, zero the inclinometer on a level deck. Each calibration is logged
(LogRepository.add_calibration).

The supervisor PIN is kept as a salted scrypt hash in ``<data dir>/supervisor-pin``; the first PIN entered
when there is no file becomes the PIN. The console never talks to the devices: the calibrations go through
the session's station-layer calibration service (``zero_loadcells() -> N``, ``span_loadcell(pad, known_n) ->
factor``, ``zero_inclinometer() -> rad``), which may be missing from a build (the screen says so).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
from pathlib import Path
from typing import Any

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.screen import Screen
from textual.widgets import Input, Label, Static

from .widgets import post_call

PIN_FILE = "supervisor-pin"
PADS = ("high_front", "high_rear", "low_front", "low_rear")
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}


class PinError(ValueError):
    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


class PinStore:
    """The supervisor PIN as a salted scrypt hash in a JSON file (mode 0600)."""

    def __init__(self, data_dir: Path):
        self.path = Path(data_dir) / PIN_FILE

    @property
    def is_set(self) -> bool:
        return self.path.exists()

    @staticmethod
    def _hash(pin: str, salt: bytes) -> bytes:
        return hashlib.scrypt(pin.encode("utf-8"), salt=salt, dklen=32, **_SCRYPT)

    def set_pin(self, pin: str) -> None:
        if not (pin.isdigit() and 4 <= len(pin) <= 12):
            raise PinError("the PIN must be 4 to 12 digits")
        salt = os.urandom(16)
        data = {"scheme": "scrypt", **_SCRYPT, "salt": salt.hex(), "hash": self._hash(pin, salt).hex()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f)
        tmp.replace(self.path)

    def check(self, pin: str) -> bool:
        """True when ``pin`` matches; PinError when the file is unreadable."""
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            salt = bytes.fromhex(data["salt"])
            want = bytes.fromhex(data["hash"])
        except (OSError, ValueError, KeyError) as exc:
            raise PinError(f"the PIN file {self.path} is unreadable ({exc}); a supervisor must reset it") from None
        return hmac.compare_digest(self._hash(pin, salt), want)


class CalibrationScreen(Screen[None]):
    """Locked until the supervisor PIN is entered."""

    BINDINGS = [
        Binding("ctrl+o", "zero_cells", "zero the load cells", show=False),
        Binding("ctrl+n", "span", "span one channel", show=False),
        Binding("ctrl+t", "zero_incl", "zero the inclinometer", show=False),
        Binding("ctrl+l", "lock", "lock", show=False),
    ]
    HELP_TITLE = "Calibration"

    def help_keys(self) -> list[tuple[str, str]]:
        return [
            ("enter", "in the PIN field: unlock"),
            ("ctrl+o", "zero the four load cells (empty deck)"),
            ("ctrl+n", "span the channel with the known weight entered"),
            ("ctrl+t", "zero the inclinometer (level deck)"),
            ("ctrl+l", "lock the screen again"),
        ]

    def __init__(self, session: Any) -> None:
        super().__init__(name="calibration")
        self.session = session
        self.pins = PinStore(session.data_dir)
        self.unlocked = False
        self.supervisor = ""

    def compose(self) -> ComposeResult:
        yield Static("Calibration (supervisor)", classes="status")
        with Horizontal(classes="field-row"):
            yield Label("Supervisor", classes="field-label")
            yield Input(placeholder="name", id="cal-name", classes="field-input")
        with Horizontal(classes="field-row"):
            yield Label("PIN", classes="field-label")
            yield Input(password=True, id="cal-pin", classes="field-input")
            yield Static("", id="cal-pin-why", classes="field-why")
        with Horizontal(classes="field-row"):
            yield Label("Span pad", classes="field-label")
            yield Input(placeholder="high_front", id="cal-pad", classes="field-input")
            yield Static(", ".join(PADS), classes="field-why")
        with Horizontal(classes="field-row"):
            yield Label("Known weight N", classes="field-label")
            yield Input(placeholder="20000", id="cal-known", classes="field-input")
            yield Static("the certified test weight on that pad, N", classes="field-why")
        yield Static("", id="cal-status")
        yield Static("", id="cal-log")

    def on_mount(self) -> None:
        self._lock_text()

    def _lock_text(self) -> None:
        why = "enter the PIN and press enter" if self.pins.is_set else "no PIN yet: the PIN you enter becomes it"
        self.query_one("#cal-pin-why", Static).update(why)
        self.query_one("#cal-status", Static).update(
            "UNLOCKED: ctrl+o zero cells, ctrl+n span, ctrl+t zero inclinometer, ctrl+l lock"
            if self.unlocked
            else "LOCKED"
        )

    def set_status(self, text: str) -> None:
        self.query_one("#cal-log", Static).update(text)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "cal-pin":
            self.unlock(event.value)

    def unlock(self, pin: str) -> bool:
        name = self.query_one("#cal-name", Input).value.strip()
        why = self.query_one("#cal-pin-why", Static)
        if not name:
            why.update("! enter the supervisor's name first")
            return False
        try:
            if not self.pins.is_set:
                self.pins.set_pin(pin)
                ok = True
            else:
                ok = self.pins.check(pin)
        except PinError as exc:
            why.update(f"! {exc.user_message}")
            return False
        self.query_one("#cal-pin", Input).value = ""
        if not ok:
            why.update("! wrong PIN")
            return False
        self.unlocked, self.supervisor = True, name
        self._lock_text()
        why.update(f"unlocked for {name}")
        return True

    def action_lock(self) -> None:
        self.unlocked = False
        self._lock_text()

    def _ready(self) -> Any:
        if not self.unlocked:
            self.set_status("! locked: enter the supervisor PIN first")
            return None
        svc = self.session.calibration
        if svc is None:
            self.set_status("! calibration is not available in this build (no station calibration service)")
            return None
        return svc

    def action_zero_cells(self) -> None:
        svc = self._ready()
        if svc is not None:
            self.set_status("zeroing the load cells...")
            self._run("zero", "all", lambda: float(svc.zero_loadcells()))

    def action_zero_incl(self) -> None:
        svc = self._ready()
        if svc is not None:
            self.set_status("zeroing the inclinometer...")
            self._run("inclinometer-zero", "inclinometer", lambda: float(svc.zero_inclinometer()))

    def action_span(self) -> None:
        svc = self._ready()
        if svc is None:
            return
        pad = self.query_one("#cal-pad", Input).value.strip()
        if pad not in PADS:
            self.set_status(f"! span pad must be one of {', '.join(PADS)}")
            return
        try:
            known = float(self.query_one("#cal-known", Input).value)
        except ValueError:
            known = math.nan
        if not (math.isfinite(known) and known > 0):
            self.set_status("! enter the known weight in N (a positive number)")
            return
        self.set_status(f"span {pad} with {known:.0f} N...")
        self._run("span", pad, lambda: float(svc.span_loadcell(pad, known)))

    @work(thread=True, group="calibration")
    def _run(self, kind: str, channel: str, fn: Any) -> None:
        try:
            value = fn()
            repo = self.session.repo
            if repo is not None:
                repo.add_calibration(self.session.station_id, kind, channel, value, self.supervisor)
            msg = f"{kind} {channel} done: {value:.6g} (logged)"
        except Exception as exc:  # noqa: BLE001 - shown to the supervisor
            msg = f"! {kind} {channel} failed: {getattr(exc, 'user_message', exc)}"
        post_call(self.app, self.set_status, msg)
