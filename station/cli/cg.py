"""`station cg SAMPLES.csv --track M`: CG height of one axle group from tilt samples (report Appendix A)."""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

from model.cg import METHODS, CgAnalysis, CgError, CgOptions, analyse_tilt
from model.units import DEG

HELP = "CG height of an axle group from tilt samples (CSV: theta_deg,high,low[,t_s,direction])"
REQUIRED = ("theta_deg", "high", "low")


class CgInputError(ValueError):
    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("samples", metavar="SAMPLES.csv", help="CSV with header theta_deg,high,low[,t_s,direction]")
    parser.add_argument("--track", type=float, required=True, metavar="M", help="effective track width T, m")
    parser.add_argument("--pad-tare-high", type=float, default=0.0, metavar="X", help="high pad tare (load unit)")
    parser.add_argument("--pad-tare-low", type=float, default=0.0, metavar="X", help="low pad tare (load unit)")
    parser.add_argument("--fit-min-deg", type=float, default=0.5, help="lower end of the fit range, deg")
    parser.add_argument("--fit-max-deg", type=float, default=6.0, help="upper end of the fit range, deg")
    parser.add_argument("--json", action="store_true", help="print the full result as JSON")


def read_samples(path: str | Path) -> dict[str, Any]:
    """Columns of a samples CSV as lists; raises CgInputError naming the line of a bad cell."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise CgInputError(f"cannot read {p}: {exc.strerror}") from None
    rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")))
    if not rows:
        raise CgInputError(f"{p}: empty file; expected a header theta_deg,high,low")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise CgInputError(
            f"{p}: missing column(s) {', '.join(missing)} in the header (found: {', '.join(header)}); "
            "the header must name theta_deg,high,low and optionally t_s,direction"
        )
    idx = {h: i for i, h in enumerate(header)}
    cols: dict[str, list[Any]] = {c: [] for c in (*REQUIRED, "t_s", "direction") if c in idx}
    # line numbers count from the first line of the file
    lines = [n + 1 for n, line in enumerate(text.splitlines()) if line.strip() and not line.lstrip().startswith("#")]
    for row, lineno in zip(rows[1:], lines[1:], strict=True):
        if len(row) < len(header):
            raise CgInputError(f"{p}, line {lineno}: {len(row)} cell(s), the header has {len(header)}")
        for c in cols:
            cell = row[idx[c]].strip()
            if c == "direction":
                if cell.lower() not in ("up", "down", "hold"):
                    raise CgInputError(f"{p}, line {lineno}: direction must be up, down or hold, got {cell!r}")
                cols[c].append(cell.lower())
                continue
            try:
                x = float(cell)
            except ValueError:
                raise CgInputError(f"{p}, line {lineno}: column {c} is not a number: {cell!r}") from None
            if not math.isfinite(x):
                raise CgInputError(f"{p}, line {lineno}: column {c} is not finite: {cell!r}")
            cols[c].append(x)
    if len(cols["theta_deg"]) == 0:
        raise CgInputError(f"{p}: no samples after the header")
    return cols


def analyse_file(path: str | Path, track_m: float, **kw: Any) -> CgAnalysis:
    cols = read_samples(path)
    try:
        return analyse_tilt(
            [x * DEG for x in cols["theta_deg"]],
            cols["high"],
            cols["low"],
            track_m,
            t_s=cols.get("t_s"),
            direction=cols.get("direction"),
            **kw,
        )
    except CgError as exc:
        raise CgInputError(f"{path}: {exc.user_message}") from None


def run(args: argparse.Namespace) -> int:
    try:
        opts = CgOptions(fit_min_rad=args.fit_min_deg * DEG, fit_max_rad=args.fit_max_deg * DEG)
    except CgError as exc:
        raise CgInputError(exc.user_message) from None
    a = analyse_file(
        args.samples, args.track, pad_tare_high=args.pad_tare_high, pad_tare_low=args.pad_tare_low, options=opts
    )
    if args.json:
        print(json.dumps(_clean(a.to_dict()), indent=1, allow_nan=False))
        return 0
    print(f"W = {a.w:.6g}   H0/W = {a.h0 / a.w:.4f}   track {a.track_m:.3f} m   zero-tilt samples {a.n_zero}")
    for name, pr in a.passes.items():
        print(f"\n{name} pass ({pr.n_samples} samples): rigid body {'OK' if pr.rigid_body.ok else 'NOT OK'}")
        print(f"  {'method':10s} {'Z (m)':>8s} {'Z/T':>8s} {'se (m)':>8s} {'95% interval (m)':>19s} {'n':>5s}")
        for k in METHODS:
            m = pr.methods[k]
            print(
                f"  {k:10s} {m.z_m:8.3f} {m.z_over_t:8.4f} {m.stderr_m:8.4f} "
                f"{m.ci95_m[0]:9.3f}-{m.ci95_m[1]:<9.3f} {m.n_points:5d}"
            )
        if not pr.rigid_body.ok:
            print(f"  {pr.rigid_body.reason}")
    if a.hysteresis:
        h = a.hysteresis
        print(f"\nhysteresis (up - down, vi): intercept {h['intercept']:+.5f}, Z {h['z_m']:+.4f} m")
    for n in a.notes:
        print(f"note: {n}")
    print(f"\nCG height (method vi with intercept, both passes): {a.best.z_m:.3f} m")
    return 0


def _clean(x: Any) -> Any:
    """JSON has no NaN or infinity: such values (e.g. a standard error from one sample) become null."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x
