"""`station console [--sim] [--config FILE] [--db PATH] [--scenario NAME] [--time-scale K]`: the operator console.

Also installed as `station-console` and runnable as `python -m tui`. The `station` program (tiltdeck.launcher)
registers this module as its ``console`` command (HELP, add_arguments, run); the station package never imports
the console.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

HELP = "open the operator console (Textual); --sim for the simulated deck"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim", action="store_true", help="use the simulated deck")
    p.add_argument("--config", metavar="FILE", help="station config (default config/station.toml)")
    p.add_argument("--db", metavar="PATH", help="station log: SQLite file or database URL (default: [log] url)")
    p.add_argument("--scenario", metavar="NAME", help="training scenario on the simulated deck (config/scenarios)")
    p.add_argument("--time-scale", type=float, default=None, metavar="K", help="sim: data time per wall time")
    p.add_argument("--ticket-dir", metavar="DIR", default=None, help="where ticket files go (default [ticket])")
    p.add_argument(
        "--office", metavar="URL", default=None, help="upload to this office database (default [fleet] office_url)"
    )


def run(args: argparse.Namespace) -> int:
    """Open the station and the console over it; 2 when the station cannot start (the message says why)."""
    from .app import make_app
    from .session import SessionError

    try:
        app = make_app(
            args.config,
            sim=True if args.sim else None,
            db=args.db,
            scenario=args.scenario,
            time_scale=args.time_scale,
            ticket_dir=args.ticket_dir,
            office=args.office,
        )
    except SessionError as exc:
        print(f"station console: error: {exc.user_message}", file=sys.stderr)
        return 2
    app.run()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="station console", description="The tilt-deck operator console.")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
