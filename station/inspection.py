"""The headless inspection runner: one ``Inspection`` session per deck, used by the CLI and the console.

It wires the acquisition (station.daq), the safety monitor (station.safety) and the sequencer
(station.sequencer) over a DeckPort. Operator actions are methods; automatic events (group on the scale,
standstill, target angle, level) come from the samples on the acquisition thread. ``snapshot()`` is a
thread-safe, immutable view for the console (10-20 Hz). SI units throughout (angles rad, loads N, s).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from drivers.canopen_common import timekeeping
from model.entry_ranges import ENTRY_RANGES
from model.inputs import control_characters
from model.recording import GROUP_NAMES, AxleGeometry, GroupRecord, OperatorEntries, Recording, TiltSamples
from model.units import DEG
from model.verdict import Verdict

from .daq import Daq, DeckState, RawSink, StampedSample
from .errors import InputError, SafetyTrip, SequenceError, StationError
from .ports import DeckPort, DeviceHealth, DriveState, PadLoads
from .safety import (
    CREEP_REF_S,
    HARD_MAX_ANGLE_RAD,
    STANDSTILL_DRIFT_FRACTION,
    MotionDebounce,
    Reaction,
    SafetyConfig,
    SafetyMonitor,
    Trip,
    TripCause,
    guard_creep,
    is_level,
    is_standstill,
)
from .sequencer import INSTRUCTIONS, OPERATOR_EVENTS, Event, Sequencer, State, TransitionRecord

if TYPE_CHECKING:
    from .log.pending import PendingEvent

log = logging.getLogger(__name__)

GROUP_LABELS = {"front": "front axle", "tractor_rear": "tractor rear group", "trailer": "trailer group"}
TILT_GROUPS = ("tractor_rear", "trailer")  # the report tilts the rear groups; the front axle is weighed
G0_KG = 9.80665  # N per kg: events give loads in kg, the operator's unit
# Trips after which the tilt samples so far are kept: the guard ended the tilt because the vehicle neared lift,
# or because the high-side share jumped off its trend. Such a jump is either the body snapping over on soft
# springs ahead of a lift (the vehicle showed what it does up to that angle) or the load sliding; either way
# the samples before it measure the vehicle as it came onto the deck.
KEEP_TILT_ON = (TripCause.HIGH_SIDE_LOAD, TripCause.LIFT_PREDICTED, TripCause.CARGO_SHIFT)
# Of those, the ones where nothing had happened yet keep the lowering too; after a jump or with the high side
# all but unloaded, the lowering runs on the other side of it: the tilt is cut at the sample that tripped.
KEEP_LOWERING_ON = (TripCause.LIFT_PREDICTED,)
# ... but a vehicle whose load moved on the deck never passes: its PASS becomes REFER with this reason.
NO_PASS_AFTER = {TripCause.CARGO_SHIFT: "the load shifted during the tilt: have it secured, then inspect again"}
# A tilt the guard stopped because the high side had nearly unloaded is itself a measurement: the vehicle neared
# wheel lift at that deck angle, so its threshold is about tan(angle) or less. Far below the limit (under half of
# it) that decides the verdict whatever the model makes of the data.
NEAR_LIFT_TRIPS = (TripCause.HIGH_SIDE_LOAD, TripCause.LIFT_PREDICTED)
DECK_FAIL_FRACTION = 0.5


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


class InspectionLog(Protocol):
    """What the runner needs from the station log (RepositoryLog adapts station.log.repository)."""

    def begin(self, meta: Mapping[str, Any]) -> int: ...

    def event(self, inspection_id: int, t_s: float, kind: str, text: str) -> None: ...

    def group(self, inspection_id: int, name: str) -> int: ...

    def group_weighed(self, group_id: int, high_n: float, low_n: float, axles: tuple[AxleGeometry, ...]) -> None: ...

    def group_skipped(self, group_id: int, reason: str) -> None: ...

    def close(self, inspection_id: int, recording: Recording | None, summary: Mapping[str, Any]) -> None: ...


DEVICE_ERROR_EVENT_S = 1.0  # data s: a device's errors (that leave it healthy) are logged at most this often
STARTUP_GRACE_S = 0.5  # data s after the first watchdog tick in which a device that is not up yet is not an event


def _analyse(recording: Recording) -> Any:
    """The one call into the analysis (model.analysis.analyse)."""
    from model.analysis import analyse  # on first use: the station starts without the analysis's imports

    return analyse(recording)


# vehicle details beside the id: the tractor's plate (the log's plate column), the trailer's, the unit numbers
VEHICLE_KEYS = ("plate", "trailer_plate", "tractor_unit", "trailer_unit")

# An analysis that ends NOT ASSESSED with one of these reasons stopped at the operator's entries: they go back to
# the operator (model.analysis words its estimation failures so).
ENTRY_PROBLEM_PREFIXES = ("the vehicle description is incomplete",)

# The entry field (console field id) an estimation parameter comes from (model.estimate.EstimationError.parameter).
ENTRY_FIELDS = {
    "tyres": "tyre_front",
    "spring1": "front_capacity",
    "spring2": "rating_tractor_rear",
    "spring3": "rating_trailer",
    "S2": "spacing_tractor_rear",
    "S3": "spacing_trailer",
    "suspensions": "susp_tractor_rear",
    "WS2": "tractor_size",
}


class EntriesRejected(InputError):  # noqa: N818 - an InputError, named for what happened
    """An operator entry the analysis cannot use; ``field``: the entry it concerns (console field id) or None.
    The inspection stays at (or returns to) the entries with every measurement kept."""

    def __init__(self, message: str, field_id: str | None):
        super().__init__(message, "correct the entry and submit again: the measurements are kept")
        self.field = field_id


def tilt_fit_text(g: Any) -> str:
    """'; apparent CG 1.62 m +-0.03, fit rms 0.4%, rigid body ok' for a group's tilt (model.cg, the method the
    analysis uses), or '' when it cannot be fitted yet. Tells the operator at once whether the tilt is usable."""
    if g.tilt is None or len(g.tilt) < 10 or not g.axles:
        return ": too few samples"
    try:
        from model.cg import analyse_tilt

        t = g.tilt
        res = analyse_tilt(
            np.asarray(t.theta_deg) * DEG,
            np.asarray(t.high_n),
            np.asarray(t.low_n),
            float(np.mean([a.track_m for a in g.axles])),
            t_s=np.asarray(t.t_s),
            direction=[d if d in ("up", "down") else "up" for d in t.direction],
        )
        b = res.best
    except Exception as exc:  # noqa: BLE001 - a note for the operator; the analysis decides
        return f": no CG fit ({getattr(exc, 'user_message', exc)})"
    rigid = "rigid body ok" if b.rigid_body_ok else "rigid body NO (body rolled on its springs)"
    return f": apparent CG {b.z_m:.2f} m +-{b.stderr_m:.2f}, rms {b.residual_rms * 100:.1f}% of load, {rigid}"


def entries_problem(groups: Any, entries: OperatorEntries) -> EntriesRejected | None:
    """The first problem model.estimate finds in ``entries`` for the weighed ``groups`` (None: none). The trailer
    CG height is not known yet: a nominal one stands in, and only what comes from the entries is reported."""
    from model.estimate import EstimationError, estimate_vehicle

    try:
        estimate_vehicle(groups, entries, ZS3_m=NOMINAL_ZS3_M)
    except EstimationError as exc:
        if exc.parameter in (None, "ZS3") or exc.user_message.startswith("the estimated vehicle is inconsistent"):
            return None  # about the vehicle as a whole (or the stand-in height): the analysis judges it
        if exc.parameter.startswith(("WAXL", "WU")) or "group was weighed" in exc.user_message:
            return None  # the measurement, not the entries
        fid = ENTRY_FIELDS.get(exc.parameter)
        if exc.parameter == "tyres":
            for g in ("front", "tractor_rear", "trailer"):
                if exc.user_message.startswith(g.replace("_", " ")):
                    fid = f"tyre_{g}"
        if fid and fid.startswith("rating_") and "rating" not in exc.user_message:
            fid = "susp_" + fid[len("rating_") :]
        return EntriesRejected(exc.user_message, fid)
    except Exception:  # noqa: BLE001 - the pre-check never blocks: the analysis gives the final word
        log.exception("entries pre-check failed")
    return None


NOMINAL_ZS3_M = 1.8  # a loaded semitrailer's sprung-mass CG height, m: only for the entries pre-check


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
class _Group:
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


_DIRECTIONS = {State.TILTING: "up", State.HOLDING: "hold", State.LOWERING: "down"}

_ACTION_EVENTS: dict[str, Event] = {
    "weigh": Event.WEIGH,
    "tilt": Event.TILT,
    "lower": Event.LOWER,
    "next_group": Event.NEXT_GROUP,
    "repeat_tilt": Event.REPEAT_TILT,
    "skip_group": Event.SKIP_GROUP,
    "abort": Event.ABORT,
    "acknowledge_fault": Event.ACKNOWLEDGE,
    "confirm_lowering": Event.CONFIRM_LOWER,
    "submit_entries": Event.SUBMIT_ENTRIES,
}
assert set(_ACTION_EVENTS.values()) == set(OPERATOR_EVENTS)


class Inspection:
    """One deck's inspection session. Create, call ``open()``, then ``start(...)`` and the operator actions."""

    def __init__(
        self,
        port: DeckPort,
        config: InspectionConfig | None = None,
        *,
        sink: RawSink | None = None,
        log_store: InspectionLog | None = None,
        clock: Callable[[], float] = time.monotonic,
        analyse: Callable[[Recording], Any] = _analyse,
        ticket_writer: Callable[[Recording, Any, Mapping[str, Any]], str | None] | None = None,
        entries_check: Callable[[Any, OperatorEntries], EntriesRejected | None] | None = None,
    ):
        """``entries_check(groups, entries)``: the pre-check of the operator's entries before the analysis
        (default: ``entries_problem`` with the real analysis, none with a stand-in)."""
        self.port = port
        self.start_checks: list[Callable[[], str | None]] = []  # more reasons not to start (calibration overdue)
        self.entries_check = entries_check if entries_check is not None else (
            entries_problem if analyse is _analyse else None
        )
        self.config = checked_config(config or InspectionConfig(), port.limits.max_angle_rad)
        self.clock = clock
        self.log_store = log_store
        self.analyse_fn = analyse
        self.ticket_writer = ticket_writer
        # a simulated deck's gated clock is data time from 0: the station's time is the deck's (no start-up epoch)
        gated = getattr(getattr(port, "timebase", None), "gated", False)
        self.daq = Daq(port, sink, time_scale=self.config.time_scale, epoch_host_s=0.0 if gated else None)
        self.monitor = SafetyMonitor(port, self.config.safety, on_trip=self._on_trip, clock=clock)
        self.daq.add_listener(self.monitor.on_sample, first=True)
        self._motion = MotionDebounce(self.config.safety.standstill_release_s)  # standstill hysteresis
        self._still_ref: tuple[float, float] | None = None  # window means (N, front share) where it stopped
        self.daq.add_listener(self._on_sample)
        self._lock = threading.RLock()
        self.seq = Sequencer(self, clock=clock, on_transition=self._on_transition)
        self._events: deque[EventView] = deque(maxlen=200)
        self._startup_checked = False
        self._streams_t: float | None = None
        self._keep_tilt = False
        self._reset_session()
        self._ticker: threading.Thread | None = None
        self._stop_ticker = threading.Event()
        self._closers: list[threading.Thread] = []  # the threads closing ended records in the log
        self._closers_lock = threading.Lock()

    # --- life cycle -----------------------------------------------------------------------
    def _reset_session(self) -> None:
        self.vehicle_id = ""
        self.vehicle_details: dict[str, str] = {}
        self.vehicle_class = ""
        self.operator = ""
        self.inspection_id: int | None = None
        self.started_at: str | None = None
        self._groups = [_Group(n) for n in GROUP_NAMES[: self.config.expected_groups]]
        self._gi = 0
        self._need_clear = False  # the previous group must leave the scale before the next counts
        self._prev_total_n = 0.0
        self._standstill = False
        self._tilt_t: dict[str, float] = {}
        self.entries: OperatorEntries | None = None
        self.result: Any = None
        self.not_assessed: list[str] = []
        self.verdict_notes: list[str] = []  # why the verdict differs from the analysis's
        self.verdict: Verdict | None = None
        self.ticket_path: str | None = None
        self.abort_reason: str | None = None
        self.fault: Trip | None = None
        self.summary: dict[str, Any] = {}
        self._log_lost = ""  # why the raw-sample log lost samples of this inspection: it never gets a verdict

    def open(self, watchdog_hz: float = 20.0) -> None:
        """Start acquisition and (if ``watchdog_hz`` > 0) the watchdog ticker thread."""
        self.daq.start()
        if watchdog_hz > 0 and self._ticker is None:
            self._ticker = threading.Thread(target=self._tick_loop, args=(1.0 / watchdog_hz,), daemon=True)
            self._ticker.start()

    def close(self) -> None:
        self._stop_ticker.set()
        if self._ticker is not None:
            self._ticker.join(2.0)
            self._ticker = None
        if not self.wait_record_closed():
            log.error("an ended inspection is still being closed in the log; the next start closes it (recovery)")

    def _tick_loop(self, period_s: float) -> None:
        timebase = getattr(self.port, "timebase", None)
        if timebase is not None and getattr(timebase, "gated", False):
            # a simulated deck's clock: tick every period of data time, and the deck waits for each tick
            with timekeeping(timebase):
                while not self._stop_ticker.is_set():
                    timebase.sleep_s(period_s)
                    if not self._stop_ticker.is_set():
                        self._tick_safely()
            return
        while not self._stop_ticker.wait(period_s):
            self._tick_safely()

    def _tick_safely(self) -> None:
        try:
            self.tick()
        except Exception:  # noqa: BLE001 - the watchdog must keep running
            log.exception("watchdog tick failed")

    def tick(self) -> None:
        """Slow checks that cannot wait for a sample: the data-age watchdogs and the drivers' health (a change of
        a device's health is logged: every device fault leaves an event, whether it trips or not)."""
        health = self.port.health()
        self.monitor.check_watchdogs(self.daq.latest(), health)
        failed = getattr(self.port, "command_errors", ())  # the deck's command thread: a command that failed
        logged = self.__dict__.setdefault("_command_errors_logged", [0])
        for text in list(failed[logged[0] :]):
            self._event("fault", f"deck command failed: {text}")
            logged[0] += 1
        seen = self.__dict__.setdefault("_health_seen", {})
        counted = self.__dict__.setdefault("_errors_seen", {})  # name -> (errors logged, data time logged)
        now = self.clock()
        opened = self.__dict__.setdefault("_ticking_since", now)
        for name, h in health.items():
            if name not in seen and not h.ok and now - opened < STARTUP_GRACE_S:
                continue  # not up yet: its first heartbeat may still be on the way (no event for that)
            if seen.get(name, True) != h.ok:
                self._event("device", f"{name}: {h.message or 'not healthy'}" if not h.ok else f"{name}: healthy again")
            seen[name] = h.ok
            # a device error that leaves the device healthy (an angle jump, a CRC error) is logged too, at most
            # once a second per device, with how many came since the last event
            n0, t0 = counted.setdefault(name, (h.errors, -math.inf))
            if h.errors > n0 and h.ok and now - t0 >= DEVICE_ERROR_EVENT_S:
                self._event("device", f"{name}: {h.errors - n0} new error(s): {h.message or 'see the device screen'}")
                counted[name] = (h.errors, now)

    @property
    def started_up(self) -> bool:
        """True once the first angle sample has been checked (level, or recovery)."""
        return self._startup_checked

    @property
    def state(self) -> State:
        return self.seq.state

    @property
    def group(self) -> _Group | None:
        return self._groups[self._gi] if self._gi < len(self._groups) else None

    # --- operator actions ---------------------------------------------------------------------
    def start(
        self, vehicle_id: str, vehicle_class: str, operator: str, *, vehicle: Mapping[str, str] | None = None
    ) -> None:
        """Identify the vehicle and begin (plate, permit or any id; the class sets the threshold). ``vehicle``:
        the details the console captures (VEHICLE_KEYS: tractor plate, trailer plate, unit numbers), logged."""
        details = {k: str(v).strip() for k, v in (vehicle or {}).items() if k in VEHICLE_KEYS and str(v).strip()}
        for k, v in details.items():
            if control_characters(v):
                raise InputError(f"{k.replace('_', ' ')} holds control characters", "type letters and digits only")
        for name, v in (("vehicle id", vehicle_id), ("vehicle class", vehicle_class), ("operator", operator)):
            if not isinstance(v, str) or not v.strip():
                raise InputError(f"{name} is empty", f"enter the {name} before starting")
            bad = control_characters(v)
            if bad:  # an escape sequence or a printer command would reach the ticket and the log
                raise InputError(
                    f"{name} holds control character(s) {', '.join(sorted(set(bad)))}", "type letters and digits only"
                )
        with self._lock:
            self._pending_id = (vehicle_id.strip(), vehicle_class.strip(), operator.strip())
            self._pending_vehicle = details
            self.seq.fire(Event.START, f"operator {operator.strip()}: start {vehicle_id.strip()}")

    def weigh(self) -> None:
        self._operator(Event.WEIGH, "operator: weigh")

    def tilt(self) -> None:
        self._operator(Event.TILT, "operator: tilt")

    def lower(self) -> None:
        self._operator(Event.LOWER, "operator: lower")

    def next_group(self) -> None:
        self._operator(Event.NEXT_GROUP, "operator: next group")

    def repeat_tilt(self) -> None:
        self._operator(Event.REPEAT_TILT, "operator: repeat tilt")

    def confirm_lowering(self) -> None:
        self._operator(Event.CONFIRM_LOWER, "operator confirmed lowering")

    def skip_group(self, reason: str) -> None:
        if not reason or not reason.strip():
            raise InputError("a skipped group needs a reason", "say why the group is not measured")
        with self._lock:
            self._skip_reason = reason.strip()
            self._operator(Event.SKIP_GROUP, f"operator: skip group ({reason.strip()})")

    def abort(self, reason: str) -> None:
        if not reason or not reason.strip():
            raise InputError("an abort needs a reason", "say why the inspection is aborted")
        with self._lock:
            self.abort_reason = reason.strip()
            self._operator(Event.ABORT, f"operator: abort ({reason.strip()})")

    def estop(self, source: str = "console key") -> None:
        """Software e-stop (the console key): quick stop and disable now, whatever the step."""
        self.monitor.estop(source, self.daq.latest().t_s)

    def drive_fault_reason(self) -> str | None:
        """None when a drive fault reset can be sent now, else why not (plain words)."""
        if self.daq.latest().drive_state is not DriveState.FAULT:
            return "the drive is not in fault"
        if getattr(self.port, "fault_reset", None) is None:
            return "this deck's drive cannot be reset from the station: reset it at the cabinet"
        return None

    def reset_drive_fault(self) -> None:
        """CiA 402 fault reset of the jack drive (operator or supervisor, once the cause is gone), logged with the
        drive's last EMCY code. The latched trip stays until it is acknowledged."""
        why = self.drive_fault_reason()
        if why is not None:
            raise InputError(f"no drive fault reset: {why}")
        emcy_fn = getattr(self.port, "drive_emcy", None)
        emcy = (emcy_fn() if callable(emcy_fn) else None) or "no EMCY code received"
        self._event("operator", f"drive fault reset requested ({emcy})")
        try:
            self.port.fault_reset()  # type: ignore[attr-defined]
        except Exception as exc:  # noqa: BLE001 - the drive's own words go to the operator and the log
            msg = getattr(exc, "user_message", None) or str(exc)
            self._event("info", f"drive fault reset failed ({emcy}): {msg}")
            raise InputError(
                f"the drive stays in fault ({emcy}): {msg}", "remove the cause (see the drive's display), then reset"
            ) from None
        self._event("info", f"drive fault reset done ({emcy}): acknowledge the trip (F9)")

    def recover_log(self) -> str | None:
        """Reopen a raw-sample log that failed, once the database is writable again: the events it could not take
        go in first (original times), inspections that ended meanwhile are closed (sealed, no verdict), the writer
        is reopened and an event says the log recovered. The inspection under way when it failed never gets a
        verdict. Returns why the log cannot be reopened yet (None: it takes samples, or it had not failed)."""
        failed = self.daq.log_error
        if not failed:
            return None
        reopen = getattr(self.daq.sink, "reopen", None)
        if reopen is None:
            return f"the raw-sample log failed ({failed}) and cannot be reopened here: restart the station"
        why: str | None = reopen()  # not under the lock: the acquisition thread must never wait for the database
        store = self.log_store
        if why is None and store is not None:
            try:
                why = store.write_pending() if hasattr(store, "write_pending") else None
                active = self.inspection_id if self.seq.state not in (State.IDLE, State.DONE, State.ABORTED) else None
                if why is None and hasattr(store, "close_left_open"):
                    closed = store.close_left_open(active)
                    if closed:
                        self._event("log", f"closed after the log recovered (no verdict): inspection(s) {closed}")
            except Exception as exc:  # noqa: BLE001 - still failing: the trip stays, the reason is shown
                why = f"the log still cannot be written: {str(exc).splitlines()[0]}"
        if why is not None:
            return why
        with self._lock:
            if self.inspection_id is not None and self.seq.state not in (State.IDLE, State.DONE, State.ABORTED):
                self._log_lost = failed
            self.daq.log_recovered()
            lost = f"; inspection {self.inspection_id} lost samples and gets no verdict" if self._log_lost else ""
            self._event("log", f"the raw-sample log recovered after it failed ({failed}){lost}")
        return None

    def acknowledge_fault(self) -> None:
        """Clear the latched trip once its cause is gone; a failed log is reopened first (``recover_log``)."""
        if self.daq.log_error:  # outside the lock: the check waits for a database another program holds
            why = self.recover_log()
            if why is not None:
                self._event("info", f"the log is not reopened yet: {why}")
                raise SafetyTrip(
                    f"cannot acknowledge: the log cannot take samples yet: {why}",
                    self.monitor.latched,
                    "free disk space or release the database, then acknowledge again",
                )
        with self._lock:
            trip = self.monitor.acknowledge(self.daq.latest())
            self._event("operator", f"fault acknowledged: {trip.cause.value}")
            if self.seq.state is State.TRIPPED:
                self.seq.fire(Event.ACKNOWLEDGE, f"operator acknowledged {trip.cause.value}")
            self.fault = None

    def check_entries(self, entries: OperatorEntries) -> EntriesRejected | None:
        """The entry problem the analysis would stop at (missing rating, unknown suspension, a spring that
        cannot carry the measured load ...), checked against the weighed groups before anything is analysed."""
        if self.entries_check is None or self._coverage_reasons():
            return None  # not assessable whatever the entries say: the coverage decides
        with self._lock:
            groups = self.recording().groups
        return self.entries_check(groups, entries)

    def submit_entries(self, entries: OperatorEntries) -> None:
        if not isinstance(entries, OperatorEntries):
            raise InputError("entries must be an OperatorEntries record")
        if self.seq.state is State.ENTRIES:
            problem = self.check_entries(entries)
            if problem is not None:
                self._event("info", f"entries refused before the analysis: {problem.user_message}")
                raise problem
        if self.seq.state is State.ENTRIES:
            self._flush_samples()  # every raw sample in the log before a verdict is computed from them
        with self._lock:
            self._pending_entries = entries
            self._operator(Event.SUBMIT_ENTRIES, "operator: entries submitted")
            rec = self.recording()
            run = not self.not_assessed
        # The analysis and the ticket run outside the locks: the acquisition thread must never wait for them.
        result: Any = None
        error: BaseException | None = None
        if run:
            try:
                result = self.analyse_fn(rec)
            except Exception as exc:  # noqa: BLE001 - any analysis failure ends "not assessed", measurements kept
                error = exc
        with self._lock:
            self._take_result(result, error)
            rejected = self._entries_rejected_by(result)
            if rejected is not None:
                self.seq.fire(Event.ENTRIES_REJECTED, rejected.user_message)
                raise rejected
            self.seq.fire(Event.ANALYSED, f"verdict: {self.verdict}")
            summary = self.summary = self.result_summary()
            rec = self.recording()
        if self.ticket_writer is not None:
            self._flush_samples()  # every raw sample in the log before the ticket seals it
            try:
                self.ticket_path = self.ticket_writer(rec, self.result, summary)
            except StationError as exc:
                self._event("info", f"ticket not written: {exc.user_message}")
            self.summary["ticket_path"] = self.ticket_path
        with self._lock:
            self.seq.fire(Event.TICKET_DONE, f"ticket: {self.ticket_path or 'none'}")
        if not self.wait_record_closed():  # the console's thread: the record is closed when the verdict is given
            self._event("log", "the record is still being closed in the log (the database is slow or locked)")

    def _operator(self, event: Event, cause: str) -> None:
        with self._lock:
            self._event("operator", cause)
            try:
                self.seq.fire(event, cause)
            except SequenceError as exc:  # a refused action is part of the record (a weighing on faulted cells)
                self._event("info", f"refused: {exc.user_message}")
                raise

    # --- guards (named in station.sequencer.TRANSITIONS) ------------------------------------
    def _latest(self) -> DeckState:
        return self.daq.latest()

    def _deck_level(self, s: DeckState) -> bool:
        return is_level(s.angle_rad, self.config.safety.level_tol_rad)

    def guard_may_start(self) -> str | None:
        if self.monitor.latched is not None:
            return "a safety fault is latched: acknowledge it first"
        s = self._latest()
        if not self._deck_level(s):
            return "the deck is not level"
        # a vehicle still on the deck would be measured as the new one (its axles decoded as the new vehicle's)
        if s.loads.total_n >= self.config.safety.min_on_scale_n / 2:
            return (
                f"the scale is occupied ({s.loads.total_n / 9.80665:.0f} kg): the last vehicle must drive off first"
            )
        if s.strip_closed:
            return "the switch strip is occupied: the last vehicle must drive off first"
        for check in self.start_checks:
            why = check()
            if why:
                return why
        return None

    def guard_drive_ready(self) -> str | None:
        if self.monitor.latched is not None:
            return "a safety fault is latched: acknowledge it first"
        return None

    def _fit_reason(self) -> str | None:
        g = self.group
        if g is None:
            return "no group"
        axles = self._group_axles(g.name)
        spread = sum(a.spacing_to_previous_m or 0.0 for a in axles[1:])
        room = self.port.limits.scale_length_m - self.config.scale_margin_m
        if spread > room:
            return f"the group does not fit the scale ({spread:.2f} m of axles on {room:.2f} m)"
        return None

    def _group_axles(self, name: str) -> tuple[AxleGeometry, ...]:
        return dict(self.port.decoded_groups()).get(name, ())

    def guard_standstill(self) -> str | None:
        reasons = []
        if not self._standstill or self._motion.pending:
            reasons.append("the vehicle is not at standstill")
        fit = self._fit_reason()
        if fit:
            reasons.append(fit)
        bad = self._window_fault_reason()
        if bad:
            reasons.append(bad)
        return "; ".join(reasons) or None

    def _window_fault_reason(self) -> str | None:
        """No load enters a weighing from a channel that is faulted, overloaded or noisy in its window, nor from
        an indicator that has gone silent or reports errors (lost or corrupted frames)."""
        sc = self.config.safety
        age = self._latest().host_age_s("loads", self.clock())
        if age > sc.heartbeat_timeout_host_s:
            return f"no load-cell data for {age:.1f} s: check the indicator and its cable, then weigh again"
        lc = self.port.health().get("loadcells")
        if lc is not None and not lc.ok:
            return f"the load cells report: {lc.message or 'not healthy'}; weigh again once they are healthy"
        faults = self.daq.window_faults(sc.standstill_window_s)
        if not faults:
            return None
        return (
            f"load-cell readings faulted in the weighing window ({', '.join(faults)}): weigh again once every"
            " channel reads clean, or skip the group"
        )

    def guard_tilt_allowed(self) -> str | None:
        g = self.group
        if g is None or g.name not in TILT_GROUPS:
            return "the front axle is weighed, not tilted"
        if self.monitor.latched is not None:
            return "a safety fault is latched"
        s = self._latest()
        reasons = []
        fit = self._fit_reason()
        if fit:
            reasons.append(fit)
        if self._log_lost:
            reasons.append(
                f"this inspection lost samples when the log failed ({self._log_lost}): it gets no verdict; abort it"
                " and start a new one"
            )
        reasons += self._interlocks(s)
        bad = self._window_fault_reason()  # the tilt starts with a weighing (its zero-tilt reference)
        if bad:
            reasons.append(bad)
        return "; ".join(reasons) or None

    def _interlocks(self, s: DeckState) -> list[str]:
        from .safety import tilt_interlocks

        on_scale = s.loads.total_n >= self.config.safety.min_on_scale_n
        return tilt_interlocks(
            s,
            self.config.safety,
            standstill=self._standstill and not self._motion.pending,
            group_on_scale=on_scale,
            health=self.port.health(),
            now_host_s=self.clock(),
            log_not_ready=self.daq.sink_not_ready(),
        )

    def guard_measured(self) -> str | None:
        g = self.group
        return None if g is not None and g.zero_high_n is not None else "the group is not weighed yet"

    def guard_measured_and_more(self) -> str | None:
        return self.guard_measured() or self.guard_more_groups()

    def guard_more_groups(self) -> str | None:
        if self._gi + 1 < len(self._groups):
            return None
        return "that was the last group"

    def guard_entries_valid(self) -> str | None:
        e = getattr(self, "_pending_entries", None)
        if e is None:
            return "no entries"
        for name, rng in ENTRY_RANGES.items():  # the console's and the scenarios' ranges (model.entry_ranges)
            value = getattr(e, name)
            for k, v in (value.items() if isinstance(value, Mapping) else [("", value)]):
                if v is not None and v not in rng:
                    return f"{rng.what}{f' of {k}' if k else ''} must be {rng.text}, got {v!r}"
        return None

    def guard_deck_level(self) -> str | None:
        s = self._latest()
        return None if self._deck_level(s) and abs(s.velocity_rad_s) < 1e-4 else "the deck is not level"

    def guard_level_inspecting(self) -> str | None:
        if self.inspection_id is None and not self.vehicle_id:
            return "no inspection"
        return self.guard_deck_level()

    def guard_level(self) -> str | None:
        return self.guard_deck_level()

    def guard_inspecting(self) -> str | None:
        return None if self.vehicle_id else "no inspection"

    # --- actions ------------------------------------------------------------------------------
    def action_begin(self, cause: str) -> None:
        vid, vclass, op = self._pending_id
        self._reset_session()
        self.vehicle_id, self.vehicle_class, self.operator = vid, vclass, op
        self.vehicle_details = dict(getattr(self, "_pending_vehicle", {}))
        self.started_at = datetime.now(UTC).isoformat(timespec="seconds")
        self._prev_total_n = self._latest().loads.total_n
        self._need_clear = self._prev_total_n >= self.config.safety.min_on_scale_n
        self.port.reset_strip()
        if self.log_store is not None:
            self.inspection_id = self.log_store.begin(
                {
                    "vehicle_id": vid,
                    "vehicle_class": vclass,
                    "operator": op,
                    "started_at": self.started_at,
                    "station": dict(self.config.station),
                    **self.vehicle_details,
                }
            )

    def action_lower(self, cause: str) -> None:
        self.monitor.holding(False)
        self.port.enable_drive()
        self.port.lower(self.config.lower_rate_rad_s)
        self._tilt_t.setdefault("lower", self._latest().t_s)

    def action_stop_level(self, cause: str) -> None:
        self.port.hold()
        self.port.disable_drive()

    def _zero_loads(self, window_s: float | None = None) -> tuple[float, float, float, float]:
        """Means of the last ``window_s`` (default: the standstill window) of loads: high, low, total (N), front
        share."""
        rows = self.daq.load_window(self.config.safety.standstill_window_s if window_s is None else window_s)
        m = rows[:, 1:5].mean(axis=0) if len(rows) else np.zeros(4)
        high = float(m[0] + m[1])
        low = float(m[2] + m[3])
        total = float(m.sum())
        front = float(m[0] + m[2]) / total if total > 0 else math.nan
        return high, low, total, front

    def action_weigh(self, cause: str) -> None:
        g = self.group
        assert g is not None
        high, low, _, _ = self._zero_loads()
        g.zero_high_n, g.zero_low_n = high, low
        self._prev_total_n = high + low
        g.axles = self._group_axles(g.name)
        if self.log_store is not None and g.log_id is not None:
            try:
                self.log_store.group_weighed(g.log_id, high, low, g.axles)
            except StationError as exc:
                self._event("info", f"log: {exc.user_message}")
        kg = (high + low) / G0_KG, high / G0_KG, low / G0_KG
        self._event("info", f"{GROUP_LABELS[g.name]} weighed: {kg[0]:,.0f} kg (high {kg[1]:,.0f}, low {kg[2]:,.0f})")

    def action_begin_tilt(self, cause: str) -> None:
        g = self.group
        assert g is not None
        self.action_weigh(cause)
        # the creep references: where the vehicle stands now (the last CREEP_REF_S of the window; the whole
        # window's mean still holds the tail of its arrival: 0.0016 of front share, 13 mm, in scenario test1)
        _, _, total, front = self._zero_loads(CREEP_REF_S)
        g.tilt = None
        g.ended_by = None
        self.monitor.arm_tilt(total, front)
        self._tilt_t = {"up": self._latest().t_s}
        self._begin_attempt(g, self._tilt_t["up"])
        self.port.enable_drive()
        self.port.command_tilt_rate(self.config.tilt_rate_rad_s)

    def action_hold(self, cause: str) -> None:
        self.port.hold()
        self.monitor.holding(True)
        self._tilt_t["hold"] = self._latest().t_s

    def action_finish_tilt(self, cause: str) -> None:
        self.port.hold()
        self.port.disable_drive()
        self.monitor.tilt_done()  # the creep guard watches on until the operator moves on
        g = self.group
        assert g is not None
        self._build_tilt(g, self._latest().t_s)

    def _begin_attempt(self, g: _Group, t_start: float) -> None:
        n = len(g.attempts) + 1
        for a in g.attempts:
            if a["used"]:
                a["used"], a["reason"] = False, f"replaced by the repeated tilt (attempt {n})"
        g.attempts.append(
            {"attempt": n, "t_start_s": t_start, "t_end_s": t_start, "ended_by": "", "used": False, "reason": ""}
        )

    def _end_attempt(self, g: _Group, t_end: float, used: bool, reason: str) -> None:
        """Close the group's current tilt attempt and put every attempt on the record (what the verdict used)."""
        if not g.attempts:
            self._begin_attempt(g, self._tilt_t.get("up", t_end))
        a = g.attempts[-1]
        trip = self.fault.cause.value if self.fault is not None and "trip" in self._tilt_t else None
        a.update(t_end_s=t_end, ended_by=f"trip: {trip}" if trip else "completed", used=used, reason=reason)
        self._log_attempts(g)

    def _log_attempts(self, g: _Group) -> None:
        """Put the group's tilt attempts on the record (which one the verdict used, and why not the others)."""
        store = getattr(self.log_store, "tilt_attempts", None)
        if store is not None and g.log_id is not None:
            try:
                store(g.log_id, [dict(x) for x in g.attempts])
            except StationError as exc:
                self._event("info", f"log: {exc.user_message}")

    def _tilt_samples(self, g: _Group, t0: float, t1: float) -> TiltSamples:
        """The tilt's samples as the log holds them (the same rows, angles and passes `station replay` reads), or,
        with no sample log, from the acquisition buffer."""
        logged = getattr(self.daq.sink, "logged_tilt", None)
        if logged is not None and g.log_id is not None:
            tilt: TiltSamples = logged(g.log_id, t0, t1)
            return tilt
        rows = self.daq.tilt_rows(t0, t1)
        tt = self._tilt_t
        t_hold = tt.get("hold", tt.get("lower", tt.get("trip", t1)))
        t_low = tt.get("lower", tt.get("trip", t1))
        return TiltSamples(
            t_s=tuple(float(x) for x in rows[:, 0]),
            theta_deg=tuple(float(x) / DEG for x in rows[:, 5]),
            high_front_n=tuple(float(x) for x in rows[:, 1]),
            high_rear_n=tuple(float(x) for x in rows[:, 2]),
            low_front_n=tuple(float(x) for x in rows[:, 3]),
            low_rear_n=tuple(float(x) for x in rows[:, 4]),
            direction=tuple("up" if t < t_hold else "hold" if t < t_low else "down" for t in rows[:, 0]),
        )

    def _build_tilt(self, g: _Group, t_end: float) -> None:
        tt = self._tilt_t
        faults = self.daq.load_faults_between(tt["up"], t_end)
        if faults:  # no load enters a tilt analysis from a channel faulted, overloaded or noisy in its window
            g.tilt = None
            self._end_attempt(g, t_end, False, f"load-cell readings faulted during it ({', '.join(faults)})")
            self._event(
                "info",
                f"{GROUP_LABELS[g.name]} tilt not kept: load-cell readings faulted during it ({', '.join(faults)});"
                " repeat the tilt once every channel reads clean, or skip the group",
            )
            return
        rows = self.daq.tilt_rows(tt["up"], t_end)
        gap = _data_gap(rows[:, 0], tt["up"], t_end)
        if gap is not None:  # a stream fell silent during it: the tilt is incomplete
            g.tilt = None
            self._end_attempt(g, t_end, False, gap)
            self._event("info", f"{GROUP_LABELS[g.name]} tilt not kept: {gap}; repeat the tilt")
            return
        g.tilt = self._tilt_samples(g, tt["up"], t_end)
        # the attempt ends at its last sample taken: the window the log's export selects holds exactly these
        self._end_attempt(g, g.tilt.t_s[-1] if len(g.tilt) else t_end, True, "the tilt analysed")
        top = max(g.tilt.theta_deg) if len(g.tilt) else math.nan
        self._event("info", f"{GROUP_LABELS[g.name]} tilted: {len(g.tilt)} samples up to {top:.2f} deg")
        # the quick CG fit runs off the acquisition thread: the samples keep flowing to the safety monitor
        label, snapshot = GROUP_LABELS[g.name], _Group(g.name, g.axles, tilt=g.tilt)
        threading.Thread(
            target=lambda: self._event("info", f"{label} tilt fit{tilt_fit_text(snapshot)}"),
            name="tilt-fit",
            daemon=True,
        ).start()

    def _advance(self) -> None:
        self.monitor.disarm_tilt()
        self._gi += 1
        self._standstill = False
        self._need_clear = True

    def action_next_group(self, cause: str) -> None:
        self._advance()

    def action_groups_done(self, cause: str) -> None:
        self.monitor.disarm_tilt()
        self._gi = len(self._groups)

    def _skip(self) -> None:
        g = self.group
        assert g is not None
        g.skipped_reason = getattr(self, "_skip_reason", None) or "skipped"
        if not g.axles:
            g.axles = self._group_axles(g.name)
        self.monitor.disarm_tilt()
        self._log_group(g)
        if self.log_store is not None and g.log_id is not None:
            try:
                self.log_store.group_skipped(g.log_id, g.skipped_reason)
            except StationError as exc:
                self._event("info", f"log: {exc.user_message}")

    def action_skip_group(self, cause: str) -> None:
        self._skip()
        self._advance()

    def action_skip_last_group(self, cause: str) -> None:
        self._skip()
        self._gi = len(self._groups)

    def action_tripped(self, cause: str) -> None:
        self.monitor.disarm_tilt()
        self._tilt_t.pop("level_stop", None)
        self._keep_tilt = False
        g = self.group
        if g is not None and self.seq.state in (State.TILTING, State.HOLDING, State.LOWERING):
            if self.fault is not None and self.fault.cause in KEEP_TILT_ON:
                # the guard ended the tilt near lift: the samples so far are the measurement
                self._tilt_t["trip"] = self._latest().t_s
                self._keep_tilt = True
                g.ended_by = self.fault.cause
            else:
                g.tilt = None  # an interrupted tilt is not analysed (its raw samples stay in the log)
        elif g is not None and g.tilt is not None and self.seq.state is State.TILTED and self._creep_trip():
            # the vehicle moved after the tilt, before the operator moved on: the creep may have begun while the
            # deck was off level (below the guard's threshold by the time it was level)
            g.tilt = None
            reason = "the vehicle moved on the scale after it (creep): repeat the tilt with the brakes held"
            if g.attempts:
                g.attempts[-1].update(used=False, reason=reason)
                self._log_attempts(g)
            self._event("info", f"{GROUP_LABELS[g.name]} tilt not kept: {reason}")

    def _creep_trip(self) -> bool:
        return self.fault is not None and self.fault.cause is TripCause.CREEP

    def action_acknowledged(self, cause: str) -> None:
        self._standstill = False

    def action_abort(self, cause: str) -> None:
        self.port.hold()
        self.port.disable_drive()
        self.monitor.disarm_tilt()
        self._finish_record("aborted", {"reason": self.abort_reason})

    def action_abort_lowering(self, cause: str) -> None:
        self.monitor.disarm_tilt()
        self.action_lower(cause)

    def action_aborted_level(self, cause: str) -> None:
        self.action_stop_level(cause)
        self._finish_record("aborted", {"reason": self.abort_reason})

    def action_analyse(self, cause: str) -> None:
        self.entries = self._pending_entries
        for g in self._groups:  # the strip has seen the whole vehicle now: complete each group's geometry
            axles = self._group_axles(g.name)
            if axles and len(axles) >= len(g.axles):
                g.axles = axles
        reasons = self._coverage_reasons()
        if reasons:
            self.not_assessed = reasons
            self.verdict = Verdict.NOT_ASSESSED

    def _entries_rejected_by(self, result: Any) -> EntriesRejected | None:
        """An analysis that stopped at the entries (not at the vehicle or the data) sends them back."""
        if result is None or self.result is None or self.verdict is not Verdict.NOT_ASSESSED:
            return None
        get = result.get if isinstance(result, Mapping) else lambda k: getattr(result, k, None)
        reason = str(get("reason") or "")
        if not reason.startswith(ENTRY_PROBLEM_PREFIXES):
            return None
        return EntriesRejected(reason, None)

    def action_entries_rejected(self, cause: str) -> None:
        self._event("info", f"back to the entries (measurements kept): {cause}")
        self.entries = None
        self.result = None
        self.not_assessed = []
        self.verdict_notes = []
        self.verdict = None

    def _take_result(self, result: Any, error: BaseException | None) -> None:
        if self.not_assessed:
            return
        if error is not None:
            msg = getattr(error, "user_message", None) or f"{type(error).__name__}: {error}"
            if not hasattr(error, "user_message"):
                log.error("analysis failed: %s", msg, exc_info=error)
            self.not_assessed = [f"analysis: {msg}"]
            self.verdict = Verdict.NOT_ASSESSED
            return
        self.result = result
        get = result.get if isinstance(result, Mapping) else lambda k: getattr(result, k, None)
        try:
            self.verdict = Verdict.parse(get("verdict"))
        except ValueError:  # an analysis that names no verdict has not assessed the vehicle
            self.verdict = Verdict.NOT_ASSESSED
        deck_fail = self._deck_near_lift(get("limit_g") or getattr(get("limit"), "limit_g", None))
        if deck_fail is not None:
            model_says = get("reason") if get("assessed") is False else f"the analysis gave {self.verdict}"
            self.verdict = Verdict.FAIL
            self.verdict_notes = [deck_fail, f"analysis: {model_says}"]
            return
        if get("assessed") is False or not self.verdict.decided:
            self.verdict = Verdict.NOT_ASSESSED
            self.not_assessed = [f"analysis: {get('reason') or 'the roll model does not cover this vehicle'}"]
            return
        held = [NO_PASS_AFTER[g.ended_by] for g in self._groups if g.tilt is not None and g.ended_by in NO_PASS_AFTER]
        if held and self.verdict is Verdict.PASS:
            self.verdict = Verdict.REFER
            self.verdict_notes = [f"PASS withheld: {held[0]}"]

    def _deck_near_lift(self, limit_g: float | None) -> str | None:
        """The FAIL reason when a guard stopped a tilt near wheel lift at a deck angle far below the limit."""
        if limit_g is None or not limit_g > 0:
            return None
        for g in self._groups:
            if g.tilt is None or g.ended_by not in NEAR_LIFT_TRIPS or len(g.tilt) == 0:
                continue
            top_deg = max(g.tilt.theta_deg)
            lift_g = math.tan(top_deg * DEG)
            if lift_g < DECK_FAIL_FRACTION * limit_g:
                return (
                    f"the {GROUP_LABELS[g.name]} neared wheel lift on the deck: the guard stopped the tilt at"
                    f" {top_deg:.1f} deg, a threshold of about {lift_g:.2f} g or less, against the {limit_g:.2f} g"
                    " limit"
                )
        return None

    def action_ticket(self, cause: str) -> None:
        """The verdict is in; the ticket is written by submit_entries outside the locks."""

    def action_close(self, cause: str) -> None:
        self._finish_record("done", self.summary)

    def _flush_samples(self) -> None:
        """Wait until the raw samples queued so far are in the log (a seal must not be followed by more). A flush
        that fails means this inspection lost samples: it gets no verdict (``_log_lost``)."""
        lost = self._samples_lost()
        if lost and self.inspection_id is not None and not self._log_lost:
            self._log_lost = lost

    def _samples_lost(self) -> str | None:
        """Flush the raw-sample sink: None when every sample queued so far is in the log (or the failed log's
        trip already says they are not), else why the last ones are lost."""
        flush = getattr(self.daq.sink, "flush", None)
        if flush is None or self.daq.log_error:
            return None
        try:
            flush()
        except StationError as exc:  # the writer failed meanwhile: the Daq trips on the next sample
            log.error("raw samples not flushed before the seal: %s", exc.user_message)
            return f"the last samples could not be written ({exc.user_message})"
        return None

    def _finish_record(self, outcome: str, summary: Mapping[str, Any]) -> None:
        """End the record: no more samples go to it from now; the flush and the close (they wait for the
        database) run on a thread of their own, since an abort that ends when the deck is level runs on the
        acquisition thread, and an action holds the sequencer's lock that thread takes. ``wait_record_closed``."""
        if self.log_store is None or self.inspection_id is None:
            return
        if hasattr(self.daq.sink, "context"):  # a closed record takes no more samples: none after its seal
            self.daq.sink.context = None  # type: ignore[union-attr]
        rec = self.recording() if any(g.zero_high_n is not None for g in self._groups) else None
        closer = threading.Thread(
            target=self._close_record,
            args=(self.inspection_id, rec, {"outcome": outcome, **summary}),
            name=f"close-inspection-{self.inspection_id}",
            daemon=True,
        )
        with self._closers_lock:
            self._closers = [t for t in self._closers if t.is_alive()] + [closer]
        closer.start()

    def _close_record(self, iid: int, rec: Recording | None, summary: dict[str, Any]) -> None:
        """The closer's thread: the samples into the log (or the loss recorded, in an event and the record's
        reason), then the record closed and sealed."""
        assert self.log_store is not None
        lost = self._samples_lost()
        if lost:
            self._event("log", f"raw samples of this inspection lost: {lost}", inspection_id=iid)
            if summary.get("outcome") == "aborted":
                summary["reason"] = f"{summary.get('reason') or 'aborted'}; raw samples lost: {lost}"
            else:
                summary["not_assessed"] = [*(summary.get("not_assessed") or []), f"raw samples lost: {lost}"]
        try:
            self.log_store.close(iid, rec, summary)
        except StationError as exc:
            self._event("info", f"log: {exc.user_message}", inspection_id=iid)
        except Exception as exc:  # noqa: BLE001 - a failing database (locked, full) must not undo the abort
            log.error("inspection %s not closed in the log: %s", iid, exc)
            text = f"log: the inspection could not be closed in the log: {str(exc).splitlines()[0]}"
            self._event("info", text, inspection_id=iid)

    def wait_record_closed(self, timeout_s: float = 60.0) -> bool:
        """Wait (host s) until every ended record is closed in the log (flushed, sealed or its failure logged);
        False if one is still being closed. Never call it on the acquisition thread."""
        end = time.monotonic() + timeout_s
        with self._closers_lock:
            closers = list(self._closers)
        for t in closers:
            t.join(max(0.0, end - time.monotonic()))
        return not any(t.is_alive() for t in closers)

    # --- results --------------------------------------------------------------------------------
    def _coverage_reasons(self) -> list[str]:
        reasons = []
        if self.daq.log_error:  # raw samples are stored before computing: a verdict the log cannot show is none
            reasons.append(f"the raw-sample log failed: {self.daq.log_error}")
        elif self._log_lost:
            reasons.append(f"the raw-sample log lost samples of this inspection when it failed: {self._log_lost}")
        for g in self._groups:
            if g.skipped_reason:
                reasons.append(f"{GROUP_LABELS[g.name]} not measured: {g.skipped_reason}")
            elif g.zero_high_n is None:
                reasons.append(f"{GROUP_LABELS[g.name]} not weighed")
            elif g.name in TILT_GROUPS and g.tilt is None:
                why = g.attempts[-1].get("reason") if g.attempts else None
                reasons.append(f"{GROUP_LABELS[g.name]} not tilted" + (f" (its tilt not kept: {why})" if why else ""))
        decoded = self.port.decoded_groups()
        if len(decoded) > len(self._groups):
            reasons.append(
                f"unexpected number of axle groups: the strip found {len(decoded)}, "
                f"the station measures {len(self._groups)}"
            )
        return reasons

    def recording(self) -> Recording:
        """The recording of what was measured so far (weighed groups only)."""
        groups = tuple(
            GroupRecord(
                name=g.name,
                axles=g.axles,
                zero_high_n=g.zero_high_n if g.zero_high_n is not None else math.nan,
                zero_low_n=g.zero_low_n if g.zero_low_n is not None else math.nan,
                tilt=g.tilt,
                skipped_reason=g.skipped_reason,
                tilt_attempts=tuple(dict(a) for a in g.attempts),
            )
            for g in self._groups
            if g.zero_high_n is not None or g.skipped_reason
        )
        return Recording(
            station=dict(self.config.station),
            inspection={
                "id": self.inspection_id,
                "started_at": self.started_at,
                "operator": self.operator,
                "vehicle_id": self.vehicle_id,
                "vehicle_class": self.vehicle_class,
                **self.vehicle_details,
            },
            groups=groups,
            entries=self.entries or OperatorEntries(),
            strip_events=tuple({"t_s": t, "closed": sorted(c)} for t, c in tuple(self.daq.strip_events)),
        )

    def result_summary(self) -> dict[str, Any]:
        """Plain-data summary for JSON and the ticket: ids, loads and geometry, result, verdict."""
        groups = []
        for g in self._groups:
            groups.append(
                {
                    "name": g.name,
                    "load_n": None if g.zero_high_n is None else g.zero_high_n + (g.zero_low_n or 0.0),
                    "high_n": g.zero_high_n,
                    "low_n": g.zero_low_n,
                    "axles": [asdict(a) for a in g.axles],
                    "tilt_samples": 0 if g.tilt is None else len(g.tilt),
                    "skipped_reason": g.skipped_reason,
                }
            )
        out: dict[str, Any] = {
            "inspection_id": self.inspection_id,
            "vehicle_id": self.vehicle_id,
            "vehicle_class": self.vehicle_class,
            "groups": groups,
            "verdict": self.verdict,
            "not_assessed": list(self.not_assessed),
            "verdict_notes": list(self.verdict_notes),
            "ticket_path": self.ticket_path,
        }
        if self.result is not None:
            out["analysis"] = _plain(self.result)
        return out

    # --- sample-driven events -------------------------------------------------------------------
    def _on_sample(self, sample: StampedSample, s: DeckState) -> None:
        state = self.seq.state
        if not self._startup_checked and sample.stream == "angle":
            self._startup_checked = True
            if state is State.IDLE and not self._deck_level(s):
                self.seq.try_fire(Event.NOT_LEVEL, f"deck at {s.angle_rad / DEG:.2f} deg at start-up")
            return
        if not self.monitor.watchdogs_armed and all(dict(s.last_host_s).get(k) for k in ("loads", "angle", "drive")):
            # every stream has started: arm the data-age watchdogs after a start-up grace
            if self._streams_t is None:
                self._streams_t = s.t_s
            elif s.t_s - self._streams_t >= self.config.watchdog_grace_s:
                self.monitor.arm_watchdogs()
        if sample.stream == "loads":
            self._on_loads(state, s)
        elif sample.stream in ("angle", "drive"):
            self._on_angle(state, s)

    def _on_loads(self, state: State, s: DeckState) -> None:
        sc = self.config.safety
        total = s.loads.total_n
        if state is State.APPROACH:
            if self._need_clear:
                # the previous group must leave (or the next arrive): the scale total moves away from its load
                prev = self._prev_total_n
                if total < sc.min_on_scale_n / 2 or abs(total - prev) > self.config.change_frac * max(prev, 1.0):
                    self._need_clear = False
            elif total >= sc.min_on_scale_n:
                self.seq.try_fire(Event.ON_SCALE, f"scale load {total / G0_KG:,.0f} kg")
            return
        if state not in (State.SETTLING, State.READY, State.WEIGHED, State.TILTED):
            return
        if total < sc.min_on_scale_n / 2:
            self._standstill = False
            self.seq.try_fire(Event.OFF_SCALE, f"scale load {total / G0_KG:,.0f} kg")
            return
        rows = self.daq.load_window(sc.standstill_window_s)
        totals = rows[:, 1:5].sum(axis=1) if len(rows) else np.zeros(0)
        fronts = (rows[:, 1] + rows[:, 3]) / np.where(totals > 0, totals, np.nan) if len(rows) else np.zeros(0)
        span = float(rows[-1, 0] - rows[0, 0]) if len(rows) > 1 else 0.0
        full = span >= 0.9 * sc.standstill_window_s
        k = self.config.motion_std_factor
        # the high-side share too: a load that shifts sideways keeps the total and the front share
        highs = (rows[:, 1] + rows[:, 2]) / np.where(totals > 0, totals, np.nan) if len(rows) else np.zeros(0)
        still = is_standstill(totals, sc.standstill_max_std_n, 20, fronts, sc.standstill_max_share_std)
        still = full and not s.load_motion and still
        still = still and is_standstill(totals, sc.standstill_max_std_n, 20, highs, sc.standstill_max_share_std)
        # hysteresis: standstill is taken on the strict test, and lost on the looser one (motion_std_factor) only
        # once it has failed for standstill_release_s of data time
        moving = (
            s.load_motion
            or not is_standstill(totals, sc.standstill_max_std_n * k, 20, fronts, sc.standstill_max_share_std * k)
            or not is_standstill(totals, sc.standstill_max_std_n * k, 20, highs, sc.standstill_max_share_std * k)
        )
        released = self._motion.update(s.t_s, moving)
        here = (float(np.mean(totals)), float(np.mean(fronts))) if full else None
        ref = self._still_ref
        if ref is not None and here is not None and state is not State.SETTLING:
            # a creep too slow for the window's spread: the window has moved away from where the vehicle stopped
            drift = guard_creep(ref[0], ref[1], here[0], here[1], 0.0, sc, STANDSTILL_DRIFT_FRACTION)
            released = released or drift is not None
        if state is State.SETTLING:
            if still:
                self._standstill = True
                self._still_ref = here
                self._motion.reset()
                std_kg = float(np.std(totals)) / G0_KG
                self.seq.try_fire(Event.STANDSTILL, f"scale total std {std_kg:.1f} kg over {span:.1f} s")
        elif state is State.READY:
            if released:
                self._standstill = False
                self._still_ref = None
                self.seq.try_fire(Event.MOTION, "scale load varies: the vehicle moves")
        elif self._standstill and released:  # weighed or tilted: no step back, but the next tilt needs standstill
            self._standstill = False
            self._still_ref = None
            self._event("info", "the vehicle moves on the scale: a tilt waits for standstill")
        elif not self._standstill and still:
            self._standstill = True
            self._still_ref = here
            self._motion.reset()

    def _on_angle(self, state: State, s: DeckState) -> None:
        a = s.angle_rad
        if not math.isfinite(a):
            return
        # lowering ends on the lower limit switch (home); the angle alone only when it is at zero
        level = s.lower_limit or abs(a) <= self.config.home_tol_rad
        if state is State.TILTING and a >= self.config.tilt_angle_rad:
            self.seq.try_fire(Event.AT_TARGET, f"deck at {a / DEG:.2f} deg")
        elif state is State.HOLDING and s.t_s - self._tilt_t.get("hold", s.t_s) >= self.config.hold_s:
            self.seq.try_fire(Event.HOLD_DONE, f"held {self.config.hold_s:.1f} s")
        elif state in (State.LOWERING, State.ABORTING, State.RECOVERY_LOWERING) and level:
            self.seq.try_fire(Event.LEVEL, f"deck at {a / DEG:.2f} deg")
        elif (
            state is State.TRIPPED
            and level
            and self.fault is not None
            and self.fault.reaction is Reaction.LOWER
            and "level_stop" not in self._tilt_t
        ):
            self._tilt_t["level_stop"] = s.t_s
            self.port.hold()
            self.port.disable_drive()
            self._event("info", "deck level after the trip: drive disabled")
            g = self.group
            if self._keep_tilt and g is not None:
                self._keep_tilt = False
                cut = self.fault.cause not in KEEP_LOWERING_ON
                self._build_tilt(g, self._tilt_t["trip"] - 1e-9 if cut else s.t_s)

    def _on_trip(self, trip: Trip) -> None:
        with self._lock:
            self.fault = trip
            self._event("trip", trip.message())
            if self.seq.candidates(Event.TRIP):
                self.seq.fire(Event.TRIP, trip.message())

    def _on_transition(self, rec: TransitionRecord) -> None:
        self._event("transition", f"{rec.source.value} -> {rec.target.value}: {rec.event.value} ({rec.cause})")
        g = self.group
        if rec.target is State.SETTLING and g is not None:
            self._log_group(g)
        ctx = None
        if g is not None and g.log_id is not None and self.inspection_id is not None:
            if rec.target in (State.SETTLING, State.READY, State.WEIGHED, State.TILTED, *_DIRECTIONS):
                ctx = (self.inspection_id, g.log_id, _DIRECTIONS.get(rec.target, "static"))
            elif rec.target in (State.TRIPPED, State.ABORTING):
                # the samples from here on: the deck lowers (an abort, or a trip whose reaction is to lower a
                # tilted deck) or stands where it stopped
                s = self._latest()
                lowers = rec.target is State.ABORTING or (
                    self.fault is not None and self.fault.reaction is Reaction.LOWER and not self._deck_level(s)
                )
                ctx = (self.inspection_id, g.log_id, "down" if lowers or s.velocity_rad_s < 0 else "hold")
        if hasattr(self.daq.sink, "context"):
            self.daq.sink.context = ctx  # type: ignore[union-attr]

    def _log_group(self, g: _Group) -> None:
        if self.log_store is not None and self.inspection_id is not None and g.log_id is None:
            try:
                g.log_id = self.log_store.group(self.inspection_id, g.name)
            except StationError as exc:
                self._event("info", f"log: {exc.user_message}")

    def _event(self, kind: str, text: str, inspection_id: int | None = None) -> None:
        """Show and log an event, of ``inspection_id`` (default: the inspection under way)."""
        t = self.daq.latest().t_s
        iid = self.inspection_id if inspection_id is None else inspection_id
        if inspection_id is None or inspection_id == self.inspection_id:  # not a closed record's, into the next one's
            self._events.append(EventView(t, kind, text))
        if self.log_store is not None and iid is not None:
            try:
                self.log_store.event(iid, t, kind, text)
            except StationError as exc:
                log.error("event not logged: %s", exc.user_message)

    # --- the console's view ---------------------------------------------------------------------
    def snapshot(self) -> InspectionView:
        with self._lock:
            s = self.daq.latest()
            state = self.seq.state
            g = self.group
            label = GROUP_LABELS[g.name] if g else ""
            step, text = INSTRUCTIONS[state]
            fault = self.monitor.latched
            text = text.format(
                group=label,
                Group=label[:1].upper() + label[1:],
                fault=fault.message() if fault else "",
                reason=self.abort_reason or "",
            )
            actions = [ActionView("estop", True)]
            for name, ev in _ACTION_EVENTS.items():
                why = self.seq.check(ev)
                if ev is Event.ACKNOWLEDGE and fault is not None:
                    why = None
                actions.append(ActionView(name, why is None, why or ""))
            reset_why = (
                self.drive_fault_reason()
                if s.drive_state is DriveState.FAULT
                else "not possible while the drive is not in fault"
            )
            actions.append(ActionView("reset_drive_fault", reset_why is None, reset_why or ""))
            groups = tuple(
                GroupView(
                    gg.name,
                    None if gg.zero_high_n is None else gg.zero_high_n + (gg.zero_low_n or 0.0),
                    gg.zero_high_n,
                    gg.zero_low_n,
                    len(gg.axles),
                    f"skipped: {gg.skipped_reason}"
                    if gg.skipped_reason
                    else "tilted"
                    if gg.tilt is not None
                    else "weighed"
                    if gg.zero_high_n is not None
                    else "pending",
                )
                for gg in self._groups
            )
            return InspectionView(
                state=state.value,
                step=step,
                instruction=text,
                group=g.name if g else None,
                vehicle_id=self.vehicle_id,
                inspection_id=self.inspection_id,
                actions=tuple(actions),
                angle_rad=s.angle_rad,
                jack_angle_rad=s.jack_angle_rad,
                loads=s.loads,
                groups=groups,
                drive_state=s.drive_state.value,
                lower_limit=s.lower_limit,
                upper_limit=s.upper_limit,
                health=tuple(self.port.health().values()),
                strip_closed=s.strip_closed,
                axles=tuple(a for _, axles in self.port.decoded_groups() for a in axles),
                events=tuple(self._events)[-20:],
                fault=fault.message() if fault else None,
                verdict=self.verdict,
                ticket_path=self.ticket_path,
                lost_samples=self.daq.lost_samples,
            )


TILT_GAP_S = 0.25  # station s without a load row that has an angle: a silent load-cell or inclinometer stream


def _data_gap(t_s: np.ndarray, t0_s: float, t1_s: float) -> str | None:
    """Why the tilt rows (station times, s) do not cover [t0_s, t1_s] without a gap, or None when they do."""
    if len(t_s) == 0:
        return "no samples"
    edges = np.concatenate(([t0_s], t_s, [t1_s]))
    worst = float(np.max(np.diff(edges)))
    if worst > TILT_GAP_S:
        return f"{worst:.2f} s without load-cell or inclinometer data"
    return None


def _plain(obj: Any) -> Any:
    """A JSON-able rendering of an analysis result (dataclasses, mappings, numbers, numpy)."""
    for name in ("to_json_dict", "to_dict"):
        if hasattr(obj, name):
            return _plain(getattr(obj, name)())
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


__all__ = [
    "Inspection",
    "InspectionConfig",
    "InspectionLog",
    "InspectionView",
    "SafetyTrip",
    "SequenceError",
    "checked_config",
]


# --- the station log ------------------------------------------------------------------------------
class LogSampleSink:
    """The Daq's raw sink over station.log.writer.SampleWriter: every load sample of a group on the scale,
    with the latest deck angle, queued as it arrives. ``context`` = (inspection id, group id, direction) is
    set by the Inspection; outside a group nothing is written."""

    def __init__(self, writer: Any, host_clock: Callable[[], float] = time.time):
        self.writer = writer
        self.context: tuple[int, int, str] | None = None
        self.host_clock = host_clock
        self._angle_rad = 0.0
        self._seq = 0
        # what was put to the log for the current inspection, group id -> rows, so the station analyses the very
        # samples the log holds (t_s, theta_deg, four loads, direction)
        self._logged: dict[int, list[tuple[float, float, float, float, float, float, str]]] = {}
        self._logged_inspection: int | None = None
        self._logged_lock = threading.Lock()

    def not_ready(self) -> str | None:
        """Why the log could not take a tilt's samples now (a failed writer, no write access, no room), or None."""
        from .log_guard import log_not_ready

        if self.writer.error is not None:
            return f"the raw-sample log failed: {self.writer.error}"
        engine = getattr(self.writer, "engine", None)
        return None if engine is None else log_not_ready(engine)

    def flush(self) -> None:
        """Block until every sample put so far is committed (LogError if the writer failed)."""
        self.writer.flush()

    def reopen(self) -> str | None:
        """Reopen a failed writer once its database is writable again (room for a tilt, the write lock free);
        why not (plain words), or None when it takes samples again."""
        from .log_guard import log_not_writable

        engine = getattr(self.writer, "engine", None)
        why = None if engine is None else log_not_writable(engine)
        if why is not None:
            return why
        try:
            self.writer.reopen()
        except StationError as exc:
            return exc.user_message
        return None

    def write(self, sample: StampedSample) -> None:
        from .log.writer import Sample
        from .ports import AngleSample, LoadSample

        raw = sample.raw
        if isinstance(raw, AngleSample):
            self._angle_rad = raw.angle_rad
            return
        ctx = self.context
        if ctx is None or not isinstance(raw, LoadSample):
            return
        ld = raw.loads
        self._seq += 1
        row = Sample(
            ctx[0],
            ctx[1],
            self._seq,
            sample.t_s,
            self.host_clock(),
            self._angle_rad / DEG,
            ld.high_front_n,
            ld.high_rear_n,
            ld.low_front_n,
            ld.low_rear_n,
            ctx[2],
        )
        self.writer.put(row)
        with self._logged_lock:
            if self._logged_inspection != ctx[0]:
                self._logged, self._logged_inspection = {}, ctx[0]
            self._logged.setdefault(ctx[1], []).append(
                (row.t_s, row.theta_deg, row.high_front_n, row.high_rear_n, row.low_front_n, row.low_rear_n, ctx[2])
            )

    def logged_tilt(self, group_id: int, t0_s: float, t1_s: float) -> TiltSamples:
        """The tilt samples of a group put to the log between t0_s and t1_s (device time, inclusive), selected as
        the log's export selects them (station.log.repository: direction up, hold or down)."""
        with self._logged_lock:
            rows = [
                r
                for r in self._logged.get(group_id, ())
                if t0_s <= r[0] <= t1_s and r[6] in ("up", "hold", "down")
            ]
        return TiltSamples.from_rows(rows)


class RepositoryLog:
    """InspectionLog over station.log.repository.LogRepository, plus the ticket via station.ticket."""

    event_lock_retry_s = 30.0  # host s an event waits for a database another process holds locked
    printer: Any = None  # the ticket's printer backend ([ticket] backend, station.session); None: files in ticket_dir
    config_hash = ""  # station.config.config_hash of the config in use (station.session), sealed with each result

    def __init__(self, repo: Any, station_id: str, ticket_dir: str | None = None, software_version: str = ""):
        self.repo = repo
        self.station_id = station_id
        self.ticket_dir = ticket_dir
        self.software_version = software_version
        # location, time zone, calibration: what the ticket carries beyond the inspection (tui.session sets it)
        self.ticket_extras: Callable[[], Mapping[str, Any]] | None = None
        # events are written by a thread of their own: a transition on the acquisition thread never waits for
        # the database; one the log cannot take is kept (memory and a fallback file) and written late
        from .log.pending import PendingEvents, fallback_path

        url = getattr(getattr(repo, "engine", None), "url", None)
        sqlite = url is not None and url.get_backend_name() == "sqlite"
        self.pending = PendingEvents(fallback_path(url.database) if url is not None and sqlite else None)
        self._events: queue.Queue[PendingEvent | None] = queue.Queue()
        self._worker = threading.Thread(target=self._write_events, name="event-log", daemon=True)
        self._worker.start()

    def _write_events(self) -> None:
        while True:
            item = self._events.get()
            try:
                if item is None:
                    return
                still = self.write_pending() if len(self.pending) else None
                if still is not None:  # the log still fails: this one waits behind the kept ones
                    self.pending.keep(item, still)
                    continue
                try:
                    self._event_now_retrying(item)
                except Exception as exc:
                    if not _log_write_error(exc):
                        raise
                    self.pending.keep(item, str(getattr(exc, "orig", None) or exc).splitlines()[0])
            except Exception:  # noqa: BLE001 - an event that cannot be logged must not stop the others
                log.exception("event not logged")
            finally:
                self._events.task_done()

    def write_pending(self) -> str | None:
        """Write the events kept while the log could not take them, in order, with their original times (into
        their inspection while it is open, at station level once it is sealed); why not, or None when done."""
        return self.pending.write(lambda ev: self._event_now(ev, late=True), _log_write_error)

    def flush(self) -> None:
        """Wait until every queued event is written."""
        self._events.join()

    def stop(self) -> None:
        self._events.put(None)
        self._worker.join(5.0)
        if len(self.pending) and self.write_pending() is not None:
            on_file = self.pending.path is not None and not self.pending.file_failed  # no file for a non-SQLite log
            where = f"in {self.pending.path}" if on_file else "in memory only: lost"
            log.error("%d event(s) the log could not take are %s", len(self.pending), where)

    def recover_open(self) -> list[int]:
        """Close inspections left open by a crash as ABORTED and seal them, with a record of what was measured
        (their raw samples stay); returns their ids. Events a previous run kept in the fallback file go in first."""
        from . import ticket as tk

        why = self.write_pending() if len(self.pending) else None
        if why is not None:
            log.error("events kept from a previous run still cannot be logged: %s", why)
        ids = list(self.repo.open_inspections())
        for i in ids:
            self.repo.add_event(i, "recovery", "station restarted with this inspection open", severity="warning")
            tk.close_with_record(self.repo, i, Verdict.ABORTED, "the station stopped during the inspection (restart)")
        return ids

    def close_left_open(self, keep: int | None) -> list[int]:
        """After the log recovered: close as ABORTED (sealed, with a record) the inspections that ended while it
        could not be written and so stayed open, all but ``keep`` (the one still under way); their ids."""
        from . import ticket as tk

        ids = [i for i in self.repo.open_inspections() if i != keep]
        for i in ids:
            reason = "it ended while the log could not be written (no verdict)"
            tk.close_with_record(self.repo, i, Verdict.ABORTED, reason)
        return ids

    def begin(self, meta: Mapping[str, Any]) -> int:
        iid = int(
            self.repo.create_inspection(
                self.station_id,
                operator=meta["operator"],
                vehicle_id=meta["vehicle_id"],
                plate=meta.get("plate") or None,
                vehicle_class=meta["vehicle_class"],
                station_snapshot=meta.get("station"),
            )
        )
        vehicle = {k: meta[k] for k in VEHICLE_KEYS if meta.get(k)}
        if vehicle:  # the trailer plate and unit numbers (searched by `review list --plate` too)
            self.repo.set_entries(iid, OperatorEntries(), vehicle=vehicle)
        return iid

    def event(self, inspection_id: int, t_s: float, kind: str, text: str) -> None:
        from .log.pending import PendingEvent

        self._events.put(PendingEvent(inspection_id, t_s, kind, text, datetime.now(UTC)))

    def _event_now_retrying(self, ev: PendingEvent) -> None:
        """A database another process holds locked is retried for a bounded time (``event_lock_retry_s``: the
        events have a thread of their own, they may wait longer than the samples)."""
        from .log.writer import LOCK_RETRY_PAUSE_S, is_locked

        give_up = time.monotonic() + self.event_lock_retry_s
        while True:
            try:
                self._event_now(ev)
                return
            except Exception as exc:  # noqa: BLE001 - only a lock is worth waiting for
                if not is_locked(str(exc)) or time.monotonic() >= give_up:
                    raise
                time.sleep(LOCK_RETRY_PAUSE_S)

    def _event_now(self, ev: PendingEvent, late: bool = False) -> None:
        sev = "warning" if ev.kind == "trip" else "info"
        text = ev.text + (f" [logged late: the log could not take it at {ev.at:%H:%M:%S} UTC]" if late else "")
        has_event = getattr(self.repo, "has_event", None)
        if late and has_event is not None and has_event(
            ev.inspection_id, ev.kind, ev.at, (text, f"inspection {ev.inspection_id}: {text}")
        ):
            return  # a replay cut short (a crash) wrote it already: a kept event goes in once
        try:
            self.repo.add_event(ev.inspection_id, ev.kind, text, t_s=ev.t_s, at=ev.at, severity=sev)
        except StationError:  # sealed already: the event stays at station level
            if ev.inspection_id is None:
                raise
            self.repo.add_event(
                None,
                ev.kind,
                f"inspection {ev.inspection_id}: {text}",
                t_s=ev.t_s,
                at=ev.at,
                severity=sev,
                station_id=self.station_id,
            )

    def group(self, inspection_id: int, name: str) -> int:
        return int(self.repo.add_group(inspection_id, name))

    def group_weighed(self, group_id: int, high_n: float, low_n: float, axles: tuple[AxleGeometry, ...]) -> None:
        self.repo.set_group_zero(group_id, high_n, low_n)
        self.repo.set_group_geometry(group_id, axles)

    def group_skipped(self, group_id: int, reason: str) -> None:
        self.repo.skip_group(group_id, reason)

    def tilt_attempts(self, group_id: int, attempts: list[dict[str, Any]]) -> None:
        self.repo.set_tilt_attempts(group_id, attempts)

    def close(self, inspection_id: int, recording: Recording | None, summary: Mapping[str, Any]) -> None:
        self.flush()
        detail = self.repo.get_inspection(inspection_id)
        if detail.summary.closed_at is not None and detail.summary.seal_hash is not None:
            return  # the ticket closed and sealed it
        from . import ticket as tk

        # every outcome is sealed, with a ticket (not printed) recording what was measured
        if summary.get("outcome") == "aborted":
            tk.close_with_record(self.repo, inspection_id, Verdict.ABORTED, summary.get("reason") or "aborted")
        else:
            reason = "; ".join(summary.get("not_assessed") or []) or "no verdict"
            tk.close_with_record(self.repo, inspection_id, Verdict.NOT_ASSESSED, reason)

    def ticket_writer(self, recording: Recording, result: Any, summary: Mapping[str, Any]) -> str | None:
        """Store entries, strip events and result; close, seal and print the ticket to ``ticket_dir``."""
        from . import ticket as tk

        iid = summary["inspection_id"]
        self.flush()  # every event before the seal
        self.repo.set_entries(iid, recording.entries)
        self.repo.set_strip_events(iid, list(recording.strip_events))
        plain = summary.get("analysis") or {}
        if result is not None:
            self.repo.add_result(
                iid,
                plain if isinstance(plain, Mapping) else {"result": plain},
                software_version=self.software_version,
                config_hash=self.config_hash or str(summary.get("config_hash", "")),
            )
        data = ticket_data(recording, summary, self.ticket_extras() if self.ticket_extras is not None else None)
        backend = self.printer or (tk.FileBackend(self.ticket_dir) if self.ticket_dir else None)
        issued = tk.issue_ticket(self.repo, iid, data, backend)
        if issued.printing is None:
            return None
        outcome = issued.printing.result(timeout=30)
        if not outcome.ok:
            raise InputError(f"ticket not printed: {outcome.message}")
        return next((p for p in outcome.paths if p.endswith(".txt")), outcome.paths[0] if outcome.paths else None)


def _log_write_error(exc: BaseException) -> bool:
    """The database refused a write (locked beyond the bound, full, read only, an I/O error): an event it refuses
    is kept and written once the log takes writes again."""
    import sqlite3

    from sqlalchemy.exc import DBAPIError

    return isinstance(exc, (DBAPIError, sqlite3.Error, OSError))


def _local_time(zone: str) -> datetime:
    """Now in the station's zone (IANA name; '' or unknown: the host's zone), aware."""
    now = datetime.now(UTC)
    if zone:
        try:
            from zoneinfo import ZoneInfo

            return now.astimezone(ZoneInfo(zone))
        except Exception:  # noqa: BLE001 - a bad zone name prints the host's local time, still with its zone
            log.warning("unknown time zone %r: the ticket uses the host's zone", zone)
    return now.astimezone()


def _per_group(values: Mapping[str, Any], fmt: Callable[[str, Any], str] = lambda g, v: f"{v}") -> str | None:
    short = {"front": "front", "tractor_rear": "tractor rear", "trailer": "trailer"}
    parts = [f"{short.get(g, g)} {fmt(g, v)}" for g, v in values.items() if v not in (None, "")]
    return ", ".join(parts) or None


def ticket_data(recording: Recording, summary: Mapping[str, Any], extras: Mapping[str, Any] | None = None) -> Any:
    """station.ticket.TicketData from the summary (analysis fields looked up by name, never invented);
    ``extras``: location, timezone, last_calibration (tui.session.ticket_extras)."""
    from . import ticket as tk

    ex = dict(extras or {})
    ins = recording.inspection
    e = recording.entries
    susp: dict[str, str] = dict(e.suspensions)
    for g in e.leaf_springs:
        susp.setdefault(g, "leaf springs (dimensions entered)")
    for g, r in e.axle_rating_kg.items():
        if g in susp:
            susp[g] = f"{susp[g]} @ {r:.0f} kg/axle"
    units = _per_group({k: ins.get(k) for k in ("tractor_unit", "trailer_unit")}, lambda g, v: str(v))

    a = summary.get("analysis") or {}
    a = a if isinstance(a, Mapping) else {}
    try:
        verdict = Verdict.parse(summary.get("verdict"))
    except ValueError:  # no verdict in the summary: the ticket says NOT ASSESSED
        verdict = Verdict.NOT_ASSESSED
    if not verdict.decided:
        verdict = Verdict.NOT_ASSESSED
    groups = tuple(
        tk.TicketGroup(
            name=GROUP_LABELS.get(g["name"], g["name"]),
            axles=len(g["axles"]),
            high_n=g["high_n"],
            low_n=g["low_n"],
            track_m=g["axles"][0]["track_m"] if g["axles"] else None,
            note=g["skipped_reason"],
        )
        for g in summary["groups"]
    )
    interval = a.get("interval_g") or a.get("threshold_interval_g") or (None, None)
    cg = tuple(
        tk.TicketCg(
            GROUP_LABELS.get(c.get("group", ""), str(c.get("group"))), c.get("apparent_z_m"), c.get("model_z_m")
        )
        for c in a.get("cg") or ()
    )
    wp = a.get("would_pass") or {}
    return tk.TicketData(
        station_id=str(recording.station.get("id", "")),
        station_name=str(recording.station.get("name", "")),
        time=_local_time(str(ex.get("timezone") or "")) if extras is not None else datetime.now(UTC),
        operator=str(recording.inspection.get("operator", "")),
        vehicle_id=str(recording.inspection.get("vehicle_id", "")),
        vehicle_class=str(recording.inspection.get("vehicle_class", "general")),
        verdict=verdict,
        reason="; ".join(summary.get("not_assessed") or summary.get("verdict_notes") or [])
        or (None if verdict is not Verdict.NOT_ASSESSED else "no verdict"),
        groups=groups,
        threshold_g=a.get("threshold_g"),
        threshold_lo_g=a.get("threshold_lo_g", interval[0]),
        threshold_hi_g=a.get("threshold_hi_g", interval[1]),
        limit_g=a.get("limit_g"),
        limit_source=a.get("limit_source"),
        cg=cg,
        would_pass_cg_m=wp.get("zs3_max_m"),
        would_pass_lower_by_m=wp.get("lower_load_by_m"),
        plate=ins.get("plate") or None,
        trailer_plate=ins.get("trailer_plate") or None,
        units=units.replace("_unit", "") if units else None,
        location=str(ex.get("location") or "") or None,
        tyres=_per_group(dict(e.tyres)),
        suspensions=_per_group(susp),
        software_version=str(recording.station.get("software_version") or "") or None,
        last_calibration=ex.get("last_calibration"),
    )


# --- the automatic run (station inspect --auto, the simulated deck) -------------------------------
def wait_for(
    pred: Callable[[], bool],
    timeout_s: float,
    what: str,
    poll_s: float = 0.005,
    sleep: Callable[[float], None] = time.sleep,
) -> None:
    """Poll ``pred`` every ``poll_s`` of ``sleep``'s time; StationError naming ``what`` after ``timeout_s`` of
    host time."""
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise StationError(
                f"timed out waiting for {what}", "the simulated deck may be overloaded: try a lower --time-scale"
            )
        sleep(poll_s)


def _retry(action: Callable[[], None], timeout_s: float, sleep: Callable[[float], None] = time.sleep) -> None:
    """An automatic operator: try again while the step refuses (standstill flickers as a vehicle settles)."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            action()
            return
        except SequenceError:
            if time.monotonic() > end:
                raise
            sleep(0.02)


AUTO_POLL_S = 0.01  # s of data time between two looks of the automatic operator at the station
AUTO_START_S = 3.0  # s of data time at which the automatic operator starts (start-up is over well before)


def run_auto(
    insp: Inspection,
    mover: Any,
    entries: OperatorEntries,
    *,
    vehicle_id: str,
    vehicle_class: str,
    operator: str = "auto",
    step_timeout_s: float = 120.0,
    repeat_tilts: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """The whole inspection with the simulation driving the vehicle and ``entries`` typed in; the summary.
    ``repeat_tilts``: group name -> how many times the operator repeats its tilt after a kept one.

    A safety trip during a tilt is acknowledged once the deck is safe; a group whose tilt it ended is kept
    when the guard ended it near lift, otherwise the group is skipped with the trip as the reason.

    On a simulated deck's gated clock the operator keeps time on it: it looks at the station every
    ``AUTO_POLL_S`` of data time and the deck waits for each look, so every action happens at the same data
    time however busy the host (with the deck's seed, the same recording).
    """
    timebase = getattr(insp.port, "timebase", None)
    if timebase is None or not getattr(timebase, "gated", False):
        _run_auto(insp, mover, entries, vehicle_id, vehicle_class, operator, step_timeout_s, repeat_tilts)
        insp.submit_entries(entries)
    else:
        with timekeeping(timebase):
            while timebase.now_s() < AUTO_START_S - 1e-9:  # the same start in data time, however long start-up took
                timebase.sleep_s(AUTO_START_S - timebase.now_s())
            sleep = timebase.sleep_s
            _run_auto(insp, mover, entries, vehicle_id, vehicle_class, operator, step_timeout_s, repeat_tilts, sleep)
            # still on the clock, not sleeping: data time stands still while the analysis takes host seconds (up
            # to the clock's absence limit, 5 s of host time), so the deck does not run on beside it for nothing
            insp.submit_entries(entries)
    return insp.result_summary()


def _run_auto(
    insp: Inspection,
    mover: Any,
    entries: OperatorEntries,
    vehicle_id: str,
    vehicle_class: str,
    operator: str,
    step_timeout_s: float,
    repeat_tilts: Mapping[str, int] | None,
    sleep: Callable[[float], None] = time.sleep,
) -> None:
    def wait(pred: Callable[[], bool], what: str) -> None:
        wait_for(pred, step_timeout_s, what, AUTO_POLL_S, sleep)

    def retry(action: Callable[[], None]) -> None:
        _retry(action, step_timeout_s, sleep)

    ready = (State.IDLE, State.RECOVERY, State.DONE, State.ABORTED)  # a station may have inspected before
    wait(lambda: insp.started_up and insp.state in ready, "the deck")
    if insp.state is State.RECOVERY:
        insp.confirm_lowering()
        wait(lambda: insp.state is State.IDLE, "the deck to lower at start-up")
    insp.start(vehicle_id, vehicle_class, operator)
    n = len(mover.groups())
    for i in range(len(insp._groups)):
        g = insp.group
        assert g is not None
        if i >= n:
            insp.skip_group(f"the vehicle has no {GROUP_LABELS[g.name]}")
            continue
        mover.drive_to_group(i)
        wait(mover.arrived, f"the vehicle to stop with the {GROUP_LABELS[g.name]} on the scale")
        wait(lambda: insp.state is State.READY, f"the {GROUP_LABELS[g.name]} at standstill")
        fit = insp._fit_reason()
        if fit:
            insp.skip_group(fit)
            continue
        if g.name in TILT_GROUPS:
            wait(lambda: insp.guard_tilt_allowed() is None or insp.state is not State.READY, "the tilt interlocks")
            retry(insp.tilt)
            wait(lambda: insp.state in (State.TILTED, State.TRIPPED), "the tilt")
            if insp.state is State.TRIPPED:
                trip = insp.monitor.latched
                reason = trip.message() if trip else "safety trip"
                if trip is not None and trip.reaction is Reaction.LOWER:
                    wait(lambda: "level_stop" in insp._tilt_t, "the deck to lower after the trip")
                insp.acknowledge_fault()
                if insp.state is State.RECOVERY:
                    insp.confirm_lowering()
                wait(lambda: insp.state is State.READY, "standstill after the trip")
                if g.tilt is None:
                    insp.skip_group(f"tilt stopped by the safety monitor: {reason}")
                    continue
            for _ in range((repeat_tilts or {}).get(g.name, 0)):
                if insp.state is not State.TILTED:
                    break
                retry(insp.repeat_tilt)
                wait(lambda: insp.state in (State.TILTED, State.TRIPPED), "the repeated tilt")
        else:
            try:
                retry(insp.weigh)
            except SequenceError as exc:  # e.g. a channel that never reads clean: the group is not assessed
                insp.skip_group(f"not weighed: {exc.user_message}")
                continue
        insp.next_group()
