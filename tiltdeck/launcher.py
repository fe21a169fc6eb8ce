"""`station`: the station's commands (station.cli) with the console's `station console` (tui.__main__).

The one module that imports both the command line and the console: station.cli never imports tui, and tui never
imports station.cli (import-linter contracts in pyproject.toml), so the console is registered here as a command.
"""

from __future__ import annotations

from collections.abc import Sequence

from station import cli
from tui import __main__ as console


def main(argv: Sequence[str] | None = None) -> int:
    return cli.main(argv, extra={"console": console})
