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

from model.analysis import AnalysisOptions, _group_cg, analyse, invert_zs3, measured_slope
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


def _medians(fn: Callable[[], object], n: int) -> tuple[float, float]:
    """Median wall and CPU seconds of n calls after a warm-up call (the machine is shared: CPU is what the code
    costs, wall what a user waits)."""
    fn()
    walls, cpus = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


_FIRST_SOLVE = (
    "from pathlib import Path; from model.rollover import first_lift_many, solve_exact; "
    "from model.vehicle import load_vehicle_toml; v = load_vehicle_toml(Path(%r)); solve_exact(v); first_lift_many([v])"
)


def _first_solve_cpu(cache_dir: str | None, numba: bool = True) -> float:
    """CPU seconds of a new process that imports the model and solves once (exact and batch): numba's compile of
    the kernels into an empty cache (cache_dir), or their loading from the checkout's cache (None); numba=False:
    the same process without numba (the pure-Python formulation)."""
    import os
    import resource
    import subprocess
    import sys

    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    code = ("import sys; sys.modules['numba'] = None; " if not numba else "") + _FIRST_SOLVE % str(
        ROOT / "config" / "vehicles" / "test1.toml"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def compile_cost() -> None:
    """The compiled kernels' cost to a process: compile once per checkout, then load per process."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        cold = _first_solve_cpu(d)
    _first_solve_cpu(None)  # the checkout's cache, filled if it was not
    warm = _first_solve_cpu(None)
    plain = _first_solve_cpu(None, numba=False)
    print("| kernels (numba), new process: import, one exact solve, one batch | CPU |")
    print("|---|---:|")
    print(f"| empty cache: compile (once per checkout) | {cold:.1f} s |")
    print(f"| cache filled: import and load (every process that solves) | {warm:.2f} s |")
    print(f"| without numba (the pure-Python formulation) | {plain:.2f} s |")
    print()


def speed() -> None:
    t1 = _vehicle("test1")
    exact = _medians(lambda: solve_exact(t1), 30)
    inc = _medians(lambda: solve_incremental(t1, 0.1), 30)
    rng = np.random.default_rng(0)
    vs = [
        t1.with_values(ZS3=t1.ZS3 * (1 + 0.05 * rng.standard_normal()), T3=t1.T3 * (1 + 0.01 * rng.standard_normal()))
        for _ in range(1000)
    ]
    fold_set = _fold_set(200)
    no_lift = int(np.sum(~first_lift_many(vs).converged))
    no_lift_folds = int(np.sum(~first_lift_many(fold_set).converged))
    batch = _medians(lambda: first_lift_many(vs), 3)
    folds = _medians(lambda: first_lift_many(fold_set), 3)
    print("| solver (Test #1; arclength continuation, report conventions) | wall | CPU | target |")
    print("|---|---:|---:|---:|")
    print(f"| exact to instability, default step {DEFAULT_STEP_DEG:g} deg, median of 30 | {1e3 * exact[0]:.1f} ms "
          f"| {1e3 * exact[1]:.1f} ms | <= 5 ms |")  # fmt: skip
    print(f"| incremental, step 0.1 deg, median of 30 | {1e3 * inc[0]:.1f} ms | {1e3 * inc[1]:.1f} ms | - |")
    print(f"| batch first wheel lift, 1000 perturbed Test #1 ({no_lift} without a lift), median of 3 "
          f"| {1000 / batch[0]:.0f} vehicles/s | {1000 / batch[1]:.0f} vehicles/s | >= 5000 /s |")  # fmt: skip
    print(f"| batch first wheel lift, 200 perturbed fold regressions ({no_lift_folds} without a lift), median of 3 "
          f"| {200 / folds[0]:.0f} vehicles/s | {200 / folds[1]:.0f} vehicles/s | - |")  # fmt: skip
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
                meas[g] = (measured_slope(c).value, measured_slope(c).se)  # the station's two-pass slope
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
            meas[g] = (measured_slope(c).value, measured_slope(c).se)  # the station's two-pass slope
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
    walls, cpus = [], []
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        r = analyse(rec)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    lo, hi = r.interval_g
    what = f"CG, estimation, inversion, group consistency, Monte Carlo ({AnalysisOptions().mc_samples} draws), tornado"
    print("| whole analysis of one recording (Test #2, median of 5) | wall | CPU | target |")
    print("|---|---:|---:|---:|")
    print(f"| {what} | {statistics.median(walls):.2f} s | {statistics.median(cpus):.2f} s | <= 1 s |")
    print(
        f"(Test #2: threshold {r.threshold_g:.3f} g, 95% interval {lo:.3f}-{hi:.3f} g, "
        f"+/-{50 * (hi - lo) / r.threshold_g:.1f}%, against the report's +/-22%)"
    )
    print()


def main() -> None:
    speed()
    compile_cost()
    accuracy()
    scatter()
    analysis_speed()


if __name__ == "__main__":
    main()
