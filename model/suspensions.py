"""Suspension catalogue (report sections 3.5 and 3.8): spring tables by suspension id and axle rating.

Units: SI. A catalogue spring table is the force-deflection curve of ONE spring of ONE axle (m, N,
compression positive) at the entry's reference axle rating (kg per axle). For the rating entered by the
operator the forces are scaled: force x rating / reference. Auxiliary roll stiffness is N.m/rad per axle.

The bundled file (config/catalog/suspensions.toml) holds generic classes and report-named families, all
``typical = true`` (typical, not manufacturer data); a station's own curves go into
config/catalog/suspensions.local.toml, merged after it (format: config/catalog/README.md).

Spring spacing defaults (section 3.5, centre to centre; the model's S is half of it):
front 0.88 m; tractor rear 1.02 m steel, 0.85 m air; trailer 1.0 m wide-track, 0.85 m 8-ft,
air 0.90 m / 0.75 m.

Leaf spring from dimensions (section 3.8): a semi-elliptic multi-leaf spring loaded at its centre, span L
between eye centres, n_g graduated leaves and n_f full-length leaves of width b and thickness t, steel
E = 207 GPa, no inter-leaf friction:

    k = 4 E b t^3 (3 n_f + 2 n_g) / (3 L^3)      (= 8 E n b t^3 / (3 L^3) when all n leaves are graduated)
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .entry_ranges import LEAF_LENGTH_M, LEAF_THICKNESS_M, LEAF_WIDTH_M
from .inputs import UserInputError, number, read_toml
from .units import G0
from .vehicle import SPRING_MAX_DEFLECTION_M, SPRING_MAX_FORCE_N, SpringTable, VehicleError

log = logging.getLogger(__name__)

CATALOG_DIR = Path(__file__).resolve().parents[1] / "config" / "catalog"
SUSPENSION_CATALOG_PATH = CATALOG_DIR / "suspensions.toml"
LOCAL_CATALOG_PATH = CATALOG_DIR / "suspensions.local.toml"
POSITIONS: tuple[str, ...] = ("tractor_rear", "trailer")
KINDS: tuple[str, ...] = ("steel", "air")
STEEL_E_PA = 207e9
FRONT_SPRING_SPACING_M = 0.88
FRONT_DEFLECTION_AT_RATING_M = 0.10  # section 3.8
_SLUG = re.compile(r"^[a-z0-9][a-z0-9-]{0,39}$")

# section 3.5: (position, kind, trailer width) -> spring spacing centre to centre, m
_SPACING: dict[tuple[str, str, str], float] = {
    ("tractor_rear", "steel", "wide"): 1.02,
    ("tractor_rear", "steel", "8ft"): 1.02,
    ("tractor_rear", "air", "wide"): 0.85,
    ("tractor_rear", "air", "8ft"): 0.85,
    ("trailer", "steel", "wide"): 1.00,
    ("trailer", "steel", "8ft"): 0.85,
    ("trailer", "air", "wide"): 0.90,
    ("trailer", "air", "8ft"): 0.75,
}


class SuspensionError(UserInputError):
    """A suspension id, entry or curve is unusable; the message says what to do."""


def default_spring_spacing_m(position: str, kind: str, trailer_width: str = "wide") -> float:
    """Section 3.5 default spring spacing (centre to centre, m) for a rear position and suspension kind."""
    if position == "front":
        return FRONT_SPRING_SPACING_M
    key = (position, kind, trailer_width)
    if key not in _SPACING:
        raise SuspensionError(
            f"no default spring spacing for position {position!r}, kind {kind!r}, trailer width {trailer_width!r} "
            f"(positions: front, {', '.join(POSITIONS)}; kinds: {', '.join(KINDS)}; widths: wide, 8ft)"
        )
    return _SPACING[key]


@dataclass(frozen=True)
class PositionData:
    """An entry's data for one axle position. Table per spring at reference_rating_kg (kg per axle)."""

    table: SpringTable
    reference_rating_kg: float
    aux_roll_stiffness_nm_per_rad: float  # per axle
    spring_spacing_m: float | None  # None: the section 3.5 default for the kind


@dataclass(frozen=True)
class SuspensionEntry:
    id: str
    name: str
    kind: str  # "steel" | "air"
    typical: bool
    positions: dict[str, PositionData]
    source: str
    aliases: tuple[str, ...] = ()
    note: str = ""
    file: str = ""

    def fits(self, position: str) -> bool:
        return position in self.positions

    def spring_table(self, position: str, axle_rating_kg: float) -> SpringTable:
        """Table of one spring for an axle of the given rating (kg): forces x rating / reference."""
        pd = self._pos(position)
        if not (math.isfinite(axle_rating_kg) and axle_rating_kg > 0):
            raise SuspensionError(f"axle rating must be a positive mass in kg, got {axle_rating_kg!r}")
        return pd.table.scaled(axle_rating_kg / pd.reference_rating_kg)

    def spring_spacing_m(self, position: str, trailer_width: str = "wide") -> float:
        pd = self._pos(position)
        return (
            pd.spring_spacing_m
            if pd.spring_spacing_m is not None
            else default_spring_spacing_m(position, self.kind, trailer_width)
        )

    def aux_roll_stiffness(self, position: str) -> float:
        """Auxiliary roll stiffness per axle, N.m/rad."""
        return self._pos(position).aux_roll_stiffness_nm_per_rad

    def _pos(self, position: str) -> PositionData:
        if position not in self.positions:
            raise SuspensionError(
                f"suspension {self.id!r} ({self.name}) does not fit the {position.replace('_', ' ')} position "
                f"(it fits: {', '.join(self.positions)}); choose one listed by `station catalog list --position "
                f"{position}`"
            )
        return self.positions[position]


@dataclass(frozen=True)
class SuspensionCatalog:
    entries: dict[str, SuspensionEntry] = field(default_factory=dict)
    files: tuple[str, ...] = ()

    def for_position(self, position: str) -> list[SuspensionEntry]:
        return [e for e in self.entries.values() if e.fits(position)]

    def get(self, ident: str) -> SuspensionEntry:
        """Entry by id or alias (case, spaces and dashes are free). Raises SuspensionError."""
        key = _norm(ident)
        for e in self.entries.values():
            if key == _norm(e.id) or key in (_norm(a) for a in e.aliases):
                return e
        import difflib

        names = [e.id for e in self.entries.values()] + [a for e in self.entries.values() for a in e.aliases]
        close = difflib.get_close_matches(str(ident), names, n=3, cutoff=0.4)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        raise SuspensionError(
            f"unknown suspension id {ident!r}{hint} (list them with `station catalog list`, or enter the spring "
            "curve or leaf-spring dimensions instead)"
        )


def _norm(s: str) -> str:
    return re.sub(r"[\s_\-]+", "", str(s).lower())


def _float(
    x: Any, where: str, *, positive: bool = False, non_negative: bool = False, limit: float | None = None
) -> float:
    """A finite number (|x| <= limit if given); huge integers, NaN and infinity refused."""
    x = number(x, where, SuspensionError, lo=None if limit is None else -limit, hi=limit)
    if positive and not x > 0:
        raise SuspensionError(f"{where}: must be positive, got {x!r}")
    if non_negative and x < 0:
        raise SuspensionError(f"{where}: must not be negative, got {x!r}")
    return float(x)


def validated_table(
    deflection_m: Sequence[float], force_n: Sequence[float], where: str, static_load_n: float | None = None
) -> SpringTable:
    """A SpringTable from lists (m, N), with the checks of the catalogue format: strictly increasing
    deflection, non-decreasing force, and (if given) a load-carrying segment of positive slope at the
    static load of one spring."""
    if len(deflection_m) > 1000:
        raise SuspensionError(f"{where}: {len(deflection_m)} points: a spring curve has a few dozen at most")
    d = [_float(x, f"{where}.deflection_m[{i}]", limit=SPRING_MAX_DEFLECTION_M) for i, x in enumerate(deflection_m)]
    f = [_float(x, f"{where}.force_n[{i}]", limit=SPRING_MAX_FORCE_N) for i, x in enumerate(force_n)]
    try:
        table = SpringTable(tuple(d), tuple(f))
        if static_load_n is not None:
            table.static_deflection(static_load_n)
    except VehicleError as exc:
        raise SuspensionError(f"{where}: {exc}") from None
    if static_load_n is not None and max(f) < 0.5 * static_load_n:
        raise SuspensionError(
            f"{where}: the largest force {max(f):.0f} N is far below the static load of one spring "
            f"{static_load_n:.0f} N at the reference rating: check the units (N, not kN or lb)"
        )
    return table


def _entry_from(raw: Mapping[str, Any], where: str, file: str) -> SuspensionEntry:
    allowed = {"id", "name", "kind", "typical", "positions", "source", "aliases", "note", *POSITIONS}
    extra = set(raw) - allowed
    if extra:
        raise SuspensionError(f"{where}: unknown key(s) {', '.join(sorted(extra))}")
    ident = raw.get("id")
    if not isinstance(ident, str) or not _SLUG.match(ident):
        raise SuspensionError(f"{where}: id must be a short lower-case slug such as 'steel-multileaf', got {ident!r}")
    where = f"{where} ({ident})"
    kind = raw.get("kind")
    if kind not in KINDS:
        raise SuspensionError(f"{where}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    positions = raw.get("positions")
    if not isinstance(positions, list) or not positions or set(positions) - set(POSITIONS):
        raise SuspensionError(f"{where}: positions must list one or more of {', '.join(POSITIONS)}")
    typical = raw.get("typical", False)
    if not isinstance(typical, bool):
        raise SuspensionError(f"{where}: typical must be true or false")
    pdata: dict[str, PositionData] = {}
    for pos in positions:
        p = raw.get(pos)
        pw = f"{where}.{pos}"
        if not isinstance(p, Mapping):
            raise SuspensionError(f"{where}: lists position {pos} but has no [{pos}] table with its spring curve")
        extra = set(p) - {
            "reference_rating_kg",
            "deflection_m",
            "force_n",
            "aux_roll_stiffness_nm_per_rad",
            "spring_spacing_m",
        }
        if extra:
            raise SuspensionError(f"{pw}: unknown key(s) {', '.join(sorted(extra))} (units are SI: *_m, *_n, *_kg)")
        rating = _float(p.get("reference_rating_kg"), f"{pw}.reference_rating_kg", positive=True)
        d, f = p.get("deflection_m"), p.get("force_n")
        if not isinstance(d, list) or not isinstance(f, list):
            raise SuspensionError(f"{pw}: deflection_m and force_n must be lists of numbers (m and N, one spring)")
        table = validated_table(d, f, pw, static_load_n=rating * G0 / 2.0)
        sp = p.get("spring_spacing_m")
        pdata[pos] = PositionData(
            table=table,
            reference_rating_kg=rating,
            aux_roll_stiffness_nm_per_rad=_float(
                p.get("aux_roll_stiffness_nm_per_rad", 0.0), f"{pw}.aux_roll_stiffness_nm_per_rad", non_negative=True
            ),
            spring_spacing_m=None if sp is None else _float(sp, f"{pw}.spring_spacing_m", positive=True),
        )
    aliases = raw.get("aliases", [])
    if not isinstance(aliases, list) or not all(isinstance(a, str) for a in aliases):
        raise SuspensionError(f"{where}: aliases must be a list of strings")
    return SuspensionEntry(
        id=ident,
        name=str(raw.get("name", ident)),
        kind=kind,
        typical=typical,
        positions=pdata,
        source=str(raw.get("source", "")),
        aliases=tuple(aliases),
        note=str(raw.get("note", "")),
        file=file,
    )


def load_suspension_file(path: str | Path) -> list[SuspensionEntry]:
    """Read and validate one catalogue file."""
    p = Path(path)
    data = read_toml(p, "suspension catalogue", SuspensionError)
    if data.get("units") != "SI":
        raise SuspensionError(f'suspension catalogue {p}: set units = "SI" (m, N, kg, N.m/rad) at the top')
    raw = data.get("suspension", [])
    if not isinstance(raw, list):
        raise SuspensionError(f"suspension catalogue {p}: entries must be [[suspension]] tables")
    return [_entry_from(e, f"{p}: [[suspension]] #{k + 1}", str(p)) for k, e in enumerate(raw)]


def load_suspension_catalog(paths: Iterable[str | Path] | None = None) -> SuspensionCatalog:
    """The bundled catalogue plus the station's local file if present (or the given files, in order).
    An id or alias used twice is an error."""
    files = [SUSPENSION_CATALOG_PATH] + ([LOCAL_CATALOG_PATH] if LOCAL_CATALOG_PATH.exists() else [])
    files_p = [Path(x) for x in paths] if paths is not None else files
    entries: dict[str, SuspensionEntry] = {}
    names: dict[str, str] = {}
    for f in files_p:
        for e in load_suspension_file(f):
            for n in (e.id, *e.aliases):
                if _norm(n) in names:
                    raise SuspensionError(
                        f"{f}: suspension {n!r} is already defined in {names[_norm(n)]}; give the entry another id"
                    )
                names[_norm(n)] = str(f)
            entries[e.id] = e
    return SuspensionCatalog(entries, tuple(str(f) for f in files_p))


_DEFAULT: SuspensionCatalog | None = None


def default_suspension_catalog() -> SuspensionCatalog:
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_suspension_catalog()
    return _DEFAULT


# --- springs without catalogue data ---------------------------------------------------------------


def leaf_spring_rate_n_per_m(
    length_m: float,
    width_m: float,
    thickness_m: float,
    leaves: int,
    full_length_leaves: int = 0,
    e_pa: float = STEEL_E_PA,
) -> float:
    """Rate (N/m) of one semi-elliptic multi-leaf spring loaded at its centre (formula in the module doc).
    length_m: span between eye centres; leaves: total number; full_length_leaves: how many are full length."""
    for name, x in (("length_m", length_m), ("width_m", width_m), ("thickness_m", thickness_m)):
        _float(x, f"leaf spring {name}", positive=True)
    if not isinstance(leaves, int) or leaves < 1:
        raise SuspensionError(f"leaf spring: number of leaves must be a whole number >= 1, got {leaves!r}")
    if not isinstance(full_length_leaves, int) or not 0 <= full_length_leaves <= leaves:
        raise SuspensionError("leaf spring: full_length_leaves must be between 0 and the number of leaves")
    if length_m not in LEAF_LENGTH_M or width_m not in LEAF_WIDTH_M or thickness_m not in LEAF_THICKNESS_M:
        raise SuspensionError(
            f"leaf spring dimensions look wrong (span {length_m} m, width {width_m} m, thickness {thickness_m} m): "
            "enter them in metres (e.g. span 1.2, width 0.076, thickness 0.016)"
        )
    ng = leaves - full_length_leaves
    return 4.0 * e_pa * width_m * thickness_m**3 * (3 * full_length_leaves + 2 * ng) / (3.0 * length_m**3)


def linear_table(rate_n_per_m: float, max_deflection_m: float) -> SpringTable:
    """A straight-line spring table through the origin, +-max_deflection_m (m), rate in N/m."""
    d = max_deflection_m
    return SpringTable((-d, 0.0, d), (-rate_n_per_m * d, 0.0, rate_n_per_m * d))


def front_spring_table(front_axle_capacity_kg: float) -> SpringTable:
    """Section 3.8: linear front spring from the axle suspension capacity (kg) and 10 cm deflection at it.
    Per spring: k = capacity g / 2 / 0.10 m."""
    _float(front_axle_capacity_kg, "front axle capacity (kg)", positive=True)
    k = front_axle_capacity_kg * G0 / 2.0 / FRONT_DEFLECTION_AT_RATING_M
    return linear_table(k, FRONT_DEFLECTION_AT_RATING_M)


def leaf_spring_table(dims: Mapping[str, float]) -> SpringTable:
    """Linear table from leaf dimensions: keys length_m, width_m, thickness_m, leaves, [full_length_leaves]."""
    missing = [k for k in ("length_m", "width_m", "thickness_m", "leaves") if k not in dims]
    if missing:
        raise SuspensionError(f"leaf spring: missing {', '.join(missing)} (span between eyes, leaf width, thickness)")
    counts: list[int] = []
    for key in ("leaves", "full_length_leaves"):
        x = dims.get(key, 0)
        if isinstance(x, bool) or not isinstance(x, (int, float)) or float(x) != int(x):
            raise SuspensionError(f"leaf spring: {key} must be a whole number, got {x!r}")
        counts.append(int(x))
    k = leaf_spring_rate_n_per_m(
        float(dims["length_m"]), float(dims["width_m"]), float(dims["thickness_m"]), counts[0], counts[1]
    )
    return linear_table(k, 0.15)
