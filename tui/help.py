"""The help overlay: the keys of the current screen, plus the global ones. Esc or F1 closes it."""

from __future__ import annotations

from collections.abc import Sequence

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

from .keys import GLOBAL_HELP


def help_text(title: str, keys: Sequence[tuple[str, str]]) -> str:
    """Plain text of a screen's keys then the global keys, one 'KEY  what it does' per line."""
    lines = [f"Keys: {title}", ""]
    lines += [f"  {k:8s} {v}" for k, v in keys]
    lines += ["", "Everywhere", ""]
    lines += [f"  {k:8s} {v}" for k, v in GLOBAL_HELP]
    lines += ["", "Esc or F1 closes this help."]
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

    async def action_dismiss(self, result: None = None) -> None:
        self.dismiss(None)
