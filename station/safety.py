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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from model.units import DEG

from .daq import DeckState, StampedSample
from .ports import DeckPort, DeviceHealth, DriveState

log = logging.getLogger(__name__)

HARD_MAX_ANGLE_RAD = 7.5 * DEG  # the station never tilts beyond this, whatever the config says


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
        "the deck is lowering and no verdict is given: free disk space or release the database, then restart"
        " the station"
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

    def __post_init__(self) -> None:
        if not 0 < self.max_angle_rad <= HARD_MAX_ANGLE_RAD + 1e-12:
            raise ValueError(
                f"safety max angle {self.max_angle_rad / DEG:.2f} deg is outside (0, 7.5] deg; fix the station config"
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


def guard_lift_trend(
    angles_rad: np.ndarray, shares: np.ndarray, current_rad: float, cfg: SafetyConfig, t_s: float = math.nan
) -> Trip | None:
    """Trip when the linear trend of H/(H+L) vs angle reaches min_high_share within the margin."""
    if len(angles_rad) < cfg.trend_min_points or float(np.ptp(angles_rad)) < cfg.trend_min_span_rad:
        return None
    fit = share_trend(angles_rad, shares)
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
    ref_total_n: float, ref_front_share: float, total_n: float, front_share: float, angle_rad: float, cfg: SafetyConfig
) -> Trip | None:
    """Vehicle creep: the scale total (corrected by cos angle) or the front/rear split moves."""
    expected = ref_total_n * math.cos(angle_rad) if math.isfinite(angle_rad) else ref_total_n
    if expected > 0 and abs(total_n - expected) / expected > cfg.creep_total_frac:
        return Trip(TripCause.CREEP, f"scale total {total_n:.0f} N, expected {expected:.0f} N")
    if math.isfinite(front_share) and abs(front_share - ref_front_share) > cfg.creep_front_share:
        return Trip(TripCause.CREEP, f"front/rear load split moved from {ref_front_share:.3f} to {front_share:.3f}")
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
    angles: list[float] = field(default_factory=list)
    shares: list[float] = field(default_factory=list)
    prev_angle: tuple[int | None, float, float] | None = None  # (counter, station time s, angle rad)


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
            self._tilt is not None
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
            angles, shares = np.asarray(w.angles), np.asarray(w.shares)
            if len(angles) >= cfg.trend_min_points and float(np.ptp(angles)) >= cfg.trend_min_span_rad:
                fit = share_trend(angles, shares)
                if fit is not None:
                    trip = guard_cargo_shift(fit[0] + fit[1] * state.angle_rad, share, cfg)
                    if trip is not None:
                        return Trip(trip.cause, trip.detail, t)
            elif len(shares) >= SHIFT_LOOKBACK + 2:
                # no trend yet (the first 0.75 deg): a step of the share that holds for three samples against the
                # share 50 ms before is a shift (a single odd frame is not)
                now = float(np.median([*shares[-2:], share]))
                before = float(shares[-SHIFT_LOOKBACK - 2])
                if abs(now - before) > cfg.cargo_shift_share:
                    return Trip(
                        TripCause.CARGO_SHIFT,
                        f"high-side share stepped to {now:.3f} from {before:.3f} before the trend was established",
                        t,
                    )
            w.angles.append(state.angle_rad)
            w.shares.append(share)
            if len(w.angles) % 5 == 0:  # the trend moves slowly: refit every fifth sample
                trip = guard_lift_trend(np.asarray(w.angles), np.asarray(w.shares), state.angle_rad, cfg, t)
                if trip is not None:
                    return trip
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
