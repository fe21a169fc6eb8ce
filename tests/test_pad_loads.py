"""Simulated cell loads: the roll model's tilt mode on the pads, tare, split, hysteresis, cargo shift, noise, drift."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from model.tilt import tilt_loads
from model.units import DEG, G0
from model.vehicle import load_vehicle_toml
from sim.pad_loads import CellLoads, PadLoadError, PadLoadModel

CONFIG = Path(__file__).resolve().parents[1] / "config" / "vehicles"
TARE_N = 4000.0
SPACING_M = 3.6


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle_toml(CONFIG / "test1.toml")


def quiet(vehicle, **kw) -> PadLoadModel:
    """A model without noise or drift (hysteresis only if asked)."""
    return PadLoadModel(vehicle, pad_tare_n=TARE_N, cell_spacing_m=SPACING_M, noise_fraction=0.0, **kw)


def pads(c: CellLoads, theta: float) -> tuple[float, float]:
    """High and low pad loads without the tare, N."""
    tare = TARE_N * math.cos(theta)
    return c.high_front_n + c.high_rear_n - tare, c.low_front_n + c.low_rear_n - tare


def test_empty_deck_carries_the_pad_tare_times_cos_theta(vehicle):
    m = quiet(vehicle)
    assert m.ideal(0.0, set()) == pytest.approx(CellLoads(*[TARE_N / 2] * 4))
    theta = 6 * DEG
    assert m.ideal(theta, set()) == pytest.approx(CellLoads(*[TARE_N / 2 * math.cos(theta)] * 4))


@pytest.mark.parametrize("theta_deg", [0.0, 2.0, 5.0])
def test_pads_carry_the_tilt_mode_loads_of_the_group_on_them(vehicle, theta_deg):
    theta = theta_deg * DEG
    truth = tilt_loads(vehicle, theta)
    high, low = pads(quiet(vehicle).ideal(theta, {"trailer"}), theta)
    assert high == pytest.approx(truth.high_n[2], rel=1e-12)
    assert low == pytest.approx(truth.low_n[2], rel=1e-12)
    assert high + low == pytest.approx(vehicle.WAXL3 * G0 * math.cos(theta), rel=1e-9)
    if theta_deg > 0:
        assert high < low


def test_two_groups_on_the_pads_add_up(vehicle):
    theta = 3 * DEG
    truth = tilt_loads(vehicle, theta)
    high, low = pads(quiet(vehicle).ideal(theta, {"front", "tractor_rear"}), theta)
    assert high == pytest.approx(truth.high_n[0] + truth.high_n[1])
    assert low == pytest.approx(truth.low_n[0] + truth.low_n[1])


def test_a_group_near_the_rear_cell_loads_mostly_the_rear_cell(vehicle):
    theta = 2 * DEG
    truth = tilt_loads(vehicle, theta)
    c = quiet(vehicle).ideal(theta, {"tractor_rear": 0.9})  # 0.9 m ahead of the rear cell line, of 3.6 m
    tare = TARE_N / 2 * math.cos(theta)
    assert c.high_front_n - tare == pytest.approx(0.25 * truth.high_n[1])
    assert c.high_rear_n - tare == pytest.approx(0.75 * truth.high_n[1])
    assert c.low_front_n - tare == pytest.approx(0.25 * truth.low_n[1])
    half_on = quiet(vehicle).ideal(theta, {"tractor_rear": (0.9, 0.5)})  # half the group's axles on the pads
    assert half_on.low_rear_n - tare == pytest.approx(0.375 * truth.low_n[1])


def test_vectorised_ideal_matches_the_scalar_one(vehicle):
    m = quiet(vehicle)
    thetas = np.linspace(0.0, 6 * DEG, 13)
    many = m.ideal_many(thetas, {"trailer": 2.0, "front": 1.0})
    one = np.array([m.ideal(float(t), {"trailer": 2.0, "front": 1.0}) for t in thetas])
    np.testing.assert_allclose(many, one, rtol=1e-7)


def test_rigid_body_tilt_function_gives_the_textbook_load_transfer(vehicle):
    """With an injected rigid-body tilt mode (report App. A, eq. 6) the pads give H = W cos/2 - W Z sin / T."""
    W, Z, T = 80_000.0, 1.6, 2.0

    def rigid(_v, theta):
        h = W * math.cos(theta) / 2 - W * Z * math.sin(theta) / T
        return SimpleNamespace(high_n=(0.0, 0.0, h), low_n=(0.0, 0.0, W * math.cos(theta) - h))

    m = PadLoadModel(vehicle, pad_tare_n=TARE_N, noise_fraction=0.0, tilt_fn=rigid)
    theta = 4 * DEG
    high, low = pads(m.ideal(theta, {"trailer"}), theta)
    assert high == pytest.approx(W * math.cos(theta) / 2 - W * Z * math.sin(theta) / T)
    # eq. 7 recovers the CG height from the simulated pads
    assert T / (W * math.sin(theta)) * (W / 2 * math.cos(theta) - high) == pytest.approx(Z)


def sweep(m: PadLoadModel, degs: np.ndarray) -> np.ndarray:
    """High-pad offset from the ideal along an angle history, N."""
    out = []
    for d in degs:
        theta = float(d) * DEG
        high, _ = pads(m.loads(theta, {"trailer"}), theta)
        ideal, _ = pads(m.ideal(theta, {"trailer"}), theta)
        out.append(high - ideal)
    return np.array(out)


def test_friction_hysteresis_lags_the_load_transfer_up_and_down(vehicle):
    h_deg = 0.15
    m = quiet(vehicle, hysteresis_deg=h_deg)
    rate = m.transfer_rate_n_per_deg()[2]
    assert rate > 0
    up = np.arange(0.0, 3.0001, 0.01)
    down = up[::-1]
    off_up = sweep(m, up)
    off_down = sweep(m, down)
    band = h_deg * rate
    # well into each stroke the high side reads +band going up and -band coming down
    assert off_up[up >= 0.5] == pytest.approx(band, rel=1e-9)
    assert off_down[down <= 2.5] == pytest.approx(-band, rel=1e-9)
    # the turnover after the reversal at 3 deg is smooth and takes ~0.2 deg
    turn = off_down[:25]
    assert np.all(np.diff(turn) <= 1e-9)
    assert abs(turn[10]) < 0.05 * band  # half way through the 0.2 deg band
    assert np.max(np.abs(np.diff(turn))) < 0.2 * band


def test_hysteresis_keeps_the_axle_total(vehicle):
    m = quiet(vehicle, hysteresis_deg=0.3)
    for d in (0.5, 1.0, 1.5):
        c = m.loads(d * DEG, {"trailer"})
        assert sum(c) == pytest.approx(sum(m.ideal(d * DEG, {"trailer"})))


def test_cargo_shift_is_a_step_in_the_load_transfer(vehicle):
    m = quiet(vehicle)
    theta = 2 * DEG
    before = pads(m.loads(theta, {"trailer"}), theta)
    added = m.shift_cargo("trailer", 0.10)
    expected = (vehicle.WAXL3 - vehicle.WU3) * G0 * 0.10 / (2 * vehicle.T3 + vehicle.A3)
    assert added == pytest.approx(expected)
    after = pads(m.loads(theta, {"trailer"}), theta)
    assert after[0] - before[0] == pytest.approx(expected * math.cos(theta))
    assert after[1] - before[1] == pytest.approx(-expected * math.cos(theta))
    assert pads(m.loads(theta, {"front"}), theta) == pytest.approx(pads(m.ideal(theta, {"front"}), theta))
    m.clear_cargo_shift()
    assert pads(m.loads(theta, {"trailer"}), theta) == pytest.approx(before)


def test_a_lifted_tyre_stays_at_zero_whatever_the_offsets(vehicle):
    def lifted(_v, theta):
        return SimpleNamespace(high_n=(0.0, 0.0, 0.0), low_n=(0.0, 0.0, 70_000.0 * math.cos(theta)))

    m = PadLoadModel(vehicle, pad_tare_n=0.0, noise_fraction=0.0, hysteresis_deg=0.5, tilt_fn=lifted)
    m.shift_cargo("trailer", 0.2)
    for d in (9.0, 9.5, 10.0):
        c = m.loads(d * DEG, {"trailer"})
        assert c.high_front_n == 0.0 and c.high_rear_n == 0.0


def test_noise_is_seeded_and_sized_by_full_scale(vehicle):
    a = PadLoadModel(vehicle, noise_fraction=1e-4, full_scale_n=100_000.0, seed=7)
    b = PadLoadModel(vehicle, noise_fraction=1e-4, full_scale_n=100_000.0, seed=7)
    c = PadLoadModel(vehicle, noise_fraction=1e-4, full_scale_n=100_000.0, seed=8)
    xa = np.array([a.loads(0.01, {"trailer"}) for _ in range(2000)])
    xb = np.array([b.loads(0.01, {"trailer"}) for _ in range(2000)])
    xc = np.array([c.loads(0.01, {"trailer"}) for _ in range(2000)])
    np.testing.assert_array_equal(xa, xb)
    assert not np.array_equal(xa, xc)
    assert xa.std(axis=0) == pytest.approx([10.0] * 4, rel=0.1)
    assert xa.mean(axis=0) == pytest.approx(np.array(a.ideal(0.01, {"trailer"})), abs=1.5)


def test_drift_grows_linearly_with_time_and_differs_per_cell(vehicle):
    m = PadLoadModel(vehicle, noise_fraction=0.0, drift_n_per_s=0.5, seed=2)
    c0 = np.array(m.loads(0.0, {"front"}, t_s=0.0))
    c1 = np.array(m.loads(0.0, {"front"}, t_s=100.0))
    c2 = np.array(m.loads(0.0, {"front"}, t_s=200.0))
    np.testing.assert_allclose(c1 - c0, m.drift_rates_n_per_s * 100.0)
    np.testing.assert_allclose(c2 - c0, 2 * (c1 - c0))
    assert len(set(np.round(m.drift_rates_n_per_s, 6))) == 4 and np.all(m.drift_rates_n_per_s != 0)


def test_trajectory_helper_matches_step_by_step_calls(vehicle):
    kw = dict(noise_fraction=2e-5, drift_n_per_s=0.1, hysteresis_deg=0.2, seed=11)
    a = PadLoadModel(vehicle, **kw)
    b = PadLoadModel(vehicle, **kw)
    degs = np.concatenate([np.linspace(0, 4, 81), np.linspace(4, 0, 81)])
    ts = np.arange(len(degs)) * 0.01
    many = a.loads_many(degs * DEG, ts, {"trailer": 1.2})
    one = np.array([b.loads(float(d) * DEG, {"trailer": 1.2}, float(t)) for d, t in zip(degs, ts, strict=True)])
    np.testing.assert_allclose(many, one, rtol=1e-7, atol=1e-6)


def test_channel_source_routes_cells_to_the_wired_channels(vehicle):
    m = quiet(vehicle)
    src = m.channel_source(lambda t: (2 * DEG, {"trailer"}), channel_of_cell=(3, 2, 1, 0))
    cells = m.ideal(2 * DEG, {"trailer"})
    assert src(0.0) == pytest.approx((cells.low_rear_n, cells.low_front_n, cells.high_rear_n, cells.high_front_n))
    with pytest.raises(PadLoadError, match="permutation"):
        m.channel_source(lambda t: (0.0, set()), channel_of_cell=(0, 0, 1, 2))


@pytest.mark.parametrize(
    "call, msg",
    [
        (lambda m: m.ideal(0.0, {"dolly"}), "unknown axle group"),
        (lambda m: m.ideal(0.0, {"trailer": 5.0}), "off the pads"),
        (lambda m: m.ideal(0.0, {"trailer": (1.0, 1.5)}), "share"),
        (lambda m: m.ideal(float("nan"), {"trailer"}), "not a number"),
        (lambda m: m.ideal(0.0, "trailer"), "string"),
        (lambda m: m.shift_cargo("cab", 0.1), "unknown axle group"),
    ],
)
def test_bad_inputs_say_what_is_wrong(vehicle, call, msg):
    with pytest.raises(PadLoadError, match=msg):
        call(quiet(vehicle))


def test_bad_parameters_are_refused(vehicle):
    with pytest.raises(PadLoadError, match="pad_tare_n"):
        PadLoadModel(vehicle, pad_tare_n=-1.0)
    with pytest.raises(PadLoadError, match="cell_spacing_m"):
        PadLoadModel(vehicle, cell_spacing_m=0.0)


# --- the cached tilt solver: the tilt mode's answer, to the bit ------------------------------------------------


def _refollow(v, thetas: np.ndarray) -> np.ndarray:
    """(high, low) per group (N, 6) from ONE fresh follow of the tilting path from level to the largest angle."""
    from model import rollmodel as rm
    from model.tilt import tilt_states

    P = rm.model_arrays([v])
    out = []
    for theta, z in zip(thetas, tilt_states(P, thetas), strict=True):
        F = rm.ScalarSystem(P.scaled_loads(np.cos(np.array([theta])))).tyre_forces(z)
        out.append([F[i][0] + F[i][1] for i in range(3)] + [F[i][2] + F[i][3] for i in range(3)])
    return np.array(out)


def _deck_sweep(top_deg: float) -> np.ndarray:
    """Deck angles (rad) of a tilt up to top_deg and back at 0.01 deg a frame, with the angles where the old cold
    start jumped branch for one frame (lifts_below_max: 2.7575, 6.5475, 6.935 deg) and the snap-through."""
    up = np.unique(np.concatenate([np.arange(0.0, top_deg, 0.01), [2.2650, 2.2675, 2.3325, 2.3350, 2.7575, 2.76]]))
    up = up[up <= top_deg]
    if top_deg > 6.94:
        up = np.unique(np.concatenate([up, [6.5475, 6.55, 6.935, 6.94]]))
    return np.radians(np.concatenate([up, up[::-1]]))


@pytest.mark.parametrize(("name", "top_deg"), [("test1", 7.5), ("lifts_below_max", 7.2)])
def test_the_deck_solver_gives_the_full_refollow_from_level(name, top_deg):
    """Up and down through the snap-through of lifts_below_max (and up to its tip at 7.21 deg): the deck's solver
    (path followed once and extended, warm starts within a step) equals a fresh follow of the path from level at
    every frame; a few angles also against a follow from level to that angle alone."""
    from model import rollmodel as rm
    from model.tilt import tilt_states
    from sim.scenarios import load_scenario

    v = load_scenario(name).vehicle
    m = PadLoadModel(v, noise_fraction=0.0)
    assert m.solver is not None and m.solver.usable
    sweep = _deck_sweep(top_deg)
    got = np.array([np.concatenate(m.solver.axle_loads(float(t))) for t in sweep])
    ref = _refollow(v, sweep)
    scale = v.WAXL3 * G0
    np.testing.assert_allclose(got, ref, rtol=0.0, atol=1e-9 * scale)
    path = m.solver.path
    assert path.follows <= 6  # followed a few times (to twice the angle asked), not at every frame
    assert path.warm_solves > 0.8 * len(sweep) and path.rejected == 0
    P = rm.model_arrays([v])
    for deg in (2.2675, 2.335, 2.76, 6.935):
        if deg < top_deg:
            alone = tilt_states(P, np.radians([deg]))[0]
            assert path.state(math.radians(deg)) == pytest.approx(alone, rel=1e-9, abs=1e-12), deg


def test_the_deck_loads_stay_on_one_branch_through_the_snap_through():
    """lifts_below_max going up at 0.0025 deg a frame: the load steps only where the path of equilibria snaps
    (2.2675 and 2.335 deg, see below), each once and for good (no one-frame excursion), and down gives the same
    loads at the same angles (the tilt mode has no memory of the direction)."""
    from sim.scenarios import load_scenario

    v = load_scenario("lifts_below_max").vehicle
    m = PadLoadModel(v, noise_fraction=0.0)
    assert m.solver is not None
    up = np.radians(np.arange(0.0, 7.2, 0.0025))
    hi_up = np.array([m.solver.axle_loads(float(t))[0] for t in up])
    hi_down = np.array([m.solver.axle_loads(float(t))[0] for t in up[::-1]])[::-1]
    np.testing.assert_allclose(hi_down, hi_up, rtol=0.0, atol=1e-9 * v.WAXL3 * G0)
    step = np.abs(np.diff(hi_up, axis=0)).max(axis=1)
    jumps = np.flatnonzero(step > 1000.0)
    assert np.degrees(up[jumps + 1]) == pytest.approx([2.2675, 2.335], abs=1e-9)
    for k in jumps:  # the frames after a jump stay on the new branch: no return
        assert np.abs(hi_up[k + 2] - hi_up[k + 1]).max() < 100.0
        assert np.abs(hi_up[k + 5] - hi_up[k]).max() > 1000.0


def test_where_a_warm_or_cold_start_and_the_full_refollow_disagree_the_refollow_wins():
    """lifts_below_max. (1) The old cold start (Newton from the level state at each angle) landed on the far branch
    for single frames: 60-85 kN off the path at 2.7575, 6.935 deg, 10 kN at 6.5475. (2) On the path's step from
    2.265 to 2.334 deg (the first fold lies inside it) the path's chord at 2.2675..2.3325 deg leads to the
    middle branch, while Newton from the answer at 2.265 deg stays on the near one (0.8-2.1 kN less load on the
    trailer's high side): the deck's solver takes no warm start there and gives the full re-follow's answer."""
    from model import rollmodel as rm
    from sim.scenarios import load_scenario

    v = load_scenario("lifts_below_max").vehicle
    P = rm.model_arrays([v])
    m = PadLoadModel(v, noise_fraction=0.0)
    assert m.solver is not None
    angles = np.radians([2.265, 2.2675, 2.30, 2.3325, 2.7575, 6.5475, 6.935])
    ref = _refollow(v, angles)
    for theta, r in zip(angles, ref, strict=True):
        assert np.concatenate(m.solver.axle_loads(float(theta))) == pytest.approx(r, rel=1e-9)

    def newton_from(z0, theta):
        sysm = rm.ScalarSystem(P.scaled_loads(np.cos(np.array([theta]))))
        z0 = z0.copy()
        z0[rm.IDX_A] = math.tan(theta)
        z, ok = sysm.newton(z0, rm.TILT_UNKNOWNS)
        assert ok
        F = sysm.tyre_forces(z)
        return np.array([F[i][0] + F[i][1] for i in range(3)])

    for deg, off_kn in ((2.7575, 62.0), (6.5475, 9.0), (6.935, 84.0)):  # (1)
        theta = math.radians(deg)
        cold = newton_from(np.zeros(rm.N_Z), theta)
        assert np.abs(cold - _refollow(v, np.array([theta]))[0, :3]).max() > off_kn * 1e3, deg
    z_near = m.solver.path.state(math.radians(2.265))  # (2)
    for k, deg in ((1, 2.2675), (2, 2.30), (3, 2.3325)):
        warm = newton_from(z_near, math.radians(deg))
        assert warm[2] - ref[k, 2] > 500.0, deg


def test_the_last_angle_is_not_solved_again(vehicle):
    m = quiet(vehicle)
    assert m.solver is not None
    first = m.loads(2 * DEG, {"trailer"})
    solves = m.solver.solves
    again = m.loads(2 * DEG, {"trailer": 1.0})  # same angle, another placement: the axle loads are kept
    assert m.solver.solves == solves
    assert again != first and m.loads(2 * DEG, {"trailer"}) == first
    m.loads(2.01 * DEG, {"trailer"})
    assert m.solver.solves == solves + 1


def test_a_given_tilt_function_is_used_as_it_is(vehicle):
    calls = []

    def tilt(v, theta):
        calls.append(theta)
        return tilt_loads(v, theta)

    m = PadLoadModel(vehicle, noise_fraction=0.0, tilt_fn=tilt)
    assert m.solver is None
    m.ideal(1 * DEG, {"trailer"})
    assert calls == [1 * DEG]


def test_tilt_loads_is_on_the_path_whatever_was_asked_before():
    """model.tilt.tilt_loads / tilt_loads_many (kept path per vehicle, cold chord starts) give the full re-follow's
    answer, the same bits in any order of calls, also at the angles where the old cold start jumped branch."""
    from model.tilt import tilt_loads_many
    from sim.scenarios import load_scenario

    v = load_scenario("lifts_below_max").vehicle
    degs = np.array([6.935, 2.7575, 0.5, 2.30, 6.5475, 2.335])
    ref = _refollow(v, np.radians(degs))
    first = [tilt_loads(v, math.radians(d)) for d in degs]
    again = [tilt_loads(v, math.radians(d)) for d in degs[::-1]][::-1]
    for a, b, r in zip(first, again, ref, strict=True):
        assert (a.high_n, a.low_n) == (b.high_n, b.low_n)
        assert np.concatenate([a.high_n, a.low_n]) == pytest.approx(r, rel=1e-9)
    high, low = tilt_loads_many(v, np.radians(degs))
    np.testing.assert_array_equal(np.hstack([high, low]), np.array([[*a.high_n, *a.low_n] for a in first]))
