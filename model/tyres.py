"""Truck tyre sizes and properties (report section 3.7): size-code parser and the tyre catalogue.

Units: SI. Diameters in m, vertical and lateral stiffness of ONE tyre in N/m, overturning stiffness in
N.m/rad, axle masses in kg per axle (one complete axle with its wheels, tyres and brakes).

Diameter from the code: metric ``W/AA R D`` gives D_rim + 2 W AA/100. Inch radials (``11R22.5``) carry no
aspect ratio; we assume a section height of 0.88 x width (conventional truck radial), 0.80 for the
low-profile forms (suffix or prefix LP/ML). 11R22.5: 0.5715 + 2 x 0.2794 x 0.88 = 1.063 m (makers: 1.054-1.064 m).

Stiffness rule for sizes without catalogue data, relative to the 11R22.5 baseline of the report
(5000 lb/in vertical, 3000 lb/in lateral, 1000 lb.in/deg overturning):
  load capacity  ~ section width x outer diameter;  rated deflection ~ section height;
  vertical stiffness    KT   ~ capacity / rated deflection;
  lateral stiffness     KYT  ~ capacity;
  overturning stiffness KOVT ~ capacity x section width.
Super singles (wide-base) come out stiffer per tyre, as they are. Axle mass: the baseline axle mass times
(0.75 + 0.25 x capacity ratio) -- wheels and tyres are about a quarter of an axle and scale with capacity.
"""

from __future__ import annotations

import difflib
import logging
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .inputs import UserInputError, number, read_toml
from .units import DEG, IN_TO_M, LBF_IN_TO_N_M, LBF_PER_IN_TO_N_PER_M

log = logging.getLogger(__name__)

CATALOG_DIR = Path(__file__).resolve().parents[1] / "config" / "catalog"
TYRE_CATALOG_PATH = CATALOG_DIR / "tyres.toml"
POSITIONS: tuple[str, ...] = ("steer", "drive", "trailer")
INCH_ASPECT = 0.88
LOW_PROFILE_ASPECT = 0.80
KNOWN_PRECISION = 0.01  # report 3.7
UNKNOWN_PRECISION = 0.05  # a parseable code scaled from the baseline by the stated rule

BASE_CODE = "11R22.5"
BASE_KT_N_PER_M = 5000.0 * LBF_PER_IN_TO_N_PER_M
BASE_KYT_N_PER_M = 3000.0 * LBF_PER_IN_TO_N_PER_M
BASE_KOVT_NM_PER_RAD = 1000.0 * LBF_IN_TO_N_M / DEG


class TyreError(UserInputError):
    """A tyre code or catalogue entry is unusable; the message says what to enter instead."""


@dataclass(frozen=True)
class TyreSize:
    """A parsed size code. Lengths in m; aspect is section height / section width."""

    code: str  # normalised, e.g. "295/75R22.5", "11R22.5", "11R22.5 LP" (a super-single mark sets the flag)
    width_m: float
    aspect: float
    rim_m: float
    low_profile: bool
    super_single: bool
    aspect_assumed: bool  # True for inch codes (no aspect in the code)

    @property
    def section_height_m(self) -> float:
        return self.width_m * self.aspect

    @property
    def diameter_m(self) -> float:
        return self.rim_m + 2.0 * self.section_height_m


@dataclass(frozen=True)
class TyreProperties:
    """Properties of ONE tyre for the roll model, SI, with where they came from."""

    code: str
    size: TyreSize
    diameter_m: float
    kt_n_per_m: float
    kyt_n_per_m: float
    kovt_nm_per_rad: float
    axle_mass_kg: dict[str, float]  # per complete axle, by position: steer, drive, trailer
    precision_rel: float
    source: str
    note: str = ""


@dataclass(frozen=True)
class TyreCatalog:
    entries: dict[str, dict[str, Any]] = field(default_factory=dict)  # normalised code -> raw entry (SI)
    path: str = ""

    @property
    def codes(self) -> list[str]:
        return sorted(self.entries)


_METRIC = re.compile(r"^(\d{3})/(\d{2})R(\d{2}(?:\.\d)?)$")
_INCH = re.compile(r"^(\d{1,2}(?:\.\d{1,2})?)R(\d{2}(?:\.\d)?)$")


def parse_tyre_code(code: str) -> TyreSize:
    """Parse a truck tyre size code (metric ``295/75R22.5``, inch ``11R22.5``, ``LP``/``ML`` low-profile
    marks, a leading ``SS`` for super singles; case and spaces are free). Raises TyreError."""
    if not isinstance(code, str) or not code.strip():
        raise TyreError("tyre size code is empty: read it from the tyre sidewall, e.g. 11R22.5 or 295/75R22.5")
    s = re.sub(r"\s+", "", code.upper()).replace("-R", "R")
    ss = s.startswith("SS")
    if ss:
        s = s[2:]
    lp = False
    for mark in ("LP", "ML"):
        if s.startswith(mark):
            s, lp = s[len(mark) :], True
        if s.endswith(mark):
            s, lp = s[: -len(mark)], True
    m = _METRIC.match(s)
    if m:
        width_mm, aspect_pc, rim_in = float(m.group(1)), float(m.group(2)), float(m.group(3))
        size = TyreSize(
            code=f"{m.group(1)}/{m.group(2)}R{m.group(3)}",
            width_m=width_mm / 1000.0,
            aspect=aspect_pc / 100.0,
            rim_m=rim_in * IN_TO_M,
            low_profile=lp or aspect_pc <= 80,
            super_single=ss or width_mm >= 385,
            aspect_assumed=False,
        )
    else:
        m = _INCH.match(s)
        if not m:
            raise TyreError(f"tyre size {code!r} is not a size code I can read{_suggest(code)}")
        width_in, rim_in = float(m.group(1)), float(m.group(2))
        size = TyreSize(
            code=f"{m.group(1)}R{m.group(2)}" + (" LP" if lp else ""),
            width_m=width_in * IN_TO_M,
            aspect=LOW_PROFILE_ASPECT if lp else INCH_ASPECT,
            rim_m=rim_in * IN_TO_M,
            low_profile=lp,
            super_single=ss or width_in >= 15,
            aspect_assumed=True,
        )
    if not (14.0 <= rim_in <= 26.0 and 0.15 <= size.width_m <= 0.50 and 0.3 <= size.aspect <= 1.0):
        raise TyreError(
            f"tyre size {code!r} reads as {size.width_m * 1000:.0f} mm wide on a {rim_in:g} in rim: not a truck "
            f"tyre; check the code on the sidewall{_suggest(code)}"
        )
    return size


def _suggest(code: str, catalog: TyreCatalog | None = None) -> str:
    cat = catalog or _default_catalog_or_none()
    codes = cat.codes if cat else [BASE_CODE, "295/75R22.5", "11R24.5", "385/65R22.5", "445/50R22.5"]
    close = difflib.get_close_matches(re.sub(r"\s+", "", str(code).upper()), codes, n=3, cutoff=0.5)
    if close:
        return f"; did you mean {' or '.join(close)}?"
    return " (examples: 11R22.5, 295/75R22.5, 445/50R22.5)"


def capacity_ratio(size: TyreSize, base: TyreSize | None = None) -> float:
    """Load capacity relative to the baseline: ~ section width x outer diameter (stated rule)."""
    b = base or parse_tyre_code(BASE_CODE)
    return (size.width_m * size.diameter_m) / (b.width_m * b.diameter_m)


def scaled_properties(size: TyreSize, base_axle_mass_kg: Mapping[str, float]) -> dict[str, Any]:
    """Properties of a size without catalogue data, scaled from the 11R22.5 baseline (rule in the module doc)."""
    b = parse_tyre_code(BASE_CODE)
    cap = capacity_ratio(size, b)
    return {
        "kt_n_per_m": BASE_KT_N_PER_M * cap * b.section_height_m / size.section_height_m,
        "kyt_n_per_m": BASE_KYT_N_PER_M * cap,
        "kovt_nm_per_rad": BASE_KOVT_NM_PER_RAD * cap * size.width_m / b.width_m,
        "axle_mass_kg": {p: m * (0.75 + 0.25 * cap) for p, m in base_axle_mass_kg.items()},
    }


def _num(x: Any, where: str) -> float:
    return number(x, where, TyreError, lo=0.0, lo_open=True)


def load_tyre_catalog(path: str | Path | None = None) -> TyreCatalog:
    """Read and validate a tyre catalogue TOML (format: config/catalog/README.md)."""
    p = Path(path) if path is not None else TYRE_CATALOG_PATH
    data = read_toml(p, "tyre catalogue", TyreError)
    if data.get("units") != "SI":
        raise TyreError(f'tyre catalogue {p}: set units = "SI" (N/m, N.m/rad, m, kg) at the top of the file')
    entries: dict[str, dict[str, Any]] = {}
    for k, e in enumerate(data.get("tyre", [])):
        where = f"{p}: [[tyre]] #{k + 1}"
        if not isinstance(e, Mapping) or "code" not in e:
            raise TyreError(f"{where}: every entry needs a code")
        size = parse_tyre_code(str(e["code"]))
        where = f"{where} ({size.code})"
        if size.code in entries:
            raise TyreError(f"{where}: code listed twice")
        entry: dict[str, Any] = {"size": size, "source": str(e.get("source", "")), "note": str(e.get("note", ""))}
        for key in ("kt_n_per_m", "kyt_n_per_m", "kovt_nm_per_rad"):
            if key not in e:
                raise TyreError(f"{where}: missing {key}")
            entry[key] = _num(e[key], f"{where}.{key}")
        entry["diameter_m"] = _num(e["diameter_m"], f"{where}.diameter_m") if "diameter_m" in e else size.diameter_m
        masses = e.get("axle_mass_kg")
        if not isinstance(masses, Mapping) or set(masses) - set(POSITIONS) or not masses:
            raise TyreError(f"{where}: axle_mass_kg must be a table with keys among {', '.join(POSITIONS)}")
        entry["axle_mass_kg"] = {pos: _num(v, f"{where}.axle_mass_kg.{pos}") for pos, v in masses.items()}
        entry["precision_rel"] = _num(e.get("precision_rel", KNOWN_PRECISION), f"{where}.precision_rel")
        entries[size.code] = entry
    if BASE_CODE not in entries:
        raise TyreError(f"tyre catalogue {p}: the baseline {BASE_CODE} entry is missing (unknown sizes scale from it)")
    return TyreCatalog(entries, str(p))


_DEFAULT: TyreCatalog | None = None


def _default_catalog_or_none() -> TyreCatalog | None:
    global _DEFAULT
    if _DEFAULT is None:
        try:
            _DEFAULT = load_tyre_catalog()
        except TyreError:
            return None
    return _DEFAULT


def default_tyre_catalog() -> TyreCatalog:
    """The bundled catalogue (config/catalog/tyres.toml), read once."""
    cat = _default_catalog_or_none()
    return cat if cat is not None else load_tyre_catalog()


def lookup_tyre(code: str, catalog: TyreCatalog | None = None) -> TyreProperties:
    """Properties of one tyre by size code: the catalogue entry (+-1%, report 3.7) or, for a parseable code
    that is not listed, the baseline scaled by the stated rule (+-5%, with a note). Raises TyreError."""
    cat = catalog or default_tyre_catalog()
    try:
        size = parse_tyre_code(code)
    except TyreError as exc:
        raise TyreError(f"tyre size {code!r} is not a size code I can read{_suggest(code, cat)}") from exc
    e = cat.entries.get(size.code)
    if e is not None:
        masses = dict(e["axle_mass_kg"])
        base_m = cat.entries[BASE_CODE]["axle_mass_kg"]
        for pos in POSITIONS:  # positions the entry leaves out: scaled from the baseline
            if pos not in masses and pos in base_m:
                masses[pos] = base_m[pos] * (0.75 + 0.25 * capacity_ratio(size))
        return TyreProperties(
            code=size.code,
            size=size,
            diameter_m=e["diameter_m"],
            kt_n_per_m=e["kt_n_per_m"],
            kyt_n_per_m=e["kyt_n_per_m"],
            kovt_nm_per_rad=e["kovt_nm_per_rad"],
            axle_mass_kg=masses,
            precision_rel=e["precision_rel"],
            source=f"catalogue {Path(cat.path).name}: {e['source']}".rstrip(": "),
            note=e["note"],
        )
    sc = scaled_properties(size, cat.entries[BASE_CODE]["axle_mass_kg"])
    note = (
        f"{size.code} is not in the tyre catalogue: properties scaled from {BASE_CODE} by load capacity "
        f"(precision {UNKNOWN_PRECISION:.0%} instead of {KNOWN_PRECISION:.0%}); add it to the catalogue "
        "with the maker's data"
    )
    if size.aspect_assumed:
        note += f"; aspect ratio assumed {size.aspect:.2f} (inch code)"
    log.info("tyre %s not catalogued: scaled from %s", size.code, BASE_CODE)
    return TyreProperties(
        code=size.code,
        size=size,
        diameter_m=size.diameter_m,
        kt_n_per_m=sc["kt_n_per_m"],
        kyt_n_per_m=sc["kyt_n_per_m"],
        kovt_nm_per_rad=sc["kovt_nm_per_rad"],
        axle_mass_kg=sc["axle_mass_kg"],
        precision_rel=UNKNOWN_PRECISION,
        source="scaled from the 11R22.5 baseline (size code rule)",
        note=note,
    )
