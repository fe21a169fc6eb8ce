"""Virtual data time (sim/clock.py): the simulated deck waits for the station, so a starved station never sees
a late frame or a silent device. Starvation is made on purpose (listeners that hold the host for a while), so
these tests do not depend on the host's speed: the assertions hold however slow the machine is."""

from __future__ import annotations

import threading
import time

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
    monkeypatch.setattr(simclock, "ABSENT_AFTER_WALL_S", 0.2)
    deck = _virtual_deck()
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


def _tilt_columns(rec: object) -> dict[str, list[tuple[float, ...]]]:
    out: dict[str, list[tuple[float, ...]]] = {}
    for g in rec.groups:  # type: ignore[attr-defined]
        t = g.tilt
        if t is not None:
            cols = (t.t_s, t.theta_deg, t.high_front_n, t.high_rear_n, t.low_front_n, t.low_rear_n)
            out[g.name] = [tuple(float(v) for v in c) for c in cols]
    return out


# Not yet exact on a busy host: the deck's command thread releases the clock's hold when it takes a command, and
# sends its frames (the drive's enable sequence waits for each statusword in host time) at whatever data time the
# host lets it, so a tilt's start can move by one sample. Quiet runs and two runs side by side have matched.
@pytest.mark.xfail(reason="the command thread's frames are host-timed (station/deck_port.py)", strict=False)
@pytest.mark.timeout(900)
def test_the_same_scenario_gives_the_same_recording_bit_for_bit_on_a_busy_host(tmp_path: object) -> None:
    """Issue 12: given a scenario and its seed, a virtual-time run records the same samples, bit for bit, however
    the host schedules the threads (in the suite the other test worker keeps the host busy)."""
    from station.cli.inspect import SimSession

    cfg = load_station_config("config/station.toml")
    runs = []
    for n in range(2):
        with SimSession(cfg, "test2", db=f"{tmp_path}/log{n}.db", ticket_dir=f"{tmp_path}/t{n}") as ses:
            summary = ses.run(step_timeout_s=600)
            runs.append((summary["verdict"], _tilt_columns(ses.inspection.recording())))
    (v0, rec0), (v1, rec1) = runs
    assert v0 == v1
    assert set(rec0) == {"tractor_rear", "trailer"} and len(rec0["trailer"][0]) > 1000
    for name in rec0:
        for c0, c1 in zip(rec0[name], rec1[name], strict=True):
            assert c0 == c1, f"{name}: the recordings differ"
