"""The help overlay: the procedure step by step, the keys of the current screen and the global ones.
Esc, F1 or q closes it; up/down scroll."""

from __future__ import annotations

from collections.abc import Sequence

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

from .keys import GLOBAL_HELP

CLOSE_LINE = "Esc, F1 or q closes this help (up/down scroll)."

PROCEDURE: tuple[str, ...] = (
    "1. v  Vehicle screen: tractor plate, class, your name; ctrl+s starts.",
    "      (Sim: the vehicle waits before the strip; the deck must be empty.)",
    "2. d  Deck screen. Driver: front axle over the strip onto the scale and",
    "      stop (sim: g). At standstill (step Measure): F2 weighs it.",
    "3. F5 next group: the tractor rear group onto the scale (sim: g), at",
    "      standstill F3 tilts it; the deck rises, holds, lowers by itself.",
    "4. F5, the trailer group the same way (F3). F6 repeats a tilt.",
    "5. F5 after the last group: the Vehicle screen asks the entries: tyre",
    "      sizes, suspensions, axle ratings (kg, plate), front capacity (kg);",
    "      ctrl+s submits. A refused entry is marked beside its field: correct",
    "      it and ctrl+s again, the measurements are kept.",
    "6. The Result screen shows the verdict and prints the ticket; p prints",
    "      it again, n starts the next inspection blank, a the same vehicle.",
    "Faults: F12 (or space on the Deck) stops the deck. When it is safe,",
    "      F9 acknowledges; a drive fault is reset first with F11 once its",
    "      cause is gone; a deck found tilted is lowered with F10.",
    "F7 skips a group, F8 aborts (both ask why).",
)


def help_text(title: str, keys: Sequence[tuple[str, str]]) -> str:
    """Plain text: how to close it, the procedure step by step, the screen's keys, then the global keys."""
    lines = [f"Help: {title}   ({CLOSE_LINE})", "", "The inspection, step by step", ""]
    lines += [f"  {p}" for p in PROCEDURE]
    lines += ["", f"Keys: {title}", ""]
    lines += [f"  {k:8s} {v}" for k, v in keys]
    lines += ["", "Everywhere", ""]
    lines += [f"  {k:8s} {v}" for k, v in GLOBAL_HELP]
    lines += ["", CLOSE_LINE]
    return "\n".join(lines)


class HelpScreen(ModalScreen[None]):
    """Lists the keys of the screen it was opened from."""

    BINDINGS = [Binding("escape,f1,q", "dismiss", "close help")]

    def __init__(self, title: str, keys: Sequence[tuple[str, str]]) -> None:
        super().__init__()
        self._text = help_text(title, keys)

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help-box"):
            yield Static(self._text, id="help-text")

    def on_mount(self) -> None:
        self.query_one("#help-box").focus()  # up/down scroll at once

    async def action_dismiss(self, result: None = None) -> None:
        self.dismiss(None)
