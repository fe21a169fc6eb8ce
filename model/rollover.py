"""Static rollover threshold of a tractor-semitrailer: exact path solver, the report's incremental scheme,
and a batch API for many perturbed vehicles.

The path is parametrised by the trailer sprung-mass roll angle (as the report does: the lateral acceleration
can fall back along it). At every point the full nonlinear equilibrium of model.rollmodel is solved by Newton
to a relative residual below 1e-11; each wheel-lift event (the inside wheels of an axle group leaving the
ground) is located by root finding on the trailer roll, so the answer does not depend on the path step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from . import rollmodel as rm
from .rigid import coupled_rigid_threshold
from .units import DEG
from .vehicle import Vehicle

AXLE_NAMES = ("front", "tractor rear", "trailer")
DEFAULT_STEP_DEG = 0.25
MAX_TRAILER_ROLL_DEG = 20.0
MARCH_NEWTON_ITER = 12
EVENT_XTOL_RAD = 1e-7  # ~6e-6 deg of trailer roll: far below 1e-4 g


class SolverError(RuntimeError):
    """The equilibrium could not be found where it must exist (the static state); names the cause."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


@dataclass(frozen=True)
class PathPoint:
    """One equilibrium point. Angles in rad, loads in N, moments in N.m."""

    trailer_roll_rad: float
    ay_g: float
    sprung_roll_rad: tuple[float, float, float]
    unsprung_roll_rad: tuple[float, float, float]
    inside_load_n: tuple[float, float, float]  # ground-normal tyre loads, inside (high) side, per axle group
    outside_load_n: tuple[float, float, float]
    net_roll_moment_nm: tuple[float, float, float]  # tyre vertical forces about each axle centre
    fifth_wheel_moment_nm: float
    frame_moment_nm: float
    residual: float  # largest relative equilibrium residual
    event: str | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "trailer_roll_deg": self.trailer_roll_rad / DEG,
            "ay_g": self.ay_g,
            "sprung_roll_deg": [x / DEG for x in self.sprung_roll_rad],
            "unsprung_roll_deg": [x / DEG for x in self.unsprung_roll_rad],
            "inside_load_n": list(self.inside_load_n),
            "outside_load_n": list(self.outside_load_n),
            "net_roll_moment_nm": list(self.net_roll_moment_nm),
            "fifth_wheel_moment_nm": self.fifth_wheel_moment_nm,
            "frame_moment_nm": self.frame_moment_nm,
            "residual": self.residual,
            "event": self.event,
        }


@dataclass(frozen=True)
class WheelLift:
    ay_g: float
    axle: int  # 1 front, 2 tractor rear group, 3 trailer group
    trailer_roll_rad: float


@dataclass(frozen=True)
class Instability:
    ay_g: float
    axles: tuple[int, ...]  # the axles whose inside wheels are off the ground
    trailer_roll_rad: float
    reason: str


@dataclass(frozen=True)
class RollResult:
    method: str
    step_rad: float
    first_wheel_lift: WheelLift | None
    unstable: Instability | None
    max_ay_g: float
    max_ay_trailer_roll_rad: float
    path: tuple[PathPoint, ...] = field(repr=False)
    lifts: tuple[WheelLift, ...] = ()

    @property
    def threshold_g(self) -> float:
        """The rollover threshold as the station uses it: lateral acceleration at first wheel lift, g."""
        if self.first_wheel_lift is None:
            return math.nan
        return self.first_wheel_lift.ay_g

    def to_dict(self) -> dict[str, object]:
        fwl = self.first_wheel_lift
        un = self.unstable
        return {
            "method": self.method,
            "step_deg": self.step_rad / DEG,
            "first_wheel_lift": None
            if fwl is None
            else {"ay_g": fwl.ay_g, "axle": fwl.axle, "trailer_roll_deg": fwl.trailer_roll_rad / DEG},
            "unstable": None
            if un is None
            else {
                "ay_g": un.ay_g,
                "axles": list(un.axles),
                "trailer_roll_deg": un.trailer_roll_rad / DEG,
                "reason": un.reason,
            },
            "max_ay": {"ay_g": self.max_ay_g, "trailer_roll_deg": self.max_ay_trailer_roll_rad / DEG},
            "path": [p.to_dict() for p in self.path],
        }


# --- one vehicle -----------------------------------------------------------------------------------


def _point(sysm: rm.ScalarSystem, z: np.ndarray, event: str | None = None) -> PathPoint:
    F = sysm.tyre_forces(z)
    m5, mfr = sysm.joint_moments(z)
    P = sysm.P
    return PathPoint(
        trailer_roll_rad=float(z[rm.IDX_P3]),
        ay_g=float(z[rm.IDX_A]),
        sprung_roll_rad=(float(z[rm.zi(0, 4)]), float(z[rm.zi(1, 4)]), float(z[rm.zi(2, 4)])),
        unsprung_roll_rad=(float(z[rm.zi(0, 2)]), float(z[rm.zi(1, 2)]), float(z[rm.zi(2, 2)])),
        inside_load_n=(F[0][0] + F[0][1], F[1][0] + F[1][1], F[2][0] + F[2][1]),
        outside_load_n=(F[0][2] + F[0][3], F[1][2] + F[1][3], F[2][2] + F[2][3]),
        net_roll_moment_nm=tuple(  # type: ignore[arg-type]
            sum(F[i][j] * float(P.tyre_p[0, i, j]) for j in range(4)) * math.cos(float(z[rm.zi(i, 2)]))
            for i in range(3)
        ),
        fifth_wheel_moment_nm=m5,
        frame_moment_nm=mfr,
        residual=sysm.relative_residual(z),
        event=event,
    )


class _PathSolver:
    """Equilibrium of one vehicle at a prescribed trailer roll, warm-started (fast scalar backend)."""

    def __init__(self, P: rm.ModelArrays):
        self.sys = rm.ScalarSystem(P)

    def solve(self, p3: float, guess: np.ndarray) -> np.ndarray | None:
        z = guess.copy()
        z[rm.IDX_P3] = p3
        out, ok = self.sys.newton(z, rm.PATH_UNKNOWNS)
        return out if ok else None

    def solve_between(self, x: float, x0: float, z0: np.ndarray, x1: float, z1: np.ndarray) -> np.ndarray:
        """Equilibrium at trailer roll x in [x0, x1], from the interpolated state, else by continuation from z0."""
        z = self.solve(x, z0 + (x - x0) / (x1 - x0) * (z1 - z0))
        for n in (4, 16, 64):
            if z is not None:
                return z
            zc: np.ndarray | None = z0
            for k in range(1, n + 1):
                assert zc is not None
                zc = self.solve(x0 + (x - x0) * k / n, zc)
                if zc is None:
                    break
            z = zc
        if z is None:
            raise SolverError("equilibrium lost while locating a wheel lift")
        return z

    def margins(self, z: np.ndarray) -> list[float]:
        return self.sys.lift_margins(z)


def solve_exact(
    vehicle: Vehicle,
    step_deg: float = DEFAULT_STEP_DEG,
    max_trailer_roll_deg: float = MAX_TRAILER_ROLL_DEG,
) -> RollResult:
    """Exact equilibrium path to instability; lift events by root finding (independent of `step_deg`)."""
    if not step_deg > 0:
        raise ValueError("step_deg must be positive")
    P = rm.model_arrays([vehicle])
    solver = _PathSolver(P)
    step = step_deg * DEG
    z0 = solver.solve(0.0, np.zeros(rm.N_Z))
    if z0 is None:
        raise SolverError(f"{vehicle.title}: no static equilibrium at zero roll: check the spring tables")
    path: list[PathPoint] = [_point(solver.sys, z0)]
    states: list[np.ndarray] = [z0]
    lifted: list[WheelLift] = []
    unstable: Instability | None = None
    z_prev, z = z0, z0
    p3 = 0.0
    h = step
    while p3 < max_trailer_roll_deg * DEG:
        target = p3 + h
        guess = z + (z - z_prev) * (h / max(z[rm.IDX_P3] - z_prev[rm.IDX_P3], 1e-12)) if len(states) > 1 else z
        z_new = solver.solve(target, guess)
        if z_new is None:
            if h > step / 64:
                h /= 2
                continue
            unstable = Instability(
                ay_g=float(z[rm.IDX_A]),
                axles=tuple(w.axle for w in lifted),
                trailer_roll_rad=p3,
                reason="no equilibrium beyond this trailer roll (the vehicle has lost its roll stiffness)",
            )
            break
        m_old, m_new = solver.margins(z), solver.margins(z_new)
        crossing = [i for i in range(3) if (i + 1) not in {w.axle for w in lifted} and m_old[i] > 0 >= m_new[i]]
        if crossing:
            # earliest root among the axles that cross in this step
            roots = []
            for i in crossing:

                def g(
                    x: float, i: int = i, z0: np.ndarray = z, z1: np.ndarray = z_new, x0: float = p3, x1: float = target
                ) -> float:
                    return float(solver.margins(solver.solve_between(x, x0, z0, x1, z1))[i])

                roots.append((brentq(g, p3, target, xtol=EVENT_XTOL_RAD, rtol=1e-12), i))
            x, i = min(roots)
            z_ev = solver.solve_between(x, p3, z, target, z_new)
            lift = WheelLift(ay_g=float(z_ev[rm.IDX_A]), axle=i + 1, trailer_roll_rad=float(x))
            lifted.append(lift)
            path.append(
                _point(solver.sys, z_ev, event=f"inside wheels of axle {i + 1} ({AXLE_NAMES[i]}) leave the ground")
            )
            states.append(z_ev)
            z_prev, z, p3 = z, z_ev, float(x)
            h = step
            if len(lifted) >= 2:
                unstable = Instability(
                    ay_g=lift.ay_g,
                    axles=tuple(sorted(w.axle for w in lifted)),
                    trailer_roll_rad=lift.trailer_roll_rad,
                    reason="the inside wheels of a second axle group have left the ground",
                )
                break
            continue
        path.append(_point(solver.sys, z_new))
        states.append(z_new)
        z_prev, z, p3 = z, z_new, target
        h = step
    # largest acceleration along the path, refined between the neighbours of the best point
    ays = np.array([pt.ay_g for pt in path])
    k = int(np.argmax(ays))
    max_ay, max_roll = float(ays[k]), path[k].trailer_roll_rad
    if 0 < k < len(path) - 1 and path[k].event is None:
        lo, hi = path[k - 1].trailer_roll_rad, path[k + 1].trailer_roll_rad
        zk = states[k]

        def neg_ay(x: float) -> float:
            zs = solver.solve(x, zk)
            return -float(zs[rm.IDX_A]) if zs is not None else 0.0

        res = minimize_scalar(neg_ay, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7})
        if -res.fun > max_ay:
            max_ay, max_roll = float(-res.fun), float(res.x)
    return RollResult(
        method="exact",
        step_rad=step,
        first_wheel_lift=lifted[0] if lifted else None,
        unstable=unstable,
        max_ay_g=max_ay,
        max_ay_trailer_roll_rad=max_roll,
        path=tuple(path),
        lifts=tuple(lifted),
    )


def solve_incremental(
    vehicle: Vehicle,
    step_deg: float = 0.1,
    max_trailer_roll_deg: float = MAX_TRAILER_ROLL_DEG,
) -> RollResult:
    """The report's scheme (listing lines 1970-5850): fixed increments of trailer roll, the linearised system
    solved for the increments of the other unknowns with the stiffnesses of the current state, no equilibrium
    correction, a wheel lift flagged at the first step past it. Its answers drift with the step (Figure 2)."""
    if not step_deg > 0:
        raise ValueError("step_deg must be positive")
    sysm = rm.ScalarSystem(rm.model_arrays([vehicle]))
    step = step_deg * DEG
    z = np.zeros(rm.N_Z)
    path = [_point(sysm, z)]
    lifted: list[WheelLift] = []
    unstable: Instability | None = None
    n_steps = int(math.ceil(max_trailer_roll_deg / step_deg))
    for _ in range(n_steps):
        _, J = sysm.residual_jacobian(z)
        A = J[:, rm.PATH_UNKNOWNS]
        b = -J[:, rm.IDX_P3] * step
        try:
            dx = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            unstable = Instability(
                float(z[rm.IDX_A]), tuple(w.axle for w in lifted), float(z[rm.IDX_P3]), "singular system"
            )
            break
        z = z.copy()
        z[rm.PATH_UNKNOWNS] += dx
        z[rm.IDX_P3] += step
        margins = sysm.lift_margins(z)
        new = [i for i in range(3) if margins[i] <= 0 and (i + 1) not in {w.axle for w in lifted}]
        event = None
        for i in new:
            lifted.append(WheelLift(float(z[rm.IDX_A]), i + 1, float(z[rm.IDX_P3])))
            event = f"inside wheels of axle {i + 1} ({AXLE_NAMES[i]}) leave the ground"
        path.append(_point(sysm, z, event))
        if len(lifted) >= 2:
            unstable = Instability(
                float(z[rm.IDX_A]),
                tuple(sorted(w.axle for w in lifted)),
                float(z[rm.IDX_P3]),
                "the inside wheels of a second axle group have left the ground",
            )
            break
    ays = np.array([p.ay_g for p in path])
    k = int(np.argmax(ays))
    return RollResult(
        method="incremental",
        step_rad=step,
        first_wheel_lift=lifted[0] if lifted else None,
        unstable=unstable,
        max_ay_g=float(ays[k]),
        max_ay_trailer_roll_rad=path[k].trailer_roll_rad,
        path=tuple(path),
        lifts=tuple(lifted),
    )


def solve(vehicle: Vehicle, method: str = "exact", step_deg: float | None = None) -> RollResult:
    """`station solve`: method "exact" (default) or "incremental"."""
    if method == "exact":
        return solve_exact(vehicle, step_deg if step_deg is not None else DEFAULT_STEP_DEG)
    if method == "incremental":
        return solve_incremental(vehicle, step_deg if step_deg is not None else 0.1)
    raise ValueError(f"unknown method {method!r}: use 'exact' or 'incremental'")


# --- many vehicles at once ------------------------------------------------------------------------


@dataclass(frozen=True)
class BatchLift:
    """First wheel lift of N vehicles: ay_g (N,), axle (N,) 1-3 (0 = none found), trailer_roll_rad (N,)."""

    ay_g: np.ndarray
    axle: np.ndarray
    trailer_roll_rad: np.ndarray
    converged: np.ndarray


def first_lift_many(
    vehicles: Sequence[Vehicle] | rm.ModelArrays,
    step_deg: float = 0.5,
    max_trailer_roll_deg: float = MAX_TRAILER_ROLL_DEG,
    xtol_rad: float = EVENT_XTOL_RAD,
) -> BatchLift:
    """First wheel lift of many vehicles, vectorised: all march along the trailer roll together, then each
    vehicle's lift is located by a vectorised Illinois (regula falsi) iteration inside its bracket."""
    P = vehicles if isinstance(vehicles, rm.ModelArrays) else rm.model_arrays(list(vehicles))
    n = P.n
    step = step_deg * DEG
    z = np.zeros((n, rm.N_Z))
    z, ok = rm.newton(P, z, rm.PATH_UNKNOWNS)
    if not ok.all():
        raise SolverError("static equilibrium not found for some vehicles")
    m = rm.lift_margins(P, z).min(axis=1)
    active = np.ones(n, dtype=bool)
    lo_z, hi_z = z.copy(), z.copy()
    lo_m, hi_m = m.copy(), m.copy()
    bracketed = np.zeros(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    z_prev = z.copy()
    h = np.full(n, step)
    p3_max = max_trailer_roll_deg * DEG
    ay_max = z[:, rm.IDX_A].copy()  # largest acceleration along each path so far
    lost = np.zeros(n, dtype=bool)  # no equilibrium beyond the current roll before any lift: instability
    for _ in range(8 * int(math.ceil(max_trailer_roll_deg / step_deg))):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        Pa = rm.subset(P, idx)
        ratio = h[idx] / np.maximum(z[idx, rm.IDX_P3] - z_prev[idx, rm.IDX_P3], 1e-12)
        guess = z[idx] + (z[idx] - z_prev[idx]) * np.where(z[idx, rm.IDX_P3] > 0, ratio, 0.0)[:, None]
        guess[:, rm.IDX_P3] = z[idx, rm.IDX_P3] + h[idx]
        # a few iterations per step (quadratic convergence needs < 8): a vehicle cycling on a kink of the
        # piecewise laws is retried at a smaller step rather than iterated on; at the smallest step it gets
        # the full iteration count before its path is declared ended
        zn, okn = rm.newton(Pa, guess, rm.PATH_UNKNOWNS, max_iter=MARCH_NEWTON_ITER)
        last = np.flatnonzero(~okn & (h[idx] <= step / 64))
        if last.size:
            zl, okl = rm.newton(rm.subset(Pa, last), guess[last], rm.PATH_UNKNOWNS)
            zn[last], okn[last] = zl, okl
        mn = rm.lift_margins(Pa, zn).min(axis=1)
        # a failed step is retried at half the step (a kink of the piecewise laws), down to step/64
        retry = ~okn & (h[idx] > step / 64)
        h[idx[retry]] /= 2
        gave_up = ~okn & ~retry
        lost[idx[gave_up]] = True
        active[idx[gave_up]] = False
        cross = okn & (mn <= 0)
        ci = idx[cross]
        lo_z[ci], lo_m[ci] = z[ci], m[ci]
        hi_z[ci], hi_m[ci] = zn[cross], mn[cross]
        bracketed[ci] = True
        active[ci] = False
        go = okn & ~cross
        gi = idx[go]
        z_prev[gi] = z[gi]
        z[gi], m[gi] = zn[go], mn[go]
        ay_max[gi] = np.maximum(ay_max[gi], zn[go, rm.IDX_A])
        h[gi] = step
        active[gi[z[gi, rm.IDX_P3] >= p3_max]] = False
    # Illinois iteration on the trailer roll within each bracket
    bi = np.flatnonzero(bracketed)
    ay = np.full(n, np.nan)
    roll = np.full(n, np.nan)
    axle = np.zeros(n, dtype=int)
    if bi.size:
        Pb = rm.subset(P, bi)
        a_z, b_z = lo_z[bi], hi_z[bi]
        fa, fb = lo_m[bi], hi_m[bi]
        side = np.zeros(bi.size, dtype=int)
        best = b_z.copy()
        live = np.ones(bi.size, dtype=bool)
        for _ in range(60):
            li = np.flatnonzero(live)
            if li.size == 0:
                break
            fa_l, fb_l = fa[li], fb[li]
            t = np.clip(fa_l / (fa_l - fb_l), 0.02, 0.98)
            guess = a_z[li] + t[:, None] * (b_z[li] - a_z[li])
            zc, okc = rm.newton(rm.subset(Pb, li), guess, rm.PATH_UNKNOWNS)
            fc = rm.lift_margins(rm.subset(Pb, li), zc).min(axis=1)
            best[li] = zc
            failed[bi[li[~okc]]] = True
            left = fc * fa_l > 0  # the root lies between c and b
            # Illinois: halve the retained end's value when the same side is kept twice
            fb[li] = np.where(left & (side[li] == 1), fb_l / 2, fb_l)
            fa[li] = np.where(~left & (side[li] == -1), fa_l / 2, fa_l)
            a_z[li[left]], fa[li[left]] = zc[left], fc[left]
            b_z[li[~left]], fb[li[~left]] = zc[~left], fc[~left]
            side[li] = np.where(left, 1, -1)
            width = np.abs(b_z[li, rm.IDX_P3] - a_z[li, rm.IDX_P3])
            live[li] = ~((np.abs(fc) < 1e-9) | (width < xtol_rad) | ~okc)
        ay[bi] = best[:, rm.IDX_A]
        roll[bi] = best[:, rm.IDX_P3]
        axle[bi] = np.argmin(rm.lift_margins(Pb, best), axis=1) + 1
    converged = bracketed & ~failed
    ay[~converged] = math.nan
    # as solve_exact: a path that ends before any wheel lifts has its threshold at its largest acceleration
    snap = lost & (z[:, rm.IDX_P3] > 0.5 * DEG)
    ay[snap], roll[snap], axle[snap], converged[snap] = ay_max[snap], z[snap, rm.IDX_P3], 0, True
    if isinstance(vehicles, rm.ModelArrays):
        return BatchLift(ay_g=ay, axle=np.where(converged, axle, 0), trailer_roll_rad=roll, converged=converged)
    # an unconverged lift, or one above the fully coupled rigid vehicle's (compliance only lowers it), is not a
    # solution: these few vehicles are solved again one at a time along the path, finer if needed. A path whose
    # lateral acceleration peaks before any wheel lifts (a snap-through, e.g. the fifth wheel separating) has its
    # threshold at that peak: no higher acceleration is statically possible.
    bound = np.array([coupled_rigid_threshold(v) for v in vehicles])
    for i in np.flatnonzero(~converged | ~(ay <= 1.02 * bound)):
        ay[i], roll[i], axle[i], converged[i] = math.nan, math.nan, 0, False
        for path_step_deg in (DEFAULT_STEP_DEG, DEFAULT_STEP_DEG / 5):
            try:
                res = solve_exact(vehicles[int(i)], path_step_deg)
            except SolverError:
                continue
            lift = res.first_wheel_lift
            a = lift.ay_g if lift is not None else res.max_ay_g
            if a <= 1.02 * bound[i]:
                ay[i], converged[i] = a, True
                roll[i] = lift.trailer_roll_rad if lift is not None else res.max_ay_trailer_roll_rad
                axle[i] = lift.axle if lift is not None else 0
            break
    return BatchLift(ay_g=ay, axle=axle, trailer_roll_rad=roll, converged=converged)
