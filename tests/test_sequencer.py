"""The inspection sequencer against a scripted fake DeckPort (real Inspection, Daq, SafetyMonitor, Sequencer).

FakeDeck is the other end of the port: a rigid vehicle on the scale, a jack drive that integrates the
commanded rate, an inclinometer, and samples delivered synchronously by ``step()`` so every test is
deterministic. test_safety.py reuses it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np
import pytest

from model.recording import AxleGeometry, OperatorEntries, Recording
from model.units import DEG
from model.verdict import Verdict
from station.errors import InputError, SequenceError
from station.inspection import Inspection, InspectionConfig
from station.ports import (
    AngleSample,
    DeckLimits,
    DeckPort,
    DeviceHealth,
    DriveSample,
    DriveState,
    InputEvent,
    LoadSample,
    PadLoads,
    SampleCallback,
    StripEvent,
)
from station.safety import SafetyConfig
from station.sequencer import TRANSITIONS, Event, Sequencer, State

DT_S = 0.01  # 100 Hz


@dataclass
class Group:
    weight_n: float
    cg_over_track: float  # Z / T of the rigid body seen by the scale
    axles: tuple[AxleGeometry, ...]


def axle(track_m: float = 1.8, spacing_m: float | None = None) -> AxleGeometry:
    return AxleGeometry(track_m, 0.33, 2, (track_m - 0.33) / 2, spacing_m)


class FakeDeck:
    """A scripted deck behind the DeckPort protocol. Host time is ``self.t`` (s)."""

    def __init__(self, seed: int = 1, start_angle_rad: float = 0.0):
        self.limits = DeckLimits(max_angle_rad=7.5 * DEG, max_rate_rad_s=1.0 * DEG, scale_length_m=3.0)
        self.t = 100.0
        self.angle = start_angle_rad
        self.rate = 0.0
        self.drive = DriveState.DISABLED
        self.callbacks: list[SampleCallback] = []
        self.commands: list[tuple[int, str, float | None]] = []  # (sample index, command, value)
        self.group: Group | None = None
        self.groups: list[tuple[str, tuple[AxleGeometry, ...]]] = []
        self.rng = np.random.default_rng(seed)
        self.noise_n = 20.0
        self.counter = 0
        self.samples_sent = 0
        self.silent: set[str] = set()
        self.incl_offset_rad = 0.0
        self.load_faults: tuple[str, ...] = ()
        self.share_shift = 0.0  # cargo shift: moves load to the low side
        self.front_shift = 0.0  # creep: moves load from the front to the rear cells
        self.total_factor = 1.0
        self.healthy = True
        self.unhealthy: set[str] = set()  # devices whose driver reports a lost heartbeat
        self.upper_limit = False  # the jacks' upper limit switch
        self.on_step: list[Callable[[], None]] = []  # called after every step (e.g. the watchdog ticker)

    # --- DeckPort ---------------------------------------------------------------------
    def subscribe(self, callback: SampleCallback) -> None:
        self.callbacks.append(callback)

    def _cmd(self, name: str, value: float | None = None) -> None:
        self.commands.append((self.samples_sent, name, value))

    def enable_drive(self) -> None:
        self._cmd("enable")
        if self.drive is not DriveState.FAULT:
            self.drive = DriveState.ENABLED

    def disable_drive(self) -> None:
        self._cmd("disable")
        self.rate = 0.0
        if self.drive is not DriveState.FAULT:
            self.drive = DriveState.DISABLED

    def command_tilt_rate(self, rate_rad_s: float) -> None:
        self._cmd("rate", rate_rad_s)
        if self.drive is DriveState.ENABLED:
            self.rate = rate_rad_s

    def stop_now(self) -> None:
        self._cmd("stop_now")
        self.rate = 0.0

    def hold(self) -> None:
        self._cmd("hold")
        self.rate = 0.0

    def lower(self, rate_rad_s: float) -> None:
        self._cmd("lower", rate_rad_s)
        if self.drive is DriveState.QUICK_STOP:
            self.drive = DriveState.ENABLED
        if self.drive is DriveState.ENABLED:
            self.rate = -abs(rate_rad_s)

    def decoded_groups(self) -> tuple[tuple[str, tuple[AxleGeometry, ...]], ...]:
        return tuple(self.groups)

    def reset_strip(self) -> None:
        self.groups.clear()

    def health(self) -> Mapping[str, DeviceHealth]:
        ok = {n: self.healthy and n not in self.unhealthy for n in ("drive", "inclinometer", "strip", "loadcells")}
        return {n: DeviceHealth(n, v, 0.0, 0, "" if v else "heartbeat lost") for n, v in ok.items()}

    def close(self) -> None:
        pass

    # --- scripting ----------------------------------------------------------------------
    def loads(self) -> PadLoads:
        g = self.group
        if g is None:
            return PadLoads(0.0, 0.0, 0.0, 0.0)
        c, s = math.cos(self.angle), math.sin(self.angle)
        w = g.weight_n * self.total_factor
        high = w * (0.5 * c - g.cg_over_track * s) - self.share_shift * w
        low = w * c - high
        f = 0.5 - self.front_shift
        return PadLoads(high * f, high * (1 - f), low * f, low * (1 - f))

    def drive_on(self, group: Group) -> None:
        names = ("front", "tractor_rear", "trailer", "second_trailer")
        self.groups.append((names[len(self.groups)], group.axles))
        self.group = group

    def drive_off(self) -> None:
        self.group = None

    def emit(self, raw: object) -> None:
        self.samples_sent += 1
        for cb in self.callbacks:
            cb(raw)  # type: ignore[arg-type]

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.t += DT_S
            self.angle += self.rate * DT_S
            if self.angle <= 0.0 and self.rate < 0:
                self.angle, self.rate = 0.0, 0.0
            self.counter = (self.counter + 1) % 65536
            if "drive" not in self.silent:
                lower = self.angle <= 1e-6
                self.emit(DriveSample(None, self.t, self.drive, self.angle, self.rate, lower, self.upper_limit))
            if "angle" not in self.silent:
                self.emit(AngleSample(None, self.t, self.angle + self.incl_offset_rad))
            if "loads" not in self.silent:
                ld = self.loads()
                noisy = PadLoads(*(x + float(self.rng.normal(0, self.noise_n)) for x in _cells(ld)))
                self.emit(LoadSample(self.counter, self.t, noisy, False, self.load_faults))
            for f in self.on_step:
                f()

    def press_estop(self, active: bool = True) -> None:
        self.emit(InputEvent(None, self.t, "estop", active))

    def strip(self, closed: frozenset[int]) -> None:
        self.emit(StripEvent(None, self.t, closed))

    def step_until(self, pred, limit: int = 20000) -> None:  # type: ignore[no-untyped-def]
        for _ in range(limit):
            if pred():
                return
            self.step()
        raise AssertionError("condition not reached")

    def names(self) -> list[str]:
        return [c[1] for c in self.commands]


def _cells(ld: PadLoads) -> tuple[float, float, float, float]:
    return (ld.high_front_n, ld.high_rear_n, ld.low_front_n, ld.low_rear_n)


FRONT = Group(55e3, 0.55, (axle(2.05),))
TRACTOR = Group(140e3, 0.70, (axle(1.83), axle(1.83, 1.30)))
TRAILER = Group(150e3, 0.90, (axle(1.83, 9.0), axle(1.83, 1.25)))
FAST = InspectionConfig(tilt_angle_rad=3.0 * DEG, tilt_rate_rad_s=1.0 * DEG, hold_s=0.5, lower_rate_rad_s=1.0 * DEG)


class AnalysisDouble:
    """Stands in for model.analysis in sequencing tests: records the recording it was given."""

    def __init__(self) -> None:
        self.recordings: list[Recording] = []

    def __call__(self, rec: Recording) -> object:
        self.recordings.append(rec)
        return {"verdict": "PASS", "groups": len(rec.groups)}


@pytest.fixture
def deck() -> FakeDeck:
    return FakeDeck()


def make_inspection(deck: FakeDeck, cfg: InspectionConfig = FAST, **kw: object) -> Inspection:
    insp = Inspection(deck, cfg, clock=lambda: deck.t, **kw)  # type: ignore[arg-type]
    insp.open(watchdog_hz=0)
    deck.step(5)
    return insp


@pytest.fixture
def insp(deck: FakeDeck):  # type: ignore[no-untyped-def]
    i = make_inspection(deck)
    yield i
    i.close()


def to_ready(deck: FakeDeck, insp: Inspection, group: Group) -> None:
    deck.drive_off()
    deck.step(5)
    deck.drive_on(group)
    deck.step_until(lambda: insp.state is State.READY)


def to_tractor_ready(deck: FakeDeck, insp: Inspection) -> None:
    """Start, weigh the front axle, and bring the tractor's rear group to standstill on the scale."""
    insp.start("A1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)


def tilt_group(deck: FakeDeck, insp: Inspection) -> None:
    insp.tilt()
    assert insp.state is State.TILTING
    deck.step_until(lambda: insp.state is State.TILTED)


# --- the table itself -------------------------------------------------------------------------
def test_every_state_is_reachable_from_idle() -> None:
    seen, todo = {State.IDLE}, [State.IDLE]
    while todo:
        s = todo.pop()
        for t in TRANSITIONS:
            if t.source is s and t.target not in seen:
                seen.add(t.target)
                todo.append(t.target)
    assert seen == set(State)


def test_every_state_where_the_deck_can_move_has_a_trip_exit() -> None:
    moving = {State.TILTING, State.HOLDING, State.LOWERING, State.ABORTING, State.RECOVERY_LOWERING}
    with_trip = {t.source for t in TRANSITIONS if t.event is Event.TRIP and t.target is State.TRIPPED}
    assert moving <= with_trip


def test_candidates_after_an_unguarded_transition_are_unreachable_never() -> None:
    # An unguarded candidate must be the last for its (state, event): later ones could never be taken.
    keys: dict[tuple[State, Event], list[str | None]] = {}
    for t in TRANSITIONS:
        keys.setdefault((t.source, t.event), []).append(t.guard)
    for key, guards in keys.items():
        assert None not in guards[:-1], key


def test_a_context_missing_a_named_guard_or_action_is_refused() -> None:
    class Empty:
        pass

    with pytest.raises(TypeError, match="guard_may_start"):
        Sequencer(Empty())


# --- the procedure ----------------------------------------------------------------------------
def test_full_inspection_walks_the_report_procedure(deck: FakeDeck) -> None:
    analysis = AnalysisDouble()
    insp = make_inspection(deck, analyse=analysis)
    insp.start("ABC-123", "tractor-semitrailer", "op1")
    assert insp.state is State.APPROACH
    deck.drive_on(FRONT)
    deck.step_until(lambda: insp.state is State.SETTLING)
    assert insp.snapshot().instruction == "Front axle on the scale: stop the vehicle"
    deck.step_until(lambda: insp.state is State.READY)
    with pytest.raises(SequenceError, match="front axle is weighed, not tilted"):
        insp.tilt()
    insp.weigh()
    assert insp.state is State.WEIGHED
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    tilt_group(deck, insp)
    insp.next_group()
    to_ready(deck, insp, TRAILER)
    tilt_group(deck, insp)
    insp.next_group()
    assert insp.state is State.ENTRIES
    insp.submit_entries(OperatorEntries(tyres={"tractor_rear": "11R22.5"}, front_axle_capacity_kg=5400))
    assert insp.state is State.DONE

    rec = analysis.recordings[0]
    assert [g.name for g in rec.groups] == ["front", "tractor_rear", "trailer"]
    for g, truth in zip(rec.groups, (FRONT, TRACTOR, TRAILER), strict=True):
        assert g.load_n == pytest.approx(truth.weight_n, rel=0.005)
        assert g.axles == truth.axles
    tilt = rec.group("trailer").tilt  # type: ignore[union-attr]
    assert tilt is not None and set(tilt.direction) == {"up", "hold", "down"}
    assert max(tilt.theta_deg) == pytest.approx(3.0, abs=0.05)
    # the up pass is monotone in angle and the high side unloads as the deck rises
    up = [i for i, d in enumerate(tilt.direction) if d == "up"]
    assert tilt.high_n[up[-1]] < tilt.high_n[up[0]]
    # every transition was logged with a cause
    hist = insp.seq.history
    assert [h.target for h in hist][:4] == [State.APPROACH, State.SETTLING, State.READY, State.WEIGHED]
    assert all(h.cause for h in hist)
    # drive commands of a tilt: enable, raise, hold at the target, lower, stop and disable at level
    names = deck.names()
    i = names.index("rate")
    assert names[i - 1 : i + 5] == ["enable", "rate", "hold", "enable", "lower", "hold"]
    assert names[i + 5] == "disable"
    assert insp.verdict is Verdict.PASS  # the analysis's verdict, as the one enum


def test_tilt_refused_until_standstill_and_level(deck: FakeDeck, insp: Inspection) -> None:
    insp.start("X1", "tractor-semitrailer", "op")
    deck.drive_on(FRONT)
    deck.step_until(lambda: insp.state is State.READY)
    insp.weigh()
    insp.next_group()
    deck.drive_off()
    deck.step(5)
    deck.drive_on(TRACTOR)
    deck.step_until(lambda: insp.state is State.SETTLING)
    with pytest.raises(SequenceError):
        insp.tilt()
    deck.step_until(lambda: insp.state is State.READY)
    deck.noise_n = 2000.0  # the vehicle rocks: standstill lost
    deck.step_until(lambda: insp.state is State.SETTLING)
    view = insp.snapshot()
    tilt = next(a for a in view.actions if a.name == "tilt")
    assert not tilt.enabled and "not possible while settling" in tilt.reason
    deck.noise_n = 20.0
    deck.step_until(lambda: insp.state is State.READY)
    deck.incl_offset_rad = 1.0 * DEG  # deck reads tilted
    deck.step(2)
    with pytest.raises(SequenceError, match="the deck is not level"):
        insp.tilt()


def test_group_that_does_not_fit_the_scale_is_skipped_and_not_assessed(deck: FakeDeck) -> None:
    analysis = AnalysisDouble()
    insp = make_inspection(deck, analyse=analysis)
    insp.start("LONG1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    spread = Group(140e3, 0.7, (axle(1.83), axle(1.83, 1.4), axle(1.83, 1.6)))  # 3.0 m on a 3.0 m scale
    to_ready(deck, insp, spread)
    with pytest.raises(SequenceError, match="does not fit the scale"):
        insp.tilt()
    with pytest.raises(InputError):
        insp.skip_group(" ")
    insp.skip_group("group does not fit the scale")
    to_ready(deck, insp, TRAILER)
    tilt_group(deck, insp)
    insp.next_group()
    insp.submit_entries(OperatorEntries())
    assert insp.state is State.DONE
    assert insp.verdict is Verdict.NOT_ASSESSED
    assert any("does not fit" in r for r in insp.not_assessed)
    assert analysis.recordings == []  # not analysed, but measured
    rec = insp.recording()
    assert rec.group("tractor_rear").skipped_reason == "group does not fit the scale"  # type: ignore[union-attr]
    assert rec.group("trailer").tilt is not None  # type: ignore[union-attr]


def test_extra_axles_mean_an_unexpected_number_of_groups(deck: FakeDeck) -> None:
    insp = make_inspection(deck, analyse=AnalysisDouble())
    insp.start("BTRAIN", "b-train", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    for g in (TRACTOR, TRAILER):
        to_ready(deck, insp, g)
        tilt_group(deck, insp)
        insp.next_group() if g is TRACTOR else None
    deck.groups.append(("second_trailer", TRAILER.axles))  # a second trailer crosses the strip
    insp.next_group()
    insp.submit_entries(OperatorEntries())
    assert insp.verdict is Verdict.NOT_ASSESSED
    assert any("unexpected number of axle groups" in r for r in insp.not_assessed)


def test_repeat_tilt_replaces_the_samples(deck: FakeDeck, insp: Inspection) -> None:
    insp.start("R1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    tilt_group(deck, insp)
    first = insp.recording().group("tractor_rear").tilt  # type: ignore[union-attr]
    deck.step_until(lambda: insp.guard_tilt_allowed() is None)
    insp.repeat_tilt()
    deck.step_until(lambda: insp.state is State.TILTED)
    second = insp.recording().group("tractor_rear").tilt  # type: ignore[union-attr]
    assert first is not None and second is not None
    assert second.t_s[0] > first.t_s[-1]


def test_operator_lower_during_tilt_ends_the_tilt_early(deck: FakeDeck, insp: Inspection) -> None:
    insp.start("L1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    insp.tilt()
    deck.step(100)  # 1 deg
    insp.lower()
    assert insp.state is State.LOWERING
    deck.step_until(lambda: insp.state is State.TILTED)
    tilt = insp.recording().group("tractor_rear").tilt  # type: ignore[union-attr]
    assert tilt is not None and max(tilt.theta_deg) < 1.5 and "hold" not in tilt.direction


def test_abort_during_tilt_lowers_first_and_records_the_reason(deck: FakeDeck, insp: Inspection) -> None:
    to_tractor_ready(deck, insp)
    insp.tilt()
    deck.step(80)
    insp.abort("driver asked to stop")
    assert insp.state is State.ABORTING
    assert deck.rate < 0
    deck.step_until(lambda: insp.state is State.ABORTED)
    assert abs(deck.angle) <= insp.config.home_tol_rad
    assert "driver asked to stop" in insp.snapshot().instruction
    assert any("abort" in e.text for e in insp.snapshot().events)


def test_start_up_on_a_tilted_deck_asks_before_lowering() -> None:
    deck = FakeDeck(start_angle_rad=2.0 * DEG)
    insp = make_inspection(deck)
    assert insp.state is State.RECOVERY
    assert "lower" not in deck.names()  # nothing moves before the operator confirms
    with pytest.raises(SequenceError):
        insp.start("X", "c", "op")
    insp.confirm_lowering()
    assert deck.rate < 0
    deck.step_until(lambda: insp.state is State.IDLE)
    assert deck.names()[-2:] == ["hold", "disable"]
    insp.start("X", "c", "op")
    assert insp.state is State.APPROACH


def test_start_needs_an_identification(insp: Inspection) -> None:
    with pytest.raises(InputError, match="vehicle id is empty"):
        insp.start("", "tractor-semitrailer", "op")
    assert insp.state is State.IDLE


def test_config_above_the_deck_limit_is_refused(deck: FakeDeck) -> None:
    with pytest.raises(InputError, match="above the deck's limit"):
        Inspection(deck, replace(FAST, tilt_angle_rad=8.0 * DEG))
    deck.limits = replace(deck.limits, max_angle_rad=5.0 * DEG)
    with pytest.raises(InputError):
        Inspection(deck, replace(FAST, tilt_angle_rad=6.0 * DEG))


def test_snapshot_lists_disabled_actions_with_reasons(deck: FakeDeck, insp: Inspection) -> None:
    view = insp.snapshot()
    assert view.step == "Identify"
    acts = {a.name: a for a in view.actions}
    assert acts["estop"].enabled
    assert not acts["weigh"].enabled and acts["weigh"].reason
    assert isinstance(deck, DeckPort)
    assert view.loads.total_n == pytest.approx(0.0, abs=200)


def test_safety_config_rejects_an_angle_above_the_hard_limit() -> None:
    with pytest.raises(ValueError, match="7.5"):
        SafetyConfig(max_angle_rad=8.0 * DEG)


@pytest.mark.parametrize("where", ["weighed", "tilted"])
def test_standstill_is_watched_after_the_weighing_and_the_tilt(deck: FakeDeck, insp: Inspection, where: str) -> None:
    """WEIGHED and TILTED have no step back to SETTLING, but the next tilt needs a standstill now: a vehicle that
    moves there loses it (logged), the tilt is refused, and it is regained once the vehicle stands again."""
    insp.start("T1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    if where == "weighed":
        insp.weigh()
    else:
        tilt_group(deck, insp)
        insp.monitor.disarm_tilt()  # (the creep guard after the tilt is test_safety's; here only the standstill)
    state = insp.state
    deck.step(120)
    assert insp.guard_tilt_allowed() is None
    deck.noise_n = 5000.0  # the vehicle moves on the scale
    deck.step(2)
    assert "not at standstill" in (insp.guard_tilt_allowed() or "")  # refused at once
    deck.step(200)
    assert insp.state is state
    assert any("vehicle moves on the scale" in e.text for e in insp.snapshot().events)
    with pytest.raises(SequenceError, match="not at standstill"):
        insp.repeat_tilt() if where == "tilted" else insp.tilt()
    deck.noise_n = 20.0  # it stands again
    deck.step(150)
    assert insp.guard_tilt_allowed() is None


def test_a_step_of_the_load_at_rest_still_ends_the_standstill(deck: FakeDeck, insp: Inspection) -> None:
    """The hysteresis (standstill_release_s, shorter than the standstill window) does not swallow a step of the
    load at rest (a shift while weighing): the motion test fails for one window, READY is lost and it is logged."""
    insp.start("T1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    deck.step(50)
    deck.share_shift = 0.05  # the load steps sideways and stays
    deck.step_until(lambda: insp.state is State.SETTLING, limit=150)
    assert any("vehicle moving" in e.text for e in insp.snapshot().events)
    deck.step_until(lambda: insp.state is State.READY, limit=400)


@pytest.mark.parametrize("where", ["ready", "weighed"])
def test_a_creep_too_slow_for_the_motion_tests_ends_the_standstill(
    deck: FakeDeck, insp: Inspection, where: str
) -> None:
    """A vehicle rolling slowly along the pads (the front share moving 0.006 per s: the window's spread stays
    below every motion threshold) has moved away from where it stopped: the standstill ends all the same."""
    insp.start("T1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    if where == "weighed":
        insp.weigh()
    deck.step(50)

    def lost() -> bool:
        if where == "ready":
            return insp.state is State.SETTLING
        return any("vehicle moves on the scale" in e.text for e in insp.snapshot().events)

    k = 0
    while not lost():
        k += 1
        assert k < 1000, "the creep was not seen"
        deck.front_shift = 0.00006 * k
        deck.step()
    assert deck.front_shift < insp.config.safety.creep_front_share  # before the tilt's own creep guard would
    assert "not at standstill" in (insp.guard_tilt_allowed() or "")
