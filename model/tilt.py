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

from . import rollmodel as rm
from .continuation import equilibrium_path, level_fn, newton_augmented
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


def tilt_loads(vehicle: Vehicle, theta_rad: float, conventions: str | rm.Conventions | None = None) -> TiltLoads:
    """Deck-normal high- and low-side loads of every axle group at deck angle theta_rad (>= 0)."""
    P = rm.model_arrays([vehicle], conventions)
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
    return rm.repeat(P, n)


def tilt_loads_many(
    vehicle: Vehicle, thetas: Sequence[float] | Array, conventions: str | rm.Conventions | None = None
) -> tuple[Array, Array]:
    """High (N,3) and low (N,3) deck-normal loads (N) of one vehicle at many deck angles (rad), vectorised."""
    th = np.asarray(thetas, dtype=float)
    high, low, ok = tilt_loads_arrays(rm.model_arrays([vehicle], conventions), th)
    if not ok.all():
        bad = float(np.degrees(th[~ok].min()))
        raise TiltError(f"no static equilibrium at deck angles from {bad:.2f} deg: the vehicle tips")
    return high, low


def tilt_lift_angle(
    vehicle: Vehicle, max_deg: float = 45.0, conventions: str | rm.Conventions | None = None
) -> tuple[float, int]:
    """Deck angle (rad) at which the high-side wheels of the first group leave the deck, and that axle (1-3).

    The deck tilts up, so where the path's deck angle peaks before the lift (a snap-through) the lift happens at
    that peak. Raises TiltError if the path of equilibria ends before any wheel lifts."""
    P = rm.model_arrays([vehicle], conventions)
    system = TiltSystem(P)
    states, events, ended, _ = equilibrium_path(
        system, _level_state(P, vehicle.title), TILT_STEP, rm.IDX_P3, 0, max_deg * DEG, max_lifts=1
    )
    for k, ev in enumerate(events):
        if ev is not None:
            theta = max(float(x[0]) for x in states[: k + 1])
            return theta, ev + 1
    if ended is not None:
        top = max(float(x[0]) for x in states)
        raise TiltError(
            f"{vehicle.title}: the equilibrium on the deck is lost at {math.degrees(top):.2f} deg before any "
            f"wheel lifts ({ended})"
        )
    raise TiltError(f"{vehicle.title}: no wheel lift below a deck angle of {max_deg} deg")


# --- the tilting path: followed by arclength through snap-throughs (e.g. fifth wheel separation and lash) ---

TILT_STEP = 0.25 * DEG


class TiltSystem:
    """The deck's equilibrium with the deck angle theta as x[0] in place of a (a = tan theta, weights x cos theta):
    the interface model.continuation follows."""

    def __init__(self, P: rm.ModelArrays):
        self.C = rm.columns(P, scalar=True)
        self.C0 = replace(self.C, load_scale=0.0)
        self.base = rm.ScalarSystem(P)
        self.scale = float(P.W[0].sum())

    def residual_jacobian(self, x: Array) -> tuple[Array, Array]:
        theta = float(x[0])
        c = math.cos(theta)
        zz = x.tolist()
        zz[rm.IDX_A] = math.tan(theta)
        jac: dict[tuple[int, int], Any] = {}
        G = np.array(rm.generic_equations(rm._FloatOps, replace(self.C, load_scale=c), zz, jac))
        G_el = np.array(rm.generic_equations(rm._FloatOps, self.C0, zz, None))
        J = np.zeros((rm.N_EQ, rm.N_Z))
        for (e, v), val in jac.items():
            J[e, v] = val
        loads = (G - G_el) / c  # the residual is linear in the weight factor
        J[:, rm.IDX_A] = J[:, rm.IDX_A] / (c * c) - loads * math.sin(theta)
        return G, J

    def lift_margins(self, x: Array) -> list[float]:
        return self.base.lift_margins(x)

    def margin_gradient(self, x: Array, i: int) -> Array:
        return self.base.margin_gradient(x, i)


def _level_state(P: rm.ModelArrays, title: str = "vehicle") -> Array:
    z, ok = rm.ScalarSystem(P).newton(np.zeros(rm.N_Z), rm.TILT_UNKNOWNS)
    if not ok:
        raise TiltError(f"{title}: no static equilibrium on the level deck: check the spring tables")
    return z


def tilt_states(P: rm.ModelArrays, thetas: Array) -> Array:
    """Equilibrium states (N,16) of one vehicle at deck angles `thetas` reached by tilting up from level: the path
    is followed by arclength, and past a local maximum of the deck angle the deck finds the vehicle at the next
    point of the path with that angle (the state a deck tilting up reaches)."""
    th = np.asarray(thetas, dtype=float)
    out = np.empty((th.size, rm.N_Z))
    if th.size == 0:
        return out
    system = TiltSystem(P)
    states, _, _, _ = equilibrium_path(system, _level_state(P), TILT_STEP, rm.IDX_P3, 0, float(th.max()), max_lifts=4)
    ths = np.array([float(x[0]) for x in states])
    reached = np.maximum.accumulate(ths)
    for k, target in enumerate(th):
        if target > reached[-1] + 1e-12:
            raise TiltError(
                f"no static equilibrium at a deck angle of {math.degrees(target):.2f} deg: the path of "
                f"equilibria reaches {math.degrees(reached[-1]):.2f} deg at most (the vehicle tips)"
            )
        j = int(np.searchsorted(reached, target))
        j = min(max(j, 1), len(states) - 1)
        lo, hi = states[j - 1], states[j]
        wgt = 0.0 if ths[j] == ths[j - 1] else min(max((target - ths[j - 1]) / (ths[j] - ths[j - 1]), 0.0), 1.0)
        x, ok = newton_augmented(system, lo + wgt * (hi - lo), level_fn(0, float(target)))
        if not ok:
            raise TiltError(f"no static equilibrium found at a deck angle of {math.degrees(target):.2f} deg")
        z = x.copy()
        z[rm.IDX_A] = math.tan(float(target))
        out[k] = z
    return out
