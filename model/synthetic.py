"""Synthetic inspection recordings from a known vehicle (tests, benchmarks, training truth).

The tilt samples come from the roll model's tilt mode (model.tilt) for the true vehicle, as the deck's pads would
measure them: deck-normal group loads plus pad tare x cos(theta), read by an indicator zeroed on the empty level
deck, with load-cell noise, suspension-friction hysteresis, and a tilt sensor with an offset and a first-order lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import rollmodel as rm
from .recording import AxleGeometry, GroupRecord, OperatorEntries, Recording, TiltSamples
from .tilt import tilt_loads_arrays
from .units import DEG
from .vehicle import Vehicle


@dataclass(frozen=True)
class TiltProfile:
    max_deg: float = 6.0
    rate_deg_s: float = 0.25
    hold_s: float = 2.0
    sample_hz: float = 20.0
    zero_s: float = 2.0  # level samples before tilting


@dataclass(frozen=True)
class SensorErrors:
    load_noise_fs: float = 0.0005  # per cell, fraction of full scale
    full_scale_n: float = 100e3
    tilt_offset_deg: float = 0.0
    tilt_lag_s: float = 0.0  # first-order time constant of the inclinometer
    hysteresis_rel: float = 0.0  # friction band on the high-side load, fraction of the transfer at the max angle
    pad_tare_n: float = 4000.0


def _ramp(profile: TiltProfile) -> tuple[np.ndarray, np.ndarray, list[str]]:
    dt = 1.0 / profile.sample_hz
    t_up = profile.max_deg / profile.rate_deg_s
    t = np.arange(0.0, profile.zero_s + 2 * t_up + profile.hold_s + profile.zero_s, dt)
    th = np.zeros_like(t)
    d: list[str] = []
    for k, tk in enumerate(t):
        if tk < profile.zero_s:
            th[k], dk = 0.0, "hold"
        elif tk < profile.zero_s + t_up:
            th[k], dk = (tk - profile.zero_s) * profile.rate_deg_s, "up"
        elif tk < profile.zero_s + t_up + profile.hold_s:
            th[k], dk = profile.max_deg, "hold"
        elif tk < profile.zero_s + 2 * t_up + profile.hold_s:
            th[k], dk = profile.max_deg - (tk - profile.zero_s - t_up - profile.hold_s) * profile.rate_deg_s, "down"
        else:
            th[k], dk = 0.0, "hold"
        d.append(dk)
    return t, th * DEG, d


def group_loads(
    vehicle: Vehicle, theta_rad: np.ndarray, conventions: str | rm.Conventions | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Deck-normal high and low loads (N) of each group at many angles: (N,3) each, one batch solve."""
    high, low, ok = tilt_loads_arrays(rm.model_arrays([vehicle], conventions), theta_rad)
    if not ok.all():
        raise ValueError("the vehicle tips over within the tilt profile")
    return high, low


def axle_geometry(vehicle: Vehicle, group: int) -> tuple[AxleGeometry, ...]:
    ax = group + 1
    T, A = getattr(vehicle, f"T{ax}"), getattr(vehicle, f"A{ax}")
    n = (1, vehicle.NA2, vehicle.NA3)[group]
    g = AxleGeometry(track_m=2 * T + A, dual_spacing_m=A, tyres_per_side=2 if A > 0 else 1, inner_half_track_m=T)
    return tuple(g for _ in range(n))


def simulate_recording(
    vehicle: Vehicle,
    entries: OperatorEntries,
    *,
    vehicle_class: str = "general",
    profile: TiltProfile | None = None,
    errors: SensorErrors | None = None,
    seed: int = 0,
    vehicle_id: str = "SIM-001",
    conventions: str | rm.Conventions | None = None,
) -> Recording:
    """A complete recording of an inspection of `vehicle` on an ideal deck with the given sensor errors; the roll
    model's conventions (default: the report's) are recorded in the station block."""
    prof = profile or TiltProfile()
    err = errors or SensorErrors()
    rng = np.random.default_rng(seed)
    t, th_true, direction = _ramp(prof)
    # inclinometer: first-order lag of the true angle, plus offset
    th_meas = th_true.copy()
    if err.tilt_lag_s > 0:
        alpha = (1.0 / prof.sample_hz) / (err.tilt_lag_s + 1.0 / prof.sample_hz)
        for k in range(1, len(th_meas)):
            th_meas[k] = th_meas[k - 1] + alpha * (th_true[k] - th_meas[k - 1])
    th_meas = th_meas + err.tilt_offset_deg * DEG
    # the tilting and lowering ramps pass the same angles (to rounding): one solve for both
    uniq, inv = np.unique(np.round(th_true, 12), return_inverse=True)
    high_u, low_u = group_loads(vehicle, uniq, conventions)
    high, low = high_u[inv], low_u[inv]
    sigma = err.load_noise_fs * err.full_scale_n
    groups: list[GroupRecord] = []
    for gi, name in enumerate(("front", "tractor_rear", "trailer")):
        H = high[:, gi].copy()
        L = low[:, gi].copy()
        if err.hysteresis_rel > 0:
            transfer = float(high[0, gi] - high_u[-1, gi])
            band = err.hysteresis_rel * transfer
            sgn = np.array([1.0 if d == "up" else -1.0 if d == "down" else 0.0 for d in direction])
            H = H + sgn * band  # friction holds the high side up while tilting, down while lowering
            L = L - sgn * band
        tare_now = err.pad_tare_n * np.cos(th_true)
        cells = []
        for side in (H, L):
            for _ in range(2):  # front and rear cell of the pad share the load
                cells.append(0.5 * side + 0.5 * tare_now - 0.5 * err.pad_tare_n + rng.normal(0.0, sigma, len(t)))
        zero_mask = np.array([d == "hold" for d in direction]) & (th_true == 0.0)
        zh = float((cells[0] + cells[1])[zero_mask].mean())
        zl = float((cells[2] + cells[3])[zero_mask].mean())
        tilt = None
        if name != "front":
            tilt = TiltSamples(
                t_s=tuple(map(float, t)),
                theta_deg=tuple(map(float, th_meas / DEG)),
                high_front_n=tuple(map(float, cells[0])),
                high_rear_n=tuple(map(float, cells[1])),
                low_front_n=tuple(map(float, cells[2])),
                low_rear_n=tuple(map(float, cells[3])),
                direction=tuple(direction),
            )
        groups.append(GroupRecord(name, axle_geometry(vehicle, gi), zh, zl, tilt))
    return Recording(
        station={
            "id": "SIM",
            "name": "synthetic",
            "pad_tare_n": {"high": err.pad_tare_n, "low": err.pad_tare_n},
            "indicator_zeroed_on_empty_deck": True,
            "model": {"conventions": rm.conventions(conventions).name},
        },
        inspection={"id": seed, "vehicle_id": vehicle_id, "vehicle_class": vehicle_class, "operator": "synthetic"},
        groups=tuple(groups),
        entries=entries,
        truth={"ZS3_m": vehicle.ZS3, "title": vehicle.title},
    )


def roll_gradient_deg_per_g(vehicle: Vehicle) -> float:
    """Trailer sprung-mass roll per g of lateral acceleration at small angles, deg/g (from tilt mode at 1 deg)."""
    th = np.array([1.0 * DEG])
    P = rm.model_arrays([vehicle]).scaled_loads(np.cos(th))
    z = np.zeros((1, rm.N_Z))
    z[:, rm.IDX_A] = math.tan(th[0])
    z, _ = rm.newton(P, z, rm.TILT_UNKNOWNS)
    return float(z[0, rm.IDX_P3] / DEG / math.tan(th[0]))


def with_friction_on_lowering(rec: Recording, band_rel: float, dead_share: float = 0.4) -> Recording:
    """The lowering pass as a suspension with Coulomb friction reads it: when the motion reverses, the springs lock
    and the high-side load stays where it was until the friction band (`band_rel` of the group's load transfer at
    the top) is crossed over the first `dead_share` of the lowering, then follows the elastic curve offset by the
    band. The tilting pass stays elastic (the independent recordings of issue 10: down slope ~5% below up)."""
    groups = []
    for g in rec.groups:
        if g.tilt is None:
            groups.append(g)
            continue
        t = g.tilt
        hf, hr = np.array(t.high_front_n), np.array(t.high_rear_n)
        lf, lr = np.array(t.low_front_n), np.array(t.low_rear_n)
        idx = np.flatnonzero(np.array([d == "down" for d in t.direction]))
        transfer = float((hf + hr)[:10].mean() - (hf + hr).min())
        band = band_rel * transfer
        k_dead = int(dead_share * len(idx))
        ramp = np.ones(len(idx))
        ramp[:k_dead] = np.linspace(0.0, 1.0, k_dead)
        add = np.zeros(len(hf))
        add[idx] = -band * ramp  # friction holds the high side down while the deck lowers
        hf, hr, lf, lr = hf + 0.5 * add, hr + 0.5 * add, lf - 0.5 * add, lr - 0.5 * add
        tilt = TiltSamples(
            t_s=t.t_s,
            theta_deg=t.theta_deg,
            high_front_n=tuple(map(float, hf)),
            high_rear_n=tuple(map(float, hr)),
            low_front_n=tuple(map(float, lf)),
            low_rear_n=tuple(map(float, lr)),
            direction=t.direction,
        )
        groups.append(replace(g, tilt=tilt))
    return replace(rec, groups=tuple(groups))
