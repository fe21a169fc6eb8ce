"""Station configuration: config/station.toml loaded and validated into frozen dataclasses.

Every value is SI and its name carries its unit (``_m``, ``_n``, ``_deg``, ``_s``, ``_ms``, ``_g``). A bad file gets
a ``StationConfigError`` naming the key ("[drive] node_id: ...") and saying what to do.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

from model.inputs import UserInputError, number, plain_text, read_toml
from model.rollmodel import CONVENTIONS

DEFAULT_PATH = Path(__file__).resolve().parent.parent / "config" / "station.toml"
HARD_MAX_ANGLE_DEG = 7.5


class StationConfigError(UserInputError):
    """A station config that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class StationInfo:
    id: str = "station-1"
    name: str = "Tilt-deck station"
    location: str = ""  # where the deck stands (on the ticket), e.g. "SH1 Bombay weigh station"
    timezone: str = ""  # IANA zone for the ticket's local time, e.g. "Pacific/Auckland" ("": the host's zone)
    data_dir: str = ""  # the station's own files (supervisor PIN): "" = $TILTDECK_DATA_DIR or ~/.local/share/tiltdeck


@dataclass(frozen=True)
class HardwareConfig:
    kind: str = "sim"  # "sim" | "canopen+serial"
    can_interface: str = "socketcan"
    can_channel: str = "can0"
    can_bitrate: int = 250_000
    serial_port: str = "/dev/ttyUSB0"
    serial_baud: int = 115_200
    time_scale: float = 1.0  # sim only: data time / wall time


@dataclass(frozen=True)
class DriveConfig:
    node_id: int = 5
    heartbeat_ms: int = 100
    max_velocity_m_s: float = 0.02
    master_node_id: int = 127  # the station's own heartbeat (0x700 + id), consumed by the drive (0 = off)
    consumer_timeout_ms: int = 300  # the drive faults (EMCY 0x8130) when the station's heartbeat stops this long


@dataclass(frozen=True)
class InclinometerConfig:
    node_id: int = 16
    heartbeat_ms: int = 100


@dataclass(frozen=True)
class StripConfig:
    node_id: int = 32
    heartbeat_ms: int = 100
    switches: int = 256
    pitch_m: float = 0.012
    first_switch_y_m: float = -1.53  # lateral position of switch 0 from the deck centre line


@dataclass(frozen=True)
class LoadcellConfig:
    high_front: int = 0  # indicator channel under each pad corner
    high_rear: int = 1
    low_front: int = 2
    low_rear: int = 3
    full_scale_n: float = 100_000.0
    rate_hz: int = 100

    @property
    def channel_map(self) -> tuple[int, int, int, int]:
        """Indicator channel of (high_front, high_rear, low_front, low_rear)."""
        return (self.high_front, self.high_rear, self.low_front, self.low_rear)


@dataclass(frozen=True)
class DeckConfig:
    lever_arm_m: float = 2.0  # pivot to jack attachment
    jack_base_x_m: float = 2.0  # jack base from the pivot, across the deck
    jack_base_y_m: float = -1.2  # jack base from the pivot, vertical (below: < 0)
    stroke_at_level_m: float = 0.1
    max_angle_deg: float = 7.5  # hard limit, <= 7.5
    strip_x_m: float = 3.0  # strip centre along the deck from the deck's entry edge
    scale_start_x_m: float = 4.0
    scale_end_x_m: float = 12.0
    pad_tare_high_n: float = 8000.0
    pad_tare_low_n: float = 8000.0

    @property
    def max_angle_rad(self) -> float:
        return math.radians(self.max_angle_deg)


@dataclass(frozen=True)
class TiltConfig:
    target_deg: float = 6.0
    rate_deg_s: float = 0.25
    hold_s: float = 2.0


@dataclass(frozen=True)
class SafetySettings:
    high_side_min_share: float = 0.10
    lift_margin_deg: float = 0.5
    standstill_window_s: float = 1.0
    standstill_max_std_n: float = 150.0
    standstill_release_s: float = 0.5
    creep_total_frac: float = 0.02
    creep_front_share: float = 0.01
    cargo_shift_share: float = 0.03
    angle_disagreement_deg: float = 0.4
    estop_input: str = ""  # name of the digital input wired to the e-stop ("" = none)
    heartbeat_timeout_ms: int = 250


@dataclass(frozen=True)
class Threshold:
    """Static rollover threshold in g below which a vehicle class fails, with its source."""

    threshold_g: float
    source: str


@dataclass(frozen=True)
class VerdictConfig:
    # "threshold" (the only one): PASS when the lower 95% bound reaches the class threshold, FAIL when the upper
    # bound is below it, otherwise REFER
    policy: str = "threshold"
    confidence: float = 0.95


@dataclass(frozen=True)
class TicketConfig:
    backend: str = "file"  # "file" | "lp" | "escpos"
    directory: str = "tickets"


@dataclass(frozen=True)
class CalibrationConfig:
    interval_days: float = 30.0  # a calibration older than this is overdue
    overdue: str = "warn"  # "warn": inspect with a warning on the ticket | "refuse": no inspection until calibrated


@dataclass(frozen=True)
class ModelSettings:
    # the roll model's conventions (model.rollmodel.CONVENTIONS): "report" is the report's listing
    conventions: str = "report"


@dataclass(frozen=True)
class LogConfig:
    url: str = "sqlite:///station-log.sqlite"


@dataclass(frozen=True)
class FleetConfig:
    # the office database the console uploads to in the background (docs/fleet.md); "": no upload
    office_url: str = ""
    interval_s: float = 30.0  # s between upload rounds (sooner while records are pending and the office answers)


DEFAULT_THRESHOLDS: dict[str, Threshold] = {
    "general": Threshold(0.35, "NZ Heavy Vehicle Static Roll Threshold (VDAM Rule); Australian PBS standard"),
    "dangerous_goods": Threshold(0.40, "NZ VDAM Rule, dangerous goods tankers; Australian PBS"),
    "bus": Threshold(0.40, "NZ VDAM Rule, buses"),
}


@dataclass(frozen=True)
class StationConfig:
    station: StationInfo
    hardware: HardwareConfig
    drive: DriveConfig
    inclinometer: InclinometerConfig
    strip: StripConfig
    loadcells: LoadcellConfig
    deck: DeckConfig
    tilt: TiltConfig
    safety: SafetySettings
    thresholds: Mapping[str, Threshold]
    verdict: VerdictConfig
    ticket: TicketConfig
    log: LogConfig
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    model: ModelSettings = field(default_factory=ModelSettings)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    source: str = "<defaults>"


T = TypeVar("T")


def _section(cls: type[T], data: Any, name: str, src: str) -> T:
    if data is None:
        return cls()
    if not isinstance(data, Mapping):
        raise StationConfigError(f"{src}: [{name}] must be a table")
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise StationConfigError(f"{src}: [{name}] unknown key(s) {unknown}; known keys: {sorted(known)}")
    kwargs: dict[str, Any] = {}
    defaults = cls()
    for key, value in data.items():
        want = type(getattr(defaults, key))
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = number(value, f"{src}: [{name}] {key}", StationConfigError)
        if not isinstance(value, want) or (want is int and isinstance(value, bool)):
            raise StationConfigError(
                f"{src}: [{name}] {key} = {value!r}: expected {want.__name__} (default {getattr(defaults, key)!r})"
            )
        if isinstance(value, float) and not math.isfinite(value):
            raise StationConfigError(f"{src}: [{name}] {key} must be a finite number")
        if isinstance(value, str):
            value = plain_text(value, f"{src}: [{name}] {key}", StationConfigError, max_len=1000)
        kwargs[key] = value
    return cls(**kwargs)


def _check(cond: bool, src: str, key: str, message: str) -> None:
    if not cond:
        raise StationConfigError(f"{src}: {key} {message}")


# Allowed range of every value a guard depends on (docs/hardware.md, "Safety settings"): outside it a guard is
# as good as off (or trips on noise), so the station refuses the file. (section, key) -> (low, high, what).
SAFETY_RANGES: dict[tuple[str, str], tuple[float, float, str]] = {
    ("safety", "high_side_min_share"): (0.05, 0.30, "high-side share H/(H+L) that stops a tilt"),
    ("safety", "lift_margin_deg"): (0.1, 2.0, "deg: the lift-trend guard's margin"),
    ("safety", "standstill_window_s"): (0.5, 5.0, "s of standstill before weighing or tilting"),
    ("safety", "standstill_max_std_n"): (10.0, 1000.0, "N: scale-total std that still counts as standstill"),
    ("safety", "standstill_release_s"): (0.1, 2.0, "s the motion test must fail before a standstill is lost"),
    ("safety", "creep_total_frac"): (0.005, 0.10, "relative change of the scale total that is creep"),
    ("safety", "creep_front_share"): (0.005, 0.10, "change of the front-cell share that is creep"),
    ("safety", "cargo_shift_share"): (0.005, 0.10, "jump of H/(H+L) off its trend that is a cargo shift"),
    ("safety", "angle_disagreement_deg"): (0.1, 1.0, "deg between inclinometer and jacks"),
    ("safety", "heartbeat_timeout_ms"): (50.0, 2000.0, "ms without a device's heartbeat or data"),
    ("drive", "max_velocity_m_s"): (0.001, 0.05, "m/s of jack stroke"),
    ("drive", "consumer_timeout_ms"): (50.0, 2000.0, "ms: the drive's own watch on the station's heartbeat"),
    ("loadcells", "rate_hz"): (10.0, 1000.0, "Hz of load-cell frames"),
    ("loadcells", "full_scale_n"): (1e3, 1e6, "N per cell"),
    ("tilt", "hold_s"): (0.0, 60.0, "s held at the tilt angle"),
}


def _validate_ranges(c: StationConfig) -> None:
    for (section, key), (lo, hi, what) in SAFETY_RANGES.items():
        v = getattr(getattr(c, section), key)
        _check(
            lo <= v <= hi,
            c.source,
            f"[{section}] {key}",
            f"= {v!r} is outside its allowed range {lo:g}..{hi:g} ({what}); see docs/hardware.md, Safety settings",
        )


def _validate(c: StationConfig) -> None:
    s = c.source
    _validate_ranges(c)
    _check(
        c.safety.standstill_release_s < c.safety.standstill_window_s,
        s,
        "[safety] standstill_release_s",
        f"= {c.safety.standstill_release_s!r} must be shorter than standstill_window_s "
        f"({c.safety.standstill_window_s!r}): a load step at rest must still end the standstill",
    )
    _check(c.hardware.kind in ("sim", "canopen+serial"), s, "[hardware] kind", "must be 'sim' or 'canopen+serial'")
    _check(c.hardware.time_scale > 0, s, "[hardware] time_scale", "must be > 0")
    ids = {"[drive] node_id": c.drive.node_id, "[inclinometer] node_id": c.inclinometer.node_id}
    ids["[strip] node_id"] = c.strip.node_id
    for key, nid in ids.items():
        _check(1 <= nid <= 127, s, key, f"= {nid} must be a CANopen node id 1..127")
    _check(len(set(ids.values())) == 3, s, "node_id", f"values must differ between devices, got {ids}")
    m = c.drive.master_node_id
    _check(m == 0 or (1 <= m <= 127 and m not in ids.values()), s, "[drive] master_node_id", "must be 0 or a free id")
    _check(
        c.drive.consumer_timeout_ms > c.drive.heartbeat_ms, s, "[drive] consumer_timeout_ms", "must exceed heartbeat_ms"
    )
    for key, ms in (
        ("[drive] heartbeat_ms", c.drive.heartbeat_ms),
        ("[inclinometer] heartbeat_ms", c.inclinometer.heartbeat_ms),
    ):
        _check(10 <= ms <= 1000, s, key, f"= {ms} must be in 10..1000 ms")
    _check(
        c.strip.switches > 0 and c.strip.switches % 8 == 0, s, "[strip] switches", "must be a positive multiple of 8"
    )
    _check(c.strip.pitch_m > 0, s, "[strip] pitch_m", "must be > 0")
    chans = c.loadcells.channel_map
    _check(sorted(chans) == [0, 1, 2, 3], s, "[loadcells] channels", f"must use each of 0..3 once, got {chans}")
    _check(c.loadcells.full_scale_n > 0, s, "[loadcells] full_scale_n", "must be > 0")
    d = c.deck
    _check(
        0 < d.max_angle_deg <= HARD_MAX_ANGLE_DEG,
        s,
        "[deck] max_angle_deg",
        f"= {d.max_angle_deg} must be in (0, {HARD_MAX_ANGLE_DEG}]",
    )
    _check(d.lever_arm_m > 0, s, "[deck] lever_arm_m", "must be > 0")
    _check(d.jack_base_y_m < 0, s, "[deck] jack_base_y_m", "must be < 0 (the jack base is below the pivot)")
    _check(d.scale_end_x_m > d.scale_start_x_m, s, "[deck] scale_end_x_m", "must be greater than scale_start_x_m")
    _check(d.strip_x_m < d.scale_start_x_m, s, "[deck] strip_x_m", "must lie before the scale (< scale_start_x_m)")
    _check(d.pad_tare_high_n >= 0 and d.pad_tare_low_n >= 0, s, "[deck] pad_tare_*_n", "must be >= 0")
    t = c.tilt
    _check(
        0 < t.target_deg < d.max_angle_deg, s, "[tilt] target_deg", f"= {t.target_deg} must be in (0, max_angle_deg)"
    )
    _check(0 < t.rate_deg_s <= 1.0, s, "[tilt] rate_deg_s", f"= {t.rate_deg_s} must be in (0, 1]")
    _check(t.hold_s >= 0, s, "[tilt] hold_s", "must be >= 0")
    sf = c.safety
    _check(0 < sf.high_side_min_share < 0.5, s, "[safety] high_side_min_share", "must be in (0, 0.5)")
    _check(sf.heartbeat_timeout_ms > 0, s, "[safety] heartbeat_timeout_ms", "must be > 0")
    for name, th in c.thresholds.items():
        _check(0.1 <= th.threshold_g <= 1.0, s, f"[thresholds.{name}] threshold_g", "must be in [0.1, 1.0] g")
        _check(bool(th.source.strip()), s, f"[thresholds.{name}] source", "must name the rule it comes from")
    _check("general" in c.thresholds, s, "[thresholds]", "needs at least the 'general' class")
    _check(c.ticket.backend in ("file", "lp", "escpos"), s, "[ticket] backend", "must be 'file', 'lp' or 'escpos'")
    _check(c.verdict.policy in ("threshold",), s, "[verdict] policy", "must be 'threshold'")
    _check(0.5 <= c.verdict.confidence < 1.0, s, "[verdict] confidence", "must be in [0.5, 1)")
    _check(c.calibration.interval_days > 0, s, "[calibration] interval_days", "must be > 0 days")
    _check(c.calibration.overdue in ("warn", "refuse"), s, "[calibration] overdue", "must be 'warn' or 'refuse'")
    _check(0 < c.fleet.interval_s <= 86400, s, "[fleet] interval_s", "must be in (0, 86400] s")
    _check(c.model.conventions in CONVENTIONS, s, "[model] conventions", f"must be one of {sorted(CONVENTIONS)}")


def _thresholds(data: Any, src: str) -> dict[str, Threshold]:
    if data is None:
        return dict(DEFAULT_THRESHOLDS)
    if not isinstance(data, Mapping):
        raise StationConfigError(f"{src}: [thresholds] must be a table of vehicle classes")
    out: dict[str, Threshold] = {}
    for cls_name, entry in data.items():
        if not isinstance(entry, Mapping) or set(entry) != {"threshold_g", "source"}:
            raise StationConfigError(f"{src}: [thresholds.{cls_name}] needs exactly threshold_g and source")
        g, source = entry["threshold_g"], entry["source"]
        if not isinstance(g, (int, float)) or isinstance(g, bool) or not isinstance(source, str):
            raise StationConfigError(f"{src}: [thresholds.{cls_name}] threshold_g must be a number, source a string")
        g = number(g, f"{src}: [thresholds.{cls_name}] threshold_g", StationConfigError)
        out[str(cls_name)] = Threshold(g, source)
    return out


SECTIONS = ("station", "hardware", "drive", "inclinometer", "strip", "loadcells", "deck", "tilt", "safety",
            "thresholds", "verdict", "ticket", "log", "calibration", "model", "fleet")  # fmt: skip


def station_config_from_mapping(data: Mapping[str, Any], source: str = "<mapping>") -> StationConfig:
    """Validate a parsed TOML document into a StationConfig."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise StationConfigError(f"{source}: unknown section(s) {unknown}; known: {list(SECTIONS)}")
    cfg = StationConfig(
        station=_section(StationInfo, data.get("station"), "station", source),
        hardware=_section(HardwareConfig, data.get("hardware"), "hardware", source),
        drive=_section(DriveConfig, data.get("drive"), "drive", source),
        inclinometer=_section(InclinometerConfig, data.get("inclinometer"), "inclinometer", source),
        strip=_section(StripConfig, data.get("strip"), "strip", source),
        loadcells=_section(LoadcellConfig, data.get("loadcells"), "loadcells", source),
        deck=_section(DeckConfig, data.get("deck"), "deck", source),
        tilt=_section(TiltConfig, data.get("tilt"), "tilt", source),
        safety=_section(SafetySettings, data.get("safety"), "safety", source),
        thresholds=_thresholds(data.get("thresholds"), source),
        verdict=_section(VerdictConfig, data.get("verdict"), "verdict", source),
        ticket=_section(TicketConfig, data.get("ticket"), "ticket", source),
        log=_section(LogConfig, data.get("log"), "log", source),
        calibration=_section(CalibrationConfig, data.get("calibration"), "calibration", source),
        model=_section(ModelSettings, data.get("model"), "model", source),
        fleet=_section(FleetConfig, data.get("fleet"), "fleet", source),
        source=source,
    )
    _validate(cfg)
    return cfg


def load_station_config(path: str | Path | None = None) -> StationConfig:
    """Load and validate the station TOML (default: config/station.toml of this repository)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    try:
        data = read_toml(p, "station config", StationConfigError)
    except StationConfigError as exc:
        if not exc.user_message.startswith("cannot read"):
            raise
        raise StationConfigError(f"{exc.user_message}; pass --config FILE") from None
    return station_config_from_mapping(data, str(p))


def config_hash(config: StationConfig) -> str:
    """sha256 (hex) of what decides a verdict besides the measurements: the station config file, the tyre and
    suspension catalogues and the precision table the analysis reads. Sealed with every result."""
    from model.precision import PRECISION_PATH
    from model.suspensions import CATALOG_DIR

    files = [Path(config.source), *sorted(CATALOG_DIR.glob("*.toml")), PRECISION_PATH]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + b"\0")
        try:
            h.update(f.read_bytes())
        except OSError:
            h.update(b"<missing>")  # defaults, or a file gone: the hash says so rather than failing the seal
        h.update(b"\0")
    return h.hexdigest()
