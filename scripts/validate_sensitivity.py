"""Regenerate Table B2: the +/-10% sensitivity of the first-wheel-lift acceleration for every input, for the
report's Test #1 and Test #2, beside the report's columns. Writes the table into docs/validation.md between
the markers and prints it.   Usage: .venv/bin/python scripts/validate_sensitivity.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from model.rollover import first_lift_many  # noqa: E402
from model.vehicle import Vehicle, VehicleError, load_vehicle_toml  # noqa: E402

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
    "spring2": (-1.65, 1.44, -1.57, 1.31),  # Test #1's -10% printed "1.65" (sign lost in the scan)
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


def sensitivities(v: Vehicle) -> dict[str, tuple[float | None, float | None]]:
    names = list(REPORT)
    variants: list[Vehicle] = [v]
    where: list[tuple[str, int]] = []
    for n in names:
        for k, f in enumerate((0.9, 1.1)):
            pv = perturbed(v, n, f)
            if pv is not None:
                variants.append(pv)
                where.append((n, k))
    ay = first_lift_many(variants, step_deg=0.25).ay_g
    out: dict[str, list[float | None]] = {n: [None, None] for n in names}
    for (n, k), a in zip(where, ay[1:], strict=True):
        out[n][k] = 100.0 * (a / ay[0] - 1.0)
    return {n: (x[0], x[1]) for n, x in out.items()}, float(ay[0])  # type: ignore[return-value]


def fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:+.2f}"


def sign_ok(ours: float | None, rep: float | None) -> bool | None:
    if ours is None or rep is None or abs(rep) < 0.3 or abs(ours) < 0.05:
        return None
    return bool((ours > 0) == (rep > 0))


def main() -> int:
    rows = []
    nominal = {}
    sens = {}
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
    table = (
        f"Nominal first-wheel-lift acceleration (exact solver): Test #1 {nominal['test1']:.4f} g, "
        f"Test #2 {nominal['test2']:.4f} g (report, implied by its 0.001-g steps: about 0.486 g and 0.381 g).\n\n"
        + header
        + "\n"
        + "\n".join(rows)
        + "\n\nBold: the eight parameters of Table 1. 'sign' compares the direction of each change where both the "
        "report's and our value exceed the rounding (0.3% and 0.05%).\n"
    )
    print(table)
    doc = ROOT / "docs" / "validation.md"
    begin, end = "<!-- sensitivity:begin -->", "<!-- sensitivity:end -->"
    if doc.exists():
        text = doc.read_text()
        if begin in text and end in text:
            pre, rest = text.split(begin, 1)
            _, post = rest.split(end, 1)
            doc.write_text(pre + begin + "\n" + table + end + post)
    if bad:
        print("Table 1 parameters whose sign differs:", ", ".join(bad))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
