"""The vehicle description of the report's static roll model (Table B1 plus the listing's extras).

Internally every field is SI: masses in kg, lengths in m, tyre stiffnesses in N/m, roll stiffnesses
in N.m/rad, moments in N.m, angles in rad. Field names keep the report's symbols so engineers find
them. `load_vehicle_toml` reads the TOML layout of the `station solve` command in SI or US units.

Axle 1 is the tractor front axle, axle 2 the tractor rear group, axle 3 the trailer group (a group of
NA2/NA3 axles is lumped into one equivalent axle, as the report's model does).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from typing import Any

from .inputs import UserInputError, number, read_toml
from .units import DEG, G0, IN_TO_M, LB_TO_KG, LBF_IN_TO_N_M, LBF_PER_IN_TO_N_PER_M, LBF_TO_N


class VehicleError(UserInputError):
    """A vehicle description is incomplete or physically impossible; the message names the field."""

    def __init__(self, message: str, field_name: str | None = None):
        super().__init__(message)
        self.field_name = field_name


@dataclass(frozen=True)
class SpringTable:
    """Force-deflection table of ONE spring of ONE axle (compression positive).

    deflection: m, strictly increasing; force: N. Linear extrapolation with the end segments,
    as the report's program does.
    """

    deflection: tuple[float, ...]
    force: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.deflection) != len(self.force):
            raise VehicleError("spring table: deflection and force lists differ in length", "spring")
        if len(self.deflection) < 2:
            raise VehicleError("spring table: needs at least two points", "spring")
        for a, b in zip(self.deflection, self.deflection[1:], strict=False):
            if not b > a:
                raise VehicleError(
                    f"spring table: deflections must increase strictly (found {a:g} then {b:g})", "spring"
                )
        for a, b in zip(self.force, self.force[1:], strict=False):
            if b < a:
                raise VehicleError(
                    f"spring table: force must not decrease with deflection (found {a:g} then {b:g})", "spring"
                )
        if not any(f > 0 for f in self.force):
            raise VehicleError("spring table: no positive (load-carrying) force", "spring")

    def scaled(self, force_factor: float) -> SpringTable:
        """The same spring with every force multiplied (a stiffer or softer spring)."""
        return SpringTable(self.deflection, tuple(f * force_factor for f in self.force))

    def stiffened(self, factor: float) -> SpringTable:
        """A spring `factor` times stiffer: the same forces at deflections divided by `factor`."""
        return SpringTable(tuple(d / factor for d in self.deflection), self.force)

    def static_deflection(self, load_n: float) -> float:
        """Deflection (m) at which the spring carries `load_n` (N, > 0), by inverse interpolation."""
        d, f = self.deflection, self.force
        n = len(d)
        j = 1
        while j < n - 1 and load_n >= f[j]:
            j += 1
        k = (f[j] - f[j - 1]) / (d[j] - d[j - 1])
        if k <= 0:
            raise VehicleError(f"spring table: no unique deflection carries the static load {load_n:.0f} N", "spring")
        return d[j - 1] + (load_n - f[j - 1]) / k


@dataclass(frozen=True)
class Vehicle:
    """Inputs of the static roll model, SI. Symbols as Table B1 of the report."""

    title: str
    WS2: float  # tractor rear sprung mass, kg
    WS3: float  # trailer sprung mass, kg
    WAXL1: float  # tractor front axle load (as mass), kg
    WAXL2: float  # tractor rear axle-group load, kg
    WAXL3: float  # trailer axle-group load, kg
    WU1: float  # front axle unsprung mass, kg
    WU2: float  # tractor rear group unsprung mass (all its axles), kg
    WU3: float  # trailer group unsprung mass (all its axles), kg
    T1: float  # half distance between front tyres (inner tyres for duals), m
    A1: float  # dual tyre spacing on front axle (0 = single tyres), m
    T2: float  # half distance between inner tyres, tractor rear, m
    A2: float  # dual tyre spacing, tractor rear (0 = singles), m
    T3: float  # half distance between inner tyres, trailer, m
    A3: float  # dual tyre spacing, trailer (0 = singles), m
    S1: float  # half lateral spring spacing, front, m
    S2: float  # half lateral spring spacing, tractor rear, m
    S3: float  # half lateral spring spacing, trailer, m
    ZS1: float  # tractor front sprung mass CG height, m
    ZS2: float  # tractor rear sprung mass CG height, m
    ZS3: float  # trailer sprung mass CG height, m
    R1: float  # front axle CG height, m
    R2: float  # tractor rear axle CG height, m
    R3: float  # trailer axle CG height, m
    HR1: float  # front suspension roll-centre height, m
    HR2: float  # tractor rear roll-centre height, m
    HR3: float  # trailer roll-centre height, m
    Z5: float  # fifth wheel height above ground, m
    ZFR: float  # tractor frame height above ground, m
    KT11: float  # vertical stiffness of one front tyre, N/m
    KT21: float  # vertical stiffness of one tractor rear tyre, N/m
    NA2: int  # number of tractor rear axles
    KT31: float  # vertical stiffness of one trailer tyre, N/m
    NA3: int  # number of trailer axles
    KYT1: float  # lateral stiffness of one front tyre, N/m
    KYT2: float  # lateral stiffness of one tractor rear tyre, N/m
    KYT3: float  # lateral stiffness of one trailer tyre, N/m
    KOVT1: float  # overturning stiffness of one front tyre, N.m/rad
    KOVT2: float  # overturning stiffness of one tractor rear tyre, N.m/rad
    KOVT3: float  # overturning stiffness of one trailer tyre, N.m/rad
    KRS1: float  # auxiliary roll stiffness, front suspension, N.m/rad
    KRS2: float  # auxiliary roll stiffness, tractor rear suspension (whole group), N.m/rad
    KRS3: float  # auxiliary roll stiffness, trailer suspension (whole group), N.m/rad
    KFR: float  # torsional stiffness of the tractor frame, N.m/rad
    COULFR: float  # coulomb friction moment in the tractor frame, N.m
    M5: float  # roll stiffness of the fifth wheel, N.m/rad
    FWR: float  # fifth wheel radius (half plate width), m
    LASH5: float  # angular lash of the fifth wheel (free play from centre), rad
    spring1: SpringTable = field(repr=False)  # one front spring
    spring2: SpringTable = field(repr=False)  # one spring of one tractor rear axle
    spring3: SpringTable = field(repr=False)  # one spring of one trailer axle

    def __post_init__(self) -> None:
        validate(self)

    # --- derived loads (kg) -------------------------------------------------------------
    @property
    def W5(self) -> float:
        """Trailer load on the fifth wheel, kg."""
        return self.WS3 + self.WU3 - self.WAXL3

    @property
    def WFR(self) -> float:
        """Load carried forward through the tractor frame to the front suspension, kg."""
        return self.W5 + self.WS2 + self.WU2 - self.WAXL2

    @property
    def WS1(self) -> float:
        """Tractor front sprung mass (derived), kg."""
        return self.WAXL1 - self.WU1 - self.WFR

    def with_values(self, **changes: Any) -> Vehicle:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


SCALAR_FIELDS: tuple[str, ...] = tuple(
    f.name for f in fields(Vehicle) if f.name not in ("title", "spring1", "spring2", "spring3")
)
INT_FIELDS = frozenset({"NA2", "NA3"})

# field -> (SI unit, US unit, factor US->SI). Angles stay in degrees in both TOML dialects.
_ROLL = LBF_IN_TO_N_M / DEG  # lb.in/deg -> N.m/rad
UNITS: dict[str, tuple[str, str, float]] = {}
for _name in ("WS2", "WS3", "WAXL1", "WAXL2", "WAXL3", "WU1", "WU2", "WU3"):
    UNITS[_name] = ("kg", "lb", LB_TO_KG)
for _name in [
    "T1",
    "A1",
    "T2",
    "A2",
    "T3",
    "A3",
    "S1",
    "S2",
    "S3",
    "ZS1",
    "ZS2",
    "ZS3",
    "R1",
    "R2",
    "R3",
    "HR1",
    "HR2",
    "HR3",
    "Z5",
    "ZFR",
    "FWR",
]:
    UNITS[_name] = ("m", "in", IN_TO_M)
for _name in ("KT11", "KT21", "KT31", "KYT1", "KYT2", "KYT3"):
    UNITS[_name] = ("N/m", "lb/in", LBF_PER_IN_TO_N_PER_M)
for _name in ("KOVT1", "KOVT2", "KOVT3", "KRS1", "KRS2", "KRS3", "KFR", "M5"):
    UNITS[_name] = ("N.m/deg", "lb.in/deg", _ROLL)
UNITS["COULFR"] = ("N.m", "lb.in", LBF_IN_TO_N_M)
UNITS["LASH5"] = ("deg", "deg", DEG)
UNITS["NA2"] = ("-", "-", 1.0)
UNITS["NA3"] = ("-", "-", 1.0)

_POSITIVE = set(
    [
        "WS3",
        "WAXL1",
        "WAXL2",
        "WAXL3",
        "T1",
        "T2",
        "T3",
        "S1",
        "S2",
        "S3",
        "ZS1",
        "ZS2",
        "ZS3",
        "R1",
        "R2",
        "R3",
        "HR1",
        "HR2",
        "HR3",
        "Z5",
        "ZFR",
        "KT11",
        "KT21",
        "KT31",
        "KYT1",
        "KYT2",
        "KYT3",
        "KFR",
        "M5",
        "FWR",
    ]
)
_NON_NEGATIVE = set(
    ["WS2", "WU1", "WU2", "WU3", "A1", "A2", "A3", "KOVT1", "KOVT2", "KOVT3", "KRS1", "KRS2", "KRS3", "COULFR", "LASH5"]
)

DESCRIPTIONS: dict[str, str] = {
    "WS2": "tractor rear sprung mass",
    "WS3": "trailer sprung mass",
    "WAXL1": "tractor front axle load",
    "WAXL2": "tractor rear axle-group load",
    "WAXL3": "trailer axle-group load",
    "WU1": "front axle unsprung mass",
    "WU2": "tractor rear unsprung mass",
    "WU3": "trailer unsprung mass",
    "T1": "half distance between front tyres",
    "A1": "front dual tyre spacing",
    "T2": "half distance between tractor rear inner tyres",
    "A2": "tractor rear dual tyre spacing",
    "T3": "half distance between trailer inner tyres",
    "A3": "trailer dual tyre spacing",
    "S1": "half front spring spacing",
    "S2": "half tractor rear spring spacing",
    "S3": "half trailer spring spacing",
    "ZS1": "tractor front sprung mass CG height",
    "ZS2": "tractor rear sprung mass CG height",
    "ZS3": "trailer sprung mass CG height",
    "R1": "front axle CG height",
    "R2": "tractor rear axle CG height",
    "R3": "trailer axle CG height",
    "HR1": "front roll-centre height",
    "HR2": "tractor rear roll-centre height",
    "HR3": "trailer roll-centre height",
    "Z5": "fifth wheel height",
    "ZFR": "tractor frame height",
    "KT11": "vertical stiffness of one front tyre",
    "KT21": "vertical stiffness of one tractor rear tyre",
    "NA2": "number of tractor rear axles",
    "KT31": "vertical stiffness of one trailer tyre",
    "NA3": "number of trailer axles",
    "KYT1": "lateral stiffness of one front tyre",
    "KYT2": "lateral stiffness of one tractor rear tyre",
    "KYT3": "lateral stiffness of one trailer tyre",
    "KOVT1": "overturning stiffness of one front tyre",
    "KOVT2": "overturning stiffness of one tractor rear tyre",
    "KOVT3": "overturning stiffness of one trailer tyre",
    "KRS1": "auxiliary roll stiffness, front",
    "KRS2": "auxiliary roll stiffness, tractor rear",
    "KRS3": "auxiliary roll stiffness, trailer",
    "KFR": "tractor frame torsional stiffness",
    "COULFR": "tractor frame coulomb friction moment",
    "M5": "fifth wheel roll stiffness",
    "FWR": "fifth wheel radius",
    "LASH5": "fifth wheel lash",
}


# Physically plausible range of each input field, SI (kg, m, N/m, N.m/rad, N.m, rad): a value outside is a typing
# or unit error (ZS1 = 25 km, a mass of 9.2e18 kg), refused when a description is read, never turned into a number.
PLAUSIBLE: dict[str, tuple[float, float]] = {
    **{n: (0.0, 20_000.0) for n in ("WS2", "WU1", "WU2", "WU3")},
    "WS3": (0.0, 60_000.0),
    "WAXL1": (0.0, 20_000.0),
    "WAXL2": (0.0, 50_000.0),
    "WAXL3": (0.0, 50_000.0),
    **{n: (0.2, 1.5) for n in ("T1", "T2", "T3", "S1", "S2", "S3", "R1", "R2", "R3", "FWR")},
    **{n: (0.0, 0.6) for n in ("A1", "A2", "A3")},
    **{n: (0.2, 4.5) for n in ("ZS1", "ZS2", "ZS3")},  # 4.5 m: above any legal vehicle height
    **{n: (0.0, 2.5) for n in ("HR1", "HR2", "HR3", "Z5", "ZFR")},
    **{n: (1.0e4, 1.0e8) for n in ("KT11", "KT21", "KT31", "KYT1", "KYT2", "KYT3")},
    **{n: (0.0, 1.0e8) for n in ("KOVT1", "KOVT2", "KOVT3", "KRS1", "KRS2", "KRS3")},
    "KFR": (1.0e2, 1.0e10),
    "COULFR": (0.0, 1.0e6),
    "M5": (1.0e2, 1.0e11),
    "LASH5": (0.0, 10.0 * DEG),
    "NA2": (1, 5),
    "NA3": (1, 5),
}
SPRING_MAX_DEFLECTION_M = 0.5  # one spring's table, either way
SPRING_MAX_FORCE_N = 1.0e6


def check_plausible(name: str, x: float, source: str = "vehicle") -> float:
    """`x` (SI) if within PLAUSIBLE[name], else VehicleError naming the field, its range and unit."""
    lo, hi = PLAUSIBLE[name]
    if not lo <= x <= hi:
        unit = UNITS[name][0]
        k = {"deg": 1.0 / DEG, "N.m/deg": DEG}.get(unit, 1.0)  # shown in the SI dialect's unit
        shown, ulo, uhi = x * k, lo * k, hi * k
        raise VehicleError(
            f"{source}: {name} ({DESCRIPTIONS[name]}) = {shown:g} {unit} is outside the plausible range "
            f"{ulo:g}..{uhi:g} {unit}: check the value and its unit",
            name,
        )
    return x


def validate(v: Vehicle) -> None:
    """Raise VehicleError naming the first impossible field."""
    for name in SCALAR_FIELDS:
        x = getattr(v, name)
        if name in INT_FIELDS:
            if not isinstance(x, int) or isinstance(x, bool) or x < 1:
                raise VehicleError(f"{name} ({DESCRIPTIONS[name]}) must be a whole number >= 1, got {x!r}", name)
            continue
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
            raise VehicleError(f"{name} ({DESCRIPTIONS[name]}) must be a finite number, got {x!r}", name)
        if name in _POSITIVE and not x > 0:
            raise VehicleError(f"{name} ({DESCRIPTIONS[name]}) must be positive, got {x:g}", name)
        if name in _NON_NEGATIVE and x < 0:
            raise VehicleError(f"{name} ({DESCRIPTIONS[name]}) must not be negative, got {x:g}", name)
    for i in (1, 2, 3):
        wu, wa = getattr(v, f"WU{i}"), getattr(v, f"WAXL{i}")
        if wu >= wa:
            raise VehicleError(
                f"WU{i} ({DESCRIPTIONS[f'WU{i}']}) {wu:g} kg is not below the axle load WAXL{i} {wa:g} kg",
                f"WU{i}",
            )
        zs, hr = getattr(v, f"ZS{i}"), getattr(v, f"HR{i}")
        if zs <= hr:
            raise VehicleError(
                f"ZS{i} ({DESCRIPTIONS[f'ZS{i}']}) {zs:g} m is not above its roll centre HR{i} {hr:g} m",
                f"ZS{i}",
            )
        if not isinstance(getattr(v, f"spring{i}"), SpringTable):
            raise VehicleError(f"spring table for axle {i} is missing", f"spring{i}")
    if v.W5 <= 0:
        raise VehicleError(
            f"WS3 + WU3 - WAXL3 (the fifth wheel load) is {v.W5:g} kg: the trailer axle load exceeds the "
            "trailer's weight; check WS3, WU3 and WAXL3",
            "WS3",
        )
    if v.WS1 <= 0:
        raise VehicleError(
            f"the derived tractor front sprung mass is {v.WS1:g} kg (WAXL1 - WU1 - frame load): check WAXL1, "
            "WAXL2, WS2 and the fifth wheel load",
            "WAXL1",
        )
    # every suspension must carry its static load on a load-carrying segment of its table
    for i, na in ((1, 1), (2, v.NA2), (3, v.NA3)):
        sprung_kg = getattr(v, f"WAXL{i}") - getattr(v, f"WU{i}")
        per_spring_n = sprung_kg * G0 / 2.0 / na
        try:
            getattr(v, f"spring{i}").static_deflection(per_spring_n)
        except VehicleError as exc:
            raise VehicleError(f"spring table of axle {i}: {exc}", f"spring{i}") from None


# --- TOML ------------------------------------------------------------------------------------

_SPRING_UNITS = {"SI": (1.0, 1.0), "US": (IN_TO_M, LBF_TO_N)}


def vehicle_from_mapping(data: Mapping[str, Any], source: str = "vehicle") -> Vehicle:
    """Build a Vehicle from the parsed TOML layout (``units``, ``title``, ``[vehicle]``, ``[[spring]]``)."""
    units = data.get("units")
    if units not in ("SI", "US"):
        raise VehicleError(f'{source}: \'units\' must be "SI" or "US", got {units!r}', "units")
    unknown_top = set(data) - {"units", "title", "vehicle", "spring"}
    if unknown_top:
        raise VehicleError(f"{source}: unknown top-level key(s): {', '.join(sorted(unknown_top))}", None)
    raw = data.get("vehicle")
    if not isinstance(raw, Mapping):
        raise VehicleError(f"{source}: missing [vehicle] table", "vehicle")
    unknown = set(raw) - set(SCALAR_FIELDS)
    if unknown:
        raise VehicleError(
            f"{source}: unknown key(s) in [vehicle]: {', '.join(sorted(unknown))} "
            f"(expected Table B1 symbols such as ZS3, WAXL2, KRS1)",
            sorted(unknown)[0],
        )
    missing = [n for n in SCALAR_FIELDS if n not in raw]
    if missing:
        raise VehicleError(f"{source}: missing key(s) in [vehicle]: {', '.join(missing)}", missing[0])
    values: dict[str, Any] = {}
    for name in SCALAR_FIELDS:
        x = raw[name]
        if name in INT_FIELDS:
            if not isinstance(x, int) or isinstance(x, bool):
                raise VehicleError(f"{source}: {name} must be a whole number, got {x!r}", name)
            values[name] = int(check_plausible(name, x, source))
            continue
        x = number(x, f"{source}: {name} ({DESCRIPTIONS[name]})", partial(VehicleError, field_name=name))
        factor = 1.0 if units == "SI" and name != "LASH5" else UNITS[name][2]
        if units == "SI" and UNITS[name][0] == "N.m/deg":
            factor = 1.0 / DEG
        values[name] = check_plausible(name, x * factor, source)
    springs = data.get("spring")
    if not isinstance(springs, list) or not springs:
        raise VehicleError(f"{source}: missing [[spring]] tables (one per axle 1, 2, 3)", "spring")
    dscale, fscale = _SPRING_UNITS[units]
    tables: dict[int, SpringTable] = {}
    for k, s in enumerate(springs):
        if not isinstance(s, Mapping):
            raise VehicleError(f"{source}: [[spring]] #{k + 1} is not a table", "spring")
        extra = set(s) - {"axle", "deflection", "force"}
        if extra:
            raise VehicleError(f"{source}: unknown key(s) in [[spring]] #{k + 1}: {', '.join(sorted(extra))}", "spring")
        axle = s.get("axle")
        if axle not in (1, 2, 3):
            raise VehicleError(f"{source}: [[spring]] #{k + 1}: 'axle' must be 1, 2 or 3, got {axle!r}", "spring")
        if axle in tables:
            raise VehicleError(f"{source}: two spring tables for axle {axle}", f"spring{axle}")
        d, f = s.get("deflection"), s.get("force")
        if not isinstance(d, list) or not isinstance(f, list):
            raise VehicleError(f"{source}: spring of axle {axle} needs 'deflection' and 'force' lists", f"spring{axle}")
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in d + f):
            raise VehicleError(f"{source}: spring of axle {axle}: every entry must be a number", f"spring{axle}")
        err = partial(VehicleError, field_name=f"spring{axle}")
        lim_d, lim_f = SPRING_MAX_DEFLECTION_M / dscale, SPRING_MAX_FORCE_N / fscale
        du = "m" if units == "SI" else "in"
        fu = "N" if units == "SI" else "lbf"
        d = [number(x, f"{source}: spring of axle {axle} deflection", err, lo=-lim_d, hi=lim_d, unit=du) for x in d]
        f = [number(x, f"{source}: spring of axle {axle} force", err, lo=-lim_f, hi=lim_f, unit=fu) for x in f]
        try:
            tables[axle] = SpringTable(tuple(x * dscale for x in d), tuple(x * fscale for x in f))
        except VehicleError as exc:
            raise VehicleError(f"{source}: axle {axle} {exc}", f"spring{axle}") from None
    for axle in (1, 2, 3):
        if axle not in tables:
            raise VehicleError(f"{source}: missing [[spring]] table for axle {axle}", f"spring{axle}")
    title = data.get("title", Path(source).stem)
    try:
        return Vehicle(title=str(title), spring1=tables[1], spring2=tables[2], spring3=tables[3], **values)
    except VehicleError as exc:
        raise VehicleError(f"{source}: {exc}", exc.field_name) from None


def load_vehicle_toml(path: str | Path) -> Vehicle:
    """Read a vehicle TOML file (see the module docstring for the layout)."""
    p = Path(path)
    return vehicle_from_mapping(read_toml(p, "vehicle file", VehicleError), source=str(p))


def vehicle_to_mapping(v: Vehicle, units: str = "SI") -> dict[str, Any]:
    """The TOML layout of a vehicle (inverse of vehicle_from_mapping)."""
    out: dict[str, Any] = {}
    for name in SCALAR_FIELDS:
        x = getattr(v, name)
        if name in INT_FIELDS:
            out[name] = x
        elif units == "SI":
            unit = UNITS[name][0]
            out[name] = x * DEG if unit == "N.m/deg" else x / DEG if unit == "deg" else x
        else:
            out[name] = x / UNITS[name][2]
    dscale, fscale = _SPRING_UNITS[units]
    springs: list[dict[str, Any]] = []
    for axle in (1, 2, 3):
        s: SpringTable = getattr(v, f"spring{axle}")
        springs.append(
            {
                "axle": axle,
                "deflection": [d / dscale for d in s.deflection],
                "force": [f / fscale for f in s.force],
            }
        )
    return {"units": units, "title": v.title, "vehicle": out, "spring": springs}
