"""`station console [--sim] [--config FILE] [--db PATH] [--scenario NAME] [--time-scale K]`: the operator console.

The console lives in tui/ and the station never imports it (an import-linter contract): this command starts
the `tui` package's entry point by name at run time.
"""

from __future__ import annotations

import argparse
import importlib

HELP = "open the operator console (Textual); --sim for the simulated deck"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim", action="store_true", help="use the simulated deck")
    p.add_argument("--config", metavar="FILE", help="station config (default config/station.toml)")
    p.add_argument("--db", metavar="PATH", help="station log: SQLite file or database URL (default: [log] url)")
    p.add_argument("--scenario", metavar="NAME", help="training scenario on the simulated deck (config/scenarios)")
    p.add_argument("--time-scale", type=float, default=None, metavar="K", help="sim: data time per wall time")
    p.add_argument("--ticket-dir", metavar="DIR", default=None, help="where ticket files go (default [ticket])")


def argv_of(args: argparse.Namespace) -> list[str]:
    """The console's own command line from the parsed `station console` arguments."""
    out: list[str] = ["--sim"] if args.sim else []
    for opt in ("config", "db", "scenario", "time_scale", "ticket_dir"):
        v = getattr(args, opt, None)
        if v is not None:
            out += [f"--{opt.replace('_', '-')}", str(v)]
    return out


def run(args: argparse.Namespace) -> int:
    if args.ticket_dir is not None:
        from station.cli.inspect import writable_dir

        writable_dir(args.ticket_dir)
    entry = importlib.import_module("tui.__main__")  # by name: station must not import the console
    return int(entry.main(argv_of(args)))
