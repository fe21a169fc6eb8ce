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
