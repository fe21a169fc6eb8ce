"""The scenario picker (simulated deck): which training vehicle stands before the deck.

Shown when the console starts on the simulated deck without ``--scenario`` (so a first `make run` has a vehicle
to inspect) and from the Training screen (``o``). Enter takes the highlighted scenario; the default is
highlighted first. Esc keeps the deck as it is.
"""

from __future__ import annotations

from collections.abc import Sequence

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import OptionList, Static
from textual.widgets.option_list import Option

DEFAULT_SCENARIO = "loaded_dry_van"  # an ordinary loaded vehicle: the first run ends with a PASS ticket
EMPTY_DECK = "-"


def scenario_choices(directory: object = None) -> list[tuple[str, str]]:
    """(name, title) of the scenarios in config/scenarios, the default first."""
    from station.session import scenario_titles  # the station's composition root owns the simulator

    out = scenario_titles()
    out.sort(key=lambda nt: (nt[0] != DEFAULT_SCENARIO, nt[0]))
    return out


class ScenarioScreen(ModalScreen[str | None]):
    """Choose a scenario: returns its name, EMPTY_DECK for no vehicle, None (Esc) to keep the deck."""

    BINDINGS = [Binding("escape", "cancel", "keep the deck as it is")]

    def __init__(self, choices: Sequence[tuple[str, str]], current: str | None = None) -> None:
        super().__init__()
        self.choices = list(choices)
        self.current = current

    def compose(self) -> ComposeResult:
        with Vertical(id="scenario-box"):
            yield Static("Simulated deck: which vehicle drives on?", classes="section")
            opts = [
                Option(f"{name}{' (default)' if name == DEFAULT_SCENARIO else ''}: {title}"[:68], id=name)
                for name, title in self.choices
            ]
            opts.append(Option("empty deck (no vehicle: calibration)", id=EMPTY_DECK))
            yield OptionList(*opts, id="scenario-list")
            yield Static("up/down choose, Enter take it, Esc keep the deck as it is", id="scenario-why")

    def on_mount(self) -> None:
        ol = self.query_one("#scenario-list", OptionList)
        ol.highlighted = 0
        ol.focus()

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(str(event.option.id))

    def action_cancel(self) -> None:
        self.dismiss(None)
