"""Tilt mode of the roll model: the whole vehicle standing on a deck tilted by theta.

On the deck the vehicle sees a normal component W cos(theta) and a lateral component W sin(theta) of every
weight: the level-ground model with every weight scaled by cos(theta) and a lateral acceleration of
tan(theta) g (report, and design note MEASUREMENT-NOTES). The high side is the raised side (the inside of the
level-ground model); loads are normal to the deck, as the pads' load cells measure them.
"""

from __future__ import annotations

import copy
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import rollmodel as rm
from .continuation import arc_weights, equilibrium_path, level_fn, newton_augmented
from .errors import ModelError
from .units import DEG
from .vehicle import Vehicle

Array = NDArray[np.float64]


class TiltError(ModelError, RuntimeError):
    """No static equilibrium on the deck at this angle (the vehicle would tip over)."""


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
    """Deck-normal high- and low-side loads of every axle group at deck angle theta_rad (>= 0): the equilibrium a
    deck tilting up from level reaches (the tilting path, followed once per vehicle and kept)."""
    return _path_of(vehicle, conventions).loads(float(theta_rad))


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
    """High (N,3) and low (N,3) deck-normal loads (N) of one vehicle at many deck angles (rad), on its tilting path
    (as tilt_loads)."""
    th = np.asarray(thetas, dtype=float).reshape(-1)
    path = _path_of(vehicle, conventions)
    top = path.reach(float(th.max())) if th.size else 0.0
    if th.size and float(th.max()) > top + 1e-12:
        bad = float(np.degrees(th[th > top + 1e-12].min()))
        raise TiltError(f"no static equilibrium at deck angles from {bad:.2f} deg: the vehicle tips")
    high, low = np.empty((th.size, 3)), np.empty((th.size, 3))
    for k, t in enumerate(th):
        r = path.loads(float(t))
        high[k], low[k] = r.high_n, r.low_n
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
WARM_DEVIATION = 0.25  # a warm answer this far (in chords of its path step) from the chord's point is off the step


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
    is followed by arclength (afresh, to the largest angle), and past a local maximum of the deck angle the deck finds
    the vehicle at the next point of the path with that angle (the state a deck tilting up reaches)."""
    th = np.asarray(thetas, dtype=float)
    path = TiltPath(P, ahead_rad=0.0)
    if th.size:
        path.reach(float(th.max()))
    return np.array([path.state(float(t)) for t in th]).reshape(th.size, rm.N_Z)


class TiltPath:
    """The tilting path of ONE vehicle from level, followed by arclength once and extended on demand (to the angle
    asked plus ahead_rad), kept with its states: the equilibrium at a deck angle is Newton (equations + "deck angle =
    theta") from the path's chord across that angle, exactly as a fresh follow from level to that angle gives it.

    warm=True (a deck stepping through nearby angles): within one rising step of the path (no fold, no snap-through
    between its ends) the last answer in that step starts a fixed-angle Newton instead; the answer is kept only if
    it lies on that step (within WARM_DEVIATION chords of the chord's point), else the chord's Newton decides
    (`rejected`).
    Not thread-safe (one per simulated deck; tilt_loads' shared ones are guarded by a lock)."""

    def __init__(self, P: rm.ModelArrays, ahead_rad: float = 0.5 * DEG, warm: bool = False, title: str = "vehicle"):
        self.P = P
        self.system = TiltSystem(P)
        self.ahead_rad = float(ahead_rad)
        self.warm = warm
        self.title = title
        self._states: list[Array] = []
        self._ths = np.empty(0)
        self._reached = np.empty(0)
        self._rising = np.empty(0, dtype=bool)  # step j-1 -> j rises in angle from the highest angle so far
        self._smooth = np.empty(0, dtype=bool)
        self._stop = -math.inf  # the path is followed beyond this angle (or to its end)
        self._ended = False  # the path ends by itself: no equilibrium beyond its highest angle
        # (step, angle, state, the one before in the same step) of the last answer
        self._last: tuple[int, float, Array, tuple[float, Array] | None] | None = None
        self._w = arc_weights()
        self._chord_len = np.empty(0)
        self._base_C = self.system.C
        self._w_sum = float(P.W[0].sum())
        self.follows = 0  # times the path was (re-)followed from level
        self.warm_solves = 0
        self.chord_solves = 0
        self.rejected = 0  # warm answers off their step (the chord's answer was taken)
        c = np.cos(np.array([3.0 * DEG]))
        ref = rm.ScalarSystem(P.scaled_loads(c))
        fast = self.scaled_system(float(c[0]))
        self._fast = bool(fast.C == ref.C and fast.scale == ref.scale)  # else build each scaled system in full

    def reach(self, theta_rad: float) -> float:
        """Follow the path at least to theta_rad (rad) if it gets there; the highest deck angle it reaches (rad)."""
        if theta_rad > self._stop and not self._ended:
            # ahead by ahead_rad at least and by the angle itself when it was reached by going up: few follows
            stop = theta_rad + (max(self.ahead_rad, theta_rad) if self.ahead_rad > 0 else 0.0)
            # a longer follow from level repeats the shorter one's points (the follower is deterministic)
            x0 = self._states[0] if self._states else _level_state(self.P, self.title)
            states, _, ended, _ = equilibrium_path(self.system, x0, TILT_STEP, rm.IDX_P3, 0, stop, max_lifts=4)
            self.follows += 1
            self._states = states
            self._ths = np.array([float(x[0]) for x in states])
            self._reached = np.maximum.accumulate(self._ths)
            self._rising = np.zeros(len(states), dtype=bool)
            self._rising[1:] = (self._ths[1:] > self._ths[:-1]) & (self._ths[:-1] >= self._reached[:-1])
            self._smooth = self._rising.copy()  # a rising step between rising steps: no fold at either end
            self._smooth[1:] &= self._rising[:-1] | (np.arange(1, len(states)) == 1)
            self._smooth[:-1] &= self._rising[1:]
            self._chord_len = np.zeros(len(states))
            self._chord_len[1:] = np.linalg.norm(np.diff(np.array(states), axis=0) * self._w, axis=1)
            self._stop = stop
            self._ended = ended is not None
            self._last = None
        return float(self._reached[-1])

    def _step(self, target: float) -> int:
        top = self.reach(target)
        if target > top + 1e-12:
            raise TiltError(
                f"no static equilibrium at a deck angle of {math.degrees(target):.2f} deg: the path of "
                f"equilibria reaches {math.degrees(top):.2f} deg at most (the vehicle tips)"
            )
        j = int(np.searchsorted(self._reached, target))
        return min(max(j, 1), len(self._states) - 1)

    def _chord(self, j: int, target: float) -> Array:
        lo, hi, ths = self._states[j - 1], self._states[j], self._ths
        wgt = 0.0 if ths[j] == ths[j - 1] else min(max((target - ths[j - 1]) / (ths[j] - ths[j - 1]), 0.0), 1.0)
        out: Array = lo + wgt * (hi - lo)
        return out

    def scaled_system(self, cos_t: float) -> rm.ScalarSystem:
        """The level ScalarSystem with every weight x cos_t (= rm.ScalarSystem(P.scaled_loads(cos_t)))."""
        if not getattr(self, "_fast", True):
            return rm.ScalarSystem(self.P.scaled_loads(np.array([cos_t])))
        sysm = object.__new__(rm.ScalarSystem)
        sysm.P = self.P
        C = copy.copy(self._base_C)  # dataclasses.replace without its per-field work (C is a frozen dataclass)
        object.__setattr__(C, "load_scale", cos_t)
        sysm.C = C
        sysm.scale = self._w_sum * cos_t
        return sysm

    def state(self, theta_rad: float) -> Array:
        """Equilibrium state (16,) at deck angle theta_rad (z[IDX_A] = tan theta)."""
        return self._solve(float(theta_rad))[1]

    def _solve(self, target: float) -> tuple[rm.ScalarSystem, Array]:
        j = self._step(target)
        guess = self._chord(j, target)
        sysm = self.scaled_system(float(np.cos(np.array([target]))[0]))  # as _tilted computes it, to the bit
        last = self._last
        if self.warm and last is not None and last[0] == j and self._smooth[j]:
            _, th1, z1, prev = last
            z0 = z1.copy()
            if prev is not None and prev[0] != th1:  # secant predictor along the step
                z0 += (z1 - prev[1]) * ((target - th1) / (th1 - prev[0]))
            z0[rm.IDX_A] = math.tan(target)
            z, ok = sysm.newton(z0, rm.TILT_UNKNOWNS)
            self.warm_solves += 1
            if ok:
                dev = (z - guess) * self._w
                dev[0] = 0.0  # z holds tan(theta) where the path holds theta
                if float(np.linalg.norm(dev)) <= WARM_DEVIATION * self._chord_len[j]:
                    self._last = (j, target, z, (th1, z1))
                    return sysm, z
            self.rejected += 1
        x, ok = newton_augmented(self.system, guess, level_fn(0, target))
        self.chord_solves += 1
        if not ok:
            raise TiltError(f"no static equilibrium found at a deck angle of {math.degrees(target):.2f} deg")
        z = x.copy()
        z[rm.IDX_A] = math.tan(target)
        self._last = (j, target, z, None)
        return sysm, z

    def loads(self, theta_rad: float) -> TiltLoads:
        """tilt_loads on this path."""
        theta = float(theta_rad)
        sysm, z = self._solve(theta)
        return _loads(sysm, z, theta)


_PATHS: dict[tuple[Vehicle, str | None], TiltPath] = {}
_PATHS_LOCK = threading.Lock()
MAX_PATHS = 16


def _path_of(vehicle: Vehicle, conventions: str | rm.Conventions | None) -> _LockedPath:
    """The kept tilting path of a vehicle (cold starts only: the answer does not depend on what was asked before)."""
    if conventions is not None and not isinstance(conventions, str):
        return _LockedPath(TiltPath(rm.model_arrays([vehicle], conventions), title=vehicle.title))
    key = (vehicle, conventions)
    with _PATHS_LOCK:
        path = _PATHS.get(key)
        if path is None:
            if len(_PATHS) >= MAX_PATHS:
                _PATHS.pop(next(iter(_PATHS)))
            path = _PATHS[key] = TiltPath(rm.model_arrays([vehicle], conventions), title=vehicle.title)
    return _LockedPath(path)


class _LockedPath:
    """A shared TiltPath used under the module's lock."""

    def __init__(self, path: TiltPath):
        self.path = path

    def reach(self, theta_rad: float) -> float:
        with _PATHS_LOCK:
            return self.path.reach(theta_rad)

    def loads(self, theta_rad: float) -> TiltLoads:
        with _PATHS_LOCK:
            return self.path.loads(theta_rad)
