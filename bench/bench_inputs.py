"""Large inputs end to end (`make bench`): `station cg` on a 1M-row samples CSV and `station replay` on a
1M-sample recording, wall time per size, through the CLI entry point (reading, checking, analysing, printing).

Issue 14 item 13: `station cg` was quadratic (one least-squares fit per sample: 100k rows took 485 s, 1M rows gave
no answer); the local rates now come from prefix sums. The table also times the former per-sample loop on a small
size for comparison (it is kept as ``model.cg._local_rate_reference``, the tests' independent check).
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import time
from pathlib import Path

import numpy as np

from model.cg import _local_rate_reference, local_rate, rigid_tilt_high_low
from model.recording import OperatorEntries
from model.synthetic import TiltProfile, simulate_recording
from model.units import DEG
from model.vehicle import load_vehicle_toml
from station.cli import main as station

ROOT = Path(__file__).resolve().parents[1]
CG_ROWS = (10_000, 100_000, 1_000_000)
REPLAY_SAMPLES = (10_000, 100_000, 1_000_000)  # tilt samples in the recording, both tilted groups together
ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
    front_axle_capacity_kg=5500,
    axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
)


def _samples_csv(path: Path, n: int, seed: int = 1) -> None:
    """A tilt of `n` rows: 10% level, 45% up to 6 deg, 45% down, rigid-body loads (Z/T 0.65) with 30 N noise."""
    rng = np.random.default_rng(seed)
    n0, n1 = n // 10, (n - n // 10) // 2
    th = np.concatenate([np.zeros(n0), np.linspace(0.0, 6.0, n1), np.linspace(6.0, 0.0, n - n0 - n1)])
    d = np.array(["hold"] * n0 + ["up"] * n1 + ["down"] * (n - n0 - n1))
    hi, lo = rigid_tilt_high_low(th * DEG, 150_000.0, 0.52, 0.65)
    hi, lo = hi + rng.normal(0.0, 30.0, n), lo + rng.normal(0.0, 30.0, n)
    t = np.arange(n) * 0.01
    with path.open("w") as f:
        f.write("theta_deg,high,low,t_s,direction\n")
        for a, h, lw, tt, dd in zip(th, hi, lo, t, d, strict=True):
            f.write(f"{a:.5f},{h:.1f},{lw:.1f},{tt:.2f},{dd}\n")


def _run(argv: list[str]) -> tuple[float, int, str]:
    out = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        code = station(argv)
    return time.perf_counter() - t0, code, out.getvalue()


def bench_cg(d: Path) -> None:
    print("station cg SAMPLES.csv --track 1.8 --json (read + check + every Appendix A method, both passes)")
    print(f"{'rows':>10} {'file MB':>8} {'wall s':>8} {'us/row':>8}  Z m")
    for n in CG_ROWS:
        p = d / f"cg-{n}.csv"
        _samples_csv(p, n)
        dt, code, out = _run(["cg", str(p), "--track", "1.8", "--json"])
        z = out.split('"z_m": ')[1].split(",")[0] if code == 0 else f"exit {code}: {out[:80]}"
        print(f"{n:>10,} {p.stat().st_size / 1e6:>8.1f} {dt:>8.2f} {1e6 * dt / n:>8.2f}  {z}")
        p.unlink()
    rng = np.random.default_rng(2)
    for n in (2_000, 20_000):
        th = np.sort(rng.uniform(0.0, 6.0 * DEG, n))
        r = 0.52 * np.cos(th) - 0.65 * np.sin(th)
        t0 = time.perf_counter()
        local_rate(th, r, 0.75 * DEG, th)
        t_fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        _local_rate_reference(th, r, 0.75 * DEG, th)
        t_loop = time.perf_counter() - t0
        print(f"  local rate at {n:,} angles: prefix sums {t_fast * 1e3:.1f} ms, one fit per angle {t_loop:.2f} s")


def bench_replay(d: Path) -> None:
    print("\nstation replay RECORDING.json --mc 600 --json (read + check + CG + estimate + inversion + Monte Carlo)")
    print(f"{'samples':>10} {'file MB':>8} {'wall s':>8} {'us/sample':>9}  verdict")
    v = load_vehicle_toml(ROOT / "config" / "vehicles" / "test1.toml")
    for n in REPLAY_SAMPLES:
        base = TiltProfile()
        seconds = base.zero_s + 3 * base.hold_s + 2 * base.max_deg / base.rate_deg_s  # one group's tilt
        prof = TiltProfile(sample_hz=n / 2 / seconds)
        rec = simulate_recording(v, ENTRIES, profile=prof, seed=4)
        total = sum(len(g.tilt) for g in rec.groups if g.tilt is not None)
        p = d / f"rec-{n}.json"
        rec.save(p)
        dt, code, out = _run(["replay", str(p), "--mc", "600", "--json"])
        verdict = out.split('"verdict": ')[1].split(",")[0] if code == 0 else f"exit {code}: {out[:80]}"
        print(f"{total:>10,} {p.stat().st_size / 1e6:>8.1f} {dt:>8.2f} {1e6 * dt / total:>9.2f}  {verdict}")
        p.unlink()


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        bench_cg(d)
        bench_replay(d)


if __name__ == "__main__":
    main()
