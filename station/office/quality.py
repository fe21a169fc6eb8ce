"""Cross-station quality at the office: the same vehicle measured at two stations should agree (docs/fleet.md).

Pure functions over the office's parsed record payloads (``station.fleet.bundle``: ``{"format", "station_id",
"seq", "seal", "content"}``; an inspection's content is the canonical record of station.log.seal with its raw
``sample_rows``; a calibration's is calibration_json), and one query that reads them from the office database.

- **Occasions.** Inspections of one plate (normalised: upper case, no spaces or dashes) at different stations
  within MATCH_WINDOW_S of the occasion's first are one vehicle with one load.
- **Station pairs.** Per pair of stations and per axle group: the zero-tilt group loads' difference (N, second
  minus first) and ratio, the apparent CG heights' difference (m), the model-consistent trailer CG height ZS3 and
  the threshold: count, mean, standard deviation.
- **Drift.** Each measured quantity is modelled as station effect + vehicle effect (log loads: a load-scale
  factor; log apparent CG heights: a CG-height factor, e.g. a track or strip error), fitted by least squares over
  all occasions, and centred on the median station of each group of stations that share vehicles, so one drifting
  station among three or more does not pull the reference. Two stations alone cannot tell which one drifted: both
  are flagged, and the pair is named. The inclinometer: the deck at rest on its lower limit switch is level (the
  calibration checks the jacks within 0.05 deg), so the static samples' angle is the inclinometer's offset,
  measured at every inspection; the tilt fits' intercepts give a second estimate (-mean intercept / slope).
- **Calibrations.** The latest of each kind per station, from the sealed calibration links
  (station.calibration.calibration_status: the older of the latest load-cell zero and inclinometer zero).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections import defaultdict
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from station.calibration import calibration_status
from station.errors import UserFacingError

# --- thresholds of a flag, with their reasoning ---------------------------------------------------
# One vehicle, one load: a trip between two stations of a highway network takes hours; a new load needs a depot.
MATCH_WINDOW_S = 12 * 3600.0
# The report's precision of a weighed axle load is +-0.5% (Table 2, WAXL, a 95% half-width), which the analysis
# assumes; fuel burnt between stations moves a tractor group by < 0.5%. A station whose loads differ from the
# fleet's by more than twice the stated precision is outside what its thresholds assume.
LOAD_SCALE_TOL_REL = 0.01
# A CG-height factor (track width, strip geometry, cell linearity): ZS3's precision is +-10% (Table 2); half of it.
CG_SCALE_TOL_REL = 0.05
# The inclinometer zero accepts 0.05 deg after zeroing and the jacks' level 0.05 deg: beyond their sum the zero
# has drifted (MEASUREMENT-NOTES: 0.2 deg costs several percent on a through-origin fit).
INCLINOMETER_OFFSET_TOL_DEG = 0.1
# A flag needs the deviation to be this many standard errors from the fleet, not only beyond the tolerance.
SIGNIFICANCE_SIGMA = 3.0
# ... and at least this many vehicles shared with other stations (or inspections, for the rest angle).
MIN_EVIDENCE = 3
# A group load that differs by more than this between two stations on one occasion is a changed load (a delivery,
# another trailer under the same tractor plate), not a scale: no scale drifts 10% and passes its zero and span.
LOAD_CHANGED_REL = 0.10
CG_CHANGED_REL = 0.30  # the same for apparent CG heights (a shifted load)
REST_MAX_DEG = 1.0  # static samples above this are not the deck at rest on its stops
TILTED_GROUPS = ("tractor_rear", "trailer")
DEG = math.pi / 180.0


class QualityError(ValueError, UserFacingError):
    """A payload or office database the quality report cannot use; the message says what is wrong."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


# --- one inspection, as the report needs it -------------------------------------------------------
def normalise_plate(plate: Any) -> str | None:
    if not isinstance(plate, str):
        return None
    p = re.sub(r"[\s\-.]", "", plate).upper()
    return p or None


def _time(v: Any) -> datetime | None:
    if not isinstance(v, str) or not v:
        return None
    try:
        t = datetime.fromisoformat(v)
    except ValueError:
        return None
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _finite(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True)
class InspectionSummary:
    """What the quality report uses of one sealed inspection. SI: loads N, heights m, angles deg (as logged)."""

    station_id: str
    seq: int
    inspection_id: int | None
    plate: str | None  # normalised
    closed_at: datetime | None
    outcome: str | None
    loads_n: Mapping[str, float]  # axle group name -> zero-tilt high + low load
    cg_m: Mapping[str, float]  # tilted group -> apparent (rigid-body) CG height
    zs3_m: float | None  # the model-consistent trailer sprung-mass CG height
    threshold_g: float | None
    rest_deg: float | None  # median inclinometer reading of the static samples (deck level at rest)
    rest_samples: int = 0
    intercept_offset_deg: float | None = None  # offset the tilt fits' intercepts imply (mean over groups)

    @classmethod
    def from_payload(cls, payload: Mapping[str, Any]) -> InspectionSummary:
        """From an inspection bundle's parsed payload; QualityError when it is not one."""
        station_id, seq = payload.get("station_id"), payload.get("seq")
        content = payload.get("content")
        where = f"record {station_id}#{seq}"
        if not isinstance(station_id, str) or not isinstance(seq, int) or not isinstance(content, Mapping):
            raise QualityError(f"{where}: not a record bundle (station_id, seq and content expected)")
        insp = content.get("inspection")
        if not isinstance(insp, Mapping):
            raise QualityError(f"{where}: its content has no inspection (is it an inspection link?)")
        loads: dict[str, float] = {}
        names: dict[str, str] = {}
        for g in content.get("groups") or []:
            if not isinstance(g, Mapping):
                continue
            names[str(g.get("id"))] = str(g.get("name"))
            hi, lo = _finite(g.get("zero_high_n")), _finite(g.get("zero_low_n"))
            if hi is not None and lo is not None and hi + lo > 0 and not g.get("skipped_reason"):
                loads[str(g.get("name"))] = hi + lo
        results = content.get("results") or []
        analysis = results[-1].get("analysis") if results and isinstance(results[-1], Mapping) else None
        analysis = analysis if isinstance(analysis, Mapping) else {}
        cg: dict[str, float] = {}
        for c in analysis.get("cg") or []:
            z = _finite(c.get("apparent_z_m")) if isinstance(c, Mapping) else None
            if z is not None and z > 0:
                cg[str(c.get("group"))] = z
        rest = _rest_angles(content.get("sample_rows"))
        return cls(
            station_id=station_id,
            seq=seq,
            inspection_id=insp.get("id") if isinstance(insp.get("id"), int) else None,
            plate=normalise_plate(insp.get("plate")),
            closed_at=_time(insp.get("closed_at")),
            outcome=insp.get("outcome") if isinstance(insp.get("outcome"), str) else None,
            loads_n=loads,
            cg_m=cg,
            zs3_m=_finite(analysis.get("zs3_model_m")),
            threshold_g=_finite(analysis.get("threshold_g")),
            rest_deg=float(np.median(rest)) if rest else None,
            rest_samples=len(rest),
            intercept_offset_deg=intercept_offset_deg(analysis),
        )


def _rest_angles(sample_rows: Any) -> list[float]:
    """theta_deg of the static samples (row[4], direction row[9] == "static") with the deck level at rest."""
    out: list[float] = []
    if not isinstance(sample_rows, Mapping):
        return out
    for rows in sample_rows.values():
        if not isinstance(rows, list):
            continue
        for r in rows:
            if isinstance(r, Sequence) and len(r) >= 10 and r[9] == "static":
                th = _finite(r[4])
                if th is not None and abs(th) <= REST_MAX_DEG:
                    out.append(th)
    return out


def intercept_offset_deg(analysis: Mapping[str, Any]) -> float | None:
    """The inclinometer offset the tilt fits imply, deg: vi fits y = h0 - h/cos(theta_m) on tan(theta_m); with the
    reading theta_m = theta + d, y ~ (Z/T) tan(theta_m) - (Z/T) d, so d = -intercept/slope. A lag shifts the two
    passes' intercepts apart (opposite signs) and cancels in their mean; so does a symmetric friction band."""
    est: list[float] = []
    for fit in analysis.get("tilt_fits") or []:
        if not isinstance(fit, Mapping):
            continue
        by = {p.get("direction"): p for p in fit.get("passes") or [] if isinstance(p, Mapping)}
        u, d = by.get("up"), by.get("down")
        if u is None or d is None:
            continue
        su, sd, bu, bd = (
            _finite(u.get("slope")),
            _finite(d.get("slope")),
            _finite(u.get("intercept")),
            _finite(d.get("intercept")),
        )
        if None in (su, sd, bu, bd) or not (su or 0) + (sd or 0) > 0:
            continue
        assert su is not None and sd is not None and bu is not None and bd is not None
        est.append(-(bu + bd) / (su + sd) / DEG)
    return float(np.mean(est)) if est else None


@dataclass(frozen=True)
class CalibrationEntry:
    """One sealed calibration record (station.log.seal.calibration_json)."""

    station_id: str
    kind: str
    channel: str | None
    value: float | None
    operator: str | None
    recorded_at: datetime

    @classmethod
    def from_payload(cls, payload: Mapping[str, Any]) -> CalibrationEntry:
        c = payload.get("content")
        where = f"record {payload.get('station_id')}#{payload.get('seq')}"
        if not isinstance(c, Mapping) or not isinstance(c.get("kind"), str):
            raise QualityError(f"{where}: not a calibration record")
        at = _time(c.get("recorded_at"))
        if at is None:
            raise QualityError(f"{where}: the calibration has no time (recorded_at)")
        return cls(
            str(payload.get("station_id")), c["kind"], c.get("channel"), _finite(c.get("value")), c.get("operator"), at
        )


# --- statistics -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stat:
    """n, mean and sample standard deviation (None below two values) of a list of differences."""

    n: int
    mean: float | None
    sd: float | None

    @classmethod
    def of(cls, xs: Sequence[float]) -> Stat:
        n = len(xs)
        if n == 0:
            return cls(0, None, None)
        a = np.asarray(xs, dtype=float)
        return cls(n, float(a.mean()), float(a.std(ddof=1)) if n > 1 else None)

    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n, "mean": self.mean, "sd": self.sd}


@dataclass(frozen=True)
class Effect:
    """A station's effect against the fleet (additive, in the fitted quantity's unit) and its standard error."""

    value: float
    se: float  # nan when the fit has no degrees of freedom left
    items: int  # vehicles (occasion x group) it shares with other stations
    stations_compared: int  # stations in its comparison group (sharing vehicles, directly or through others)


def station_effects(obs: Iterable[tuple[str, Hashable, float]]) -> dict[str, Effect]:
    """Least squares y = a[station] + b[item] over observations shared by >= 2 stations, each connected group of
    stations centred on its median station. The vehicle effects b are eliminated (reduced normal equations), so
    the cost is that of an S x S solve whatever the number of vehicles."""
    by_item: dict[Hashable, list[tuple[str, float]]] = defaultdict(list)
    for s, item, y in obs:
        by_item[item].append((s, y))
    items = {k: v for k, v in by_item.items() if len({s for s, _ in v}) >= 2}
    stations = sorted({s for v in items.values() for s, _ in v})
    if len(stations) < 2:
        return {}
    idx = {s: i for i, s in enumerate(stations)}
    n_s = len(stations)
    c_mat = np.zeros((n_s, n_s))
    rhs = np.zeros(n_s)
    parent = list(range(n_s))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    shared = np.zeros(n_s, dtype=int)
    for v in items.values():
        cnt = np.zeros(n_s)
        sums = np.zeros(n_s)
        for s, y in v:
            cnt[idx[s]] += 1
            sums[idx[s]] += y
        n = cnt.sum()
        c_mat += np.diag(cnt) - np.outer(cnt, cnt) / n
        rhs += sums - cnt * sums.sum() / n
        present = np.flatnonzero(cnt)
        shared[present] += 1
        for j in present[1:]:
            parent[root(int(j))] = root(int(present[0]))
    c_pinv = np.linalg.pinv(c_mat)
    a = c_pinv @ rhs  # minimum norm: sums to zero within each connected group
    rss, n_obs = 0.0, 0
    for v in items.values():
        r = np.array([y - a[idx[s]] for s, y in v])
        rss += float(((r - r.mean()) ** 2).sum())
        n_obs += len(v)
    groups: dict[int, list[int]] = defaultdict(list)
    for i in range(n_s):
        groups[root(i)].append(i)
    dof = n_obs - len(items) - (n_s - len(groups))
    sigma2 = rss / dof if dof > 0 else math.nan
    out: dict[str, Effect] = {}
    for members in groups.values():
        vals = a[members]
        order = np.argsort(vals, kind="stable")
        w = np.zeros(n_s)
        k = len(members)
        mids = [order[(k - 1) // 2], order[k // 2]]
        for m in mids:
            w[members[int(m)]] += 0.5
        centre = float(w @ a)
        for i in members:
            e = -w.copy()
            e[i] += 1.0
            var = sigma2 * float(e @ c_pinv @ e)
            out[stations[i]] = Effect(float(a[i] - centre), math.sqrt(max(var, 0.0)), int(shared[i]), k)
    return out


# --- the report -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Occasion:
    """One vehicle (plate) on one trip: its inspections at the stations it crossed."""

    plate: str
    inspections: tuple[InspectionSummary, ...]

    def at(self, station: str) -> list[InspectionSummary]:
        return [i for i in self.inspections if i.station_id == station]


def occasions(inspections: Iterable[InspectionSummary], window_s: float = MATCH_WINDOW_S) -> list[Occasion]:
    """Inspections of one plate within ``window_s`` of the occasion's first; only those seen at >= 2 stations."""
    by_plate: dict[str, list[InspectionSummary]] = defaultdict(list)
    for i in inspections:
        if i.plate is not None and i.closed_at is not None:
            by_plate[i.plate].append(i)
    out: list[Occasion] = []
    for plate, xs in sorted(by_plate.items()):
        xs.sort(key=lambda i: (i.closed_at, i.station_id, i.seq))  # type: ignore[arg-type,return-value]
        current: list[InspectionSummary] = []
        for i in xs:
            assert i.closed_at is not None
            if current and (i.closed_at - current[0].closed_at).total_seconds() > window_s:  # type: ignore[operator]
                out.append(Occasion(plate, tuple(current)))
                current = []
            current.append(i)
        if current:
            out.append(Occasion(plate, tuple(current)))
    return [o for o in out if len({i.station_id for i in o.inspections}) >= 2]


def _mean_of(xs: Iterable[float | None]) -> float | None:
    v = [x for x in xs if x is not None]
    return float(np.mean(v)) if v else None


def _changed(values: Sequence[float], tol: float) -> bool:
    return max(values) > (1.0 + tol) * min(values)


@dataclass(frozen=True)
class PairReport:
    """Two stations on the vehicles they both measured: differences are ``b - a``."""

    a: str
    b: str
    vehicles: int
    load_diff_n: Mapping[str, Stat]  # per axle group
    load_ratio: Mapping[str, Stat]  # per axle group: b / a - 1
    cg_diff_m: Mapping[str, Stat]  # per tilted group: apparent CG height
    zs3_diff_m: Stat
    threshold_diff_g: Stat
    excluded: int = 0  # group loads left out as a changed load (LOAD_CHANGED_REL)

    def to_dict(self) -> dict[str, Any]:
        return {
            "stations": [self.a, self.b],
            "vehicles": self.vehicles,
            "load_diff_n": {k: v.to_dict() for k, v in self.load_diff_n.items()},
            "load_ratio_minus_1": {k: v.to_dict() for k, v in self.load_ratio.items()},
            "cg_diff_m": {k: v.to_dict() for k, v in self.cg_diff_m.items()},
            "zs3_diff_m": self.zs3_diff_m.to_dict(),
            "threshold_diff_g": self.threshold_diff_g.to_dict(),
            "excluded_changed_loads": self.excluded,
        }


def pair_reports(occs: Sequence[Occasion]) -> list[PairReport]:
    """Per pair of stations (sorted ids): the differences over the occasions both measured (a station's repeated
    inspections on one occasion are averaged)."""
    acc: dict[tuple[str, str], dict[str, Any]] = {}
    for o in occs:
        st = sorted({i.station_id for i in o.inspections})
        for ai, a in enumerate(st):
            for b in st[ai + 1 :]:
                d = acc.setdefault(
                    (a, b),
                    {
                        "n": 0,
                        "ld": defaultdict(list),
                        "lr": defaultdict(list),
                        "cg": defaultdict(list),
                        "zs3": [],
                        "thr": [],
                        "excluded": 0,
                    },
                )
                d["n"] += 1
                ia, ib = o.at(a), o.at(b)
                for g in sorted(set().union(*(i.loads_n for i in ia)) & set().union(*(i.loads_n for i in ib))):
                    wa = _mean_of(i.loads_n.get(g) for i in ia)
                    wb = _mean_of(i.loads_n.get(g) for i in ib)
                    assert wa is not None and wb is not None
                    if _changed([wa, wb], LOAD_CHANGED_REL):
                        d["excluded"] += 1
                        continue
                    d["ld"][g].append(wb - wa)
                    d["lr"][g].append(wb / wa - 1.0)
                for g in sorted(set().union(*(i.cg_m for i in ia)) & set().union(*(i.cg_m for i in ib))):
                    za, zb = _mean_of(i.cg_m.get(g) for i in ia), _mean_of(i.cg_m.get(g) for i in ib)
                    assert za is not None and zb is not None
                    d["cg"][g].append(zb - za)
                for key, attr in (("zs3", "zs3_m"), ("thr", "threshold_g")):
                    xa, xb = _mean_of(getattr(i, attr) for i in ia), _mean_of(getattr(i, attr) for i in ib)
                    if xa is not None and xb is not None:
                        d[key].append(xb - xa)
    return [
        PairReport(
            a,
            b,
            d["n"],
            {g: Stat.of(v) for g, v in sorted(d["ld"].items())},
            {g: Stat.of(v) for g, v in sorted(d["lr"].items())},
            {g: Stat.of(v) for g, v in sorted(d["cg"].items())},
            Stat.of(d["zs3"]),
            Stat.of(d["thr"]),
            d["excluded"],
        )
        for (a, b), d in sorted(acc.items())
    ]


@dataclass(frozen=True)
class Drift:
    """A station's factor against the fleet: ``factor`` (its values / the fleet's for the same vehicles) or, for the
    inclinometer, ``offset_deg``; with the evidence and whether it is flagged."""

    quantity: str  # "load_scale" | "cg_scale" | "inclinometer_rest" | "inclinometer_intercept"
    value: float  # factor (scales) or deg (inclinometer)
    se: float
    n: int
    flagged: bool
    evidence: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "quantity": self.quantity,
            "value": self.value,
            "se": None if not math.isfinite(self.se) else self.se,
            "n": self.n,
            "flagged": self.flagged,
            "evidence": self.evidence,
        }


@dataclass(frozen=True)
class StationQuality:
    station_id: str
    inspections: int
    shared_vehicles: int
    drift: tuple[Drift, ...]
    calibrations: Mapping[str, datetime | None]  # kind -> latest
    last_calibrated: datetime | None  # older of the latest load-cell zero and inclinometer zero

    @property
    def flags(self) -> list[Drift]:
        return [d for d in self.drift if d.flagged]

    def to_dict(self) -> dict[str, Any]:
        return {
            "station_id": self.station_id,
            "inspections": self.inspections,
            "shared_vehicles": self.shared_vehicles,
            "drift": [d.to_dict() for d in self.drift],
            "flagged": bool(self.flags),
            "calibrations": {k: None if t is None else t.isoformat() for k, t in self.calibrations.items()},
            "last_calibrated": None if self.last_calibrated is None else self.last_calibrated.isoformat(),
        }


@dataclass(frozen=True)
class QualityReport:
    stations: tuple[StationQuality, ...]
    pairs: tuple[PairReport, ...]
    occasions: int
    notes: tuple[str, ...] = ()
    thresholds: Mapping[str, float] = field(
        default_factory=lambda: {
            "match_window_s": MATCH_WINDOW_S,
            "load_scale_tol_rel": LOAD_SCALE_TOL_REL,
            "cg_scale_tol_rel": CG_SCALE_TOL_REL,
            "inclinometer_offset_tol_deg": INCLINOMETER_OFFSET_TOL_DEG,
            "significance_sigma": SIGNIFICANCE_SIGMA,
            "min_evidence": MIN_EVIDENCE,
            "load_changed_rel": LOAD_CHANGED_REL,
        }
    )

    @property
    def flagged(self) -> list[str]:
        return [s.station_id for s in self.stations if s.flags]

    def station(self, sid: str) -> StationQuality:
        return next(s for s in self.stations if s.station_id == sid)

    def pair(self, a: str, b: str) -> PairReport:
        a, b = sorted((a, b))
        return next(p for p in self.pairs if (p.a, p.b) == (a, b))

    def to_dict(self) -> dict[str, Any]:
        return {
            "occasions": self.occasions,
            "flagged": self.flagged,
            "stations": [s.to_dict() for s in self.stations],
            "pairs": [p.to_dict() for p in self.pairs],
            "thresholds": dict(self.thresholds),
            "notes": list(self.notes),
        }


def _scale_drift(quantity: str, eff: Effect | None, tol: float, what: str) -> Drift | None:
    if eff is None:
        return None
    factor = math.exp(eff.value)
    se = factor * eff.se  # of the factor, from the log's
    significant = math.isfinite(eff.se) and (eff.se == 0.0 or abs(eff.value) > SIGNIFICANCE_SIGMA * eff.se)
    flagged = eff.items >= MIN_EVIDENCE and abs(factor - 1.0) > tol and significant
    sig = "" if not math.isfinite(eff.se) else f" +- {se:.4f}"
    text = (
        f"{what} x{factor:.4f}{sig} (1 sigma) against the fleet over {eff.items} shared vehicle group(s), "
        f"tolerance {tol:.1%}"
    )
    if eff.stations_compared == 2:
        text += "; only two stations share these vehicles: one of the pair drifted, the report cannot tell which"
    if eff.items < MIN_EVIDENCE:
        text += f"; too few shared vehicles to flag (need {MIN_EVIDENCE})"
    elif abs(factor - 1.0) > tol and not significant:
        text += (
            f"; within {SIGNIFICANCE_SIGMA:g} sigma of the fleet: not flagged"
            if math.isfinite(eff.se)
            else "; no spread can be estimated from these vehicles: not flagged"
        )
    return Drift(quantity, factor, se, eff.items, flagged, text)


def _offset_drift(quantity: str, values: Sequence[float], fleet: float | None, absolute: bool) -> Drift | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    med = float(np.median(a))
    se = 1.2533 * float(a.std(ddof=1)) / math.sqrt(len(a)) if len(a) > 1 else math.nan  # of a median
    ref = 0.0 if absolute else (fleet if fleet is not None else med)
    dev = med - ref
    significant = math.isfinite(se) and (se == 0.0 or abs(dev) > SIGNIFICANCE_SIGMA * se)
    flagged = len(a) >= MIN_EVIDENCE and abs(dev) > INCLINOMETER_OFFSET_TOL_DEG and significant
    if absolute:
        text = (
            f"inclinometer reads {med:+.3f} deg (median of {len(a)} inspections' static samples) with the deck level "
            f"at rest; fleet median {_f(fleet, '+.3f')} deg"
        )
    else:
        text = (
            f"tilt-fit intercepts imply an inclinometer offset of {med:+.3f} deg (median of {len(a)} inspections), "
            f"fleet median {ref:+.3f} deg"
        )
    text += f"; tolerance {INCLINOMETER_OFFSET_TOL_DEG:g} deg"
    if len(a) < MIN_EVIDENCE:
        text += f"; too few inspections to flag (need {MIN_EVIDENCE})"
    return Drift(quantity, med, se, len(a), flagged, text)


def quality_report(
    inspections: Iterable[InspectionSummary],
    calibrations: Iterable[CalibrationEntry] = (),
    *,
    window_s: float = MATCH_WINDOW_S,
    now: datetime | None = None,
    notes: Sequence[str] = (),
) -> QualityReport:
    """The fleet's quality report from its inspections and calibration records."""
    insp = list(inspections)
    cals = list(calibrations)
    occs = occasions(insp, window_s)
    note_list = list(notes)
    load_obs: list[tuple[str, Hashable, float]] = []
    cg_obs: list[tuple[str, Hashable, float]] = []
    changed = 0
    for k, o in enumerate(occs):
        groups = set().union(*(i.loads_n for i in o.inspections))
        for g in sorted(groups):
            vals = [(i.station_id, i.loads_n[g]) for i in o.inspections if g in i.loads_n]
            if len({s for s, _ in vals}) < 2:
                continue
            if _changed([w for _, w in vals], LOAD_CHANGED_REL):
                changed += 1
                continue
            load_obs += [(s, (k, g), math.log(w)) for s, w in vals]
        for g in TILTED_GROUPS:
            vals = [(i.station_id, i.cg_m[g]) for i in o.inspections if g in i.cg_m]
            if len({s for s, _ in vals}) >= 2 and not _changed([z for _, z in vals], CG_CHANGED_REL):
                cg_obs += [(s, (k, g), math.log(z)) for s, z in vals]
    if changed:
        note_list.append(
            f"{changed} vehicle group load(s) left out of the drift fit: they differ by more than "
            f"{LOAD_CHANGED_REL:.0%} between stations (a changed load or another trailer under the same plate)"
        )
    load_eff = station_effects(load_obs)
    cg_eff = station_effects(cg_obs)
    by_station: dict[str, list[InspectionSummary]] = defaultdict(list)
    for i in insp:
        by_station[i.station_id].append(i)
    cal_by: dict[str, list[CalibrationEntry]] = defaultdict(list)
    for c in cals:
        cal_by[c.station_id].append(c)
    rest = {s: [i.rest_deg for i in xs if i.rest_deg is not None] for s, xs in by_station.items()}
    icpt = {
        s: [i.intercept_offset_deg for i in xs if i.intercept_offset_deg is not None] for s, xs in by_station.items()
    }
    fleet_rest = _median_of_medians(rest)
    fleet_icpt = _median_of_medians(icpt)
    shared: dict[str, set[int]] = defaultdict(set)
    for k, o in enumerate(occs):
        for i in o.inspections:
            shared[i.station_id].add(k)
    now = now or datetime.now(UTC)
    stations = []
    for sid in sorted(set(by_station) | set(cal_by)):
        drift = [
            _scale_drift("load_scale", load_eff.get(sid), LOAD_SCALE_TOL_REL, "loads"),
            _scale_drift("cg_scale", cg_eff.get(sid), CG_SCALE_TOL_REL, "apparent CG heights"),
            _offset_drift("inclinometer_rest", rest.get(sid, []), fleet_rest, absolute=True),
            _offset_drift("inclinometer_intercept", icpt.get(sid, []), fleet_icpt, absolute=False),
        ]
        status = calibration_status(_CalibrationSource(cal_by), sid, 30.0, "warn", now)
        stations.append(
            StationQuality(
                sid,
                len(by_station.get(sid, [])),
                len(shared.get(sid, set())),
                tuple(d for d in drift if d is not None),
                dict(status.latest),
                status.last_calibrated,
            )
        )
    return QualityReport(tuple(stations), tuple(pair_reports(occs)), len(occs), tuple(note_list))


def _median_of_medians(values: Mapping[str, list[float]]) -> float | None:
    meds = [float(np.median(v)) for v in values.values() if v]
    return float(np.median(meds)) if meds else None


class _CalibrationSource:
    """station.calibration.calibration_status reads ``repo.calibrations(station_id)``: the office's records."""

    def __init__(self, by_station: Mapping[str, list[CalibrationEntry]]):
        self.by_station = by_station

    def calibrations(self, station_id: str) -> list[dict[str, Any]]:
        return [{"kind": c.kind, "recorded_at": c.recorded_at.isoformat()} for c in self.by_station.get(station_id, [])]


# --- text -----------------------------------------------------------------------------------------
def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def render_text(r: QualityReport) -> str:
    lines = [f"Cross-station quality: {len(r.stations)} station(s), {r.occasions} vehicle(s) seen at two or more"]
    lines.append("")
    lines.append("Station pairs (second minus first; loads kN, heights m, thresholds g: n / mean / sd)")
    if not r.pairs:
        lines.append("  no vehicle (plate) was measured at two stations within the matching window")
    for p in r.pairs:
        lines.append(f"  {p.a} vs {p.b}: {p.vehicles} vehicle(s)")
        for g, s in p.load_diff_n.items():
            rr = p.load_ratio[g]
            lines.append(
                f"    load {g:<13} {s.n:>4}  {_f(s.mean and s.mean / 1e3, '+8.2f')}  {_f(s.sd and s.sd / 1e3, '7.2f')}"
                f"  ({_f(rr.mean and 100 * rr.mean, '+.2f')}% sd {_f(rr.sd and 100 * rr.sd, '.2f')}%)"
            )
        for g, s in p.cg_diff_m.items():
            lines.append(f"    CG   {g:<13} {s.n:>4}  {_f(s.mean, '+8.3f')}  {_f(s.sd, '7.3f')}")
        for name, s, fmt in (("ZS3", p.zs3_diff_m, "+8.3f"), ("threshold", p.threshold_diff_g, "+8.3f")):
            if s.n:
                lines.append(f"    {name:<18} {s.n:>4}  {_f(s.mean, fmt)}  {_f(s.sd, '7.3f')}")
        if p.excluded:
            lines.append(f"    ({p.excluded} group load(s) left out: changed by more than {LOAD_CHANGED_REL:.0%})")
    lines.append("")
    lines.append("Stations")
    for st in r.stations:
        last = "never" if st.last_calibrated is None else st.last_calibrated.strftime("%Y-%m-%d %H:%M UTC")
        kinds = ", ".join(f"{k} {'never' if t is None else t.strftime('%Y-%m-%d')}" for k, t in st.calibrations.items())
        mark = "FLAGGED" if st.flags else "ok"
        lines.append(
            f"  {st.station_id}: {mark}; {st.inspections} inspection(s), {st.shared_vehicles} shared vehicle(s)"
        )
        lines.append(f"    last calibration {last} ({kinds})")
        for d in st.drift:
            lines.append(f"    {'FLAG ' if d.flagged else ''}{d.evidence}")
    for n in r.notes:
        lines.append(f"note: {n}")
    return "\n".join(lines) + "\n"


# --- the office database --------------------------------------------------------------------------
def load_from_office(
    url: str, *, since: datetime | None = None
) -> tuple[list[InspectionSummary], list[CalibrationEntry], list[str]]:
    """Read the office's inspection and calibration records (payloads streamed, one at a time); a payload that
    cannot be used is a note, not an error."""
    from sqlalchemy import select
    from sqlalchemy.exc import DBAPIError

    from station.office.db import check_office, make_office_engine, unreachable
    from station.office.models import OfficeRecord

    engine = make_office_engine(url)  # OfficeError (a message, no traceback) for a bad URL or server
    insp: list[InspectionSummary] = []
    cals: list[CalibrationEntry] = []
    notes: list[str] = []
    try:
        check_office(engine)
        with engine.connect() as conn:
            stmt = (
                select(OfficeRecord.station_id, OfficeRecord.seq, OfficeRecord.kind, OfficeRecord.payload)
                .where(OfficeRecord.kind.in_(("inspection", "calibration")))
                .order_by(OfficeRecord.station_id, OfficeRecord.seq)
                .execution_options(yield_per=200)
            )
            if since is not None:
                stmt = stmt.where(OfficeRecord.sealed_at >= since)
            for sid, seq, kind, payload in conn.execute(stmt):
                try:
                    doc = json.loads(bytes(payload))
                    if kind == "inspection":
                        insp.append(InspectionSummary.from_payload(doc))
                    else:
                        cals.append(CalibrationEntry.from_payload(doc))
                except (ValueError, TypeError, AttributeError) as exc:
                    notes.append(f"record {sid}#{seq} ({kind}) left out: {getattr(exc, 'user_message', exc)}")
    except DBAPIError as exc:
        raise unreachable(engine, exc) from None
    finally:
        engine.dispose()
    return insp, cals, notes


# --- `station office quality` ---------------------------------------------------------------------
HELP = "cross-station quality: same vehicle at two stations, drifting scales and inclinometers, calibrations"


def add_arguments(p: argparse.ArgumentParser) -> None:
    if not any("--office" in a.option_strings for a in p._actions):
        p.add_argument("--office", required=True, help="the office database (postgresql+psycopg://...)")
    p.add_argument("--json", action="store_true", help="the report as JSON")
    p.add_argument("--since", help="only records sealed on or after this date (YYYY-MM-DD, UTC)")
    p.add_argument(
        "--window-h",
        type=float,
        default=MATCH_WINDOW_S / 3600.0,
        help=f"one vehicle, one load: same plate within this many hours (default {MATCH_WINDOW_S / 3600:g})",
    )


def run_cli(args: argparse.Namespace) -> int:
    since = None
    if getattr(args, "since", None):
        since = _time(args.since)
        if since is None:
            raise QualityError(f"--since {args.since!r}: give a date as YYYY-MM-DD")
    window_h = float(getattr(args, "window_h", MATCH_WINDOW_S / 3600.0))
    if not (math.isfinite(window_h) and window_h > 0):
        raise QualityError(f"--window-h {window_h:g}: give a positive number of hours")
    insp, cals, notes = load_from_office(args.office, since=since)
    report = quality_report(insp, cals, window_s=window_h * 3600.0, notes=notes)
    if getattr(args, "json", False):
        json.dump(report.to_dict(), sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(render_text(report))
    return 1 if report.flagged else 0
