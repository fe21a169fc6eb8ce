"""`station devices`: connect to every configured device and print identity, state, heartbeat age, error counters
and live readings (the maintenance engineer's first tool)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from station.config import load_station_config
from station.hardware import DeckHardware, build_hardware

HELP = "show every deck device: identity, state, heartbeat age, error counters, live readings"
SETTLE_S = 0.5  # data time to collect live readings before the first report
_pause = time.sleep  # the --watch refresh wait (wall time)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sim", action="store_true", help="use the simulated deck instead of [hardware]")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--watch", action="store_true", help="refresh until Ctrl-C")
    parser.add_argument("--config", metavar="FILE", help="station config TOML (default config/station.toml)")
    parser.add_argument("--time-scale", type=float, default=None, help="sim only: data time per wall time")
    parser.add_argument("--interval", type=float, default=1.0, help="--watch refresh period in s (wall time)")


def _canopen_report(dev: Any, identity: Any) -> dict[str, Any]:
    h = dev.health()
    return {
        "identity": identity,
        **h.as_dict(),
        "readings": dev.readings(),
    }


def _loadcell_report(hw: DeckHardware, identity: Any) -> dict[str, Any]:
    lc = hw.loadcells
    h = lc.health()
    last = lc.last
    readings: dict[str, Any] = {}
    if last is not None:
        readings = {
            "seq": last.seq,
            "high_front_n": round(last.high_front_n, 1),
            "high_rear_n": round(last.high_rear_n, 1),
            "low_front_n": round(last.low_front_n, 1),
            "low_rear_n": round(last.low_rear_n, 1),
            "motion": last.motion,
        }
    return {
        "identity": identity,
        "device": "loadcells",
        "healthy": bool(h.ok),
        "state": "stale" if h.stale else "streaming",
        "heartbeat_age_s": None if h.last_frame_age_s is None else round(h.last_frame_age_s, 4),
        "rate_hz": h.rate_hz,
        "channels": {c.pad: ("ok" if c.ok else _channel_problem(c)) for c in h.channels},
        "last_error": h.errors[0].user_message if h.errors else None,
        "errors": {k: v for k, v in h.counters.items() if v and k not in ("frames_ok", "replies")},
        "readings": readings,
    }


def _channel_problem(c: Any) -> str:
    return ",".join(n for n in ("overload", "fault", "frozen", "noisy") if getattr(c, n))


def _identities(hw: DeckHardware) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in ("drive", "inclinometer", "strip"):
        dev = getattr(hw, name)
        try:
            out[name] = dev.read_identity().as_dict()
        except Exception as exc:  # noqa: BLE001 - a device that does not answer is reported, not fatal
            out[name] = {"error": getattr(exc, "user_message", str(exc))}
    try:
        ident = hw.loadcells.identify()
        out["loadcells"] = {"model": ident.model, "serial": ident.serial, "firmware": ident.firmware}
    except Exception as exc:  # noqa: BLE001
        out["loadcells"] = {"error": getattr(exc, "user_message", str(exc))}
    return out


def collect(hw: DeckHardware, identities: dict[str, Any]) -> dict[str, Any]:
    """One report: {"devices": {name: {...}}, "all_healthy": bool}."""
    devices = {
        name: _canopen_report(getattr(hw, name), identities[name]) for name in ("drive", "inclinometer", "strip")
    }
    devices["loadcells"] = _loadcell_report(hw, identities["loadcells"])
    report: dict[str, Any] = {"devices": devices, "all_healthy": all(d["healthy"] for d in devices.values())}
    if hw.sim is not None:
        t = hw.sim.truth()
        report["sim"] = {"t_s": round(t.t_s, 3), "deck_angle_deg": round(math.degrees(t.deck_angle_rad), 4)}
    return report


def _table(report: dict[str, Any]) -> str:
    lines = [f"{'device':<13}{'ok':<4}{'state':<20}{'hb age s':>9}  errors / readings"]
    for name, d in report["devices"].items():
        state = d.get("nmt_state", d.get("state", ""))
        age = d.get("heartbeat_age_s")
        age_s = "-" if age is None else f"{age:.3f}"
        errs = ", ".join(f"{k}={v}" for k, v in d.get("errors", {}).items()) or "no errors"
        reads = ", ".join(f"{k}={v}" for k, v in d.get("readings", {}).items())
        ident = d.get("identity", {})
        who = ident.get("device_name") or ident.get("model") or ident.get("error", "")
        lines.append(f"{name:<13}{'yes' if d['healthy'] else 'NO':<4}{state:<20}{age_s:>9}  {who}")
        lines.append(f"{'':<46}{errs}")
        if reads:
            lines.append(f"{'':<46}{reads}")
        if d.get("last_error"):
            lines.append(f"{'':<46}last error: {d['last_error']}")
    lines.append("all devices healthy" if report["all_healthy"] else "NOT all devices healthy")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    config = load_station_config(args.config)
    hw = build_hardware(config, sim=True if args.sim else None, time_scale=args.time_scale)
    try:
        hw.clock.sleep_s(SETTLE_S)
        identities = _identities(hw)
        hw.clock.sleep_s(SETTLE_S)
        while True:
            report = collect(hw, identities)
            if args.json:
                print(json.dumps(report, indent=2), flush=True)
            else:
                print(_table(report), flush=True)
            if not args.watch:
                return 0 if report["all_healthy"] else 1
            _pause(max(0.05, args.interval))
            if not args.json:
                sys.stdout.write("\n")
    except KeyboardInterrupt:
        return 0
    finally:
        hw.close()
