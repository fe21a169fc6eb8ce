"""The compiled kernels (model/kernel.py) against the pure-Python/numpy formulation they transcribe.

The reference is the same code with the kernel switched off (rollmodel.reference_only): the equations by
generic_equations, Newton, tangents and the batch march by numpy. Both must give the same numbers to 1e-9
relative on random vehicles, the fold regressions among them (their paths turn back through the fifth wheel's
lash), under the report's conventions and the legacy ones.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from model import kernel as k
from model import rollmodel as rm
from model import rollover
from model.rollover import RollResult, first_lift_many, kernel_constants, solve_exact
from model.vehicle import SCALAR_FIELDS, Vehicle, VehicleError, load_vehicle_toml

ROOT = Path(__file__).resolve().parents[1]
REL = 1e-9


def _base(name: str) -> Vehicle:
    if name.startswith("fold"):
        return load_vehicle_toml(ROOT / "tests" / "data" / f"fold-lash-{name[-1]}.toml")
    if name == "corner":  # the vehicle of a simulated inspection of test1: corners of the laws at the trailer lift
        return load_vehicle_toml(ROOT / "tests" / "data" / "corner-sim-test1.toml")
    return load_vehicle_toml(ROOT / "config" / "vehicles" / f"{name}.toml")


def _random(base: Vehicle, n: int, spread: float, seed: int) -> list[Vehicle]:
    """base with every scalar input perturbed independently by up to +/-spread (valid vehicles only)."""
    rng = np.random.default_rng(seed)
    out: list[Vehicle] = []
    while len(out) < n:
        ch: dict[str, object] = {f: getattr(base, f) * (1 + spread * rng.uniform(-1, 1)) for f in SCALAR_FIELDS}
        ch.update(NA2=base.NA2, NA3=base.NA3)
        try:
            out.append(base.with_values(**ch))
        except VehicleError:
            continue
    return out


def _vehicles() -> list[Vehicle]:
    names = ("test1", "test2", "fold-a", "fold-b")
    vs = [_base(n) for n in names]
    for j, n in enumerate(names):
        vs += _random(_base(n), 3, 0.03 if n.startswith("fold") else 0.15, seed=j)
    return vs


def _close(a: float, b: float, scale: float = 1e-9) -> bool:
    return abs(a - b) <= REL * max(abs(b), scale)


def _same_result(a: RollResult, b: RollResult) -> None:
    assert len(a.path) == len(b.path)
    for pa, pb in zip(a.path, b.path, strict=True):
        assert pa.event == pb.event
        assert _close(pa.ay_g, pb.ay_g)
        assert _close(pa.trailer_roll_rad, pb.trailer_roll_rad)
        for x, y in zip(pa.sprung_roll_rad + pa.unsprung_roll_rad, pb.sprung_roll_rad + pb.unsprung_roll_rad,
                        strict=True):  # fmt: skip
            assert _close(x, y)
        for x, y in zip(pa.inside_load_n + pa.outside_load_n, pb.inside_load_n + pb.outside_load_n, strict=True):
            assert _close(x, y, scale=1.0)  # N
    assert [w.axle for w in a.lifts] == [w.axle for w in b.lifts]
    for wa, wb in zip(a.lifts, b.lifts, strict=True):
        assert _close(wa.ay_g, wb.ay_g) and _close(wa.trailer_roll_rad, wb.trailer_roll_rad)
    assert (a.unstable is None) == (b.unstable is None)
    if a.unstable is not None and b.unstable is not None:
        assert a.unstable.axles == b.unstable.axles and a.unstable.reason == b.unstable.reason
        assert _close(a.unstable.ay_g, b.unstable.ay_g)


def test_kernel_is_in_use() -> None:
    assert rm.kernel() is k
    with rm.reference_only():
        assert rm.kernel() is None
        assert rm.ScalarSystem(rm.model_arrays([_base("test1")]))._kp is None
    assert rm.ScalarSystem(rm.model_arrays([_base("test1")]))._kp is not None


def test_kernels_that_cannot_run_here_leave_the_reference_with_a_warning(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def broken(*_args: object) -> float:
        raise RuntimeError("LLVM ERROR: cannot select")  # numba that imports but cannot compile or load here

    monkeypatch.setattr(rm, "_KERNEL", None)
    monkeypatch.setattr(k, "orientation", broken)
    assert rm.kernel() is None
    assert "reference formulation is used" in caplog.text and "LLVM ERROR" in caplog.text
    res = solve_exact(_base("test1"))
    with rm.reference_only():
        ref = solve_exact(_base("test1"))
    assert res.lifts and _close(res.lifts[0].ay_g, ref.lifts[0].ay_g)


def test_equations_agree_with_generic_equations() -> None:
    rng = np.random.default_rng(5)
    for v in _vehicles():
        for conv in ("report", "legacy"):
            P = rm.model_arrays([v], conv)
            fast = rm.ScalarSystem(P)
            with rm.reference_only():
                ref = rm.ScalarSystem(P)
            z0, ok = ref.newton(np.zeros(rm.N_Z), rm.PATH_UNKNOWNS)
            assert ok
            for _ in range(6):
                z = z0 + rng.normal(scale=0.02, size=rm.N_Z)  # tyres lift, springs change segment, joints slip
                G, J = fast.residual_jacobian(z)
                Gr, Jr = ref.residual_jacobian(z)
                assert np.allclose(G, Gr, rtol=1e-12, atol=1e-12 * fast.scale)
                assert np.allclose(J, Jr, rtol=1e-12, atol=1e-12 * float(np.abs(Jr).max()))
                assert np.allclose(fast.residual(z), Gr, rtol=1e-12, atol=1e-12 * fast.scale)


def test_bordered_solve_and_determinant_sign() -> None:
    rng = np.random.default_rng(7)
    sysm = rm.ScalarSystem(rm.model_arrays([_base("fold-a")]))
    z0, _ = sysm.newton(np.zeros(rm.N_Z), rm.PATH_UNKNOWNS)
    checked = 0
    for _ in range(40):
        _, J = sysm.residual_jacobian(z0 + rng.normal(scale=0.01, size=rm.N_Z))
        A = np.vstack([J, rng.normal(size=rm.N_Z)])
        b = rng.normal(size=rm.N_Z)
        x, ok, sign = k.solve_bordered(A, b)
        try:
            ref = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            assert not ok
            continue
        assert ok
        assert np.allclose(x, ref, rtol=1e-9, atol=1e-9 * float(np.abs(ref).max()))
        assert sign == np.sign(np.linalg.det(A))
        checked += 1
    assert checked > 20


@pytest.mark.parametrize("conv", ["report", "legacy"])
def test_exact_solver_agrees_with_reference(conv: str) -> None:
    for v in _vehicles():
        for step in (0.5, 0.2):
            fast = solve_exact(v, step, conventions=conv)
            with rm.reference_only():
                ref = solve_exact(v, step, conventions=conv)
            _same_result(fast, ref)


@pytest.mark.parametrize("conv", ["report", "legacy"])
def test_batch_agrees_with_reference(conv: str, monkeypatch: pytest.MonkeyPatch) -> None:
    vs = _random(_base("test1"), 40, 0.15, seed=11) + _random(_base("test2"), 30, 0.15, seed=12)
    vs += _random(_base("fold-a"), 15, 0.03, seed=13) + _random(_base("fold-b"), 15, 0.03, seed=14)
    vs += [_base(n) for n in ("test1", "test2", "fold-a", "fold-b", "corner")]
    # the Monte Carlo of a simulated inspection: paths that turn a corner of the laws (the fifth wheel reaching its
    # separation moment, a spring changing segment), end at the trailer's lift, or meet an axle with no tyre on the
    # ground inside a corrector (a least-squares step); the compiled march used to leave all of them to the reference
    vs += _random(_base("corner"), 40, 0.02, seed=15)
    # a lift the batch does not place within its step (report: the second, legacy: the first): the single-vehicle
    # continuation finishes it in both
    vs += _random(_base("fold-a"), 8, 0.03, seed=17)[-1:] + _random(_base("fold-b"), 8, 0.03, seed=19)[-1:]
    fast = first_lift_many(vs, conventions=conv)
    seen: dict[str, int] = {"turned": 0, "lift at the end": 0, "least squares": 0, "single vehicle": 0}
    turn, at_end, solve_each, single = (
        rollover._batch_turn,
        rollover._lift_at_end,
        rm.solve_each,
        rollover._scalar_first_lift,
    )

    def turn_spy(*args: Any) -> Any:
        res = turn(*args)
        seen["turned"] += int(res[0].sum())
        return res

    def at_end_spy(*args: Any) -> Any:
        res = at_end(*args)
        seen["lift at the end"] += res[0].size
        return res

    def solve_spy(A: np.ndarray, b: np.ndarray) -> np.ndarray:
        try:
            np.linalg.solve(A, b[:, :, None])
        except np.linalg.LinAlgError:
            seen["least squares"] += 1  # a singular matrix among them: solve_each takes its least-squares step
        return solve_each(A, b)

    def single_spy(*args: Any) -> Any:
        seen["single vehicle"] += 1
        return single(*args)

    monkeypatch.setattr(rollover, "_batch_turn", turn_spy)
    monkeypatch.setattr(rollover, "_lift_at_end", at_end_spy)
    monkeypatch.setattr(rm, "solve_each", solve_spy)
    monkeypatch.setattr(rollover, "_scalar_first_lift", single_spy)
    with rm.reference_only():
        ref = first_lift_many(vs, conventions=conv)
    monkeypatch.undo()
    assert seen["turned"] > 0 and seen["lift at the end"] > 0 and seen["single vehicle"] > 0, seen
    if conv == "report":
        assert seen["least squares"] > 0, seen
    assert np.array_equal(fast.converged, ref.converged)
    assert np.array_equal(fast.axle, ref.axle)
    ok = ref.converged
    assert ok.sum() > 90
    assert np.allclose(fast.ay_g[ok], ref.ay_g[ok], rtol=REL, atol=0.0)
    assert np.allclose(fast.trailer_roll_rad[ok], ref.trailer_roll_rad[ok], rtol=REL, atol=0.0)
    # the kernel finished them itself, corners and least-squares steps included, but for the lift the single-vehicle
    # continuation finishes (as in the reference); none went to the numpy march
    prm, dp, fp = k.pack(rm.model_arrays(vs, conv))
    _, status = k.first_lift_batch(prm, dp, fp, np.radians(0.5), np.radians(20.0), 720, kernel_constants())
    assert np.sum(status == k.SCALAR) >= 1
    assert np.all((status == k.DONE) | (status == k.SCALAR))
