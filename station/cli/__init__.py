"""`station` command line: one module per sub-command, imported lazily.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Errors that carry an operator-facing message (``UserFacingError`` protocol: any exception with a
``user_message`` attribute, or a ``ValueError`` subclass from our packages) are printed without a
traceback and give exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# name -> module; keep this the single list of sub-commands.
COMMANDS: dict[str, str] = {
    "solve": "station.cli.solve",
    "cg": "station.cli.cg",
    "replay": "station.cli.replay",
    "catalog": "station.cli.catalog",
    "devices": "station.cli.devices",
    "sim-deck": "station.cli.sim_deck",
    "inspect": "station.cli.inspect",
    "review": "station.cli.review",
    "verify-log": "station.cli.verify_log",
    "console": "station.cli.console",
    "supervisor": "station.cli.supervisor",
}

EXIT_USER_ERROR = 2


class UsageError(ValueError):
    """A bad command-line value: the message says what is wrong and what to give instead."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


def _load(name: str):  # type: ignore[no-untyped-def]
    try:
        return importlib.import_module(COMMANDS[name])
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("station.cli."):
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="station",
        description="Tilt-deck station controller: rollover-threshold screening of heavy trucks.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = _load(name)
        if module is None:
            continue
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def _is_user_error(exc: BaseException) -> bool:
    if hasattr(exc, "user_message"):
        return True
    mod = type(exc).__module__.split(".")[0]
    return isinstance(exc, (ValueError, OSError)) and mod in {"model", "station", "drivers", "sim", "tui"}


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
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
        if _is_user_error(exc):
            msg = getattr(exc, "user_message", None) or str(exc)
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
