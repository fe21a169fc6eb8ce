"""Safety guards as pure functions, and every trip injected in every state where it can happen.

The injected trips run the real Inspection, Daq, SafetyMonitor and Sequencer against the scripted FakeDeck
of test_sequencer.py: each must stop the drive in the callback of the sample that shows the fault, react as
REACTIONS says, end in a safe state with the event logged, and stay latched until acknowledged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest

from model.recording import OperatorEntries
from model.units import DEG
from station.daq import DeckState
from station.errors import SafetyTrip, SequenceError
from station.inspection import KEEP_TILT_ON, Inspection
from station.ports import DriveState, LoadSample, PadLoads
from station.safety import (
    REACTIONS,
    MotionDebounce,
    Reaction,
    RunningLine,
    SafetyConfig,
    Trip,
    TripCause,
    guard_angle_disagree,
    guard_angle_limit,
    guard_cargo_shift,
    guard_creep,
    guard_heartbeats,
    guard_high_side,
    guard_lift_trend,
    is_standstill,
    lift_trend_trip,
    share_trend,
    shift_or_lift,
    tilt_interlocks,
)
from station.sequencer import State
from tests.test_sequencer import FRONT, TRACTOR, TRAILER, FakeDeck, Group, make_inspection, to_ready

CFG = SafetyConfig()


# --- pure guards ------------------------------------------------------------------------------
def test_every_cause_has_a_reaction() -> None:
    assert set(REACTIONS) == set(TripCause)


def test_high_side_guard_trips_just_below_the_fraction() -> None:
    f = CFG.min_high_share
    assert guard_high_side(f + 1e-6, CFG) is None
    trip = guard_high_side(f - 1e-6, CFG)
    assert trip is not None and trip.cause is TripCause.HIGH_SIDE_LOAD
    assert guard_high_side(math.nan, CFG) is None  # empty scale: nothing to guard


def test_lift_trend_trips_within_the_margin_of_the_predicted_lift() -> None:
    rng = np.random.default_rng(3)
    lift_rad = 5.0 * DEG
    slope = (CFG.min_high_share - 0.5) / lift_rad  # share = 0.5 + slope * angle reaches the guard at lift_rad
    angles = np.linspace(0, 3.0 * DEG, 300)
    shares = 0.5 + slope * angles + rng.normal(0, 1e-4, angles.size)
    early = lift_rad - CFG.trend_margin_rad - 0.1 * DEG
    late = lift_rad - CFG.trend_margin_rad + 0.1 * DEG
    assert guard_lift_trend(angles, shares, early, CFG) is None
    trip = guard_lift_trend(angles, shares, late, CFG)
    assert trip is not None and trip.cause is TripCause.LIFT_PREDICTED
    # too few points or too small a span: no prediction
    assert guard_lift_trend(angles[:10], shares[:10], late, CFG) is None


def test_creep_guard_allows_the_cosine_loss_but_not_a_jump() -> None:
    ref = 100e3
    a = 6 * DEG
    assert guard_creep(ref, 0.5, ref * math.cos(a), 0.5, a, CFG) is None
    assert guard_creep(ref, 0.5, ref * (1 - CFG.creep_total_frac - 0.01), 0.5, 0.0, CFG) is not None
    assert guard_creep(ref, 0.5, ref, 0.5 + CFG.creep_front_share + 0.01, 0.0, CFG) is not None


def test_cargo_shift_and_disagreement_guards() -> None:
    assert guard_cargo_shift(0.40, 0.40 - CFG.cargo_shift_share / 2, CFG) is None
    assert guard_cargo_shift(0.40, 0.40 - 2 * CFG.cargo_shift_share, CFG) is not None
    s = DeckState(angle_rad=2.0 * DEG, jack_angle_rad=2.0 * DEG + CFG.angle_disagree_rad * 1.5)
    assert guard_angle_disagree(s, CFG) is not None
    assert guard_angle_disagree(replace(s, jack_angle_rad=2.0 * DEG), CFG) is None


def test_angle_limit_on_either_sensor() -> None:
    over = CFG.max_angle_rad + 0.01 * DEG
    assert guard_angle_limit(DeckState(angle_rad=over, jack_angle_rad=0.0), CFG) is not None
    assert guard_angle_limit(DeckState(angle_rad=0.0, jack_angle_rad=over), CFG) is not None
    assert guard_angle_limit(DeckState(angle_rad=CFG.max_angle_rad, jack_angle_rad=0.0), CFG) is None


def test_heartbeat_watchdog_by_data_age() -> None:
    s = DeckState(last_host_s=(("angle", 10.0), ("drive", 10.0), ("loads", 10.0)))
    assert guard_heartbeats(s, CFG, 10.0 + CFG.heartbeat_timeout_host_s * 0.9) is None
    trip = guard_heartbeats(s, CFG, 10.0 + CFG.heartbeat_timeout_host_s * 1.1)
    assert trip is not None and trip.cause is TripCause.HEARTBEAT_DRIVE


def test_standstill_by_load_variance() -> None:
    rng = np.random.default_rng(5)
    quiet = 100e3 + rng.normal(0, CFG.standstill_max_std_n / 3, 100)
    rocking = 100e3 + rng.normal(0, CFG.standstill_max_std_n * 3, 100)
    assert is_standstill(quiet, CFG.standstill_max_std_n)
    assert not is_standstill(rocking, CFG.standstill_max_std_n)
    assert not is_standstill(quiet[:5], CFG.standstill_max_std_n)  # too short a window


def test_interlocks_name_every_reason() -> None:
    s = DeckState(
        angle_rad=1.0 * DEG,
        drive_state=DriveState.FAULT,
        loads=PadLoads(1, 1, 1, 1),
        inputs=(("estop", True),),
        last_host_s=(("angle", 0.0), ("drive", 0.0), ("loads", 0.0)),
    )
    reasons = tilt_interlocks(s, CFG, standstill=False, group_on_scale=False, health={}, now_host_s=0.0)
    text = "; ".join(reasons)
    for part in ("not level", "no axle group", "standstill", "drive is not ready", "e-stop"):
        assert part in text


# --- injected trips ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Fault:
    name: str
    cause: TripCause
    inject: Callable[[FakeDeck, Inspection], None]
    clear: Callable[[FakeDeck], None]
    states: tuple[str, ...]


def _set(**kw: object) -> Callable[[FakeDeck, Inspection], None]:
    def f(deck: FakeDeck, insp: Inspection) -> None:
        for k, v in kw.items():
            setattr(deck, k, v)

    return f


def _clear(**kw: object) -> Callable[[FakeDeck], None]:
    def f(deck: FakeDeck) -> None:
        for k, v in kw.items():
            setattr(deck, k, v)

    return f


def _press(deck: FakeDeck, insp: Inspection) -> None:
    deck.press_estop(True)


def _key(deck: FakeDeck, insp: Inspection) -> None:
    insp.estop("console key")


def _over_angle(deck: FakeDeck, insp: Inspection) -> None:
    deck.angle = insp.config.safety.max_angle_rad + 0.05 * DEG


def _unhealthy(*devices: str) -> Callable[[FakeDeck, Inspection], None]:
    """The drivers report a lost heartbeat; only the watchdog ticker (Inspection.tick) sees it."""

    def f(deck: FakeDeck, insp: Inspection) -> None:
        deck.unhealthy = set(devices)
        deck.on_step.append(insp.tick)

    return f


TILT_STATES = ("tilting", "holding", "lowering")
# the tractor group's steps, level deck, drive idle: a trip here still stops and disables
GROUP_STATES = ("approach", "settling", "ready", "weighed", "tilted")
ANY_STATE = (*GROUP_STATES, *TILT_STATES)
FAULTS = (
    Fault("estop input", TripCause.ESTOP, _press, lambda d: d.press_estop(False), ANY_STATE),
    Fault("estop key", TripCause.ESTOP, _key, lambda d: None, ANY_STATE),
    Fault("angle limit", TripCause.ANGLE_LIMIT, _over_angle, lambda d: None, ("tilting", "holding")),
    Fault(
        "upper limit switch",
        TripCause.UPPER_LIMIT_SWITCH,
        _set(upper_limit=True),
        _clear(upper_limit=False),
        ("tilting", "holding"),
    ),
    Fault("high side", TripCause.HIGH_SIDE_LOAD, _set(share_shift=0.45), _clear(share_shift=0.0), TILT_STATES),
    Fault("creep split", TripCause.CREEP, _set(front_shift=0.1), _clear(front_shift=0.0), TILT_STATES),
    Fault("creep total", TripCause.CREEP, _set(total_factor=0.9), _clear(total_factor=1.0), TILT_STATES),
    Fault("cargo shift", TripCause.CARGO_SHIFT, _set(share_shift=0.06), _clear(share_shift=0.0), TILT_STATES),
    Fault("angle silent", TripCause.HEARTBEAT_SENSOR, _set(silent={"angle"}), _clear(silent=set()), TILT_STATES),
    Fault("drive silent", TripCause.HEARTBEAT_DRIVE, _set(silent={"drive"}), _clear(silent=set()), TILT_STATES),
    Fault("loads silent", TripCause.HEARTBEAT_SENSOR, _set(silent={"loads"}), _clear(silent=set()), TILT_STATES),
    Fault("drive heartbeat", TripCause.HEARTBEAT_DRIVE, _unhealthy("drive"), _clear(unhealthy=set()), TILT_STATES),
    Fault(
        "inclinometer heartbeat",
        TripCause.HEARTBEAT_SENSOR,
        _unhealthy("inclinometer"),
        _clear(unhealthy=set()),
        TILT_STATES,
    ),
    Fault(
        "disagree", TripCause.ANGLE_DISAGREE, _set(incl_offset_rad=-0.6 * DEG), _clear(incl_offset_rad=0.0), TILT_STATES
    ),
    Fault(
        "drive fault",
        TripCause.DRIVE_FAULT,
        _set(drive=DriveState.FAULT),  # the drive's EMCY and its FAULT statusword
        _clear(drive=DriveState.DISABLED),
        ANY_STATE,
    ),
    Fault(
        "load cell",
        TripCause.SENSOR_FAULT,
        _set(load_faults=("channel fault low_rear",)),
        _clear(load_faults=()),
        TILT_STATES,
    ),
)
CASES = [pytest.param(f, s, id=f"{f.name}-{s}") for f in FAULTS for s in f.states]
REACTION_COMMAND = {Reaction.LOWER: "lower", Reaction.HOLD: "hold", Reaction.DISABLE: "disable"}


def _to_state(deck: FakeDeck, insp: Inspection, where: str) -> None:
    insp.start("T1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    deck.drive_off()
    deck.step(5)
    if where == "approach":
        assert insp.state is State.APPROACH
        return
    deck.drive_on(TRACTOR)
    deck.step_until(lambda: insp.state is State.SETTLING)
    if where == "settling":
        return
    deck.step_until(lambda: insp.state is State.READY)
    if where == "ready":
        return
    if where == "weighed":
        insp.weigh()
        assert insp.state is State.WEIGHED
        return
    if where == "tilted":
        insp.tilt()
        deck.step_until(lambda: insp.state is State.TILTED)
        return
    insp.tilt()
    deck.step(150)  # 1.5 deg: the share trend is established
    if where == "tilting":
        assert insp.state is State.TILTING
        return
    deck.step_until(lambda: insp.state is State.HOLDING)
    if where == "holding":
        return
    deck.step_until(lambda: insp.state is State.LOWERING)
    deck.step(60)
    assert insp.state is State.LOWERING


@pytest.mark.parametrize(("fault", "where"), CASES)
def test_trip_ends_in_the_safe_state_with_the_event_logged(fault: Fault, where: str) -> None:
    deck = FakeDeck(seed=7)
    insp = make_inspection(deck)
    try:
        _to_state(deck, insp, where)
        n_before = len(deck.commands)
        sent_before = deck.samples_sent
        fault.inject(deck, insp)
        deck.step_until(lambda: insp.monitor.latched is not None, limit=200)
        trip = insp.monitor.latched
        assert trip is not None and trip.cause is fault.cause, trip
        after = deck.commands[n_before:]
        # the quick stop is the first command, then the cause's reaction
        assert [c[1] for c in after[:2]] == ["stop_now", REACTION_COMMAND[REACTIONS[fault.cause]]]
        # ... sent in the callback of the sample that showed the fault (no polling delay) for data guards
        if fault.cause not in (TripCause.HEARTBEAT_DRIVE, TripCause.HEARTBEAT_SENSOR, TripCause.ESTOP):
            assert after[0][0] - sent_before <= 3 * 5  # within a few samples of the injection
        assert insp.state is State.TRIPPED
        assert any(e.kind == "trip" and fault.cause.value in e.text for e in insp.snapshot().events)
        assert insp.snapshot().fault is not None

        angle_at_trip = deck.angle
        deck.step(800)
        if REACTIONS[fault.cause] is Reaction.LOWER:
            assert abs(deck.angle) <= insp.config.home_tol_rad
            assert deck.drive is DriveState.DISABLED or fault.cause is TripCause.DRIVE_FAULT
        else:  # held where it stopped, nothing moves
            assert deck.angle == pytest.approx(angle_at_trip, abs=1e-12)
            assert deck.rate == 0.0
        # still latched: the monitor refuses to be cleared while the cause is present, when it can see it
        if (
            fault.cause in (TripCause.ESTOP, TripCause.DRIVE_FAULT, TripCause.SENSOR_FAULT)
            and fault.name != "estop key"
        ):
            with pytest.raises(SafetyTrip, match="cannot acknowledge"):
                insp.acknowledge_fault()
        assert insp.state is State.TRIPPED
        fault.clear(deck)
        deck.on_step.clear()
        deck.step(80)
        insp.acknowledge_fault()
        assert any(e.kind == "operator" and "acknowledged" in e.text for e in insp.snapshot().events)
        if deck.group is None:  # tripped on the approach: the driver goes on
            deck.drive_on(TRACTOR)
        assert insp.monitor.latched is None
        if abs(deck.angle) <= insp.config.safety.level_tol_rad:
            assert insp.state in (State.SETTLING, State.READY)
        else:
            assert insp.state is State.RECOVERY
            insp.confirm_lowering()
            deck.step_until(lambda: insp.state in (State.SETTLING, State.READY))
        # the interrupted tilt is not kept for the analysis; the group may be tilted again
        deck.step_until(lambda: insp.state is State.READY)
        g = insp.recording().group("tractor_rear")
        if where == "tilted" or (fault.cause in KEEP_TILT_ON and where in TILT_STATES):
            # a finished tilt stays; a guard that ended the tilt near lift: its samples are the measurement
            assert g is not None and g.tilt is not None
        else:
            assert g is None or g.tilt is None
        deck.step_until(lambda: insp.guard_tilt_allowed() is None)  # faulted readings leave the weighing window
        insp.tilt()
        deck.step_until(lambda: insp.state is State.TILTED)
    finally:
        insp.close()


def test_lift_predicted_before_the_target_angle() -> None:
    deck = FakeDeck(seed=11)
    insp = make_inspection(deck)
    try:
        insp.start("HIGHCG", "tractor-semitrailer", "op")
        to_ready(deck, insp, FRONT)
        insp.weigh()
        insp.next_group()
        # rigid body whose high-side share reaches the guard at 3.2 deg, just above the 3 deg target
        k = (0.5 - insp.config.safety.min_high_share) / math.tan(3.2 * DEG)
        to_ready(deck, insp, Group(140e3, k, TRACTOR.axles))
        insp.tilt()
        deck.step_until(lambda: insp.monitor.latched is not None, limit=400)
        trip = insp.monitor.latched
        assert trip is not None and trip.cause is TripCause.LIFT_PREDICTED
        assert deck.angle < insp.config.tilt_angle_rad  # stopped before the target, share still above the guard
        assert deck.loads().high_share > insp.config.safety.min_high_share
        deck.step(600)
        assert abs(deck.angle) <= insp.config.home_tol_rad
        tilt = insp.recording().group("tractor_rear").tilt  # type: ignore[union-attr]
        assert tilt is not None and "up" in tilt.direction and "down" in tilt.direction
        assert max(tilt.theta_deg) < 3.0
    finally:
        insp.close()


def test_watchdog_ticker_catches_a_deck_that_falls_silent() -> None:
    deck = FakeDeck(seed=2)
    insp = make_inspection(deck)
    try:
        _to_state(deck, insp, "tilting")
        deck.silent = {"angle", "drive", "loads"}
        insp.tick()
        assert insp.monitor.latched is None  # no time has passed
        deck.t += 1.0
        insp.tick()
        trip = insp.monitor.latched
        assert trip is not None and trip.cause is TripCause.HEARTBEAT_DRIVE
        assert deck.names()[-2:] == ["stop_now", "disable"]
        assert insp.state is State.TRIPPED
    finally:
        insp.close()


def test_a_silent_device_on_a_level_deck_blocks_the_tilt_without_tripping() -> None:
    deck = FakeDeck(seed=4)
    insp = make_inspection(deck)
    try:
        _to_state(deck, insp, "ready")
        deck.silent = {"angle"}
        deck.step(100)
        insp.tick()
        assert insp.monitor.latched is None and insp.state is State.READY
        with pytest.raises(SequenceError, match="no angle data"):
            insp.tilt()
        deck.healthy = False  # the drivers report a lost heartbeat too
        deck.silent = set()
        deck.step(5)
        with pytest.raises(SequenceError, match="heartbeat lost"):
            insp.tilt()
        deck.healthy = True
        deck.step(5)
        insp.tilt()
        assert insp.state is State.TILTING
    finally:
        insp.close()


def test_acknowledge_without_a_fault_is_refused() -> None:
    deck = FakeDeck()
    insp = make_inspection(deck)
    with pytest.raises(SequenceError, match="no fault"):
        insp.acknowledge_fault()


# Trips outside an axle group's steps: before an inspection starts, while the deck lowers at start-up
# (recovery), and while an abort lowers the deck. The drive, the e-stop and the watchdogs guard these too.
OTHER_STATES = ("idle", "recovery lowering", "aborting")
OTHER_FAULTS = {
    "estop input": OTHER_STATES,
    "estop key": OTHER_STATES,
    "drive fault": OTHER_STATES,
    "angle silent": ("recovery lowering", "aborting"),  # the watchdogs run while the deck is off level
    "loads silent": ("recovery lowering", "aborting"),
}
OTHER_CASES = [
    pytest.param(f, s, id=f"{f.name}-{s}") for f in FAULTS if f.name in OTHER_FAULTS for s in OTHER_FAULTS[f.name]
]


def _to_other_state(where: str) -> tuple[FakeDeck, Inspection]:
    if where == "recovery lowering":
        deck = FakeDeck(seed=9, start_angle_rad=2.0 * DEG)
        insp = make_inspection(deck)
        assert insp.state is State.RECOVERY
        insp.confirm_lowering()
        deck.step(30)
        assert insp.state is State.RECOVERY_LOWERING and deck.angle > 1.0 * DEG
        return deck, insp
    deck = FakeDeck(seed=9)
    insp = make_inspection(deck)
    if where == "aborting":
        _to_state(deck, insp, "tilting")
        insp.abort("the driver asked to leave")
        deck.step(10)
        assert insp.state is State.ABORTING and deck.angle > 0.5 * DEG
    else:
        deck.step(int(insp.config.watchdog_grace_s / 0.01) + 20)  # the watchdogs are armed
        assert insp.state is State.IDLE
    return deck, insp


@pytest.mark.parametrize(("fault", "where"), OTHER_CASES)
def test_trip_outside_the_group_steps_ends_safe_with_the_event_logged(fault: Fault, where: str) -> None:
    deck, insp = _to_other_state(where)
    try:
        n_before = len(deck.commands)
        fault.inject(deck, insp)
        deck.step_until(lambda: insp.monitor.latched is not None, limit=200)
        trip = insp.monitor.latched
        assert trip is not None and trip.cause is fault.cause, trip
        reaction = REACTIONS[fault.cause]
        assert [c[1] for c in deck.commands[n_before:][:2]] == ["stop_now", REACTION_COMMAND[reaction]]
        assert insp.state is State.TRIPPED
        assert any(e.kind == "trip" and fault.cause.value in e.text for e in insp.snapshot().events)
        angle_at_trip = deck.angle
        deck.step(800)
        if reaction is Reaction.LOWER:
            assert abs(deck.angle) <= insp.config.home_tol_rad
        else:
            assert deck.angle == pytest.approx(angle_at_trip, abs=1e-12) and deck.rate == 0.0
        assert insp.state is State.TRIPPED  # latched until acknowledged
        fault.clear(deck)
        deck.step(80)
        insp.acknowledge_fault()
        # a deck left tilted asks the operator before it lowers again
        if abs(deck.angle) > insp.config.safety.level_tol_rad:
            assert insp.state is State.RECOVERY
            insp.confirm_lowering()
            deck.step_until(lambda: insp.state is not State.RECOVERY_LOWERING)
        assert abs(deck.angle) <= insp.config.safety.level_tol_rad
        deck.step(5)
        if where == "aborting":
            insp.abort("the driver asked to leave")
            assert insp.state is State.ABORTED
        else:
            assert insp.state is State.IDLE
            insp.start("T2", "tractor-semitrailer", "op")  # the station carries on
            assert insp.state is State.APPROACH
    finally:
        insp.close()


@pytest.mark.parametrize(("analysed", "verdict"), [("PASS", "REFER"), ("FAIL", "FAIL")])
def test_a_tilt_ended_by_a_cargo_shift_is_kept_but_never_passes(analysed: str, verdict: str) -> None:
    deck = FakeDeck(seed=13)
    insp = make_inspection(deck, analyse=lambda rec: {"verdict": analysed})
    try:
        _to_state(deck, insp, "tilting")
        deck.share_shift = 0.06  # the load slides toward the low side
        deck.step_until(lambda: insp.monitor.latched is not None, limit=200)
        assert insp.monitor.latched is not None and insp.monitor.latched.cause is TripCause.CARGO_SHIFT
        deck.step(800)
        deck.share_shift = 0.0
        insp.acknowledge_fault()
        deck.step_until(lambda: insp.state is State.READY)
        tilt = insp.recording().group("tractor_rear").tilt  # type: ignore[union-attr]
        assert tilt is not None and set(tilt.direction) == {"up"}  # cut at the sample that tripped
        assert max(tilt.theta_deg) < insp.config.tilt_angle_rad / DEG
        insp.next_group()
        to_ready(deck, insp, TRAILER)
        insp.tilt()
        deck.step_until(lambda: insp.state is State.TILTED)
        insp.next_group()
        insp.submit_entries(OperatorEntries())
        summary = insp.result_summary()
        assert summary["verdict"] == verdict
        assert bool(summary["verdict_notes"]) is (verdict != analysed)
    finally:
        insp.close()


# --- the running share trend, standstill hysteresis, snap-through vs cargo shift, creep after the tilt --------
@pytest.mark.parametrize("seed", range(8))
def test_running_line_is_polyfit(seed: int) -> None:
    """The monitor's O(1) running least-squares line gives np.polyfit's line (degree 1) to 1e-9 relative, at every
    length, on a tilt's ramp of angles and on angles in random order."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 4000))
    if seed % 2:
        x = rng.uniform(-1.0, 7.5, n) * DEG
    else:
        x = np.cumsum(rng.uniform(0.0, 0.02, n)) * DEG + rng.normal(0, 0.002 * DEG, n)
    noise = rng.normal(0, float(rng.uniform(1e-4, 0.05)), n)
    y = float(rng.uniform(0.4, 0.6)) - float(rng.uniform(0.5, 5.0)) * x + noise
    line = RunningLine()
    for k in range(n):
        line.add(float(x[k]), float(y[k]))
        if k % 37 == 1 or k == n - 1:
            b, a = np.polyfit(x[: k + 1], y[: k + 1], 1)
            fit = line.fit()
            assert fit is not None
            assert fit[0] == pytest.approx(a, rel=1e-9) and fit[1] == pytest.approx(b, rel=1e-9), k
            assert line.span == pytest.approx(float(np.ptp(x[: k + 1])), rel=1e-12)
            assert share_trend(x[: k + 1], y[: k + 1]) == pytest.approx(fit, rel=1e-9)


def test_running_line_degenerate_and_lift_trend_equivalence() -> None:
    line = RunningLine()
    assert line.fit() is None and line.span == 0.0
    for _ in range(5):
        line.add(0.01, 0.4)
    assert line.fit() is None  # every angle equal: no line (as share_trend)
    # the lift-trend guard on the running fit decides exactly as on np.polyfit over the arrays
    rng = np.random.default_rng(5)
    angles = np.linspace(0, 4.0 * DEG, 400)
    shares = 0.5 - (0.4 / (3.2 * DEG)) * angles + rng.normal(0, 0.002, 400)
    line = RunningLine()
    for k in range(len(angles)):
        line.add(float(angles[k]), float(shares[k]))
        if k + 1 >= CFG.trend_min_points and line.span >= CFG.trend_min_span_rad:
            a = guard_lift_trend(angles[: k + 1], shares[: k + 1], float(angles[k]), CFG)
            b = lift_trend_trip(line.fit(), float(angles[k]), CFG)
            assert (a is None) == (b is None), k
            if a is not None and b is not None:
                assert a.cause is b.cause is TripCause.LIFT_PREDICTED


def test_standstill_hysteresis_ignores_flapping_near_the_threshold() -> None:
    """The motion test flickering (on and off every 0.1 s of data time, for 10 s) never ends a standstill; motion
    that holds for standstill_release_s does; ``pending`` is set while the motion test fails."""
    d = MotionDebounce(CFG.standstill_release_s)
    for k in range(1000):
        moving = (k // 10) % 2 == 0
        assert d.update(k * 0.01, moving) is False
        assert d.pending is moving
    t0 = 20.0
    assert d.update(t0, True) is False and d.pending
    assert d.update(t0 + CFG.standstill_release_s - 0.01, True) is False
    assert d.update(t0 + CFG.standstill_release_s, True) is True
    assert d.update(t0 + CFG.standstill_release_s + 0.01, False) is False and not d.pending


def test_ready_does_not_flap_on_a_flickering_motion_flag() -> None:
    """End to end on the scripted deck: the indicator's motion flag flickering (one frame in ten) with a stationary
    vehicle keeps READY (no 'vehicle moving' transition); the tilt waits while the flag is up; a vehicle that moves
    for real loses READY."""
    deck = FakeDeck(seed=17)
    insp = make_inspection(deck)
    emit = deck.emit
    flicker = {"on": False}

    def emit_flagged(raw: object) -> None:
        if isinstance(raw, LoadSample) and flicker["on"]:
            raw = replace(raw, motion=deck.samples_sent % 10 == 0)
        emit(raw)

    deck.emit = emit_flagged  # type: ignore[method-assign]
    try:
        insp.start("T1", "tractor-semitrailer", "op")
        to_ready(deck, insp, FRONT)
        insp.weigh()
        insp.next_group()
        to_ready(deck, insp, TRACTOR)
        flicker["on"] = True
        n_motion = 0
        for _ in range(600):
            deck.step()
            assert insp.state is State.READY
            if deck.samples_sent % 10 == 0:
                n_motion += 1
        assert n_motion > 0
        flicker["on"] = False
        deck.step(5)
        assert insp.guard_tilt_allowed() is None
        deck.front_shift = 0.0
        deck.noise_n = 5000.0  # the vehicle moves: the scale total varies far above the threshold
        deck.step(2)
        assert "not at standstill" in (insp.guard_tilt_allowed() or "")  # at once, before READY is lost
        deck.step_until(lambda: insp.state is State.SETTLING, limit=400)
    finally:
        insp.close()


def test_a_snap_through_near_lift_is_a_wheel_lift_not_a_cargo_shift() -> None:
    """A drop of the high-side share off its trend, in a vehicle whose trend reaches lift inside the deck's range
    (a soft-sprung body snapping over), is a wheel lift (HIGH_SIDE_LOAD, lower, verdict by the deck); the same
    drop on an ordinary vehicle, or a jump uphill, stays a cargo shift."""
    shift = Trip(TripCause.CARGO_SHIFT, "jump", 1.0)
    near = (0.5, -0.4 / (6.6 * DEG))  # the trend reaches min_high_share 0.10 at 6.6 deg
    far = (0.5, -0.4 / (20.0 * DEG))  # ... at 20 deg: an ordinary vehicle
    t = shift_or_lift(shift, 0.357, 0.297, 2.33 * DEG, near, CFG)
    assert t.cause is TripCause.HIGH_SIDE_LOAD and "6.60 deg" in t.detail and t.t_s == 1.0
    assert shift_or_lift(shift, 0.45, 0.40, 2.33 * DEG, far, CFG) is shift
    assert shift_or_lift(shift, 0.357, 0.417, 2.33 * DEG, near, CFG) is shift  # uphill: not a lift
    # no trend yet, but the share fell to within twice the guard: a lift
    assert shift_or_lift(shift, 0.30, 0.18, 0.5 * DEG, None, CFG).cause is TripCause.HIGH_SIDE_LOAD
    assert shift_or_lift(shift, 0.50, 0.45, 0.5 * DEG, None, CFG) is shift


def test_one_odd_frame_is_not_a_cargo_shift_and_a_snap_near_lift_ends_as_a_lift() -> None:
    """On the scripted deck, a vehicle whose trend reaches lift at 6.6 deg: one frame far off the share trend
    does not trip; a drop that holds does, as a wheel lift, and the tilt up to it is kept for the verdict."""
    deck = FakeDeck(seed=19)
    insp = make_inspection(deck)
    emit = deck.emit
    odd = {"at": -1}

    def emit_odd(raw: object) -> None:
        if isinstance(raw, LoadSample) and deck.samples_sent == odd["at"]:
            ld = raw.loads
            total = ld.high_front_n + ld.high_rear_n + ld.low_front_n + ld.low_rear_n
            raw = replace(raw, loads=PadLoads(total / 2, total / 2, 0.0, 0.0))  # all on the high side, one frame
        emit(raw)

    deck.emit = emit_odd  # type: ignore[method-assign]
    try:
        insp.start("SNAP", "tractor-semitrailer", "op")
        to_ready(deck, insp, FRONT)
        insp.weigh()
        insp.next_group()
        k = (0.5 - CFG.min_high_share) / math.tan(6.6 * DEG)
        to_ready(deck, insp, Group(140e3, k, TRACTOR.axles))
        insp.tilt()
        deck.step(150)  # 1.5 deg: the trend is established
        odd["at"] = deck.samples_sent + 2
        deck.step(20)
        assert insp.monitor.latched is None and insp.state is State.TILTING
        deck.share_shift = 0.06  # the body snaps over: the high side unloads and stays so
        deck.step_until(lambda: insp.monitor.latched is not None, limit=50)
        trip = insp.monitor.latched
        assert trip is not None and trip.cause is TripCause.HIGH_SIDE_LOAD, trip
        assert "wheel lifting" in trip.detail
        deck.step(800)
        assert abs(deck.angle) <= insp.config.home_tol_rad
        g = insp.recording().group("tractor_rear")
        assert g is not None and g.tilt is not None and set(g.tilt.direction) == {"up"}
    finally:
        insp.close()


def test_creep_after_the_tilt_is_caught_and_the_tilt_not_kept() -> None:
    """A creep that begins as the deck lowers the last part of the way is below the guard when the deck is level
    (8 mm: below the level check's 12 mm too): the creep guard watches on in TILTED, trips, and the tilt it spoilt
    is not kept (with the reason); the next group's drive-off is not a creep (the watch ends when the operator moves
    on). (32 mm there trips with the deck level: test_creep_phases.py, and the test below.)"""
    deck = FakeDeck(seed=23)
    insp = make_inspection(deck)
    try:
        _to_state(deck, insp, "lowering")
        deck.step_until(lambda: deck.angle < 0.3 * DEG)
        deck.front_shift = 0.001  # below the 0.01 guard and the 0.0015 of the level check
        deck.step_until(lambda: insp.state is State.TILTED)
        assert insp.monitor.latched is None
        assert insp.recording().group("tractor_rear").tilt is not None  # type: ignore[union-attr]
        for k in range(1, 20):  # the vehicle keeps rolling
            deck.front_shift = 0.001 + 0.001 * k
            deck.step(10)
        trip = insp.monitor.latched
        assert trip is not None and trip.cause is TripCause.CREEP and "after the tilt" in trip.detail
        assert insp.state is State.TRIPPED
        assert insp.recording().group("tractor_rear").tilt is None  # type: ignore[union-attr]
        texts = [e.text for e in insp.snapshot().events]
        assert any("tilt not kept" in x and "creep" in x for x in texts), texts[-5:]
        deck.front_shift = 0.0
        deck.step(200)
        insp.acknowledge_fault()
        deck.step_until(lambda: insp.state is State.READY)
        insp.tilt()
        deck.step_until(lambda: insp.state is State.TILTED)
        insp.next_group()
        deck.front_shift = 0.2  # the tractor drives off: not watched any more
        deck.step(50)
        assert insp.monitor.latched is None
    finally:
        insp.close()


# --- creep at a constant angle (the hold, the deck level): the moving-mean check within STILL_CREEP_FRACTION ------
class _StopPort:
    """A DeckPort stand-in that records the monitor's commands."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def stop_now(self) -> None:
        self.calls.append("stop")

    def lower(self, rate: float) -> None:
        self.calls.append("lower")

    def hold(self) -> None:
        self.calls.append("hold")

    def disable_drive(self) -> None:
        self.calls.append("disable")


def _feed(monitor: Any, angle_rad: float, fronts: np.ndarray, total_n: float = 100_000.0) -> None:
    from station.daq import StampedSample

    for k, f in enumerate(fronts):
        ld = PadLoads(0.3 * total_n * f, 0.3 * total_n * (1 - f), 0.7 * total_n * f, 0.7 * total_n * (1 - f))
        ld = PadLoads(
            *(x * math.cos(angle_rad) for x in (ld.high_front_n, ld.high_rear_n, ld.low_front_n, ld.low_rear_n))
        )
        t = k * 0.01
        st = DeckState(
            t_s=t,
            angle_rad=angle_rad,
            angle_t_s=t,
            jack_angle_rad=angle_rad,
            drive_t_s=t,
            loads=ld,
            loads_t_s=t,
            drive_state=DriveState.ENABLED,
        )
        monitor.on_sample(StampedSample(t, "loads", LoadSample(k, t, ld)), st)
        if monitor.latched is not None:
            return


@pytest.mark.parametrize(("where", "angle_deg"), [("hold", 4.0), ("level", 0.05)])
def test_creep_at_a_constant_angle_trips_on_the_moving_mean_not_on_noise(where: str, angle_deg: float) -> None:
    """Front-share noise of 0.0003 (three times the simulated cells') never trips; a drift of 12 mm (0.0015 of
    share on 8 m) from the hold's own reference, or from the tilt's reference with the deck level, trips, far below
    the tilt's 0.01."""
    from station.safety import STILL_CREEP_FRACTION, STILL_REF_N, SafetyMonitor

    rng = np.random.default_rng(3)
    step = STILL_CREEP_FRACTION * CFG.creep_front_share
    for drift, trips in ((0.0, False), (1.3 * step, True)):
        m = SafetyMonitor(_StopPort(), CFG)  # type: ignore[arg-type]
        m.arm_tilt(100_000.0, 0.5)
        if where == "hold":
            m.holding(True)
        noise = rng.normal(0.0, 0.0003, 600)
        ramp = np.where(np.arange(600) > STILL_REF_N + 40, np.linspace(0, drift, 600), 0.0)
        _feed(m, angle_deg * DEG, 0.5 + noise + ramp)
        trip = m.latched
        assert (trip is not None) == trips, (drift, trip)
        if trip is not None:
            assert trip.cause is TripCause.CREEP and ("held its angle" if where == "hold" else "level") in trip.detail
            assert m.port.calls[:2] == ["stop", "lower"]  # type: ignore[attr-defined]
