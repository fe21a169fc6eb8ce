"""The inspection state machine, written as data: TRANSITIONS is a table of
(state, event) -> (next state, guard, action), tried in order; the first candidate whose guard passes wins.

Guards and actions are names looked up on a context object (station.inspection.Inspection implements them):
``guard_<name>() -> str | None`` (None: allowed; else the reason, in plain words) and
``action_<name>(cause: str) -> None``. An event that carries the operator's input fires with it as its payload
(``fire(event, cause, payload)``), and its action gets it: ``action_<name>(cause, payload)``. Every transition is
logged with its cause and kept in ``history``.
"""

from __future__ import annotations

import enum
import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from .errors import SequenceError

log = logging.getLogger(__name__)


class State(enum.Enum):
    IDLE = "idle"
    RECOVERY = "recovery"  # start-up with the deck not level: ask before lowering
    RECOVERY_LOWERING = "recovery lowering"
    APPROACH = "approach"  # the group crosses the strip and drives onto the scale
    SETTLING = "settling"  # group on the scale, waiting for standstill
    READY = "ready"  # standstill confirmed: weigh or tilt
    WEIGHED = "weighed"
    TILTING = "tilting"
    HOLDING = "holding"
    LOWERING = "lowering"
    TILTED = "tilted"  # tilt done, deck level again
    TRIPPED = "tripped"  # safety trip latched
    ENTRIES = "entries"  # operator entries
    ANALYSING = "analysing"
    TICKET = "ticket"
    DONE = "done"
    ABORTING = "aborting"  # lowering before the abort completes
    ABORTED = "aborted"


class Event(enum.Enum):
    START = "start"
    NOT_LEVEL = "deck not level at start-up"
    CONFIRM_LOWER = "confirm lowering"
    ON_SCALE = "group on the scale"
    OFF_SCALE = "group left the scale"
    STANDSTILL = "standstill"
    MOTION = "vehicle moving"
    WEIGH = "weigh"
    TILT = "tilt"
    AT_TARGET = "target angle reached"
    HOLD_DONE = "hold time over"
    LOWER = "lower"
    LEVEL = "deck level"
    REPEAT_TILT = "repeat tilt"
    NEXT_GROUP = "next group"
    SKIP_GROUP = "skip group"
    TRIP = "safety trip"
    ACKNOWLEDGE = "acknowledge fault"
    SUBMIT_ENTRIES = "submit entries"
    ANALYSED = "analysis finished"
    ENTRIES_REJECTED = "entries rejected by the analysis"
    TICKET_DONE = "ticket written"
    ABORT = "abort"


@dataclass(frozen=True)
class Transition:
    source: State
    event: Event
    target: State
    guard: str | None = None
    action: str | None = None


S, E, T = State, Event, Transition
_GROUP_STEPS = (S.APPROACH, S.SETTLING, S.READY, S.WEIGHED, S.TILTED)
_MOVING = (S.TILTING, S.HOLDING, S.LOWERING, S.ABORTING, S.RECOVERY_LOWERING)
_ABORTABLE = (*_GROUP_STEPS, S.TILTING, S.HOLDING, S.LOWERING, S.ENTRIES)

TRANSITIONS: tuple[Transition, ...] = (
    # start-up and recovery
    T(S.IDLE, E.NOT_LEVEL, S.RECOVERY),
    T(S.RECOVERY, E.CONFIRM_LOWER, S.RECOVERY_LOWERING, "drive_ready", "lower"),
    T(S.RECOVERY_LOWERING, E.LEVEL, S.SETTLING, "inspecting", "stop_level"),
    T(S.RECOVERY_LOWERING, E.LEVEL, S.IDLE, None, "stop_level"),
    *(T(src, E.START, S.APPROACH, "may_start", "begin") for src in (S.IDLE, S.DONE, S.ABORTED)),
    # one axle group: onto the scale, standstill, weigh and/or tilt
    T(S.APPROACH, E.ON_SCALE, S.SETTLING),
    T(S.SETTLING, E.STANDSTILL, S.READY),
    T(S.SETTLING, E.OFF_SCALE, S.APPROACH),
    T(S.READY, E.MOTION, S.SETTLING),
    T(S.READY, E.OFF_SCALE, S.APPROACH),
    T(S.READY, E.WEIGH, S.WEIGHED, "standstill", "weigh"),
    T(S.READY, E.TILT, S.TILTING, "tilt_allowed", "begin_tilt"),
    T(S.WEIGHED, E.TILT, S.TILTING, "tilt_allowed", "begin_tilt"),
    T(S.TILTING, E.AT_TARGET, S.HOLDING, None, "hold"),
    T(S.HOLDING, E.HOLD_DONE, S.LOWERING, None, "lower"),
    T(S.TILTING, E.LOWER, S.LOWERING, None, "lower"),
    T(S.HOLDING, E.LOWER, S.LOWERING, None, "lower"),
    T(S.LOWERING, E.LEVEL, S.TILTED, None, "finish_tilt"),
    T(S.TILTED, E.REPEAT_TILT, S.TILTING, "tilt_allowed", "begin_tilt"),
    # next group, or the entries when the vehicle's groups are done
    *(T(src, E.NEXT_GROUP, S.APPROACH, "more_groups", "next_group") for src in (S.WEIGHED, S.TILTED)),
    *(T(src, E.NEXT_GROUP, S.ENTRIES, None, "groups_done") for src in (S.WEIGHED, S.TILTED)),
    T(S.READY, E.NEXT_GROUP, S.APPROACH, "measured_and_more", "next_group"),
    T(S.READY, E.NEXT_GROUP, S.ENTRIES, "measured", "groups_done"),
    *(T(src, E.SKIP_GROUP, S.APPROACH, "more_groups", "skip_group") for src in _GROUP_STEPS),
    *(T(src, E.SKIP_GROUP, S.ENTRIES, None, "skip_last_group") for src in _GROUP_STEPS),
    # the end
    T(S.ENTRIES, E.SUBMIT_ENTRIES, S.ANALYSING, "entries_valid", "analyse"),
    T(S.ANALYSING, E.ANALYSED, S.TICKET, None, "ticket"),
    # an entry the analysis cannot use: back to the entries, the measurements kept
    T(S.ANALYSING, E.ENTRIES_REJECTED, S.ENTRIES, None, "entries_rejected"),
    T(S.TICKET, E.TICKET_DONE, S.DONE, None, "close"),
    # safety: a trip from any state where the deck may move or a vehicle stands on it
    *(T(src, E.TRIP, S.TRIPPED, None, "tripped") for src in (*_GROUP_STEPS, *_MOVING, S.IDLE, S.RECOVERY)),
    T(S.TRIPPED, E.TRIP, S.TRIPPED, None, "tripped"),
    T(S.TRIPPED, E.ACKNOWLEDGE, S.SETTLING, "level_inspecting", "acknowledged"),
    T(S.TRIPPED, E.ACKNOWLEDGE, S.IDLE, "level", "acknowledged"),
    T(S.TRIPPED, E.ACKNOWLEDGE, S.RECOVERY, None, "acknowledged"),
    # abort: lower first when the deck is tilted
    *(T(src, E.ABORT, S.ABORTED, "deck_level", "abort") for src in _ABORTABLE),
    *(T(src, E.ABORT, S.ABORTING, None, "abort_lowering") for src in _ABORTABLE),
    T(S.TRIPPED, E.ABORT, S.ABORTED, None, "abort"),
    T(S.ABORTING, E.LEVEL, S.ABORTED, None, "aborted_level"),
)

# Operator actions (what the console shows as keys) and their events.
OPERATOR_EVENTS: tuple[Event, ...] = (
    E.WEIGH,
    E.TILT,
    E.LOWER,
    E.NEXT_GROUP,
    E.REPEAT_TILT,
    E.SKIP_GROUP,
    E.ABORT,
    E.ACKNOWLEDGE,
    E.CONFIRM_LOWER,
    E.SUBMIT_ENTRIES,
)

# Step names and operator instructions per state; {group} is the current group's plain name.
INSTRUCTIONS: dict[State, tuple[str, str]] = {
    S.IDLE: ("Identify", "Enter the vehicle's plate, permit or other id and its class, then start"),
    S.RECOVERY: ("Recovery", "The deck is not level: check that nobody is near the deck, then confirm lowering"),
    S.RECOVERY_LOWERING: ("Recovery", "Lowering the deck to level"),
    S.APPROACH: ("Drive on", "Driver: move forward slowly: {group} over the strip and onto the scale"),
    S.SETTLING: ("Standstill", "{Group} on the scale: stop the vehicle"),
    S.READY: ("Measure", "{Group} at standstill: weigh or tilt"),
    S.WEIGHED: ("Weighed", "{Group} weighed: tilt, or next group"),
    S.TILTING: ("Tilting", "Tilting with the {group} on the scale: keep clear of the deck"),
    S.HOLDING: ("Holding", "Holding at the tilt angle: keep clear of the deck"),
    S.LOWERING: ("Lowering", "Lowering to level: keep clear of the deck"),
    S.TILTED: ("Tilted", "{Group} measured: next group, or repeat the tilt"),
    S.TRIPPED: ("FAULT", "Safety trip: {fault}"),
    S.ENTRIES: ("Entries", "Enter the tyres, suspensions, spring spacings and front axle capacity"),
    S.ANALYSING: ("Analysis", "Computing the rollover threshold"),
    S.TICKET: ("Ticket", "Printing the ticket"),
    S.DONE: ("Done", "Inspection complete: the vehicle may leave the deck"),
    S.ABORTING: ("Aborting", "Lowering the deck before the abort completes"),
    S.ABORTED: ("Aborted", "Inspection aborted: {reason}"),
}


@dataclass(frozen=True)
class TransitionRecord:
    """One transition as it happened: host time (s), from, event, to, cause in plain words."""

    t_s: float
    source: State
    event: Event
    target: State
    cause: str


class Sequencer:
    """Runs TRANSITIONS against a context that implements the named guards and actions. Thread-safe."""

    def __init__(
        self,
        context: Any,
        table: Iterable[Transition] = TRANSITIONS,
        state: State = State.IDLE,
        clock: Callable[[], float] = time.monotonic,
        on_transition: Callable[[TransitionRecord], None] | None = None,
    ):
        self.table = tuple(table)
        self.context = context
        self.clock = clock
        self.on_transition = on_transition
        self._state = state
        self._lock = threading.RLock()
        self.history: list[TransitionRecord] = []
        missing = sorted(
            {f"guard_{t.guard}" for t in self.table if t.guard and not hasattr(context, f"guard_{t.guard}")}
            | {f"action_{t.action}" for t in self.table if t.action and not hasattr(context, f"action_{t.action}")}
        )
        if missing:
            raise TypeError(f"sequencer context {type(context).__name__} lacks: {', '.join(missing)}")

    @property
    def state(self) -> State:
        return self._state

    def candidates(self, event: Event, state: State | None = None) -> list[Transition]:
        s = self._state if state is None else state
        return [t for t in self.table if t.source is s and t.event is event]

    def check(self, event: Event) -> str | None:
        """None when ``event`` would be taken now, else the reason it would not (plain words)."""
        with self._lock:
            cands = self.candidates(event)
            if not cands:
                return f"not possible while {self._state.value}"
            reasons = []
            for t in cands:
                r = self._guard(t)
                if r is None:
                    return None
                reasons.append(r)
            return "; ".join(dict.fromkeys(reasons))

    def fire(self, event: Event, cause: str, payload: object = None) -> State:
        """Take the first transition for ``event`` whose guard passes; SequenceError if none does. ``payload``
        (not None): the event's input, passed to the transition's action after ``cause``."""
        with self._lock:
            cands = self.candidates(event)
            if not cands:
                raise SequenceError(f"'{event.value}' is not possible while {self._state.value}")
            reasons = []
            for t in cands:
                r = self._guard(t)
                if r is not None:
                    reasons.append(r)
                    continue
                source = self._state
                if t.action:
                    act = getattr(self.context, f"action_{t.action}")
                    if payload is None:
                        act(cause)
                    else:
                        act(cause, payload)
                self._state = t.target
                rec = TransitionRecord(self.clock(), source, event, t.target, cause)
                self.history.append(rec)
                log.info("%s --%s--> %s (%s)", source.value, event.value, t.target.value, cause)
                if self.on_transition is not None:
                    self.on_transition(rec)
                return t.target
            raise SequenceError(f"cannot {event.value}: " + "; ".join(dict.fromkeys(reasons)))

    def try_fire(self, event: Event, cause: str) -> bool:
        """Fire if possible (automatic events from the samples); False when not applicable."""
        with self._lock:
            if self.check(event) is not None:
                return False
            self.fire(event, cause)
            return True

    def _guard(self, t: Transition) -> str | None:
        if t.guard is None:
            return None
        result: str | None = getattr(self.context, f"guard_{t.guard}")()
        return result
