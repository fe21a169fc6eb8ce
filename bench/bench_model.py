"""Roll model and analysis benchmarks (issues: static roll model; measurement to verdict).

Prints: solver speed (exact to instability, incremental at 0.1 deg, batch throughput); the CG accuracy benchmark
(rigid vs model-consistent CG over roll compliance 0-8 deg/g with load noise, tilt offset and lag, and the threshold
error each leads to); the Table A2 scatter study (one trailer behind four tractors with different rear suspensions);
and the time of a whole analysis of one recording, Monte Carlo included.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from model.analysis import AnalysisOptions, _group_cg, analyse, invert_zs3
from model.recording import OperatorEntries
from model.rollover import DEFAULT_STEP_DEG, first_lift_many, solve_exact, solve_incremental
from model.suspensions import load_suspension_catalog
from model.synthetic import SensorErrors, roll_gradient_deg_per_g, simulate_recording
from model.units import DEG
from model.vehicle import Vehicle, load_vehicle_toml

ROOT = Path(__file__).resolve().parents[1]
THETAS = np.linspace(0.5, 6.0, 8) * DEG
ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
    front_axle_capacity_kg=5500,
    axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
)
REALISTIC = SensorErrors(load_noise_fs=0.0005, tilt_offset_deg=0.2, tilt_lag_s=1.2)  # 0.3 deg at 0.25 deg/s


def _median_ms(fn: Callable[[], object], n: int) -> float:
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _vehicle(name: str) -> Vehicle:
    return load_vehicle_toml(ROOT / "config" / "vehicles" / f"{name}.toml")


def _fold_set(n: int) -> list[Vehicle]:
    """The two fold regressions (tests/data) with every input perturbed by up to +/-3%: paths with folds."""
    from model.vehicle import SCALAR_FIELDS, VehicleError

    bases = [load_vehicle_toml(ROOT / "tests" / "data" / f"fold-lash-{k}.toml") for k in "ab"]
    rng = np.random.default_rng(1)
    out: list[Vehicle] = []
    while len(out) < n:
        b = bases[len(out) % 2]
        ch: dict[str, object] = {f: getattr(b, f) * (1 + 0.03 * rng.uniform(-1, 1)) for f in SCALAR_FIELDS}
        ch.update(NA2=b.NA2, NA3=b.NA3)
        try:
            out.append(b.with_values(**ch))
        except VehicleError:
            continue
    return out


def _rate(vs: list[Vehicle]) -> tuple[float, int]:
    """Vehicles per second through the batch solver, and how many of them it found no wheel lift for."""
    t0 = time.perf_counter()
    lift = first_lift_many(vs)
    return len(vs) / (time.perf_counter() - t0), int(np.sum(~lift.converged))


def speed() -> None:
    t1 = _vehicle("test1")
    exact = _median_ms(lambda: solve_exact(t1), 30)
    inc = _median_ms(lambda: solve_incremental(t1, 0.1), 30)
    rng = np.random.default_rng(0)
    vs = [
        t1.with_values(ZS3=t1.ZS3 * (1 + 0.05 * rng.standard_normal()), T3=t1.T3 * (1 + 0.01 * rng.standard_normal()))
        for _ in range(1000)
    ]
    rate, no_lift = _rate(vs)
    folds, no_lift_folds = _rate(_fold_set(200))
    print("| solver (Test #1; arclength continuation, report conventions) | measured | target |")
    print("|---|---:|---:|")
    print(f"| exact to instability, default step {DEFAULT_STEP_DEG:g} deg, median | {exact:.1f} ms | <= 5 ms |")
    print(f"| incremental, step 0.1 deg, median | {inc:.1f} ms | - |")
    print(f"| batch first wheel lift, 1000 perturbed Test #1 ({no_lift} without a lift) | {rate:.0f} vehicles/s "
          "| >= 5000 /s |")  # fmt: skip
    print(f"| batch first wheel lift, 200 perturbed fold regressions ({no_lift_folds} without a lift) "
          f"| {folds:.0f} vehicles/s | - |")  # fmt: skip
    print()


def _soften(v: Vehicle, k: float) -> Vehicle:
    """The vehicle with tyres and springs k times stiffer (k > 1) or softer (k < 1)."""
    return v.with_values(
        KT11=v.KT11 * k,
        KT21=v.KT21 * k,
        KT31=v.KT31 * k,
        spring1=v.spring1.stiffened(k),
        spring2=v.spring2.stiffened(k),
        spring3=v.spring3.stiffened(k),
    )


def _rigid_zs3(v: Vehicle, z_app: float) -> float:
    """The report's way: the trailer group's apparent height taken as the sprung-mass CG (axle mass removed)."""
    return (z_app * v.WAXL3 - v.R3 * v.WU3) / (v.WAXL3 - v.WU3)


def accuracy() -> None:
    print(
        "CG accuracy: simulated tilts, load noise 0.05% FS, tilt offset 0.2 deg, lag 0.3 deg; vehicle known except ZS3"
    )
    print(
        "| vehicle | roll gradient deg/g | true ZS3 m | rigid CG err | model-consistent CG err "
        "| threshold err (rigid CG) | threshold err (model-consistent) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    worst_cg = worst_thr = 0.0
    for name in ("test1", "test2"):
        base = _vehicle(name)
        for k in (100.0, 4.0, 2.0, 1.5, 1.2, 1.0):
            truth = _soften(base, k)
            grad = roll_gradient_deg_per_g(truth)
            if grad > 8.5:
                continue
            rec = simulate_recording(truth, ENTRIES, errors=REALISTIC, seed=int(k * 10))
            meas = {}
            z_app = None
            for g in ("tractor_rear", "trailer"):
                group = rec.group(g)
                assert group is not None
                c = _group_cg(rec, group, AnalysisOptions())
                meas[g] = (c.best.z_over_t, c.best.stderr_z_over_t)
                if g == "trailer":
                    z_app = c.best.z_m
            assert z_app is not None
            z_rigid = _rigid_zs3(truth, z_app)
            inv = invert_zs3(truth.with_values(ZS3=z_rigid), meas, THETAS)
            a = first_lift_many([truth, truth.with_values(ZS3=z_rigid), truth.with_values(ZS3=inv.zs3)]).ay_g
            e_rigid = z_rigid / truth.ZS3 - 1
            e_model = inv.zs3 / truth.ZS3 - 1
            t_rigid = a[1] / a[0] - 1
            t_model = a[2] / a[0] - 1
            worst_cg = max(worst_cg, abs(e_model))
            worst_thr = max(worst_thr, abs(t_model))
            print(
                f"| {name} x{k:g} stiffness | {grad:.2f} | {truth.ZS3:.3f} | {100 * e_rigid:+.1f}% "
                f"| {100 * e_model:+.2f}% | "
                f"{100 * t_rigid:+.1f}% | {100 * t_model:+.2f}% |"
            )
    print(
        f"worst model-consistent CG error {100 * worst_cg:.2f}% (target 2%), "
        f"threshold {100 * worst_thr:.2f}% (target 3%)"
    )
    print()


def scatter() -> None:
    """Report Table A2: the same trailer and load behind tractors with four rear suspensions."""
    cat = load_suspension_catalog()
    base = _vehicle("test2")
    ids = ("international-air", "neway-air", "hendrickson-rt", "international-4spring")
    rigid, model, thr_rigid, thr_model = [], [], [], []
    print("Scatter study (Table A2): Test #2 trailer and load behind four tractors")
    print(
        "| tractor rear suspension | rigid ZS3 m | model-consistent ZS3 m "
        "| threshold, rigid CG g | threshold, model-consistent g |"
    )
    print("|---|---:|---:|---:|---:|")
    for sid in ids:
        e = cat.get(sid)
        truth = base.with_values(
            spring2=e.spring_table("tractor_rear", 9072.0),
            S2=e.spring_spacing_m("tractor_rear", "wide") / 2,
            KRS2=e.aux_roll_stiffness("tractor_rear") * base.NA2,
        )
        rec = simulate_recording(truth, ENTRIES, errors=REALISTIC, seed=len(sid))
        meas = {}
        z_app = 0.0
        for g in ("tractor_rear", "trailer"):
            group = rec.group(g)
            assert group is not None
            c = _group_cg(rec, group, AnalysisOptions())
            meas[g] = (c.best.z_over_t, c.best.stderr_z_over_t)
            if g == "trailer":
                z_app = c.best.z_m
        zr = _rigid_zs3(truth, z_app)
        inv = invert_zs3(truth.with_values(ZS3=zr), meas, THETAS)
        a = first_lift_many([truth.with_values(ZS3=zr), truth.with_values(ZS3=inv.zs3)]).ay_g
        rigid.append(zr)
        model.append(inv.zs3)
        thr_rigid.append(a[0])
        thr_model.append(a[1])
        print(f"| {sid} | {zr:.3f} | {inv.zs3:.3f} | {a[0]:.3f} | {a[1]:.3f} |")

    def spread(x: list[float]) -> float:
        return 100 * (max(x) - min(x)) / statistics.mean(x)

    print(
        f"spread (max-min)/mean of ZS3: rigid {spread(rigid):.1f}%, model-consistent {spread(model):.2f}% "
        f"(true ZS3 {base.ZS3:.3f} m for all four; the report found 15-21% for loaded trailers)"
    )
    print()


def analysis_speed() -> None:
    truth = _vehicle("test2")
    rec = simulate_recording(truth, ENTRIES, errors=REALISTIC, seed=11)
    t0 = time.perf_counter()
    r = analyse(rec)
    dt = time.perf_counter() - t0
    lo, hi = r.interval_g
    print("| whole analysis of one recording | measured | target |")
    print("|---|---:|---:|")
    print(f"| CG, estimation, inversion, Monte Carlo ({AnalysisOptions().mc_samples} draws) | {dt:.2f} s | < 2 s |")
    print(
        f"(Test #2: threshold {r.threshold_g:.3f} g, 95% interval {lo:.3f}-{hi:.3f} g, "
        f"+/-{50 * (hi - lo) / r.threshold_g:.1f}%, against the report's +/-22%)"
    )
    print()


def main() -> None:
    speed()
    accuracy()
    scatter()
    analysis_speed()


if __name__ == "__main__":
    main()
