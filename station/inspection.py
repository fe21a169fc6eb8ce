"""The headless inspection runner: one ``Inspection`` session per deck, used by the CLI and the console.

It wires the acquisition (station.daq), the safety monitor (station.safety) and the sequencer
(station.sequencer) over a DeckPort. Operator actions are methods; automatic events (group on the scale,
standstill, target angle, level) come from the samples on the acquisition thread. ``snapshot()`` is a
thread-safe, immutable view for the console (10-20 Hz). SI units throughout (angles rad, loads N, s).

``Inspection`` coordinates; its parts live beside it, and every name they offer is importable from here too:
station.inspection_types (the settings, the views, a group's progress), station.inspection_inputs (the operator's
inputs and the entries' checks), station.tilt_pass (one tilt pass's phases), station.inspection_ticker (the
watchdog ticker and the device events), station.inspection_log (the log, the raw-sample sink, the ticket's data),
station.standstill (the load window's standstill test).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, fields, is_dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from model.recording import GROUP_NAMES, AxleGeometry, GroupRecord, OperatorEntries, Recording, TiltSamples
from model.units import DEG
from model.verdict import Verdict

from .daq import Daq, DeckState, RawSink, StampedSample
from .errors import InputError, SafetyTrip, SequenceError, StationError, user_message_of
from .inspection_inputs import (
    ENTRY_FIELDS,
    ENTRY_PROBLEM_PREFIXES,
    NOMINAL_ZS3_M,
    EntriesRejected,
    StartRequest,
    entries_out_of_range,
    entries_problem,
)
from .inspection_log import InspectionLog, LogSampleSink, RecordClosers, RepositoryLog, ticket_data
from .inspection_ticker import DEVICE_ERROR_EVENT_S, STARTUP_GRACE_S, DeviceEvents, Ticker
from .inspection_types import (
    G0_KG,
    GROUP_LABELS,
    TILT_GROUPS,
    VEHICLE_KEYS,
    ActionView,
    EventView,
    GroupProgress,
    GroupView,
    InspectionConfig,
    InspectionView,
    checked_config,
)
from .ports import DeckPort, DriveState
from .safety import (
    CREEP_REF_S,
    STANDSTILL_DRIFT_FRACTION,
    MotionDebounce,
    Reaction,
    SafetyMonitor,
    Trip,
    TripCause,
    guard_creep,
    is_level,
)
from .sequencer import INSTRUCTIONS, OPERATOR_EVENTS, Event, Sequencer, State, TransitionRecord
from .standstill import window_stillness
from .tilt_pass import TILT_GAP_S, TiltPass, TiltPhase, data_gap, tilt_fit_text

log = logging.getLogger(__name__)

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


def _analyse(recording: Recording) -> Any:
    """The one call into the analysis (model.analysis.analyse)."""
    from model.analysis import analyse  # on first use: the station starts without the analysis's imports

    return analyse(recording)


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
        self.entries_check = (
            entries_check if entries_check is not None else (entries_problem if analyse is _analyse else None)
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
        self._reset_session()
        self._ticker = Ticker(self.tick)
        self._devices = DeviceEvents(self._event)  # the device events the ticks have told
        self._closers = RecordClosers()  # the threads closing ended records in the log

    # --- life cycle -----------------------------------------------------------------------
    def _reset_session(self) -> None:
        self.vehicle_id = ""
        self.vehicle_details: dict[str, str] = {}
        self.vehicle_class = ""
        self.operator = ""
        self.inspection_id: int | None = None
        self.started_at: str | None = None
        self._groups = [GroupProgress(n) for n in GROUP_NAMES[: self.config.expected_groups]]
        self._gi = 0
        self._need_clear = False  # the previous group must leave the scale before the next counts
        self._prev_total_n = 0.0
        self._standstill = False
        self._tilt_t = TiltPass()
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
        if watchdog_hz > 0:
            self._ticker.start(1.0 / watchdog_hz, getattr(self.port, "timebase", None))

    def close(self) -> None:
        self._ticker.stop(2.0)
        if not self.wait_record_closed():
            log.error("an ended inspection is still being closed in the log; the next start closes it (recovery)")

    def tick(self) -> None:
        """Slow checks that cannot wait for a sample: the data-age watchdogs and the drivers' health (a change of
        a device's health is logged: every device fault leaves an event, whether it trips or not)."""
        health = self.port.health()
        self.monitor.check_watchdogs(self.daq.latest(), health)
        failed = getattr(self.port, "command_errors", ())  # the deck's command thread: a command that failed
        self._devices.check(health, failed, self.clock)

    @property
    def started_up(self) -> bool:
        """True once the first angle sample has been checked (level, or recovery)."""
        return self._startup_checked

    @property
    def state(self) -> State:
        return self.seq.state

    @property
    def group(self) -> GroupProgress | None:
        return self._groups[self._gi] if self._gi < len(self._groups) else None

    # --- operator actions ---------------------------------------------------------------------
    def start(
        self, vehicle_id: str, vehicle_class: str, operator: str, *, vehicle: Mapping[str, str] | None = None
    ) -> None:
        """Identify the vehicle and begin (plate, permit or any id; the class sets the threshold). ``vehicle``:
        the details the console captures (VEHICLE_KEYS: tractor plate, trailer plate, unit numbers), logged."""
        request = StartRequest.checked(vehicle_id, vehicle_class, operator, vehicle)
        with self._lock:
            self.seq.fire(Event.START, f"operator {request.operator}: start {request.vehicle_id}", request)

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
        self._operator(Event.SKIP_GROUP, f"operator: skip group ({reason.strip()})", reason.strip())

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

    def _operator(self, event: Event, cause: str, payload: object = None) -> None:
        with self._lock:
            self._event("operator", cause)
            try:
                self.seq.fire(event, cause, payload)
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
            return f"the scale is occupied ({s.loads.total_n / 9.80665:.0f} kg): the last vehicle must drive off first"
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
        return entries_out_of_range(e)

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
    def action_begin(self, cause: str, request: StartRequest) -> None:
        vid, vclass, op = request.vehicle_id, request.vehicle_class, request.operator
        self._reset_session()
        self.vehicle_id, self.vehicle_class, self.operator = vid, vclass, op
        self.vehicle_details = dict(request.vehicle)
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
        self._tilt_t.mark_first(TiltPhase.LOWER, self._latest().t_s)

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
        self._tilt_t = TiltPass(self._latest().t_s)
        self._begin_attempt(g, self._tilt_t.at(TiltPhase.UP))
        self.port.enable_drive()
        self.port.command_tilt_rate(self.config.tilt_rate_rad_s)

    def action_hold(self, cause: str) -> None:
        self.port.hold()
        self.monitor.holding(True)
        self._tilt_t.mark(TiltPhase.HOLD, self._latest().t_s)

    def action_finish_tilt(self, cause: str) -> None:
        self.port.hold()
        self.port.disable_drive()
        self.monitor.tilt_done()  # the creep guard watches on until the operator moves on
        g = self.group
        assert g is not None
        self._build_tilt(g, self._latest().t_s)

    def _begin_attempt(self, g: GroupProgress, t_start: float) -> None:
        n = len(g.attempts) + 1
        for a in g.attempts:
            if a["used"]:
                a["used"], a["reason"] = False, f"replaced by the repeated tilt (attempt {n})"
        g.attempts.append(
            {"attempt": n, "t_start_s": t_start, "t_end_s": t_start, "ended_by": "", "used": False, "reason": ""}
        )

    def _end_attempt(self, g: GroupProgress, t_end: float, used: bool, reason: str) -> None:
        """Close the group's current tilt attempt and put every attempt on the record (what the verdict used)."""
        if not g.attempts:
            self._begin_attempt(g, self._tilt_t.get(TiltPhase.UP, t_end))
        a = g.attempts[-1]
        # the trip kept on the group (the latched fault may be acknowledged already when the tilt is built at level)
        trip = g.ended_by.value if g.ended_by is not None and TiltPhase.TRIP in self._tilt_t else None
        a.update(t_end_s=t_end, ended_by=f"trip: {trip}" if trip else "completed", used=used, reason=reason)
        self._log_attempts(g)

    def _log_attempts(self, g: GroupProgress) -> None:
        """Put the group's tilt attempts on the record (which one the verdict used, and why not the others)."""
        store = getattr(self.log_store, "tilt_attempts", None)
        if store is not None and g.log_id is not None:
            try:
                store(g.log_id, [dict(x) for x in g.attempts])
            except StationError as exc:
                self._event("info", f"log: {exc.user_message}")

    def _tilt_samples(self, g: GroupProgress, t0: float, t1: float) -> TiltSamples:
        """The tilt's samples as the log holds them (the same rows, angles and passes `station replay` reads), or,
        with no sample log, from the acquisition buffer."""
        logged = getattr(self.daq.sink, "logged_tilt", None)
        if logged is not None and g.log_id is not None:
            tilt: TiltSamples = logged(g.log_id, t0, t1)
            return tilt
        rows = self.daq.tilt_rows(t0, t1)
        return TiltSamples(
            t_s=tuple(float(x) for x in rows[:, 0]),
            theta_deg=tuple(float(x) / DEG for x in rows[:, 5]),
            high_front_n=tuple(float(x) for x in rows[:, 1]),
            high_rear_n=tuple(float(x) for x in rows[:, 2]),
            low_front_n=tuple(float(x) for x in rows[:, 3]),
            low_rear_n=tuple(float(x) for x in rows[:, 4]),
            direction=self._tilt_t.directions(rows[:, 0], t1),
        )

    def _build_tilt(self, g: GroupProgress, t_end: float) -> None:
        t_up = self._tilt_t.at(TiltPhase.UP)
        faults = self.daq.load_faults_between(t_up, t_end)
        if faults:  # no load enters a tilt analysis from a channel faulted, overloaded or noisy in its window
            g.tilt = None
            self._end_attempt(g, t_end, False, f"load-cell readings faulted during it ({', '.join(faults)})")
            self._event(
                "info",
                f"{GROUP_LABELS[g.name]} tilt not kept: load-cell readings faulted during it ({', '.join(faults)});"
                " repeat the tilt once every channel reads clean, or skip the group",
            )
            return
        rows = self.daq.tilt_rows(t_up, t_end)
        gap = data_gap(rows[:, 0], t_up, t_end)
        if gap is not None:  # a stream fell silent during it: the tilt is incomplete
            g.tilt = None
            self._end_attempt(g, t_end, False, gap)
            self._event("info", f"{GROUP_LABELS[g.name]} tilt not kept: {gap}; repeat the tilt")
            return
        g.tilt = self._tilt_samples(g, t_up, t_end)
        # the attempt ends at its last sample taken: the window the log's export selects holds exactly these
        self._end_attempt(g, g.tilt.t_s[-1] if len(g.tilt) else t_end, True, "the tilt analysed")
        top = max(g.tilt.theta_deg) if len(g.tilt) else math.nan
        self._event("info", f"{GROUP_LABELS[g.name]} tilted: {len(g.tilt)} samples up to {top:.2f} deg")
        # the quick CG fit runs off the acquisition thread: the samples keep flowing to the safety monitor
        label, snapshot = GROUP_LABELS[g.name], GroupProgress(g.name, g.axles, tilt=g.tilt)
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

    def _skip(self, reason: str | None) -> None:
        g = self.group
        assert g is not None
        g.skipped_reason = reason or "skipped"
        if not g.axles:
            g.axles = self._group_axles(g.name)
        self.monitor.disarm_tilt()
        self._log_group(g)
        if self.log_store is not None and g.log_id is not None:
            try:
                self.log_store.group_skipped(g.log_id, g.skipped_reason)
            except StationError as exc:
                self._event("info", f"log: {exc.user_message}")

    def action_skip_group(self, cause: str, reason: str | None = None) -> None:
        """``reason``: the operator's (Event.SKIP_GROUP's payload)."""
        self._skip(reason)
        self._advance()

    def action_skip_last_group(self, cause: str, reason: str | None = None) -> None:
        self._skip(reason)
        self._gi = len(self._groups)

    def action_tripped(self, cause: str) -> None:
        self.monitor.disarm_tilt()
        self._tilt_t.unmark(TiltPhase.LEVEL_STOP)
        self._tilt_t.build_when_level = False
        g = self.group
        if g is not None and self.seq.state in (State.TILTING, State.HOLDING, State.LOWERING):
            if self.fault is not None and self.fault.cause in KEEP_TILT_ON:
                # the guard ended the tilt near lift: the samples so far are the measurement
                self._tilt_t.mark(TiltPhase.TRIP, self._latest().t_s)
                self._tilt_t.build_when_level = True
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
                hi, lo, store = g.zero_high_n, g.zero_low_n, self.log_store
                if axles != g.axles and None not in (hi, lo, store, g.log_id):
                    try:  # the log keeps the geometry the analysis uses (the replay's): the axles' positions too
                        store.group_weighed(g.log_id, hi, lo, axles)  # type: ignore[union-attr, arg-type]
                    except StationError as exc:
                        self._event("info", f"log: {exc.user_message}")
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
            msg = user_message_of(error)
            if msg is None:  # not an error the operator can act on: a bug, logged with its traceback
                msg = f"{type(error).__name__}: {error}"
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
        self._closers.start(self.inspection_id, self._close_record, rec, {"outcome": outcome, **summary})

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
        return self._closers.wait(timeout_s)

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
        w = window_stillness(
            self.daq.load_window(sc.standstill_window_s), s.load_motion, sc, self.config.motion_std_factor
        )
        still, here, span, totals = w.still, w.here, w.span_s, w.totals_n
        released = self._motion.update(s.t_s, w.moving)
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
        elif state is State.HOLDING and s.t_s - self._tilt_t.get(TiltPhase.HOLD, s.t_s) >= self.config.hold_s:
            self.seq.try_fire(Event.HOLD_DONE, f"held {self.config.hold_s:.1f} s")
        elif state in (State.LOWERING, State.ABORTING, State.RECOVERY_LOWERING) and level:
            self.seq.try_fire(Event.LEVEL, f"deck at {a / DEG:.2f} deg")
        elif (
            state is State.TRIPPED
            and level
            and self.fault is not None
            and self.fault.reaction is Reaction.LOWER
            and TiltPhase.LEVEL_STOP not in self._tilt_t
        ):
            self._tilt_t.mark(TiltPhase.LEVEL_STOP, s.t_s)
            self.port.hold()
            self.port.disable_drive()
            self._event("info", "deck level after the trip: drive disabled")
            g = self.group
            if self._tilt_t.build_when_level and g is not None:
                self._tilt_t.build_when_level = False
                cut = self.fault.cause not in KEEP_LOWERING_ON
                self._build_tilt(g, self._tilt_t.at(TiltPhase.TRIP) - 1e-9 if cut else s.t_s)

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

    def _log_group(self, g: GroupProgress) -> None:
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


# what this module offers, its own and re-exported from the modules it was split into
__all__ = [
    "DEVICE_ERROR_EVENT_S",
    "ENTRY_FIELDS",
    "ENTRY_PROBLEM_PREFIXES",
    "GROUP_LABELS",
    "NOMINAL_ZS3_M",
    "STARTUP_GRACE_S",
    "TILT_GAP_S",
    "TILT_GROUPS",
    "VEHICLE_KEYS",
    "ActionView",
    "EntriesRejected",
    "EventView",
    "GroupView",
    "Inspection",
    "InspectionConfig",
    "InspectionLog",
    "InspectionView",
    "LogSampleSink",
    "RepositoryLog",
    "SafetyTrip",
    "SequenceError",
    "StartRequest",
    "checked_config",
    "entries_problem",
    "ticket_data",
    "tilt_fit_text",
]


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
# host s the automatic operator may work (the analysis takes seconds) before the deck goes on without it
AUTO_ABSENT_AFTER_WALL_S = 120.0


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
        with timebase.participant(AUTO_ABSENT_AFTER_WALL_S):
            while timebase.now_s() < AUTO_START_S - 1e-9:  # the same start in data time, however long start-up took
                timebase.sleep_s(AUTO_START_S - timebase.now_s())
            sleep = timebase.sleep_s
            _run_auto(insp, mover, entries, vehicle_id, vehicle_class, operator, step_timeout_s, repeat_tilts, sleep)
            # still on the clock, not sleeping: data time stands still while the analysis takes host seconds, so
            # the deck does not run on beside it for nothing (nor record samples that differ from run to run)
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
