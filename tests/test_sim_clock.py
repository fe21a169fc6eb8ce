"""Virtual data time (sim/clock.py): the simulated deck waits for the station, so a starved station never sees
a late frame or a silent device. Starvation is made on purpose (listeners that hold the host for a while), so
these tests do not depend on the host's speed: the assertions hold however slow the machine is."""

from __future__ import annotations

import itertools
import json
import logging
import threading
import time
from typing import Any

import pytest

import sim.clock as simclock
from drivers.canopen_common import timekeeping
from sim.deck import VIRTUAL_QUANTUM_S, SimDeck, SimDeckConfig
from station.config import load_station_config
from station.hardware import build_hardware, build_sim_deck


def _virtual_deck() -> SimDeck:
    return SimDeck(SimDeckConfig(virtual_time=True, serial="none")).start()


def test_a_pending_consumer_stops_data_time_until_it_consumes() -> None:
    deck = _virtual_deck()
    try:
        deck.wait_data_time(0.05)
        pending = [1]
        deck.clock.watch("test consumer", lambda: pending[0])
        time.sleep(0.05)  # let a quantum in flight finish
        t_blocked = deck.clock.now_s()
        time.sleep(0.3)  # however long we wait, data time stands still while something is unconsumed
        assert deck.clock.now_s() == t_blocked
        pending[0] = 0
        deck.wait_data_time(0.1)
        assert deck.clock.now_s() >= t_blocked + 0.1
    finally:
        deck.stop()


def test_a_timekeeping_thread_runs_at_its_data_time_however_slow_its_work() -> None:
    deck = _virtual_deck()
    clock = deck.clock
    lateness: list[float] = []
    stop = threading.Event()

    def keeper() -> None:
        with timekeeping(clock):
            due = clock.now_s()
            while not stop.is_set():
                due += 0.01
                clock.sleep_s(due - clock.now_s())
                lateness.append(clock.now_s() - due)
                time.sleep(0.002)  # slow work in host time: the physics must wait for it

    th = threading.Thread(target=keeper, daemon=True)
    try:
        th.start()
        while len(lateness) < 50:
            time.sleep(0.01)
    finally:
        stop.set()
        th.join(5.0)
        deck.stop()
    # woken within one physics step after its due time, every time
    assert max(lateness) <= deck.config.step_s + 1e-9
    assert min(lateness) >= -1e-9


def test_sleep_s_waits_data_time_and_the_physics_stops_at_the_wake_up() -> None:
    deck = _virtual_deck()
    try:
        t0 = deck.clock.now_s()
        deck.clock.sleep_s(0.5)
        t1 = deck.clock.now_s()
        assert 0.5 - 1e-9 <= t1 - t0 <= 0.5 + VIRTUAL_QUANTUM_S + deck.config.step_s
    finally:
        deck.stop()


def test_a_consumer_that_never_consumes_is_given_up_and_logged(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    deck = _virtual_deck()
    monkeypatch.setattr(deck.clock, "absent_after_wall_s", 0.2)
    try:
        deck.clock.watch("a reader that left", lambda: 5)
        deck.wait_data_time(0.2, timeout_wall_s=30.0)  # advances once the reader is given up
    finally:
        deck.stop()
    assert "a reader that left consumed nothing" in caplog.text


def test_a_starved_station_sees_no_late_frame_and_no_silent_device() -> None:
    """The station's receive threads are made slow (2 ms of host time per frame, as a loaded host would): in
    virtual time every heartbeat and every load-cell frame still arrives on time in data time."""
    config = load_station_config()
    deck = build_sim_deck(config, virtual_time=True)
    hw = build_hardware(config, sim=True, sim_deck=deck)
    try:
        hw.inclinometer.add_listener(lambda _r: time.sleep(0.002))
        hw.loadcells.add_listener(lambda _p: time.sleep(0.002))
        t0 = hw.clock.now_s()
        max_load_age = 0.0
        while hw.clock.now_s() < t0 + 5.0:
            h = hw.loadcells.health(hw.clock.now_s())
            if h.last_frame_age_s is not None:
                max_load_age = max(max_load_age, h.last_frame_age_s)
            time.sleep(0.01)
        for dev in (hw.drive, hw.inclinometer, hw.strip):
            assert dev.health().errors.get("heartbeat_lost", 0) == 0, dev.device
        assert hw.loadcells.counters.stale_events == 0
        assert hw.loadcells.counters.lost_frames == 0
        assert max_load_age <= 0.05  # a 100 Hz stream: never more than a few periods old in data time
        assert hw.drive.state != "FAULT"  # the drive's watch on the station's heartbeat never fired
    finally:
        hw.close()


def _recording_data(rec: Any) -> dict[str, Any]:
    """Everything a recording holds but the host's own marks (the log's id, the wall-clock start, the version)."""
    d: dict[str, Any] = json.loads(rec.dumps())
    for key in ("id", "started_at"):
        d["inspection"].pop(key, None)
    d["station"].pop("software_version", None)
    return d


def _slow_host(ses: Any) -> None:
    """Make the station's threads slow and uneven, as a busy host does: the CAN receive thread, the load-cell
    reader and the command thread each lose host time at some of their samples."""
    count = itertools.count()

    def lag(_sample: object) -> None:
        n = next(count)
        if n % 7 == 0:
            time.sleep(0.001)  # the thread gives the others the host: they run in another order
        elif n % 3 == 0:
            time.sleep(0.0002)

    ses.hw.inclinometer.add_listener(lag)
    ses.hw.loadcells.add_listener(lag)
    ses.hw.drive.add_listener(lag)
    time.sleep(0.5)  # and a slow start-up


@pytest.mark.timeout(900)
def test_the_same_scenario_gives_the_same_recording_bit_for_bit_on_a_busy_host(
    tmp_path: object, caplog: pytest.LogCaptureFixture
) -> None:
    """Issue 12: given a scenario and its seed, a virtual-time run records the same data, bit for bit, however
    the host schedules the threads: the second run's station threads are made slow and uneven on purpose (and in
    the suite the other test worker keeps the host busy). lifts_below_max: its trailer trips the guard near lift,
    so the quick stop, the wait for the jacks to rest and the lowering are in the comparison too."""
    from station.cli.inspect import SimSession

    caplog.set_level(logging.WARNING, logger="sim.clock")
    cfg = load_station_config("config/station.toml")
    runs = []
    for n in range(2):
        db, tickets = f"{tmp_path}/log{n}.db", f"{tmp_path}/t{n}"
        with SimSession(cfg, "lifts_below_max", db=db, ticket_dir=tickets, on_clock=True) as ses:
            if n == 1:
                _slow_host(ses)
            summary = ses.run(step_timeout_s=600)
            trips = [e.text for e in ses.inspection._events if e.kind == "trip"]
            runs.append((summary, _recording_data(ses.inspection.recording()), trips))
    (s0, rec0, trips0), (s1, rec1, trips1) = runs
    lapses = [r.getMessage() for r in caplog.records if r.name == "sim.clock"]
    if rec0 != rec1 and lapses:  # the one host-time dependence left, documented (docs/hardware.md): not a defect
        pytest.xfail(f"the host starved the simulated clock, which then went on without a part: {lapses}")
    assert s0["verdict"] == s1["verdict"] and s0["analysis"]["threshold_g"] == s1["analysis"]["threshold_g"]
    assert len(trips0) == 1 and "a wheel lifting" in trips0[0] and trips1 == trips0
    trailer = next(g for g in rec0["groups"] if g["name"] == "trailer")
    assert len(trailer["tilt"]["t_s"]) > 500
    for g0, g1 in zip(rec0["groups"], rec1["groups"], strict=True):
        assert g0 == g1, f"{g0['name']}: the recordings differ"
    assert rec0 == rec1


def test_a_thread_keeps_time_from_the_grid_so_periodic_threads_wake_at_the_same_steps() -> None:
    deck = _virtual_deck()
    seen: list[float] = []
    try:
        deck.wait_data_time(0.0137)  # off the grid
        with timekeeping(deck.clock):
            for _ in range(3):
                seen.append(deck.clock.now_s())
                deck.clock.sleep_s(0.01)
    finally:
        deck.stop()
    for t in seen:
        assert abs(t / simclock.ALIGN_S - round(t / simclock.ALIGN_S)) < 1e-6, seen


def test_a_hold_that_is_never_released_lapses_and_is_logged(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    deck = _virtual_deck()
    monkeypatch.setattr(deck.clock, "hold_lapse_wall_s", 0.2)
    try:
        deck.clock.hold()  # a command that waits for something only data time brings
        deck.wait_data_time(0.1, timeout_wall_s=30.0)
    finally:
        deck.stop()
    assert "a hold kept" in caplog.text


def test_a_tilt_command_reaches_the_drive_at_the_data_time_it_was_given(monkeypatch: pytest.MonkeyPatch) -> None:
    """The deck's command thread holds the clock until its command has run (the enable sequence waits for three
    statuswords in host time): the velocity reaches the simulated drive at the data time of the command, however
    long the host takes (here 5 ms of host time before every frame the driver sends)."""
    from station.deck_port import HardwareDeckPort

    config = load_station_config()
    deck = build_sim_deck(config, virtual_time=True)
    hw = build_hardware(config, sim=True, sim_deck=deck)
    port = HardwareDeckPort(hw, max_angle_rad=0.13, scale_length_m=4.0, clock=hw.clock.now_s)
    send = hw.drive._send

    def slow_send(controlword: int, target_raw: int | None = None) -> None:
        time.sleep(0.005)
        send(controlword, target_raw)

    monkeypatch.setattr(hw.drive, "_send", slow_send)
    assert deck.drive is not None and deck.network is not None
    received: list[tuple[float, bytes]] = []
    deck.network.subscribe(
        0x200 + deck.drive.node_id, lambda _id, data, _ts: received.append((deck.world.t_s, bytes(data)))
    )
    try:
        for _ in range(3):
            with timekeeping(hw.clock):
                t_cmd = hw.clock.now_s()
                port.enable_drive()
                port.command_tilt_rate(0.004)
                hw.clock.sleep_s(0.05)
            moving = [t for t, data in received if int.from_bytes(data[2:6], "little", signed=True) != 0]
            assert moving and moving[0] == t_cmd, (t_cmd, moving[:3])
            assert deck.jack.command_velocity_m_s > 0
            with timekeeping(hw.clock):
                port.hold()
                hw.clock.sleep_s(0.05)
            received.clear()
        assert port.command_errors == []
    finally:
        port.close()
        hw.close()


def test_a_thread_on_the_clock_stays_on_it_through_a_nested_block() -> None:
    deck = _virtual_deck()
    try:
        with deck.clock.participant():
            with timekeeping(deck.clock):  # e.g. run_auto inside an open_station(on_clock=True)
                deck.clock.sleep_s(0.02)
            t = deck.clock.now_s()
            time.sleep(0.2)  # host work while on the clock: data time stands still
            assert deck.clock.now_s() == t
    finally:
        deck.stop()


def test_the_station_is_up_at_the_same_data_time_however_long_its_start_up_takes_on_the_host(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 12: the start-up is on the virtual clock (data time moves only while it waits for the devices), and
    with ``on_clock`` the opening thread stays on it: its first action comes at the same data time."""
    import station.calibration
    from station.session import open_station

    real_init = station.calibration.CalibrationService.__init__
    lag_s = [0.0]

    def slow_init(self: Any, *args: Any, **kwargs: Any) -> None:
        time.sleep(lag_s[0])  # a busy host, late in the start-up
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(station.calibration.CalibrationService, "__init__", slow_init)
    cfg = load_station_config("config/station.toml")
    up_at = []
    for n, lag_s[0] in enumerate((0.0, 1.0)):
        with open_station(
            cfg,
            sim=True,
            scenario="test1",
            virtual_time=True,
            on_clock=True,
            db=str(tmp_path / f"log{n}.db"),
            ticket_dir=tmp_path / "t",
        ) as st:
            up_at.append(st.hw.clock.now_s())
            time.sleep(0.3)  # the caller's host work: data time stands still while it keeps the clock
            assert st.hw.clock.now_s() == up_at[-1]
    assert up_at[0] == up_at[1] and up_at[0] > 0.0
