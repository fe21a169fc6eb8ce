"""Safety guards as pure functions, and every trip injected in every state where it can happen.

The injected trips run the real Inspection, Daq, SafetyMonitor and Sequencer against the scripted FakeDeck
of test_sequencer.py: each must stop the drive in the callback of the sample that shows the fault, react as
REACTIONS says, end in a safe state with the event logged, and stay latched until acknowledged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest

from model.recording import OperatorEntries
from model.units import DEG
from station.daq import DeckState
from station.errors import SafetyTrip, SequenceError
from station.inspection import KEEP_TILT_ON, Inspection
from station.ports import DriveState, PadLoads
from station.safety import (
    REACTIONS,
    Reaction,
    SafetyConfig,
    TripCause,
    guard_angle_disagree,
    guard_angle_limit,
    guard_cargo_shift,
    guard_creep,
    guard_heartbeats,
    guard_high_side,
    guard_lift_trend,
    is_standstill,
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
