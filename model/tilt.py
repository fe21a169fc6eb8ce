"""Tilt mode of the roll model: the whole vehicle standing on a deck tilted by theta.

On the deck the vehicle sees a normal component W cos(theta) and a lateral component W sin(theta) of every
weight: the level-ground model with every weight scaled by cos(theta) and a lateral acceleration of
tan(theta) g (report, and design note MEASUREMENT-NOTES). The high side is the raised side (the inside of the
level-ground model); loads are normal to the deck, as the pads' load cells measure them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from . import rollmodel as rm
from .units import DEG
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
    if not ok:  # follow the tilting path (through snap-throughs) to this angle
        out = tilt_states(P, np.array([theta]))[0]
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
    if not ok.all():
        z, ok = _path_fallback(P, thetas, z, ok)
    F = rm.tyre_forces(Pt, z)
    return F[:, :, :2].sum(axis=2), F[:, :, 2:].sum(axis=2), ok


def _path_fallback(P: rm.ModelArrays, thetas: Array, z: Array, ok: rm.Index) -> tuple[Array, rm.Index]:
    """Solve the failed (vehicle, angle) pairs by following the tilt path of each vehicle concerned."""
    z = z.copy()
    ok = ok.copy()
    bad = np.flatnonzero(~ok)
    # group the failures by identical vehicle rows (P may hold one vehicle repeated per angle)
    for k in bad:
        Pk = rm.subset(P, np.array([k]))
        try:
            z[k] = tilt_states(Pk, np.array([thetas[k]]))[0]
            ok[k] = True
        except TiltError:
            ok[k] = False
    return z, ok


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


# --- the tilting path: follows the vehicle through snap-throughs (e.g. fifth wheel separation and lash) ---


class _TiltPath:
    """Equilibrium on the deck parametrised by the trailer roll p3, with the deck angle theta unknown.

    Tilting up, the vehicle follows this path; where theta(p3) has a local maximum (a snap-through) it jumps
    forward to the next point of the path at the same angle, so the physical state at a deck angle is the
    first point of the path that reaches it."""

    def __init__(self, P: rm.ModelArrays):
        self.C = rm.columns(P, scalar=True)
        self.scale = float(P.W[0].sum())
        self.unknowns = np.arange(1, 15)  # coordinates but p3

    def _eval(self, z: Array, theta: float) -> tuple[Array, Array]:
        c, t = math.cos(theta), math.tan(theta)
        zz = z.copy()
        zz[rm.IDX_A] = t
        jac: dict[tuple[int, int], Any] = {}
        G = np.array(rm.generic_equations(rm._FloatOps, replace(self.C, load_scale=c), zz.tolist(), jac))
        G_el = np.array(rm.generic_equations(rm._FloatOps, replace(self.C, load_scale=0.0), zz.tolist(), None))
        J = np.zeros((rm.N_EQ, rm.N_Z))
        for (e, v), val in jac.items():
            J[e, v] = val
        loads = (G - G_el) / c
        dtheta = J[:, rm.IDX_A] / (c * c) - loads * math.sin(theta)
        A = np.column_stack([dtheta, J[:, self.unknowns]])
        return G, A

    def solve(self, p3: float, z: Array, theta: float) -> tuple[Array, float, bool]:
        z = z.copy()
        z[rm.IDX_P3] = p3
        for _ in range(40):
            G, A = self._eval(z, theta)
            err = float(np.max(np.abs(G))) / self.scale
            if err < 1e-11:
                return z, theta, True
            try:
                dx = np.linalg.solve(A, -G)
            except np.linalg.LinAlgError:
                return z, theta, False
            theta += float(dx[0])
            z[self.unknowns] += dx[1:]
            if not (0.0 <= theta < 1.2):
                return z, theta, False
        return z, theta, False

    def walk(
        self, theta_max: float, step: float = 0.25 * DEG, p3_max: float = 30 * DEG
    ) -> list[tuple[float, float, Array]]:
        """Points (p3, theta, z) from the level deck until theta first reaches theta_max."""
        z = np.zeros(rm.N_Z)
        pts = [(0.0, 0.0, z)]
        theta, p3, h = 0.0, 0.0, step
        while pts[-1][1] < theta_max and p3 < p3_max:
            guess = pts[-1][2]
            th_guess = (
                pts[-1][1]
                if len(pts) < 2
                else pts[-1][1] + (pts[-1][1] - pts[-2][1]) * h / max(pts[-1][0] - pts[-2][0], 1e-12)
            )
            zn, thn, ok = self.solve(p3 + h, guess, max(th_guess, 0.0))
            if not ok:
                if h > step / 64:
                    h /= 2
                    continue
                raise TiltError(f"the tilt path ends at a trailer roll of {math.degrees(p3):.2f} deg")
            p3 += h
            h = step
            theta = thn
            pts.append((p3, theta, zn))
        return pts


def tilt_states(P: rm.ModelArrays, thetas: Array) -> Array:
    """Equilibrium states (N,16) of one vehicle at deck angles `thetas` reached by tilting up from level."""
    th = np.asarray(thetas, dtype=float)
    path = _TiltPath(P)
    pts = path.walk(float(th.max()) if th.size else 0.0)
    ths = np.array([p[1] for p in pts])
    reached = np.maximum.accumulate(ths)  # the deck only tilts up: jump forward past local maxima
    out = np.empty((th.size, rm.N_Z))
    for k, target in enumerate(th):
        j = int(np.searchsorted(reached, target))
        j = min(max(j, 1), len(pts) - 1)
        lo, hi = pts[j - 1], pts[j]
        w = 0.0 if hi[1] == lo[1] else min(max((target - lo[1]) / (hi[1] - lo[1]), 0.0), 1.0)
        guess = lo[2] + w * (hi[2] - lo[2])
        Pt = P.scaled_loads(math.cos(target))
        sysm = rm.ScalarSystem(Pt)
        guess[rm.IDX_A] = math.tan(target)
        z, ok = sysm.newton(guess, rm.TILT_UNKNOWNS)
        if not ok:
            raise TiltError(f"no static equilibrium at a deck angle of {math.degrees(target):.2f} deg")
        out[k] = z
    return out
