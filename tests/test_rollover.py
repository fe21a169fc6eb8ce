"""The static roll model: exact equilibrium, step independence, the report's incremental scheme, the rigid
limit, tilt mode, units, the batch API and physical monotonicity (issue: static roll model)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model import rollmodel as rm
from model.rigid import effective_half_track, rigid_threshold
from model.rollover import first_lift_many, solve_exact, solve_incremental
from model.tilt import tilt_lift_angle, tilt_loads, tilt_loads_many
from model.units import DEG, G0
from model.vehicle import Vehicle, load_vehicle_toml, vehicle_from_mapping, vehicle_to_mapping

VEHICLES = Path(__file__).resolve().parents[1] / "config" / "vehicles"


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
    np.testing.assert_array_equal(G1[0], G2)
    np.testing.assert_array_equal(J1[0], J2)


def test_every_exact_point_is_in_equilibrium(vehicle: Vehicle) -> None:
    r = solve_exact(vehicle)
    assert r.first_wheel_lift is not None and r.unstable is not None
    assert len(r.path) > 10
    assert max(p.residual for p in r.path) < 1e-6


def _global_roll_moment_imbalance(v: Vehicle, z: np.ndarray) -> float:
    """Roll moment about the ground origin of every external force, recomputed from positions (not from the
    residual): tyre vertical and lateral forces, tyre overturning moments, weights and lateral inertia of all
    masses, and the joint shears at the points where each body receives them. Relative to W x 1 m."""
    P = rm.model_arrays([v])
    a = z[rm.IDX_A]
    sysm = rm.ScalarSystem(P)
    F = sysm.tyre_forces(z)
    total = 0.0

    def moment(fy: float, fz: float, y: float, zpos: float) -> float:
        # about the origin, positive in the sense of positive roll (toward +y at the top)
        return fy * zpos - fz * y

    g = G0
    for i in range(3):
        y, h, u, s, p = (z[rm.zi(i, k)] for k in range(5))
        for j in range(4):
            pj = P.tyre_p[0, i, j]
            x_contact = y + pj * math.cos(u) - P.d0t[0, i] * math.sin(u)
            total += moment(0.0, F[i][j], x_contact, 0.0)
        total += moment(-P.kyt[0, i] * y, 0.0, 0.0, h)  # lateral tyre force acts at the axle's reference height
        total -= P.kovt[0, i] * u
        # axle mass
        R = P.R[0, i]
        wu = P.WU[0, i]
        total += moment(a * wu, -wu, y + R * math.sin(u), h + R * math.cos(u))
        # sprung loads (lumped about the roll centre: SW at the roll centre plus Q about it)
        HR = P.HR[0, i]
        yrc, zrc = y + (HR + s) * math.sin(u), h + (HR + s) * math.cos(u)
        sw, q = P.SW[0, i], P.Q[0, i]
        total += moment(a * sw, -sw, yrc, zrc) + q * (a * math.cos(p) + math.sin(p))
    del g
    return abs(total) / float(P.W[0].sum())


def test_global_roll_moment_balance_holds_along_the_path(vehicle: Vehicle) -> None:
    r = solve_exact(vehicle)
    P = rm.model_arrays([vehicle])
    sysm = rm.ScalarSystem(P)
    # rebuild states at a few path points and check global balance independently of the residual
    for point in r.path[1::5]:
        z = np.zeros(rm.N_Z)
        z[rm.IDX_P3] = point.trailer_roll_rad
        z, ok = sysm.newton(z, rm.PATH_UNKNOWNS)
        assert ok
        assert _global_roll_moment_imbalance(vehicle, z) < 1e-8


def test_first_lift_does_not_depend_on_the_step(vehicle: Vehicle) -> None:
    coarse = solve_exact(vehicle, step_deg=0.5).threshold_g
    fine = solve_exact(vehicle, step_deg=0.05).threshold_g
    assert abs(coarse - fine) / fine < 0.0005


def test_incremental_scheme_drifts_with_the_step_and_converges(vehicle: Vehicle) -> None:
    exact = solve_exact(vehicle).threshold_g
    inc_coarse = solve_incremental(vehicle, step_deg=0.1).threshold_g
    inc_fine = solve_incremental(vehicle, step_deg=0.01).threshold_g
    assert abs(inc_fine - exact) / exact < 0.005
    assert abs(inc_coarse - exact) > abs(inc_fine - exact)
    # the uncorrected scheme leaves the equilibrium; the exact one never does
    assert max(p.residual for p in solve_incremental(vehicle, step_deg=0.1).path) > 1e-6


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
    """Report Appendix B, sample solution (typical vehicle = Test #2 with T1 = 40 in), row at 0.5 deg."""
    sysm = rm.ScalarSystem(rm.model_arrays([test2]))
    z = np.zeros(rm.N_Z)
    z[rm.IDX_P3] = 0.5 * DEG
    z, ok = sysm.newton(z, rm.PATH_UNKNOWNS)
    assert ok
    sprung = [z[rm.zi(i, 4)] / DEG for i in range(3)]
    assert sprung == pytest.approx([0.453, 0.446, 0.500], abs=0.0015)
    assert z[rm.IDX_A] == pytest.approx(0.049, abs=0.0015)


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
