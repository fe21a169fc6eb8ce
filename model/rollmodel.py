"""Equilibrium equations of the report's static roll model (UMTRI, Appendix B), batched over vehicles.

The tractor-semitrailer is idealised as in the report: three lumped axles i = 1 (front), 2 (tractor rear
group), 3 (trailer group); on each an unsprung body (the axle) and a sprung body (tractor front, tractor rear,
trailer) pinned laterally at the roll centre and carried by two springs perpendicular to the axle; the two
tractor bodies joined by the frame (torsion spring with coulomb friction), tractor rear and trailer by the
fifth wheel (roll stiffness with lash, limited by plate separation). Vertical loads per axle are fixed by the
longitudinal statics (the fifth wheel load W5 and the frame shear WFR are constants), and so are the lateral
shears at the joints (AY times those loads), exactly as in the report's program.

Generalised coordinates per axle (SI, small or large angles alike):
    y  lateral displacement of the axle's ground reference point (the lateral tyre deflection), m
    h  rise of the axle (tyre deflection at the centre line decreases by h), m
    u  axle (unsprung) roll angle, rad, positive = rolling toward +y (outward in the turn, down-slope on a deck)
    s  suspension extension at the roll centre along the axle normal, m
    p  sprung-body roll angle, rad (p of axle 3 is the trailer roll, the path parameter)

Equilibrium is stationarity of the total potential Pi(q; a) = elastic energy - work of constant loads, where the
loads are gravity (-W) and the lateral inertia (+a W, a in g) of every mass and the fixed joint shears. The
residual is grad Pi (15 equations, order y, h, u, s, p per axle), the Jacobian is its Hessian (symmetric, analytic)
plus the column d(grad Pi)/da. docs/model.md derives every term.

Everything here is vectorised over a leading batch axis N; the single-vehicle solver uses N = 1.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .units import DEG, G0, LBF_IN_TO_N_M
from .vehicle import SpringTable, Vehicle

Array = NDArray[np.float64]
Index = NDArray[Any]  # integer indices or a boolean mask

# Stiffness of the stuck tractor frame before its coulomb friction breaks away: the listing's 900 000 lb.in/deg.
FRAME_STICK_STIFFNESS_NM_PER_RAD = 900_000.0 * LBF_IN_TO_N_M / DEG

N_EQ = 15  # equations: (y, h, u, s, p) x 3 axles
N_Z = 16  # variables: a, then (y, h, u, s, p) x 3 axles; z[15] is the trailer roll p3
IDX_A = 0
IDX_P3 = 15
PATH_UNKNOWNS = np.arange(0, 15)  # a and every coordinate but p3 (p3 prescribed)
TILT_UNKNOWNS = np.arange(1, 16)  # every coordinate (a = tan(theta) prescribed)

# tyre slots across an axle: inside outer, inside inner, outside inner, outside outer
INSIDE_INNER = 1


def zi(axle: int, k: int) -> int:
    """Index in z of coordinate k (0 y, 1 h, 2 u, 3 s, 4 p) of axle (0, 1, 2)."""
    return 1 + 5 * axle + k


def ei(axle: int, k: int) -> int:
    """Index of the equation dPi/d(coordinate k of axle)."""
    return 5 * axle + k


@dataclass(frozen=True)
class ModelArrays:
    """The roll model's parameters for N vehicles, SI (N, m, rad), arrays with a leading axis N."""

    W: Array  # (N,3) axle (group) weight, N
    WU: Array  # (N,3) unsprung weight, N
    SW: Array  # (N,3) sprung load on the suspension, N
    Q: Array  # (N,3) moment of the sprung loads about the roll centre, N.m (lateral = vertical lever)
    HR: Array  # (N,3) roll-centre height, m
    R: Array  # (N,3) axle CG height, m
    tyre_p: Array  # (N,3,4) lateral tyre positions from the axle centre, m
    tyre_k: Array  # (N,3,4) vertical stiffness per tyre slot (x axles in the group), N/m
    d0t: Array  # (N,3) static tyre deflection, m
    kyt: Array  # (N,3) lateral tyre stiffness of the group, N/m
    kovt: Array  # (N,3) overturning stiffness of the group, N.m/rad
    krs: Array  # (N,3) auxiliary roll stiffness, N.m/rad
    S: Array  # (N,3) half spring spacing, m
    d0s: Array  # (N,3) static spring deflection, m
    spring_d: tuple[Array, Array, Array]  # per axle (N,K) deflection breakpoints, m
    spring_f: tuple[Array, Array, Array]  # per axle (N,K) force of the group's springs on one side, N
    kfr: Array  # (N,) frame torsional stiffness after breakaway, N.m/rad
    coul: Array  # (N,) frame friction moment, N.m
    kstick: Array  # (N,) stuck-frame stiffness, N.m/rad
    m5: Array  # (N,) fifth wheel roll stiffness, N.m/rad
    lash: Array  # (N,) fifth wheel lash (free play from centre), rad
    msep: Array  # (N,) fifth wheel separation moment W5*FWR, N.m
    load_scale: Array  # (N,) factor on every weight (cos(theta) in tilt mode, else 1)

    @property
    def n(self) -> int:
        return int(self.W.shape[0])

    def scaled_loads(self, factor: Array | float) -> ModelArrays:
        """The same vehicles with every gravity load multiplied by `factor` (N,) (tilt mode: cos theta)."""
        from dataclasses import replace

        return replace(self, load_scale=np.asarray(factor, dtype=float) * np.ones(self.n))


def _pad_table(table: SpringTable, k: int, na: int) -> tuple[list[float], list[float]]:
    """Breakpoints padded to k points along the last segment, forces x number of axles."""
    d = list(table.deflection)
    f = [x * na for x in table.force]
    slope = (f[-1] - f[-2]) / (d[-1] - d[-2])
    while len(d) < k:
        d.append(d[-1] + 0.1)
        f.append(f[-1] + slope * 0.1)
    return d, f


def model_arrays(vehicles: Sequence[Vehicle]) -> ModelArrays:
    """Stack vehicles into the solver's arrays (SI, weights in N)."""
    n = len(vehicles)
    if n == 0:
        raise ValueError("no vehicles")
    g = G0
    W = np.empty((n, 3))
    WU = np.empty((n, 3))
    Q = np.empty((n, 3))
    HR = np.empty((n, 3))
    R = np.empty((n, 3))
    tp = np.empty((n, 3, 4))
    tk = np.zeros((n, 3, 4))
    kyt = np.empty((n, 3))
    kovt = np.empty((n, 3))
    krs = np.empty((n, 3))
    S = np.empty((n, 3))
    d0s = np.empty((n, 3))
    kmax = [max(len(getattr(v, f"spring{i}").deflection) for v in vehicles) for i in (1, 2, 3)]
    sd = [np.empty((n, kmax[i])) for i in range(3)]
    sf = [np.empty((n, kmax[i])) for i in range(3)]
    for j, v in enumerate(vehicles):
        w5, wfr, ws1 = v.W5 * g, v.WFR * g, v.WS1 * g
        ws2, ws3 = v.WS2 * g, v.WS3 * g
        na = (1, v.NA2, v.NA3)
        for i in range(3):
            ax = i + 1
            W[j, i] = getattr(v, f"WAXL{ax}") * g
            WU[j, i] = getattr(v, f"WU{ax}") * g
            HR[j, i] = getattr(v, f"HR{ax}")
            R[j, i] = getattr(v, f"R{ax}")
            T, A = getattr(v, f"T{ax}"), getattr(v, f"A{ax}")
            kt = getattr(v, f"KT{ax}1") * na[i]
            tp[j, i] = (-(T + A), -T, T, T + A)
            if A > 0:
                tk[j, i] = kt
                ntyres = 4
            else:
                tk[j, i, 1:3] = kt
                ntyres = 2
            kyt[j, i] = getattr(v, f"KYT{ax}") * ntyres * na[i]
            kovt[j, i] = getattr(v, f"KOVT{ax}") * ntyres * na[i]
            krs[j, i] = getattr(v, f"KRS{ax}")
            S[j, i] = getattr(v, f"S{ax}")
            table: SpringTable = getattr(v, f"spring{ax}")
            d, f = _pad_table(table, kmax[i], na[i])
            sd[i][j] = d
            sf[i][j] = f
        hr = (v.HR1, v.HR2, v.HR3)
        Q[j, 0] = ws1 * (v.ZS1 - hr[0]) + wfr * (v.ZFR - hr[0])
        Q[j, 1] = ws2 * (v.ZS2 - hr[1]) + w5 * (v.Z5 - hr[1]) - wfr * (v.ZFR - hr[1])
        Q[j, 2] = ws3 * (v.ZS3 - hr[2]) - w5 * (v.Z5 - hr[2])
        for i in range(3):
            sw = W[j, i] - WU[j, i]
            # static spring deflection: each side carries half the sprung load (table already x axles)
            ax = i + 1
            table = getattr(v, f"spring{ax}")
            d0s[j, i] = table.static_deflection(sw / 2.0 / na[i])
    d0t = W / tk.sum(axis=2)
    SW = W - WU
    arrays = ModelArrays(
        W=W,
        WU=WU,
        SW=SW,
        Q=Q,
        HR=HR,
        R=R,
        tyre_p=tp,
        tyre_k=tk,
        d0t=d0t,
        kyt=kyt,
        kovt=kovt,
        krs=krs,
        S=S,
        d0s=d0s,
        spring_d=(sd[0], sd[1], sd[2]),
        spring_f=(sf[0], sf[1], sf[2]),
        kfr=np.array([v.KFR for v in vehicles]),
        coul=np.array([v.COULFR for v in vehicles]),
        kstick=np.full(n, FRAME_STICK_STIFFNESS_NM_PER_RAD),
        m5=np.array([v.M5 for v in vehicles]),
        lash=np.array([v.LASH5 for v in vehicles]),
        msep=np.array([v.W5 * g * v.FWR for v in vehicles]),
        load_scale=np.ones(n),
    )
    return arrays


# --- backends: the equations are written once, for floats (one vehicle, fast) or numpy columns (batch) ---


class _FloatOps:
    """Scalar backend: Python floats and math (one vehicle; ~10x faster than numpy on size-1 arrays)."""

    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        return a if cond else b

    @staticmethod
    def sign(x: float) -> float:
        return float((x > 0) - (x < 0))

    @staticmethod
    def absolute(x: float) -> float:
        return abs(x)

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else b

    @staticmethod
    def pos(x: float) -> float:
        return x if x > 0.0 else 0.0

    @staticmethod
    def spring(d: Sequence[float], f: Sequence[float], delta: float) -> tuple[float, float]:
        k = len(d)
        j = bisect.bisect_right(d, delta, 1, k - 1)  # segment j-1 .. j
        stiff = (f[j] - f[j - 1]) / (d[j] - d[j - 1])
        return f[j - 1] + (delta - d[j - 1]) * stiff, stiff


class _ArrayOps:
    """Batch backend: numpy arrays of shape (N,)."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    where = staticmethod(np.where)
    sign = staticmethod(np.sign)
    absolute = staticmethod(np.abs)
    minimum = staticmethod(np.minimum)

    @staticmethod
    def pos(x: Array) -> Array:
        return np.maximum(x, 0.0)

    @staticmethod
    def spring(d_tab: Array, f_tab: Array, delta: Array) -> tuple[Array, Array]:
        return spring_force(d_tab, f_tab, delta)


def spring_force(d_tab: Array, f_tab: Array, delta: Array) -> tuple[Array, Array]:
    """Piecewise-linear spring: force (N) and stiffness (N/m) at compression delta (N,), end segments extended."""
    k = d_tab.shape[1]
    seg = (delta[:, None] >= d_tab[:, 1 : k - 1]).sum(axis=1)  # 0 .. k-2
    rows = np.arange(d_tab.shape[0])
    d0 = d_tab[rows, seg]
    f0 = f_tab[rows, seg]
    stiff = (f_tab[rows, seg + 1] - f0) / (d_tab[rows, seg + 1] - d0)
    return f0 + (delta - d0) * stiff, stiff


@dataclass(frozen=True)
class Columns:
    """ModelArrays split per axle (and tyre slot) into columns: floats for one vehicle, (N,) arrays for N."""

    W: tuple[Any, Any, Any]
    WU: tuple[Any, Any, Any]
    SW: tuple[Any, Any, Any]
    Q: tuple[Any, Any, Any]
    HR: tuple[Any, Any, Any]
    R: tuple[Any, Any, Any]
    tyre_p: tuple[tuple[Any, ...], ...]
    tyre_k: tuple[tuple[Any, ...], ...]
    d0t: tuple[Any, Any, Any]
    kyt: tuple[Any, Any, Any]
    kovt: tuple[Any, Any, Any]
    krs: tuple[Any, Any, Any]
    S: tuple[Any, Any, Any]
    d0s: tuple[Any, Any, Any]
    spring_d: tuple[Any, Any, Any]
    spring_f: tuple[Any, Any, Any]
    kfr: Any
    coul: Any
    kstick: Any
    m5: Any
    lash: Any
    msep: Any
    load_scale: Any


def columns(P: ModelArrays, scalar: bool = False) -> Columns:
    """Split P into per-axle columns; scalar=True (N must be 1) gives Python floats for the fast backend."""
    if scalar and P.n != 1:
        raise ValueError("scalar columns need exactly one vehicle")

    def c(a: Array) -> Any:
        return float(a[0]) if scalar else a

    def ax(a: Array) -> tuple[Any, Any, Any]:
        return (c(a[:, 0]), c(a[:, 1]), c(a[:, 2]))

    def slots(a: Array) -> tuple[tuple[Any, ...], ...]:
        return tuple(tuple(c(a[:, i, j]) for j in range(4)) for i in range(3))

    def table(t: Array) -> Any:
        return [float(x) for x in t[0]] if scalar else t

    return Columns(
        W=ax(P.W),
        WU=ax(P.WU),
        SW=ax(P.SW),
        Q=ax(P.Q),
        HR=ax(P.HR),
        R=ax(P.R),
        tyre_p=slots(P.tyre_p),
        tyre_k=slots(P.tyre_k),
        d0t=ax(P.d0t),
        kyt=ax(P.kyt),
        kovt=ax(P.kovt),
        krs=ax(P.krs),
        S=ax(P.S),
        d0s=ax(P.d0s),
        spring_d=(table(P.spring_d[0]), table(P.spring_d[1]), table(P.spring_d[2])),
        spring_f=(table(P.spring_f[0]), table(P.spring_f[1]), table(P.spring_f[2])),
        kfr=c(P.kfr),
        coul=c(P.coul),
        kstick=c(P.kstick),
        m5=c(P.m5),
        lash=c(P.lash),
        msep=c(P.msep),
        load_scale=c(P.load_scale),
    )


def _frame_law(ops: Any, C: Columns, twist: Any) -> tuple[Any, Any]:
    """Tractor frame moment (N.m) and stiffness for twist = rear minus front tractor roll (rad).

    Stuck (stiff) until the coulomb friction moment is reached, then friction plus the elastic frame: a
    continuous piecewise-linear law that, unlike the listing's line 2010, also lets the frame slip."""
    t_break = C.coul / C.kstick
    stuck = ops.absolute(twist) <= t_break
    sign = ops.sign(twist)
    moment = ops.where(stuck, C.kstick * twist, sign * C.coul + C.kfr * (twist - sign * t_break))
    return moment, ops.where(stuck, C.kstick, C.kfr)


def _fifth_wheel_law(ops: Any, C: Columns, rel: Any) -> tuple[Any, Any]:
    """Fifth wheel roll moment (N.m) and stiffness at rel = trailer minus tractor-rear roll (rad).

    The listing's K5 switching (lines 900-910, 2050-2080) read with consistent units: the plate is stiff (M5)
    until the moment reaches the separation moment W5 x FWR (one edge lifts), then the trailer rolls freely on
    the plate edge over the lash angle LASH5 (moment held at W5 x FWR), then it is stiff again (lash taken up)."""
    mag = ops.absolute(rel)
    t_sep = C.msep / C.m5
    stiff_part = ops.minimum(mag, t_sep) + ops.pos(mag - t_sep - C.lash)
    moment = ops.sign(rel) * C.m5 * stiff_part
    stiff = ops.where((mag <= t_sep) | (mag > t_sep + C.lash), C.m5, 0.0 * C.m5)
    return moment, stiff


def frame_moment(P: ModelArrays, twist: Array) -> tuple[Array, Array]:
    """Vectorised frame law for N vehicles."""
    return _frame_law(_ArrayOps, columns(P), twist)  # type: ignore[no-any-return]


def fifth_wheel_moment(P: ModelArrays, rel: Array) -> tuple[Array, Array]:
    """Vectorised fifth wheel law for N vehicles."""
    return _fifth_wheel_law(_ArrayOps, columns(P), rel)  # type: ignore[no-any-return]


# --- the equations ------------------------------------------------------------------------------


def generic_equations(ops: Any, C: Columns, z: Sequence[Any], jac: dict[tuple[int, int], Any] | None) -> list[Any]:
    """grad Pi (15 values) at z (16 values); if `jac` is a dict, the non-zero Jacobian entries are stored in
    it keyed (equation, variable). Values are floats or (N,) arrays depending on the backend `ops`."""
    a = z[IDX_A]
    G: list[Any] = [0.0] * N_EQ
    ls = C.load_scale
    for i in range(3):
        y, h, u, s, p = (z[zi(i, k)] for k in range(5))
        cu, su = ops.cos(u), ops.sin(u)
        cp, sp = ops.cos(p), ops.sin(p)
        d0t = C.d0t[i]
        # tyres (vertical): delta_j = d0t cos u + p_j sin u - h, force k_j max(delta, 0)
        g_h = 0.0 * h
        g_u = C.kovt[i] * u
        H_hh = 0.0 * h
        H_hu = 0.0 * h
        H_uu = C.kovt[i] + 0.0 * h
        for j in range(4):
            tpj, tkj = C.tyre_p[i][j], C.tyre_k[i][j]
            dlt = d0t * cu + tpj * su - h
            kon = ops.where(dlt > 0.0, tkj, 0.0 * tkj)
            F = kon * dlt
            ddu = tpj * cu - d0t * su
            g_h = g_h - F
            g_u = g_u + F * ddu
            H_hh = H_hh + kon
            H_hu = H_hu - kon * ddu
            H_uu = H_uu + kon * ddu * ddu - F * (d0t * cu + tpj * su)
        # springs: compression d0s - s +/- S sin(p - u) (outside +)
        r = p - u
        cr, sr = ops.cos(r), ops.sin(r)
        S = C.S[i]
        Fo, Ko = ops.spring(C.spring_d[i], C.spring_f[i], C.d0s[i] - s + S * sr)
        Fi, Ki = ops.spring(C.spring_d[i], C.spring_f[i], C.d0s[i] - s - S * sr)
        couple = (Fo - Fi) * S * cr
        krs = C.krs[i]
        # constant loads: potential WU[-a(y + R sin u) + h + R cos u] + SW[-a(y + (HR+s) sin u) + h + (HR+s) cos u]
        #                 + Q[-a sin p + cos p]
        W = C.W[i] * ls
        SW = C.SW[i] * ls
        Q = C.Q[i] * ls
        lev = SW * (C.HR[i] + s) + C.WU[i] * ls * C.R[i]
        G[ei(i, 0)] = C.kyt[i] * y - a * W
        G[ei(i, 1)] = g_h + W
        G[ei(i, 2)] = g_u - couple - krs * r - lev * (a * cu + su)
        G[ei(i, 3)] = SW * (cu - a * su) - (Fo + Fi)
        G[ei(i, 4)] = couple + krs * r - Q * (a * cp + sp)
        if jac is None:
            continue
        Hrr = (Ko + Ki) * S * S * cr * cr - (Fo - Fi) * S * sr + krs
        H_sp = -(Ko - Ki) * S * cr
        Y, Hh, U, Sx, Px = (zi(i, k) for k in range(5))
        eY, eH, eU, eS, eP = (ei(i, k) for k in range(5))
        H_su = -H_sp - SW * (a * cu + su)
        H_pu = -Hrr
        jac[eY, Y] = C.kyt[i] + 0.0 * y
        jac[eH, Hh] = H_hh
        jac[eH, U] = H_hu
        jac[eU, Hh] = H_hu
        jac[eU, U] = H_uu + Hrr + lev * (a * su - cu)
        jac[eS, Sx] = Ko + Ki
        jac[eS, Px] = H_sp
        jac[eP, Sx] = H_sp
        jac[eS, U] = H_su
        jac[eU, Sx] = H_su
        jac[eP, Px] = Hrr + Q * (a * sp - cp)
        jac[eP, U] = H_pu
        jac[eU, Px] = H_pu
        jac[eY, IDX_A] = -W
        jac[eS, IDX_A] = -SW * su
        jac[eU, IDX_A] = -lev * cu
        jac[eP, IDX_A] = -Q * cp
    # frame between p1 and p2, fifth wheel between p2 and p3
    p1, p2, p3 = z[zi(0, 4)], z[zi(1, 4)], z[zi(2, 4)]
    m_fr, k_fr = _frame_law(ops, C, p2 - p1)
    m_5, k_5 = _fifth_wheel_law(ops, C, p3 - p2)
    e1, e2, e3 = ei(0, 4), ei(1, 4), ei(2, 4)
    G[e1] = G[e1] - m_fr
    G[e2] = G[e2] + m_fr - m_5
    G[e3] = G[e3] + m_5
    if jac is not None:
        v1, v2, v3 = zi(0, 4), zi(1, 4), zi(2, 4)
        jac[e1, v1] = jac[e1, v1] + k_fr
        jac[e1, v2] = -k_fr
        jac[e2, v1] = -k_fr
        jac[e2, v2] = jac[e2, v2] + k_fr + k_5
        jac[e2, v3] = -k_5
        jac[e3, v2] = -k_5
        jac[e3, v3] = jac[e3, v3] + k_5
    return G


def equations(P: ModelArrays, z: Array, want_jacobian: bool = True) -> tuple[Array, Array | None]:
    """Residual grad Pi (N,15) and Jacobian d(grad Pi)/dz (N,15,16) at states z (N,16), vectorised."""
    n = z.shape[0]
    jac: dict[tuple[int, int], Any] | None = {} if want_jacobian else None
    G = generic_equations(_ArrayOps, columns(P), [z[:, k] for k in range(N_Z)], jac)
    Garr = np.stack([np.broadcast_to(g, (n,)) for g in G], axis=1)
    if jac is None:
        return Garr, None
    J = np.zeros((n, N_EQ, N_Z))
    for (e, v), val in jac.items():
        J[:, e, v] = val
    return Garr, J


class ScalarSystem:
    """The equations of ONE vehicle on the fast float backend: residual and Jacobian as numpy arrays."""

    def __init__(self, P: ModelArrays):
        self.P = P
        self.C = columns(P, scalar=True)
        self.scale = float(P.W[0].sum() * P.load_scale[0])

    def residual(self, z: Array) -> Array:
        return np.array(generic_equations(_FloatOps, self.C, z.tolist(), None))

    def residual_jacobian(self, z: Array) -> tuple[Array, Array]:
        jac: dict[tuple[int, int], Any] = {}
        G = generic_equations(_FloatOps, self.C, z.tolist(), jac)
        J = np.zeros((N_EQ, N_Z))
        for (e, v), val in jac.items():
            J[e, v] = val
        return np.array(G), J

    def tyre_forces(self, z: Array) -> list[list[float]]:
        """Ground-normal tyre forces per axle and slot (3 x 4), N."""
        C = self.C
        out = []
        for i in range(3):
            h, u = float(z[zi(i, 1)]), float(z[zi(i, 2)])
            cu, su = math.cos(u), math.sin(u)
            row = []
            for j in range(4):
                d = C.d0t[i] * cu + C.tyre_p[i][j] * su - h
                row.append(C.tyre_k[i][j] * d if d > 0 else 0.0)
            out.append(row)
        return out

    def lift_margins(self, z: Array) -> list[float]:
        """Inner inside tyre deflection over its static value per axle: 1 at rest, 0 at wheel lift."""
        C = self.C
        out = []
        for i in range(3):
            h, u = float(z[zi(i, 1)]), float(z[zi(i, 2)])
            out.append((C.d0t[i] * math.cos(u) + C.tyre_p[i][INSIDE_INNER] * math.sin(u) - h) / C.d0t[i])
        return out

    def joint_moments(self, z: Array) -> tuple[float, float]:
        """(fifth wheel moment, frame moment), N.m."""
        p1, p2, p3 = float(z[zi(0, 4)]), float(z[zi(1, 4)]), float(z[zi(2, 4)])
        return _fifth_wheel_law(_FloatOps, self.C, p3 - p2)[0], _frame_law(_FloatOps, self.C, p2 - p1)[0]

    def relative_residual(self, z: Array) -> float:
        return float(np.max(np.abs(self.residual(z)))) / self.scale

    def newton(self, z: Array, unknowns: Index, tol: float = 1e-11, max_iter: int = 40) -> tuple[Array, bool]:
        """Damped Newton for one vehicle (same rules as `newton`)."""
        z = z.copy()
        G, J = self.residual_jacobian(z)
        err = float(np.max(np.abs(G))) / self.scale
        for _ in range(max_iter):
            if err < tol:
                return z, True
            try:
                dx = np.linalg.solve(J[:, unknowns], -G)
            except np.linalg.LinAlgError:
                return z, False
            frac = 1.0
            accepted = False
            for _half in range(6):
                trial = z.copy()
                trial[unknowns] += frac * dx
                Gt, Jt = self.residual_jacobian(trial)
                et = float(np.max(np.abs(Gt))) / self.scale
                if et < err:
                    z, G, J, err, accepted = trial, Gt, Jt, et, True
                    break
                frac *= 0.5
            if not accepted:
                z = z.copy()
                z[unknowns] += dx
                G, J = self.residual_jacobian(z)
                err = float(np.max(np.abs(G))) / self.scale
            if not np.isfinite(err):
                return z, False
        return z, err < tol


def residual_scale(P: ModelArrays) -> Array:
    """Per-equation scale (N,15) that makes residuals relative: forces / gross weight, moments / (weight x 1 m)."""
    wt = P.W.sum(axis=1) * P.load_scale
    return np.repeat(wt[:, None], N_EQ, axis=1)


def relative_residual(P: ModelArrays, z: Array) -> Array:
    """Largest relative equilibrium residual of each state (N,)."""
    G, _ = equations(P, z, want_jacobian=False)
    return np.max(np.abs(G) / residual_scale(P), axis=1)


def tyre_deflections(P: ModelArrays, z: Array) -> Array:
    """Tyre deflections (N,3,4), m (negative = off the ground)."""
    out = np.empty((z.shape[0], 3, 4))
    for i in range(3):
        h, u = z[:, zi(i, 1)], z[:, zi(i, 2)]
        out[:, i, :] = P.d0t[:, i, None] * np.cos(u)[:, None] + P.tyre_p[:, i, :] * np.sin(u)[:, None] - h[:, None]
    return out


def lift_margins(P: ModelArrays, z: Array) -> Array:
    """Deflection of the inner tyre on the inside (high) side of each axle over its static value (N,3):
    1 at rest, 0 when the axle's inside wheels leave the ground."""
    return tyre_deflections(P, z)[:, :, INSIDE_INNER] / P.d0t


def tyre_forces(P: ModelArrays, z: Array) -> Array:
    """Ground-normal tyre forces (N,3,4), N."""
    return np.where(tyre_deflections(P, z) > 0, P.tyre_k * tyre_deflections(P, z), 0.0)


def newton(
    P: ModelArrays,
    z: Array,
    unknowns: Index,
    tol: float = 1e-11,
    max_iter: int = 40,
) -> tuple[Array, Index]:
    """Solve grad Pi = 0 for the columns `unknowns` of z (the others are prescribed), from the guess z.

    Returns (z, converged (N,) bool). Damped: a step that does not reduce the residual is halved, down to
    1/32; if none reduces it the full step is taken (a kink of the piecewise-linear laws), and Newton goes on.
    Vehicles that have converged drop out of the iteration.
    """
    z = z.copy()
    scale = residual_scale(P)
    G, J = equations(P, z)
    assert J is not None
    err = np.max(np.abs(G) / scale, axis=1)
    done = err < tol
    for _ in range(max_iter):
        if done.all():
            break
        act = np.flatnonzero(~done)
        Ja = J[act][:, :, unknowns]
        try:
            dx = np.linalg.solve(Ja, -G[act][:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            # one singular Jacobian (a lifted tyre, a separated fifth wheel) must not cost the whole batch a
            # per-vehicle loop: the stacked pseudo-inverse is the least-squares step for all at once
            dx = (np.linalg.pinv(Ja, rcond=1e-13) @ -G[act][:, :, None])[:, :, 0]
        Pa = subset(P, act)
        z_act = z[act]
        new_z = z_act.copy()
        new_z[:, unknowns] += dx
        new_G, new_J = equations(Pa, new_z)
        assert new_J is not None
        new_err = np.max(np.abs(new_G) / scale[act], axis=1)
        worse = np.flatnonzero(~(new_err < err[act]))
        frac = 0.5
        while worse.size and frac > 1.0 / 64:
            trial = z_act[worse].copy()
            trial[:, unknowns] += frac * dx[worse]
            Pw = subset(Pa, worse)
            Gt, Jt = equations(Pw, trial)
            assert Jt is not None
            et = np.max(np.abs(Gt) / scale[act][worse], axis=1)
            ok = et < err[act][worse]
            idx = worse[ok]
            new_z[idx], new_G[idx], new_J[idx], new_err[idx] = trial[ok], Gt[ok], Jt[ok], et[ok]
            worse = worse[~ok]
            frac *= 0.5
        z[act], G[act], J[act], err[act] = new_z, new_G, new_J, new_err
        done = err < tol
    return z, done


def _subset(P: ModelArrays, mask: Index) -> ModelArrays:
    if mask.all():
        return P
    kw: dict[str, Any] = {}
    for name in P.__dataclass_fields__:
        val = getattr(P, name)
        if isinstance(val, tuple):
            kw[name] = tuple(x[mask] for x in val)
        else:
            kw[name] = val[mask]
    return ModelArrays(**kw)


def subset(P: ModelArrays, mask: Index) -> ModelArrays:
    """The vehicles of P selected by a boolean mask or index array."""
    m = np.asarray(mask)
    if m.dtype != bool:
        b = np.zeros(P.n, dtype=bool)
        b[m] = True
        m = b
    return _subset(P, m)
