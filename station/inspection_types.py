"""The inspection's data: its settings (``InspectionConfig``), the names it shares with the log and the ticket,
the console's immutable views (``InspectionView``) and one axle group's progress (``GroupProgress``). SI units
(angles rad, loads N, s)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from model.recording import GROUP_NAMES, AxleGeometry, TiltSamples
from model.units import DEG
from model.verdict import Verdict

from .errors import InputError
from .ports import DeviceHealth, PadLoads
from .safety import HARD_MAX_ANGLE_RAD, SafetyConfig, TripCause

GROUP_LABELS = {"front": "front axle", "tractor_rear": "tractor rear group", "trailer": "trailer group"}
TILT_GROUPS = ("tractor_rear", "trailer")  # the report tilts the rear groups; the front axle is weighed
G0_KG = 9.80665  # N per kg: events give loads in kg, the operator's unit

# vehicle details beside the id: the tractor's plate (the log's plate column), the trailer's, the unit numbers
VEHICLE_KEYS = ("plate", "trailer_plate", "tractor_unit", "trailer_unit")


@dataclass(frozen=True)
class InspectionConfig:
    """Procedure settings. Angles rad, rates rad/s, loads N, times s of data time."""

    tilt_angle_rad: float = 6.0 * DEG
    tilt_rate_rad_s: float = 0.25 * DEG
    hold_s: float = 2.0
    lower_rate_rad_s: float = 0.25 * DEG
    angle_margin_rad: float = 0.5 * DEG  # the angle guard trips this far above the target
    expected_groups: int = 3
    motion_std_factor: float = 3.0  # standstill is lost above this times the standstill threshold
    scale_margin_m: float = 0.2  # a group must fit the scale length minus this
    change_frac: float = 0.10  # the next group counts once the scale total moved this much from the last group
    watchdog_grace_s: float = 1.0  # the watchdogs arm this long after every stream has started
    home_tol_rad: float = 0.02 * DEG  # lowering is complete at the lower limit switch or within this of 0
    time_scale: float = 1.0
    station: Mapping[str, Any] = field(default_factory=lambda: {"id": "sim", "name": "simulated deck"})
    safety: SafetyConfig = field(default_factory=SafetyConfig)


def checked_config(cfg: InspectionConfig, deck_max_angle_rad: float) -> InspectionConfig:
    """Validate ``cfg`` against the deck and derive the safety angle limit; InputError if impossible."""
    limit = min(deck_max_angle_rad, HARD_MAX_ANGLE_RAD)
    if not 0 < cfg.tilt_angle_rad <= limit + 1e-12:
        raise InputError(
            f"tilt angle {cfg.tilt_angle_rad / DEG:.2f} deg is above the deck's limit {limit / DEG:.2f} deg",
            "set the station's tilt angle to at most the deck limit (default 6 deg)",
        )
    if not 0 < cfg.tilt_rate_rad_s <= 1.0 * DEG:
        raise InputError(f"tilt rate {cfg.tilt_rate_rad_s / DEG:.3f} deg/s is outside (0, 1] deg/s")
    if cfg.expected_groups < 1 or cfg.expected_groups > len(GROUP_NAMES):
        raise InputError(f"expected_groups must be 1..{len(GROUP_NAMES)}, got {cfg.expected_groups}")
    from dataclasses import replace

    guard = min(cfg.tilt_angle_rad + cfg.angle_margin_rad, limit)
    return replace(cfg, safety=replace(cfg.safety, max_angle_rad=guard, lower_rate_rad_s=cfg.lower_rate_rad_s))


@dataclass(frozen=True)
class ActionView:
    name: str
    enabled: bool
    reason: str = ""  # why it is disabled


@dataclass(frozen=True)
class EventView:
    t_s: float  # station time
    kind: str  # transition | trip | operator | info
    text: str


@dataclass(frozen=True)
class GroupView:
    name: str
    load_n: float | None
    high_n: float | None
    low_n: float | None
    axles: int
    status: str  # pending | weighed | tilted | skipped: reason


@dataclass(frozen=True)
class InspectionView:
    """Everything the console shows, immutable. Angles rad, loads N."""

    state: str
    step: str
    instruction: str
    group: str | None
    vehicle_id: str
    inspection_id: int | None
    actions: tuple[ActionView, ...]
    angle_rad: float
    jack_angle_rad: float
    loads: PadLoads
    groups: tuple[GroupView, ...]
    drive_state: str
    lower_limit: bool
    upper_limit: bool
    health: tuple[DeviceHealth, ...]
    strip_closed: frozenset[int]
    axles: tuple[AxleGeometry, ...]
    events: tuple[EventView, ...]
    fault: str | None
    verdict: Verdict | None
    ticket_path: str | None
    lost_samples: int


@dataclass
class GroupProgress:
    """One axle group's measurement as the inspection takes it (loads N, times s of data time)."""

    name: str
    axles: tuple[AxleGeometry, ...] = ()
    zero_high_n: float | None = None
    zero_low_n: float | None = None
    tilt: TiltSamples | None = None
    skipped_reason: str | None = None
    log_id: int | None = None
    ended_by: TripCause | None = None  # the trip that ended its kept tilt
    # every tilt of the group (model.recording.GroupRecord.tilt_attempts): the one marked used is `tilt`
    attempts: list[dict[str, Any]] = field(default_factory=list)
