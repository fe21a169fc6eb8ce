"""From one inspection recording to a verdict: CG heights, the vehicle, the threshold with its uncertainty.

Pipeline (docs/measurement.md):
1. apparent (rigid-body) CG height of each tilted group from its tilt samples (model.cg, method vi with intercept);
2. the full vehicle from measurements, operator entries and catalogues (model.estimate, report section 3);
3. the model-consistent trailer CG height ZS3: the value for which the roll model in tilt mode, with this
   vehicle's tyres and suspensions, reproduces the measured load-transfer slopes of both tilted groups;
4. the threshold (lateral acceleration at first wheel lift) and a Monte Carlo 95% interval: every uncertain
   input is drawn from its precision and ZS3 is re-inferred for each draw from the same measured slopes (through
   the linearised inversion), so compliance errors and the CG they imply stay correlated;
5. tornado list, the report's worst-case sum, the verdict against the vehicle class's limit, and what would pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import rollmodel as rm
from .cg import RECOMMENDED_METHOD, CgAnalysis, CgError, CgOptions, analyse_tilt, vi_xy
from .estimate import EstimatedVehicle, EstimationError, estimate_vehicle
from .inputs import UserInputError, number
from .precision import Precision
from .recording import GroupRecord, Recording
from .rollover import first_lift_many
from .tilt import _repeat, _tilted, tilt_loads_arrays, tilt_states
from .units import DEG
from .vehicle import SpringTable, Vehicle, VehicleError
from .verdict import Verdict

Array = NDArray[np.float64]
TILTED_GROUPS = ("tractor_rear", "trailer")
# No road vehicle carries its CG above its legal height (4.3-4.6 m): a larger "height" means the tilt data show
# something other than a body rolling on its wheels (a snap-through, a lift, a sliding load).
MAX_PLAUSIBLE_CG_M = 4.5
MIN_PLAUSIBLE_THRESHOLD_G = 0.02
THRESHOLD_RANGE_G = (0.1, 1.0)  # a class limit, as station/config.py allows it
MAX_PAD_TARE_N = 1.0e6
_AXLE_OF = {"front": 0, "tractor_rear": 1, "trailer": 2}
# the fifth-wheel share and the wheelbase behind it are not Vehicle fields: their precision is in WS3's
SKIP_UNCERTAIN = frozenset({"NA2", "NA3", "ZS3", "LASH5", "A1", "fifth_wheel_rear_share", "tractor_wheelbase"})


@dataclass(frozen=True)
class Threshold:
    """The minimum static rollover threshold a vehicle class must meet, g, with where it comes from."""

    vehicle_class: str
    limit_g: float
    source: str


DEFAULT_THRESHOLDS: dict[str, Threshold] = {
    "general": Threshold("general", 0.35, "NZ VDAM Rule; Australian PBS (SRT >= 0.35 g)"),
    "dangerous_goods": Threshold("dangerous_goods", 0.40, "NZ VDAM Rule; Australian PBS, dangerous goods tankers"),
    "bus": Threshold("bus", 0.40, "Australian PBS, buses and coaches"),
}


@dataclass(frozen=True)
class AnalysisOptions:
    mc_samples: int = 600
    seed: int = 20261212
    confidence: float = 0.95
    sigma_per_precision: float = 1.0 / 1.96  # a precision is the half-width of a 95% band
    slope_systematic_rel: float = 0.005  # floor on the measured-slope uncertainty (hysteresis, sensor), relative
    cg_options: CgOptions = field(default_factory=CgOptions)
    policy: str = "interval"  # PASS if lower bound >= limit, FAIL if upper bound < limit, else REFER
    trailer_tare_sprung_kg: float = 5500.0  # empty trailer sprung mass, for the load-height equivalent
    invert: bool = True  # False: give the apparent height to the model (the report's way), for comparison
    conventions: str | None = None  # the roll model's (model.rollmodel.CONVENTIONS); None: the recording's, else report
    tornado: bool = True  # False: no tornado list, worst case or what would pass (many-trial studies: 3x faster)


class AnalysisError(UserInputError):
    """A recording or a class that the analysis cannot take; the message says what is wrong."""


@dataclass(frozen=True)
class MeasuredSlope:
    """One tilted group's load-transfer slope d[H0/W - H/(W cos)]/d tan(theta) (dimensionless, = Z/T) as the
    inversion uses it, with its standard error and what the two passes said."""

    value: float
    se: float  # noise and pass disagreement together
    source: str  # "up" | "down" | "both" (pooled, one pass only)
    up: float | None = None
    down: float | None = None
    noise_se: float = 0.0  # of the up - down difference, from the fits' residuals
    lag_deg: float | None = None  # inclinometer lag the passes' intercepts imply (offset at the ramp rate), deg

    @property
    def disagreement_rel(self) -> float:
        if self.up is None or self.down is None or self.value == 0:
            return 0.0
        return (self.up - self.down) / abs(self.value)

    @property
    def passes_disagree(self) -> bool:
        """True when the passes differ by more than their noise explains (3 sigma) and by more than 1%."""
        if self.up is None or self.down is None:
            return False
        diff = abs(self.up - self.down)
        return diff > 3.0 * self.noise_se and diff > 0.01 * abs(self.value)

    def to_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "se": self.se,
            "source": self.source,
            "up": _num(self.up),
            "down": _num(self.down),
            "noise_se": self.noise_se,
            "disagreement_rel": self.disagreement_rel,
            "passes_disagree": self.passes_disagree,
            "lag_deg": _num(self.lag_deg),
        }


@dataclass(frozen=True)
class Consistency:
    """Do the tilted groups imply one trailer CG height? (two groups, one unknown ZS3: one degree of freedom)"""

    chi2: float  # of the slopes' misfit at the inverted ZS3, with measurement and parameter uncertainty
    consistent: bool
    scale: float  # factor applied to the slopes' uncertainty (Birge ratio, >= 1)
    suspect: str | None = None  # the parameter whose error explains the misfit with the fewest precisions
    suspect_change_rel: float | None = None  # the relative change of it that would explain both groups
    suspect_precisions: float | None = None  # that change in units of its stated precision
    single_thresholds_g: tuple[float, ...] = ()  # thresholds at each group's own ZS3

    def to_dict(self) -> dict[str, Any]:
        return {
            "chi2": self.chi2,
            "consistent": self.consistent,
            "scale": self.scale,
            "suspect": self.suspect,
            "suspect_description": None if self.suspect is None else _describe(self.suspect, self.suspect),
            "suspect_change_rel": _num(self.suspect_change_rel),
            "suspect_precisions": _num(self.suspect_precisions),
            "single_thresholds_g": [_num(x) for x in self.single_thresholds_g],
        }


@dataclass(frozen=True)
class GroupCg:
    group: str
    apparent_z_m: float
    apparent_se_m: float
    z_over_t: float
    z_over_t_se: float
    track_m: float
    rigid_body_ok: bool
    rigid_body_reason: str
    model_z_m: float | None  # the model-consistent sprung-mass CG height this group's data imply (ZS3 / ZS2)
    model_slope: float | None  # the roll model's load-transfer slope at the final vehicle
    analysis: CgAnalysis = field(repr=False)
    slope: MeasuredSlope | None = None  # what the inversion used from this group's passes
    single_group_zs3_m: float | None = None  # ZS3 from this group's slope alone (the groups' consistency)
    points: Mapping[str, tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class TornadoItem:
    parameter: str
    description: str
    precision_rel: float
    effect_g: float  # half the change of the threshold between the parameter at -/+ its precision


@dataclass(frozen=True)
class UncheckedEntry:
    """An operator entry the tilt could not check (it moves the groups' slopes less than the consistency test
    resolves), whose misidentification moves the threshold: the interval carries it."""

    parameter: str  # the vehicle parameter (e.g. "spring2", the tractor rear spring table)
    factors: tuple[float, ...]  # the misidentifications (scale factors) the tilt would not have seen
    threshold_range_g: tuple[float, float]  # the threshold over those factors and the nominal entry, g
    decides_verdict: bool  # the verdict became REFER because of it

    def to_dict(self) -> dict[str, Any]:
        return {
            "parameter": self.parameter,
            "description": _describe(self.parameter, self.parameter),
            "factors": list(self.factors),
            "threshold_range_g": [_num(self.threshold_range_g[0]), _num(self.threshold_range_g[1])],
            "decides_verdict": self.decides_verdict,
        }


@dataclass(frozen=True)
class AnalysisResult:
    assessed: bool
    reason: str | None
    verdict: Verdict  # PASS | FAIL | REFER | NOT_ASSESSED
    vehicle_class: str
    limit: Threshold
    threshold_g: float = math.nan
    interval_g: tuple[float, float] = (math.nan, math.nan)
    worst_case_g: tuple[float, float] = (math.nan, math.nan)
    first_lift_axle: int = 0
    cg: tuple[GroupCg, ...] = ()
    zs3_model_m: float | None = None
    zs3_model_se_m: float | None = None
    threshold_rigid_cg_g: float | None = None  # the report's way: the apparent height given to the model
    tornado: tuple[TornadoItem, ...] = ()
    would_pass_zs3_m: float | None = None
    would_pass_lower_load_by_m: float | None = None
    estimate: EstimatedVehicle | None = field(default=None, repr=False)
    vehicle: Vehicle | None = field(default=None, repr=False)
    mc_thresholds: Array | None = field(default=None, repr=False)
    notes: tuple[str, ...] = ()
    consistency: Consistency | None = None
    conventions: str = rm.DEFAULT_CONVENTIONS  # the roll model's conventions that produced every number
    unchecked_entries: tuple[UncheckedEntry, ...] = ()  # entries the tilt could not check that move the threshold

    def to_dict(self) -> dict[str, Any]:
        fits = []
        for g in self.cg:
            passes = []
            for name in ("up", "down"):
                p = g.analysis.passes.get(name)
                if p is None:
                    continue
                m = p.methods["vi"]
                x, y = g.points.get(name, ((), ()))
                passes.append(
                    {
                        "direction": name,
                        "x": list(x),
                        "y": list(y),
                        "slope": m.z_over_t,
                        "intercept": m.intercept,
                    }
                )
            fits.append({"group": g.group, "passes": passes})
        params: dict[str, Any] = {}
        if self.estimate is not None:
            for k, pe in self.estimate.parameters.items():
                value: Any = pe.value
                if isinstance(value, SpringTable):
                    value = {"deflection_m": list(value.deflection), "force_n": list(value.force)}
                params[k] = {
                    "value": value,
                    "unit": pe.unit,
                    "source": pe.source,
                    "precision_rel": pe.precision_rel,
                    "section": pe.section,
                    "rule": pe.rule,
                }
            if self.zs3_model_m is not None:
                params["ZS3"] = {
                    "value": self.zs3_model_m,
                    "unit": "m",
                    "source": "measured",
                    "precision_rel": (self.zs3_model_se_m or 0.0) * 1.96 / self.zs3_model_m,
                    "section": "3.1 / Appendix A",
                    "rule": "model-consistent inversion of the tilt load transfer",
                }
        return {
            "assessed": self.assessed,
            "reason": self.reason,
            "verdict": self.verdict.value,
            "vehicle_class": self.vehicle_class,
            "limit_g": self.limit.limit_g,
            "limit_source": self.limit.source,
            "threshold_g": _num(self.threshold_g),
            "interval_g": [_num(self.interval_g[0]), _num(self.interval_g[1])],
            "worst_case_g": [_num(self.worst_case_g[0]), _num(self.worst_case_g[1])],
            "first_lift_axle": self.first_lift_axle,
            "threshold_rigid_cg_g": _num(self.threshold_rigid_cg_g),
            "zs3_model_m": _num(self.zs3_model_m),
            "zs3_model_se_m": _num(self.zs3_model_se_m),
            "cg": [
                {
                    "group": g.group,
                    "apparent_z_m": g.apparent_z_m,
                    "apparent_se_m": g.apparent_se_m,
                    "z_over_t": g.z_over_t,
                    "track_m": g.track_m,
                    "model_z_m": _num(g.model_z_m),
                    "rigid_body_ok": g.rigid_body_ok,
                    "rigid_body_reason": g.rigid_body_reason,
                    "slope": None if g.slope is None else g.slope.to_dict(),
                    "single_group_zs3_m": _num(g.single_group_zs3_m),
                }
                for g in self.cg
            ],
            "consistency": None if self.consistency is None else self.consistency.to_dict(),
            "conventions": self.conventions,
            "tilt_fits": fits,
            "tornado": [
                {
                    "parameter": t.parameter,
                    "description": t.description,
                    "precision_rel": t.precision_rel,
                    "effect_g": t.effect_g,
                }
                for t in self.tornado
            ],
            "would_pass": None
            if self.would_pass_zs3_m is None
            else {
                "zs3_max_m": self.would_pass_zs3_m,
                "lower_load_by_m": self.would_pass_lower_load_by_m,
                # what zs3_max_m compares with: the model-consistent trailer sprung-mass CG, not an apparent height
                "zs3_now_m": _num(self.vehicle.ZS3 if self.vehicle is not None else self.zs3_model_m),
                "quantity": "trailer sprung-mass CG height (model-consistent)",
            },
            "parameters": params,
            "notes": list(self.notes),
            "unchecked_entries": [u.to_dict() for u in self.unchecked_entries],
        }


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def limit_for(vehicle_class: str, thresholds: Mapping[str, Threshold] | None = None) -> Threshold:
    table = dict(thresholds or DEFAULT_THRESHOLDS)
    if vehicle_class not in table:
        raise AnalysisError(
            f"unknown vehicle class {vehicle_class!r}: use one of {', '.join(sorted(table))} "
            "(the class sets the threshold)"
        )
    return table[vehicle_class]


def _implausible_cg(
    heights: Sequence[str], vehicle_class: str, limit: Threshold, notes: Sequence[str]
) -> AnalysisResult:
    return not_assessed(
        f"the tilt data give CG heights no vehicle has ({', '.join(heights)}; at most {MAX_PLAUSIBLE_CG_M} m):"
        " the load transfer was not that of a body rolling on its wheels (snap-through, wheel lift or load"
        " shift during the tilt)",
        vehicle_class,
        limit,
        notes=tuple(notes),
    )


def recorded_thresholds(recording: Recording) -> dict[str, Threshold] | None:
    """The limits the station applied, from the recording's station metadata ``thresholds``
    ({class: {threshold_g, source}}), or None (the defaults) when the recording has none."""
    table = recording.station.get("thresholds")
    if not table:
        return None
    if not isinstance(table, Mapping):
        raise AnalysisError("station.thresholds: must be an object {class: {threshold_g, source}}")
    out: dict[str, Threshold] = {}
    lo, hi = THRESHOLD_RANGE_G
    for name, t in table.items():
        where = f"station.thresholds.{str(name)[:40]}"
        if not isinstance(t, Mapping) or "threshold_g" not in t:
            raise AnalysisError(f"{where}: needs a number threshold_g")
        # the same range a station config allows: a recording cannot bring its own 0.01 g limit
        g = number(t["threshold_g"], f"{where}.threshold_g", AnalysisError, lo=lo, hi=hi, unit="g")
        out[str(name)] = Threshold(str(name), g, str(t.get("source") or "station configuration"))
    return out


def recording_options(recording: Recording, options: AnalysisOptions | None = None) -> AnalysisOptions:
    """The options with the roll model's conventions resolved: the options' own, else the ones the station recorded
    (``station.model.conventions``), else the report's. Raises AnalysisError for an unknown name."""
    opts = options or AnalysisOptions()
    name = opts.conventions
    if name is None:
        block = recording.station.get("model")
        name = block.get("conventions") if isinstance(block, Mapping) else None
    try:
        return replace(opts, conventions=rm.conventions(name if name is None else str(name)).name)
    except ValueError as exc:
        raise AnalysisError(f"station.model.conventions: {exc}") from None


def verdict_for(interval: tuple[float, float], limit_g: float, policy: str = "interval") -> Verdict:
    """PASS when the lower bound reaches the limit, FAIL when the upper bound is below it, else REFER."""
    lo, hi = interval
    if policy == "interval":
        if lo >= limit_g:
            return Verdict.PASS
        if hi < limit_g:
            return Verdict.FAIL
        return Verdict.REFER
    if policy == "point":
        mid = 0.5 * (lo + hi)
        return Verdict.PASS if mid >= limit_g else Verdict.FAIL
    raise AnalysisError(f"unknown verdict policy {policy!r}: use 'interval' or 'point'")


# --- step 1: apparent CG per tilted group --------------------------------------------------------


def _pad_tare(rec: Recording) -> tuple[float, float, bool]:
    tare = rec.station.get("pad_tare_n") or {}
    zeroed = bool(rec.station.get("indicator_zeroed_on_empty_deck", True))
    if not isinstance(tare, Mapping):
        raise AnalysisError('station.pad_tare_n must be {"high": N, "low": N}')
    sides = [
        number(tare.get(k, 0.0), f"station.pad_tare_n.{k}", AnalysisError, lo=0.0, hi=MAX_PAD_TARE_N, unit="N")
        for k in ("high", "low")
    ]
    return sides[0], sides[1], zeroed


def _tilt_inputs(rec: Recording, g: GroupRecord) -> tuple[Array, Array, Array, float, float, list[str]]:
    """theta (rad), high and low pad loads with the level tare put back where the indicator was zeroed (N), the
    pad tares (N) and the pass of each sample."""
    assert g.tilt is not None
    th_h, th_l, zeroed = _pad_tare(rec)
    ts = g.tilt
    theta = np.asarray(ts.theta_deg) * DEG
    high = np.asarray(ts.high_n, dtype=float)
    low = np.asarray(ts.low_n, dtype=float)
    if zeroed:  # readings exclude the level tare: put it back so the cg module removes tare x cos(theta)
        high = high + th_h
        low = low + th_l
    direction = [d if d in ("up", "down") else "up" for d in ts.direction]
    return theta, high, low, th_h, th_l, direction


def _group_cg(rec: Recording, g: GroupRecord, opts: AnalysisOptions) -> CgAnalysis:
    assert g.tilt is not None
    theta, high, low, th_h, th_l, direction = _tilt_inputs(rec, g)
    track = float(np.mean([a.track_m for a in g.axles]))
    return analyse_tilt(
        theta,
        high,
        low,
        track,
        pad_tare_high=th_h,
        pad_tare_low=th_l,
        t_s=np.asarray(g.tilt.t_s),
        direction=direction,
        options=opts.cg_options,
    )


def pass_points(
    rec: Recording, g: GroupRecord, res: CgAnalysis, max_points: int = 150
) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
    """Each pass's (tan theta, H0/W - H/(W cos theta)) points for the plots, thinned to about `max_points`."""
    theta, high, _, th_h, _, direction = _tilt_inputs(rec, g)
    hi_c = high - th_h * np.cos(theta)
    out: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {}
    for name in ("up", "down"):
        if name in res.passes:
            mask = np.array([d == name for d in direction])
            x, y = vi_xy(theta[mask], hi_c[mask], res.w, res.h0)
            step = max(1, len(x) // max_points)
            out[name] = (tuple(map(float, x[::step])), tuple(map(float, y[::step])))
    return out


def measured_slope(c: CgAnalysis) -> MeasuredSlope:
    """The slope the inversion uses from one group's tilt, with an uncertainty that carries what the passes say.

    With both passes, each has its own intercept, so a constant tilt-sensor offset or lag and a friction band
    (which shift the passes' intercepts apart) do not tilt the line, as they tilt a pooled fit with one intercept.
    The tilting pass carries the elastic slope: suspension friction locks the springs when the motion reverses,
    so the lowering pass starts in the friction dead band and reads low. The passes' difference beyond their noise
    is a systematic error of either pass: its half is added to the uncertainty, so the interval covers the slope
    anywhere between the passes' mean and the tilting pass."""
    up, down = c.passes.get("up"), c.passes.get("down")
    if up is None or down is None:
        m = c.best
        return MeasuredSlope(m.z_over_t, m.stderr_z_over_t, next(iter(c.passes)))
    u, d = up.methods[RECOMMENDED_METHOD], down.methods[RECOMMENDED_METHOD]
    noise = math.hypot(u.stderr_z_over_t, d.stderr_z_over_t)
    half = 0.5 * abs(u.z_over_t - d.z_over_t)
    lag = None
    if u.intercept is not None and d.intercept is not None and u.z_over_t != 0:
        lag = (u.intercept - d.intercept) / (2.0 * u.z_over_t) / DEG
    se = math.hypot(u.stderr_z_over_t, half)
    return MeasuredSlope(u.z_over_t, se, "up", u.z_over_t, d.z_over_t, noise, lag)


# --- step 3: the model-consistent CG -------------------------------------------------------------


def model_slopes(vehicles: Sequence[Vehicle], thetas: Array, conventions: str | None = None) -> Array:
    """Load-transfer slope d[H0/W - H/(W cos theta)]/d tan(theta) of groups 2 and 3 (N,2), line with intercept
    fitted over `thetas` (rad) in the roll model's tilt mode, all vehicles and angles in one batch. `thetas`: one
    range for both groups (m,), or each group's own (2, m): tractor rear, trailer (their tilts may end apart)."""
    rows = np.atleast_2d(np.asarray(thetas, dtype=float))
    own = rows.shape[0] == 2 and not np.array_equal(rows[0], rows[1])
    angles = rows.reshape(-1) if own else rows[0]
    n, m = len(vehicles), len(angles)
    P = _repeat(rm.model_arrays(list(vehicles), conventions), m)
    th = np.tile(angles, n)
    high, _, ok = tilt_loads_arrays(P, th)
    if not ok.all():
        raise AnalysisError("the roll model found no equilibrium on the tilted deck for this vehicle")
    H = high[:, 1:].reshape(n, m, 2)
    W = (P.W[:, 1:]).reshape(n, m, 2)
    y = 0.5 - H / (W * np.cos(angles)[None, :, None])
    x = np.tan(angles)
    k_m = rows.shape[1]
    slope = np.empty((n, 2))
    for k in range(2):
        cols = slice(k * k_m, (k + 1) * k_m) if own else slice(None)
        xk, yk = x[cols], y[:, cols, k]
        xc = xk - xk.mean()
        slope[:, k] = ((yk - yk.mean(axis=1, keepdims=True)) * xc[None, :]).sum(axis=1) / (xc * xc).sum()
    return slope


def _tilt_top(rec: Recording, cgs: Mapping[str, CgAnalysis], name: str | None = None) -> float:
    """The largest deck angle group ``name`` reached (rad); without a name, the smallest over the tilted groups."""
    tops = []
    for g_name in cgs if name is None else (name,):
        g = rec.group(g_name)
        if g is not None and g.tilt is not None and len(g.tilt):
            tops.append(float(np.max(np.asarray(g.tilt.theta_deg))) * DEG)
    return min(tops) if tops else math.inf


def _fit_thetas(cgs: Mapping[str, CgAnalysis], rec: Recording) -> Array:
    """The deck angles (rad) the model's slopes are fitted over, each group's own (2, 8): its measured slope's fit
    range, ending where its tilt ended. A line fitted to a curved response depends on its range: the model's over
    0.5-6 deg against the measured over 0.5-3 deg made a quick tilt's ZS3 0.6% low on Test #2 (its fifth-wheel
    lash), and one group's tilt may end near lift while the other's reaches the full angle."""
    rows: dict[str, Array] = {}
    for name, c in cgs.items():
        lo = c.options.fit_min_rad
        hi = min(c.options.fit_max_rad, _tilt_top(rec, cgs, name))
        rows[name] = np.linspace(lo, hi if hi > lo else lo + 1e-3, 8)
    first = next(iter(rows.values()))
    return np.vstack([rows.get(name, first) for name in TILTED_GROUPS])


@dataclass(frozen=True)
class _Inversion:
    zs3: float
    se: float
    slopes_meas: Array  # (2,)
    slopes_sigma: Array  # (2,)
    d_slope_d_zs3: Array  # (2,)
    groups_used: tuple[int, ...]


def invert_zs3(
    vehicle: Vehicle,
    measured: Mapping[str, tuple[float, float]],
    thetas: Array,
    systematic_rel: float = 0.005,
    conventions: str | None = None,
) -> _Inversion:
    """Find ZS3 so that the model's tilt-mode slopes match the measured ones (weighted least squares).

    measured: group -> (slope, standard error) of [H0/W - H/(W cos)] vs tan(theta)."""
    idx = tuple(k for k, gname in enumerate(TILTED_GROUPS) if gname in measured)
    if not idx:
        raise AnalysisError("no tilted group to invert")
    s_meas = np.array([measured.get(g, (math.nan, math.nan))[0] for g in TILTED_GROUPS])
    s_se = np.array([measured.get(g, (math.nan, math.nan))[1] for g in TILTED_GROUPS])
    sigma = np.sqrt(s_se**2 + (systematic_rel * np.abs(s_meas)) ** 2)
    use = np.array(idx)
    lo_z = vehicle.HR3 + 0.05
    w = 1.0 / sigma**2
    z = max(vehicle.ZS3, lo_z)
    dz = 0.01
    s = model_slopes([vehicle.with_values(ZS3=z), vehicle.with_values(ZS3=z + dz)], thetas, conventions)
    d = (s[1] - s[0]) / dz  # the slope is nearly linear in ZS3: a chord Newton with this derivative
    s_now = s[0]
    den = float((w[use] * d[use] * d[use]).sum())
    for _ in range(12):
        r = s_now - s_meas
        step = -float((w[use] * d[use] * r[use]).sum()) / den
        z_new = max(z + step, lo_z)
        converged = abs(z_new - z) < 1e-5
        z = z_new
        if converged:
            break
        s_now = model_slopes([vehicle.with_values(ZS3=z)], thetas, conventions)[0]
    se = 1.0 / math.sqrt(den)
    return _Inversion(z, se, s_meas, sigma, d, idx)


# 99% point of chi-square with one degree of freedom (two groups, one unknown ZS3)
CHI2_CONSISTENT_1DOF = 6.63


def group_consistency(
    inv: _Inversion,
    model_slope_values: Array,
    params: Sequence[tuple[str, float]],
    sens: Array,
    opts: AnalysisOptions,
) -> Consistency:
    """Test whether both tilted groups' slopes fit one ZS3, given the measurement and the parameters' stated
    uncertainty, and name the parameter whose error would explain a misfit with the fewest precisions."""
    r = inv.slopes_meas - model_slope_values  # (2,)
    d = inv.d_slope_d_zs3
    sig_p = np.array([p for _, p in params]) * opts.sigma_per_precision
    Ci = np.linalg.inv(_consistency_cov(inv, params, sens, opts))
    chi2 = _misfit_chi2(r, d, Ci)
    consistent = chi2 <= CHI2_CONSISTENT_1DOF
    best: tuple[float, str, float] | None = None
    for j, (name, _) in enumerate(params):
        A = np.column_stack([d, sens[j]])
        if abs(np.linalg.det(A)) < 1e-12 * (np.abs(A).max() ** 2 + 1e-30):
            continue
        _, e = np.linalg.solve(A, r)
        score = abs(float(e)) / float(sig_p[j]) if sig_p[j] > 0 else math.inf
        if best is None or score < best[0]:
            best = (score, name, float(e))
    return Consistency(
        chi2=chi2,
        consistent=consistent,
        scale=1.0 if consistent else math.sqrt(chi2),
        suspect=None if consistent or best is None else best[1],
        suspect_change_rel=None if consistent or best is None else best[2],
        suspect_precisions=None if consistent or best is None else best[0],
    )


# The misidentified tractor suspension: the real spring 30% stiffer or softer than the one entered.
UNCHECKED_SPRING_FACTORS = (0.7, 1.3)
# a shift below 1% of the threshold (a third of the 3% the station holds with the truth entered) is not carried
UNCHECKED_MATTERS_REL = 0.01


@dataclass(frozen=True)
class _Unchecked:
    """The tractor rear spring at those of UNCHECKED_SPRING_FACTORS the groups' consistency test would not see, ZS3
    re-inferred from the same slopes, when the tilt did not take up the fifth-wheel lash."""

    vehicles: tuple[Vehicle, ...]
    factors: tuple[float, ...]
    rel_roll_deg: float  # trailer minus tractor-rear roll at the top of the fit range
    free_deg: float  # the roll at which the lash is taken up (plate separation + lash)
    slope_change_rel: float  # the largest relative change of a group slope over the factors


def _consistency_cov(inv: _Inversion, params: Sequence[tuple[str, float]], sens: Array, opts: AnalysisOptions) -> Array:
    """The slopes' covariance of the consistency test: measurement plus every input's stated precision."""
    sig_p = np.array([p for _, p in params]) * opts.sigma_per_precision
    C = np.diag(inv.slopes_sigma**2)
    if len(params):
        C = C + (sens * sig_p[:, None] ** 2).T @ sens
    return C  # type: ignore[no-any-return]


def _misfit_chi2(r: Array, d: Array, Ci: NDArray[Any]) -> float:
    """Chi-square of the slopes' misfit r after the best ZS3 change along d (one degree of freedom)."""
    dCd = float(d @ Ci @ d)
    chi2 = float(r @ Ci @ r - (d @ Ci @ r) ** 2 / dCd) if dCd > 0 else 0.0
    return max(chi2, 0.0)


def _fifth_wheel_roll(v: Vehicle, theta: float, cv: str | None) -> tuple[float, float]:
    """Trailer minus tractor-rear roll on the deck at `theta` (rad) in tilt mode, and the roll at which the lash is
    taken up (the plate's separation roll plus the lash), rad."""
    P = rm.model_arrays([v], cv)
    Pt, z = _tilted(P, np.array([theta]))
    z, ok = rm.newton(Pt, z, rm.TILT_UNKNOWNS)
    state = z[0] if ok.all() else tilt_states(P, np.array([theta]))[0]
    rel = abs(float(state[rm.zi(2, 4)] - state[rm.zi(1, 4)]))
    return rel, float(P.msep[0] / P.m5[0]) + v.LASH5


def unchecked_tractor_spring(
    vehicle: Vehicle,
    inv: _Inversion,
    params: Sequence[tuple[str, float]],
    sens: Array,
    thetas: Array,
    opts: AnalysisOptions,
    theta_top: float | None = None,
) -> _Unchecked | None:
    """The tractor rear spring's effect near lift is checked by the tilt when the tilt takes up the fifth-wheel lash
    (the coupling then acts as near lift) or when a 30% error of it moves the groups' slopes beyond what the
    consistency test resolves (chi-square above its 99% point). Otherwise the vehicles that carry that error (for
    each factor the test would not see; a nonlinear spring can show one way and not the other). theta_top: the
    largest deck angle the fit used, rad (default: the top of `thetas`)."""
    cv = opts.conventions
    if vehicle.LASH5 <= 0.0 or len(inv.groups_used) < 2:
        return None
    top = float(thetas.max()) if theta_top is None else min(float(thetas.max()), theta_top)
    rel, free = _fifth_wheel_roll(vehicle, top, cv)
    if rel > free:
        return None
    vf = [vehicle.with_values(spring2=vehicle.spring2.scaled(f)) for f in UNCHECKED_SPRING_FACTORS]
    s = model_slopes([vehicle, *vf], thetas, cv)
    ds = s[1:] - s[0]
    Ci = np.linalg.inv(_consistency_cov(inv, params, sens, opts))
    d = inv.d_slope_d_zs3
    unseen = [k for k, r in enumerate(ds) if _misfit_chi2(r, d, Ci) <= CHI2_CONSISTENT_1DOF]
    if not unseen:
        return None
    w = 1.0 / inv.slopes_sigma**2
    out = []
    for k in unseen:
        dz = -float((ds[k] * w * d).sum() / (w * d * d).sum())  # the same slopes: ZS3 takes up the slope change
        out.append(vf[k].with_values(ZS3=max(vehicle.ZS3 + dz, vf[k].HR3 + 0.02)))
    factors = tuple(UNCHECKED_SPRING_FACTORS[k] for k in unseen)
    return _Unchecked(tuple(out), factors, rel / DEG, free / DEG, float(np.abs(ds[unseen] / s[0]).max()))


def _unchecked_interval(
    interval: tuple[float, float], threshold: float, unchecked_a: Sequence[float]
) -> tuple[float, float] | None:
    """The interval shifted by the threshold's shift at each unchecked spring factor (a bias on top of the other
    inputs' uncertainty), or None when no shift reaches UNCHECKED_MATTERS_REL of the threshold."""
    shifts = [x - threshold for x in unchecked_a if math.isfinite(x)]
    if not shifts or max(abs(x) for x in shifts) <= UNCHECKED_MATTERS_REL * threshold:
        return None
    return interval[0] + min(0.0, *shifts), interval[1] + max(0.0, *shifts)


def _inconsistency_note(c: Consistency, single_z: Mapping[str, float]) -> str:
    heights = ", ".join(f"{k.replace('_', ' ')} {z:.2f} m" for k, z in single_z.items())
    text = (
        f"the tilted groups disagree (chi-square {c.chi2:.1f} on 1 degree of freedom): each group's own trailer CG"
        f" height is {heights}; the interval is widened x{c.scale:.1f} and spans each group's own threshold"
    )
    if c.suspect is not None and c.suspect_change_rel is not None:
        text += (
            f"; check the {_describe(c.suspect, c.suspect)} entry: the data fit if it were"
            f" {100 * c.suspect_change_rel:+.0f}% ({c.suspect_precisions:.1f} x its stated precision)"
        )
    return text


# --- step 4: uncertainty ------------------------------------------------------------------------


def _uncertain_parameters(est: EstimatedVehicle) -> list[tuple[str, float]]:
    out = []
    for k, p in est.parameters.items():
        if k in SKIP_UNCERTAIN or p.precision_rel <= 0:
            continue
        if isinstance(p.value, SpringTable) or (isinstance(p.value, float) and p.value != 0.0):
            out.append((k, p.precision_rel))
    return out


def _changed(v: Vehicle, changes: Mapping[str, float]) -> dict[str, Any]:
    """The fields of `v` with relative changes {field: epsilon} (spring tables: force x (1 + eps))."""
    kw: dict[str, Any] = {}
    for k, e in changes.items():
        x = getattr(v, k)
        kw[k] = x.scaled(1.0 + e) if isinstance(x, SpringTable) else x * (1.0 + e)
    return kw


def _apply(v: Vehicle, changes: Mapping[str, float]) -> Vehicle:
    """The vehicle with relative changes {field: epsilon} (spring tables: force x (1 + eps))."""
    return v.with_values(**_changed(v, changes))


def _slope_sensitivities(
    v: Vehicle, params: Sequence[tuple[str, float]], thetas: Array, rel: float = 0.02, conventions: str | None = None
) -> Array:
    """d(slope_g)/d(eps_j) for each uncertain parameter (relative change), (n_params, 2)."""
    vs = [v]
    for k, _ in params:
        vs.append(_apply(v, {k: rel}))
    s = model_slopes(vs, thetas, conventions)
    return (s[1:] - s[0]) / rel  # type: ignore[no-any-return]


def _draw_vehicles(
    v: Vehicle,
    params: Sequence[tuple[str, float]],
    inv: _Inversion | None,
    sens: Array | None,
    n: int,
    opts: AnalysisOptions,
    rng: np.random.Generator,
    zs3_sigma_rel: float,
) -> list[Vehicle]:
    """Monte Carlo vehicles: every parameter drawn from its precision; ZS3 re-inferred for each draw from the
    measured slopes through the linearised inversion (or drawn from its own precision when not inverted)."""
    k = len(params)
    sig = np.array([p for _, p in params]) * opts.sigma_per_precision
    eps = rng.standard_normal((n, k)) * sig
    out: list[Vehicle] = []
    if inv is not None and sens is not None:
        use = np.array(inv.groups_used)
        w = 1.0 / inv.slopes_sigma[use] ** 2
        d = inv.d_slope_d_zs3[use]
        noise = rng.standard_normal((n, len(use))) * inv.slopes_sigma[use]
        # measured = model(ZS3 + dZ, p + dp)  =>  d dZ + S dp = noise  (least squares over groups)
        rhs = noise - eps @ sens[:, use]
        dz = (rhs * w * d).sum(axis=1) / (w * d * d).sum()
    else:
        dz = rng.standard_normal(n) * zs3_sigma_rel * opts.sigma_per_precision * v.ZS3
    for i in range(n):
        kw = _changed(v, {name: float(eps[i, j]) for j, (name, _) in enumerate(params)})
        kw["ZS3"] = max(v.ZS3 + float(dz[i]), kw.get("HR3", v.HR3) + 0.02)
        try:  # one validated vehicle a draw (its construction is most of the draws' cost)
            vi = v.with_values(**kw)
        except VehicleError:
            continue
        out.append(vi)
    return out


@dataclass(frozen=True)
class Interval:
    """The station's threshold estimate from one set of measured slopes."""

    vehicle: Vehicle  # with the model-consistent ZS3
    threshold_g: float
    interval_g: tuple[float, float]
    mc_thresholds: Array
    inversion: _Inversion
    consistency: Consistency | None = None  # the groups' agreement (None: one group)


def threshold_interval(
    vehicle: Vehicle,
    params: Sequence[tuple[str, float]],
    measured: Mapping[str, tuple[float, float]],
    thetas: Array,
    opts: AnalysisOptions,
    rng: np.random.Generator,
) -> Interval:
    """Invert ZS3 from the measured slopes, then the Monte Carlo interval of the threshold (the core of `analyse`,
    exposed so the coverage of the interval can be tested on many simulated vehicles)."""
    return threshold_intervals(vehicle, params, [measured], thetas, opts, rng)[0]


def threshold_intervals(
    vehicle: Vehicle,
    params: Sequence[tuple[str, float]],
    measured: Sequence[Mapping[str, tuple[float, float]]],
    thetas: Array,
    opts: AnalysisOptions,
    rng: np.random.Generator,
) -> list[Interval]:
    """`threshold_interval` for many sets of measured slopes, as `analyse` treats them (the groups' consistency
    test, the Birge scaling and, when they disagree, the span of each group's own threshold), with one batch solve
    for all their draws: the batch solver's cost per call is nearly fixed up to hundreds of vehicles."""
    cv = opts.conventions
    parts: list[tuple[Vehicle, _Inversion, Consistency | None, int, int, int]] = []
    batch: list[Vehicle] = []
    for meas in measured:
        inv = invert_zs3(vehicle, meas, thetas, opts.slope_systematic_rel, cv)
        v = vehicle.with_values(ZS3=inv.zs3)
        sens = _slope_sensitivities(v, params, thetas, conventions=cv)
        cons = None
        singles: list[Vehicle] = []
        unc = unchecked_tractor_spring(v, inv, params, sens, thetas, opts)
        unc_v = list(unc.vehicles) if unc is not None else []
        if len(inv.groups_used) == 2:
            cons = group_consistency(inv, model_slopes([v], thetas, cv)[0], params, sens, opts)
            if not cons.consistent:
                inv = replace(inv, slopes_sigma=inv.slopes_sigma * cons.scale)
                for g in TILTED_GROUPS:
                    z = invert_zs3(v, {g: meas[g]}, thetas, opts.slope_systematic_rel, cv).zs3
                    singles.append(v.with_values(ZS3=max(z, v.HR3 + 0.02)))
        draws = _draw_vehicles(v, params, inv, sens, opts.mc_samples, opts, rng, 0.0)
        parts.append((v, inv, cons, len(draws), len(singles), len(unc_v)))
        batch += [v, *draws, *singles, *unc_v]
    a_all = first_lift_many(batch, conventions=cv).ay_g
    alpha = (1.0 - opts.confidence) / 2.0
    out: list[Interval] = []
    o = 0
    for v, inv, cons, n_draws, n_single, n_unc in parts:
        a = a_all[o : o + 1 + n_draws + n_single]
        unc_a = [float(x) for x in a_all[o + len(a) : o + len(a) + n_unc]]
        o += len(a) + n_unc
        mc = a[1 : 1 + n_draws]
        mc = mc[np.isfinite(mc)]
        lo, hi = (float(x) for x in np.quantile(mc, [alpha, 1.0 - alpha]))
        single_a = a[1 + n_draws :]
        single_a = single_a[np.isfinite(single_a)]
        if single_a.size:
            lo, hi = min(lo, float(single_a.min())), max(hi, float(single_a.max()))
        lo, hi = _unchecked_interval((lo, hi), float(a[0]), unc_a) or (lo, hi)
        out.append(Interval(v, float(a[0]), (lo, hi), mc, inv, cons))
    return out


# --- the whole analysis --------------------------------------------------------------------------


def not_assessed(reason: str, vehicle_class: str, limit: Threshold, **kw: Any) -> AnalysisResult:
    return AnalysisResult(
        assessed=False, reason=reason, verdict=Verdict.NOT_ASSESSED, vehicle_class=vehicle_class, limit=limit, **kw
    )


def analyse(
    recording: Recording,
    thresholds: Mapping[str, Threshold] | None = None,
    options: AnalysisOptions | None = None,
    precisions: Mapping[str, Precision] | None = None,
) -> AnalysisResult:
    """Run the whole analysis on one recording. Never raises for a vehicle the model does not cover: returns a
    NOT_ASSESSED result with the reason; raises AnalysisError only for a malformed recording or class."""
    opts = recording_options(recording, options)
    cv = opts.conventions
    vclass = str(recording.inspection.get("vehicle_class", "general"))
    limit = limit_for(vclass, thresholds if thresholds is not None else recorded_thresholds(recording))
    names = [g.name for g in recording.groups]
    for required in ("front", "tractor_rear", "trailer"):
        if required not in names:
            return not_assessed(
                f"no {required.replace('_', ' ')} group was weighed: the roll model covers tractor-semitrailers only",
                vclass,
                limit,
            )
    cgs: dict[str, CgAnalysis] = {}
    cg_rows: list[GroupCg] = []
    notes: list[str] = []
    for gname in TILTED_GROUPS:
        g = recording.group(gname)
        assert g is not None
        if g.tilt is None or len(g.tilt) == 0:
            reason = g.skipped_reason or "not tilted"
            notes.append(f"{gname.replace('_', ' ')} group not tilted: {reason}")
            continue
        try:
            cgs[gname] = _group_cg(recording, g, opts)
        except CgError as exc:
            notes.append(f"{gname.replace('_', ' ')} group: {exc.user_message}")
        else:
            notes += [f"{gname.replace('_', ' ')} group: {n}" for n in cgs[gname].notes]
    if "trailer" not in cgs:
        return not_assessed(
            "the trailer group has no usable tilt data, so its CG height is unknown: " + "; ".join(notes),
            vclass,
            limit,
            notes=tuple(notes),
        )
    apparent = {k: c.best.z_m for k, c in cgs.items()}
    implausible = [
        f"{k.replace('_', ' ')} apparent {z:.2f} m" for k, z in apparent.items() if not z < MAX_PLAUSIBLE_CG_M
    ]
    if implausible:  # before estimating and inverting anything from them
        return _implausible_cg(implausible, vclass, limit, notes)
    try:
        est = estimate_vehicle(
            recording.groups,
            recording.entries,
            apparent,
            precisions=precisions,
            title=str(recording.inspection.get("vehicle_id", "inspected vehicle")),
        )
    except (EstimationError, VehicleError) as exc:
        return not_assessed(f"the vehicle description is incomplete: {exc}", vclass, limit, notes=tuple(notes))
    notes += [n for n in est.notes if n not in notes]  # what the estimate assumed (e.g. the typical wheelbase)
    v_rigid = est.vehicle
    thetas = _fit_thetas(cgs, recording)
    slopes = {k: measured_slope(c) for k, c in cgs.items()}
    measured = {k: (m.value, m.se) for k, m in slopes.items()}
    for gname, m in slopes.items():
        if m.passes_disagree:
            notes.append(
                f"{gname.replace('_', ' ')}: the tilting and lowering passes' slopes differ by "
                f"{100 * m.disagreement_rel:+.1f}% (noise explains {100 * m.noise_se / abs(m.value):.1f}%): suspension"
                " friction or a load that moved; the tilting pass is used and the difference is in the interval"
            )
    params = _uncertain_parameters(est)
    zs3_prec = est.parameters["ZS3"].precision_rel if "ZS3" in est.parameters else 0.1
    inv: _Inversion | None = None
    sens: Array | None = None
    try:
        if opts.invert:
            inv = invert_zs3(v_rigid, measured, thetas, opts.slope_systematic_rel, cv)
            vehicle = v_rigid.with_values(ZS3=inv.zs3)
            sens = _slope_sensitivities(vehicle, params, thetas, conventions=cv)
        else:
            vehicle = v_rigid
        final_slopes = model_slopes([vehicle], thetas, cv)[0]
        single_z: dict[str, float] = {}
        consistency: Consistency | None = None
        if inv is not None and sens is not None and len(inv.groups_used) == 2:
            for gname in TILTED_GROUPS:
                single_z[gname] = invert_zs3(
                    vehicle, {gname: measured[gname]}, thetas, opts.slope_systematic_rel, cv
                ).zs3
            consistency = group_consistency(inv, final_slopes, params, sens, opts)
        # before the Birge scaling: what the consistency test resolves is judged at the slopes' own uncertainty
        unchecked = (
            None
            if inv is None or sens is None
            else unchecked_tractor_spring(vehicle, inv, params, sens, thetas, opts, _tilt_top(recording, cgs))
        )
        if inv is not None and consistency is not None and consistency.scale > 1.0:
            inv = replace(inv, slopes_sigma=inv.slopes_sigma * consistency.scale)
    except (AnalysisError, VehicleError) as exc:
        return not_assessed(f"the roll model cannot represent this vehicle: {exc}", vclass, limit, notes=tuple(notes))
    if not vehicle.ZS3 < MAX_PLAUSIBLE_CG_M:
        return _implausible_cg([f"model-consistent trailer {vehicle.ZS3:.2f} m"], vclass, limit, notes)
    for gname in TILTED_GROUPS:
        if gname not in cgs:
            continue
        c = cgs[gname]
        k = TILTED_GROUPS.index(gname)
        cg_rows.append(
            GroupCg(
                group=gname,
                apparent_z_m=c.best.z_m,
                apparent_se_m=c.best.stderr_m,
                z_over_t=c.best.z_over_t,
                z_over_t_se=c.best.stderr_z_over_t,
                track_m=c.track_m,
                rigid_body_ok=c.best.rigid_body_ok,
                rigid_body_reason=c.best.rigid_body_reason,
                # only the trailer sprung-mass height is inferred; the tractor's ZS2 is an estimate, not a measurement
                model_z_m=inv.zs3 if inv is not None and gname == "trailer" else None,
                model_slope=float(final_slopes[k]),
                analysis=c,
                slope=slopes[gname],
                single_group_zs3_m=single_z.get(gname),
                points=pass_points(recording, recording.group(gname), c),  # type: ignore[arg-type]
            )
        )
    # threshold, Monte Carlo, tornado, rigid-CG comparison, what would pass: as few batch solves as possible
    rng = np.random.default_rng(opts.seed)
    draws = _draw_vehicles(vehicle, params, inv, sens, opts.mc_samples, opts, rng, zs3_prec)
    tornado_v: list[Vehicle] = []
    tornado_meta: list[tuple[str, float]] = []
    for name, prec in params if opts.tornado else ():
        for sgn in (-1.0, 1.0):
            try:
                vt = _apply(vehicle, {name: sgn * prec})
                if inv is not None and sens is not None:
                    j = [p for p, _ in params].index(name)
                    use = np.array(inv.groups_used)
                    w = 1.0 / inv.slopes_sigma[use] ** 2
                    d = inv.d_slope_d_zs3[use]
                    dz = float((-(sgn * prec) * sens[j, use] * w * d).sum() / (w * d * d).sum())
                    vt = vt.with_values(ZS3=max(vehicle.ZS3 + dz, vt.HR3 + 0.02))
            except VehicleError:
                vt = vehicle
            tornado_v.append(vt)
        tornado_meta.append((name, prec))
    zs3_tornado_prec = (1.96 * inv.se / inv.zs3) if inv is not None else zs3_prec
    if opts.tornado:
        for sgn in (-1.0, 1.0):
            tornado_v.append(
                vehicle.with_values(ZS3=max(vehicle.ZS3 * (1 + sgn * zs3_tornado_prec), vehicle.HR3 + 0.02))
            )
        tornado_meta.append(("ZS3", zs3_tornado_prec))
    zgrid = np.linspace(max(vehicle.HR3 + 0.05, 0.5 * vehicle.ZS3), 1.5 * vehicle.ZS3, 24 if opts.tornado else 0)
    grid_v = [vehicle.with_values(ZS3=float(z)) for z in zgrid]
    single_v = [vehicle.with_values(ZS3=max(z, vehicle.HR3 + 0.02)) for z in single_z.values()]
    unchecked_v = list(unchecked.vehicles) if unchecked is not None else []
    batch = [vehicle, v_rigid, *draws, *tornado_v, *grid_v, *single_v, *unchecked_v]
    lift = first_lift_many(batch, conventions=cv)
    a = lift.ay_g
    threshold = float(a[0])
    if not math.isfinite(threshold):
        return not_assessed(
            "the roll model found no wheel lift for this vehicle (check the entries)", vclass, limit, notes=tuple(notes)
        )
    if not threshold > MIN_PLAUSIBLE_THRESHOLD_G:
        return not_assessed(
            f"the roll model finds this vehicle unstable at rest ({threshold:.3f} g): the entries or the tilt data"
            " do not describe it",
            vclass,
            limit,
            notes=tuple(notes),
        )
    a_rigid = float(a[1])
    o = 2
    mc = a[o : o + len(draws)]
    mc = mc[np.isfinite(mc)]
    o += len(draws)
    tv = a[o : o + len(tornado_v)]
    o += len(tornado_v)
    ga = a[o : o + len(grid_v)]
    o += len(grid_v)
    single_a = tuple(float(x) for x in a[o : o + len(single_v)])
    o += len(single_v)
    unchecked_a = [float(x) for x in a[o:] if math.isfinite(x)]
    alpha = (1.0 - opts.confidence) / 2.0
    lo_q, hi_q = np.quantile(mc, [alpha, 1.0 - alpha]) if mc.size >= 20 else (math.nan, math.nan)
    # center the interval on the point estimate's offsets (robust to a slightly skewed MC mean)
    interval = (float(lo_q), float(hi_q))
    tornado: list[TornadoItem] = []
    for k, (name, prec) in enumerate(tornado_meta):
        lo_a, hi_a = tv[2 * k], tv[2 * k + 1]
        eff = 0.5 * abs(float(hi_a - lo_a)) if math.isfinite(lo_a) and math.isfinite(hi_a) else math.nan
        desc = est.parameters[name].rule if name in est.parameters else name
        tornado.append(TornadoItem(name, _describe(name, desc), prec, eff))
    tornado.sort(key=lambda t: (not math.isfinite(t.effect_g), -t.effect_g if math.isfinite(t.effect_g) else 0.0))
    # without the tornado list (tornado=False, studies) there is no worst case to state: NaN, never zero width
    worst = sum(t.effect_g for t in tornado if math.isfinite(t.effect_g)) if tornado else math.nan
    unsolved = len(draws) - mc.size
    if unsolved:
        notes.append(
            f"{unsolved} of {len(draws)} Monte Carlo draws reach no wheel lift in the roll model (their path of"
            " equilibria ends first) and are left out"
        )
    unsolved_t = [t.parameter for t in tornado if not math.isfinite(t.effect_g)]
    if unsolved_t:
        notes.append("the roll model reaches no wheel lift at the +/- precision of " + ", ".join(unsolved_t))
    # an interval that leaves out more than 5% of the draws is not a 95% interval: refer instead of deciding
    trusted = mc.size >= 20 and unsolved <= 0.05 * len(draws)
    verdict = verdict_for(interval, limit.limit_g, opts.policy) if trusted else Verdict.REFER
    if consistency is not None:
        consistency = replace(consistency, single_thresholds_g=single_a)
        if not consistency.consistent:
            notes.append(_inconsistency_note(consistency, single_z))
            finite = [x for x in single_a if math.isfinite(x)]
            lo_span = min([interval[0], *finite])
            hi_span = max([interval[1], *finite])
            # each group's own reading is a possible truth (a wrong entry biases the joint fit): the interval spans them
            interval = (lo_span, hi_span)
            if verdict is not Verdict.REFER and lo_span < limit.limit_g <= hi_span:
                verdict = Verdict.REFER
                notes.append(
                    "REFER: with the tilted groups in disagreement the verdict depends on which group is believed"
                    f" ({', '.join(f'{x:.3f} g' for x in finite)} from each group's own CG height)"
                )
    widened = _unchecked_interval(interval, threshold, unchecked_a)
    unchecked_entries: list[UncheckedEntry] = []
    if unchecked is not None and widened is not None:
        interval = widened
        refer = verdict is not Verdict.REFER and verdict_for(interval, limit.limit_g, opts.policy) is Verdict.REFER
        lo_g, hi_g = min(threshold, *unchecked_a), max(threshold, *unchecked_a)
        unchecked_entries.append(UncheckedEntry("spring2", unchecked.factors, (lo_g, hi_g), refer))
        notes.append(
            "the tilt did not take up the fifth-wheel lash (the trailer rolled"
            f" {unchecked.rel_roll_deg:.2f} deg on the tractor; the lash is taken up at {unchecked.free_deg:.2f}"
            " deg): the tractor rear suspension entry is not checked by the tilt (30% off, it moves the groups'"
            f" slopes by {100 * unchecked.slope_change_rel:.1f}%, within what the groups' consistency test"
            f" resolves); threshold {lo_g:.3f}..{hi_g:.3f} g over a 30% misidentification, in the interval"
        )
        if refer:
            verdict = Verdict.REFER
            notes.append(
                "REFER: the verdict depends on the tractor rear suspension, which the tilt did not check"
                " (enter its spring curve from the vehicle's own data)"
            )
    # what would pass: highest ZS3 whose lower bound (same interval width below) reaches the limit
    margin_below = threshold - interval[0]
    need = limit.limit_g + margin_below
    ok = np.isfinite(ga)
    zs_ok, a_ok = zgrid[ok], ga[ok]
    would_pass = None
    lower_by = None
    if zs_ok.size >= 2 and a_ok.min() <= need <= a_ok.max():
        order = np.argsort(a_ok)
        would_pass = float(np.interp(need, a_ok[order], zs_ok[order]))
        drop = max(vehicle.ZS3 - would_pass, 0.0)
        payload = max(vehicle.WS3 - opts.trailer_tare_sprung_kg, 0.1 * vehicle.WS3)
        lower_by = drop * vehicle.WS3 / payload
    if inv is not None:
        notes.append(
            f"model-consistent ZS3 {inv.zs3:.3f} m (+/- {1.96 * inv.se:.3f} m, 95%) against the rigid-body "
            f"estimate {v_rigid.ZS3:.3f} m; the rigid height given to the model would give {a_rigid:.3f} g"
        )
    return AnalysisResult(
        assessed=True,
        reason=None,
        verdict=verdict,
        vehicle_class=vclass,
        limit=limit,
        threshold_g=threshold,
        interval_g=interval,
        worst_case_g=(threshold - worst, threshold + worst),
        first_lift_axle=int(lift.axle[0]),
        cg=tuple(cg_rows),
        zs3_model_m=inv.zs3 if inv is not None else None,
        zs3_model_se_m=inv.se if inv is not None else None,
        threshold_rigid_cg_g=a_rigid,
        tornado=tuple(tornado),
        would_pass_zs3_m=would_pass,
        would_pass_lower_load_by_m=lower_by,
        estimate=est,
        vehicle=vehicle,
        mc_thresholds=mc,
        notes=tuple(notes),
        consistency=consistency,
        conventions=cv or rm.DEFAULT_CONVENTIONS,
        unchecked_entries=tuple(unchecked_entries),
    )


_DESCRIPTIONS = {
    "ZS3": "trailer sprung-mass CG height",
    "S2": "tractor rear spring spacing",
    "S3": "trailer spring spacing",
    "S1": "front spring spacing",
    "HR2": "tractor rear roll-centre height",
    "HR3": "trailer roll-centre height",
    "HR1": "front roll-centre height",
    "spring2": "tractor rear spring table",
    "spring3": "trailer spring table",
    "spring1": "front spring table",
    "T2": "tractor rear track",
    "T3": "trailer track",
    "A2": "tractor rear dual spacing",
    "A3": "trailer dual spacing",
    "WS3": "trailer sprung mass",
    "ZS1": "tractor front sprung-mass CG height",
    "ZS2": "tractor rear sprung-mass CG height",
    "KT21": "tractor rear tyre vertical stiffness",
    "KT31": "trailer tyre vertical stiffness",
    "WAXL1": "front axle load",
    "WAXL2": "tractor rear group load",
    "WAXL3": "trailer group load",
}


def _describe(name: str, rule: str) -> str:
    return _DESCRIPTIONS.get(name, rule)


__all__ = [
    "AnalysisError",
    "AnalysisOptions",
    "AnalysisResult",
    "DEFAULT_THRESHOLDS",
    "GroupCg",
    "Threshold",
    "TornadoItem",
    "analyse",
    "invert_zs3",
    "limit_for",
    "model_slopes",
    "not_assessed",
    "verdict_for",
    "threshold_interval",
    "threshold_intervals",
    "Interval",
]
