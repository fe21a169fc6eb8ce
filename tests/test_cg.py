"""CG height from tilt data (report Appendix A): every method on rigid-body data generated from eq. 6."""

import math

import numpy as np
import pytest

from model.cg import METHODS, CgError, CgOptions, analyse_tilt, correct_pad_tare, rigid_tilt_high_low
from model.units import DEG

W, H0W, ZT, T = 150000.0, 0.52, 0.65, 1.80  # N, H0/W, Z/T, m


def ramp(offset_deg=0.0, lag_deg=0.0, rate_deg_s=0.25, top_deg=6.5, hold_s=3.0, dt=0.1):
    """A deck ramp up and down at `rate`: (t_s, true angle rad, measured angle rad, direction).
    The measured angle = true angle through a first-order lag (steady lag `lag_deg` on the ramp) + offset."""
    t_up = top_deg / rate_deg_s
    t = np.arange(0.0, 3 * hold_s + 2 * t_up, dt)
    up = (t - hold_s) * rate_deg_s
    down = top_deg - (t - 2 * hold_s - t_up) * rate_deg_s
    th = np.clip(np.minimum(up, down), 0.0, top_deg)
    g = np.gradient(th)
    direction = np.where(g > 1e-12, "up", np.where(g < -1e-12, "down", "hold")).tolist()
    m = th.copy()
    if lag_deg > 0:
        a = math.exp(-dt / (lag_deg / rate_deg_s))
        for k in range(1, len(th)):
            m[k] = a * m[k - 1] + (1 - a) * th[k]
    return t, th * DEG, (m + offset_deg) * DEG, direction


def test_every_method_exact_on_rigid_body_data():
    t, th, thm, d = ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    a = analyse_tilt(thm, hi, lo, T, t_s=t, direction=d)
    assert set(a.passes) == {"up", "down", "both"}
    for p in a.passes.values():
        for k in METHODS:
            m = p.methods[k]
            assert m.z_m == pytest.approx(ZT * T, rel=1e-6), (p.name, k)
            assert m.z_over_t == pytest.approx(ZT, rel=1e-6)
        assert p.rigid_body.ok
    assert a.hysteresis is not None and abs(a.hysteresis["z_m"]) < 1e-9


def test_pad_tare_removed_by_cos_theta():
    t, th, _, d = ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    tare_h, tare_l = 4000.0, 3500.0
    a = analyse_tilt(
        th,
        hi + tare_h * np.cos(th),
        lo + tare_l * np.cos(th),
        T,
        pad_tare_high=tare_h,
        pad_tare_low=tare_l,
        t_s=t,
        direction=d,
    )
    assert a.w == pytest.approx(W)
    assert a.best.z_m == pytest.approx(ZT * T, rel=1e-9)
    assert correct_pad_tare([0.0], [10.0], 4.0)[0] == pytest.approx(6.0)
    uncorrected = analyse_tilt(th, hi + tare_h * np.cos(th), lo + tare_l * np.cos(th), T, t_s=t, direction=d)
    assert abs(uncorrected.best.z_m / (ZT * T) - 1) > 0.01


def test_intercept_fit_and_up_down_average_remove_offset_and_lag():
    """0.2 deg tilt-sensor offset and 0.3 deg lag at 0.25 deg/s: vi with intercept on both passes stays
    within 0.5%; method i and the through-origin fit do not."""
    t, th, thm, d = ramp(offset_deg=0.2, lag_deg=0.3)
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    a = analyse_tilt(thm, hi, lo, T, t_s=t, direction=d)
    err = {k: a.methods[k].z_m / (ZT * T) - 1 for k in METHODS}
    assert abs(err["vi"]) < 0.005
    assert abs(err["i"]) > 0.005
    assert abs(err["vi_origin"]) > 0.005
    mean_up_down = 0.5 * (a.passes["up"].methods["vi"].z_m + a.passes["down"].methods["vi"].z_m)
    assert abs(mean_up_down / (ZT * T) - 1) < 0.005
    # lag makes the passes differ: hysteresis of the intercepts is visible
    assert a.hysteresis is not None and abs(a.hysteresis["intercept"]) > 1e-3


def test_noise_gives_standard_error_and_interval_covering_truth():
    rng = np.random.default_rng(3)
    t, th, thm, d = ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    fs = 2 * W
    hi = hi + rng.normal(0, 0.0005 * fs, len(hi))
    lo = lo + rng.normal(0, 0.0005 * fs, len(lo))
    a = analyse_tilt(thm, hi, lo, T, t_s=t, direction=d)
    vi = a.best
    assert vi.stderr_m > 0 and vi.residual_rms > 0
    assert vi.ci95_m[0] < ZT * T < vi.ci95_m[1]
    assert abs(vi.z_m / (ZT * T) - 1) < 0.01
    assert vi.rigid_body_ok


def test_rigid_body_flag_fails_on_a_rolling_body():
    """A compliant body: apparent Z/T grows with the angle (roll on the suspension) -> curvature flagged."""
    t, th, _, d = ramp()
    zt = ZT * (1 + 3.0 * th)  # +30% per rad of tilt
    hi = W * (H0W * np.cos(th) - zt * np.sin(th))
    lo = W * np.cos(th) - hi
    a = analyse_tilt(th, hi, lo, T, t_s=t, direction=d)
    assert not a.passes["up"].rigid_body.ok
    assert "curvature" in a.passes["up"].rigid_body.reason
    assert not a.best.rigid_body_ok


def test_fit_range_is_configurable():
    t, th, _, d = ramp()
    zt = ZT * (1 + 3.0 * th)
    hi = W * (H0W * np.cos(th) - zt * np.sin(th))
    lo = W * np.cos(th) - hi
    narrow = analyse_tilt(th, hi, lo, T, t_s=t, direction=d, options=CgOptions(fit_max_rad=2 * DEG))
    wide = analyse_tilt(th, hi, lo, T, t_s=t, direction=d, options=CgOptions(fit_max_rad=6 * DEG))
    assert narrow.best.z_m < wide.best.z_m
    assert narrow.passes["up"].methods["vi"].n_points < wide.passes["up"].methods["vi"].n_points


def test_passes_inferred_without_direction_column():
    _, th, _, _ = ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    a = analyse_tilt(th, hi, lo, T)
    assert set(a.passes) == {"up", "down", "both"}
    assert a.best.z_m == pytest.approx(ZT * T, rel=1e-6)


def test_to_dict_has_the_documented_keys():
    t, th, _, d = ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    out = analyse_tilt(th, hi, lo, T, t_s=t, direction=d).to_dict()
    for k in METHODS:
        m = out["methods"][k]
        for key in ("z_m", "z_over_t", "stderr_m", "residual_rms", "rigid_body_ok", "ci95_m", "n_points"):
            assert key in m


@pytest.mark.parametrize(
    ("mutate", "words"),
    [
        (lambda th, hi, lo: (th * 0, hi, lo), "every angle is zero"),
        (lambda th, hi, lo: (th + 2 * DEG, hi, lo), "no zero-tilt samples"),
        (lambda th, hi, lo: (th, -hi, lo), "negative load"),
        (lambda th, hi, lo: (th[:5], hi[:5], lo[:5]), "only 5 samples"),
        (lambda th, hi, lo: (th * 0.05, hi, lo), "reached only"),
    ],
)
def test_unusable_data_gets_a_clear_error(mutate, words):
    _, th, _, _ = ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    with pytest.raises(CgError) as e:
        analyse_tilt(*mutate(th, hi, lo), T)
    assert words in e.value.user_message
