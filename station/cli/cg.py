"""`station cg SAMPLES.csv --track M`: CG height of one axle group from tilt samples (report Appendix A)."""

from __future__ import annotations

import argparse
import csv
import gc
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from model.cg import METHODS, CgAnalysis, CgError, CgOptions, analyse_tilt
from model.inputs import UserInputError, escape_control, number, read_text
from model.units import DEG

FloatArray = NDArray[np.float64]

HELP = "CG height of an axle group from tilt samples (CSV: theta_deg,high,low[,t_s,direction])"
REQUIRED = ("theta_deg", "high", "low")
MAX_ANGLE_DEG = 90.0
TRACK_RANGE_M = (0.5, 3.5)  # an effective track width of a road vehicle


class CgInputError(UserInputError):
    """A samples file or an option of `station cg` that cannot be used; the message says where."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("samples", metavar="SAMPLES.csv", help="CSV with header theta_deg,high,low[,t_s,direction]")
    parser.add_argument("--track", type=float, required=True, metavar="M", help="effective track width T, m")
    parser.add_argument("--pad-tare-high", type=float, default=0.0, metavar="X", help="high pad tare (load unit)")
    parser.add_argument("--pad-tare-low", type=float, default=0.0, metavar="X", help="low pad tare (load unit)")
    parser.add_argument("--fit-min-deg", type=float, default=0.5, help="lower end of the fit range, deg")
    parser.add_argument("--fit-max-deg", type=float, default=6.0, help="upper end of the fit range, deg")
    parser.add_argument("--json", action="store_true", help="print the full result as JSON")
    parser.add_argument(
        "--group",
        metavar="NAME",
        default=None,
        help="with a `station review export --format csv` file: the axle group to analyse (e.g. trailer)",
    )


EXPORT_CELLS = ("high_front_n", "high_rear_n", "low_front_n", "low_rear_n")


def _from_export(p: Path, text: str, group: str | None) -> str:
    """A `station review export --format csv` file (group, seq, t_s, ..., the four cells in N, direction) as the
    samples CSV of one group: theta_deg, high (= high front + rear), low, t_s, direction. ``text`` otherwise."""
    lines = [ln for ln in text.splitlines() if ln.strip() and ln.lstrip()[0] != "#"]
    if not lines:
        return text
    head = [h.strip().lower() for h in next(csv.reader([lines[0]]))]
    if not (set(EXPORT_CELLS) <= set(head) and "group" in head and "theta_deg" in head):
        return text
    idx = {h: i for i, h in enumerate(head)}
    rows = [r for r in csv.reader(lines[1:]) if len(r) >= len(head)]
    groups = list(dict.fromkeys(r[idx["group"]] for r in rows))
    if group is None and len(groups) == 1:
        group = groups[0]
    if group is None or group not in groups:
        raise CgInputError(
            f"{p}: a log export with group(s) {', '.join(groups) or 'none'}: choose one with --group NAME"
        )
    out = ["theta_deg,high,low,t_s,direction"]
    for r in rows:
        if r[idx["group"]] != group or r[idx["direction"]].strip() not in ("up", "down", "hold"):
            continue  # the static (weighing) samples are not part of the tilt
        try:
            high = float(r[idx["high_front_n"]]) + float(r[idx["high_rear_n"]])
            low = float(r[idx["low_front_n"]]) + float(r[idx["low_rear_n"]])
        except ValueError:
            raise CgInputError(f"{p}: a cell of group {group} is not a number: {','.join(r)[:60]!r}") from None
        out.append(f"{r[idx['theta_deg']]},{high!r},{low!r},{r[idx['t_s']]},{r[idx['direction']].strip()}")
    return "\n".join(out)


def read_samples(path: str | Path, group: str | None = None) -> dict[str, Any]:
    """Columns of a samples CSV (theta_deg, high, low, t_s as float arrays, direction as a list); raises
    CgInputError naming the line of a bad cell. A log export (`station review export --format csv`) is read too:
    ``group`` picks its axle group. Linear time: a plain file is split in one pass, without a list per row."""
    p = Path(path)
    try:
        text = _from_export(p, read_text(p, "samples file", CgInputError), group)
        all_lines = text.splitlines()
        keep = [n for n, ln in enumerate(all_lines) if ln.strip() and ln.lstrip()[0] != "#"]
        if not keep:
            raise CgInputError(f"{p}: empty file; expected a header theta_deg,high,low")
        head_cells = next(csv.reader([all_lines[keep[0]]]))
    except csv.Error as exc:
        raise CgInputError(f"{p}: not a CSV file ({exc})") from None
    header = [escape_control(h.strip().lower())[:40] for h in head_cells]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise CgInputError(
            f"{p}: missing column(s) {', '.join(missing)} in the header (found: {', '.join(header)}); "
            "the header must name theta_deg,high,low and optionally t_s,direction (or give a "
            "`station review export --format csv` file with --group NAME)"
        )
    idx = {h: i for i, h in enumerate(header)}
    body = [all_lines[n] for n in keep[1:]]
    lines = [n + 1 for n in keep[1:]]  # line numbers count from the first line of the file
    if not body:
        raise CgInputError(f"{p}: no samples after the header")
    ncol = len(header)
    column = _columns(body, ncol, p, lines)
    cols: dict[str, Any] = {}
    for c in (*REQUIRED, "t_s", "direction"):
        if c not in idx:
            continue
        cells = column(idx[c])
        cols[c] = _directions(cells, p, lines) if c == "direction" else _numbers(cells, c, p, lines)
    th = cols["theta_deg"]
    if not np.all(np.abs(th) <= MAX_ANGLE_DEG):
        k = int(np.argmax(~(np.abs(th) <= MAX_ANGLE_DEG)))
        raise CgInputError(
            f"{p}, line {lines[k]}: theta_deg = {th[k]:g} is not a deck angle in degrees "
            f"(|theta| <= {MAX_ANGLE_DEG:g}); is the column in radians or another unit?"
        )
    return cols


def _columns(body: list[str], ncol: int, p: Path, lines: list[int]) -> Callable[[int], list[str]]:
    """A getter of column i's cells. Plain rows (no quotes, exactly the header's cells) are split as one flat
    list; others go through the csv module, with the garbage collector paused (a list per row otherwise costs
    repeated full collections: quadratic time on a million rows)."""
    if not any('"' in ln for ln in body) and all(ln.count(",") == ncol - 1 for ln in body):
        flat = ",".join(body).split(",")
        return lambda i: flat[i::ncol]
    was = gc.isenabled()
    gc.disable()
    try:
        rows = list(csv.reader(body))
    except csv.Error as exc:
        raise CgInputError(f"{p}: not a CSV file ({exc})") from None
    finally:
        if was:
            gc.enable()
    short = next((k for k, r in enumerate(rows) if len(r) < ncol), None)
    if short is not None:
        raise CgInputError(f"{p}, line {lines[short]}: {len(rows[short])} cell(s), the header has {ncol}")
    return lambda i: [r[i] for r in rows]


def _numbers(cells: list[str], c: str, p: Path, lines: list[int]) -> FloatArray:
    """One numeric column, converted in one step; a bad cell is found (slowly) only when there is one."""
    try:
        x = np.fromiter(map(float, cells), dtype=float, count=len(cells))
    except ValueError:
        for k, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                raise CgInputError(f"{p}, line {lines[k]}: column {c} is not a number: {cell.strip()[:40]!r}") from None
        raise CgInputError(f"{p}: column {c} holds a cell that is not a number") from None
    finite = np.isfinite(x)
    if not finite.all():
        k = int(np.argmax(~finite))
        raise CgInputError(f"{p}, line {lines[k]}: column {c} is not finite: {cells[k].strip()[:40]!r}")
    return x


def _directions(cells: list[str], p: Path, lines: list[int]) -> list[str]:
    norm = {s: s.strip().lower() for s in set(cells)}
    if all(v in ("up", "down", "hold") for v in norm.values()):
        return [norm[s] for s in cells]
    k = next(k for k, s in enumerate(cells) if norm[s] not in ("up", "down", "hold"))
    raise CgInputError(f"{p}, line {lines[k]}: direction must be up, down or hold, got {cells[k].strip()[:20]!r}")


def analyse_file(path: str | Path, track_m: float, group: str | None = None, **kw: Any) -> CgAnalysis:
    cols = read_samples(path, group)
    try:
        return analyse_tilt(
            cols["theta_deg"] * DEG,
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
    number(args.track, "--track", CgInputError, lo=TRACK_RANGE_M[0], hi=TRACK_RANGE_M[1], unit="m")
    for opt, x in (("--pad-tare-high", args.pad_tare_high), ("--pad-tare-low", args.pad_tare_low)):
        number(x, opt, CgInputError, lo=0.0)
    for opt, x in (("--fit-min-deg", args.fit_min_deg), ("--fit-max-deg", args.fit_max_deg)):
        number(x, opt, CgInputError, lo=0.0, hi=MAX_ANGLE_DEG, unit="deg")
    try:
        opts = CgOptions(fit_min_rad=args.fit_min_deg * DEG, fit_max_rad=args.fit_max_deg * DEG)
    except CgError as exc:
        raise CgInputError(exc.user_message) from None
    a = analyse_file(
        args.samples,
        args.track,
        getattr(args, "group", None),
        pad_tare_high=args.pad_tare_high,
        pad_tare_low=args.pad_tare_low,
        options=opts,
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
