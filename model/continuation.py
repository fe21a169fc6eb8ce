"""Pseudo-arclength continuation of the roll model's equilibrium path, one vehicle or many (vectorised).

The path is the one-parameter family of solutions of 15 equations in 16 unknowns x (level ground: a and the 15
coordinates; tilt mode: the deck angle and the 15 coordinates). It is followed by arclength in scaled variables
(angles in rad, lengths in m, 1 g counted as ARC_WEIGHT_A rad), so that it goes on where the trailer roll turns
back (a fold: the trailer roll peaks while the fifth wheel works through its lash) and "no equilibrium" only
means the solution set really ends. Each step: tangent predictor, Newton corrector on the hyperplane normal to the
tangent, residual below 1e-11 relative. The tangent keeps the sign of det [J / w; t] (`orientation`), not merely its
agreement with the previous tangent: where a law's kink turns the path by more than 90 degrees (the fifth wheel
reaching its separation moment) the latter points the follower back down the path it came. A wheel lift between
two points is located by Newton on the equations plus "lift margin = 0" (16 x 16), with bisection on the hyperplane
offset as the fallback, so it does not depend on the step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .rollmodel import kernel

Array = NDArray[np.float64]

ARC_WEIGHT_A = 0.1  # 1 g of lateral acceleration counts as 0.1 rad of arclength
N_X = 16
TOL = 1e-11
MIN_STEP_FRACTION = 1.0 / 64
CORRECTOR_ITER = 12  # a good predictor converges in 3-5; more means a kink: a shorter step does better
DIP_MARGIN = 0.02  # a margin interpolated this close to zero inside a step is looked at with shorter steps
LIFT_TOL = 1e-9  # a wheel whose load is below this fraction of its static load has lifted (it may stay on the edge)
LOCATE_FRACTION = 1.0 / 8  # a lift is located within a step no longer than this fraction of the full one
MAX_LIFT_RETRIES = 12  # shorter steps towards one lift before it is taken where the last step placed it
END_LIFT_MARGIN = 2e-3  # a path that ends this close to a wheel lift ends at it (a corner of the laws)
MAX_STEP_X0 = 0.05
RETRACE_COS = 0.8  # a corner turn within 37 deg of straight back is the incoming path, not a new branch
MAX_DEVIATION = 0.5  # largest accepted corrector displacement off the predictor, in units of the step


def arc_weights(first: float = ARC_WEIGHT_A) -> Array:
    w = np.ones(N_X)
    w[0] = first
    return w


class PathSystem(Protocol):
    """One vehicle's equations on the path: residual (15,) and Jacobian (15,16) at x (16,), scale of the residual,
    lift margins (3,) and the margin's gradient (16,)."""

    scale: float

    def residual_jacobian(self, x: Array) -> tuple[Array, Array]: ...

    def lift_margins(self, x: Array) -> list[float]: ...

    def margin_gradient(self, x: Array, i: int) -> Array: ...


def newton_augmented(
    system: PathSystem,
    x: Array,
    extra: Callable[[Array], tuple[float, Array]],
    max_iter: int = 30,
) -> tuple[Array, bool]:
    """Newton on [equations = 0; extra(x) = 0] (16 x 16), damped like rollmodel.newton."""
    x, ok, _ = newton_augmented_j(system, x, extra, max_iter)
    return x, ok


class LinearRow:
    """The extra equation c . x = target: value and gradient at x."""

    axle = -1

    def __init__(self, c: Array, target: float):
        self.c, self.target = c, target

    def __call__(self, x: Array) -> tuple[float, Array]:
        return float(self.c @ x) - self.target, self.c


class MarginRow:
    """The extra equation "lift margin of axle i = 0" of `system`: value and gradient at x."""

    c = None
    target = 0.0

    def __init__(self, system: PathSystem, i: int):
        self.system, self.axle = system, i

    def __call__(self, x: Array) -> tuple[float, Array]:
        return self.system.lift_margins(x)[self.axle], self.system.margin_gradient(x, self.axle)


def newton_augmented_j(
    system: PathSystem,
    x: Array,
    extra: Callable[[Array], tuple[float, Array]],
    max_iter: int = 30,
) -> tuple[Array, bool, Array]:
    """newton_augmented, also returning the equations' Jacobian (15,16) at the result (by the system's compiled
    kernel, `newton_extra`, where it has one and the extra row is one it knows)."""
    fast = getattr(system, "newton_extra", None)
    if fast is not None and (
        isinstance(extra, LinearRow) or (isinstance(extra, MarginRow) and extra.system is system)
    ):
        res = fast(x, extra.c, extra.target, extra.axle, max_iter)
        if res is not None and res[1]:
            return res  # type: ignore[no-any-return]
        # not converged by the kernel (its block elimination rounds otherwise than LAPACK): the reference decides
    x = x.copy()

    sc = system.scale

    def ev(xx: Array) -> tuple[Array, Array, float]:
        G, J = system.residual_jacobian(xx)
        r, g = extra(xx)
        F = np.empty(N_X)
        F[:-1] = G
        F[-1] = r * sc
        A = np.empty((N_X, N_X))
        A[:-1] = J
        A[-1] = g * sc
        return F, A, float(np.abs(F).max()) / sc

    F, A, err = ev(x)
    for _ in range(max_iter):
        if err < TOL:
            return x, True, A[:-1]
        try:
            dx = np.linalg.solve(A, -F)
        except np.linalg.LinAlgError:
            return x, False, A[:-1]
        frac, accepted = 1.0, False
        A_full: Array | None = None
        for _half in range(6):
            trial = x + frac * dx
            Ft, At, et = ev(trial)
            if A_full is None:
                A_full = At
            if et < err:
                x, F, A, err, accepted = trial, Ft, At, et, True
                break
            frac *= 0.5
        if not accepted and A_full is not None:
            # at a kink of the piecewise-linear laws the solution lies on the other side: Newton from here with
            # the other side's Jacobian (taken at the full step), else the full step itself
            try:
                dx2 = np.linalg.solve(A_full, -F)
                F2, A2, e2 = ev(x + dx2)
                if e2 < err:
                    x, F, A, err, accepted = x + dx2, F2, A2, e2, True
            except np.linalg.LinAlgError:
                pass
        if not accepted:
            x = x + dx
            F, A, err = ev(x)
        if not np.isfinite(err):
            return x, False, A[:-1]
    return x, err < TOL, A[:-1]


def tangent(J: Array, prev: Array, w: Array) -> Array:
    """Unit tangent of the path in scaled variables (x * w), oriented along `prev` (scaled)."""
    k = kernel()
    if k is not None:
        tk, ok, _ = k.tangent(np.ascontiguousarray(J, dtype=float), np.ascontiguousarray(prev, dtype=float), w)
        if not ok:
            raise np.linalg.LinAlgError("Singular matrix")
        return tk  # type: ignore[no-any-return]
    A = np.vstack([J / w, prev])
    b = np.zeros(N_X)
    b[-1] = 1.0
    t = np.asarray(np.linalg.solve(A, b), dtype=np.float64)
    return t / float(np.linalg.norm(t))


def oriented_tangent(J: Array, prev: Array, w: Array, orient: float) -> Array:
    """tangent(J, prev, w) turned to keep the orientation `orient` (the sign of det [J / w; t])."""
    k = kernel()
    if k is not None:  # one factorisation gives both (kernel.tangent)
        tk, ok, sgn = k.tangent(np.ascontiguousarray(J, dtype=float), np.ascontiguousarray(prev, dtype=float), w)
        if not ok:
            raise np.linalg.LinAlgError("Singular matrix")
        return tk * (orient * sgn)  # type: ignore[no-any-return]
    t = tangent(J, prev, w)
    return t * orient * orientation(J, t, w)


def orientation(J: Array, t: Array, w: Array) -> float:
    """Sign of det [J / w; t]: the path's orientation, which the tangent keeps through folds and through the corners
    of the piecewise laws alike (where the Jacobian jumps and the path may turn by more than 90 degrees, so that the
    tangent's agreement with the previous one no longer tells forward from back)."""
    k = kernel()
    if k is not None:
        return float(k.orientation(np.ascontiguousarray(J, dtype=float), np.ascontiguousarray(t, dtype=float), w))
    return 1.0 if float(np.linalg.det(np.vstack([J / w, t]))) >= 0.0 else -1.0


def initial_step(t: Array, step: float, param: int, w: Array) -> float:
    """Arclength step that advances x[param] by `step` where the path is regular, but x[0] (the acceleration, g,
    or the deck angle, rad) by at most MAX_STEP_X0 (a stiff vehicle barely rolls)."""
    return min(step / max(abs(float(t[param])), 1e-3), MAX_STEP_X0 * float(w[0]) / max(abs(float(t[0])), 1e-12))


@dataclass
class PathPoint:
    x: Array
    t: Array  # unit tangent, scaled variables
    event: int | None = None  # axle index (0-2) whose lift this point is


class Follower:
    """Follows one vehicle's path from an equilibrium x0 in the direction of increasing x[param]."""

    def __init__(self, system: PathSystem, x0: Array, step: float, param: int, w: Array | None = None):
        self.sys = system
        self.w = arc_weights() if w is None else w
        self.param = param
        e = np.zeros(N_X)
        e[param] = 1.0
        _, J = system.residual_jacobian(x0)
        t = tangent(J, e, self.w)
        self.orient = orientation(J, t, self.w)
        self.point = PathPoint(x0, t)
        self.ds0 = initial_step(t, step, param, self.w)
        self.ds = self.ds0
        self.turned = False  # the last advance turned a corner of the laws

    def corrector(self, x_from: Array, t: Array, sigma: float, guess: Array) -> tuple[Array, bool]:
        """Equilibrium on the hyperplane t . (x w - x_from w) = sigma."""
        x, ok, _ = self._corrector(x_from, t, sigma, guess)
        return x, ok

    def _corrector(self, x_from: Array, t: Array, sigma: float, guess: Array) -> tuple[Array, bool, Array]:
        c = t * self.w
        return newton_augmented_j(self.sys, guess, LinearRow(c, float(c @ x_from) + sigma), CORRECTOR_ITER)

    def advance(self) -> PathPoint | None:
        """One accepted step (halving it on failure); None when the path ends (no equilibrium beyond)."""
        pt = self.point
        self.turned = False
        while True:
            pred = pt.x + self.ds * pt.t / self.w
            x, ok, J = self._corrector(pt.x, pt.t, self.ds, pred)
            # a corrector that lands far from the predictor (a sharp turn, or the hyperplane cutting the path
            # again beyond a small loop of folds) may have jumped a piece of the path: retry shorter
            if ok and float(np.linalg.norm((x - pred) * self.w)) > MAX_DEVIATION * self.ds:
                ok = self.ds <= self.ds0 * MIN_STEP_FRACTION
            if ok:
                try:
                    t = oriented_tangent(J, pt.t, self.w, self.orient)
                except np.linalg.LinAlgError:
                    t = pt.t
                # the step must progress along the path's own direction at its end; a chord against the new
                # tangent jumped a corner of more than 90 deg (onto the far leg, facing back): retry shorter
                if float(((x - pt.x) * self.w) @ t) <= 0.0 and self.ds > self.ds0 * MIN_STEP_FRACTION:
                    self.ds *= 0.5
                    continue
                new = PathPoint(x, t)
                self.last = (pt, self.ds)
                self.point = new
                self.ds = min(2.0 * self.ds, self.ds0)
                return new
            if self.ds <= self.ds0 * MIN_STEP_FRACTION:
                return self._turn_corner(pt)
            self.ds *= 0.5

    def _turn_corner(self, pt: PathPoint) -> PathPoint | None:
        """The path turns a corner of more than 90 degrees at a kink of the laws (e.g. the fifth wheel reaching its
        separation moment where the acceleration falls back through the lash): no hyperplane ahead of the
        incoming tangent cuts it. Take the tangent of the law's other side (the null direction of the Jacobian a
        little past the kink) in the orientation that does not retrace the incoming path."""
        _, J0 = self.sys.residual_jacobian(pt.x)
        for reach in (2.0, 8.0, 32.0):
            probe = pt.x + reach * self.ds0 * MIN_STEP_FRACTION * pt.t / self.w
            _, J1 = self.sys.residual_jacobian(probe)
            if np.array_equal(J1 == 0, J0 == 0) and float(np.max(np.abs(J1 - J0))) <= 1e-9 * float(np.max(np.abs(J0))):
                continue  # same regime: no kink within reach
            t_far = np.linalg.svd(J1 / self.w)[2][-1]
            # both orientations; of those that are not the incoming path, the one that turns least
            best: tuple[float, Array, Array, Array, float] | None = None
            for sign in (1.0, -1.0):
                t = sign * t_far
                if float(t @ pt.t) < -RETRACE_COS:
                    continue  # back along the way we came
                for ds in (self.ds0 / 8, self.ds0 / 32):
                    x, ok, J = self._corrector(pt.x, t, ds, pt.x + ds * t / self.w)
                    if not ok:
                        continue
                    d = (x - pt.x) * self.w
                    cos_in = float(d @ pt.t) / max(float(np.linalg.norm(d)), 1e-300)
                    if cos_in >= -RETRACE_COS and (best is None or cos_in > best[0]):
                        best = (cos_in, x, J, t, ds)
                    break
            if best is not None:
                _, x, J, t, ds = best
                try:
                    t_new = tangent(J, t, self.w)
                    self.orient = orientation(J, t_new, self.w)  # the corner's choice of direction re-bases it
                except np.linalg.LinAlgError:
                    t_new = t
                new = PathPoint(x, t_new)
                self.last = (PathPoint(pt.x, t), ds)
                self.point = new
                self.ds = ds
                self.turned = True
                return new
        return None

    def locate(
        self, p0: PathPoint, ds: float, x1: Array, fn: Callable[[Array], tuple[float, Array]]
    ) -> tuple[Array, float] | None:
        """The point between p0 and x1 (one step ds apart) where fn (value, gradient) is zero, and its offset
        along p0's tangent: Newton on the equations plus fn = 0, else regula falsi on the hyperplane offset.
        None if neither finds it (the caller retries with a shorter step)."""
        m0 = fn(p0.x)[0]
        m1 = fn(x1)[0]
        f = m0 / (m0 - m1) if m0 != m1 else 0.5
        guess = p0.x + f * (x1 - p0.x)
        c = p0.t * self.w
        reach = 1.5 * max(ds, float(np.linalg.norm((x1 - p0.x) * self.w)))
        for start in (guess, p0.x, x1):
            x, ok = newton_augmented(self.sys, start, fn)
            if not ok:
                continue
            sigma = float(c @ (x - p0.x))
            if -1e-9 * ds <= sigma <= ds * (1 + 1e-9):
                return x, sigma
            # past a corner of the laws (the lift itself may be the corner) the point lies off this step's
            # hyperplanes but next to it
            if float(np.linalg.norm((x - p0.x) * self.w)) <= reach:
                return x, min(max(sigma, 0.0), ds)
        lo, hi, flo, fhi = 0.0, ds, m0, m1
        xlo, xhi = p0.x, x1
        side = 0
        for _ in range(80):
            s = lo + (hi - lo) * min(max(flo / (flo - fhi), 0.02), 0.98)
            g = xlo + (s - lo) / (hi - lo) * (xhi - xlo)
            xs, ok = self.corrector(p0.x, p0.t, s, g)
            if not ok:
                s = 0.5 * (lo + hi)
                xs, ok = self.corrector(p0.x, p0.t, s, xlo + 0.5 * (xhi - xlo))
                if not ok:
                    break
            fs = fn(xs)[0]
            if abs(fs) < 1e-10:
                return xs, s
            if hi - lo < 1e-12 * ds:
                break
            if fs * flo > 0:
                lo, flo, xlo = s, fs, xs
                if side == 1:
                    fhi *= 0.5
                side = 1
            else:
                hi, fhi, xhi = s, fs, xs
                if side == -1:
                    flo *= 0.5
                side = -1
        return None


def dips(m0: float, m1: float, d0: float, d1: float) -> bool:
    """A lift margin positive at both ends of a step but falling at its start and rising at its end (d0, d1: its
    change along the tangents over the step) whose cubic interpolation comes near zero inside the step: the wheel
    may touch off and back within it."""
    if not (m0 > 0 and m1 > 0 and d0 < 0 < d1):
        return False
    t = np.linspace(0.0, 1.0, 17)
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    return bool(np.min(h00 * m0 + h10 * d0 + h01 * m1 + h11 * d1) < DIP_MARGIN)


def dips_many(m0: Array, m1: Array, d0: Array, d1: Array) -> NDArray[np.bool_]:
    """`dips` for arrays of steps."""
    t = np.linspace(0.0, 1.0, 17)[None, :]
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    low = np.min(h00 * m0[:, None] + h10 * d0[:, None] + h01 * m1[:, None] + h11 * d1[:, None], axis=1)
    out: NDArray[np.bool_] = (m0 > 0) & (m1 > 0) & (d0 < 0) & (d1 > 0) & (low < DIP_MARGIN)
    return out


def _slope(system: PathSystem, x: Array, i: int, v: Array) -> float:
    """margin_gradient(x, i) . v."""
    fast = getattr(system, "margin_slope", None)
    if fast is not None:
        return float(fast(x, i, v))
    return float(system.margin_gradient(x, i) @ v)


def _may_dip(
    system: PathSystem, axles: list[int], m0: list[float], m1: list[float], p0: PathPoint, p1: PathPoint, w: Array,
    ds: float,
) -> bool:  # fmt: skip
    """`dips` for any of `axles` over the step p0 -> p1 (ds long); the end slope first: it is rarely rising."""
    v0: Array | None = None
    v1 = p1.t / w
    for i in axles:
        if not (m0[i] > 0 and m1[i] > 0):
            continue
        d1 = _slope(system, p1.x, i, v1) * ds
        if not d1 > 0:
            continue
        if v0 is None:
            v0 = p0.t / w
        if dips(m0[i], m1[i], _slope(system, p0.x, i, v0) * ds, d1):
            return True
    return False


def margin_fn(system: PathSystem, i: int) -> Callable[[Array], tuple[float, Array]]:
    """Axle i's lift margin and its gradient, as a function of x."""
    return MarginRow(system, i)


def level_fn(index: int, value: float) -> Callable[[Array], tuple[float, Array]]:
    """x[index] - value and its gradient."""
    g = np.zeros(N_X)
    g[index] = 1.0
    return LinearRow(g, value)


def equilibrium_path(
    system: PathSystem,
    x0: Array,
    step: float,
    param: int,
    stop_index: int,
    stop_value: float,
    max_lifts: int = 2,
    back_index: int = 0,
) -> tuple[list[Array], list[int | None], str | None, Follower]:
    """States along the path from x0 (arclength, oriented by increasing x[param]), with the lift events located
    (a state per event, in path order). Stops after `max_lifts` lifts, when x[stop_index] exceeds stop_value, or
    where the path ends or turns back below x[back_index] = 0. Returns (states, the lifting axle of each state or
    None, why the path ended if it ended by itself, the follower)."""
    fol = Follower(system, x0, step, param)
    states: list[Array] = [x0]
    events: list[int | None] = [None]
    lifted: set[int] = set()
    ended: str | None = None
    max_steps = int(8 * abs(stop_value) / step) + 400
    retries = 0
    for _ in range(max_steps):
        prev = fol.point
        new = fol.advance()
        if new is None:
            ended = "no equilibrium beyond this point of the path (the vehicle has lost its roll stiffness)"
            # the path may end at a wheel lift: the laws turn a corner there that no step gets round
            m = system.lift_margins(prev.x)
            near = [i for i in range(3) if i not in lifted and m[i] < END_LIFT_MARGIN]
            if near:
                i = min(near, key=lambda k: m[k])
                x_ev, ok = newton_augmented(system, prev.x, margin_fn(system, i))
                if ok:
                    states.append(x_ev)
                    events.append(i)
                    lifted.add(i)
                    ended = "no equilibrium beyond this wheel lift (the path of equilibria ends at it)"
            break
        p0, ds = fol.last
        m_old, m_new = system.lift_margins(prev.x), system.lift_margins(new.x)
        if fol.turned:
            # a corner at (a hair before) a wheel lift is the lift: the wheel's contact is the kink turned
            near = [i for i in range(3) if i not in lifted and m_old[i] < END_LIFT_MARGIN]
            if near:
                i = min(near, key=lambda k: m_old[k])
                x_ev, ok = newton_augmented(system, prev.x, margin_fn(system, i))
                if ok:
                    states.append(x_ev)
                    events.append(i)
                    lifted.add(i)
                    if len(lifted) >= max_lifts:
                        return states, events, None, fol
        crossing = [i for i in range(3) if i not in lifted and m_old[i] > LIFT_TOL >= m_new[i]]
        retries = retries + 1 if crossing else 0
        stuck = retries > MAX_LIFT_RETRIES  # the corners of the laws around this lift keep sending it back
        if (
            not stuck
            and ds > fol.ds0 * MIN_STEP_FRACTION
            and _may_dip(system, [i for i in range(3) if i not in lifted], m_old, m_new, p0, new, fol.w, ds)
        ):
            fol.point, fol.ds = p0, 0.5 * ds  # the margin may touch zero inside the step: look closer
            continue
        if not stuck and ds > fol.ds0 * LOCATE_FRACTION and crossing:
            fol.point, fol.ds = p0, 0.5 * ds  # a lift within the step: close in on the first one
            continue
        found = []
        lost = False
        for i in crossing:
            loc = fol.locate(p0, ds, new.x, margin_fn(system, i))
            if loc is None:
                lost = True
                break
            found.append((loc[1], i, loc[0]))
        if lost and not stuck and ds > fol.ds0 * MIN_STEP_FRACTION:
            fol.point, fol.ds = p0, 0.5 * ds  # the lift could not be placed within this step: a shorter one
            continue
        if lost:
            # not placed even within the shortest step (a corner of the laws at the lift): the wheel lifts
            # between these two points, 1/64 of a step apart; the last point before it stands for it
            found = [(0.0, i, p0.x) for i in range(3) if i not in lifted and m_old[i] > LIFT_TOL >= m_new[i]]
        for _sigma, i, x_ev in sorted(found, key=lambda f: f[0]):
            states.append(x_ev)
            events.append(i)
            lifted.add(i)
            if len(lifted) >= max_lifts:
                return states, events, None, fol
        states.append(new.x)
        events.append(None)
        if new.x[stop_index] > stop_value:
            break
        if new.x[back_index] < 0 and new.x[param] < 0:
            ended = "the path of equilibria turns back to the upright state without a wheel lift"
            break
    else:
        ended = "the path of equilibria winds on without reaching a wheel lift"
    return states, events, ended, fol
