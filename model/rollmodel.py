"""Equilibrium equations of the report's static roll model (UMTRI, Appendix B), batched over vehicles.

The tractor-semitrailer is idealised as in the report: three lumped axles i = 1 (front), 2 (tractor rear
group), 3 (trailer group); on each an unsprung body (the axle) and a sprung body (tractor front, tractor rear,
trailer) pinned laterally at the roll centre and carried by two springs perpendicular to the axle; the two
tractor bodies joined by the frame (torsion spring with coulomb friction), tractor rear and trailer by the
fifth wheel (roll stiffness with lash, limited by plate separation). Vertical loads per axle are fixed by the
longitudinal statics (the fifth wheel load W5 and the frame shear WFR are constants), and so are the lateral
shears at the joints (AY times those loads), exactly as in the report's program.

Generalised coordinates per axle (SI, small or large angles alike):
    y  lateral displacement of the axle's ground reference point over the outside tyres' contact patches (the
       lateral tyre deflection; those patches stay on the ground, the listing's T - Y and T + A - Y), m
    h  rise of the axle (tyre deflection at the centre line decreases by h), m
    u  axle (unsprung) roll angle, rad, positive = rolling toward +y (outward in the turn, down-slope on a deck)
    s  suspension extension at the roll centre along the axle normal, m
    p  sprung-body roll angle, rad (p of axle 3 is the trailer roll, the path parameter)

Equilibrium is the virtual-work balance of every force: the conservative part (springs, joints, gravity (-W) and
lateral inertia (+a W, a in g) of every mass and the fixed joint shears) is the gradient of a potential; the
tyres' ground forces act where the contact patches are (the outside patches stay on the ground while the axle moves
over them by y), which is not a potential force. The residual has 15 equations (order y, h, u, s, p per axle), the
Jacobian is analytic (not symmetric). docs/model.md derives every term.

Conventions (`Conventions`, selected by name): "report" (default) is the listing's mechanics: the tractor frame never
slips (line 2010) and the overturning stiffness counts the loaded outside tyres (x2 duals, x1 singles, lines
600-640). The alternatives name our earlier choices: a slipping frame and KOVT counted for every tyre.

Everything here is vectorised over a leading batch axis N; the single-vehicle solver uses N = 1.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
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
OUTSIDE = (False, False, True, True)  # the loaded outside tyres carry the lateral force; their patches stay put


@dataclass(frozen=True)
class Conventions:
    """How the model reads the listing where a choice changes the answer (docs/validation.md, "Conventions")."""

    name: str
    frame: str  # "stuck": the listing's frame never slips (line 2010); "slipping": coulomb breakaway then KFR
    kovt: str  # "outside": KOVT x loaded outside tyres (x2 duals, x1 singles); "all": x every tyre

    def to_dict(self) -> dict[str, str]:
        return {"name": self.name, "frame": self.frame, "kovt": self.kovt}


CONVENTIONS: dict[str, Conventions] = {
    "report": Conventions("report", "stuck", "outside"),
    "slipping-frame": Conventions("slipping-frame", "slipping", "outside"),
    "kovt-all-tyres": Conventions("kovt-all-tyres", "stuck", "all"),
    "legacy": Conventions("legacy", "slipping", "all"),
}
DEFAULT_CONVENTIONS = "report"


def conventions(name: str | Conventions | None = None) -> Conventions:
    """The named conventions (None: the default, the report's). Raises ValueError naming the choices."""
    if isinstance(name, Conventions):
        return name
    key = DEFAULT_CONVENTIONS if name is None else name
    try:
        return CONVENTIONS[key]
    except KeyError:
        raise ValueError(
            f"unknown model conventions {key!r}: use one of {', '.join(repr(k) for k in CONVENTIONS)}"
        ) from None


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
    frame_slips: NDArray[np.bool_]  # (N,) False: the frame stays stuck (the report's convention)
    kstick: Array  # (N,) stuck-frame stiffness, N.m/rad
    m5: Array  # (N,) fifth wheel roll stiffness, N.m/rad
    lash: Array  # (N,) fifth wheel lash (free play from centre), rad
    msep: Array  # (N,) fifth wheel separation moment W5*FWR, N.m
    load_scale: Array  # (N,) factor on every weight (cos(theta) in tilt mode, else 1)
    conventions: str = DEFAULT_CONVENTIONS  # name of the Conventions the arrays were built with
    # the three axles' spring tables padded to one length along their last segments (N,3,K), for `equations`;
    # None: built from spring_d / spring_f when needed
    spring_dp: Array | None = None
    spring_fp: Array | None = None

    @property
    def n(self) -> int:
        return int(self.W.shape[0])

    def scaled_loads(self, factor: Array | float) -> ModelArrays:
        """The same vehicles with every gravity load multiplied by `factor` (N,) (tilt mode: cos theta)."""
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


_AXLE_FIELDS = tuple(
    (f"WAXL{x}", f"WU{x}", f"HR{x}", f"R{x}", f"T{x}", f"A{x}", f"KT{x}1", f"KYT{x}", f"KOVT{x}", f"KRS{x}", f"S{x}",
     f"spring{x}")  # fmt: skip
    for x in (1, 2, 3)
)


def model_arrays(vehicles: Sequence[Vehicle], conv: str | Conventions | None = None) -> ModelArrays:
    """Stack vehicles into the solver's arrays (SI, weights in N) under the named conventions (default: report)."""
    cv = conventions(conv)
    n = len(vehicles)
    if n == 0:
        raise ValueError("no vehicles")
    g = G0
    kmax = [max(len(getattr(v, f"spring{i}").deflection) for v in vehicles) for i in (1, 2, 3)]
    outside = cv.kovt == "outside"
    # per vehicle and axle, built as lists (numpy's element assignment costs more than the arithmetic)
    lists: tuple[list[float], ...] = tuple([] for _ in range(12))
    Wl, WUl, HRl, Rl, tpl, tkl, kytl, kovtl, krsl, Sl, Ql, d0sl = lists
    sdl: list[list[float]] = [[], [], []]
    sfl: list[list[float]] = [[], [], []]
    for v in vehicles:
        w5, wfr, ws1 = v.W5 * g, v.WFR * g, v.WS1 * g
        ws2, ws3 = v.WS2 * g, v.WS3 * g
        na = (1, v.NA2, v.NA3)
        Wv: list[float] = []
        WUv: list[float] = []
        tpv: list[float] = []
        tkv: list[float] = []
        d0sv: list[float] = []
        for i, names in enumerate(_AXLE_FIELDS):
            wax, wu, hr_, r_, t_, a_, kt_, kyt_, kovt_, krs_, s_, spring_ = names
            Wv.append(getattr(v, wax) * g)
            WUv.append(getattr(v, wu) * g)
            T, A = getattr(v, t_), getattr(v, a_)
            kt = getattr(v, kt_) * na[i]
            tpv.extend((-(T + A), -T, T, T + A))
            if A > 0:
                tkv.extend((kt, kt, kt, kt))
                ntyres = 4
            else:
                tkv.extend((0.0, kt, kt, 0.0))
                ntyres = 2
            # the loaded outside tyres (x2 duals, x1 singles, each of NA axles) carry the lateral force (listing
            # lines 330, 600-640, 2860-2910); KOVT as the conventions say
            n_out = ntyres // 2
            kytl.append(getattr(v, kyt_) * n_out * na[i])
            kovtl.append(getattr(v, kovt_) * (n_out if outside else ntyres) * na[i])
            krsl.append(getattr(v, krs_))
            Sl.append(getattr(v, s_))
            HRl.append(getattr(v, hr_))
            Rl.append(getattr(v, r_))
            table: SpringTable = getattr(v, spring_)
            d, f = _pad_table(table, kmax[i], na[i])
            sdl[i].extend(d)
            sfl[i].extend(f)
            # static spring deflection: each side carries half the sprung load (table already x axles)
            d0sv.append(table.static_deflection((Wv[i] - WUv[i]) / 2.0 / na[i]))
        hr = (v.HR1, v.HR2, v.HR3)
        Ql.extend(
            (
                ws1 * (v.ZS1 - hr[0]) + wfr * (v.ZFR - hr[0]),
                ws2 * (v.ZS2 - hr[1]) + w5 * (v.Z5 - hr[1]) - wfr * (v.ZFR - hr[1]),
                ws3 * (v.ZS3 - hr[2]) - w5 * (v.Z5 - hr[2]),
            )
        )
        Wl.extend(Wv)
        WUl.extend(WUv)
        tpl.extend(tpv)
        tkl.extend(tkv)
        d0sl.extend(d0sv)

    def arr(x: list[float], *shape: int) -> Array:
        return np.array(x, dtype=float).reshape(n, *shape)

    W, WU, Q, HR, R = arr(Wl, 3), arr(WUl, 3), arr(Ql, 3), arr(HRl, 3), arr(Rl, 3)
    tp, tk = arr(tpl, 3, 4), arr(tkl, 3, 4)
    kyt, kovt, krs, S, d0s = arr(kytl, 3), arr(kovtl, 3), arr(krsl, 3), arr(Sl, 3), arr(d0sl, 3)
    sd = [arr(sdl[i], kmax[i]) for i in range(3)]
    sf = [arr(sfl[i], kmax[i]) for i in range(3)]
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
        frame_slips=np.full(n, cv.frame == "slipping"),
        kstick=np.full(n, FRAME_STICK_STIFFNESS_NM_PER_RAD),
        m5=np.array([v.M5 for v in vehicles]),
        lash=np.array([v.LASH5 for v in vehicles]),
        msep=np.array([v.W5 * g * v.FWR for v in vehicles]),
        load_scale=np.ones(n),
        conventions=cv.name,
    )
    dp, fp = _pad_axles(arrays.spring_d, arrays.spring_f)
    return replace(arrays, spring_dp=dp, spring_fp=fp)


def _pad_axles(sd: Sequence[Array], sf: Sequence[Array]) -> tuple[Array, Array]:
    """The axles' spring tables (N,K_i) padded to one length K along their last segments: (N,3,K) each."""
    k = max(d.shape[1] for d in sd)
    n = sd[0].shape[0]
    dp, fp = np.empty((n, 3, k)), np.empty((n, 3, k))
    for i in range(3):
        d, f = sd[i], sf[i]
        ki = d.shape[1]
        dp[:, i, :ki], fp[:, i, :ki] = d, f
        if ki < k:
            ext = 0.1 * np.arange(1, k - ki + 1)
            slope = (f[:, -1] - f[:, -2]) / (d[:, -1] - d[:, -2])
            dp[:, i, ki:] = d[:, -1:] + ext
            fp[:, i, ki:] = f[:, -1:] + slope[:, None] * ext
    return dp, fp


def _spring_pairs(P: ModelArrays, delta: Array) -> tuple[Array, Array]:
    """Force (N) and stiffness (N/m) of the springs at compressions delta (N,3,2) (outside, inside per axle)."""
    dp, fp = (P.spring_dp, P.spring_fp) if P.spring_dp is not None else _pad_axles(P.spring_d, P.spring_f)
    assert fp is not None
    n, _, k = dp.shape
    seg = (delta[..., None] >= dp[:, :, None, 1 : k - 1]).sum(axis=3)  # segment 0 .. k-2 holding delta
    at = np.arange(0, 3 * n * k, k).reshape(n, 3, 1) + seg
    dpf, fpf = dp.reshape(-1), fp.reshape(-1)
    d0, f0 = dpf[at], fpf[at]
    stiff = (fpf[at + 1] - f0) / (dpf[at + 1] - d0)
    return f0 + (delta - d0) * stiff, stiff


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
    def spring(d: Sequence[float], f: Sequence[float], delta: float, at: float) -> tuple[float, float]:
        k = len(d)
        j = bisect.bisect_right(d, at, 1, k - 1)  # segment j-1 .. j, chosen at compression `at`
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
    def spring(d_tab: Array, f_tab: Array, delta: Array, at: Array) -> tuple[Array, Array]:
        return spring_force(d_tab, f_tab, delta, at)


def spring_force(d_tab: Array, f_tab: Array, delta: Array, at: Array | None = None) -> tuple[Array, Array]:
    """Piecewise-linear spring: force (N) and stiffness (N/m) at compression delta (N,), end segments extended;
    the segment is the one holding compression `at` (default delta)."""
    k = d_tab.shape[1]
    seg = ((delta if at is None else at)[:, None] >= d_tab[:, 1 : k - 1]).sum(axis=1)  # 0 .. k-2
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
    frame_slips: Any
    kstick: Any
    m5: Any
    lash: Any
    msep: Any
    load_scale: Any
    slots: tuple[tuple[int, ...], ...]  # per axle, the tyre slots with stiffness (singles use 2 of the 4)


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
        frame_slips=bool(P.frame_slips[0]) if scalar else P.frame_slips,
        kstick=c(P.kstick),
        m5=c(P.m5),
        lash=c(P.lash),
        msep=c(P.msep),
        load_scale=c(P.load_scale),
        slots=tuple(tuple(j for j in range(4) if bool(np.any(P.tyre_k[:, i, j] > 0))) for i in range(3)),
    )


def _frame_law(ops: Any, C: Columns | ModelArrays, twist: Any, at: Any = None) -> tuple[Any, Any]:
    """Tractor frame moment (N.m) at twist = rear minus front tractor roll (rad), and its stiffness at twist `at`.

    Report convention (frame_slips False): stuck at the listing's 900 000 lb.in/deg for good (line 2010 sets it
    at the first step and nothing resets it). Slipping convention: stuck until the coulomb friction moment is
    reached, then friction plus the elastic frame (continuous, piecewise linear)."""
    t_break = C.coul / C.kstick
    sign = ops.sign(twist)
    slipped = (ops.absolute(twist) > t_break) & C.frame_slips
    moment = ops.where(slipped, sign * C.coul + C.kfr * (twist - sign * t_break), C.kstick * twist)
    if at is not None:
        slipped = (ops.absolute(at) > t_break) & C.frame_slips
    return moment, ops.where(slipped, C.kfr, C.kstick)


def _fifth_wheel_law(ops: Any, C: Columns | ModelArrays, rel: Any, at: Any = None) -> tuple[Any, Any]:
    """Fifth wheel roll moment (N.m) at rel = trailer minus tractor-rear roll (rad), and its stiffness at `at`.

    The listing's K5 switching (lines 900-910, 2050-2080) read with consistent units: the plate is stiff (M5)
    until the moment reaches the separation moment W5 x FWR (one edge lifts), then the trailer rolls freely on
    the plate edge over the lash angle LASH5 (moment held at W5 x FWR), then it is stiff again (lash taken up)."""
    mag = ops.absolute(rel)
    t_sep = C.msep / C.m5
    stiff_part = ops.minimum(mag, t_sep) + ops.pos(mag - t_sep - C.lash)
    moment = ops.sign(rel) * C.m5 * stiff_part
    m = mag if at is None else ops.absolute(at)
    stiff = ops.where((m <= t_sep) | (m > t_sep + C.lash), C.m5, 0.0 * C.m5)
    return moment, stiff


# --- the equations ------------------------------------------------------------------------------


def generic_equations(
    ops: Any,
    C: Columns,
    z: Sequence[Any],
    jac: dict[tuple[int, int], Any] | None,
    regime: Sequence[Any] | None = None,
) -> list[Any]:
    """Residual (15 values) at z (16 values); if `jac` is a dict, the non-zero Jacobian entries are stored in it
    keyed (equation, variable). Values are floats or (N,) arrays depending on the backend `ops`.

    `regime` (a state like z): take the piecewise laws' segments (springs, tyre contact, frame and fifth wheel)
    at that state instead of at z, as the listing's incremental scheme does (its switches lag one step)."""
    a = z[IDX_A]
    G: list[Any] = [0.0] * N_EQ
    ls = C.load_scale
    zr = z if regime is None else regime
    for i in range(3):
        o = 1 + 5 * i
        y, h, u, s, p = z[o], z[o + 1], z[o + 2], z[o + 3], z[o + 4]
        cu, su = ops.cos(u), ops.sin(u)
        cp, sp = ops.cos(p), ops.sin(p)
        d0t = C.d0t[i]
        kyt = C.kyt[i]
        # tyres: vertical ground force F_j = k_j max(delta_j, 0) at the patch, horizontal offset X_j from the
        # axle's ground reference point; the outside patches stay on the ground, so the axle point above them
        # is at x_j = p_j - y along the axle (listing T - Y, T + A - Y); the inside ones move with the axle
        g_h = 0.0 * h
        g_u = C.kovt[i] * u - kyt * y * h  # lateral ground force -kyt y acts at the ground, h below the reference
        H_hy = 0.0 * h
        H_hh = 0.0 * h
        H_hu = 0.0 * h
        H_uy = -kyt * h
        H_uh = -kyt * y
        H_uu = C.kovt[i] + 0.0 * h
        if regime is not None:
            ur, hr_, yr = zr[zi(i, 2)], zr[zi(i, 1)], zr[zi(i, 0)]
            cur, sur = ops.cos(ur), ops.sin(ur)
        for j in C.slots[i]:
            tpj, tkj = C.tyre_p[i][j], C.tyre_k[i][j]
            out = OUTSIDE[j]
            x = tpj - y if out else tpj
            dlt = d0t * cu + x * su - h
            if regime is None:
                kon = ops.where(dlt > 0.0, tkj, 0.0 * tkj)
            else:
                xr = tpj - yr if out else tpj
                kon = ops.where(d0t * cur + xr * sur - hr_ > 0.0, tkj, 0.0 * tkj)
            F = kon * dlt
            X = x * cu - d0t * su
            dz = d0t * cu + x * su
            g_h = g_h - F
            g_u = g_u + F * X
            H_hh = H_hh + kon
            H_hu = H_hu - kon * X
            H_uh = H_uh - kon * X
            H_uu = H_uu + kon * X * X - F * dz
            if out:
                H_hy = H_hy + kon * su
                H_uy = H_uy - kon * su * X - F * cu
        # springs: compression d0s - s +/- S sin(p - u) (outside +)
        r = p - u
        cr, sr = ops.cos(r), ops.sin(r)
        S = C.S[i]
        dfo = C.d0s[i] - s + S * sr
        dfi = C.d0s[i] - s - S * sr
        if regime is None:
            ato, ati = dfo, dfi
        else:
            srr = ops.sin(zr[zi(i, 4)] - zr[zi(i, 2)])
            ato, ati = C.d0s[i] - zr[zi(i, 3)] + S * srr, C.d0s[i] - zr[zi(i, 3)] - S * srr
        Fo, Ko = ops.spring(C.spring_d[i], C.spring_f[i], dfo, ato)
        Fi, Ki = ops.spring(C.spring_d[i], C.spring_f[i], dfi, ati)
        couple = (Fo - Fi) * S * cr
        krs = C.krs[i]
        # constant loads: potential WU[-a(y + R sin u) + h + R cos u] + SW[-a(y + (HR+s) sin u) + h + (HR+s) cos u]
        #                 + Q[-a sin p + cos p]
        W = C.W[i] * ls
        SW = C.SW[i] * ls
        Q = C.Q[i] * ls
        lev = SW * (C.HR[i] + s) + C.WU[i] * ls * C.R[i]
        G[ei(i, 0)] = kyt * y - a * W
        G[ei(i, 1)] = g_h + W
        G[ei(i, 2)] = g_u - couple - krs * r - lev * (a * cu + su)
        G[ei(i, 3)] = SW * (cu - a * su) - (Fo + Fi)
        G[ei(i, 4)] = couple + krs * r - Q * (a * cp + sp)
        if jac is None:
            continue
        Hrr = (Ko + Ki) * S * S * cr * cr - (Fo - Fi) * S * sr + krs
        H_sp = -(Ko - Ki) * S * cr
        Y, Hh, U, Sx, Px = o, o + 1, o + 2, o + 3, o + 4
        eY, eH, eU, eS, eP = o - 1, o, o + 1, o + 2, o + 3
        H_su = -H_sp - SW * (a * cu + su)
        H_pu = -Hrr
        jac[eY, Y] = kyt + 0.0 * y
        jac[eH, Y] = H_hy
        jac[eH, Hh] = H_hh
        jac[eH, U] = H_hu
        jac[eU, Y] = H_uy
        jac[eU, Hh] = H_uh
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
    if regime is None:
        m_fr, k_fr = _frame_law(ops, C, p2 - p1)
        m_5, k_5 = _fifth_wheel_law(ops, C, p3 - p2)
    else:
        r1, r2, r3 = zr[zi(0, 4)], zr[zi(1, 4)], zr[zi(2, 4)]
        m_fr, k_fr = _frame_law(ops, C, p2 - p1, r2 - r1)
        m_5, k_5 = _fifth_wheel_law(ops, C, p3 - p2, r3 - r2)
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


_FILL_CACHE: dict[tuple[tuple[int, int], ...], tuple[Array, Array]] = {}


_OUT3 = np.array(OUTSIDE, dtype=float)[None, None, :]


def equations(P: ModelArrays, z: Array, want_jacobian: bool = True) -> tuple[Array, Array | None]:
    """Residual (N,15) and Jacobian d(residual)/dz (N,15,16) at states z (N,16), vectorised over vehicles, axles and
    tyres at once (the same equations as `generic_equations`, which the tests compare it with)."""
    n = z.shape[0]
    q = z[:, 1:16].reshape(n, 3, 5)
    a = z[:, IDX_A][:, None]
    y, h, u, s, p = q[:, :, 0], q[:, :, 1], q[:, :, 2], q[:, :, 3], q[:, :, 4]
    cu, su, cp, sp = np.cos(u), np.sin(u), np.cos(p), np.sin(p)
    ls = P.load_scale[:, None]
    d0t, kyt, kovt = P.d0t, P.kyt, P.kovt
    x = P.tyre_p - _OUT3 * y[:, :, None]
    cu3, su3 = cu[:, :, None], su[:, :, None]
    dlt = d0t[:, :, None] * cu3 + x * su3 - h[:, :, None]
    kon = np.where(dlt > 0.0, P.tyre_k, 0.0)
    F = kon * dlt
    X = x * cu3 - d0t[:, :, None] * su3
    r = p - u
    cr, sr = np.cos(r), np.sin(r)
    S = P.S
    base = P.d0s - s
    Ssr = S * sr
    Fs, Ks = _spring_pairs(P, np.stack([base + Ssr, base - Ssr], axis=2))
    Fo, Fi, Ko, Ki = Fs[:, :, 0], Fs[:, :, 1], Ks[:, :, 0], Ks[:, :, 1]
    couple = (Fo - Fi) * S * cr
    W, SW, Q = P.W * ls, P.SW * ls, P.Q * ls
    lev = SW * (P.HR + s) + P.WU * ls * P.R
    G = np.empty((n, 3, 5))
    G[:, :, 0] = kyt * y - a * W
    G[:, :, 1] = W - F.sum(axis=2)
    G[:, :, 2] = kovt * u - kyt * y * h + (F * X).sum(axis=2) - couple - P.krs * r - lev * (a * cu + su)
    G[:, :, 3] = SW * (cu - a * su) - (Fo + Fi)
    G[:, :, 4] = couple + P.krs * r - Q * (a * cp + sp)
    p1, p2, p3 = p[:, 0], p[:, 1], p[:, 2]
    m_fr, k_fr = _frame_law(_ArrayOps, P, p2 - p1)  # P has the joint columns under the same names
    m_5, k_5 = _fifth_wheel_law(_ArrayOps, P, p3 - p2)
    G[:, 0, 4] -= m_fr
    G[:, 1, 4] += m_fr - m_5
    G[:, 2, 4] += m_5
    Garr = G.reshape(n, 15)
    if not want_jacobian:
        return Garr, None
    # each axle's block (equation y h u s p) x (variable a y h u s p), then placed in the (N,15,16) Jacobian
    B = np.zeros((n, 3, 5, 6))
    kX = (kon * X).sum(axis=2)
    out_k = (kon * _OUT3).sum(axis=2)
    Hrr = (Ko + Ki) * S * S * cr * cr - (Fo - Fi) * S * sr + P.krs
    H_sp = -(Ko - Ki) * S * cr
    H_su = -H_sp - SW * (a * cu + su)
    B[:, :, 0, 1] = kyt
    B[:, :, 0, 0] = -W
    B[:, :, 1, 1] = out_k * su
    B[:, :, 1, 2] = kon.sum(axis=2)
    B[:, :, 1, 3] = -kX
    B[:, :, 2, 1] = -kyt * h + (_OUT3 * (-kon * su3 * X - F * cu3)).sum(axis=2)
    B[:, :, 2, 2] = -kX - kyt * y
    B[:, :, 2, 3] = (
        kovt + (kon * X * X - F * (d0t[:, :, None] * cu3 + x * su3)).sum(axis=2) + Hrr + lev * (a * su - cu)
    )
    B[:, :, 2, 4] = H_su
    B[:, :, 2, 5] = -Hrr
    B[:, :, 2, 0] = -lev * cu
    B[:, :, 3, 3] = H_su
    B[:, :, 3, 4] = Ko + Ki
    B[:, :, 3, 5] = H_sp
    B[:, :, 3, 0] = -SW * su
    B[:, :, 4, 3] = -Hrr
    B[:, :, 4, 4] = H_sp
    B[:, :, 4, 5] = Hrr + Q * (a * sp - cp)
    B[:, :, 4, 0] = -Q * cp
    B[:, 0, 4, 5] += k_fr
    B[:, 1, 4, 5] += k_fr + k_5
    B[:, 2, 4, 5] += k_5
    J = np.zeros((n, 3, 5, N_Z))
    J[:, :, :, 0] = B[:, :, :, 0]
    for i in range(3):
        J[:, i, :, 1 + 5 * i : 6 + 5 * i] = B[:, i, :, 1:]
    v1, v2, v3 = zi(0, 4), zi(1, 4), zi(2, 4)
    J[:, 0, 4, v2] = -k_fr
    J[:, 1, 4, v1] = -k_fr
    J[:, 1, 4, v3] = -k_5
    J[:, 2, 4, v2] = -k_5
    return Garr, J.reshape(n, N_EQ, N_Z)


def equations_generic(P: ModelArrays, z: Array, want_jacobian: bool = True) -> tuple[Array, Array | None]:
    """`equations` by `generic_equations` on the numpy backend (the reference the fast form is tested against)."""
    n = z.shape[0]
    jac: dict[tuple[int, int], Any] | None = {} if want_jacobian else None
    G = generic_equations(_ArrayOps, columns(P), [z[:, k] for k in range(N_Z)], jac)
    Garr = np.stack([np.broadcast_to(g, (n,)) for g in G], axis=1)
    if jac is None:
        return Garr, None
    keys = tuple(jac)
    idx = _FILL_CACHE.get(keys)
    if idx is None:
        idx = _FILL_CACHE[keys] = (np.array([k[0] for k in keys]), np.array([k[1] for k in keys]))
    J = np.zeros((n, N_EQ, N_Z))
    J[:, idx[0], idx[1]] = np.stack([np.broadcast_to(v, (n,)) for v in jac.values()], axis=1)
    return Garr, J


_FILL_FLAT: dict[tuple[tuple[int, ...], ...], Array] = {}


def _fill(jac: dict[tuple[int, int], Any], slots: tuple[tuple[int, ...], ...]) -> Array:
    """The dense (15,16) Jacobian from the scalar entries generic_equations stored for a vehicle whose loaded tyre
    slots are `slots`: their order depends on nothing else, so its flat indices are cached per slots."""
    flat = _FILL_FLAT.get(slots)
    if flat is None or flat.size != len(jac):
        flat = _FILL_FLAT[slots] = np.array([e * N_Z + v for e, v in jac])
    J = np.zeros(N_EQ * N_Z)
    J[flat] = np.fromiter(jac.values(), float, len(jac))
    return J.reshape(N_EQ, N_Z)


_KERNEL: Any = None  # model.kernel once imported, False where it cannot be (numba missing): the reference alone


_REFERENCE_ONLY = False


def kernel() -> Any:
    """The compiled kernels (model.kernel, imported on first use), or None where numba is not installed or
    `reference_only` is in force (the pure-Python formulation, the reference the kernels are tested against, is
    used then)."""
    global _KERNEL
    if _REFERENCE_ONLY:
        return None
    if _KERNEL is None:
        try:
            from . import kernel as k

            # one small call: numba or llvmlite that imports but cannot compile or load here (a broken cache, a CPU
            # it was not built for) is found now, and the reference serves instead of a failing solve
            eye = np.eye(16)
            if k.orientation(eye[:15].copy(), eye[15].copy(), np.ones(16)) not in (1.0, -1.0):
                raise RuntimeError("the kernels' smoke check gave a wrong orientation")
            _KERNEL = k
        except ImportError:
            _KERNEL = False
        except Exception as exc:  # noqa: BLE001 - any failure of the compiled path leaves the reference
            logging.getLogger(__name__).warning(
                "the compiled roll-model kernels cannot run here (%s: %s): the reference formulation is used",
                type(exc).__name__,
                exc,
            )
            _KERNEL = False
    return _KERNEL or None


def kernels_compiled() -> bool:
    """True when numba's cache of model.kernel (model/__pycache__) is newer than model/kernel.py, or numba is
    not installed (nothing to compile)."""
    from importlib.util import find_spec
    from pathlib import Path

    if find_spec("numba") is None:
        return True
    here = Path(__file__).resolve().parent
    index = [p.stat().st_mtime for p in (here / "__pycache__").glob("kernel.*.nbi")]
    return bool(index) and max(index) >= (here / "kernel.py").stat().st_mtime


@contextmanager
def reference_only() -> Iterator[None]:
    """Within: every solver uses the pure-Python/numpy formulation, no compiled kernel (tests/test_kernel.py
    compares the two)."""
    global _REFERENCE_ONLY
    before, _REFERENCE_ONLY = _REFERENCE_ONLY, True
    try:
        yield
    finally:
        _REFERENCE_ONLY = before


class ScalarSystem:
    """The equations of ONE vehicle on the fast float backend: residual and Jacobian as numpy arrays (by the
    compiled kernel where it is available, else by generic_equations)."""

    _kp: tuple[Array, Array, Array] | None = None  # the kernel's (parameters, spring tables) of this vehicle

    def __init__(self, P: ModelArrays):
        self.P = P
        self.C = columns(P, scalar=True)
        self.scale = float(P.W[0].sum() * P.load_scale[0])
        k = kernel()
        if k is not None and P.spring_dp is not None:
            prm, dp, fp = k.pack(P)
            self._kp = (prm[0], dp[0], fp[0])
            self._k = k

    def residual(self, z: Array) -> Array:
        if self._kp is not None:
            return self._k.residual(*self._kp, _f64(z))  # type: ignore[no-any-return]
        return np.array(generic_equations(_FloatOps, self.C, z.tolist(), None))

    def residual_jacobian(self, z: Array, regime: Array | None = None) -> tuple[Array, Array]:
        if regime is None and self._kp is not None:
            return self._k.residual_jacobian(*self._kp, _f64(z))  # type: ignore[no-any-return]
        jac: dict[tuple[int, int], Any] = {}
        G = generic_equations(_FloatOps, self.C, z.tolist(), jac, None if regime is None else regime.tolist())
        return np.array(G), _fill(jac, self.C.slots)

    def deflections(self, z: Array) -> list[list[float]]:
        """Tyre deflections per axle and slot (3 x 4), m (negative: off the ground)."""
        C = self.C
        out = []
        for i in range(3):
            y, h, u = float(z[zi(i, 0)]), float(z[zi(i, 1)]), float(z[zi(i, 2)])
            cu, su = math.cos(u), math.sin(u)
            out.append([C.d0t[i] * cu + (C.tyre_p[i][j] - (y if OUTSIDE[j] else 0.0)) * su - h for j in range(4)])
        return out

    def tyre_forces(self, z: Array) -> list[list[float]]:
        """Ground-normal tyre forces per axle and slot (3 x 4), N."""
        C = self.C
        return [
            [C.tyre_k[i][j] * d if d > 0 else 0.0 for j, d in enumerate(row)]
            for i, row in enumerate(self.deflections(z))
        ]

    def lift_margins(self, z: Array) -> list[float]:
        """Inner inside tyre deflection over its static value per axle: 1 at rest, 0 at wheel lift."""
        C = self.C
        _, h1, u1, _, _, _, h2, u2, _, _, _, h3, u3 = z[1:14].tolist()
        d1, d2, d3 = C.d0t
        return [
            (d1 * math.cos(u1) + C.tyre_p[0][INSIDE_INNER] * math.sin(u1) - h1) / d1,
            (d2 * math.cos(u2) + C.tyre_p[1][INSIDE_INNER] * math.sin(u2) - h2) / d2,
            (d3 * math.cos(u3) + C.tyre_p[2][INSIDE_INNER] * math.sin(u3) - h3) / d3,
        ]

    def margin_slope(self, z: Array, i: int, v: Array) -> float:
        """margin_gradient(z, i) . v (its two non-zero entries)."""
        C = self.C
        k = zi(i, 1)
        d0 = C.d0t[i]
        u = float(z[k + 1])
        g_h = -1.0 / d0
        g_u = (C.tyre_p[i][INSIDE_INNER] * math.cos(u) - d0 * math.sin(u)) / d0
        return g_h * float(v[k]) + g_u * float(v[k + 1])

    def margin_gradient(self, z: Array, i: int) -> Array:
        """d(lift margin of axle i)/dz (16,)."""
        C = self.C
        u = float(z[zi(i, 2)])
        g = np.zeros(N_Z)
        g[zi(i, 1)] = -1.0 / C.d0t[i]
        g[zi(i, 2)] = (C.tyre_p[i][INSIDE_INNER] * math.cos(u) - C.d0t[i] * math.sin(u)) / C.d0t[i]
        return g

    def joint_moments(self, z: Array) -> tuple[float, float]:
        """(fifth wheel moment, frame moment), N.m."""
        p1, p2, p3 = float(z[zi(0, 4)]), float(z[zi(1, 4)]), float(z[zi(2, 4)])
        return _fifth_wheel_law(_FloatOps, self.C, p3 - p2)[0], _frame_law(_FloatOps, self.C, p2 - p1)[0]

    def relative_residual(self, z: Array) -> float:
        return float(np.max(np.abs(self.residual(z)))) / self.scale

    def point_values(self, z: Array) -> list[float] | None:
        """By the kernel: tyre forces (12, axle-major), net roll moments (3), fifth wheel and frame moments, the
        relative residual; None without a kernel."""
        if self._kp is None:
            return None
        return self._k.point_values(*self._kp, _f64(z)).tolist()  # type: ignore[no-any-return]

    def newton(self, z: Array, unknowns: Index, tol: float = 1e-11, max_iter: int = 40) -> tuple[Array, bool]:
        """Damped Newton for one vehicle (same rules as `newton`)."""
        if self._kp is not None:
            u = np.asarray(unknowns)
            u = np.flatnonzero(u) if u.dtype == bool else u.astype(np.int64, copy=False)
            zk, ok, _ = self._k.newton(*self._kp, _f64(z), u, tol, max_iter)
            if ok:
                return zk, True
            # not converged by the kernel's structured solve: the reference iteration (LAPACK) decides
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

    def newton_extra(
        self, x: Array, c: Array | None, target: float, axle: int, max_iter: int
    ) -> tuple[Array, bool, Array] | None:
        """continuation.newton_augmented_j with the extra row c . x = target (axle < 0) or axle's lift margin = 0,
        by the kernel; None without one."""
        if self._kp is None:
            return None
        cc = _NO_ROW if c is None else _f64(c)
        xk, ok, J = self._k.newton_augmented(*self._kp, _f64(x), cc, float(target), int(axle), int(max_iter))
        return xk, bool(ok), J


_NO_ROW = np.zeros(N_Z)


def _f64(x: Any) -> Array:
    """x as a contiguous float64 array, the one layout the kernels are compiled for (no copy if it is one)."""
    return np.ascontiguousarray(x, dtype=np.float64)


def residual_scale(P: ModelArrays) -> Array:
    """Per-equation scale (N,15) that makes residuals relative: forces / gross weight, moments / (weight x 1 m)."""
    wt = P.W.sum(axis=1) * P.load_scale
    return np.repeat(wt[:, None], N_EQ, axis=1)


def relative_residual(P: ModelArrays, z: Array) -> Array:
    """Largest relative equilibrium residual of each state (N,)."""
    G, _ = equations(P, z, want_jacobian=False)
    return np.max(np.abs(G) / residual_scale(P), axis=1)


_OUT = np.array(OUTSIDE, dtype=float)


def tyre_deflections(P: ModelArrays, z: Array) -> Array:
    """Tyre deflections (N,3,4), m (negative = off the ground)."""
    out = np.empty((z.shape[0], 3, 4))
    for i in range(3):
        y, h, u = z[:, zi(i, 0)], z[:, zi(i, 1)], z[:, zi(i, 2)]
        x = P.tyre_p[:, i, :] - _OUT[None, :] * y[:, None]
        out[:, i, :] = P.d0t[:, i, None] * np.cos(u)[:, None] + x * np.sin(u)[:, None] - h[:, None]
    return out


def lift_margins(P: ModelArrays, z: Array) -> Array:
    """Deflection of the inner tyre on the inside (high) side of each axle over its static value (N,3):
    1 at rest, 0 when the axle's inside wheels leave the ground."""
    out = np.empty((z.shape[0], 3))
    for i in range(3):
        h, u = z[:, zi(i, 1)], z[:, zi(i, 2)]
        d0 = P.d0t[:, i]
        out[:, i] = (d0 * np.cos(u) + P.tyre_p[:, i, INSIDE_INNER] * np.sin(u) - h) / d0
    return out


def tyre_forces(P: ModelArrays, z: Array) -> Array:
    """Ground-normal tyre forces (N,3,4), N."""
    d = tyre_deflections(P, z)
    return np.where(d > 0, P.tyre_k * d, 0.0)


def solve_each(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A[k] x[k] = b[k] for a stack (m,16,16), (m,16); a singular matrix gets its least-squares step without
    changing anyone else's (each vehicle's answer must not depend on which others share its batch)."""
    try:
        return np.asarray(np.linalg.solve(A, b[:, :, None])[:, :, 0])
    except np.linalg.LinAlgError:
        out = np.empty_like(b)
        for k in range(A.shape[0]):
            try:
                out[k] = np.linalg.solve(A[k], b[k])
            except np.linalg.LinAlgError:
                out[k] = np.linalg.lstsq(A[k], b[k], rcond=None)[0]
        return out


def newton(
    P: ModelArrays,
    z: Array,
    unknowns: Index,
    tol: float = 1e-11,
    max_iter: int = 40,
) -> tuple[Array, Index]:
    """Solve the equilibrium for the columns `unknowns` of z (the others are prescribed), from the guess z.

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
        dx = solve_each(Ja, -G[act])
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


def _subset(P: ModelArrays, rows: Index) -> ModelArrays:
    """P's vehicles at the increasing indices `rows`."""
    if rows.size == P.n:
        return P
    kw: dict[str, Any] = {}
    for name in P.__dataclass_fields__:
        val = getattr(P, name)
        if isinstance(val, tuple):
            kw[name] = tuple(x[rows] for x in val)
        elif isinstance(val, np.ndarray):
            kw[name] = val[rows]
        else:
            kw[name] = val
    return ModelArrays(**kw)


def subset(P: ModelArrays, mask: Index) -> ModelArrays:
    """The vehicles of P selected by a boolean mask or index array (in P's order, each once)."""
    m = np.asarray(mask)
    if m.dtype == bool:
        return _subset(P, np.flatnonzero(m))
    if m.ndim == 1 and (m.size < 2 or bool(np.all(m[1:] > m[:-1]))):
        return _subset(P, m)
    return _subset(P, np.unique(m))


def repeat(P: ModelArrays, n: int) -> ModelArrays:
    """Every vehicle of P repeated n times (np.repeat order)."""
    kw: dict[str, Any] = {}
    for name in P.__dataclass_fields__:
        val = getattr(P, name)
        if isinstance(val, tuple):
            kw[name] = tuple(np.repeat(x, n, axis=0) for x in val)
        elif isinstance(val, np.ndarray):
            kw[name] = np.repeat(val, n, axis=0)
        else:
            kw[name] = val
    return ModelArrays(**kw)
