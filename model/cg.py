"""CG height of a tilted axle group from its high- and low-side loads (report Appendix A).

All functions are pure numpy. Angles are in rad, the track T in m, loads in any ONE force unit (the
methods use load ratios H/W and L/W only). Samples are the deck angle theta and the loads normal to
the deck on the high (raised) side H and on the low side L.

Pad tare: a weighing pad that tilts with the deck puts its own weight on its load cells; the normal
component of that weight is ``tare * cos(theta)``. The vehicle's normal load is therefore

    H = H_measured - tare_high * cos(theta),   L = L_measured - tare_low * cos(theta).

Methods (Appendix A numbering), with h = H/W, l = L/W, h0 = H0/W:

- ``i``   two angles, eq. 8, each sample against the zero-tilt H0: Z/T = (h0 cos(theta) - h) / sin(theta).
- ``ii``  rate of transfer, eq. 11 (sign as in the method list, which is the correct derivative of eq. 9):
          Z/T = -h0 tan(theta) - dh/dtheta / cos(theta).
- ``iii`` slope at zero, eq. 13: Z/T = -dh/dtheta at theta = 0.
- ``v``   both sides, eq. 16: Z/T = [h0 dl/dtheta - (1 - h0) dh/dtheta] / cos(theta).
- ``vi``  line through y = h0 - h / cos(theta) against x = tan(theta) (eq. 17): Z/T = slope. Fitted WITH an
          intercept, so a tilt-sensor offset, a lag or an error of H0 moves the intercept, not the slope.
- ``vi_origin`` the report's through-origin variant of vi, kept for comparison.

Derivatives dh/dtheta are local least-squares fits over a window of +-``window_rad`` in the basis
(cos theta, sin theta): like a local linear fit, but exact for a rigid body, whose h is exactly
h0 cos(theta) - (Z/T) sin(theta). All windows are solved at once from prefix sums of the normal equations, so
an analysis takes time linear in the number of samples (1M samples in seconds).

Bad samples: an isolated spike (one sample standing far out from its neighbours in angle or load, a glitch of a
device) is excluded with a note; more than a few are an error. Loads that rise on the high side as the deck tilts
(a negative CG height) mean the high and low columns are swapped: an error, never a number.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from statistics import NormalDist
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from .inputs import UserInputError
from .units import DEG

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
METHODS: tuple[str, ...] = ("i", "ii", "iii", "v", "vi", "vi_origin")
PASSES: tuple[str, ...] = ("up", "down", "both")
RECOMMENDED_METHOD = "vi"


class CgError(UserInputError):
    """Tilt data cannot give a CG height; the message says what is wrong and what to do."""


@dataclass(frozen=True)
class CgOptions:
    """Analysis settings. Angles in rad.

    fit_min_rad/fit_max_rad: measured-angle range used by every method except iii (report 0.5-10 deg;
    our deck 0.5-6 deg). zero_band_rad: samples within this of the lowest angle are the zero-tilt
    reference. zero_max_rad: the lowest angle must be below this to count as "zero tilt".
    window_rad: half-width of the local regressions of ii and v. slope0_max_rad: range of the fit of iii.
    """

    fit_min_rad: float = 0.5 * DEG
    fit_max_rad: float = 6.0 * DEG
    zero_band_rad: float = 0.05 * DEG
    zero_max_rad: float = 1.0 * DEG
    window_rad: float = 0.75 * DEG
    slope0_max_rad: float = 2.0 * DEG
    min_points: int = 8
    curvature_tolerance: float = 0.02  # relative change of the vi slope over the fit range called material
    pattern_tolerance: float = 0.002  # residual RMS, as a fraction of the fitted transfer, called material
    spike_screen: bool = True  # exclude isolated spikes (see isolated_spikes)
    max_spike_fraction: float = 0.01  # more spikes than this share of the samples (and more than 3): an error

    def __post_init__(self) -> None:
        if not 0 <= self.fit_min_rad < self.fit_max_rad:
            raise CgError(
                f"fit range {self.fit_min_rad / DEG:g} to {self.fit_max_rad / DEG:g} deg is empty: "
                "the upper limit must be above the lower one"
            )
        for name in ("zero_band_rad", "zero_max_rad", "window_rad", "slope0_max_rad"):
            if not getattr(self, name) > 0:
                raise CgError(f"CG option {name} must be positive")


@dataclass(frozen=True)
class RigidBodyCheck:
    """Residual-pattern check of the rigid-body assumption on the vi line of one pass."""

    ok: bool
    reason: str
    quad_t: float  # t statistic of a quadratic term added to the vi line
    slope_change_rel: float  # relative change of the local slope across the fit range implied by that term
    runs_z: float  # Wald-Wolfowitz runs-test z score of the residual signs (negative: too few runs)


@dataclass(frozen=True)
class MethodResult:
    """One method on one pass. z_m in m; residual_rms is a fraction of W (the axle load)."""

    method: str
    z_over_t: float
    z_m: float
    stderr_z_over_t: float
    stderr_m: float
    ci95_m: tuple[float, float]
    residual_rms: float
    n_points: int
    rigid_body_ok: bool
    rigid_body_reason: str
    intercept: float | None = None  # vi only: the fitted y at tan(theta) = 0
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ci95_m"] = list(self.ci95_m)
        return d


@dataclass(frozen=True)
class PassResult:
    """All methods on one pass ("up", "down" or "both")."""

    name: str
    methods: dict[str, MethodResult]
    rigid_body: RigidBodyCheck
    n_samples: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "n_samples": self.n_samples,
            "rigid_body": asdict(self.rigid_body),
            "methods": {k: m.to_dict() for k, m in self.methods.items()},
        }


@dataclass(frozen=True)
class CgAnalysis:
    """CG height of one axle group: every method on the up, down and pooled passes.

    w and h0 are in the load unit of the input; track_m in m. ``methods`` is the pooled ("both") pass
    when both passes exist, otherwise the single pass present. hysteresis: up minus down of the vi fit
    (intercept, slope as Z/T, z_m); None without both passes.
    """

    track_m: float
    w: float
    h0: float
    n_zero: int
    options: CgOptions
    passes: dict[str, PassResult]
    hysteresis: dict[str, float] | None = None
    notes: tuple[str, ...] = field(default=())

    @property
    def methods(self) -> dict[str, MethodResult]:
        key = "both" if "both" in self.passes else next(iter(self.passes))
        return self.passes[key].methods

    @property
    def best(self) -> MethodResult:
        """The recommended estimate: vi with intercept on the pooled passes."""
        return self.methods[RECOMMENDED_METHOD]

    def to_dict(self) -> dict[str, Any]:
        o = self.options
        return {
            "track_m": self.track_m,
            "w": self.w,
            "h0": self.h0,
            "h0_over_w": self.h0 / self.w,
            "n_zero": self.n_zero,
            "fit_range_deg": [o.fit_min_rad / DEG, o.fit_max_rad / DEG],
            "recommended": RECOMMENDED_METHOD,
            "z_m": self.best.z_m,
            "methods": {k: m.to_dict() for k, m in self.methods.items()},
            "passes": {k: p.to_dict() for k, p in self.passes.items()},
            "hysteresis": self.hysteresis,
            "notes": list(self.notes),
        }


# --- small numerical helpers ----------------------------------------------------------------------


def correct_pad_tare(theta_rad: ArrayLike, load: ArrayLike, tare: float) -> FloatArray:
    """Vehicle normal load = measured - tare*cos(theta): removes the tilting pad's own weight (same unit)."""
    return np.asarray(load, dtype=float) - tare * np.cos(np.asarray(theta_rad, dtype=float))


def _t_abs_cdf(t: float, dof: int) -> float:
    """P(|T| < t) for Student's t with integer dof >= 1: the exact finite series (Abramowitz & Stegun 26.7.3-4)."""
    th = math.atan(t / math.sqrt(dof))
    c2 = math.cos(th) ** 2
    term = total = 1.0
    if dof % 2 == 0:
        for k in range(1, dof // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        return math.sin(th) * total
    if dof == 1:
        return 2.0 * th / math.pi
    for k in range(1, (dof - 1) // 2):
        term *= c2 * (2 * k) / (2 * k + 1)
        total += term
    return 2.0 / math.pi * (th + math.sin(th) * math.cos(th) * total)


def t_quantile(p: float, dof: int) -> float:
    """Quantile p (> 0.5) of Student's t with integer dof >= 1, to ~1e-13 relative (scipy.stats would cost a second
    of import on every `station` command): Newton on the exact CDF below 1000 dof, the Cornish-Fisher expansion to
    1/dof^4 (A&S 26.7.5, error < 1e-14 there) above."""
    if dof >= 1000:
        x = NormalDist().inv_cdf(p)
        x2 = x * x
        g1 = (x2 + 1) * x / 4
        g2 = ((5 * x2 + 16) * x2 + 3) * x / 96
        g3 = (((3 * x2 + 19) * x2 + 17) * x2 - 15) * x / 384
        g4 = ((((79 * x2 + 776) * x2 + 1482) * x2 - 1920) * x2 - 945) * x / 92160
        n = float(dof)
        return x + g1 / n + g2 / n**2 + g3 / n**3 + g4 / n**4
    target = 2.0 * p - 1.0
    log_c = math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2) - 0.5 * math.log(dof * math.pi)
    t = 2.0
    for _ in range(100):
        slope = 2.0 * math.exp(log_c - (dof + 1) / 2 * math.log1p(t * t / dof))  # d P(|T| < t) / dt
        t_new = t - (_t_abs_cdf(t, dof) - target) / slope
        if t_new <= 0.0:
            t_new = 0.5 * t
        if abs(t_new - t) <= 1e-13 * t_new:
            return t_new
        t = t_new
    return t


def _t95(dof: int) -> float:
    return t_quantile(0.975, dof) if dof > 0 else math.inf


def _ols(x: FloatArray, y: FloatArray, intercept: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Least squares y ~ [1,] x; returns (coefficients, standard errors, residuals)."""
    a = np.column_stack([np.ones_like(x), x]) if intercept else x[:, None]
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = y - a @ coef
    dof = len(y) - a.shape[1]
    s2 = float(res @ res) / dof if dof > 0 else math.nan
    cov = s2 * np.linalg.inv(a.T @ a)
    return np.asarray(coef, dtype=float), np.sqrt(np.diag(cov)), np.asarray(res, dtype=float)


def _runs_z(res: FloatArray) -> float:
    """Wald-Wolfowitz runs test on residual signs: z score (large negative = systematic pattern)."""
    signs = res[res != 0] > 0
    n1, n2 = int(signs.sum()), int((~signs).sum())
    if n1 == 0 or n2 == 0:
        return 0.0
    runs = 1 + int(np.count_nonzero(signs[1:] != signs[:-1]))
    n = n1 + n2
    mean = 2.0 * n1 * n2 / n + 1.0
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n * n * (n - 1.0))
    return (runs - mean) / math.sqrt(var) if var > 0 else 0.0


def local_rate(theta_rad: FloatArray, ratio: FloatArray, window_rad: float, at: FloatArray) -> FloatArray:
    """d(ratio)/dtheta at each angle of `at`, by a local fit ratio ~ a cos(theta) + b sin(theta) over the
    samples within +-window_rad (NaN where fewer than 4 samples fall in the window, or where they all sit at one
    angle). Per rad.

    Every window's 2x2 normal equations come from prefix sums, so the cost is O(n log n) for the sort and O(n)
    after it. The basis is taken about the mean angle c, (cos(theta - c), sin(theta - c)): it spans the same
    functions, so the fit is the same, and the sums stay well conditioned."""
    at = np.asarray(at, dtype=float)
    out = np.full(len(at), np.nan)
    if len(theta_rad) == 0 or len(at) == 0:
        return out
    order = np.argsort(theta_rad, kind="stable")
    th, r = theta_rad[order], ratio[order]
    lo = np.searchsorted(th, at - window_rad, side="left")
    hi = np.searchsorted(th, at + window_rad, side="right")
    c0 = float(np.mean(th))
    cu, su = np.cos(th - c0), np.sin(th - c0)

    def window_sums(v: FloatArray) -> FloatArray:
        cs = np.concatenate(([0.0], np.cumsum(v)))
        return np.asarray(cs[hi] - cs[lo], dtype=float)

    scc, scs, sss = window_sums(cu * cu), window_sums(cu * su), window_sums(su * su)
    src, srs = window_sums(r * cu), window_sums(r * su)
    det = scc * sss - scs * scs
    ok = ((hi - lo) >= 4) & (det > 1e-12 * scc * sss)
    with np.errstate(divide="ignore", invalid="ignore"):
        ca = (sss * src - scs * srs) / det
        cb = (scc * srs - scs * src) / det
    u = at - c0
    out[ok] = (-ca * np.sin(u) + cb * np.cos(u))[ok]
    return out


def _local_rate_reference(theta_rad: FloatArray, ratio: FloatArray, window_rad: float, at: FloatArray) -> FloatArray:
    """local_rate by one least-squares fit per angle (quadratic time): the independent check of the tests."""
    out = np.full(len(at), np.nan)
    order = np.argsort(theta_rad)
    th, r = theta_rad[order], ratio[order]
    lo = np.searchsorted(th, at - window_rad, side="left")
    hi = np.searchsorted(th, at + window_rad, side="right")
    for k, (i0, i1) in enumerate(zip(lo, hi, strict=True)):
        if i1 - i0 < 4:
            continue
        t = th[i0:i1]
        a = np.column_stack([np.cos(t), np.sin(t)])
        (ca, cb), *_ = np.linalg.lstsq(a, r[i0:i1], rcond=None)
        out[k] = -ca * math.sin(at[k]) + cb * math.cos(at[k])
    return out


SPIKE_K = 10.0  # a spike stands out from the median of its 5 neighbours by more than K typical sample steps


def isolated_spikes(x: FloatArray, floor: float) -> BoolArray:
    """Samples (in time order) that stand out from the median of the 5 samples around them by more than
    SPIKE_K typical steps (median nonzero |difference| of successive samples) and more than `floor` (same unit).
    A step change or a turning point is not a spike; a single glitch of any size is."""
    n = len(x)
    out = np.zeros(n, dtype=bool)
    if n < 5:
        return out
    med = np.median(sliding_window_view(np.pad(x, 2, mode="edge"), 5), axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        dev = np.abs(x - med)
        steps = np.abs(np.diff(x))
    steps = steps[np.isfinite(steps) & (steps > 0)]
    typical = float(np.median(steps)) if len(steps) else 0.0
    thr = max(SPIKE_K * typical, floor)
    return np.asarray(~(dev <= thr), dtype=bool)


def vi_xy(theta_rad: FloatArray, high: FloatArray, w: float, h0: float) -> tuple[FloatArray, FloatArray]:
    """x = tan(theta), y = H0/W - H/(W cos theta) of method vi (eq. 17)."""
    return np.tan(theta_rad), h0 / w - high / (w * np.cos(theta_rad))


def rigid_body_check(
    x: FloatArray, y: FloatArray, res: FloatArray, slope: float, tol: float, pattern_tol: float = 0.002
) -> RigidBodyCheck:
    """Flag a non-rigid response on the vi line: a quadratic term both significant (99%) and material (the
    slope changes by more than `tol` across the range), or a residual-sign pattern (runs test z < -3) whose
    RMS exceeds `pattern_tol` of the fitted transfer. `res`: residuals of the line with intercept."""
    rms = float(np.sqrt(np.mean(res**2)))
    transfer = abs(slope) * float(x.max() - x.min())
    if rms < 1e-9:  # exact to rounding: no pattern to test
        return RigidBodyCheck(True, "residuals at rounding level: rigid-body line exact", 0.0, 0.0, 0.0)
    a = np.column_stack([np.ones_like(x), x, x**2])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r2 = y - a @ coef
    dof = len(y) - 3
    quad_t = 0.0
    change = 0.0
    if dof > 0:
        s2 = float(r2 @ r2) / dof
        se = math.sqrt(s2 * float(np.linalg.inv(a.T @ a)[2, 2]))
        quad_t = float(coef[2] / se) if se > 0 else math.inf
        span = float(x.max() - x.min())
        change = float(2.0 * coef[2] * span / slope) if slope != 0 else math.inf
    runs_z = _runs_z(res)
    t_crit = t_quantile(0.995, max(dof, 1))
    if abs(quad_t) > t_crit and abs(change) > tol:
        return RigidBodyCheck(
            False,
            f"curvature: the quadratic term is significant (t = {quad_t:.1f}) and the slope changes by "
            f"{100 * change:+.1f}% across the fit range; the body rolls on its suspension, narrow the fit range",
            quad_t,
            change,
            runs_z,
        )
    if runs_z < -3.0 and rms > pattern_tol * transfer:
        return RigidBodyCheck(
            False,
            f"residual pattern: too few sign runs (runs-test z = {runs_z:.1f}); the points do not scatter "
            "randomly about a straight line",
            quad_t,
            change,
            runs_z,
        )
    return RigidBodyCheck(True, "straight line: no significant curvature or residual pattern", quad_t, change, runs_z)


# --- the methods -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Pass:
    theta: list[FloatArray]  # one array per monotone segment (derivatives never mix passes)
    high: list[FloatArray]
    low: list[FloatArray]

    def cat(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return np.concatenate(self.theta), np.concatenate(self.high), np.concatenate(self.low)


def _mean_result(
    method: str,
    zt: FloatArray,
    track_m: float,
    res: FloatArray,
    rb: RigidBodyCheck,
    n_eff: float,
    note: str = "",
) -> MethodResult:
    zt = zt[np.isfinite(zt)]
    n = len(zt)
    if n == 0:
        raise CgError(f"method {method}: no usable samples in the fit range")
    m = float(np.mean(zt))
    sd = float(np.std(zt, ddof=1)) if n > 1 else math.nan
    se = sd / math.sqrt(max(min(n_eff, n), 1.0)) if n > 1 else math.nan
    half = _t95(max(int(min(n_eff, n)) - 1, 1)) * se
    return MethodResult(
        method=method,
        z_over_t=m,
        z_m=m * track_m,
        stderr_z_over_t=se,
        stderr_m=se * track_m,
        ci95_m=((m - half) * track_m, (m + half) * track_m),
        residual_rms=float(np.sqrt(np.mean(res**2))) if len(res) else math.nan,
        n_points=n,
        rigid_body_ok=rb.ok,
        rigid_body_reason=rb.reason,
        note=note,
    )


def _analyse_pass(
    name: str, p: _Pass, track_m: float, w: float, h0: float, o: CgOptions, rb_override: RigidBodyCheck | None = None
) -> PassResult:
    theta, high, low = p.cat()
    hr0 = h0 / w
    inr = (theta >= o.fit_min_rad) & (theta <= o.fit_max_rad)
    n_in = int(inr.sum())
    if n_in < o.min_points:
        raise CgError(
            f"{name} pass: only {n_in} sample(s) between {o.fit_min_rad / DEG:g} and {o.fit_max_rad / DEG:g} deg "
            f"(need at least {o.min_points}); tilt further or record faster"
        )
    th, hh = theta[inr], high[inr]

    # vi with intercept, and the rigid-body check on its residuals
    x, y = vi_xy(th, hh, w, h0)
    coef, se, res_vi = _ols(x, y, intercept=True)
    rb = rb_override or rigid_body_check(x, y, res_vi, float(coef[1]), o.curvature_tolerance, o.pattern_tolerance)
    half = _t95(n_in - 2) * float(se[1])
    methods: dict[str, MethodResult] = {}
    methods["vi"] = MethodResult(
        "vi",
        float(coef[1]),
        float(coef[1]) * track_m,
        float(se[1]),
        float(se[1]) * track_m,
        ((coef[1] - half) * track_m, (coef[1] + half) * track_m),
        float(np.sqrt(np.mean(res_vi**2))),
        n_in,
        rb.ok,
        rb.reason,
        intercept=float(coef[0]),
        note="line with intercept through [H0/W - H/(W cos theta)] vs tan theta",
    )
    c0, se0, res0 = _ols(x, y, intercept=False)
    half0 = _t95(n_in - 1) * float(se0[0])
    methods["vi_origin"] = MethodResult(
        "vi_origin",
        float(c0[0]),
        float(c0[0]) * track_m,
        float(se0[0]),
        float(se0[0]) * track_m,
        ((c0[0] - half0) * track_m, (c0[0] + half0) * track_m),
        float(np.sqrt(np.mean(res0**2))),
        n_in,
        rb.ok,
        rb.reason,
        intercept=0.0,
        note="the report's line forced through the origin (biased by a tilt offset or a lag)",
    )

    def rigid_residual(zt: float, t: FloatArray, h: FloatArray) -> FloatArray:
        return h / w - (hr0 * np.cos(t) - zt * np.sin(t))

    # i: each sample against H0
    zt_i = (hr0 * np.cos(th) - hh / w) / np.sin(th)
    mi = float(np.mean(zt_i))
    methods["i"] = _mean_result("i", zt_i, track_m, rigid_residual(mi, th, hh), rb, n_in, "eq. 8, mean over samples")

    # ii and v: local rates, per monotone segment
    zt_ii: list[FloatArray] = []
    zt_v: list[FloatArray] = []
    for t_seg, h_seg, l_seg in zip(p.theta, p.high, p.low, strict=True):
        sel = (t_seg >= o.fit_min_rad) & (t_seg <= o.fit_max_rad)
        if not sel.any():
            continue
        at = t_seg[sel]
        dh = local_rate(t_seg, h_seg / w, o.window_rad, at)
        dl = local_rate(t_seg, l_seg / w, o.window_rad, at)
        zt_ii.append(-hr0 * np.tan(at) - dh / np.cos(at))
        zt_v.append((hr0 * dl - (1.0 - hr0) * dh) / np.cos(at))
    # samples in one window are correlated: count one independent estimate per window width
    span = float(th.max() - th.min())
    n_eff = max(span / (2.0 * o.window_rad), 1.0) * max(len(p.theta), 1)
    for key, parts, note in (
        ("ii", zt_ii, "eq. 11, local rate in a +-window, mean over samples"),
        ("v", zt_v, "eq. 16, both sides, local rates, mean over samples"),
    ):
        zt = np.concatenate(parts) if parts else np.array([])
        m = float(np.nanmean(zt)) if np.isfinite(zt).any() else math.nan
        methods[key] = _mean_result(key, zt, track_m, rigid_residual(m, th, hh), rb, n_eff, note)

    # iii: slope at zero from the low-angle samples (the zero-tilt samples included)
    sel0 = theta <= o.slope0_max_rad
    if int(sel0.sum()) < 3:
        raise CgError(f"{name} pass: too few samples below {o.slope0_max_rad / DEG:g} deg for the slope at zero")
    t0 = theta[sel0]
    a = np.column_stack([np.cos(t0), np.sin(t0)])
    c3, *_ = np.linalg.lstsq(a, high[sel0] / w, rcond=None)
    r3 = high[sel0] / w - a @ c3
    dof = len(t0) - 2
    s2 = float(r3 @ r3) / dof if dof > 0 else math.nan
    se3 = math.sqrt(s2 * float(np.linalg.inv(a.T @ a)[1, 1])) if dof > 0 else math.nan
    zt3 = -float(c3[1])
    h3 = _t95(dof) * se3
    methods["iii"] = MethodResult(
        "iii",
        zt3,
        zt3 * track_m,
        se3,
        se3 * track_m,
        ((zt3 - h3) * track_m, (zt3 + h3) * track_m),
        float(np.sqrt(np.mean(r3**2))),
        len(t0),
        rb.ok,
        rb.reason,
        note=f"eq. 13, slope at zero of H/W over 0 to {o.slope0_max_rad / DEG:g} deg",
    )
    ordered = {k: methods[k] for k in METHODS}
    return PassResult(name, ordered, rb, len(theta))


def _directions(direction: Sequence[str]) -> NDArray[np.str_]:
    """The direction column as an array of "up" / "down" / "hold"; raises CgError naming a bad value."""
    raw = [str(s) for s in direction]
    norm = {s: s.strip().lower() for s in set(raw)}
    bad = sorted(s for s, v in norm.items() if v not in ("up", "down", "hold"))
    if bad:
        shown = ", ".join(repr(b)[:20] for b in bad[:5])
        raise CgError(f"direction must be up, down or hold, found {shown}")
    if any(s != v for s, v in norm.items()):
        raw = [norm[s] for s in raw]
    return np.asarray(raw, dtype="<U4")


def _split_passes(theta: FloatArray, direction: NDArray[np.str_] | None) -> tuple[BoolArray, BoolArray]:
    """Boolean masks (up, down) for samples in time order."""
    n = len(theta)
    if direction is not None:
        return direction == "up", direction == "down"
    k = int(np.argmax(theta))  # no direction given: up to the highest angle, down after it
    up = np.zeros(n, dtype=bool)
    up[: k + 1] = True
    return up, ~up


def analyse_tilt(
    theta_rad: ArrayLike,
    high: ArrayLike,
    low: ArrayLike,
    track_m: float,
    *,
    pad_tare_high: float = 0.0,
    pad_tare_low: float = 0.0,
    t_s: ArrayLike | None = None,
    direction: Sequence[str] | None = None,
    w: float | None = None,
    h0: float | None = None,
    options: CgOptions | None = None,
) -> CgAnalysis:
    """Every Appendix A method on the up, down and pooled passes of one group's tilt.

    theta_rad: measured deck angle (rad); high/low: normal pad loads (one force unit, pad tare in the same
    unit); track_m: the effective track T (m). w and h0 (axle load and zero-tilt high-side load, tare
    removed) default to the means over the zero-tilt samples. Raises CgError on unusable data.
    """
    o = options or CgOptions()
    if not (isinstance(track_m, (int, float)) and math.isfinite(track_m) and track_m > 0):
        raise CgError(f"track must be a positive length in m, got {track_m!r}")
    th = np.asarray(theta_rad, dtype=float).ravel()
    hi_raw = np.asarray(high, dtype=float).ravel()
    lo_raw = np.asarray(low, dtype=float).ravel()
    n = len(th)
    if len(hi_raw) != n or len(lo_raw) != n:
        raise CgError(f"angle, high and low columns differ in length ({n}, {len(hi_raw)}, {len(lo_raw)})")
    ts = None if t_s is None else np.asarray(t_s, dtype=float).ravel()
    if ts is not None and len(ts) != n:
        raise CgError("time column differs in length from the angle column")
    if direction is not None and len(direction) != n:
        raise CgError("direction column differs in length from the angle column")
    for name, arr in (("angle", th), ("high", hi_raw), ("low", lo_raw)) + ((("t_s", ts),) if ts is not None else ()):
        if not np.all(np.isfinite(arr)):
            raise CgError(f"{name} column holds a non-finite value at sample {int(np.argmin(np.isfinite(arr)))}")
    if n < o.min_points:
        raise CgError(f"only {n} samples: a CG analysis needs at least {o.min_points}; record the whole tilt")
    dirs = None if direction is None else _directions(direction)
    index = np.arange(n)
    if ts is not None:
        order = np.argsort(ts, kind="stable")
        th, hi_raw, lo_raw, ts, index = th[order], hi_raw[order], lo_raw[order], ts[order], index[order]
        if dirs is not None:
            dirs = dirs[order]
    notes: list[str] = []
    if o.spike_screen:
        floor = 1e-3 * max(float(np.median(np.abs(hi_raw))), float(np.median(np.abs(lo_raw))))
        spikes = isolated_spikes(th, 0.05 * DEG) | isolated_spikes(hi_raw, floor) | isolated_spikes(lo_raw, floor)
        k = int(np.count_nonzero(spikes))
        if k:
            first = int(index[np.argmax(spikes)])
            if k > max(3.0, o.max_spike_fraction * n):
                raise CgError(
                    f"{k} of {n} samples stand out from their neighbours (the first is sample {first}): a faulty or "
                    "noisy load cell or inclinometer; check the sensors and record the tilt again"
                )
            keep = ~spikes
            th, hi_raw, lo_raw, index = th[keep], hi_raw[keep], lo_raw[keep], index[keep]
            ts = None if ts is None else ts[keep]
            dirs = None if dirs is None else dirs[keep]
            notes.append(
                f"{k} isolated spike sample(s) excluded (the first is sample {first}): a glitch of the load cells or "
                "the inclinometer"
            )
    if np.any(hi_raw < 0) or np.any(lo_raw < 0):
        k = int(index[np.argmax((hi_raw < 0) | (lo_raw < 0))])
        raise CgError(
            f"negative load at sample {k}: pad loads must be >= 0; check the load-cell zero and wiring "
            "(a negative reading means the indicator was zeroed with a load on the pad)"
        )
    if np.all(np.abs(th) < 1e-9):
        raise CgError("every angle is zero: the deck did not tilt, or the angle column is not the tilt angle")
    hh = correct_pad_tare(th, hi_raw, pad_tare_high)
    ll = correct_pad_tare(th, lo_raw, pad_tare_low)

    up, down = _split_passes(th, dirs)
    theta_min = float(th.min())
    zero = th <= theta_min + o.zero_band_rad
    if dirs is not None:
        held = zero & (dirs == "hold")
        if held.any():  # samples at rest: the ramp's first samples would bias H0
            zero = held
    if w is None or h0 is None:
        if theta_min > o.zero_max_rad:
            raise CgError(
                f"no zero-tilt samples: the lowest angle is {theta_min / DEG:.2f} deg; record a few samples with "
                "the deck level before tilting (or give W and H0)"
            )
        if abs(theta_min) > 0.05 * DEG:
            notes.append(f"zero-tilt samples read {theta_min / DEG:+.2f} deg: tilt-sensor offset?")
    w_ = float(np.mean(hh[zero] + ll[zero])) if w is None else float(w)
    h0_ = float(np.mean(hh[zero])) if h0 is None else float(h0)
    if not w_ > 0:
        raise CgError(f"axle load W = {w_:g} is not positive: check the pad tares and the load columns")
    if not 0 < h0_ < w_:
        raise CgError(f"zero-tilt high-side load H0 = {h0_:g} is not between 0 and W = {w_:g}")
    if float(th.max()) < o.fit_min_rad:
        raise CgError(f"the deck reached only {float(th.max()) / DEG:.2f} deg: tilt beyond {o.fit_min_rad / DEG:g} deg")

    def segment(mask: BoolArray) -> _Pass:
        return _Pass([th[mask]], [hh[mask]], [ll[mask]])

    passes: dict[str, PassResult] = {}
    for name, mask in (("up", up), ("down", down)):
        n_fit = int(np.count_nonzero(mask & (th >= o.fit_min_rad) & (th <= o.fit_max_rad)))
        if n_fit >= o.min_points:
            passes[name] = _analyse_pass(name, segment(mask), track_m, w_, h0_, o)
        elif n_fit:
            notes.append(f"{name} pass skipped: only {n_fit} samples in the fit range")
    if not passes:
        n_fit = int(np.count_nonzero((th >= o.fit_min_rad) & (th <= o.fit_max_rad)))
        raise CgError(
            f"only {n_fit} sample(s) between {o.fit_min_rad / DEG:g} and {o.fit_max_rad / DEG:g} deg "
            f"(need at least {o.min_points} in one pass); tilt further or record faster"
        )
    hyst = None
    if "up" in passes and "down" in passes:
        both = _Pass([th[up], th[down]], [hh[up], hh[down]], [ll[up], ll[down]])
        ru, rd = passes["up"].rigid_body, passes["down"].rigid_body
        # pooled residuals hold the up/down offset (hysteresis), so judge rigidity pass by pass
        rb_both = RigidBodyCheck(
            ru.ok and rd.ok,
            "both passes straight"
            if ru.ok and rd.ok
            else "; ".join(f"{k}: {r.reason}" for k, r in (("up", ru), ("down", rd)) if not r.ok),
            max(ru.quad_t, rd.quad_t, key=abs),
            max(ru.slope_change_rel, rd.slope_change_rel, key=abs),
            min(ru.runs_z, rd.runs_z),
        )
        passes["both"] = _analyse_pass("both", both, track_m, w_, h0_, o, rb_both)
        u, d = passes["up"].methods["vi"], passes["down"].methods["vi"]
        hyst = {
            "intercept": float((u.intercept or 0.0) - (d.intercept or 0.0)),
            "z_over_t": u.z_over_t - d.z_over_t,
            "z_m": u.z_m - d.z_m,
        }
    log.debug("CG analysis: W=%g H0=%g passes=%s", w_, h0_, list(passes))
    result = CgAnalysis(track_m, w_, h0_, int(zero.sum()), o, passes, hyst, tuple(notes))
    if not result.best.z_over_t > 0:
        raise CgError(
            f"the high-side load rises as the deck tilts (a CG {result.best.z_m:.2f} m below the deck): the high and "
            "low load columns are swapped, or the angle's sign is reversed; swap them and analyse again"
        )
    return result


def rigid_tilt_high_low(
    theta_rad: ArrayLike, w: float, h0_over_w: float, z_over_t: float
) -> tuple[FloatArray, FloatArray]:
    """Rigid-body normal loads (eqs. 5 and 6): H = W (h0 cos(theta) - (Z/T) sin(theta)), L = W cos(theta) - H."""
    th = np.asarray(theta_rad, dtype=float)
    h = w * (h0_over_w * np.cos(th) - z_over_t * np.sin(th))
    return h, w * np.cos(th) - h
