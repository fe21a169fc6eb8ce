"""The simulated deck: jack limits, limit switches, inclinometer lag, faults from config, assembly."""

from __future__ import annotations

import math

import pytest

from drivers.kinematics import DeckGeometry, DeckKinematics
from sim.deck import SimDeck, SimDeckConfig
from sim.faults import FaultConfigError, FaultKind, FaultState, fault_from_mapping
from sim.jack import Jack, JackLimits
from sim.world import InclinometerMount, World

KIN = DeckKinematics(DeckGeometry())


def test_jack_respects_acceleration_and_rate_limits() -> None:
    jack = Jack(KIN, JackLimits(max_velocity_m_s=0.02, max_accel_m_s2=0.02))
    jack.command_velocity_m_s = 0.05  # beyond the rate limit
    prev = 0.0
    for _ in range(2000):
        jack.step(0.001)
        assert jack.velocity_m_s - prev <= 0.02 * 0.001 + 1e-12
        prev = jack.velocity_m_s
    assert jack.velocity_m_s == pytest.approx(0.02)


def test_jack_stops_at_the_upper_switch_and_reports_it() -> None:
    jack = Jack(KIN, JackLimits(upper_switch_m=0.15, upper_stop_m=0.2, max_accel_m_s2=10.0))
    jack.command_velocity_m_s = 0.02
    for _ in range(10_000):
        jack.step(0.001)
    assert jack.upper_switch and not jack.lower_switch
    assert 0.15 <= jack.position_m < 0.2 and jack.velocity_m_s == 0.0
    assert jack.angle_rad == pytest.approx(KIN.angle_from_stroke(jack.position_m))


def test_inclinometer_element_lags_first_order() -> None:
    jack = Jack(KIN, JackLimits())
    world = World(KIN, jack, FaultState(), mount=InclinometerMount(offset_rad=0.0, tau_s=0.05))
    jack.position_m = KIN.stroke_from_angle(math.radians(1.0))  # a step of the true angle
    world.step(0.001)
    for _ in range(49):
        world.step(0.001)
    # after one time constant the lag has covered 1 - 1/e of the step
    frac = world.inclinometer_element_rad / math.radians(1.0)
    assert frac == pytest.approx(1 - math.exp(-1), abs=0.02)


def test_faults_from_config() -> None:
    f = fault_from_mapping({"kind": "inclinometer_jump", "at_s": 3.0, "duration_s": 1.0, "jump_deg": 2.0})
    assert f.kind is FaultKind.INCLINOMETER_JUMP and f.target == "inclinometer" and f.param("jump_deg", 0) == 2.0
    state = FaultState([f])
    state.t_s = 3.5
    assert state.active(FaultKind.INCLINOMETER_JUMP) is f
    state.t_s = 4.5
    assert state.active(FaultKind.INCLINOMETER_JUMP) is None
    with pytest.raises(FaultConfigError, match="unknown fault"):
        fault_from_mapping({"kind": "gremlins"})
    with pytest.raises(FaultConfigError, match="not a device"):
        fault_from_mapping({"kind": "device_silent", "target": "toaster"})


def test_stepped_deck_emits_at_device_rates() -> None:
    deck = SimDeck(SimDeckConfig(serial="none"))
    deck.start(run=False)
    try:
        assert deck.network is not None and deck.drive is not None and deck.inclinometer is not None
        deck.drive.node.nmt._state = 5
        deck.inclinometer.node.nmt._state = 5
        deck.advance(0.505)
        c_incl, c_drive = deck.inclinometer.counter, deck.drive.counter
        deck.advance(1.0)  # (0.505, 1.505] holds 100 inclinometer and 50 drive sample times
        assert deck.world.t_s == pytest.approx(1.505)
        assert deck.inclinometer.counter - c_incl == 100  # 100 Hz
        assert deck.drive.counter - c_drive == 50  # 50 Hz
        t = deck.truth()
        assert t.lower_switch and t.deck_angle_rad == pytest.approx(0.0, abs=1e-9)
        assert t.pad_loads_n == (4000.0, 4000.0, 4000.0, 4000.0)
    finally:
        deck.stop()


def test_two_decks_do_not_share_a_bus() -> None:
    a, b = SimDeck(SimDeckConfig(serial="none")), SimDeck(SimDeckConfig(serial="none"))
    assert a.can_channel != b.can_channel


class _Vehicle:
    x_front_m = 0.0

    def __init__(self) -> None:
        self.creeps: list[float] = []

    def step(self, dt_s: float) -> None:
        pass

    def creep(self, speed_m_s: float) -> None:
        self.creeps.append(speed_m_s)


def test_creep_and_cargo_shift_faults_reach_the_vehicle_and_the_pad_model() -> None:
    from sim.faults import Fault

    vehicle = _Vehicle()
    state = FaultState()
    world = World(KIN, Jack(KIN, JackLimits()), state, vehicle=vehicle)
    shifts: list[object] = []
    world.cargo_shift_hook = shifts.append
    state.inject(Fault(FaultKind.VEHICLE_CREEP, "vehicle", 0.01, 0.01, {"speed_m_s": 0.05}))
    cargo = state.inject(Fault(FaultKind.CARGO_SHIFT, "vehicle", 0.005, None, {"dy_m": 0.2}))
    for _ in range(30):
        world.step(0.001)
    assert vehicle.creeps == [0.05, 0.0]  # on at 10 ms, off at 20 ms
    assert shifts == [cargo]


def test_loadcell_and_strip_faults_are_detected_end_to_end() -> None:
    from drivers.errors import HeartbeatLost
    from sim.faults import Fault
    from station.config import load_station_config
    from station.hardware import build_hardware

    hw = build_hardware(load_station_config(), sim=True, time_scale=2.0)
    try:
        deck = hw.sim
        lost: list[float] = []
        hw.strip.add_error_listener(lambda e: lost.append(deck.clock.now_s()) if isinstance(e, HeartbeatLost) else None)
        deck.wait_data_time(0.3)
        dead = deck.inject(Fault(FaultKind.LOADCELL_DEAD, "high_front"))
        silent = deck.inject(Fault(FaultKind.DEVICE_SILENT, "strip"))
        deck.wait_data_time(0.4)
        health = hw.loadcells.health()
        assert health.channel("high_front").fault and health.channel("low_rear").ok
        assert lost and silent.start_s is not None and lost[0] - silent.start_s <= 0.3
        assert dead.start_s is not None
        deck.clear_faults()
        deck.wait_data_time(1.5)
        assert hw.loadcells.health().channel("high_front").ok
        assert hw.strip.health().heartbeat_ok
    finally:
        hw.close()


def test_scenario_vehicle_crosses_the_strip_and_loads_the_pads_under_tilt() -> None:
    from sim.vehicle_motion import ScaleSection
    from station.config import load_station_config
    from station.hardware import build_hardware, build_sim_deck

    config = load_station_config()
    deck = build_sim_deck(config, time_scale=4.0, scenario="test1")
    hw = build_hardware(config, sim=True, sim_deck=deck)
    try:
        motion = deck.world.vehicle
        group = motion.layout.groups[-1]
        scale = ScaleSection(config.deck.scale_start_x_m, config.deck.scale_end_x_m)
        motion.drive_to(motion.front_position_for_group(group, scale), 2.0)
        for _ in range(100):
            if motion.arrived:
                break
            deck.wait_data_time(0.5)
        assert motion.arrived
        deck.wait_data_time(1.0)
        assert len(hw.strip.contacts) >= 4  # every tyre of the vehicle crossed the strip
        level = hw.loadcells.last
        assert level is not None and level.total_n > 4 * config.deck.pad_tare_high_n / 2 + 10_000
        hw.drive.enable()
        angle = math.radians(3.0)
        hw.drive.set_velocity(0.01)
        for _ in range(200):
            if deck.truth().deck_angle_rad >= angle:
                break
            deck.wait_data_time(0.1)
        hw.drive.stop()
        deck.wait_data_time(1.5)
        tilted = hw.loadcells.last
        assert tilted is not None and tilted.high_n < level.high_n and tilted.low_n > level.low_n
        incl = hw.inclinometer.angle_rad
        assert incl is not None and incl == pytest.approx(deck.truth().deck_angle_rad, abs=math.radians(0.1))
    finally:
        hw.close()
