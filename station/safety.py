"""The safety monitor: interlocks and trip guards as small pure functions, and a monitor that runs them.

The monitor is a Daq listener: it runs on the acquisition thread for every sample, so a trip commands the
quick stop within one sample period of the sample that caused it. After the stop it lowers, holds or
disables the drive according to REACTIONS, latches the trip until the operator acknowledges it and reports
it to the inspection (``on_trip``). All angles rad, loads N, times s.
"""

from __future__ import annotations

import enum
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from model.units import DEG

from .config import HARD_MAX_ANGLE_DEG
from .daq import DeckState, StampedSample
from .ports import DeckPort, DeviceHealth, DriveState

log = logging.getLogger(__name__)

HARD_MAX_ANGLE_RAD = HARD_MAX_ANGLE_DEG * DEG  # the station never tilts beyond this, whatever the config says


class TripCause(enum.Enum):
    ESTOP = "e-stop"
    ANGLE_LIMIT = "angle limit"
    UPPER_LIMIT_SWITCH = "upper limit switch"
    HIGH_SIDE_LOAD = "high-side load below the guard"
    LIFT_PREDICTED = "high-side load trend predicts lift"
    CREEP = "vehicle creep"
    CARGO_SHIFT = "cargo shift"
    HEARTBEAT_DRIVE = "drive heartbeat lost"
    HEARTBEAT_SENSOR = "sensor heartbeat lost"
    ANGLE_DISAGREE = "inclinometer and jack angle disagree"
    DRIVE_FAULT = "drive fault"
    SENSOR_FAULT = "sensor fault"
    LOG_FAILURE = "the log cannot take samples"


class Reaction(enum.Enum):
    LOWER = "stop, then lower to level"
    HOLD = "stop and hold"
    DISABLE = "stop and disable the drive (brake holds)"


# What each cause does after the quick stop. Lower when the drive is trustworthy and level is safer;
# hold when the angle itself is in doubt; disable when the drive cannot be commanded.
REACTIONS: dict[TripCause, Reaction] = {
    TripCause.ESTOP: Reaction.DISABLE,
    TripCause.ANGLE_LIMIT: Reaction.LOWER,
    TripCause.UPPER_LIMIT_SWITCH: Reaction.LOWER,
    TripCause.HIGH_SIDE_LOAD: Reaction.LOWER,
    TripCause.LIFT_PREDICTED: Reaction.LOWER,
    TripCause.CREEP: Reaction.LOWER,
    TripCause.CARGO_SHIFT: Reaction.LOWER,
    TripCause.HEARTBEAT_DRIVE: Reaction.DISABLE,
    TripCause.HEARTBEAT_SENSOR: Reaction.LOWER,
    TripCause.ANGLE_DISAGREE: Reaction.HOLD,
    TripCause.DRIVE_FAULT: Reaction.DISABLE,
    TripCause.SENSOR_FAULT: Reaction.LOWER,
    TripCause.LOG_FAILURE: Reaction.LOWER,
}

SHIFT_LOOKBACK = 5  # load samples (50 ms): the cargo-shift jump check before the share trend is established
SHIFT_HOLD = 3  # a jump of the share counts when the median of this many samples is off (a single odd frame is not)
# A drop of the high-side share off its trend, in a vehicle whose trend reaches lift (min_high_share) within the
# deck's range, or to within twice min_high_share, is the body snapping over towards wheel lift, not a load shift.
SNAP_LIFT_WITHIN_RAD = HARD_MAX_ANGLE_RAD
SNAP_LIFT_SHARE_FACTOR = 2.0
# At rest on a level deck (ready, weighed, tilted) the window means of the scale total and front share are held to
# where the vehicle stopped within this fraction of the creep thresholds: a creep too slow for the motion tests
# (the window's spread) ends the standstill all the same, after 40 mm with the default 0.01 front share.
STANDSTILL_DRIFT_FRACTION = 0.5

# Creep at a constant deck angle (the hold; the deck level): the tilt's load transfer moves the
# longitudinal centroid only through a difference between the sides' centroids, and at a constant angle the transfer
# does not change (level again, it is back to where it started, give or take the suspension's hysteresis): there the
# creep thresholds are this fraction of the ones that must allow for the whole tilt (0.0015 front share: 12 mm on
# the 8 m cell spacing), on a moving mean of CREEP_MEAN_N samples. docs/hardware.md, "Creep: what each phase detects".
STILL_CREEP_FRACTION = 0.15
CREEP_MEAN_N = 10  # load samples (0.1 s) in the moving mean of the constant-angle creep checks
STILL_REF_N = 25  # load samples (0.25 s) averaged for a hold's own reference, once the deck has stopped
CREEP_REF_S = 0.25  # the tilt's creep references: the load means of this last part of the standstill window (s)
# On the way down the deck passes the angles of the way up again, where the load transfer was the same (give or take
# the suspension's hysteresis): the moving mean is held to the way up's loads at the same angle (bins of
# PASS_BIN_RAD, three around the angle), within STILL_CREEP_FRACTION of the thresholds, once the deck is
# PASS_MARGIN_RAD below the highest angle it reached on the way up.
PASS_BIN_RAD = 0.05 * DEG
PASS_MARGIN_RAD = 0.1 * DEG

# Causes after which the drive cannot be trusted to receive a quick stop: every other channel is used too.
SAFE_STOP_ON = frozenset({TripCause.HEARTBEAT_DRIVE})

# Operator-facing advice per cause (what to do before acknowledging).
ADVICE: dict[TripCause, str] = {
    TripCause.ESTOP: "release the e-stop, check the deck and the vehicle, then acknowledge",
    TripCause.ANGLE_LIMIT: "the deck is lowering; check the tilt angle setting, then acknowledge",
    TripCause.UPPER_LIMIT_SWITCH: "the deck is lowering; have the jacks and limit switch inspected",
    TripCause.HIGH_SIDE_LOAD: "the deck is lowering; the vehicle is close to lifting a wheel: do not repeat",
    TripCause.LIFT_PREDICTED: "the deck is lowering; the vehicle would lift a wheel soon: do not repeat",
    TripCause.CREEP: "the deck is lowering; tell the driver to hold the brakes, then acknowledge",
    TripCause.CARGO_SHIFT: "the deck is lowering; have the load checked before the vehicle leaves",
    TripCause.HEARTBEAT_DRIVE: "the drive stopped answering: check its power and CAN cable, then acknowledge",
    TripCause.HEARTBEAT_SENSOR: "a sensor stopped answering: check its cable, then acknowledge",
    TripCause.ANGLE_DISAGREE: "the deck is held: check the inclinometer mounting and the jacks, then acknowledge",
    TripCause.DRIVE_FAULT: "remove the cause, reset the drive (console F11 or at the cabinet), then acknowledge",
    TripCause.SENSOR_FAULT: "the deck is lowering; check the load cells, then acknowledge",
    TripCause.LOG_FAILURE: (
        "the deck is lowering and this inspection gets no verdict: free disk space or release the database, then"
        " acknowledge (the station reopens the log)"
    ),
}


@dataclass(frozen=True)
class Trip:
    """One guard decision: cause, plain-words detail, station time (s)."""

    cause: TripCause
    detail: str
    t_s: float = math.nan

    @property
    def reaction(self) -> Reaction:
        return REACTIONS[self.cause]

    def message(self) -> str:
        return f"{self.cause.value}: {self.detail}; {ADVICE[self.cause]}"


@dataclass(frozen=True)
class SafetyConfig:
    """Guard settings. Angles rad, loads N, times s (data time unless marked host)."""

    max_angle_rad: float = 6.5 * DEG  # trip above this (a margin over the target angle)
    level_tol_rad: float = 0.15 * DEG  # |angle| below this counts as level
    standstill_window_s: float = 1.0
    standstill_max_std_n: float = 150.0  # std of the scale total over the window
    standstill_max_share_std: float = 0.003  # std of the front-cell share over the window (load moving along)
    min_on_scale_n: float = 5000.0  # a group is on the scale above this total
    min_high_share: float = 0.10  # trip when H/(H+L) falls below this during a tilt
    trend_margin_rad: float = 0.5 * DEG  # trip when the trend reaches min_high_share within this
    trend_min_points: int = 50
    trend_min_span_rad: float = 0.75 * DEG
    creep_total_frac: float = 0.02  # relative change of the (cos-corrected) scale total
    creep_front_share: float = 0.01  # change of the front-cell share (longitudinal centroid): 0.08 m on 8 m
    cargo_shift_share: float = 0.03  # jump of H/(H+L) off its linear trend
    heartbeat_timeout_host_s: float = 0.5  # host seconds without data from a stream
    # devices whose own heartbeat verdict trips (CANopen heartbeat); the load cells are watched by data age
    # and their channel faults arrive with the samples
    heartbeat_devices: tuple[str, ...] = ("drive", "inclinometer")
    angle_disagree_rad: float = 0.4 * DEG
    # an inclinometer sample that moves this much more than the jacks moved the deck since the previous one: a
    # step of the sensor (a slipping mount, a glitch) too small for the driver's jump check and the disagreement
    angle_step_rad: float = 0.05 * DEG
    angle_period_s: float = 0.01  # the inclinometer's TPDO period, s (its counter counts these)
    fresh_s: float = 0.1  # angle and jack readings compared only when this close in time
    estop_input: str = "estop"  # name of the digital input wired to the hard e-stop
    lower_rate_rad_s: float = 0.25 * DEG
    # standstill hysteresis: it is lost only once the motion test (a looser threshold) has failed this long (a
    # tilt waits at once: the interlock refuses while the motion test fails). Shorter than the standstill window,
    # so a step of the load (a shift at rest) that fails the test for one window still ends the standstill.
    standstill_release_s: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.max_angle_rad <= HARD_MAX_ANGLE_RAD + 1e-12:
            raise ValueError(
                f"safety max angle {self.max_angle_rad / DEG:.2f} deg is outside (0, {HARD_MAX_ANGLE_DEG}] deg;"
                " fix the station config"
            )
        if not 0 < self.min_high_share < 0.5:
            raise ValueError(f"min_high_share must be in (0, 0.5), got {self.min_high_share}")


# --- pure guards ---------------------------------------------------------------------------
def is_level(angle_rad: float, tol_rad: float) -> bool:
    return math.isfinite(angle_rad) and abs(angle_rad) <= tol_rad


def is_standstill(
    totals_n: Sequence[float] | np.ndarray,
    max_std_n: float,
    min_samples: int = 20,
    front_shares: Sequence[float] | np.ndarray | None = None,
    max_share_std: float = math.inf,
) -> bool:
    """The vehicle stands still when the scale total varies less than ``max_std_n`` (N) over the window and,
    if given, the front-cell share (the load's position along the pads) less than ``max_share_std``: a group
    rolling along the pads keeps its total but moves its centroid."""
    a = np.asarray(totals_n, dtype=float)
    if not (len(a) >= min_samples and bool(np.all(np.isfinite(a))) and float(np.std(a)) <= max_std_n):
        return False
    if front_shares is None:
        return True
    f = np.asarray(front_shares, dtype=float)
    return bool(np.all(np.isfinite(f))) and float(np.std(f)) <= max_share_std


class MotionDebounce:
    """Standstill hysteresis in data time: ``update(t_s, moving)`` (s) turns True once the motion test has failed
    without a break for ``release_s``; one noisy window near the threshold does not end a standstill. ``pending``:
    the motion test fails now (a tilt must not start on it), though not yet for long enough."""

    def __init__(self, release_s: float) -> None:
        self.release_s = release_s
        self._since: float | None = None

    @property
    def pending(self) -> bool:
        return self._since is not None

    def reset(self) -> None:
        self._since = None

    def update(self, t_s: float, moving: bool) -> bool:
        if not moving:
            self._since = None
            return False
        if self._since is None:
            self._since = t_s
        return t_s - self._since >= self.release_s


def guard_estop(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    if state.input_active(cfg.estop_input):
        return Trip(TripCause.ESTOP, f"e-stop input '{cfg.estop_input}' is active", state.t_s)
    return None


def guard_angle_limit(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    if state.velocity_rad_s < 0:
        return None  # already on the way down (lowering after a trip or in recovery): nothing to stop
    for name, a in (("inclinometer", state.angle_rad), ("jack", state.jack_angle_rad)):
        if math.isfinite(a) and a > cfg.max_angle_rad:
            return Trip(
                TripCause.ANGLE_LIMIT,
                f"{name} angle {a / DEG:.2f} deg is above the limit {cfg.max_angle_rad / DEG:.2f} deg",
                state.t_s,
            )
    return None


def guard_upper_limit(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    if state.upper_limit:
        return Trip(TripCause.UPPER_LIMIT_SWITCH, "the jacks reached the upper limit switch", state.t_s)
    return None


def guard_log(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    """Raw samples are stored before anything is computed from them: a log that cannot take them stops it all."""
    if state.log_error:
        return Trip(TripCause.LOG_FAILURE, state.log_error, state.t_s)
    return None


def guard_drive_fault(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    if state.drive_state is DriveState.FAULT:
        return Trip(TripCause.DRIVE_FAULT, "the jack drive reports a fault", state.t_s)
    return None


def hard_load_faults(faults: Sequence[str]) -> list[str]:
    """The load-cell faults that make a reading meaningless (channel fault, overload); a noisy channel's readings
    still mean something: it keeps them out of a weighing or a tilt (station.inspection), it does not trip."""
    return [f for f in faults if not f.startswith("noisy")]


def guard_sensor_fault(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    hard = hard_load_faults(state.load_faults)
    if hard:
        return Trip(TripCause.SENSOR_FAULT, "load cells: " + ", ".join(hard), state.t_s)
    return None


def guard_angle_disagree(state: DeckState, cfg: SafetyConfig) -> Trip | None:
    a, j = state.angle_rad, state.jack_angle_rad
    if abs(state.angle_t_s - state.drive_t_s) > cfg.fresh_s:
        return None  # one of them is stale: that is the watchdog's business, not a disagreement
    if math.isfinite(a) and math.isfinite(j) and abs(a - j) > cfg.angle_disagree_rad:
        return Trip(
            TripCause.ANGLE_DISAGREE,
            f"inclinometer {a / DEG:.2f} deg vs jacks {j / DEG:.2f} deg",
            state.t_s,
        )
    return None


def guard_heartbeats(
    state: DeckState, cfg: SafetyConfig, now_host_s: float, health: Mapping[str, DeviceHealth] | None = None
) -> Trip | None:
    """Data-age watchdog per stream (host seconds) plus the drivers' own heartbeat verdicts."""
    for stream, cause in (("drive", TripCause.HEARTBEAT_DRIVE), ("angle", TripCause.HEARTBEAT_SENSOR)):
        age = state.host_age_s(stream, now_host_s)
        if age > cfg.heartbeat_timeout_host_s:
            return Trip(cause, f"no {stream} data for {age:.2f} s", state.t_s)
    age = state.host_age_s("loads", now_host_s)
    if age > cfg.heartbeat_timeout_host_s:
        return Trip(TripCause.HEARTBEAT_SENSOR, f"no load-cell data for {age:.2f} s", state.t_s)
    for name, h in (health or {}).items():
        if name in cfg.heartbeat_devices and not h.ok:
            cause = TripCause.HEARTBEAT_DRIVE if name == "drive" else TripCause.HEARTBEAT_SENSOR
            return Trip(cause, f"{name}: {h.message or 'not healthy'}", state.t_s)
    return None


def guard_angle_step(
    prev_rad: float, angle_rad: float, dt_s: float, velocity_rad_s: float, cfg: SafetyConfig, t_s: float = math.nan
) -> Trip | None:
    """The inclinometer moved ``angle_rad - prev_rad`` in ``dt_s`` (s) while the jacks moved the deck at
    ``velocity_rad_s``: a residual above ``angle_step_rad`` is a step of the sensor, not of the deck."""
    if not (math.isfinite(prev_rad) and math.isfinite(angle_rad) and math.isfinite(dt_s) and dt_s >= 0):
        return None
    residual = (angle_rad - prev_rad) - velocity_rad_s * dt_s
    if abs(residual) > cfg.angle_step_rad:
        return Trip(
            TripCause.ANGLE_DISAGREE,
            f"the inclinometer stepped by {residual / DEG:+.3f} deg in {dt_s * 1000:.0f} ms beyond what the jacks "
            f"moved ({velocity_rad_s * dt_s / DEG:+.3f} deg)",
            t_s,
        )
    return None


def guard_high_side(high_share: float, cfg: SafetyConfig, t_s: float = math.nan) -> Trip | None:
    if math.isfinite(high_share) and high_share < cfg.min_high_share:
        return Trip(
            TripCause.HIGH_SIDE_LOAD,
            f"high-side share {high_share:.3f} is below {cfg.min_high_share:.3f}",
            t_s,
        )
    return None


def share_trend(angles_rad: np.ndarray, shares: np.ndarray) -> tuple[float, float] | None:
    """Least-squares line share = a + b * angle; None when degenerate."""
    if len(angles_rad) < 2 or float(np.ptp(angles_rad)) <= 0:
        return None
    b, a = np.polyfit(angles_rad, shares, 1)
    return float(a), float(b)


class RunningLine:
    """The least-squares line y = a + b x of every point added so far, in O(1) per point (Welford's running means
    and co-moments): the fit ``share_trend`` (np.polyfit, degree 1) gives, without refitting the whole tilt at
    every sample."""

    __slots__ = ("n", "mean_x", "mean_y", "cxx", "cxy", "min_x", "max_x")

    def __init__(self) -> None:
        self.n = 0
        self.mean_x = self.mean_y = self.cxx = self.cxy = 0.0
        self.min_x, self.max_x = math.inf, -math.inf

    def add(self, x: float, y: float) -> None:
        self.n += 1
        dx = x - self.mean_x
        self.mean_x += dx / self.n
        self.mean_y += (y - self.mean_y) / self.n
        self.cxx += dx * (x - self.mean_x)
        self.cxy += dx * (y - self.mean_y)
        self.min_x, self.max_x = min(self.min_x, x), max(self.max_x, x)

    @property
    def span(self) -> float:
        """max(x) - min(x), 0 when empty."""
        return self.max_x - self.min_x if self.n else 0.0

    def fit(self) -> tuple[float, float] | None:
        """(a, b); None when degenerate (fewer than two points, or every x equal)."""
        if self.n < 2 or self.span <= 0 or not self.cxx > 0:
            return None
        b = self.cxy / self.cxx
        return self.mean_y - b * self.mean_x, b


def guard_lift_trend(
    angles_rad: np.ndarray, shares: np.ndarray, current_rad: float, cfg: SafetyConfig, t_s: float = math.nan
) -> Trip | None:
    """Trip when the linear trend of H/(H+L) vs angle reaches min_high_share within the margin."""
    if len(angles_rad) < cfg.trend_min_points or float(np.ptp(angles_rad)) < cfg.trend_min_span_rad:
        return None
    return lift_trend_trip(share_trend(angles_rad, shares), current_rad, cfg, t_s)


def lift_trend_trip(
    fit: tuple[float, float] | None, current_rad: float, cfg: SafetyConfig, t_s: float = math.nan
) -> Trip | None:
    """``guard_lift_trend`` on a fitted trend (a, b) of share = a + b * angle (the caller checks the points)."""
    if fit is None or fit[1] >= 0:
        return None
    a, b = fit
    theta_lift = (cfg.min_high_share - a) / b
    if theta_lift - current_rad < cfg.trend_margin_rad:
        return Trip(
            TripCause.LIFT_PREDICTED,
            f"the high-side share would reach {cfg.min_high_share:.2f} at {theta_lift / DEG:.2f} deg "
            f"(deck at {current_rad / DEG:.2f} deg)",
            t_s,
        )
    return None


def guard_creep(
    ref_total_n: float,
    ref_front_share: float,
    total_n: float,
    front_share: float,
    angle_rad: float,
    cfg: SafetyConfig,
    scale: float = 1.0,
) -> Trip | None:
    """Vehicle creep: the scale total (corrected by cos angle) or the front/rear split moves (by more than the
    creep thresholds times ``scale``)."""
    expected = ref_total_n * math.cos(angle_rad) if math.isfinite(angle_rad) else ref_total_n
    if expected > 0 and abs(total_n - expected) / expected > cfg.creep_total_frac * scale:
        return Trip(TripCause.CREEP, f"scale total {total_n:.0f} N, expected {expected:.0f} N")
    if math.isfinite(front_share) and abs(front_share - ref_front_share) > cfg.creep_front_share * scale:
        return Trip(TripCause.CREEP, f"front/rear load split moved from {ref_front_share:.4f} to {front_share:.4f}")
    return None


def guard_cargo_shift(predicted_share: float, share: float, cfg: SafetyConfig) -> Trip | None:
    if math.isfinite(predicted_share) and abs(share - predicted_share) > cfg.cargo_shift_share:
        return Trip(
            TripCause.CARGO_SHIFT,
            f"high-side share jumped to {share:.3f} off its trend {predicted_share:.3f}",
        )
    return None


# Guards that apply whenever the monitor runs (the deck may move in any state).
ALWAYS_GUARDS: tuple[Callable[[DeckState, SafetyConfig], Trip | None], ...] = (
    guard_estop,
    guard_drive_fault,
    guard_angle_limit,
    guard_upper_limit,
    guard_log,
)
# Guards that apply while a group is tilted (tilt, hold, lower).
TILT_STATE_GUARDS: tuple[Callable[[DeckState, SafetyConfig], Trip | None], ...] = (
    guard_sensor_fault,
    guard_angle_disagree,
)


def tilt_interlocks(
    state: DeckState,
    cfg: SafetyConfig,
    *,
    standstill: bool,
    group_on_scale: bool,
    health: Mapping[str, DeviceHealth],
    now_host_s: float,
    log_not_ready: str | None = None,
) -> list[str]:
    """Reasons (plain words) why a tilt may not start now; empty when it may. ``log_not_ready``: why the
    raw-sample log could not take the tilt's samples (no write access, too little space)."""
    reasons: list[str] = []
    if log_not_ready:
        reasons.append(log_not_ready)
    if not is_level(state.angle_rad, cfg.level_tol_rad):
        reasons.append("the deck is not level")
    if not group_on_scale:
        reasons.append("no axle group on the scale")
    if not standstill:
        reasons.append("the vehicle is not at standstill")
    if state.drive_state in (DriveState.FAULT, DriveState.UNKNOWN, DriveState.QUICK_STOP):
        reasons.append(f"the drive is not ready ({state.drive_state.value})")
    for t in (
        guard_estop(state, cfg),
        guard_sensor_fault(state, cfg),
        guard_heartbeats(state, cfg, now_host_s, health),
    ):
        if t is not None:
            reasons.append(t.cause.value + ": " + t.detail)
    unhealthy = [h.name for h in health.values() if not h.ok]
    if unhealthy and not any("heartbeat" in r or "not healthy" in r for r in reasons):
        reasons.append("unhealthy device(s): " + ", ".join(unhealthy))
    return reasons


@dataclass
class _TiltWatch:
    ref_total_n: float
    ref_front_share: float
    line: RunningLine = field(default_factory=RunningLine)  # the share trend vs angle (rad) of the tilt so far
    recent: deque[float] = field(default_factory=lambda: deque(maxlen=SHIFT_LOOKBACK + 2))  # the last shares
    resid: deque[float] = field(default_factory=lambda: deque(maxlen=SHIFT_HOLD - 1))  # their offsets off the trend
    prev_angle: tuple[int | None, float, float] | None = None  # (counter, station time s, angle rad)
    after: bool = False  # the tilt is over (deck level again): only the vehicle's standstill is watched
    # the last CREEP_MEAN_N (cos-corrected total N, front share) for the constant-angle creep checks
    mean: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=CREEP_MEAN_N))
    still: bool = False  # the deck holds its angle
    still_n: int = 0  # samples in the hold's reference so far
    still_sum: tuple[float, float] = (0.0, 0.0)
    # the way up: bin of the angle (PASS_BIN_RAD) -> [sum of cos-corrected totals N, sum of front shares, samples]
    up: dict[int, list[float]] = field(default_factory=dict)
    top_rad: float = -math.inf  # the highest angle of the way up so far

    def up_ref(self, angle_rad: float) -> tuple[float, float] | None:
        """The way up's mean (cos-corrected total N, front share) around ``angle_rad``; None if it has none."""
        k = int(angle_rad / PASS_BIN_RAD)
        bins = [b for b in (self.up.get(k - 1), self.up.get(k), self.up.get(k + 1)) if b is not None]
        n = sum(b[2] for b in bins)
        return (sum(b[0] for b in bins) / n, sum(b[1] for b in bins) / n) if n else None

    def hold(self, on: bool) -> None:
        self.still, self.still_n, self.still_sum = on, 0, (0.0, 0.0)
        self.mean.clear()  # the hold's reference starts with samples taken at its angle


def _median(xs: list[float]) -> float:
    """Median of a few values (np.median costs a hundred times more on three)."""
    v = sorted(xs)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def shift_or_lift(
    trip: Trip, predicted: float, share: float, angle_rad: float, fit: tuple[float, float] | None, cfg: SafetyConfig
) -> Trip:
    """A jump of the high-side share (``trip``, a cargo shift) is a wheel lift when the share fell (the high side
    unloading) in a near-lift state: the trend ``fit`` (a, b) before it reached min_high_share within the deck's
    range (SNAP_LIFT_WITHIN_RAD), or the share fell to within SNAP_LIFT_SHARE_FACTOR x min_high_share. A load
    that shifts on an ordinary vehicle leaves its lift far beyond the deck's range."""
    if not share < predicted:
        return trip
    lift_rad = (cfg.min_high_share - fit[0]) / fit[1] if fit is not None and fit[1] < 0 else math.inf
    near = share < SNAP_LIFT_SHARE_FACTOR * cfg.min_high_share or lift_rad <= SNAP_LIFT_WITHIN_RAD
    if not near:
        return trip
    where = f", where its trend reaches lift at {lift_rad / DEG:.2f} deg" if math.isfinite(lift_rad) else ""
    return Trip(
        TripCause.HIGH_SIDE_LOAD,
        f"the high-side share fell to {share:.3f} from {predicted:.3f} at {angle_rad / DEG:.2f} deg{where}: a wheel"
        " lifting (the body snapping over), not a load shift",
        trip.t_s,
    )


class SafetyMonitor:
    """Evaluates the guards on every sample and commands the stop. Thread-safe.

    ``on_trip(trip)`` is called (outside the monitor's lock) after the port has been commanded.
    ``clock`` gives host seconds for the data-age watchdogs.
    """

    def __init__(
        self,
        port: DeckPort,
        cfg: SafetyConfig,
        on_trip: Callable[[Trip], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.port = port
        self.cfg = cfg
        self.on_trip = on_trip
        self.clock = clock
        self._lock = threading.Lock()
        self._latched: Trip | None = None
        self._tilt: _TiltWatch | None = None
        self._watchdogs = False
        self.trips: list[Trip] = []
        self.safe_stopped = False  # the drive was safe-stopped: released at the operator's acknowledgement

    @property
    def latched(self) -> Trip | None:
        return self._latched

    @property
    def watchdogs_armed(self) -> bool:
        return self._watchdogs

    def arm_watchdogs(self, on: bool = True) -> None:
        """Data-age watchdogs run only once every stream has started (after start-up checks)."""
        self._watchdogs = on

    def arm_tilt(self, ref_total_n: float, ref_front_share: float) -> None:
        """Start the tilt guards with the zero-tilt scale total (N) and front share as references."""
        with self._lock:
            self._tilt = _TiltWatch(ref_total_n, ref_front_share)

    def tilt_done(self) -> None:
        """The deck is level again after a tilt: from now on only the creep guard runs (against the same
        references, and on its moving mean within STILL_CREEP_FRACTION of them) until ``disarm_tilt`` (the
        operator moves on), so a creep that began while the deck was off level and was still below the guard at
        level is caught, and the tilt it spoilt is not kept."""
        with self._lock:
            if self._tilt is not None:
                self._tilt.after = True
                self._tilt.hold(False)

    def holding(self, on: bool = True) -> None:
        """The deck holds at a constant angle (on) or moves again (off): while it holds, the creep guard also
        compares the moving mean with the loads of the hold's first STILL_REF_N samples, within
        STILL_CREEP_FRACTION of the thresholds."""
        with self._lock:
            if self._tilt is not None:
                self._tilt.hold(on)

    def disarm_tilt(self) -> None:
        with self._lock:
            self._tilt = None

    def on_sample(self, sample: StampedSample, state: DeckState) -> None:
        """Daq listener: evaluate every guard that applies; trip at once if one fires."""
        with self._lock:
            if self._latched is not None:
                trip = self._escalation(state)
            else:
                trip = self._evaluate(sample, state)
            if trip is None:
                return
            self._latched = trip
            self._tilt = None
            self.trips.append(trip)
        self._react(trip)

    def _watch_now(self, state: DeckState) -> bool:
        """Watchdogs trip while a tilt is armed, the deck is off level or the drive is enabled; otherwise a silent
        device only blocks the tilt (tilt_interlocks), because nothing moves that it would have to stop."""
        return self._watchdogs and (
            (self._tilt is not None and not self._tilt.after)
            or not is_level(state.angle_rad, self.cfg.level_tol_rad)
            or state.drive_state is DriveState.ENABLED  # an enabled drive can move the deck: it must answer
        )

    def check_watchdogs(self, state: DeckState, health: Mapping[str, DeviceHealth] | None = None) -> None:
        """Called by a slow ticker too: a device that falls silent sends no sample to trigger on."""
        if not self._watch_now(state):
            return
        with self._lock:
            # already disabled with the drive's own word (a fault) or stopped by every channel: no escalation
            if self._latched is not None and self._latched.cause in (
                TripCause.HEARTBEAT_DRIVE,
                TripCause.ESTOP,
                TripCause.DRIVE_FAULT,
            ):
                return
            trip = guard_heartbeats(state, self.cfg, self.clock(), health)
            if trip is None:
                return
            if self._latched is not None and REACTIONS[trip.cause] is not Reaction.DISABLE:
                return
            self._latched = trip
            self._tilt = None
            self.trips.append(trip)
        self._react(trip)

    def estop(self, source: str, t_s: float = math.nan) -> Trip:
        """The console's e-stop key (or any software e-stop)."""
        trip = Trip(TripCause.ESTOP, f"e-stop from {source}", t_s)
        with self._lock:
            self._latched = trip
            self._tilt = None
            self.trips.append(trip)
        self._react(trip)
        return trip

    def acknowledge(self, state: DeckState) -> Trip:
        """Clear the latched trip; refused (SafetyTrip) while its cause is still present."""
        from .errors import SafetyTrip, SequenceError

        with self._lock:
            trip = self._latched
            if trip is None:
                raise SequenceError("there is no fault to acknowledge")
            still = None
            for g in (guard_estop, guard_drive_fault, guard_sensor_fault, guard_log):
                still = still or g(state, self.cfg)
            if self._watchdogs:
                still = still or guard_heartbeats(state, self.cfg, self.clock(), None)
            release = getattr(self.port, "release_safe_stop", None)
            held = still is not None or bool(getattr(self.port, "safe_stopped", False))
            if self.safe_stopped and release is not None and held:
                # the safe stop is released first (output, heartbeat, NMT start, fault reset); the trip clears on
                # an acknowledgement once the drive answers again
                release()
                raise SafetyTrip(
                    "cannot acknowledge yet: the drive is being restarted after its safe stop; acknowledge again"
                    " once it reports" + (f" ({still.cause.value})" if still is not None else ""),
                    trip,
                )
            if still is not None:
                raise SafetyTrip(f"cannot acknowledge: {still.message()}", still)
            self._latched = None
            self.safe_stopped = False
            return trip

    # --- internals ------------------------------------------------------------------------
    def _evaluate(self, sample: StampedSample, state: DeckState) -> Trip | None:
        cfg = self.cfg
        for g in ALWAYS_GUARDS:
            trip = g(state, cfg)
            if trip is not None:
                return trip
        if self._watch_now(state):
            trip = guard_heartbeats(state, cfg, self.clock(), None)
            if trip is not None:
                return trip
        w = self._tilt
        if w is None:
            return None
        if sample.stream == "loads":
            trip = self._creep_still(state, w)
            if trip is not None:
                return trip
        if w.after:
            return self._creep_after(state, w) if sample.stream == "loads" else None
        for g in TILT_STATE_GUARDS:
            trip = g(state, cfg)
            if trip is not None:
                return trip
        if sample.stream == "angle":
            return self._angle_step(sample, state, w)
        if sample.stream != "loads":
            return None
        ld = state.loads
        share, t = ld.high_share, state.t_s
        trip = guard_high_side(share, cfg, t)
        if trip is not None:
            return trip
        trip = guard_creep(w.ref_total_n, w.ref_front_share, ld.total_n, ld.front_share, state.angle_rad, cfg)
        if trip is not None:
            return Trip(trip.cause, trip.detail, t)
        if math.isfinite(state.angle_rad) and math.isfinite(share):
            return self._share_guards(w, state.angle_rad, share, t)
        return None

    def _creep_still(self, state: DeckState, w: _TiltWatch) -> Trip | None:
        """The constant-angle creep checks on the moving mean of the scale total (cos-corrected) and the front
        share: with the deck level (the ramp's first and last level_tol_rad, and after the tilt) against the
        tilt's references, in the hold against the hold's own, on the way down against the way up at the same
        angle (the same load transfer)."""
        ld, a = state.loads, state.angle_rad
        if not (math.isfinite(a) and math.isfinite(ld.front_share)):
            return None
        total_c = ld.total_n / math.cos(a)
        w.mean.append((total_c, ld.front_share))
        level = is_level(a, self.cfg.level_tol_rad)
        ramp = not (level or w.still or w.after)
        if ramp and a >= w.top_rad:  # the way up, at an angle it had not reached: its loads there
            w.top_rad = a
            b = w.up.setdefault(int(a / PASS_BIN_RAD), [0.0, 0.0, 0])
            b[0], b[1], b[2] = b[0] + total_c, b[1] + ld.front_share, b[2] + 1
            return None
        down = ramp and a < w.top_rad - PASS_MARGIN_RAD
        if len(w.mean) < CREEP_MEAN_N or not (level or w.still or down):
            return None
        total = sum(m[0] for m in w.mean) / CREEP_MEAN_N
        front = sum(m[1] for m in w.mean) / CREEP_MEAN_N
        if level:  # at the start of the ramp, at its end, and after the tilt: against where the vehicle stood
            ref = (w.ref_total_n, w.ref_front_share)
            where = "after the tilt, the deck level: the tilt is not kept" if w.after else "with the deck level"
        elif down:  # the way down: against the way up at the same angle
            up = w.up_ref(a)
            if up is None:
                return None
            ref, where = up, f"on the way down, against the way up at {a / DEG:.2f} deg"
        else:
            if w.still_n < STILL_REF_N:  # the hold's own reference: the first samples once the deck stopped
                w.still_n += 1
                w.still_sum = (w.still_sum[0] + total, w.still_sum[1] + front)
                return None
            ref, where = (w.still_sum[0] / w.still_n, w.still_sum[1] / w.still_n), "while the deck held its angle"
        trip = guard_creep(ref[0], ref[1], total, front, 0.0, self.cfg, STILL_CREEP_FRACTION)
        if trip is None:
            return None
        return Trip(trip.cause, f"{trip.detail} (0.1 s mean) {where}", state.t_s)

    def _creep_after(self, state: DeckState, w: _TiltWatch) -> Trip | None:
        ld = state.loads
        trip = guard_creep(w.ref_total_n, w.ref_front_share, ld.total_n, ld.front_share, state.angle_rad, self.cfg)
        if trip is None:
            return None
        return Trip(trip.cause, f"{trip.detail} after the tilt, the deck level: the tilt is not kept", state.t_s)

    def _share_guards(self, w: _TiltWatch, angle: float, share: float, t: float) -> Trip | None:
        """The cargo-shift (or snap-through) jump checks and the lift trend on one load sample. The trend is a
        running least-squares line (O(1) per sample); a sample off it by more than the shift threshold stays out
        of it, and a jump counts when the median of SHIFT_HOLD samples is off (one odd frame is not a shift)."""
        cfg, line = self.cfg, w.line
        if line.n >= cfg.trend_min_points and line.span >= cfg.trend_min_span_rad:
            fit = line.fit()
            if fit is not None:
                predicted = fit[0] + fit[1] * angle
                r = share - predicted
                held = _median([*w.resid, r]) if len(w.resid) == SHIFT_HOLD - 1 else r
                w.resid.append(r)
                if abs(held) > cfg.cargo_shift_share:
                    trip = Trip(
                        TripCause.CARGO_SHIFT, f"high-side share jumped to {share:.3f} off its trend {predicted:.3f}", t
                    )
                    return shift_or_lift(trip, predicted, share, angle, fit, cfg)
                if abs(r) > cfg.cargo_shift_share:
                    return None  # an odd frame: not part of the trend
        elif len(w.recent) >= SHIFT_LOOKBACK + 2:
            # no trend yet (the first 0.75 deg): a step of the share that holds for three samples against the
            # share 50 ms before is a shift (a single odd frame is not)
            now = _median([w.recent[-2], w.recent[-1], share])
            before = w.recent[0]
            if abs(now - before) > cfg.cargo_shift_share:
                trip = Trip(
                    TripCause.CARGO_SHIFT,
                    f"high-side share stepped to {now:.3f} from {before:.3f} before the trend was established",
                    t,
                )
                return shift_or_lift(trip, before, now, angle, None, cfg)
        w.recent.append(share)
        line.add(angle, share)
        if line.n % 5 == 0 and line.n >= cfg.trend_min_points and line.span >= cfg.trend_min_span_rad:
            return lift_trend_trip(line.fit(), angle, cfg, t)  # the trend moves slowly: every fifth sample
        return None

    def _angle_step(self, sample: StampedSample, state: DeckState, w: _TiltWatch) -> Trip | None:
        """Compare each inclinometer sample with the previous one and with the jacks' motion between them. The
        interval comes from the sensor's own counter when it has one (the receive times bunch up on a busy host)."""
        counter = sample.raw.counter
        prev, w.prev_angle = w.prev_angle, (counter, sample.t_s, state.angle_rad)
        if prev is None:
            return None
        if counter is not None and prev[0] is not None:
            steps = (counter - prev[0]) % 65536
            if not 0 < steps < 100:  # restarted or far apart: no step to judge
                return None
            dt = steps * self.cfg.angle_period_s
        else:
            dt = sample.t_s - prev[1]
        return guard_angle_step(prev[2], state.angle_rad, dt, state.velocity_rad_s, self.cfg, state.t_s)

    def _safe_stop(self, trip: Trip) -> Trip:
        """The drive does not answer: a quick stop it may never receive is not enough. Use every channel the port
        has left (DeckPort adapters that have them implement ``safe_stop(reason) -> list[str]``)."""
        safe_stop = getattr(self.port, "safe_stop", None)
        if safe_stop is None:
            return trip
        try:
            done = list(safe_stop(trip.detail))
        except Exception:  # noqa: BLE001 - the disable below still goes out
            log.exception("safe stop failed")
            done = ["safe stop failed"]
        self.safe_stopped = True
        new = Trip(trip.cause, f"{trip.detail}; safe stop: {', '.join(done) or 'no channel left'}", trip.t_s)
        with self._lock:
            if self._latched is trip:
                self._latched = new
            self.trips[:] = [new if t is trip else t for t in self.trips]
        return new

    def _escalation(self, state: DeckState) -> Trip | None:
        """While latched only a worse cause counts: e-stop or a drive that can no longer be commanded."""
        assert self._latched is not None
        if REACTIONS[self._latched.cause] is Reaction.DISABLE:
            return None
        for g in (guard_estop, guard_drive_fault):
            trip = g(state, self.cfg)
            if trip is not None:
                return trip
        return None

    def _react(self, trip: Trip) -> None:
        port = self.port
        try:
            port.stop_now()
        except Exception:  # noqa: BLE001 - keep going: the follow-up may still make it safe
            log.exception("quick stop command failed")
        if trip.cause in SAFE_STOP_ON:
            trip = self._safe_stop(trip)
        reaction = REACTIONS[trip.cause]
        log.warning("SAFETY TRIP %s (%s): %s", trip.cause.value, reaction.value, trip.detail)
        try:
            if reaction is Reaction.LOWER:
                port.lower(self.cfg.lower_rate_rad_s)
            elif reaction is Reaction.HOLD:
                port.hold()
            else:
                port.disable_drive()
        except Exception:  # noqa: BLE001
            log.exception("trip reaction %s failed; disabling the drive", reaction.value)
            try:
                port.disable_drive()
            except Exception:  # noqa: BLE001
                log.exception("drive disable failed")
        if self.on_trip is not None:
            self.on_trip(trip)
