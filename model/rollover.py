"""Static rollover threshold of a tractor-semitrailer: exact path solver, the report's incremental scheme,
and a batch API for many perturbed vehicles.

The path starts at the static state and is followed by pseudo-arclength continuation (model.continuation) in the
direction of increasing trailer sprung-mass roll, as the report increments it; unlike a march in trailer roll it
goes on where the trailer roll turns back (a fold, e.g. while the fifth wheel works through its lash). At every
point the full nonlinear equilibrium of model.rollmodel is solved by Newton to a relative residual below 1e-11;
each wheel-lift event (the inside wheels of an axle group leaving the ground) is located by Newton on the
equations plus "margin = 0", so the answer does not depend on the path step. Every result names the model
conventions (model.rollmodel.CONVENTIONS) that produced it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import rollmodel as rm
from .continuation import (
    CORRECTOR_ITER,
    DIP_MARGIN,
    END_LIFT_MARGIN,
    LIFT_TOL,
    LOCATE_FRACTION,
    MAX_DEVIATION,
    MAX_STEP_X0,
    MIN_STEP_FRACTION,
    RETRACE_COS,
    TOL,
    arc_weights,
    dips_many,
    equilibrium_path,
    initial_step,
)
from .errors import ModelError
from .units import DEG
from .vehicle import Vehicle

AXLE_NAMES = ("front", "tractor rear", "trailer")
DEFAULT_STEP_DEG = 0.5
MAX_TRAILER_ROLL_DEG = 20.0


class SolverError(ModelError, RuntimeError):
    """The equilibrium could not be found where it must exist (the static state); names the cause."""


@dataclass(frozen=True)
class PathPoint:
    """One equilibrium point. Angles in rad, loads in N, moments in N.m."""

    trailer_roll_rad: float
    ay_g: float
    sprung_roll_rad: tuple[float, float, float]
    unsprung_roll_rad: tuple[float, float, float]
    lateral_deflection_m: tuple[float, float, float]  # axle over its outside tyres' patches (listing Y1..Y3)
    inside_load_n: tuple[float, float, float]  # ground-normal tyre loads, inside (high) side, per axle group
    outside_load_n: tuple[float, float, float]
    net_roll_moment_nm: tuple[float, float, float]  # tyre vertical forces about each axle centre (listing NRM)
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
            "lateral_deflection_m": list(self.lateral_deflection_m),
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
    conventions: str = rm.DEFAULT_CONVENTIONS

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
            "conventions": rm.conventions(self.conventions).to_dict(),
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


def _point(sysm: rm.ScalarSystem, z: np.ndarray, event: str | None = None, residual: float | None = None) -> PathPoint:
    vals = sysm.point_values(z)
    if vals is not None:  # the same quantities by the kernel
        f = vals[:12]
        F = [f[0:4], f[4:8], f[8:12]]
        net = (vals[12], vals[13], vals[14])
        m5, mfr, res = vals[15], vals[16], vals[17]
    else:
        F = sysm.tyre_forces(z)
        m5, mfr = sysm.joint_moments(z)
        C = sysm.C

        def nrm(i: int) -> float:
            y, u = float(z[rm.zi(i, 0)]), float(z[rm.zi(i, 2)])
            lever = [C.tyre_p[i][j] - (y if rm.OUTSIDE[j] else 0.0) for j in range(4)]
            return sum(F[i][j] * lever[j] for j in range(4)) * math.cos(u)

        net = (nrm(0), nrm(1), nrm(2))
        res = sysm.relative_residual(z) if residual is None else residual
    return PathPoint(
        trailer_roll_rad=float(z[rm.IDX_P3]),
        ay_g=float(z[rm.IDX_A]),
        sprung_roll_rad=(float(z[rm.zi(0, 4)]), float(z[rm.zi(1, 4)]), float(z[rm.zi(2, 4)])),
        unsprung_roll_rad=(float(z[rm.zi(0, 2)]), float(z[rm.zi(1, 2)]), float(z[rm.zi(2, 2)])),
        lateral_deflection_m=(float(z[rm.zi(0, 0)]), float(z[rm.zi(1, 0)]), float(z[rm.zi(2, 0)])),
        inside_load_n=(F[0][0] + F[0][1], F[1][0] + F[1][1], F[2][0] + F[2][1]),
        outside_load_n=(F[0][2] + F[0][3], F[1][2] + F[1][3], F[2][2] + F[2][3]),
        net_roll_moment_nm=net,
        fifth_wheel_moment_nm=m5,
        frame_moment_nm=mfr,
        residual=res if residual is None else residual,
        event=event,
    )


def _lift_event(i: int) -> str:
    return f"inside wheels of axle {i + 1} ({AXLE_NAMES[i]}) leave the ground"


def static_state(sysm: rm.ScalarSystem, title: str) -> np.ndarray:
    z0, ok = sysm.newton(np.zeros(rm.N_Z), rm.PATH_UNKNOWNS)
    if not ok:
        raise SolverError(f"{title}: no static equilibrium at zero roll: check the spring tables")
    return z0


def solve_exact(
    vehicle: Vehicle,
    step_deg: float = DEFAULT_STEP_DEG,
    max_trailer_roll_deg: float = MAX_TRAILER_ROLL_DEG,
    conventions: str | rm.Conventions | None = None,
) -> RollResult:
    """Exact equilibrium path to instability; lift events located exactly (independent of `step_deg`)."""
    if not step_deg > 0:
        raise ValueError("step_deg must be positive")
    cv = rm.conventions(conventions)
    sysm = rm.ScalarSystem(rm.model_arrays([vehicle], cv))
    step = step_deg * DEG
    z0 = static_state(sysm, vehicle.title)
    states, events, ended, _ = equilibrium_path(sysm, z0, step, rm.IDX_P3, rm.IDX_P3, max_trailer_roll_deg * DEG)
    path: list[PathPoint] = []
    lifted: list[WheelLift] = []
    for z, ev in zip(states, events, strict=True):
        path.append(_point(sysm, z, None if ev is None else _lift_event(ev)))
        if ev is not None:
            lifted.append(WheelLift(float(z[rm.IDX_A]), ev + 1, float(z[rm.IDX_P3])))
    unstable: Instability | None = None
    if len(lifted) >= 2:
        unstable = Instability(
            ay_g=lifted[1].ay_g,
            axles=tuple(sorted(w.axle for w in lifted)),
            trailer_roll_rad=lifted[1].trailer_roll_rad,
            reason="the inside wheels of a second axle group have left the ground",
        )
    elif ended is not None:
        unstable = Instability(
            ay_g=path[-1].ay_g,
            axles=tuple(w.axle for w in lifted),
            trailer_roll_rad=path[-1].trailer_roll_rad,
            reason=ended,
        )
    ays = np.array([pt.ay_g for pt in path])
    k = int(np.argmax(ays))
    return RollResult(
        method="exact",
        step_rad=step,
        first_wheel_lift=lifted[0] if lifted else None,
        unstable=unstable,
        max_ay_g=float(ays[k]),
        max_ay_trailer_roll_rad=path[k].trailer_roll_rad,
        path=tuple(path),
        lifts=tuple(lifted),
        conventions=cv.name,
    )


def solve_incremental(
    vehicle: Vehicle,
    step_deg: float = 0.1,
    max_trailer_roll_deg: float = MAX_TRAILER_ROLL_DEG,
    conventions: str | rm.Conventions | None = None,
) -> RollResult:
    """The report's scheme in the listing's step order (lines 1970-5850): PHIS3 += DELPH (line 1970); the frame
    and fifth wheel switches from the previous step's sprung rolls (2010-2080); the matrix from the new PHIS3
    and the previous state, with the previous step's spring segments and tyre contacts (2200-2970); solved once
    for the increments of the other unknowns, no equilibrium correction (3060-4070); a wheel lift flagged at the
    first step past it (5590-5610). Its answers drift with the step (Figure 2)."""
    if not step_deg > 0:
        raise ValueError("step_deg must be positive")
    cv = rm.conventions(conventions)
    sysm = rm.ScalarSystem(rm.model_arrays([vehicle], cv))
    step = step_deg * DEG
    z = static_state(sysm, vehicle.title)
    path = [_point(sysm, z)]
    lifted: list[WheelLift] = []
    unstable: Instability | None = None
    n_steps = int(math.ceil(max_trailer_roll_deg / step_deg))
    for _ in range(n_steps):
        z_new = z.copy()
        z_new[rm.IDX_P3] += step
        _, J = sysm.residual_jacobian(z_new, regime=z)
        try:
            dx = np.linalg.solve(J[:, rm.PATH_UNKNOWNS], -J[:, rm.IDX_P3] * step)
        except np.linalg.LinAlgError:
            unstable = Instability(
                float(z[rm.IDX_A]), tuple(w.axle for w in lifted), float(z[rm.IDX_P3]), "singular system"
            )
            break
        z_new[rm.PATH_UNKNOWNS] += dx
        z = z_new
        margins = sysm.lift_margins(z)
        new = [i for i in range(3) if margins[i] <= 0 and (i + 1) not in {w.axle for w in lifted}]
        event = None
        for i in new:
            lifted.append(WheelLift(float(z[rm.IDX_A]), i + 1, float(z[rm.IDX_P3])))
            event = _lift_event(i)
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
        conventions=cv.name,
    )


def solve(
    vehicle: Vehicle,
    method: str = "exact",
    step_deg: float | None = None,
    conventions: str | rm.Conventions | None = None,
) -> RollResult:
    """`station solve`: method "exact" (default) or "incremental", under the named conventions (default report)."""
    if method == "exact":
        return solve_exact(vehicle, step_deg if step_deg is not None else DEFAULT_STEP_DEG, conventions=conventions)
    if method == "incremental":
        return solve_incremental(vehicle, step_deg if step_deg is not None else 0.1, conventions=conventions)
    raise ValueError(f"unknown method {method!r}: use 'exact' or 'incremental'")


# --- many vehicles at once ------------------------------------------------------------------------


@dataclass(frozen=True)
class BatchLift:
    """First wheel lift of N vehicles: ay_g (N,), axle (N,) 1-3 (0 = none found), trailer_roll_rad (N,)."""

    ay_g: np.ndarray
    axle: np.ndarray
    trailer_roll_rad: np.ndarray
    converged: np.ndarray
    conventions: str = rm.DEFAULT_CONVENTIONS


def _batch_margin(P: rm.ModelArrays, z: np.ndarray, axle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lift margin of axle[k] of vehicle k and its gradient (m,), (m,16)."""
    rows = np.arange(z.shape[0])
    h = z[rows, 2 + 5 * axle]
    u = z[rows, 3 + 5 * axle]
    d0 = P.d0t[rows, axle]
    p = P.tyre_p[rows, axle, rm.INSIDE_INNER]
    g = np.zeros_like(z)
    g[rows, 2 + 5 * axle] = -1.0 / d0
    g[rows, 3 + 5 * axle] = (p * np.cos(u) - d0 * np.sin(u)) / d0
    return (d0 * np.cos(u) + p * np.sin(u) - h) / d0, g


def _newton_rows(
    P: rm.ModelArrays,
    x: np.ndarray,
    extra: object,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised Newton on [equations; one extra row] (16 x 16 per vehicle), damped. `extra(Psub, idx, x)` gives
    the extra residual (m,) and gradient (m,16). Returns (x, converged, Jacobian (N,15,16) at x)."""
    x = x.copy()
    n = P.n
    scale = P.W.sum(axis=1) * P.load_scale
    all_idx = np.arange(n)

    def ev(Ps: rm.ModelArrays, idx: np.ndarray, xx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        G, J = rm.equations(Ps, xx)
        assert J is not None
        r, g = extra(Ps, idx, xx)  # type: ignore[operator]
        sc = scale[idx]
        F = np.concatenate([G, (r * sc)[:, None]], axis=1)
        A = np.concatenate([J, (g * sc[:, None])[:, None, :]], axis=1)
        return F, A, np.max(np.abs(F), axis=1) / sc

    F, A, err = ev(P, all_idx, x)
    done = err < TOL
    # damping without extra evaluations: a step that does not lower a vehicle's residual is not taken and that
    # vehicle's next step is halved (from the same Jacobian); at 1/8 the full step is taken (a kink of the laws)
    lam = np.ones(n)
    dx = np.zeros_like(x)
    fresh = np.ones(n, dtype=bool)  # dx must be (re)computed from the current Jacobian
    act, Pact = all_idx, P
    for _ in range(max_iter):
        if done.all():
            break
        now = np.flatnonzero(~done)
        if now.size != act.size:  # the rows still iterating only ever shrink
            act, Pact = now, rm.subset(P, now)
        new = act[fresh[act]]
        if new.size:
            dx[new] = rm.solve_each(A[new], -F[new])
        trial = x[act] + lam[act, None] * dx[act]
        nF, nA, ne = ev(Pact, act, trial)
        better = (ne < err[act]) | (lam[act] <= 1.0 / 8)
        k = act[better]
        x[k], F[k], A[k], err[k] = trial[better], nF[better], nA[better], ne[better]
        lam[k] = np.minimum(2.0 * lam[k], 1.0)
        fresh[k] = True
        r = act[~better]
        lam[r] *= 0.5
        fresh[r] = False
        done = err < TOL
    return x, done & np.isfinite(err), A[:, :15, :]


def _batch_tangents(J: np.ndarray, prev: np.ndarray, w: np.ndarray, orient: np.ndarray | None = None) -> np.ndarray:
    """Unit tangents (m,16) (scaled variables) at Jacobians J (m,15,16); with `orient` (m,) the sign of
    det [J / w; t] each must keep (continuation.orientation), else along `prev`."""
    A = np.concatenate([J / w, prev[:, None, :]], axis=1)
    b = np.zeros((J.shape[0], 16))
    b[:, -1] = 1.0
    t = rm.solve_each(A, b)
    t /= np.linalg.norm(t, axis=1)[:, None]
    if orient is not None:
        t *= (orient * _orientations(J, t, w))[:, None]
    return t


def _orientations(J: np.ndarray, t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """continuation.orientation for a stack: sign of det [J / w; t] (m,)."""
    d = np.linalg.det(np.concatenate([J / w, t[:, None, :]], axis=1))
    return np.where(d >= 0.0, 1.0, -1.0)


def _plane(c: np.ndarray, target: np.ndarray) -> object:
    """The hyperplane rows c . x = target as an extra row for _newton_rows."""

    def f(Ps: rm.ModelArrays, idx: np.ndarray, xx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.einsum("ij,ij->i", c[idx], xx) - target[idx], c[idx]

    return f


def _lift_at_end(P: rm.ModelArrays, x: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As equilibrium_path where a path ends or turns a corner: a wheel this close to lifting (margin below
    END_LIFT_MARGIN) lifts right there, located by Newton from the last point. Returns (rows with such a lift
    located (k,), their states (k,16), the lifting axle 0-2 (k,))."""
    rows = np.flatnonzero((m < END_LIFT_MARGIN).any(axis=1))
    if rows.size == 0:
        return rows, np.zeros((0, rm.N_Z)), rows
    ax = np.argmin(m[rows], axis=1)

    def margin(Ps: rm.ModelArrays, idx: np.ndarray, xx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _batch_margin(Ps, xx, ax[idx])

    ze, ok, _ = _newton_rows(rm.subset(P, rows), x[rows], margin, 30)
    return rows[ok], ze[ok], ax[ok]


def _batch_turn(
    P: rm.ModelArrays, x: np.ndarray, t_in: np.ndarray, ds0: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """continuation.Follower._turn_corner for m paths at once: where no hyperplane ahead of the incoming tangent
    cuts the path (a corner of the laws turning it by more than 90 degrees), step along the null direction of the
    Jacobian a little past the kink, in the orientation that turns least without retracing the incoming path.
    Returns (turned (m,) bool, new states, the directions taken, the tangents there, the steps, their
    orientations)."""
    m = P.n
    _, J0 = rm.equations(P, x)
    assert J0 is not None
    best = np.full(m, -np.inf)
    x_out, t_dir, ds_out = x.copy(), t_in.copy(), np.zeros(m)
    h = ds0 * MIN_STEP_FRACTION
    for reach in (2.0, 8.0, 32.0):
        rows = np.flatnonzero(~np.isfinite(best))
        if rows.size == 0:
            break
        probe = x[rows] + (reach * h[rows])[:, None] * t_in[rows] / w
        _, J1 = rm.equations(rm.subset(P, rows), probe)
        assert J1 is not None
        j0 = J0[rows]
        same = np.all((J1 == 0) == (j0 == 0), axis=(1, 2)) & (
            np.max(np.abs(J1 - j0), axis=(1, 2)) <= 1e-9 * np.max(np.abs(j0), axis=(1, 2))
        )
        rows, J1 = rows[~same], J1[~same]  # the same regime: no kink within reach
        if rows.size == 0:
            continue
        t_far = np.linalg.svd(J1 / w)[2][:, -1, :]
        for sign in (1.0, -1.0):
            tc = sign * t_far
            pending = np.einsum("ij,ij->i", tc, t_in[rows]) >= -RETRACE_COS  # not back along the way we came
            for frac in (1.0 / 8, 1.0 / 32):
                k = np.flatnonzero(pending)
                if k.size == 0:
                    break
                r = rows[k]
                dsk = ds0[r] * frac
                c = tc[k] * w
                target = np.einsum("ij,ij->i", c, x[r]) + dsk
                xn, ok, _ = _newton_rows(
                    rm.subset(P, r), x[r] + dsk[:, None] * tc[k] / w, _plane(c, target), CORRECTOR_ITER
                )
                d = (xn - x[r]) * w
                cos_in = np.einsum("ij,ij->i", d, t_in[r]) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)
                better = ok & (cos_in >= -RETRACE_COS) & (cos_in > best[r])
                rb = r[better]
                best[rb], x_out[rb], t_dir[rb], ds_out[rb] = cos_in[better], xn[better], tc[k][better], dsk[better]
                pending[k[ok]] = False
    turned = np.isfinite(best)
    t_new = t_dir.copy()
    orient = np.ones(m)
    if turned.any():
        _, Jn = rm.equations(rm.subset(P, turned), x_out[turned])
        assert Jn is not None
        t_new[turned] = _batch_tangents(Jn, t_dir[turned], w)
        orient[turned] = _orientations(Jn, t_new[turned], w)  # the corner's choice of direction re-bases it
    return turned, x_out, t_dir, t_new, ds_out, orient


def compile_kernels(vehicle: Vehicle) -> None:
    """Compile the roll model's numba kernels into their cache by solving ``vehicle`` once, exactly and in a
    batch (about 30 s of CPU, once per checkout; `make venv` and the test session do it before anything waits)."""
    solve_exact(vehicle)
    first_lift_many([vehicle])


def first_lift_many(
    vehicles: Sequence[Vehicle] | rm.ModelArrays,
    step_deg: float = DEFAULT_STEP_DEG,
    max_trailer_roll_deg: float = MAX_TRAILER_ROLL_DEG,
    conventions: str | rm.Conventions | None = None,
) -> BatchLift:
    """First wheel lift of many vehicles, vectorised: the same arclength continuation and lift location as
    solve_exact, for all vehicles at once, turning the corners of the laws (and ending at a lift that is one) as
    the single-vehicle follower does; the few it cannot finish (a lift placed off its step, a corner it cannot
    turn, a path that ends without a lift) are finished by the single-vehicle continuation, as the numpy
    reference finishes them; a vehicle whose march meets a singular matrix the compiled march leaves to the
    reference. Vehicles given as ModelArrays keep the conventions they were built with. A vehicle whose path ends
    before any wheel lifts has no threshold (NaN, axle 0, not converged)."""
    if isinstance(vehicles, rm.ModelArrays):
        P = vehicles
    else:
        P = rm.model_arrays(list(vehicles), conventions)
    k = rm.kernel()
    if k is None or P.spring_dp is None:
        return _first_lift_many_reference(P, step_deg, max_trailer_roll_deg)
    # the compiled march, vehicle by vehicle, corners of the laws included; the reference finishes the few others
    # (each vehicle's answer depends on nothing else in the batch, so it is the answer the reference gives)
    prm, dp, fp = k.pack(P)
    rounds = int(8 * max_trailer_roll_deg / step_deg) + 400
    out, status = k.first_lift_batch(
        prm, dp, fp, step_deg * DEG, max_trailer_roll_deg * DEG, rounds, kernel_constants()
    )
    done = status == k.DONE
    ay, roll = out[:, 0].copy(), out[:, 1].copy()
    axle = np.where(done, out[:, 2], 0.0).astype(int)
    converged = done.copy()
    for v in np.flatnonzero(status == k.SCALAR):  # where the reference too ends with the single-vehicle follower
        lift = _scalar_first_lift(rm.subset(P, np.array([v])), step_deg * DEG, max_trailer_roll_deg * DEG)
        if lift is not None:
            ay[v], roll[v], axle[v], converged[v] = lift.ay_g, lift.trailer_roll_rad, lift.axle, True
        else:
            ay[v], roll[v], axle[v], converged[v] = math.nan, math.nan, 0, False
    rest = np.flatnonzero(~done & (status != k.SCALAR))
    if rest.size:
        ref = _first_lift_many_reference(rm.subset(P, rest), step_deg, max_trailer_roll_deg)
        ay[rest], roll[rest], axle[rest], converged[rest] = ref.ay_g, ref.trailer_roll_rad, ref.axle, ref.converged
    return BatchLift(ay_g=ay, axle=axle, trailer_roll_rad=roll, converged=converged, conventions=P.conventions)


def kernel_constants() -> np.ndarray:
    """The continuation's constants in the order model.kernel.first_lift_batch takes them."""
    return np.array([arc_weights()[0], CORRECTOR_ITER, MIN_STEP_FRACTION, LOCATE_FRACTION, MAX_DEVIATION,
                     LIFT_TOL, DIP_MARGIN, MAX_STEP_X0, END_LIFT_MARGIN, RETRACE_COS])  # fmt: skip


def _first_lift_many_reference(P: rm.ModelArrays, step_deg: float, max_trailer_roll_deg: float) -> BatchLift:
    """first_lift_many by numpy, all vehicles at once (the reference of the compiled march)."""
    n = P.n
    w = arc_weights()
    step = step_deg * DEG
    p3_max = max_trailer_roll_deg * DEG
    z, ok = rm.newton(P, np.zeros((n, rm.N_Z)), rm.PATH_UNKNOWNS)
    if not ok.all():
        raise SolverError("static equilibrium not found for some vehicles")
    _, J = rm.equations(P, z)
    assert J is not None
    e = np.zeros((n, 16))
    e[:, rm.IDX_P3] = 1.0
    t = _batch_tangents(J, e, w)
    orient = _orientations(J, t, w)
    ds0 = np.array([initial_step(t[k], step, rm.IDX_P3, w) for k in range(n)])
    ds = ds0.copy()
    m = rm.lift_margins(P, z)
    active = np.ones(n, dtype=bool)
    bracket = np.zeros(n, dtype=bool)
    lo_z, lo_t, hi_z, br_ds = z.copy(), t.copy(), z.copy(), ds.copy()
    end_at = np.zeros(n, dtype=bool)  # bracket is the end of the path, right at a lift
    at_corner = np.zeros(n, dtype=bool)  # first lift located where the path ends or turns a corner
    corner_z = np.zeros((n, rm.N_Z))
    corner_axle = np.zeros(n, dtype=int)

    for _ in range(int(8 * max_trailer_roll_deg / step_deg) + 400):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        Pa = rm.subset(P, idx)
        pred = z[idx] + ds[idx, None] * t[idx] / w
        c = t[idx] * w
        target = np.einsum("ij,ij->i", c, z[idx]) + ds[idx]
        zn, okn, Jn = _newton_rows(Pa, pred, _plane(c, target), CORRECTOR_ITER)
        dev = np.linalg.norm((zn - pred) * w, axis=1)
        at_min = ds[idx] <= ds0[idx] * MIN_STEP_FRACTION
        okn &= (dev <= MAX_DEVIATION * ds[idx]) | at_min
        # the new tangents, and the scalar follower's check that the step did not jump a corner (facing back)
        t_new = np.zeros_like(zn)
        if okn.any():
            t_new[okn] = _batch_tangents(Jn[okn], t[idx[okn]], w, orient[idx[okn]])
        okn &= (np.einsum("ij,ij->i", (zn - z[idx]) * w, t_new) > 0.0) | at_min
        bad = idx[~okn]
        ds[bad] *= 0.5
        ended = bad[ds[bad] < ds0[bad] * MIN_STEP_FRACTION]
        if ended.size:
            # as the single-vehicle follower: a wheel at the edge of lifting lifts at the corner; else the corner
            # is turned and the step joins this round's accepted ones (a path that still ends is finished by the
            # single-vehicle continuation)
            Pe = rm.subset(P, ended)
            lr, lz, la = _lift_at_end(Pe, z[ended], m[ended])
            v = ended[lr]
            at_corner[v], corner_z[v], corner_axle[v], active[v] = True, lz, la, False
            rest = np.setdiff1d(ended, v)
            if rest.size:
                tr, xt, tdir, tt, dst, ort = _batch_turn(rm.subset(P, rest), z[rest], t[rest], ds0[rest], w)
                active[rest[~tr]] = False
                v = rest[tr]
                pos = np.searchsorted(idx, v)
                zn[pos], t_new[pos], okn[pos] = xt[tr], tt[tr], True
                ds[v], t[v], orient[v] = dst[tr], tdir[tr], ort[tr]
        gi = idx[okn]
        zg = zn[okn]
        Pg = rm.subset(Pa, okn)
        mn = rm.lift_margins(Pg, zg)
        # as the scalar follower: a margin that may touch zero inside the step is looked at with shorter steps
        dip = np.zeros(gi.size, dtype=bool)
        long = ds[gi] > ds0[gi] * MIN_STEP_FRACTION
        for i in range(3):
            ax = np.full(gi.size, i)
            _, g0 = _batch_margin(Pg, z[gi], ax)
            _, g1 = _batch_margin(Pg, zg, ax)
            d0 = np.einsum("ij,ij->i", g0, t[gi] / w) * ds[gi]
            d1 = np.einsum("ij,ij->i", g1, t_new[okn] / w) * ds[gi]
            dip |= long & dips_many(m[gi, i], mn[:, i], d0, d1)
        ds[gi[dip]] *= 0.5
        gi, zg, mn = gi[~dip], zg[~dip], mn[~dip]
        okn_idx = np.flatnonzero(okn)[~dip]
        cross = ((m[gi] > LIFT_TOL) & (mn <= LIFT_TOL)).any(axis=1)
        closer = cross & (ds[gi] > ds0[gi] * LOCATE_FRACTION)  # close in on the first lift with shorter steps
        ds[gi[closer]] *= 0.5
        keep = ~closer
        gi, zg, mn, cross, tn = gi[keep], zg[keep], mn[keep], cross[keep], t_new[okn_idx][keep]
        ci = gi[cross]
        lo_z[ci], lo_t[ci], hi_z[ci], br_ds[ci] = z[ci], t[ci], zg[cross], ds[ci]
        bracket[ci] = True
        active[ci] = False
        go = ~cross
        ki = gi[go]
        t[ki] = tn[go]
        z[ki], m[ki] = zg[go], mn[go]
        ds[ki] = np.minimum(2.0 * ds[ki], ds0[ki])
        active[ki[(z[ki, rm.IDX_P3] > p3_max) | ((z[ki, rm.IDX_P3] < -step) & (z[ki, rm.IDX_A] < 0))]] = False
    ay = np.full(n, np.nan)
    roll = np.full(n, np.nan)
    axle = np.zeros(n, dtype=int)
    converged = np.zeros(n, dtype=bool)
    bi = np.flatnonzero(bracket)
    valid = np.zeros(0, dtype=bool)
    vb = np.zeros(0, dtype=int)
    if bi.size:
        m0 = rm.lift_margins(rm.subset(P, bi), lo_z[bi])
        m1 = rm.lift_margins(rm.subset(P, bi), hi_z[bi])
        crossing = (m0 > LIFT_TOL) & (m1 <= LIFT_TOL)
        at_end = end_at[bi]
        if at_end.any():  # the end of the path: the unlifted axle closest to lifting
            closest = np.argmin(m0[at_end], axis=1)
            crossing[at_end] = False
            crossing[np.flatnonzero(at_end), closest] = True
            m1[at_end] = -1.0
        veh, ax = np.nonzero(crossing)
        vb = bi[veh]
        f = m0[veh, ax] / (m0[veh, ax] - m1[veh, ax])
        guess = lo_z[vb] + f[:, None] * (hi_z[vb] - lo_z[vb])
        Pv = rm.subset(P, vb) if len(set(vb.tolist())) == vb.size else _rows(P, vb)

        def margin(Ps: rm.ModelArrays, idx: np.ndarray, xx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return _batch_margin(Ps, xx, ax[idx])

        ze, oke, _ = _newton_rows(Pv, guess, margin, 30)
        sigma = np.einsum("ij,ij->i", lo_t[vb] * w, ze - lo_z[vb])
        reach = 1.5 * np.maximum(br_ds[vb], np.linalg.norm((hi_z[vb] - lo_z[vb]) * w, axis=1))
        near = np.linalg.norm((ze - lo_z[vb]) * w, axis=1) <= reach  # on this piece of the path, not elsewhere
        valid = oke & near & (sigma >= -1e-9 * br_ds[vb]) & (sigma <= br_ds[vb] * (1 + 1e-9))
        valid |= oke & end_at[vb]
        best = np.full(n, np.inf)
        for k in np.flatnonzero(valid):
            v = vb[k]
            if sigma[k] < best[v]:
                best[v] = sigma[k]
                ay[v], roll[v], axle[v] = ze[k, rm.IDX_A], ze[k, rm.IDX_P3], ax[k] + 1
                converged[v] = True
    # the single-vehicle continuation (which also turns the corners of the laws) for: a crossing the augmented
    # Newton did not place inside its step (a vehicle with two crossings must take the earliest: an invalid one may
    # be the earlier), and a path that ended before any lift
    vc = np.flatnonzero(at_corner)
    ay[vc], roll[vc] = corner_z[vc, rm.IDX_A], corner_z[vc, rm.IDX_P3]
    axle[vc], converged[vc] = corner_axle[vc] + 1, True
    redo = set(np.flatnonzero(~bracket & ~at_corner).tolist()) | {int(v) for v in bi if not converged[v]}
    if bi.size:
        redo |= {int(vb[k]) for k in np.flatnonzero(~valid)}
    for v in sorted(redo):
        lift = _scalar_first_lift(rm.subset(P, np.array([v])), step, p3_max)
        if lift is not None:
            ay[v], roll[v], axle[v], converged[v] = lift.ay_g, lift.trailer_roll_rad, lift.axle, True
        else:
            ay[v], roll[v], axle[v], converged[v] = math.nan, math.nan, 0, False
    return BatchLift(ay_g=ay, axle=axle, trailer_roll_rad=roll, converged=converged, conventions=P.conventions)


def _scalar_first_lift(P1: rm.ModelArrays, step: float, p3_max: float) -> WheelLift | None:
    """First wheel lift of the one vehicle in P1 by the single-vehicle continuation."""
    sysm = rm.ScalarSystem(P1)
    z0, ok = sysm.newton(np.zeros(rm.N_Z), rm.PATH_UNKNOWNS)
    if not ok:
        return None
    states, events, _, _ = equilibrium_path(sysm, z0, step, rm.IDX_P3, rm.IDX_P3, p3_max, max_lifts=1)
    for z, ev in zip(states, events, strict=True):
        if ev is not None:
            return WheelLift(float(z[rm.IDX_A]), ev + 1, float(z[rm.IDX_P3]))
    return None


def _rows(P: rm.ModelArrays, rows: np.ndarray) -> rm.ModelArrays:
    """P's vehicles at `rows` (repeats allowed)."""
    from dataclasses import fields

    kw: dict[str, object] = {}
    for f in fields(P):
        val = getattr(P, f.name)
        if isinstance(val, tuple):
            kw[f.name] = tuple(x[rows] for x in val)
        elif isinstance(val, np.ndarray):
            kw[f.name] = val[rows]
        else:
            kw[f.name] = val
    return rm.ModelArrays(**kw)  # type: ignore[arg-type]
