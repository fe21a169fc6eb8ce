"""The deck as the sequencer and the safety monitor see it: a small typed port (``DeckPort``).

The real adapter over the drivers is station.deck_port.HardwareDeckPort; tests use scripted doubles.
Every raw sample carries the device's own counter (or None) and the host receive time (s, monotonic);
station.daq puts them on one timebase. Angles are deck angles in rad (positive = high side raised),
loads in N, rates in rad/s of deck angle.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar, Protocol, cast, runtime_checkable

from drivers.loadcells import PadLoads as IndicatorLoads
from model.recording import AxleGeometry


class DriveState(enum.Enum):
    """Jack drive state as the station needs it (a reduction of the CiA 402 states)."""

    DISABLED = "disabled"
    ENABLED = "enabled"  # operation enabled, velocity may be zero
    QUICK_STOP = "quick stop"
    FAULT = "fault"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class PadLoads:
    """The four load cells of the scale section, N (tare already removed by the indicator).

    The corner sums are the indicator driver's own (drivers.loadcells.PadLoads, whose samples carry the same
    four corners): one definition serves both. The station adds the shares its guards watch.
    """

    high_front_n: float
    high_rear_n: float
    low_front_n: float
    low_rear_n: float

    # the driver's properties, read through the same four field names (a ClassVar: not a dataclass field)
    high_n: ClassVar[float] = cast(float, IndicatorLoads.high_n)  # high-side pad load, N
    low_n: ClassVar[float] = cast(float, IndicatorLoads.low_n)  # low-side pad load, N
    total_n: ClassVar[float] = cast(float, IndicatorLoads.total_n)

    @property
    def high_share(self) -> float:
        """H / (H + L), dimensionless; nan with no load on the scale."""
        t = self.total_n
        return self.high_n / t if t > 0 else float("nan")

    @property
    def front_share(self) -> float:
        """(front cells) / total: moves when the vehicle creeps along the deck or cargo shifts."""
        t = self.total_n
        return (self.high_front_n + self.low_front_n) / t if t > 0 else float("nan")


ZERO_LOADS = PadLoads(0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LoadSample:
    """One indicator frame: four pad loads (N), the frame counter, status flags."""

    counter: int | None
    host_t_s: float
    loads: PadLoads
    motion: bool = False  # the indicator's own motion flag
    faults: tuple[str, ...] = ()  # e.g. "overload high_front", "channel fault low_rear"


@dataclass(frozen=True)
class AngleSample:
    """One inclinometer reading: deck slope in rad."""

    counter: int | None
    host_t_s: float
    angle_rad: float


@dataclass(frozen=True)
class DriveSample:
    """One drive TPDO: state, jack-derived deck angle (rad), angular velocity (rad/s), limit switches."""

    counter: int | None
    host_t_s: float
    state: DriveState
    jack_angle_rad: float
    velocity_rad_s: float
    lower_limit: bool
    upper_limit: bool


@dataclass(frozen=True)
class StripEvent:
    """A change of the switch strip: the set of closed switch indices after the change."""

    counter: int | None
    host_t_s: float
    closed: frozenset[int]


@dataclass(frozen=True)
class InputEvent:
    """A station digital input changed (for example the hard e-stop button)."""

    counter: int | None
    host_t_s: float
    name: str
    active: bool


RawSample = LoadSample | AngleSample | DriveSample | StripEvent | InputEvent
SampleCallback = Callable[[RawSample], None]


@dataclass(frozen=True)
class DeviceHealth:
    """Health of one device as its driver reports it."""

    name: str
    ok: bool
    heartbeat_age_s: float | None = None
    errors: int = 0
    message: str = ""


@dataclass(frozen=True)
class DeckLimits:
    """What the deck itself allows: angle limit (rad), rate limit (rad/s), scale length (m)."""

    max_angle_rad: float
    max_rate_rad_s: float
    scale_length_m: float
    strip_pitch_m: float = 0.012
    strip_switches: int = 256


@runtime_checkable
class DeckPort(Protocol):
    """What the station drives. Methods return at once; effects show up in the sample stream.

    ``subscribe`` callbacks run on the acquisition thread(s): they must be quick and never block.
    """

    limits: DeckLimits

    def subscribe(self, callback: SampleCallback) -> None: ...

    def enable_drive(self) -> None: ...

    def disable_drive(self) -> None: ...

    def command_tilt_rate(self, rate_rad_s: float) -> None:
        """Move the deck at ``rate_rad_s`` (rad/s of deck angle; > 0 raises the high side)."""
        ...

    def stop_now(self) -> None:
        """Quick stop of the jack drive: the first thing a trip sends."""
        ...

    def hold(self) -> None:
        """Zero velocity with the drive enabled (the deck stays where it is)."""
        ...

    def lower(self, rate_rad_s: float) -> None:
        """Move toward level at ``rate_rad_s`` (> 0); the drive stops itself at the lower limit."""
        ...

    def decoded_groups(self) -> tuple[tuple[str, tuple[AxleGeometry, ...]], ...]:
        """The axle groups the strip decoder has found so far, front first: (group name, axles)."""
        ...

    def reset_strip(self) -> None:
        """Forget the strip's contacts: a new vehicle."""
        ...

    def health(self) -> Mapping[str, DeviceHealth]: ...

    def close(self) -> None: ...


@runtime_checkable
class VehicleMover(Protocol):
    """Simulation only: moves the simulated vehicle (``station inspect --auto``, training)."""

    def drive_to_group(self, index: int) -> None:
        """Drive forward until axle group ``index`` (0 = front) stands on the scale, then stop."""
        ...

    def drive_off(self) -> None: ...
