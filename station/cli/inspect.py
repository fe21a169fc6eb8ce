"""`station inspect --sim --scenario NAME --auto`: a whole inspection on the simulated deck, headless.

The simulation drives the vehicle, the scenario supplies the operator's entries, the ticket is written to a
file and the inspection is logged (raw samples, events, result, seal). ``--json`` prints the inspection id,
measured loads and geometry, CG heights, threshold with its interval, verdict and ticket path.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

from model.units import DEG
from station.errors import InputError, StationError
from station.hardware import SIM_HOST_FLOOR_S

HELP = "run an inspection headless (on the simulated deck with --sim --scenario NAME --auto)"

# exit status: what a script needs to tell apart (2 is a usage or input error, as for every station command)
EXIT_VERDICT = 0  # PASS, FAIL or REFER: a ticket with a verdict was printed
EXIT_NOT_ASSESSED = 3  # the inspection ended NOT ASSESSED (a ticket says why)
EXIT_ABORTED = 4  # the inspection was aborted before a verdict (a step timed out, a fault, an interrupt)
EXIT_CODES_HELP = (
    "exit status: 0 a verdict (PASS/FAIL/REFER), 3 NOT ASSESSED, 4 aborted before a verdict, 2 bad input"
)
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EXIT_CODES_HELP
    p.add_argument("--sim", action="store_true", help="use the simulated deck")
    p.add_argument("--scenario", metavar="NAME", help="training scenario (config/scenarios/NAME.toml)")
    p.add_argument("--auto", action="store_true", help="drive the vehicle and type the scenario's entries")
    p.add_argument("--db", metavar="PATH", help="station log (SQLite file or database URL)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--time-scale", type=float, default=None, metavar="K", help="simulated data time per wall time")
    p.add_argument("--config", metavar="FILE", help="station config (default config/station.toml)")
    p.add_argument("--ticket-dir", metavar="DIR", default=None, help="where the ticket files go (default: tickets/)")
    p.add_argument("--timeout", type=float, default=300.0, help="wall seconds allowed for each step")


def _scenario(deck: Any, name: str) -> Any:
    sc = getattr(deck, "scenario", None)
    if sc is not None:
        return sc
    mod = importlib.import_module("sim.scenarios")  # loaded like the hardware factory does: sim stays optional
    return mod.load_scenario(name)


def writable_dir(path: str | Path, option: str = "--ticket-dir") -> Path:
    """`path` as a folder the station can write tickets into (created if missing), else InputError: checked
    before an inspection starts, not found out when its ticket cannot be written."""
    p = Path(path)
    hint = "give a folder the station may write, or fix its permissions"
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except (OSError, ValueError) as exc:
        raise InputError(
            f"{option} {str(p)[:200]!r}: cannot write there ({getattr(exc, 'strerror', None) or exc})", hint
        ) from None
    return p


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
    with SimSession(cfg, args.scenario, db=args.db, ticket_dir=args.ticket_dir, time_scale=args.time_scale) as ses:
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
    v = str(verdict or "").upper().replace(" ", "_")
    if v in ("PASS", "FAIL", "REFER"):
        return EXIT_VERDICT
    if v == "NOT_ASSESSED":
        return EXIT_NOT_ASSESSED
    return EXIT_ABORTED


class SimSession:
    """The simulated deck with a scenario, the log, and an Inspection over them; a context manager.

    ``inspection_config`` overrides the one derived from the station config (tests use a quicker tilt).
    ``deck_angle_rad``: the simulated deck starts tilted at this angle, as a crash of the station left it (the
    screw jacks hold the deck where they stopped): the inspection then starts in recovery.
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
    ):
        from station.deck_port import HardwareDeckPort, SimVehicleMover
        from station.hardware import build_hardware, build_sim_deck
        from station.inspection import Inspection, LogSampleSink, RepositoryLog
        from station.log.repository import LogRepository
        from station.log.writer import SampleWriter

        cfg = sim_watchdog_floors(cfg, time_scale if time_scale is not None else cfg.hardware.time_scale)
        self.cfg = cfg
        self.ticket_dir = writable_dir(ticket_dir or "tickets")
        deck = build_sim_deck(cfg, time_scale=time_scale, scenario=scenario)
        if deck_angle_rad:
            _tilt_sim_deck(deck, deck_angle_rad)
        self.scenario = _scenario(deck, scenario)
        self.repo = LogRepository.open(db)
        self.writer = SampleWriter(self.repo.engine)
        self.hw: Any = None
        self.port: Any = None
        self.inspection: Any = None
        try:
            self.hw = hw = build_hardware(cfg, sim=True, sim_deck=deck)
            d = cfg.deck
            self.port = HardwareDeckPort(
                hw,
                max_angle_rad=d.max_angle_deg * DEG,
                scale_length_m=d.scale_end_x_m - d.scale_start_x_m,
                tare_high_n=d.pad_tare_high_n,
                tare_low_n=d.pad_tare_low_n,
                clock=hw.clock.now_s,
            )
            self.store = RepositoryLog(self.repo, cfg.station.id, str(self.ticket_dir), software_version=_version())
            self.store.ticket_extras = lambda: ticket_extras(cfg, self.repo)
            self.recovered = self.store.recover_open()
            self.inspection = Inspection(
                self.port,
                inspection_config or inspection_config_from(cfg),
                sink=LogSampleSink(self.writer),
                log_store=self.store,
                clock=hw.clock.now_s,
                ticket_writer=self.store.ticket_writer,
                **({} if analyse is None else {"analyse": analyse}),
            )
            self.inspection.open()
            self.mover = SimVehicleMover(
                hw.sim.world.vehicle,
                (d.scale_start_x_m + d.scale_end_x_m) / 2,
                float(self.scenario.approach_speed_mps),
                scale_m=(d.scale_start_x_m, d.scale_end_x_m),
                strip_x_m=d.strip_x_m,
            )
        except BaseException:
            self.close()
            raise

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
        parts = (
            (self.inspection, "close"),
            (self.port, "close"),
            (self.hw, "close"),
            (getattr(self, "store", None), "stop"),
            (self.writer, "close"),
        )
        for obj, name in parts:
            if obj is not None:
                try:
                    getattr(obj, name)()
                except Exception:  # noqa: BLE001 - close everything whatever fails
                    log.exception("closing %r failed", obj)
        self.repo.close()

    def __enter__(self) -> SimSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def ticket_extras(cfg: Any, repo: Any) -> dict[str, Any]:
    """Where the station is, its time zone and its last calibration, for the ticket."""
    from station.calibration import calibration_status

    c = cfg.calibration
    st = calibration_status(repo, cfg.station.id, c.interval_days, c.overdue)
    return {"location": cfg.station.location, "timezone": cfg.station.timezone, "last_calibration": st.text()}


def _tilt_sim_deck(deck: Any, angle_rad: float) -> None:
    """Put a simulated deck (built, not started) at ``angle_rad``: its jack stroke, deck angle and inclinometer."""
    deck.jack.position_m = deck.kinematics.stroke_from_angle(angle_rad)
    world = deck.world
    world.deck_angle_rad = deck.jack.angle_rad
    world.inclinometer_element_rad = world.deck_angle_rad + world.mount.offset_rad


def sim_watchdog_floors(cfg: Any, time_scale: float) -> Any:
    """The station config for a simulated deck run ``time_scale`` times faster than real time.

    The drivers' heartbeat timeouts and the drive's watch on the station's heartbeat count data time, so at
    x20 a 250 ms timeout is 12.5 ms of host time: any scheduling hiccup of a busy host would trip it (and
    fault the simulated drive with EMCY 0x8130). As the load cells already do (station.hardware), each gets a
    floor of SIM_HOST_FLOOR_S of host time; at time scale 1 nothing changes.
    """
    from dataclasses import replace

    floor_ms = math.ceil(SIM_HOST_FLOOR_S * time_scale * 1000.0)
    d, s = cfg.drive, cfg.safety
    consumer_ms = min(max(d.consumer_timeout_ms, floor_ms + d.heartbeat_ms), 0xFFFF)  # 0x1016: 16-bit ms
    if consumer_ms == d.consumer_timeout_ms and s.heartbeat_timeout_ms >= floor_ms:
        return cfg
    return replace(
        cfg,
        drive=replace(d, consumer_timeout_ms=consumer_ms),
        safety=replace(s, heartbeat_timeout_ms=max(s.heartbeat_timeout_ms, floor_ms)),
    )


def inspection_config_from(cfg: Any) -> Any:
    """InspectionConfig from the station config's [tilt] and [safety] tables."""
    from station.inspection import InspectionConfig
    from station.safety import SafetyConfig

    t, s = cfg.tilt, cfg.safety
    safety = SafetyConfig(
        min_high_share=s.high_side_min_share,
        trend_margin_rad=s.lift_margin_deg * DEG,
        standstill_window_s=s.standstill_window_s,
        standstill_max_std_n=s.standstill_max_std_n,
        creep_total_frac=s.creep_total_frac,
        creep_front_share=s.creep_front_share,
        cargo_shift_share=s.cargo_shift_share,
        angle_disagree_rad=s.angle_disagreement_deg * DEG,
        estop_input=s.estop_input or "estop",
    )
    return InspectionConfig(
        tilt_angle_rad=t.target_deg * DEG,
        tilt_rate_rad_s=t.rate_deg_s * DEG,
        hold_s=t.hold_s,
        station={
            "id": cfg.station.id,
            "name": cfg.station.name,
            "software_version": _version(),
            # the limits this station applies, carried in the record so a replay judges by the same ones
            "thresholds": {k: {"threshold_g": th.threshold_g, "source": th.source} for k, th in cfg.thresholds.items()},
            # the pads' own weight: the recorded loads exclude it at level (the port or the indicator removes it),
            # so the analysis takes out its cos(theta) remainder during the tilt, as the replay does
            "pad_tare_n": {"high": cfg.deck.pad_tare_high_n, "low": cfg.deck.pad_tare_low_n},
            "indicator_zeroed_on_empty_deck": True,
            "model": {"conventions": cfg.model.conventions},  # which roll-model conventions judge this record
        },
        safety=safety,
    )


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("tiltdeck")
    except Exception:  # noqa: BLE001 - not installed: run from a checkout
        return "0+checkout"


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
