"""Regenerate Table B2: the +/-10% sensitivity of the first-wheel-lift acceleration for every input, for the
report's Test #1 and Test #2, beside the report's columns, under the model's default (the report's) conventions;
the effect of each named alternative convention on Test #1/#2 and on a random set; and the drift of the report's
incremental scheme with its step. Writes the tables into docs/validation.md between the markers and prints them.
Usage: .venv/bin/python scripts/validate_sensitivity.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from model.rollmodel import CONVENTIONS, DEFAULT_CONVENTIONS  # noqa: E402
from model.rollover import first_lift_many, solve_exact, solve_incremental  # noqa: E402
from model.vehicle import SCALAR_FIELDS, Vehicle, VehicleError, load_vehicle_toml  # noqa: E402

# Table B2: variable -> (test1 -10%, test1 +10%, test2 -10%, test2 +10%); None where the report prints "-".
REPORT: dict[str, tuple[float | None, float | None, float | None, float | None]] = {
    "WS2": (0.00, 0.00, None, None),
    "WS3": (3.91, -3.70, 7.87, -3.94),
    "WAXL1": (1.44, -1.65, 0.52, -0.52),
    "WAXL2": (0.41, -0.82, 0.79, -1.05),
    "WAXL3": (-2.25, 1.85, -5.77, 5.25),
    "WU1": (-0.21, 0.00, None, None),
    "WU2": (-0.21, 0.21, None, None),
    "WU3": (-0.21, 0.00, None, None),
    "T1": (-0.41, 0.21, None, None),
    "T2": (-2.26, 1.85, -2.18, 1.57),
    "A2": (-0.62, 0.62, -0.52, 0.26),
    "T3": (-5.97, 4.94, -4.99, 3.41),
    "A3": (-2.06, 1.85, -1.85, 1.85),
    "S1": (-1.23, 1.83, -0.52, 0.52),
    "S2": (-3.89, 4.32, -3.94, 3.67),
    "S3": (-0.62, 0.00, -1.31, 1.05),
    "ZS1": (1.65, -1.25, 1.85, -1.25),
    "ZS2": (0.41, -0.62, 0.26, -0.26),
    "ZS3": (12.35, -10.00, 12.86, -10.58),
    "R1": (0.00, 0.00, None, None),
    "R2": (0.00, -0.21, None, None),
    "R3": (0.00, -0.21, None, None),
    "HR1": (-1.23, 1.83, -0.52, 0.52),
    "HR2": (-2.67, 2.47, -1.64, 1.57),
    "HR3": (1.44, -0.41, 1.05, -1.25),
    "Z5": (-0.41, 0.21, None, None),
    "ZFR": (0.00, 0.00, None, None),
    "KT11": (-0.21, 0.00, None, None),
    "KT21": (-1.83, 0.32, -1.31, 0.79),
    "KT31": (0.21, -0.52, None, None),
    "KYT1": (0.00, 0.00, None, None),
    "KYT2": (-0.21, 0.00, None, None),
    "KYT3": (-0.21, 0.00, None, None),
    "KOVT1": (0.00, 0.00, None, None),
    "KOVT2": (0.00, 0.00, None, None),
    "KOVT3": (0.00, 0.00, None, None),
    "KFR": (0.00, 0.00, None, None),
    "COULFR": (0.00, 0.00, None, None),
    "M5": (-0.21, 0.00, None, None),
    "FWR": (0.00, 0.00, None, None),
    "LASH5": (0.00, 0.00, None, None),
    "spring1": (-0.62, 0.62, -0.26, 0.26),
    "spring2": (1.65, 1.44, -1.57, 1.31),  # as printed: Test #1 +1.65 at -10% (same sign as +10%: a kink)
    "spring3": (-0.62, 0.21, -1.31, -0.26),
}
TABLE1 = ("ZS3", "WS3", "T3", "WAXL3", "S2", "HR2", "T2", "A3")


def perturbed(v: Vehicle, name: str, f: float) -> Vehicle | None:
    try:
        if name.startswith("spring"):
            return v.with_values(**{name: getattr(v, name).scaled(f)})
        x = getattr(v, name)
        if x == 0:
            return None
        return v.with_values(**{name: x * f})
    except VehicleError:
        return None


def sensitivities(v: Vehicle) -> tuple[dict[str, tuple[float | None, float | None]], float]:
    names = list(REPORT)
    variants: list[Vehicle] = [v]
    where: list[tuple[str, int]] = []
    for n in names:
        for k, f in enumerate((0.9, 1.1)):
            pv = perturbed(v, n, f)
            if pv is not None:
                variants.append(pv)
                where.append((n, k))
    ay = first_lift_many(variants).ay_g
    out: dict[str, list[float | None]] = {n: [None, None] for n in names}
    for (n, k), a in zip(where, ay[1:], strict=True):
        out[n][k] = 100.0 * (a / ay[0] - 1.0)
    return {n: (x[0], x[1]) for n, x in out.items()}, float(ay[0])


def fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:+.2f}"


def sign_ok(ours: float | None, rep: float | None) -> bool | None:
    if ours is None or rep is None or abs(rep) < 0.3 or abs(ours) < 0.05:
        return None
    return bool((ours > 0) == (rep > 0))


def _write(begin: str, end: str, table: str) -> None:
    doc = ROOT / "docs" / "validation.md"
    text = doc.read_text()
    if begin in text and end in text:
        pre, rest = text.split(begin, 1)
        _, post = rest.split(end, 1)
        doc.write_text(pre + begin + "\n" + table + end + post)


def random_set(n: int = 200, seed: int = 11) -> list[Vehicle]:
    """Test #1 and #2 with every Table B1 input perturbed independently by up to +/-20%."""
    bases = [load_vehicle_toml(ROOT / "config" / "vehicles" / f"{t}.toml") for t in ("test1", "test2")]
    rng = np.random.default_rng(seed)
    out: list[Vehicle] = []
    while len(out) < n:
        b = bases[len(out) % 2]
        ch: dict[str, object] = {f: getattr(b, f) * (1 + 0.2 * rng.uniform(-1, 1)) for f in SCALAR_FIELDS}
        ch.update(NA2=b.NA2, NA3=b.NA3)
        try:
            out.append(b.with_values(**ch))
        except VehicleError:
            continue
    return out


def conventions_table() -> str:
    tests = [load_vehicle_toml(ROOT / "config" / "vehicles" / f"{t}.toml") for t in ("test1", "test2")]
    rand = random_set()
    base = first_lift_many(rand).ay_g
    rows = [
        "| conventions | frame | KOVT counted for | Test #1 g | Test #2 g | random set: median | mean | 95th pct "
        "| worst | lifting axle differs |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, cv in CONVENTIONS.items():
        t = [solve_exact(v, conventions=name) for v in tests]
        b = first_lift_many(rand, conventions=name)
        d = 100 * (b.ay_g / base - 1)
        ok = np.isfinite(d)
        axle_diff = int(np.sum(b.axle != first_lift_many(rand).axle)) if name != DEFAULT_CONVENTIONS else 0
        worst = float(d[ok][np.argmax(np.abs(d[ok]))]) if ok.any() else float("nan")
        rows.append(
            f"| {name} | {cv.frame} | {'loaded outside tyres' if cv.kovt == 'outside' else 'every tyre'} "
            f"| {t[0].threshold_g:.4f} | {t[1].threshold_g:.4f} | {np.median(d[ok]):+.2f}% | {np.mean(d[ok]):+.2f}% "
            f"| {np.percentile(np.abs(d[ok]), 95):.2f}% | {worst:+.2f}% | {axle_diff} of {len(rand)} |"
        )
    return (
        "\n".join(rows)
        + f"\n\nRandom set: {len(rand)} vehicles, Test #1 and #2 with every Table B1 input perturbed independently by "
        "up to +/-20% (`random_set` in the script); differences are against the report's conventions, the 95th "
        "percentile of their magnitude.\n"
    )


def drift_table() -> str:
    tests = {t: load_vehicle_toml(ROOT / "config" / "vehicles" / f"{t}.toml") for t in ("test1", "test2")}
    exact = {t: solve_exact(v).threshold_g for t, v in tests.items()}
    rows = ["| step deg | Test #1 g | drift | Test #2 g | drift |", "|---:|---:|---:|---:|---:|"]
    for st in (0.5, 0.2, 0.1, 0.05, 0.02, 0.01):
        a = {t: solve_incremental(v, st).threshold_g for t, v in tests.items()}
        rows.append(
            f"| {st:g} | {a['test1']:.4f} | {100 * (a['test1'] / exact['test1'] - 1):+.2f}% "
            f"| {a['test2']:.4f} | {100 * (a['test2'] / exact['test2'] - 1):+.2f}% |"
        )
    return (
        "\n".join(rows)
        + f"\n\nExact (`solve_exact`): Test #1 {exact['test1']:.4f} g, Test #2 {exact['test2']:.4f} g. The incremental "
        "scheme in the listing's step order (model/rollover.py `solve_incremental`).\n"
    )


def main() -> int:
    rows = []
    nominal: dict[str, float] = {}
    sens: dict[str, dict[str, tuple[float | None, float | None]]] = {}
    for t in ("test1", "test2"):
        v = load_vehicle_toml(ROOT / "config" / "vehicles" / f"{t}.toml")
        sens[t], nominal[t] = sensitivities(v)
    header = (
        "| variable | T1 -10% ours | T1 -10% report | T1 +10% ours | T1 +10% report | "
        "T2 -10% ours | T2 -10% report | T2 +10% ours | T2 +10% report | sign |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    )
    bad = []
    for n, rep in REPORT.items():
        o1, o2 = sens["test1"][n], sens["test2"][n]
        checks = [sign_ok(o1[0], rep[0]), sign_ok(o1[1], rep[1]), sign_ok(o2[0], rep[2]), sign_ok(o2[1], rep[3])]
        verdict = "agree" if all(c is not False for c in checks) else "DIFFERS"
        if n in TABLE1 and verdict != "agree":
            bad.append(n)
        mark = f"**{n}**" if n in TABLE1 else n
        rows.append(
            f"| {mark} | {fmt(o1[0])} | {fmt(rep[0])} | {fmt(o1[1])} | {fmt(rep[1])} | "
            f"{fmt(o2[0])} | {fmt(rep[2])} | {fmt(o2[1])} | {fmt(rep[3])} | {verdict} |"
        )
    diffs = []
    for n, rep in REPORT.items():
        o1, o2 = sens["test1"][n], sens["test2"][n]
        for ours, r, col in ((o1[0], rep[0], "T1 -10%"), (o1[1], rep[1], "T1 +10%"), (o2[0], rep[2], "T2 -10%"),
                             (o2[1], rep[3], "T2 +10%")):  # fmt: skip
            if ours is not None and r is not None:
                diffs.append((abs(ours - r), n, col, ours, r))
    within = {pp: sum(d[0] <= pp for d in diffs) for pp in (0.5, 1.0)}
    big = sorted((d for d in diffs if d[0] > 1.0), reverse=True)
    table = (
        f'Nominal first-wheel-lift acceleration (exact solver, conventions "{DEFAULT_CONVENTIONS}"): Test #1 '
        f"{nominal['test1']:.4f} g, Test #2 {nominal['test2']:.4f} g (report, implied by its 0.001-g steps: about "
        "0.486 g and 0.381 g).\n\n"
        + header
        + "\n"
        + "\n".join(rows)
        + "\n\nBold: the eight parameters of Table 1. 'sign' compares the direction of each change where both the "
        "report's and our value exceed the rounding (0.3% and 0.05%).\n\n"
        f"Of the {len(diffs)} entries the report prints, {within[0.5]} ({100 * within[0.5] / len(diffs):.0f}%) are "
        f"within 0.5 percentage points of ours and {within[1.0]} ({100 * within[1.0] / len(diffs):.0f}%) within "
        f"1 pp. Over 1 pp: " + ", ".join(f"{n} {col} ({o:+.2f} vs {r:+.2f})" for _, n, col, o, r in big) + ".\n"
    )
    print(table)
    _write("<!-- sensitivity:begin -->", "<!-- sensitivity:end -->", table)
    conv = conventions_table()
    print(conv)
    _write("<!-- conventions:begin -->", "<!-- conventions:end -->", conv)
    drift = drift_table()
    print(drift)
    _write("<!-- drift:begin -->", "<!-- drift:end -->", drift)
    if bad:
        print("Table 1 parameters whose sign differs:", ", ".join(bad))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
