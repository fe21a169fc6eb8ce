"""Full roll-model vehicle from the station's measurements and the operator's entries (report section 3).

Every value carries its source ("measured", "operator", "catalogue", "default"), its relative precision
(Table 2 by default, see model/precision.py) and the report section of its rule. SI throughout.

Mass split (section 3.3): the tractor rear group carries the tractor rear sprung mass WS2, its unsprung
mass WU2 and the fifth-wheel load W5; the trailer group carries WU3 and the rest of the trailer, so

    WS3 = (WAXL2 - WU2 - WS2) + (WAXL3 - WU3),     W5 = WAXL2 - WU2 - WS2,

which reproduces Test #2 of Table B2 exactly (36000 - 5000 - 2500 + 36000 - 3200 = 61300 lb).

ZS3 for now: the trailer group's apparent (rigid) CG height Z_app with the trailer axles removed,
ZS3 = (Z_app WAXL3 - R3 WU3) / (WAXL3 - WU3); pass ``ZS3_m`` to override (the model-consistent inversion).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from .entry_ranges import SPRING_SPACING_M, TRACTOR_WHEELBASE_M
from .inputs import UserInputError
from .precision import Precision, load_precisions
from .recording import GroupRecord, OperatorEntries, entries_from_mapping
from .suspensions import (
    SuspensionCatalog,
    SuspensionError,
    default_spring_spacing_m,
    default_suspension_catalog,
    front_spring_table,
    leaf_spring_table,
    validated_table,
)
from .tyres import TyreCatalog, TyreError, TyreProperties, default_tyre_catalog, lookup_tyre
from .units import DEG, G0, IN_TO_M, LB_TO_KG, LBF_IN_TO_N_M
from .vehicle import DESCRIPTIONS, SpringTable, Vehicle, VehicleError

log = logging.getLogger(__name__)

SOURCES = ("measured", "operator", "catalogue", "default")
TRACTOR_REAR_SPRUNG_KG = {"small": 2000.0 * LB_TO_KG, "large": 2500.0 * LB_TO_KG}  # Table B2 Tests #1 / #2
_ROLL = LBF_IN_TO_N_M / DEG
# section 3.9: typical constants, Table B2 Test #2 values (SI)
TYPICAL_CONSTANTS: dict[str, float] = {
    "ZS1": 45.0 * IN_TO_M,
    "ZS2": 45.0 * IN_TO_M,
    "Z5": 46.0 * IN_TO_M,
    "ZFR": 35.0 * IN_TO_M,
    "KRS1": 0.0,
    "KFR": 10000.0 * _ROLL,
    "COULFR": 11000.0 * LBF_IN_TO_N_M,
    "M5": 1.0e6 * _ROLL,
    "FWR": 10.0 * IN_TO_M,
    "LASH5": 1.5 * DEG,
}
_POSITION = {"front": "steer", "tractor_rear": "drive", "trailer": "trailer"}
_AXLE = {"front": 1, "tractor_rear": 2, "trailer": 3}


class EstimationError(UserInputError):
    """The entries cannot give a vehicle; the message names what is wrong or missing and what to enter."""

    def __init__(self, message: str, parameter: str | None = None):
        super().__init__(message)
        self.parameter = parameter


@dataclass(frozen=True)
class ParameterEstimate:
    """One model input with its provenance. value in SI (or a SpringTable for spring1..spring3)."""

    name: str
    value: float | SpringTable
    unit: str
    source: str  # one of SOURCES
    precision_rel: float
    section: str  # report section of the rule, e.g. "3.6"
    rule: str
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        v: Any = self.value
        if isinstance(v, SpringTable):
            v = {"deflection_m": list(v.deflection), "force_n": list(v.force)}
        return {
            "name": self.name,
            "value": v,
            "unit": self.unit,
            "source": self.source,
            "precision_rel": self.precision_rel,
            "section": self.section,
            "rule": self.rule,
            "note": self.note,
        }


@dataclass(frozen=True)
class EstimatedVehicle:
    vehicle: Vehicle
    parameters: dict[str, ParameterEstimate]
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return {"parameters": {k: p.to_dict() for k, p in self.parameters.items()}, "notes": list(self.notes)}


class _Builder:
    def __init__(self, precisions: Mapping[str, Precision]):
        self.prec = precisions
        self.params: dict[str, ParameterEstimate] = {}
        self.notes: list[str] = []

    def put(
        self,
        name: str,
        value: float | SpringTable,
        unit: str,
        source: str,
        section: str,
        rule: str,
        prec_key: str | None = None,
        note: str = "",
        precision_rel: float | None = None,
    ) -> float:
        p = precision_rel if precision_rel is not None else self.prec[prec_key or name].rel
        self.params[name] = ParameterEstimate(name, value, unit, source, p, section, rule, note)
        return value if isinstance(value, float) else math.nan


# Typical tractor: kingpin a little ahead of the rear tandem's centre, on a 4.3 m wheelbase (front axle to the
# tandem's centre). 95% half-widths: the setting ranges from over the centre to about twice the typical offset.
FIFTH_WHEEL_AHEAD_TYPICAL_M = 0.3
FIFTH_WHEEL_AHEAD_PREC_M = 0.3
FIFTH_WHEEL_AHEAD_TAPED_PREC_M = 0.05
WHEELBASE_TYPICAL_M = 4.3
WHEELBASE_PREC_M = 0.8
WHEELBASE_TAPED_PREC_M = 0.05


KNOWN_VALUE_PRECISION_REL = 0.02  # a value a supervisor enters from a data sheet or a measurement, unless stated


def measured_wheelbase(front: GroupRecord, rear: GroupRecord) -> tuple[float, float] | None:
    """Tractor wheelbase (front group's centre to the rear group's centre, m) and its 95% half-width (m) as the
    switch strip measured it (``AxleGeometry.behind_front_m``), or None where any axle's position is not measured
    (the vehicle stopped or changed speed between the crossings, or a recording made before it was kept)."""
    axles = (*front.axles, *rear.axles)
    if any(a.behind_front_m is None or a.behind_front_precision_m is None for a in axles):
        return None
    pos = [float(a.behind_front_m) for a in axles]  # type: ignore[arg-type]
    prec = [float(a.behind_front_precision_m) for a in axles]  # type: ignore[arg-type]
    nf = len(front.axles)
    L = _mean(pos[nf:]) - _mean(pos[:nf])
    # the positions share the speed's (contact length's) error: their precisions add, not in quadrature
    return L, _mean(prec[nf:]) + _mean(prec[:nf])


def _wheelbase(entries: OperatorEntries, measured: tuple[float, float] | None, b: _Builder) -> tuple[float, float]:
    """Tractor wheelbase (m) and its 95% half-width (m): entered (taped), else measured by the strip, else typical
    (with a note). Puts it as parameter ``tractor_wheelbase`` (its precision goes into WS3 through the
    fifth-wheel share)."""
    if entries.tractor_wheelbase_m is not None:
        L, prec, src, rule = entries.tractor_wheelbase_m, WHEELBASE_TAPED_PREC_M, "operator", "entered (taped)"
    elif measured is not None and TRACTOR_WHEELBASE_M.lo <= measured[0] <= TRACTOR_WHEELBASE_M.hi:
        L, prec = measured
        src, rule = "measured", f"switch strip crossings (and the pads across a stop), +/-{prec:.2f} m"
    else:
        why = (
            "the vehicle stopped or changed speed between the front and drive axles crossing the strip and the"
            " pads could not place them, or the recording does not hold the axles' positions"
            if measured is None
            else f"the strip's {measured[0]:.2f} m is outside {TRACTOR_WHEELBASE_M.text}"
        )
        L, prec, src = WHEELBASE_TYPICAL_M, WHEELBASE_PREC_M, "default"
        rule = f"typical {L:.1f} +/- {prec:.1f} m"
        b.notes.append(
            f"tractor wheelbase not measured ({why}): the typical {L:.1f} +/- {prec:.1f} m splits the fifth-wheel "
            "load; enter it (tractor_wheelbase_m: from the front axle, the steer group's centre with twin steer, to"
            " the drive group's centre) to narrow the interval"
        )
    b.put("tractor_wheelbase", float(L), "m", src, "3.3", rule, precision_rel=prec / L)
    return float(L), float(prec)


def _fifth_wheel_rear_share(
    entries: OperatorEntries, b: _Builder, measured_wheelbase_m: tuple[float, float] | None = None
) -> float:
    """Share of the fifth-wheel load the tractor rear group carries (statics of the tractor frame: the rest goes
    forward to the front axle, WFR = W5 e / L), from the kingpin's offset e ahead of the rear group's centre and the
    wheelbase L (entered, else measured by the strip with its precision, else typical). Puts it, with its relative
    precision, as parameter ``fifth_wheel_rear_share``."""
    e = entries.fifth_wheel_ahead_m
    e_prec = FIFTH_WHEEL_AHEAD_TAPED_PREC_M if e is not None else FIFTH_WHEEL_AHEAD_PREC_M
    L, L_prec = _wheelbase(entries, measured_wheelbase_m, b)
    e_src = "operator" if e is not None else "default"
    e = FIFTH_WHEEL_AHEAD_TYPICAL_M if e is None else e
    if not 0 <= e < 0.5 * L:
        raise EstimationError(
            f"the fifth wheel {e:.2f} m ahead of the rear group's centre on a {L:.2f} m wheelbase is not a"
            " tractor-semitrailer coupling: check the fifth-wheel offset and the wheelbase entries",
            "WS3",
        )
    share = 1.0 - e / L
    # 95% half-width of the share from both entries (independent)
    half = math.hypot(e_prec / L, e * L_prec / L**2) / share
    b.put(
        "fifth_wheel_rear_share",
        share,
        "-",
        e_src,
        "3.3",
        f"1 - e/L with e = {e:.2f} m (kingpin ahead of the rear group's centre) and L = {L:.2f} m (wheelbase)",
        precision_rel=half,
    )
    return share


def _group(groups: Sequence[GroupRecord], name: str, what: str) -> GroupRecord:
    for g in groups:
        if g.name == name:
            return g
    raise EstimationError(f"no {name.replace('_', ' ')} group was weighed: {what}", name)


def _tyre(entries: OperatorEntries, group: str, cat: TyreCatalog, b: _Builder) -> TyreProperties:
    code = entries.tyres.get(group)
    if not code:
        drive = entries.tyres.get("tractor_rear")
        if not drive:
            raise EstimationError(
                "tyre size of the tractor drive axle is missing: read it from the sidewall (e.g. 11R22.5) and "
                "enter it (the other axles default to it)",
                "tyres",
            )
        b.notes.append(f"{group} tyres not entered: taken identical to the drive axle ({drive}), section 3.7")
        code = drive
    try:
        return lookup_tyre(code, cat)
    except TyreError as exc:
        raise EstimationError(f"{group.replace('_', ' ')} tyres: {exc.user_message}", "tyres") from None


def _mean(xs: Sequence[float]) -> float:
    return sum(xs) / len(xs)


def estimate_vehicle(
    groups: Sequence[GroupRecord],
    entries: OperatorEntries,
    apparent_cg_m: Mapping[str, float] | None = None,
    *,
    ZS3_m: float | None = None,
    ZS2_m: float | None = None,
    precisions: Mapping[str, Precision] | None = None,
    tyre_catalog: TyreCatalog | None = None,
    suspension_catalog: SuspensionCatalog | None = None,
    title: str = "estimated vehicle",
) -> EstimatedVehicle:
    """Build the Vehicle by the rules of section 3.

    groups: the weighed groups (front, tractor_rear, trailer) with zero-tilt loads (N) and axle geometry;
    apparent_cg_m: apparent (rigid) CG height of tilted groups by group name, m; ZS3_m / ZS2_m: explicit
    sprung-mass CG heights (m) that override the rules. Raises EstimationError naming what to enter.
    """
    # the entries' types and ranges, whoever built them (reader, console, scenario): never a TypeError below
    entries = entries_from_mapping(asdict(entries), "operator entries", EstimationError)
    b = _Builder(precisions or load_precisions())
    tcat = tyre_catalog or default_tyre_catalog()
    scat = suspension_catalog or default_suspension_catalog()
    apparent = dict(apparent_cg_m or {})
    need = "drive the vehicle over the scale again"
    gs = {n: _group(groups, n, need) for n in ("front", "tractor_rear", "trailer")}
    v: dict[str, Any] = {"title": title}

    # 3.2 axle loads from H0 + L0
    for name, g in gs.items():
        i = _AXLE[name]
        if not (g.zero_high_n > 0 and g.zero_low_n > 0):
            raise EstimationError(
                f"{name.replace('_', ' ')} group: zero-tilt loads must both be positive (high {g.zero_high_n:g} N, "
                f"low {g.zero_low_n:g} N); check that the group stood on both pads",
                f"WAXL{i}",
            )
        v[f"WAXL{i}"] = b.put(f"WAXL{i}", g.load_n / G0, "kg", "measured", "3.2", "H0 + L0 at zero tilt")
    v["NA2"] = len(gs["tractor_rear"].axles)
    v["NA3"] = len(gs["trailer"].axles)
    b.put("NA2", float(v["NA2"]), "-", "measured", "3.4", "axles counted on the switch strip", precision_rel=0.0)
    b.put("NA3", float(v["NA3"]), "-", "measured", "3.4", "axles counted on the switch strip", precision_rel=0.0)

    # 3.7 tyres
    tyres = {n: _tyre(entries, n, tcat, b) for n in gs}
    for name, t in tyres.items():
        i = _AXLE[name]
        key = "tyre" if t.precision_rel <= b.prec["tyre"].rel else "tyre_unknown"
        src = "catalogue"
        for sym, val, unit in (
            (f"KT{i}1", t.kt_n_per_m, "N/m"),
            (f"KYT{i}", t.kyt_n_per_m, "N/m"),
            (f"KOVT{i}", t.kovt_nm_per_rad, "N.m/rad"),
        ):
            v[sym] = b.put(sym, val, unit, src, "3.7", f"tyre {t.code}: {t.source}", key, t.note)
        if t.note:
            b.notes.append(t.note)

    # 3.3 unsprung masses, tractor rear sprung mass, trailer sprung mass
    for name, g in gs.items():
        i = _AXLE[name]
        t = tyres[name]
        pos = _POSITION[name]
        if pos not in t.axle_mass_kg:
            raise EstimationError(
                f"tyre {t.code} has no typical {pos} axle mass in the catalogue: add axle_mass_kg.{pos} to its entry",
                f"WU{i}",
            )
        wu = len(g.axles) * t.axle_mass_kg[pos]
        if wu >= v[f"WAXL{i}"]:
            raise EstimationError(
                f"{name.replace('_', ' ')} group: the typical unsprung mass {wu:.0f} kg ({len(g.axles)} x {pos} axle "
                f"with {t.code}) is not below the measured load {v[f'WAXL{i}']:.0f} kg; check the axle count, "
                "the tyre size and the load-cell zero",
                f"WU{i}",
            )
        v[f"WU{i}"] = b.put(
            f"WU{i}", wu, "kg", "catalogue", "3.3", f"{len(g.axles)} x typical {pos} axle mass for {t.code}"
        )
    size = entries.tractor_size
    if size not in TRACTOR_REAR_SPRUNG_KG:
        raise EstimationError(f"tractor size must be 'small' or 'large', got {size!r}", "WS2")
    v["WS2"] = b.put("WS2", TRACTOR_REAR_SPRUNG_KG[size], "kg", "default", "3.3", f"constant for a {size} tractor")
    rear_share = _fifth_wheel_rear_share(entries, b, measured_wheelbase(gs["front"], gs["tractor_rear"]))
    w5 = (v["WAXL2"] - v["WU2"] - v["WS2"]) / rear_share
    if w5 <= 0:
        raise EstimationError(
            f"the tractor rear group load {v['WAXL2']:.0f} kg leaves no fifth-wheel load after its unsprung "
            f"({v['WU2']:.0f} kg) and sprung ({v['WS2']:.0f} kg) masses: is a trailer coupled? Check the "
            "tractor size entry and the rear axle count",
            "WS3",
        )
    ws3 = w5 + v["WAXL3"] - v["WU3"]
    # the fifth-wheel position's uncertainty moves W5, so WS3, with everything derived from it (WFR, WS1)
    share_sigma_rel = b.params["fifth_wheel_rear_share"].precision_rel
    ws3_prec = math.hypot(b.prec["WS3"].rel, w5 * share_sigma_rel / ws3)
    v["WS3"] = b.put(
        "WS3",
        ws3,
        "kg",
        "measured",
        "3.3",
        "(WAXL2 - WU2 - WS2) / (share of the fifth-wheel load on the rear group) + WAXL3 - WU3",
        precision_rel=ws3_prec,
    )

    # 3.4 track and dual spacing from the strip (mean over the group's axles)
    for name, g in gs.items():
        i = _AXLE[name]
        v[f"T{i}"] = b.put(
            f"T{i}", _mean([a.inner_half_track_m for a in g.axles]), "m", "measured", "3.4", "switch strip"
        )
        v[f"A{i}"] = b.put(f"A{i}", _mean([a.dual_spacing_m for a in g.axles]), "m", "measured", "3.4", "switch strip")

    # 3.6 roll centres, 3.9 axle CG heights from tyre diameter
    for name in gs:
        i = _AXLE[name]
        d = tyres[name].diameter_m
        frac = 0.5 if name == "front" else 0.75
        v[f"HR{i}"] = b.put(
            f"HR{i}", frac * d, "m", "catalogue", "3.6", f"{frac:.0%} of tyre diameter {d:.3f} m ({tyres[name].code})"
        )
        v[f"R{i}"] = b.put(f"R{i}", d / 2.0, "m", "catalogue", "3.9", "axle CG height = tyre radius", "R")

    # 3.8 springs, 3.5 spacings, 3.9 auxiliary roll stiffness
    cap = entries.front_axle_capacity_kg
    if cap is None:
        raise EstimationError(
            "front axle suspension capacity is missing: enter it (kg) from the axle plate; the front spring is "
            "taken linear with 10 cm deflection at that load (section 3.8)",
            "spring1",
        )
    try:
        v["spring1"] = front_spring_table(float(cap))
    except SuspensionError as exc:
        raise EstimationError(f"front axle: {exc.user_message}", "spring1") from None
    b.put("spring1", v["spring1"], "m,N", "operator", "3.8", f"linear, 10 cm at the capacity {cap:g} kg")
    _spacing(b, v, entries, "front", "steel", 1)
    v["KRS1"] = b.put("KRS1", TYPICAL_CONSTANTS["KRS1"], "N.m/rad", "default", "3.9", "typical constant", "constant")

    for name in ("tractor_rear", "trailer"):
        i = _AXLE[name]
        na = v[f"NA{i}"]
        sprung_per_spring = (v[f"WAXL{i}"] - v[f"WU{i}"]) * G0 / 2.0 / na
        kind, krs_axle, krs_src = "steel", 0.0, "default"
        curve = entries.spring_curves.get(name)
        leaf = entries.leaf_springs.get(name)
        sid = entries.suspensions.get(name)
        label = name.replace("_", " ")
        if curve is not None:
            try:
                table = validated_table(
                    curve.get("deflection_m", []), curve.get("force_n", []), f"{label} spring curve", sprung_per_spring
                )
            except SuspensionError as exc:
                raise EstimationError(exc.user_message, f"spring{i}") from None
            b.put(f"spring{i}", table, "m,N", "operator", "3.8", "spring curve entered", "spring_operator")
            if sid:
                kind = _lookup(scat, sid, name).kind
        elif sid:
            entry = _lookup(scat, sid, name)
            rating = entries.axle_rating_kg.get(name)
            if rating is None:
                raise EstimationError(
                    f"{label} axle rating is missing: enter the rating per axle (kg) from the identification plate "
                    f"(the {entry.id} curve is scaled to it, section 3.8)",
                    f"spring{i}",
                )
            table = entry.spring_table(name, float(rating))
            kind = entry.kind
            krs_axle, krs_src = entry.aux_roll_stiffness(name), "catalogue"
            pk = "spring_typical" if entry.typical else f"spring{i}"
            b.put(
                f"spring{i}",
                table,
                "m,N",
                "catalogue",
                "3.8",
                f"{entry.id} at {rating:g} kg per axle (x {rating / entry.positions[name].reference_rating_kg:.3f})",
                pk,
                "typical, not manufacturer data" if entry.typical else entry.source,
            )
        elif leaf is not None:
            try:
                table = leaf_spring_table(leaf)
            except SuspensionError as exc:
                raise EstimationError(f"{label}: {exc.user_message}", f"spring{i}") from None
            b.put(f"spring{i}", table, "m,N", "operator", "3.8", "leaf-spring rate from dimensions", "spring_leaf")
        else:
            raise EstimationError(
                f"{label} suspension is not identified: enter a suspension id (see `station catalog list "
                f"--position {name}`), its spring curve, or the leaf-spring dimensions",
                f"spring{i}",
            )
        v[f"spring{i}"] = table
        try:
            table.static_deflection(sprung_per_spring)
        except VehicleError as exc:
            raise EstimationError(
                f"{label} spring: it cannot carry the static load {sprung_per_spring:.0f} N per spring ({exc}); "
                "check the suspension id and the axle rating",
                f"spring{i}",
            ) from None
        if sid and curve is None and leaf is None:
            entry = _lookup(scat, sid, name)
            if entry.positions[name].spring_spacing_m is not None and name not in entries.spring_spacing_m:
                _spacing(b, v, entries, name, kind, i, override=entry.spring_spacing_m(name, entries.trailer_width))
            else:
                _spacing(b, v, entries, name, kind, i)
        else:
            _spacing(b, v, entries, name, kind, i)
        v[f"KRS{i}"] = b.put(
            f"KRS{i}",
            krs_axle * na,
            "N.m/rad",
            krs_src,
            "3.9",
            f"auxiliary roll stiffness {krs_axle:g} N.m/rad per axle x {na}",
            "KRS" if krs_axle > 0 else "constant",
        )

    # 3.1 / 3.9 sprung-mass CG heights
    for sym in ("ZS1",):
        v[sym] = b.put(sym, TYPICAL_CONSTANTS[sym], "m", "default", "3.9", "typical constant (Table B2)")
    if ZS2_m is not None:
        v["ZS2"] = b.put("ZS2", float(ZS2_m), "m", "measured", "3.1", "given")
    else:
        v["ZS2"] = b.put("ZS2", TYPICAL_CONSTANTS["ZS2"], "m", "default", "3.9", "typical constant (Table B2)")
    if ZS3_m is not None:
        v["ZS3"] = b.put("ZS3", float(ZS3_m), "m", "measured", "3.1", "given (model-consistent inversion)")
    else:
        z_app = apparent.get("trailer")
        if z_app is None:
            raise EstimationError(
                "the trailer group's CG height is missing: tilt the trailer group (or pass ZS3)", "ZS3"
            )
        zs3 = (z_app * v["WAXL3"] - v["R3"] * v["WU3"]) / (v["WAXL3"] - v["WU3"])
        v["ZS3"] = b.put(
            "ZS3",
            zs3,
            "m",
            "measured",
            "3.1",
            f"apparent CG {z_app:.3f} m of the trailer group, trailer axles removed (rigid body)",
            note="apparent height: includes the roll compliance; replace with the model-consistent inversion",
        )

    # 3.9 other typical constants
    for sym in ("Z5", "ZFR", "KFR", "COULFR", "M5", "FWR", "LASH5"):
        unit = {"Z5": "m", "ZFR": "m", "FWR": "m", "LASH5": "rad", "COULFR": "N.m"}.get(sym, "N.m/rad")
        v[sym] = b.put(sym, TYPICAL_CONSTANTS[sym], unit, "default", "3.9", "typical constant (Table B2)", "constant")

    for sym, known in entries.known_values.items():
        v[sym] = b.put(
            sym,
            float(known["value"]),
            b.params[sym].unit if sym in b.params else "SI",
            "supervisor",
            b.params[sym].section if sym in b.params else "3",
            f"known value: {known['source']}",
            precision_rel=float(known.get("precision_rel", KNOWN_VALUE_PRECISION_REL)),
        )

    try:
        vehicle = Vehicle(**v)
    except VehicleError as exc:
        name = exc.field_name or ""
        desc = DESCRIPTIONS.get(name, name)
        raise EstimationError(
            f"the estimated vehicle is inconsistent ({exc.user_message}); {desc or 'the entries'} comes from: "
            f"{b.params[name].rule if name in b.params else 'the entries'}",
            name or None,
        ) from None
    return EstimatedVehicle(vehicle, b.params, tuple(b.notes))


def _lookup(scat: SuspensionCatalog, sid: str, position: str) -> Any:
    try:
        e = scat.get(sid)
        e._pos(position)
        return e
    except SuspensionError as exc:
        raise EstimationError(f"{position.replace('_', ' ')}: {exc.user_message}", "suspensions") from None


def _spacing(
    b: _Builder,
    v: dict[str, Any],
    entries: OperatorEntries,
    group: str,
    kind: str,
    i: int,
    override: float | None = None,
) -> None:
    taped = entries.spring_spacing_m.get(group)
    if taped is not None:
        if taped not in SPRING_SPACING_M:
            raise EstimationError(
                f"{group.replace('_', ' ')} spring spacing {taped!r} m is not plausible ({SPRING_SPACING_M.text}):"
                " tape it centre to centre in m",
                f"S{i}",
            )
        v[f"S{i}"] = b.put(f"S{i}", taped / 2.0, "m", "operator", "3.5", f"taped {taped:g} m / 2", "S_taped")
        return
    if override is not None:
        v[f"S{i}"] = b.put(f"S{i}", override / 2.0, "m", "catalogue", "3.5", f"catalogue spacing {override:g} m / 2")
        return
    try:
        sp = default_spring_spacing_m(group, kind, entries.trailer_width)
    except SuspensionError as exc:
        raise EstimationError(exc.user_message, f"S{i}") from None
    width = f", {entries.trailer_width} trailer" if group == "trailer" else ""
    v[f"S{i}"] = b.put(f"S{i}", sp / 2.0, "m", "default", "3.5", f"default {sp:g} m / 2 ({kind}{width})")
