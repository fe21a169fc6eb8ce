"""The inspection recording: everything one inspection measured and was told (docs/recording-format.md).

A recording is plain JSON. The station log stores exactly this, `station review export` writes it and
`station replay` re-analyses it. SI units throughout; the unit is part of every key name.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .entry_ranges import (
    AXLE_RATING_KG,
    FIFTH_WHEEL_AHEAD_M,
    FRONT_AXLE_CAPACITY_KG,
    LEAF_RANGES,
    SPRING_SPACING_M,
    TRACTOR_WHEELBASE_M,
    EntryRange,
)
from .inputs import ErrorFactory, UserInputError, number, parse_json, plain_text, read_text

FORMAT_NAME = "tiltdeck-recording"
FORMAT_VERSION = 1
GROUP_NAMES = ("front", "tractor_rear", "trailer")
CHANNELS = ("high_front_n", "high_rear_n", "low_front_n", "low_rear_n")


class RecordingError(UserInputError):
    """A recording file is malformed; the message says where and what to do."""


@dataclass(frozen=True)
class AxleGeometry:
    """One axle as decoded from the switch strip (or entered). Lengths in m."""

    track_m: float  # between dual centres (report convention) or single-tyre centres
    dual_spacing_m: float  # 0 for single tyres
    tyres_per_side: int  # 1 or 2
    inner_half_track_m: float  # half distance between inner tyre centres (the model's T)
    spacing_to_previous_m: float | None = None  # longitudinal distance to the axle before, if known
    # distance behind the vehicle's first axle as the strip measured it, and its 95% half-width (None: not measured,
    # e.g. the vehicle stopped between the crossings); the estimate takes the tractor wheelbase from it
    behind_front_m: float | None = None
    behind_front_precision_m: float | None = None


@dataclass(frozen=True)
class TiltSamples:
    """Tilt samples of one group: time (s, device timebase), deck angle (deg), four pad loads (N),
    and the pass each sample belongs to ("up" while tilting, "down" while lowering, "hold")."""

    t_s: tuple[float, ...]
    theta_deg: tuple[float, ...]
    high_front_n: tuple[float, ...]
    high_rear_n: tuple[float, ...]
    low_front_n: tuple[float, ...]
    low_rear_n: tuple[float, ...]
    direction: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.t_s)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[Any]]) -> TiltSamples:
        """From rows (t_s, theta_deg, high_front_n, high_rear_n, low_front_n, low_rear_n, direction), in order."""
        cols = list(zip(*rows, strict=True)) if rows else [()] * 7
        return cls(*(tuple(c) for c in cols))

    @property
    def high_n(self) -> tuple[float, ...]:
        return tuple(a + b for a, b in zip(self.high_front_n, self.high_rear_n, strict=True))

    @property
    def low_n(self) -> tuple[float, ...]:
        return tuple(a + b for a, b in zip(self.low_front_n, self.low_rear_n, strict=True))


@dataclass(frozen=True)
class GroupRecord:
    """One axle group on the scale: its geometry, its zero-tilt loads and (if tilted) its samples."""

    name: str  # one of GROUP_NAMES
    axles: tuple[AxleGeometry, ...]
    zero_high_n: float  # high-side pad load at zero tilt, tare removed, N
    zero_low_n: float  # low-side pad load at zero tilt, tare removed, N
    tilt: TiltSamples | None = None
    skipped_reason: str | None = None  # set when the operator skipped the group's tilt
    # every tilt of the group, in order: attempt, t_start_s, t_end_s, ended_by, used, reason; `tilt` holds the
    # samples of the one marked used (the one the verdict rests on)
    tilt_attempts: tuple[dict[str, Any], ...] = ()

    @property
    def load_n(self) -> float:
        return self.zero_high_n + self.zero_low_n


@dataclass(frozen=True)
class OperatorEntries:
    """What the operator typed. Keys of the dicts are group names."""

    tyres: dict[str, str] = field(default_factory=dict)  # tyre size code per group
    suspensions: dict[str, str] = field(default_factory=dict)  # catalogue id per group (rear groups)
    spring_spacing_m: dict[str, float] = field(default_factory=dict)  # taped, centre to centre
    front_axle_capacity_kg: float | None = None
    axle_rating_kg: dict[str, float] = field(default_factory=dict)  # per axle of the group
    spring_curves: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # deflection_m, force_n
    leaf_springs: dict[str, dict[str, float]] = field(default_factory=dict)  # length_m, width_m, ...
    tractor_size: str = "large"  # "small" | "large": sets the tractor rear sprung mass constant
    trailer_width: str = "wide"  # "wide" (102 in) | "8ft"
    fifth_wheel_ahead_m: float | None = None  # kingpin ahead of the tractor rear group's centre (blank: typical)
    tractor_wheelbase_m: float | None = None  # front axle (twin steer: its group's centre) to the rear group's centre
    # values a supervisor knows for this vehicle (data sheet, a measurement), replacing the station's assumption:
    # symbol (a Vehicle field, SI) -> {"value": x, "source": "where it comes from", "precision_rel": optional}
    known_values: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class Recording:
    station: dict[str, Any]  # id, name, software_version, calibration (free-form), pad_tare_n
    inspection: dict[str, Any]  # id, started_at (ISO 8601), operator, vehicle_id, vehicle_class
    groups: tuple[GroupRecord, ...]
    entries: OperatorEntries
    strip_events: tuple[dict[str, Any], ...] = ()  # raw switch events, if kept: t_s, closed (list[int])
    truth: dict[str, Any] | None = None  # simulated inspections only: the scenario's true values

    def group(self, name: str) -> GroupRecord | None:
        for g in self.groups:
            if g.name == name:
                return g
        return None

    # --- JSON ---------------------------------------------------------------------------
    def to_json_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **d}
        for g in d["groups"]:
            if g["tilt"] is not None:
                g["tilt"] = {k: list(v) for k, v in g["tilt"].items()}
            g["axles"] = list(g["axles"])
        d["groups"] = list(d["groups"])
        d["strip_events"] = list(d["strip_events"])
        return d

    def dumps(self) -> str:
        return json.dumps(self.to_json_dict(), indent=1, sort_keys=True)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.dumps(), encoding="utf-8")


# Plausibility ranges of what a recording holds (SI). A value outside is corruption or a unit error, refused when the
# file is read; single spikes inside them are screened by the analysis (model.cg).
MAX_CHANNEL_N = 1.0e7  # one load-cell channel: no cell reads 1000 t
MAX_ANGLE_DEG = 90.0
MAX_TIME_S = 1.0e9
TRACK_RANGE_M = (1.0, 3.0)  # between dual centres or single-tyre centres
INNER_HALF_TRACK_RANGE_M = (0.2, 1.5)
DUAL_SPACING_RANGE_M = (0.0, 0.6)
AXLE_SPACING_RANGE_M = (0.0, 30.0)
# an axle's distance behind the front axle (m): a long combination's last axle is beyond one spacing's range
BEHIND_FRONT_RANGE_M = (0.0, 60.0)
GROUP_LOAD_RANGE_N = (-1.0e4, 1.0e6)  # one side of one group at zero tilt, tare removed
# the operator's entries are checked against the one table of entry ranges (model.entry_ranges)
LEAF_KEYS = tuple(LEAF_RANGES)  # length_m, width_m, thickness_m, leaves, full_length_leaves
_CHECKED_ENTRIES = frozenset(
    {"tyres", "suspensions", "spring_spacing_m", "axle_rating_kg", "front_axle_capacity_kg", "spring_curves"}
    | {"leaf_springs", "tractor_size", "trailer_width", "known_values", "fifth_wheel_ahead_m", "tractor_wheelbase_m"}
)


def _num(
    x: Any,
    where: str,
    *,
    positive: bool = False,
    allow_none: bool = False,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
) -> float:
    if x is None and allow_none:
        return math.nan
    v = number(x, where, RecordingError, lo=lo, hi=hi, unit=unit)
    if positive and not v > 0:
        raise RecordingError(f"{where}: must be positive, got {v!r}")
    return v


def _opt_m(x: Any, where: str, rng: tuple[float, float] = AXLE_SPACING_RANGE_M) -> float | None:
    """An optional longitudinal distance, m, within ``rng`` (None stays None)."""
    if x is None:
        return None
    return _num(x, where, lo=rng[0], hi=rng[1], unit="m")


def _mapping(x: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(x, Mapping):
        raise RecordingError(f"{where}: expected an object {{...}}, got {type(x).__name__}")
    return x


def _list(x: Any, where: str) -> list[Any]:
    if not isinstance(x, list):
        raise RecordingError(f"{where}: expected a list [...], got {type(x).__name__}")
    return x


def _tilt_from(d: Any, where: str) -> TiltSamples:
    d = _mapping(d, where)
    keys = ("t_s", "theta_deg", *CHANNELS, "direction")
    missing = [k for k in keys if k not in d]
    if missing:
        raise RecordingError(f"{where}: missing column(s) {', '.join(missing)}")
    extra = sorted(set(d) - set(keys))
    if extra:
        raise RecordingError(f"{where}: unknown column(s) {', '.join(extra)}")
    cols: dict[str, Sequence[Any]] = {k: _list(d[k], f"{where}.{k}") for k in keys}
    n = len(cols["t_s"])
    for k, v in cols.items():
        if len(v) != n:
            raise RecordingError(
                f"{where}: column {k} has {len(v)} values, t_s has {n}: every column needs one value per sample"
            )
    limits = {"t_s": (MAX_TIME_S, "s"), "theta_deg": (MAX_ANGLE_DEG, "deg")}
    out: dict[str, tuple[float, ...]] = {}
    for k in ("t_s", "theta_deg", *CHANNELS):
        lim, unit = limits.get(k, (MAX_CHANNEL_N, "N"))
        out[k] = _column(cols[k], f"{where}.{k}", lim, unit)
    for i, x in enumerate(cols["direction"]):
        if not isinstance(x, str) or x not in ("up", "down", "hold"):
            raise RecordingError(f"{where}.direction[{i}]: expected up, down or hold, got {_short(x)}")
    return TiltSamples(**out, direction=tuple(cols["direction"]))


def _column(xs: Sequence[Any], where: str, limit: float, unit: str) -> tuple[float, ...]:
    """A column of finite numbers within +-limit, checked in bulk (types, then one vectorised range test); only a
    column that fails is walked cell by cell, for a message naming the first bad cell."""
    if set(map(type, xs)) <= {int, float}:  # bool is a type of its own: refused
        try:
            arr = np.asarray(xs, dtype=float)
        except OverflowError:  # an integer beyond float range
            arr = None
        if arr is not None and bool(np.all(np.abs(arr) <= limit)):  # NaN fails the test too
            return tuple(arr.tolist())
    for i, x in enumerate(xs):
        number(x, f"{where}[{i}]", RecordingError, lo=-limit, hi=limit, unit=unit)
    raise AssertionError("unreachable")  # pragma: no cover


def _short(x: Any) -> str:
    s = repr(x) if not isinstance(x, int) or abs(x) < 10**30 else "a huge integer"
    return s if len(s) <= 40 else s[:37] + "..."


def _str_dict(x: Any, where: str, keys: Sequence[str], error: ErrorFactory) -> dict[str, str]:
    if not isinstance(x, Mapping):
        raise error(f"{where}: expected a table keyed by group ({', '.join(keys)})")
    out: dict[str, str] = {}
    for g, v in x.items():
        if g not in keys:
            raise error(f"{where}: unknown group {_short(g)}; use {', '.join(keys)}")
        out[g] = plain_text(v, f"{where}.{g}", error, max_len=60)
    return out


def _num_dict(x: Any, where: str, keys: Sequence[str], error: ErrorFactory, rng: EntryRange) -> dict[str, float]:
    if not isinstance(x, Mapping):
        raise error(f"{where}: expected a table keyed by group ({', '.join(keys)})")
    out: dict[str, float] = {}
    for g, v in x.items():
        if g not in keys:
            raise error(f"{where}: unknown group {_short(g)}; use {', '.join(keys)}")
        out[g] = rng.check(v, f"{where}.{g}", error)
    return out


# the assumptions a supervisor may replace with a known value (docs/measurement.md lists their effect)
KNOWN_VALUE_SYMBOLS = frozenset(
    {
        "ZS1",
        "ZS2",
        "R1",
        "R2",
        "R3",
        "HR1",
        "HR2",
        "HR3",
        "Z5",
        "ZFR",
        "WS2",
        "WU1",
        "WU2",
        "WU3",
        "KFR",
        "COULFR",
        "M5",
        "FWR",
        "LASH5",
        "KRS1",
        "KRS2",
        "KRS3",
        "KT11",
        "KT21",
        "KT31",
        "KYT1",
        "KYT2",
        "KYT3",
        "KOVT1",
        "KOVT2",
        "KOVT3",
        "S1",
    }
)


def _known_values(x: Any, where: str, error: ErrorFactory) -> dict[str, dict[str, Any]]:
    if not isinstance(x, Mapping):
        raise error(f"{where}: expected a table keyed by symbol ({', '.join(sorted(KNOWN_VALUE_SYMBOLS))})")
    out: dict[str, dict[str, Any]] = {}
    for sym, kv in x.items():
        if sym not in KNOWN_VALUE_SYMBOLS:
            raise error(
                f"{where}: {_short(sym)} is not an assumption the station makes; use one of "
                f"{', '.join(sorted(KNOWN_VALUE_SYMBOLS))}"
            )
        kw = f"{where}.{sym}"
        if not isinstance(kv, Mapping) or not {"value", "source"} <= set(kv) <= {"value", "source", "precision_rel"}:
            raise error(f"{kw}: needs value (SI) and source (where it comes from), optionally precision_rel")
        src = kv["source"]
        if not isinstance(src, str) or not src.strip() or len(src) > 200:
            raise error(f"{kw}.source: say where the value comes from (at most 200 characters)")
        item: dict[str, Any] = {"value": number(kv["value"], f"{kw}.value", error), "source": src.strip()}
        if "precision_rel" in kv:
            item["precision_rel"] = number(kv["precision_rel"], f"{kw}.precision_rel", error, lo=0.0, hi=1.0)
        out[str(sym)] = item
    return out


def _tilt_attempts(x: Any, where: str) -> tuple[dict[str, Any], ...]:
    out = []
    for k, a in enumerate(_list(x, where)):
        aw = f"{where}[{k}]"
        a = _mapping(a, aw)
        used = a.get("used")
        if not isinstance(used, bool):
            raise RecordingError(f"{aw}.used: must be true or false")
        item: dict[str, Any] = {
            "attempt": int(_num(a.get("attempt"), f"{aw}.attempt", lo=1, hi=1000)),
            "t_start_s": _num(a.get("t_start_s"), f"{aw}.t_start_s"),
            "t_end_s": _num(a.get("t_end_s"), f"{aw}.t_end_s"),
            "ended_by": plain_text(a.get("ended_by", ""), f"{aw}.ended_by", RecordingError, max_len=200),
            "used": used,
            "reason": plain_text(a.get("reason", ""), f"{aw}.reason", RecordingError, max_len=1000),
        }
        out.append(item)
    if sum(1 for a in out if a["used"]) > 1:
        raise RecordingError(f"{where}: more than one attempt is marked used")
    return tuple(out)


def entries_from_mapping(e: Any, where: str = "entries", error: ErrorFactory = RecordingError) -> OperatorEntries:
    """OperatorEntries from a mapping, every value checked for type, shape and plausible range (SI); raises
    `error` naming the key. Used by the recording reader, the scenario loader and the vehicle estimate."""
    if not isinstance(e, Mapping):
        raise error(f"{where}: must be an object")
    allowed = set(OperatorEntries.__dataclass_fields__)
    extra = set(e) - allowed
    if extra:
        raise error(f"{where}: unknown key(s): {', '.join(sorted(map(str, extra)))}")
    g_all, g_rear = GROUP_NAMES, GROUP_NAMES[1:]
    kw: dict[str, Any] = {}
    if "tyres" in e:
        kw["tyres"] = _str_dict(e["tyres"], f"{where}.tyres", g_all, error)
    if "suspensions" in e:
        kw["suspensions"] = _str_dict(e["suspensions"], f"{where}.suspensions", g_all, error)
    if "spring_spacing_m" in e:
        kw["spring_spacing_m"] = _num_dict(
            e["spring_spacing_m"], f"{where}.spring_spacing_m", g_all, error, SPRING_SPACING_M
        )
    if "axle_rating_kg" in e:
        kw["axle_rating_kg"] = _num_dict(e["axle_rating_kg"], f"{where}.axle_rating_kg", g_all, error, AXLE_RATING_KG)
    cap = e.get("front_axle_capacity_kg")
    if cap is not None:
        kw["front_axle_capacity_kg"] = FRONT_AXLE_CAPACITY_KG.check(cap, f"{where}.front_axle_capacity_kg", error)
    for key, rng in (("fifth_wheel_ahead_m", FIFTH_WHEEL_AHEAD_M), ("tractor_wheelbase_m", TRACTOR_WHEELBASE_M)):
        if e.get(key) is not None:
            kw[key] = rng.check(e[key], f"{where}.{key}", error)
    if "known_values" in e:
        kw["known_values"] = _known_values(e["known_values"], f"{where}.known_values", error)
    if "spring_curves" in e:
        curves = e["spring_curves"]
        if not isinstance(curves, Mapping):
            raise error(f"{where}.spring_curves: expected a table keyed by group ({', '.join(g_rear)})")
        kw["spring_curves"] = {}
        for g, c in curves.items():
            cw = f"{where}.spring_curves.{g}"
            if g not in g_rear:
                raise error(f"{where}.spring_curves: unknown group {_short(g)}; use {', '.join(g_rear)}")
            if not isinstance(c, Mapping) or set(c) != {"deflection_m", "force_n"}:
                raise error(f"{cw}: needs exactly deflection_m and force_n (lists, m and N, one spring)")
            cols = {}
            for k in ("deflection_m", "force_n"):
                xs = c[k]
                if not isinstance(xs, (list, tuple)) or len(xs) > 1000:
                    raise error(f"{cw}.{k}: expected a list of at most 1000 numbers")
                cols[k] = [number(x, f"{cw}.{k}[{i}]", error) for i, x in enumerate(xs)]
            kw["spring_curves"][g] = cols
    if "leaf_springs" in e:
        leaves = e["leaf_springs"]
        if not isinstance(leaves, Mapping):
            raise error(f"{where}.leaf_springs: expected a table keyed by group ({', '.join(g_rear)})")
        kw["leaf_springs"] = {}
        for g, dims in leaves.items():
            lw = f"{where}.leaf_springs.{g}"
            if g not in g_rear:
                raise error(f"{where}.leaf_springs: unknown group {_short(g)}; use {', '.join(g_rear)}")
            if not isinstance(dims, Mapping) or set(dims) - set(LEAF_KEYS):
                raise error(f"{lw}: expected a table with keys among {', '.join(LEAF_KEYS)}")
            kw["leaf_springs"][g] = {k: LEAF_RANGES[k].check(v, f"{lw}.{k}", error) for k, v in dims.items()}
    for key, options in (("tractor_size", ("small", "large")), ("trailer_width", ("wide", "8ft"))):
        if key in e:
            if e[key] not in options:
                raise error(f"{where}.{key}: must be {' or '.join(options)}, got {_short(e[key])}")
            kw[key] = e[key]
    if "known_values" in e:
        known = e["known_values"]
        if not isinstance(known, Mapping):
            raise error(f"{where}.known_values: expected a table symbol -> {{value, source}}")
        kw["known_values"] = {}
        for sym, kv in known.items():
            kw_ = f"{where}.known_values.{_short(sym)}"
            if not isinstance(sym, str) or not isinstance(kv, Mapping) or "value" not in kv:
                raise error(f'{kw_}: expected {{value = <number, SI>, source = "..."}}')
            item = dict(kv)
            item["value"] = number(kv["value"], f"{kw_}.value", error)
            if "precision_rel" in kv and kv["precision_rel"] is not None:
                item["precision_rel"] = number(kv["precision_rel"], f"{kw_}.precision_rel", error, lo=0.0, hi=1.0)
            if "source" in kv:
                item["source"] = plain_text(kv["source"], f"{kw_}.source", error, max_len=300)
            kw["known_values"][sym] = item
    for key in set(e) - set(kw) - _CHECKED_ENTRIES:  # fields added later pass as they are; the estimate checks them
        kw[key] = e[key]
    return OperatorEntries(**kw)


def _station(x: Any, where: str) -> dict[str, Any]:
    st = dict(_mapping(x, where))
    tare = st.get("pad_tare_n")
    if isinstance(tare, Mapping):
        for side in ("high", "low"):
            if side in tare:
                _num(tare[side], f"{where}.pad_tare_n.{side}", lo=0.0, hi=MAX_CHANNEL_N, unit="N")
    elif tare is not None:
        _num(tare, f"{where}.pad_tare_n", lo=0.0, hi=MAX_CHANNEL_N, unit="N")
    for k in ("id", "name"):
        if k in st and st[k] is not None:
            plain_text(st[k], f"{where}.{k}", RecordingError, max_len=200)
    return st


def _inspection(x: Any, where: str) -> dict[str, Any]:
    ins = dict(_mapping(x, where))
    for k in ("vehicle_id", "plate", "operator", "vehicle_class"):
        if k in ins and ins[k] is not None:
            plain_text(ins[k], f"{where}.{k}", RecordingError, max_len=200)
    return ins


def recording_from_dict(d: Mapping[str, Any], source: str = "recording") -> Recording:
    if d.get("format") != FORMAT_NAME:
        raise RecordingError(f"{source}: not a {FORMAT_NAME} file (format = {_short(d.get('format'))})")
    if d.get("version") != FORMAT_VERSION or isinstance(d.get("version"), bool):
        raise RecordingError(
            f"{source}: recording version {_short(d.get('version'))} is not supported (this software reads "
            f"version {FORMAT_VERSION}); export it again with a matching station version"
        )
    for key in ("station", "inspection", "groups", "entries"):
        if key not in d:
            raise RecordingError(f"{source}: missing '{key}'")
    groups: list[GroupRecord] = []
    for k, g in enumerate(_list(d["groups"], f"{source}: groups")):
        where = f"{source}: groups[{k}]"
        if not isinstance(g, Mapping):
            raise RecordingError(f"{where}: not an object")
        name = g.get("name")
        if not isinstance(name, str) or name not in GROUP_NAMES:
            raise RecordingError(f"{where}: name must be one of {', '.join(GROUP_NAMES)}, got {_short(name)}")
        if name in (x.name for x in groups):
            raise RecordingError(f"{where}: a second {name} group; each group appears once")
        axles = []
        for j, a in enumerate(_list(g.get("axles", []), f"{where}.axles")):
            aw = f"{where}.axles[{j}]"
            a = _mapping(a, aw)
            tps = a.get("tyres_per_side")
            if isinstance(tps, bool) or tps not in (1, 2):
                raise RecordingError(f"{aw}: tyres_per_side must be 1 or 2, got {_short(tps)}")
            stp = a.get("spacing_to_previous_m")
            axles.append(
                AxleGeometry(
                    track_m=_num(a.get("track_m"), f"{aw}.track_m", lo=TRACK_RANGE_M[0], hi=TRACK_RANGE_M[1], unit="m"),
                    dual_spacing_m=_num(
                        a.get("dual_spacing_m"),
                        f"{aw}.dual_spacing_m",
                        lo=DUAL_SPACING_RANGE_M[0],
                        hi=DUAL_SPACING_RANGE_M[1],
                        unit="m",
                    ),
                    tyres_per_side=tps,
                    inner_half_track_m=_num(
                        a.get("inner_half_track_m"),
                        f"{aw}.inner_half_track_m",
                        lo=INNER_HALF_TRACK_RANGE_M[0],
                        hi=INNER_HALF_TRACK_RANGE_M[1],
                        unit="m",
                    ),
                    spacing_to_previous_m=None
                    if stp is None
                    else _num(
                        stp,
                        f"{aw}.spacing_to_previous_m",
                        lo=AXLE_SPACING_RANGE_M[0],
                        hi=AXLE_SPACING_RANGE_M[1],
                        unit="m",
                    ),
                    behind_front_m=_opt_m(a.get("behind_front_m"), f"{aw}.behind_front_m", BEHIND_FRONT_RANGE_M),
                    behind_front_precision_m=_opt_m(
                        a.get("behind_front_precision_m"), f"{aw}.behind_front_precision_m", BEHIND_FRONT_RANGE_M
                    ),
                )
            )
        if not axles:
            raise RecordingError(f"{where}: no axles")
        if len(axles) > 5:
            raise RecordingError(f"{where}: {len(axles)} axles in one group; a group has at most 5")
        tilt = g.get("tilt")
        reason = g.get("skipped_reason")
        if reason is not None:
            reason = plain_text(reason, f"{where}.skipped_reason", RecordingError, max_len=1000)
        lo, hi = GROUP_LOAD_RANGE_N
        groups.append(
            GroupRecord(
                name=name,
                axles=tuple(axles),
                zero_high_n=_num(g.get("zero_high_n"), f"{where}.zero_high_n", lo=lo, hi=hi, unit="N"),
                zero_low_n=_num(g.get("zero_low_n"), f"{where}.zero_low_n", lo=lo, hi=hi, unit="N"),
                tilt=None if tilt is None else _tilt_from(tilt, f"{where}.tilt"),
                skipped_reason=reason,
                tilt_attempts=_tilt_attempts(g.get("tilt_attempts", []), f"{where}.tilt_attempts"),
            )
        )
    entries = entries_from_mapping(d["entries"], f"{source}: entries")
    strip = _list(d.get("strip_events", []), f"{source}: strip_events")
    truth = d.get("truth")
    if truth is not None:
        _mapping(truth, f"{source}: truth")
    return Recording(
        station=_station(d["station"], f"{source}: station"),
        inspection=_inspection(d["inspection"], f"{source}: inspection"),
        groups=tuple(groups),
        entries=entries,
        strip_events=tuple(strip),
        truth=truth,
    )


def loads_recording(text: str, source: str = "recording") -> Recording:
    d = parse_json(text, source, RecordingError)
    if not isinstance(d, Mapping):
        raise RecordingError(f"{source}: top level must be a JSON object")
    return recording_from_dict(d, source)


def load_recording(path: str | Path) -> Recording:
    p = Path(path)
    return loads_recording(read_text(p, "recording", RecordingError), str(p))
