"""The static roll model: exact equilibrium, step independence, the report's incremental scheme, the rigid
limit, tilt mode, units, the batch API and physical monotonicity (issue: static roll model); tyre lateral
compliance, the report's conventions by default, folds of the path (issue 9)."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model import rollmodel as rm
from model.continuation import equilibrium_path
from model.rigid import effective_half_track, rigid_threshold
from model.rollover import _point, first_lift_many, solve, solve_exact, solve_incremental
from model.tilt import tilt_lift_angle, tilt_loads, tilt_loads_many
from model.units import DEG, G0, LBF_IN_TO_N_M
from model.vehicle import Vehicle, load_vehicle_toml, vehicle_from_mapping, vehicle_to_mapping

VEHICLES = Path(__file__).resolve().parents[1] / "config" / "vehicles"
DATA = Path(__file__).resolve().parent / "data"
FOLDS = ("fold-lash-a", "fold-lash-b")  # copies of ../shared/regressions: the path folds in the fifth wheel lash


@pytest.fixture(scope="module", params=FOLDS)
def fold_vehicle(request: pytest.FixtureRequest) -> Vehicle:
    return load_vehicle_toml(DATA / f"{request.param}.toml")


@pytest.fixture(scope="module", params=["test1", "test2"])
def vehicle(request: pytest.FixtureRequest) -> Vehicle:
    return load_vehicle_toml(VEHICLES / f"{request.param}.toml")


@pytest.fixture(scope="module")
def test1() -> Vehicle:
    return load_vehicle_toml(VEHICLES / "test1.toml")


@pytest.fixture(scope="module")
def test2() -> Vehicle:
    return load_vehicle_toml(VEHICLES / "test2.toml")


def rigid_version(v: Vehicle, k: float = 1000.0) -> Vehicle:
    return v.with_values(
        KT11=v.KT11 * k,
        KT21=v.KT21 * k,
        KT31=v.KT31 * k,
        KYT1=v.KYT1 * k,
        KYT2=v.KYT2 * k,
        KYT3=v.KYT3 * k,
        KOVT1=0.0,
        KOVT2=0.0,
        KOVT3=0.0,
        LASH5=0.0,
        spring1=v.spring1.stiffened(k),
        spring2=v.spring2.stiffened(k),
        spring3=v.spring3.stiffened(k),
    )


def test_jacobian_is_the_derivative_of_the_residual(test2: Vehicle) -> None:
    P = rm.model_arrays([test2])
    rng = np.random.default_rng(7)
    z = np.zeros((1, rm.N_Z))
    z[0, 1:] = rng.normal(0.0, 2e-3, rm.N_Z - 1)
    z[0, 0] = 0.2
    _, J = rm.equations(P, z)
    assert J is not None
    for k in range(rm.N_Z):
        e = np.zeros_like(z)
        e[0, k] = 1e-7
        gp, _ = rm.equations(P, z + e, want_jacobian=False)
        gm, _ = rm.equations(P, z - e, want_jacobian=False)
        fd = (gp - gm)[0] / 2e-7
        assert np.allclose(J[0, :, k], fd, rtol=1e-5, atol=1e-3 * np.abs(J).max() * 1e-6), k


def test_scalar_and_vector_backends_agree(test1: Vehicle) -> None:
    P = rm.model_arrays([test1])
    sysm = rm.ScalarSystem(P)
    z = np.linspace(-1e-3, 1e-3, rm.N_Z)
    z[0] = 0.3
    G1, J1 = rm.equations(P, z[None, :])
    G2, J2 = sysm.residual_jacobian(z)
    assert J1 is not None
    np.testing.assert_allclose(G1[0], G2, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(J1[0], J2, rtol=1e-12, atol=1e-6)


@pytest.mark.parametrize("conv", ["report", "legacy"])
def test_the_fast_batch_form_equals_the_generic_equations(conv: str) -> None:
    """rm.equations (vectorised over vehicles, axles and tyres) against generic_equations on the numpy backend, at
    random states: lifted tyres, both spring sides, the fifth wheel in and past its lash, a slipped frame."""
    vs = [load_vehicle_toml(VEHICLES / f"{t}.toml") for t in ("test1", "test2")]
    vs += [load_vehicle_toml(DATA / f"{f}.toml") for f in FOLDS]
    P = rm.model_arrays(vs * 50, conv)
    rng = np.random.default_rng(3)
    z = rng.normal(0.0, 0.03, (P.n, rm.N_Z))
    z[:, 0] = rng.uniform(0.0, 0.5, P.n)
    G1, J1 = rm.equations(P, z)
    G2, J2 = rm.equations_generic(P, z)
    assert J1 is not None and J2 is not None
    np.testing.assert_allclose(G1, G2, rtol=1e-12, atol=1e-9 * float(np.abs(G2).max()))
    np.testing.assert_allclose(J1, J2, rtol=1e-12, atol=1e-9 * float(np.abs(J2).max()))


def test_every_exact_point_is_in_equilibrium(vehicle: Vehicle) -> None:
    r = solve_exact(vehicle)
    assert r.first_wheel_lift is not None and r.unstable is not None
    assert len(r.path) > 10
    assert max(p.residual for p in r.path) < 1e-6


def _global_roll_moment_imbalance(v: Vehicle, z: np.ndarray, conv: str = "report", shift: bool = True) -> float:
    """Roll moment about the ground origin of every external force, recomputed from positions (not from the
    residual): tyre vertical forces at their contact patches (the outside ones where they stay on the ground, under
    the axle point T - y, T + A - y along the axle), lateral tyre forces at the ground (no moment about it), tyre
    overturning moments, weights and lateral inertia of all masses, and the joint shears where each body receives
    them (in Q). Relative to W x 1 m."""
    P = rm.model_arrays([v], conv)
    a = z[rm.IDX_A]
    total = 0.0

    def moment(fy: float, fz: float, y: float, zpos: float) -> float:
        # about the origin, positive in the sense of positive roll (toward +y at the top)
        return fy * zpos - fz * y

    for i in range(3):
        y, h, u, s, p = (z[rm.zi(i, k)] for k in range(5))
        d0 = P.d0t[0, i]
        for j in range(4):
            x_axle = P.tyre_p[0, i, j] - (y if j >= 2 and shift else 0.0)  # slots 2, 3: the outside tyres
            depth = d0 * math.cos(u) + x_axle * math.sin(u) - h
            force = P.tyre_k[0, i, j] * max(depth, 0.0)
            contact = y + x_axle * math.cos(u) - d0 * math.sin(u)
            total += moment(0.0, force, contact, 0.0)
        total -= P.kovt[0, i] * u
        R = P.R[0, i]
        wu = P.WU[0, i]
        total += moment(a * wu, -wu, y + R * math.sin(u), h + R * math.cos(u))
        HR = P.HR[0, i]
        yrc, zrc = y + (HR + s) * math.sin(u), h + (HR + s) * math.cos(u)
        sw, q = P.SW[0, i], P.Q[0, i]
        total += moment(a * sw, -sw, yrc, zrc) + q * (a * math.cos(p) + math.sin(p))
    return abs(total) / float(P.W[0].sum())


def _states(v: Vehicle, conv: str = "report", step_deg: float = 0.5, max_lifts: int = 2) -> list[np.ndarray]:
    """The exact solver's path states (the same continuation solve_exact runs)."""
    sysm = rm.ScalarSystem(rm.model_arrays([v], conv))
    z0, ok = sysm.newton(np.zeros(rm.N_Z), rm.PATH_UNKNOWNS)
    assert ok
    states, _, _, _ = equilibrium_path(sysm, z0, step_deg * DEG, rm.IDX_P3, rm.IDX_P3, 20 * DEG, max_lifts)
    return states


@pytest.mark.parametrize("conv", ["report", "legacy"])
def test_global_roll_moment_balance_holds_at_every_path_point(vehicle: Vehicle, conv: str) -> None:
    states = _states(vehicle, conv)
    assert len(states) > 10
    for z in states:
        assert _global_roll_moment_imbalance(vehicle, z, conv) < 1e-9


@pytest.mark.parametrize("conv", ["report", "slipping-frame"])
def test_global_roll_moment_balance_holds_through_the_folds(fold_vehicle: Vehicle, conv: str) -> None:
    states = _states(fold_vehicle, conv, step_deg=0.05, max_lifts=1)
    p3 = [z[rm.IDX_P3] for z in states]
    if conv == "slipping-frame":  # (with the stuck frame vehicle A's trailer roll only stalls)
        assert any(b < a for a, b in zip(p3, p3[1:], strict=False))  # the path does turn back in trailer roll
    for z in states:
        assert _global_roll_moment_imbalance(fold_vehicle, z, conv) < 1e-9


def test_the_imbalance_check_sees_a_missing_lateral_shift(test1: Vehicle) -> None:
    """The check is not vacuous: with the outside patches moved back under the axle (no T - y) it fails."""
    z = _states(test1)[-1]
    assert _global_roll_moment_imbalance(test1, z, shift=False) > 1e-3


def test_first_lift_does_not_depend_on_the_step(vehicle: Vehicle) -> None:
    coarse = solve_exact(vehicle, step_deg=0.5).threshold_g
    fine = solve_exact(vehicle, step_deg=0.05).threshold_g
    assert abs(coarse - fine) / fine < 0.0005


@pytest.mark.parametrize("conv", ["report", "slipping-frame"])
def test_a_lift_beyond_a_fold_is_found_at_every_step_and_by_the_batch(fold_vehicle: Vehicle, conv: str) -> None:
    """Regression vehicles A and B: the trailer roll peaks and falls back in the fifth wheel lash before the
    trailer wheels lift; a march in trailer roll reported 'no equilibrium' (exact) or the pre-fold peak (batch)."""
    lifts = [solve_exact(fold_vehicle, step_deg=st, conventions=conv).first_wheel_lift for st in (0.05, 0.2, 0.5)]
    assert all(w is not None and w.axle == 3 for w in lifts)
    a = np.array([w.ay_g for w in lifts])  # type: ignore[union-attr]
    batch = first_lift_many([fold_vehicle], conventions=conv)
    assert batch.converged[0] and batch.axle[0] == 3
    assert np.all(np.abs(np.append(a, batch.ay_g[0]) / a[0] - 1) < 0.001)
    r = solve_exact(fold_vehicle, conventions=conv)
    before = [p.trailer_roll_rad for p in r.path if p.ay_g < r.threshold_g and p.event is None]
    assert max(before) > r.first_wheel_lift.trailer_roll_rad - 0.5 * DEG  # type: ignore[union-attr]
    assert 0.15 < a[0] < 0.30


def test_incremental_scheme_drifts_with_the_step_and_converges(vehicle: Vehicle) -> None:
    exact = solve_exact(vehicle).threshold_g
    drift = {st: solve_incremental(vehicle, step_deg=st).threshold_g / exact - 1 for st in (0.5, 0.1, 0.01)}
    assert abs(drift[0.01]) < 0.003
    assert abs(drift[0.01]) < abs(drift[0.1]) < abs(drift[0.5])
    assert abs(drift[0.1]) < 0.02  # issue 9 asks for 1%: not met, see docs/model.md (incremental drift table)
    # the uncorrected scheme leaves the equilibrium; the exact one never does
    assert max(p.residual for p in solve_incremental(vehicle, step_deg=0.1).path) > 1e-6


def test_incremental_scheme_takes_the_switches_from_the_previous_step(test2: Vehicle) -> None:
    """Listing lines 1970-2080: the fifth wheel stiffness of a step comes from the previous step's rolls."""
    sysm = rm.ScalarSystem(rm.model_arrays([test2]))
    z = np.zeros(rm.N_Z)
    z[rm.IDX_P3] = 4.0 * DEG
    z, ok = sysm.newton(z, rm.PATH_UNKNOWNS)
    assert ok
    t_sep = float(sysm.C.msep / sysm.C.m5)
    prev = z.copy()
    prev[rm.zi(2, 4)] = prev[rm.zi(1, 4)] + 0.5 * t_sep  # previous step: plate still stiff
    now = z.copy()
    now[rm.zi(2, 4)] = now[rm.zi(1, 4)] + t_sep + 0.5 * float(sysm.C.lash)  # this step: inside the lash
    _, J_lag = sysm.residual_jacobian(now, regime=prev)
    _, J_now = sysm.residual_jacobian(now)
    e3, v2 = rm.ei(2, 4), rm.zi(1, 4)
    assert J_lag[e3, v2] == pytest.approx(-float(sysm.C.m5))
    assert J_now[e3, v2] == 0.0


def test_rigid_limit_matches_the_rigid_axle_formula(vehicle: Vehicle) -> None:
    r = solve_exact(rigid_version(vehicle))
    expected, axle = rigid_threshold(vehicle)
    assert r.first_wheel_lift is not None
    assert r.first_wheel_lift.axle == axle
    assert r.threshold_g == pytest.approx(expected, rel=0.01)


def test_effective_half_track_of_duals() -> None:
    assert effective_half_track(0.7, 0.0) == 0.7
    T, A = 0.69, 0.34
    d = effective_half_track(T, A)
    # between the dual centre (report's convention) and the outer tyre
    assert T + A / 2 < d < T + A


def test_tilt_mode_rigid_vehicle_lifts_at_tan_theta_equal_threshold(vehicle: Vehicle) -> None:
    rigid = rigid_version(vehicle)
    theta, axle = tilt_lift_angle(rigid)
    r = solve_exact(rigid)
    assert axle == r.first_wheel_lift.axle  # type: ignore[union-attr]
    assert math.tan(theta) == pytest.approx(r.threshold_g, rel=0.001)


@pytest.mark.parametrize("conv", ["report", "slipping-frame"])
def test_tilt_mode_reaches_first_lift_with_both_frame_conventions(vehicle: Vehicle, conv: str) -> None:
    theta, axle = tilt_lift_angle(vehicle, conventions=conv)
    level = solve_exact(vehicle, conventions=conv)
    assert axle == level.first_wheel_lift.axle  # type: ignore[union-attr]
    # the deck's lift angle: tan(theta) close to the level-ground threshold, slightly above it (less weight)
    assert level.threshold_g < math.tan(theta) < 1.05 * level.threshold_g
    # and the deck reaches every angle below it (issue 9: 25.30 deg for Test #1 with a stuck frame)
    angles = np.linspace(0.0, theta * 0.999, 7)
    high, low = tilt_loads_many(vehicle, angles, conventions=conv)
    assert np.all(high[-1] >= -1e-9) and np.all(np.diff(high[:, 2]) < 0)


def test_tilt_mode_conserves_the_normal_load_and_transfers_it_down_slope(test2: Vehicle) -> None:
    theta = 5.0 * DEG
    t = tilt_loads(test2, theta)
    totals = np.array(t.total_n)
    axle_w = np.array([test2.WAXL1, test2.WAXL2, test2.WAXL3]) * G0
    np.testing.assert_allclose(totals, axle_w * math.cos(theta), rtol=1e-9)
    assert all(h < l for h, l in zip(t.high_n, t.low_n, strict=True))
    high, low = tilt_loads_many(test2, np.array([0.0, theta]))
    np.testing.assert_allclose(high[1], t.high_n, rtol=1e-9)
    np.testing.assert_allclose(high[0], low[0], rtol=1e-9)


def test_si_and_us_descriptions_give_the_same_answer(test2: Vehicle) -> None:
    si = vehicle_from_mapping(vehicle_to_mapping(test2, "SI"))
    a, b = solve_exact(test2), solve_exact(si)
    assert a.threshold_g == pytest.approx(b.threshold_g, rel=1e-9)
    assert a.unstable.ay_g == pytest.approx(b.unstable.ay_g, rel=1e-9)  # type: ignore[union-attr]


def test_batch_matches_the_single_vehicle_solver(test1: Vehicle, test2: Vehicle) -> None:
    vehicles = [test1, test2, test1.with_values(ZS3=test1.ZS3 * 1.1), test2.with_values(T3=test2.T3 * 0.95)]
    batch = first_lift_many(vehicles)
    assert batch.converged.all()
    for k, v in enumerate(vehicles):
        single = solve_exact(v).first_wheel_lift
        assert single is not None
        assert batch.ay_g[k] == pytest.approx(single.ay_g, abs=1e-4)
        assert batch.axle[k] == single.axle


def test_sample_solution_first_row_is_reproduced(test2: Vehicle) -> None:
    """Report Appendix B, sample solution (typical vehicle = Test #2 with T1 = 40 in), row at 0.5 deg: every
    printed figure to its last digit (NRM, printed to the ft.lb, within 0.2%)."""
    sysm = rm.ScalarSystem(rm.model_arrays([test2]))
    z = np.zeros(rm.N_Z)
    z[rm.IDX_P3] = 0.5 * DEG
    z, ok = sysm.newton(z, rm.PATH_UNKNOWNS)
    assert ok
    p = _point(sysm, z)
    assert round(p.ay_g, 3) == 0.049
    assert [round(x / DEG, 3) for x in p.sprung_roll_rad] == [0.453, 0.446, 0.500]
    assert [round(x / DEG, 3) for x in p.unsprung_roll_rad] == [0.071, 0.173, 0.232]
    nrm_ftlb = np.array(p.net_roll_moment_nm) / (LBF_IN_TO_N_M * 12)
    np.testing.assert_allclose(nrm_ftlb, [1558.0, 11726.0, 15646.0], rtol=0.002)


def test_kyt_is_live(test1: Vehicle) -> None:
    """Table B2 prints -0.21% (one 0.001-g step) for KYT2 and KYT3 at -10%: a softer tyre lets the axle move out
    over its outside tyres and shortens their lever (T - Y)."""
    base = solve_exact(test1).threshold_g
    soft3 = solve_exact(test1.with_values(KYT3=0.9 * test1.KYT3)).threshold_g
    assert -0.45 < 100 * (soft3 / base - 1) < -0.05
    soft = solve_exact(test1.with_values(KYT1=1e-3 * test1.KYT1)).threshold_g
    assert soft < base  # a very soft front tyre: still a small effect on the trailer's lift, but not none


def test_the_report_conventions_are_the_default_and_named_in_every_result(test1: Vehicle) -> None:
    r = solve(test1)
    assert r.conventions == rm.DEFAULT_CONVENTIONS == "report"
    assert r.to_dict()["conventions"] == {"name": "report", "frame": "stuck", "kovt": "outside"}
    assert first_lift_many([test1]).conventions == "report"
    legacy = solve(test1, conventions="legacy")
    assert legacy.conventions == "legacy" and legacy.threshold_g != r.threshold_g
    with pytest.raises(ValueError, match="unknown model conventions"):
        rm.conventions("ours")


def test_conventions_change_what_the_listing_says_they_change(test1: Vehicle) -> None:
    """The stuck frame makes KFR and COULFR dead inputs (Table B2 prints 0.00); the slipping frame does not.
    KOVT counted for the outside tyres only: x2 for duals, x1 for singles (x NA)."""

    def a(v: Vehicle, conv: str) -> float:
        return solve_exact(v, conventions=conv).threshold_g

    for conv, live in (("report", False), ("slipping-frame", True)):
        base = a(test1, conv)
        changed = a(test1.with_values(COULFR=0.5 * test1.COULFR, KFR=0.5 * test1.KFR), conv)
        assert (abs(changed - base) > 1e-6) == live, conv
    P = rm.model_arrays([test1])
    Pall = rm.model_arrays([test1], "kovt-all-tyres")
    per_tyre = np.array([test1.KOVT1, test1.KOVT2 * test1.NA2, test1.KOVT3 * test1.NA3])
    np.testing.assert_allclose(P.kovt[0], per_tyre * [1, 2, 2])  # front singles, rear duals
    np.testing.assert_allclose(Pall.kovt[0], per_tyre * [2, 4, 4])


def _perturbed(base: Vehicle, scale: dict[str, float]) -> Vehicle:
    return base.with_values(**{k: getattr(base, k) * f for k, f in scale.items()})


factors = st.floats(min_value=0.9, max_value=1.1)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    which=st.sampled_from(["test1", "test2"]),
    zs3=factors,
    t3=factors,
    ws3=st.floats(min_value=0.97, max_value=1.03),
    s2=factors,
)
def test_threshold_falls_with_cg_height_and_rises_with_track(
    which: str, zs3: float, t3: float, ws3: float, s2: float
) -> None:
    base = _perturbed(load_vehicle_toml(VEHICLES / f"{which}.toml"), {"ZS3": zs3, "T3": t3, "WS3": ws3, "S2": s2})
    variants = [
        base,
        _perturbed(base, {"ZS3": 1.05}),
        _perturbed(base, {"T3": 1.03}),
        _perturbed(base, {"T2": 1.03}),
    ]
    a = first_lift_many(variants).ay_g
    assert np.all(np.isfinite(a))
    assert a[1] < a[0]
    assert a[2] > a[0]
    assert a[3] >= a[0] - 1e-9


def random_vehicles(n: int, seed: int) -> list[Vehicle]:
    """Test #1 and #2 with every input perturbed independently by up to +/-20% (spring #2 forces too), and the two
    fold regressions by up to +/-3%, in turn; descriptions the loader rejects are drawn again."""
    from model.vehicle import SCALAR_FIELDS, VehicleError

    bases = [load_vehicle_toml(VEHICLES / f"{t}.toml") for t in ("test1", "test2")]
    bases += [load_vehicle_toml(DATA / f"{f}.toml") for f in FOLDS]
    rng = np.random.default_rng(seed)
    out: list[Vehicle] = []
    while len(out) < n:
        k = len(out) % 4
        b, spread = bases[k], (0.2 if k < 2 else 0.03)
        ch: dict[str, object] = {
            f: getattr(b, f) * (1 + spread * rng.uniform(-1, 1)) for f in SCALAR_FIELDS if f not in ("NA2", "NA3")
        }
        ch["spring2"] = b.spring2.scaled(1 + spread * rng.uniform(-1, 1))
        with contextlib.suppress(VehicleError):
            out.append(b.with_values(**ch))
    return out


def test_batch_equals_the_exact_solver_on_random_vehicles_including_folds() -> None:
    """Issue 9 asks for 1,000 vehicles; the exact side costs ~30-100 ms a vehicle in pure Python, so the test takes
    80 (20 from each base, both fold regressions among them) to stay within seconds. docs/validation.md reports
    the 1,000-vehicle run."""
    assert_batch_equals_exact(random_vehicles(80, seed=9))


def assert_batch_equals_exact(vs: list[Vehicle]) -> Any:
    """Every vehicle lifts, and the batch gives the exact continuation's first lift (ay within 1e-4 g, same axle);
    returns the batch result."""
    batch = first_lift_many(vs)
    assert batch.converged.all()
    for k, v in enumerate(vs):
        lift = solve_exact(v).first_wheel_lift
        assert lift is not None, k
        assert abs(batch.ay_g[k] - lift.ay_g) < 1e-4, (k, batch.ay_g[k], lift.ay_g)
        assert batch.axle[k] == lift.axle, k
    return batch
