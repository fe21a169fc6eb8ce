"""Tilt mode of the roll model: the whole vehicle standing on a deck tilted by theta.

On the deck the vehicle sees a normal component W cos(theta) and a lateral component W sin(theta) of every
weight: the level-ground model with every weight scaled by cos(theta) and a lateral acceleration of
tan(theta) g (report, and design note MEASUREMENT-NOTES). The high side is the raised side (the inside of the
level-ground model); loads are normal to the deck, as the pads' load cells measure them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from . import rollmodel as rm
from .vehicle import Vehicle

Array = NDArray[np.float64]


class TiltError(RuntimeError):
    """No static equilibrium on the deck at this angle (the vehicle would tip over)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


@dataclass(frozen=True)
class TiltLoads:
    """Deck-normal tyre loads per axle group (front, tractor rear, trailer), N."""

    theta_rad: float
    high_n: tuple[float, float, float]
    low_n: tuple[float, float, float]
    lifted: bool  # the high-side wheels of some group have left the deck
    sprung_roll_rad: tuple[float, float, float]  # body roll relative to the deck
    unsprung_roll_rad: tuple[float, float, float]

    @property
    def total_n(self) -> tuple[float, float, float]:
        return (
            self.high_n[0] + self.low_n[0],
            self.high_n[1] + self.low_n[1],
            self.high_n[2] + self.low_n[2],
        )


def _tilted(P: rm.ModelArrays, theta: Array) -> tuple[rm.ModelArrays, Array]:
    """Arrays with weights x cos(theta) and the state with a = tan(theta)."""
    Pt = P.scaled_loads(np.cos(theta))
    z = np.zeros((P.n, rm.N_Z))
    z[:, rm.IDX_A] = np.tan(theta)
    return Pt, z


def _solve_scalar(P: rm.ModelArrays, theta: float, guess: Array | None = None) -> tuple[rm.ScalarSystem, Array]:
    Pt, z = _tilted(P, np.array([theta]))
    sysm = rm.ScalarSystem(Pt)
    start = z[0] if guess is None else guess.copy()
    start[rm.IDX_A] = math.tan(theta)
    out, ok = sysm.newton(start, rm.TILT_UNKNOWNS)
    if not ok:
        # continuation from the level deck in small steps
        zc = z[0].copy()
        for frac in np.linspace(0.1, 1.0, 10):
            Pf, _ = _tilted(P, np.array([theta * frac]))
            sf = rm.ScalarSystem(Pf)
            zc[rm.IDX_A] = math.tan(theta * frac)
            zc, ok = sf.newton(zc, rm.TILT_UNKNOWNS)
            if not ok:
                break
        out = zc
    if not ok:
        raise TiltError(f"no static equilibrium at a deck angle of {math.degrees(theta):.2f} deg: the vehicle tips")
    return sysm, out


def _loads(sysm: rm.ScalarSystem, z: Array, theta: float) -> TiltLoads:
    F = sysm.tyre_forces(z)
    margins = sysm.lift_margins(z)
    return TiltLoads(
        theta_rad=theta,
        high_n=(F[0][0] + F[0][1], F[1][0] + F[1][1], F[2][0] + F[2][1]),
        low_n=(F[0][2] + F[0][3], F[1][2] + F[1][3], F[2][2] + F[2][3]),
        lifted=min(margins) <= 0.0,
        sprung_roll_rad=(float(z[rm.zi(0, 4)]), float(z[rm.zi(1, 4)]), float(z[rm.zi(2, 4)])),
        unsprung_roll_rad=(float(z[rm.zi(0, 2)]), float(z[rm.zi(1, 2)]), float(z[rm.zi(2, 2)])),
    )


def tilt_loads(vehicle: Vehicle, theta_rad: float) -> TiltLoads:
    """Deck-normal high- and low-side loads of every axle group at deck angle theta_rad (>= 0)."""
    P = rm.model_arrays([vehicle])
    sysm, z = _solve_scalar(P, float(theta_rad))
    return _loads(sysm, z, float(theta_rad))


def tilt_loads_arrays(P: rm.ModelArrays, thetas: Array) -> tuple[Array, Array, rm.Index]:
    """Vectorised tilt mode over vehicles x angles: P holds N vehicles (or 1, broadcast), thetas (N,).
    Returns high (N,3), low (N,3), converged (N,) bool. Loads in N."""
    thetas = np.asarray(thetas, dtype=float)
    if P.n == 1 and thetas.size > 1:
        P = _repeat(P, thetas.size)
    Pt, z = _tilted(P, thetas)
    z, ok = rm.newton(Pt, z, rm.TILT_UNKNOWNS)
    F = rm.tyre_forces(Pt, z)
    return F[:, :, :2].sum(axis=2), F[:, :, 2:].sum(axis=2), ok


def _repeat(P: rm.ModelArrays, n: int) -> rm.ModelArrays:
    kw: dict[str, Any] = {}
    for name in P.__dataclass_fields__:
        val = getattr(P, name)
        if isinstance(val, tuple):
            kw[name] = tuple(np.repeat(x, n, axis=0) for x in val)
        else:
            kw[name] = np.repeat(val, n, axis=0)
    return rm.ModelArrays(**kw)


def tilt_loads_many(vehicle: Vehicle, thetas: Sequence[float] | Array) -> tuple[Array, Array]:
    """High (N,3) and low (N,3) deck-normal loads (N) of one vehicle at many deck angles (rad), vectorised."""
    th = np.asarray(thetas, dtype=float)
    high, low, ok = tilt_loads_arrays(rm.model_arrays([vehicle]), th)
    if not ok.all():
        bad = float(np.degrees(th[~ok].min()))
        raise TiltError(f"no static equilibrium at deck angles from {bad:.2f} deg: the vehicle tips")
    return high, low


def tilt_lift_angle(vehicle: Vehicle, max_deg: float = 45.0) -> tuple[float, int]:
    """Deck angle (rad) at which the high-side wheels of the first group leave the deck, and that axle (1-3).

    Raises TiltError if the equilibrium is lost first (a snap-through, e.g. when springs go slack)."""
    P = rm.model_arrays([vehicle])

    def margin(theta: float) -> float:
        sysm, z = _solve_scalar(P, theta)
        return min(sysm.lift_margins(z))

    step = math.radians(0.5)
    lo, hi = 0.0, step
    while True:
        try:
            m_hi = margin(hi)
        except TiltError:
            # bisect for the last angle with an equilibrium
            a, b = lo, hi
            while b - a > 1e-6:
                c = 0.5 * (a + b)
                try:
                    margin(c)
                    a = c
                except TiltError:
                    b = c
            raise TiltError(
                f"{vehicle.title}: the equilibrium on the deck is lost at {math.degrees(a):.2f} deg before any "
                "wheel lifts (snap-through)"
            ) from None
        if m_hi <= 0:
            break
        lo, hi = hi, hi + step
        if hi > math.radians(max_deg):
            raise TiltError(f"{vehicle.title}: no wheel lift below a deck angle of {max_deg} deg")
    theta = brentq(margin, lo, hi, xtol=1e-10, rtol=1e-12)
    sysm, z = _solve_scalar(P, theta)
    m = sysm.lift_margins(z)
    return float(theta), int(np.argmin(m)) + 1
