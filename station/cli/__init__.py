"""`station` command line: one module per sub-command.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Errors that carry an operator-facing message (``isinstance(exc, station.errors.UserFacingError)``: the
station's, the drivers' and the model's error bases) print their ``user_message`` without a traceback and give
exit status 2; any other exception is a bug and keeps its traceback.

`station console` is the console's own command (tui.__main__): the installed `station` program
(tiltdeck.launcher, outside the station package) registers it through ``main(argv, extra)``; the station
never imports the console.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from station.errors import UserFacingError

EXIT_USER_ERROR = 2


class Command(Protocol):
    """A sub-command: a module (or object) with these three."""

    HELP: str

    def add_arguments(self, p: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


class UsageError(ValueError, UserFacingError):
    """A bad command-line value: the message says what is wrong and what to give instead."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


def commands() -> dict[str, Any]:
    """Name -> command module: the single list of the station's sub-commands."""
    from station.cli import (
        catalog,
        cg,
        devices,
        inspect,
        office,
        replay,
        review,
        sim_deck,
        solve,
        supervisor,
        sync,
        verify_log,
    )

    return {
        "solve": solve,
        "cg": cg,
        "replay": replay,
        "catalog": catalog,
        "devices": devices,
        "sim-deck": sim_deck,
        "inspect": inspect,
        "review": review,
        "verify-log": verify_log,
        "supervisor": supervisor,
        "sync": sync,
        "office": office,
    }


def build_parser(extra: Mapping[str, Command] | None = None) -> argparse.ArgumentParser:
    """The parser of the station's commands plus ``extra`` ones (name -> command)."""
    parser = argparse.ArgumentParser(
        prog="station",
        description="Tilt-deck station controller: rollover-threshold screening of heavy trucks.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in {**commands(), **(extra or {})}.items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None, extra: Mapping[str, Command] | None = None) -> int:
    """Run one command; ``extra``: commands of other packages (the console), registered by the launcher."""
    parser = build_parser(extra)
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    try:
        return int(args._module.run(args) or 0)
    except KeyboardInterrupt:
        print("station: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`station review show 5 | head`): stop quietly, as other command-line tools do
        _silence_stdout()
        return 0
    except Exception as exc:  # noqa: BLE001 - the CLI boundary: no tracebacks for bad input
        if isinstance(exc, UserFacingError):
            msg = exc.user_message or str(exc)
            print(f"station {args.command}: error: {msg}", file=sys.stderr)
            return EXIT_USER_ERROR
        raise


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not raise the broken pipe again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
