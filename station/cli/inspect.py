"""`station inspect --sim --scenario NAME --auto`: a whole inspection on the simulated deck, headless.

The simulation drives the vehicle, the scenario supplies the operator's entries, the ticket is written to a
file and the inspection is logged (raw samples, events, result, seal). ``--json`` prints the inspection id,
measured loads and geometry, CG heights, threshold with its interval, verdict and ticket path.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from contextlib import ExitStack
from typing import Any

from model.verdict import Verdict
from station.errors import InputError, StationError
from station.session import inspection_config_from as inspection_config_from  # the tests' quicker tilts start here
from station.session import open_station

HELP = "run an inspection headless (on the simulated deck with --sim --scenario NAME --auto)"

# exit status: what a script needs to tell apart (2 is a usage or input error, as for every station command)
EXIT_VERDICT = 0  # PASS, FAIL or REFER: a ticket with a verdict was printed
EXIT_NOT_ASSESSED = 3  # the inspection ended NOT ASSESSED (a ticket says why)
EXIT_ABORTED = 4  # the inspection was aborted before a verdict (a step timed out, a fault, an interrupt)
EXIT_CODES_HELP = "exit status: 0 a verdict (PASS/FAIL/REFER), 3 NOT ASSESSED, 4 aborted before a verdict, 2 bad input"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EXIT_CODES_HELP
    p.add_argument("--sim", action="store_true", help="use the simulated deck")
    p.add_argument("--scenario", metavar="NAME", help="training scenario (config/scenarios/NAME.toml)")
    p.add_argument("--auto", action="store_true", help="drive the vehicle and type the scenario's entries")
    p.add_argument("--db", metavar="PATH", help="station log (SQLite file or database URL)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--time-scale",
        type=float,
        default=None,
        metavar="K",
        help="with --wall-clock: simulated data time per wall time",
    )
    p.add_argument(
        "--wall-clock",
        action="store_true",
        help="pace the simulated deck by the wall clock (default: virtual time, as fast as the station keeps up)",
    )
    p.add_argument("--config", metavar="FILE", help="station config (default config/station.toml)")
    p.add_argument("--ticket-dir", metavar="DIR", default=None, help="where the ticket files go (default: tickets/)")
    p.add_argument("--timeout", type=float, default=300.0, help="wall seconds allowed for each step")


def run(args: argparse.Namespace) -> int:
    if not (args.sim and args.auto and args.scenario):
        raise InputError(
            "only the automatic simulated inspection runs headless",
            "use --sim --scenario NAME --auto (an operator-driven inspection runs in `station console`)",
        )
    if args.time_scale is not None and not args.time_scale > 0:
        raise InputError(f"--time-scale must be positive, got {args.time_scale}")
    from station.config import load_station_config

    cfg = load_station_config(args.config)
    with SimSession(
        cfg,
        args.scenario,
        db=args.db,
        ticket_dir=args.ticket_dir,
        time_scale=args.time_scale,
        virtual_time=not getattr(args, "wall_clock", False),
        on_clock=True,
    ) as ses:
        if ses.recovered:
            print(
                f"station inspect: closed {len(ses.recovered)} inspection(s) left open: {ses.recovered}",
                file=sys.stderr,
            )
        try:
            summary = ses.run(step_timeout_s=args.timeout)
        except StationError as exc:
            try:
                ses.inspection.abort(f"headless run stopped: {exc.user_message}")
            except Exception:  # noqa: BLE001 - already safe or closed: the session close disables the drive
                log.exception("abort after a failed headless run")
            print(f"station inspect: aborted: {exc.user_message}", file=sys.stderr)
            return EXIT_ABORTED
        scenario = ses.scenario
    out = _output(summary, scenario)
    if args.json:
        print(json.dumps(out, indent=1, sort_keys=True, default=str))
    else:
        print(f"inspection {out['inspection_id']}: {out['verdict']}")
        for g in out["groups"]:
            load = "-" if g["load_n"] is None else f"{g['load_n'] / 9.80665:.0f} kg"
            print(f"  {g['name']:<13} {load:>10}  axles {len(g['axles'])}  {g['skipped_reason'] or ''}")
        for r in out["not_assessed"]:
            print(f"  not assessed: {r}")
        print(f"  ticket: {out['ticket_path']}")
    return exit_status(out.get("verdict"))


def exit_status(verdict: Any) -> int:
    """EXIT_VERDICT for PASS/FAIL/REFER, EXIT_NOT_ASSESSED for not assessed, EXIT_ABORTED otherwise."""
    try:
        v = Verdict.parse(verdict)
    except ValueError:  # no verdict: the run ended before one
        return EXIT_ABORTED
    if v.decided:
        return EXIT_VERDICT
    return EXIT_NOT_ASSESSED if v is Verdict.NOT_ASSESSED else EXIT_ABORTED


class SimSession:
    """``open_station`` on the simulated deck with a scenario, kept open until ``close()``; a context manager.

    ``inspection_config`` overrides the one derived from the station config (tests use a quicker tilt).
    ``deck_angle_rad``: the simulated deck starts tilted at this angle, as a crash of the station left it (the
    screw jacks hold the deck where they stopped): the inspection then starts in recovery. ``virtual_time`` (default
    on: headless runs and tests): see open_station; False paces the deck by the wall clock at ``time_scale``.
    ``on_clock``: the calling thread stays on the virtual clock until ``close()`` (open_station), so ``run()``
    starts at the same data time in every run: only for a caller whose waits are data-time sleeps (``run()``).
    """

    def __init__(
        self,
        cfg: Any,
        scenario: str,
        *,
        db: str | None = None,
        ticket_dir: str | None = None,
        time_scale: float | None = None,
        inspection_config: Any = None,
        analyse: Any = None,
        deck_angle_rad: float = 0.0,
        virtual_time: bool | None = True,
        on_clock: bool = False,
    ):
        self._stack = ExitStack()
        self.station = st = self._stack.enter_context(
            open_station(
                cfg,
                sim=True,
                db=db,
                scenario=scenario,
                time_scale=time_scale,
                virtual_time=virtual_time,
                ticket_dir=ticket_dir,
                inspection_config=inspection_config,
                analyse=analyse,
                deck_angle_rad=deck_angle_rad,
                on_clock=on_clock and bool(virtual_time),
            )
        )
        self.cfg, self.repo, self.writer, self.store = st.config, st.repo, st.writer, st.store
        self.hw, self.port, self.inspection, self.mover = st.hw, st.port, st.inspection, st.mover
        self.scenario, self.recovered, self.ticket_dir = st.scenario, st.recovered, st.ticket_dir

    def run(self, step_timeout_s: float = 300.0, repeat_tilts: dict[str, int] | None = None) -> dict[str, Any]:
        """The whole automatic inspection; the summary (see Inspection.result_summary). ``repeat_tilts``: group
        name -> how many times its tilt is repeated after a kept one."""
        from station.inspection import run_auto

        summary = run_auto(
            self.inspection,
            self.mover,
            self.scenario.entries,
            vehicle_id=f"SIM-{self.scenario.name}",
            vehicle_class=self.scenario.vehicle_class,
            step_timeout_s=step_timeout_s,
            repeat_tilts=repeat_tilts,
        )
        self.writer.flush()
        return summary

    def close(self) -> None:
        """Close the station, last opened first."""
        self._stack.close()

    def __enter__(self) -> SimSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _output(summary: dict[str, Any], scenario: Any) -> dict[str, Any]:
    a = summary.get("analysis") or {}
    a = a if isinstance(a, dict) else {}
    out = dict(summary)
    out["scenario"] = scenario.name
    out["expected_verdict"] = getattr(scenario, "expected_verdict", None)
    out["cg_heights"] = [
        {"group": c.get("group"), "apparent_m": c.get("apparent_z_m"), "model_m": c.get("model_z_m")}
        for c in a.get("cg") or ()
    ]
    out["zs3_model_m"] = a.get("zs3_model_m")
    out["threshold_g"] = a.get("threshold_g")
    out["threshold_interval_g"] = a.get("interval_g")
    out["limit_g"] = a.get("limit_g")
    return out
