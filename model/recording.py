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

FORMAT_NAME = "tiltdeck-recording"
FORMAT_VERSION = 1
GROUP_NAMES = ("front", "tractor_rear", "trailer")
CHANNELS = ("high_front_n", "high_rear_n", "low_front_n", "low_rear_n")


class RecordingError(ValueError):
    """A recording file is malformed; the message says where and what to do."""

    def __init__(self, message: str):
        super().__init__(message)
        self.user_message = message


@dataclass(frozen=True)
class AxleGeometry:
    """One axle as decoded from the switch strip (or entered). Lengths in m."""

    track_m: float  # between dual centres (report convention) or single-tyre centres
    dual_spacing_m: float  # 0 for single tyres
    tyres_per_side: int  # 1 or 2
    inner_half_track_m: float  # half distance between inner tyre centres (the model's T)
    spacing_to_previous_m: float | None = None  # longitudinal distance to the axle before, if known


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


def _num(x: Any, where: str, *, positive: bool = False, allow_none: bool = False) -> float:
    if x is None and allow_none:
        return math.nan
    if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(float(x)):
        raise RecordingError(f"{where}: expected a finite number, got {x!r}")
    if positive and not x > 0:
        raise RecordingError(f"{where}: must be positive, got {x!r}")
    return float(x)


def _tilt_from(d: Mapping[str, Any], where: str) -> TiltSamples:
    keys = ("t_s", "theta_deg", *CHANNELS, "direction")
    missing = [k for k in keys if k not in d]
    if missing:
        raise RecordingError(f"{where}: missing column(s) {', '.join(missing)}")
    cols: dict[str, Sequence[Any]] = {k: d[k] for k in keys}
    n = len(cols["t_s"])
    for k, v in cols.items():
        if not isinstance(v, list) or len(v) != n:
            raise RecordingError(f"{where}: column {k} must be a list of {n} values")
    for k in ("t_s", "theta_deg", *CHANNELS):
        for i, x in enumerate(cols[k]):
            _num(x, f"{where}.{k}[{i}]")
    for i, x in enumerate(cols["direction"]):
        if x not in ("up", "down", "hold"):
            raise RecordingError(f"{where}.direction[{i}]: expected up, down or hold, got {x!r}")
    return TiltSamples(
        **{k: tuple(float(x) for x in cols[k]) for k in ("t_s", "theta_deg", *CHANNELS)},
        direction=tuple(cols["direction"]),
    )


def recording_from_dict(d: Mapping[str, Any], source: str = "recording") -> Recording:
    if d.get("format") != FORMAT_NAME:
        raise RecordingError(f"{source}: not a {FORMAT_NAME} file (format = {d.get('format')!r})")
    if d.get("version") != FORMAT_VERSION:
        raise RecordingError(
            f"{source}: recording version {d.get('version')!r} is not supported (this software reads "
            f"version {FORMAT_VERSION}); export it again with a matching station version"
        )
    for key in ("station", "inspection", "groups", "entries"):
        if key not in d:
            raise RecordingError(f"{source}: missing '{key}'")
    groups: list[GroupRecord] = []
    for k, g in enumerate(d["groups"]):
        where = f"{source}: groups[{k}]"
        if not isinstance(g, Mapping):
            raise RecordingError(f"{where}: not an object")
        name = g.get("name")
        if name not in GROUP_NAMES:
            raise RecordingError(f"{where}: name must be one of {', '.join(GROUP_NAMES)}, got {name!r}")
        axles = []
        for j, a in enumerate(g.get("axles", [])):
            aw = f"{where}.axles[{j}]"
            tps = a.get("tyres_per_side")
            if tps not in (1, 2):
                raise RecordingError(f"{aw}: tyres_per_side must be 1 or 2, got {tps!r}")
            stp = a.get("spacing_to_previous_m")
            axles.append(
                AxleGeometry(
                    track_m=_num(a.get("track_m"), f"{aw}.track_m", positive=True),
                    dual_spacing_m=_num(a.get("dual_spacing_m"), f"{aw}.dual_spacing_m"),
                    tyres_per_side=tps,
                    inner_half_track_m=_num(a.get("inner_half_track_m"), f"{aw}.inner_half_track_m", positive=True),
                    spacing_to_previous_m=None if stp is None else _num(stp, f"{aw}.spacing_to_previous_m"),
                )
            )
        if not axles:
            raise RecordingError(f"{where}: no axles")
        tilt = g.get("tilt")
        groups.append(
            GroupRecord(
                name=name,
                axles=tuple(axles),
                zero_high_n=_num(g.get("zero_high_n"), f"{where}.zero_high_n"),
                zero_low_n=_num(g.get("zero_low_n"), f"{where}.zero_low_n"),
                tilt=None if tilt is None else _tilt_from(tilt, f"{where}.tilt"),
                skipped_reason=g.get("skipped_reason"),
            )
        )
    e = d["entries"]
    if not isinstance(e, Mapping):
        raise RecordingError(f"{source}: entries must be an object")
    allowed = {f for f in OperatorEntries.__dataclass_fields__}
    extra = set(e) - allowed
    if extra:
        raise RecordingError(f"{source}: unknown key(s) in entries: {', '.join(sorted(extra))}")
    entries = OperatorEntries(**dict(e))
    return Recording(
        station=dict(d["station"]),
        inspection=dict(d["inspection"]),
        groups=tuple(groups),
        entries=entries,
        strip_events=tuple(d.get("strip_events", ())),
        truth=d.get("truth"),
    )


def loads_recording(text: str, source: str = "recording") -> Recording:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(d, Mapping):
        raise RecordingError(f"{source}: top level must be a JSON object")
    return recording_from_dict(d, source)


def load_recording(path: str | Path) -> Recording:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecordingError(f"cannot read recording {p}: {exc.strerror}") from None
    return loads_recording(text, str(p))
