"""`station solve VEHICLE.toml`: the static roll model on one vehicle description."""

from __future__ import annotations

import argparse
import json
import math

from model.rollmodel import CONVENTIONS
from model.rollover import RollResult, solve
from model.units import DEG
from model.vehicle import load_vehicle_toml
from station.cli import UsageError

HELP = "solve the static roll model (report Appendix B) for a vehicle TOML file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("vehicle", help="vehicle TOML (units = 'SI' or 'US'; see config/vehicles/test1.toml)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--method", choices=("exact", "incremental"), default="exact")
    p.add_argument("--step", type=float, default=None, metavar="DEG", help="trailer roll step, deg")
    p.add_argument(
        "--conventions", choices=tuple(CONVENTIONS), default=None, help="roll model conventions (default: report)"
    )


def summary(title: str, r: RollResult) -> str:
    lines = [f"{title}  (method: {r.method}, trailer roll step {r.step_rad / DEG:g} deg, conventions {r.conventions})"]
    fwl = r.first_wheel_lift
    if fwl is None:
        lines.append("first wheel lift: none found")
    else:
        lines.append(
            f"first wheel lift:  {fwl.ay_g:.4f} g  axle {fwl.axle} inside wheels "
            f"(trailer roll {fwl.trailer_roll_rad / DEG:.3f} deg)   <- rollover threshold"
        )
    if r.unstable is not None:
        u = r.unstable
        lines.append(
            f"unstable:          {u.ay_g:.4f} g  axles {', '.join(map(str, u.axles))} "
            f"(trailer roll {u.trailer_roll_rad / DEG:.3f} deg): {u.reason}"
        )
    lines.append(f"largest ay:        {r.max_ay_g:.4f} g at trailer roll {r.max_ay_trailer_roll_rad / DEG:.3f} deg")
    lines.append("")
    lines.append(
        "  p3 deg   ay g   unsprung roll deg (1 2 3)   sprung roll deg (1 2 3)   inside load kN (1 2 3)  resid"
    )
    for p in r.path:
        lines.append(
            f"  {p.trailer_roll_rad / DEG:6.3f} {p.ay_g:6.4f}   "
            + " ".join(f"{x / DEG:6.3f}" for x in p.unsprung_roll_rad)
            + "      "
            + " ".join(f"{x / DEG:6.3f}" for x in p.sprung_roll_rad)
            + "     "
            + " ".join(f"{x / 1000:6.2f}" for x in p.inside_load_n)
            + f"  {p.residual:.0e}"
            + (f"  <- {p.event}" if p.event else "")
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.step is not None and not (args.step > 0 and math.isfinite(args.step)):
        raise UsageError("--step must be a positive number of degrees")
    vehicle = load_vehicle_toml(args.vehicle)
    result = solve(vehicle, args.method, args.step, getattr(args, "conventions", None))
    if args.json:
        print(json.dumps({"title": vehicle.title, **result.to_dict()}, indent=1))
    else:
        print(summary(vehicle.title, result))
    return 0
