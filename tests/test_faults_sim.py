"""Faults injected where they happen (the simulated deck), end to end through the real drivers, HardwareDeckPort,
Daq, SafetyMonitor, Inspection and the SQLite log: what the deck, the drive, the verdict and the log do.

One SimSession (scenario test1) per test; the tilt is short (3 deg at 0.5 deg/s). Nothing here depends on host
speed: every wait is a predicate with a generous bound, and the assertions are on the deck's truth (angles,
states), never on elapsed time.
"""

from __future__ import annotations

import math
import sqlite3
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from model.units import DEG
from sim.faults import Fault, FaultKind
from station.cli.inspect import SimSession, inspection_config_from
from station.config import load_station_config
from station.errors import SafetyTrip, SequenceError
from station.safety import HARD_MAX_ANGLE_RAD
from station.sequencer import State

ROOT = Path(__file__).resolve().parents[1]
TIME_SCALE = 10.0
TILT_DEG = 3.0
WAIT_S = 120.0  # wall seconds any one step may take on a busy 2-core machine
pytestmark = pytest.mark.timeout(600)


def quick_config(cfg: Any) -> Any:
    base = inspection_config_from(cfg)
    # the data-age watchdog allows 2 s (data time): a stall of a shared machine must not end a tilt early
    safety = replace(base.safety, heartbeat_devices=(), heartbeat_timeout_host_s=2.0)
    return replace(
        base,
        tilt_angle_rad=TILT_DEG * DEG,
        tilt_rate_rad_s=0.5 * DEG,
        lower_rate_rad_s=1.0 * DEG,
        hold_s=0.5,
        safety=safety,
    )


def wait(pred: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.01)


def retry(action: Callable[[], None], what: str, timeout_s: float = WAIT_S) -> None:
    end = time.monotonic() + timeout_s
    while True:
        try:
            action()
            return
        except (SequenceError, SafetyTrip) as exc:
            assert time.monotonic() < end, f"timed out: {what}: {exc}"
            time.sleep(0.05)


class Station:
    """One simulated station with its log; helpers to bring a group to a state and to read the truth."""

    def __init__(
        self,
        tmp: Path,
        tilt_rate_deg_s: float = 0.5,
        *,
        tilt_deg: float = TILT_DEG,
        hold_s: float = 0.5,
        heartbeat_devices: tuple[str, ...] = (),
        time_scale: float = TIME_SCALE,
        **session: Any,
    ):
        self.cfg = load_station_config(ROOT / "config" / "station.toml")
        self.db = tmp / "log.db"
        ic = quick_config(self.cfg)
        ic = replace(
            ic,
            tilt_rate_rad_s=tilt_rate_deg_s * DEG,
            tilt_angle_rad=tilt_deg * DEG,
            hold_s=hold_s,
            safety=replace(ic.safety, heartbeat_devices=heartbeat_devices),
        )
        self.ses = SimSession(
            self.cfg,
            "test1",
            db=str(self.db),
            ticket_dir=str(tmp / "tickets"),
            time_scale=time_scale,
            inspection_config=ic,
            **session,
        )
        self.insp = self.ses.inspection
        self.deck = self.ses.hw.sim
        self.max_angle_rad = -math.inf
        self._watch = True
        self._watcher = __import__("threading").Thread(target=self._track, daemon=True)
        self._watcher.start()

    def _track(self) -> None:
        while self._watch:
            self.max_angle_rad = max(self.max_angle_rad, self.deck.world.deck_angle_rad)
            time.sleep(0.002)

    def close(self) -> None:
        self._watch = False
        self._watcher.join(2)
        self.ses.close()

    # --- driving the inspection -------------------------------------------------------------------------------
    def begin(self) -> None:
        insp = self.insp
        wait(lambda: insp.started_up and insp.state is State.IDLE, "the deck at start-up")
        insp.start("SIM-FAULT", "general", "test")

    def to_ready(self, index: int) -> None:
        mover = self.ses.mover
        mover.drive_to_group(index)
        wait(mover.arrived, f"group {index} on the scale")
        wait(lambda: self.insp.state is State.READY, f"group {index} at standstill")

    def tilt(self) -> None:
        insp = self.insp
        wait(lambda: insp.guard_tilt_allowed() is None, f"the tilt interlocks ({insp.guard_tilt_allowed()})")
        retry(insp.tilt, "tilt")

    def finish_after_trip(self) -> None:
        """After the acknowledgement: lower the deck if it stayed up, then abort; no verdict is given."""
        insp = self.insp
        if insp.state is State.RECOVERY:
            retry(insp.confirm_lowering, "confirm lowering")
            wait(lambda: insp.state in (State.SETTLING, State.READY, State.IDLE), "the deck lowered")
        assert abs(self.deck.world.deck_angle_rad) < 0.2 * DEG
        if insp.state is not State.IDLE:
            insp.abort("fault test over")
            wait(lambda: insp.state is State.ABORTED, "the abort")
        assert insp.verdict is None

    def to_tilting_tractor(self) -> None:
        """Weigh the front axle, bring the tractor group on and start its tilt."""
        self.begin()
        self.to_ready(0)
        retry(self.insp.weigh, "weigh")
        self.insp.next_group()
        self.to_ready(1)
        self.tilt()

    def level_after_trip(self) -> None:
        insp = self.insp
        wait(lambda: "level_stop" in insp._tilt_t, "the deck lowered after the trip")
        assert abs(self.deck.world.deck_angle_rad) < 0.2 * DEG
        wait(self.drive_stopped, "the drive disabled on the level deck")

    def drive_state(self) -> str:
        return self.deck.drive.state.value

    def drive_stopped(self) -> bool:
        """The simulated drive's truth: the jack at rest, and the drive not enabled or holding at zero velocity."""
        jack = self.deck.jack
        holding = jack.command_velocity_m_s == 0.0
        return (self.drive_state() != "OPERATION ENABLED" or holding) and abs(jack.velocity_m_s) < 1e-9

    def events(self) -> list[tuple[str, str]]:
        self.ses.store.flush()
        con = sqlite3.connect(self.db, timeout=10)
        try:
            return [(k, m) for k, m in con.execute("select kind, message from events order by id")]
        finally:
            con.close()


@pytest.fixture
def station(tmp_path: Path) -> Iterator[Station]:
    st = Station(tmp_path)
    try:
        yield st
    finally:
        st.close()


def test_a_mute_drive_that_keeps_moving_is_stopped(station: Station) -> None:
    """The drive stops answering in mid-tilt (it still moves): the station stops its heartbeat, sends NMT stop
    and trips the safe-stop output; the drive stops well short of the hard limit, the event is logged and the
    group's tilt is not kept (no verdict from it)."""
    st, insp = station, station.insp
    st.begin()
    st.to_ready(0)
    retry(insp.weigh, "weigh")
    insp.next_group()
    st.to_ready(1)
    st.tilt()
    wait(lambda: st.deck.world.deck_angle_rad > 1.0 * DEG, "the tilt under way")
    muted_at = st.deck.world.deck_angle_rad
    st.deck.inject(Fault(FaultKind.DEVICE_SILENT, "drive"))
    wait(lambda: insp.monitor.latched is not None and insp.state is State.TRIPPED, "the trip")
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "drive heartbeat lost", trip
    assert "safe stop" in trip.detail and "NMT stop" in trip.detail, trip.detail
    wait(st.drive_stopped, "the mute drive to stop")
    # it stays stopped: nothing the mute drive does moves the deck any more (the jack is at rest: where it stands
    # now is the top; the watcher thread samples in host time and may have missed the last steps)
    top = max(st.max_angle_rad, st.deck.world.deck_angle_rad)
    st.deck.wait_data_time(2.0, timeout_wall_s=WAIT_S)
    assert st.drive_stopped() and st.deck.world.deck_angle_rad <= top + 1e-9
    assert st.max_angle_rad < HARD_MAX_ANGLE_RAD
    # 2 s of data-age timeout at 0.5 deg/s, plus the brake: well under 2 deg past the moment it fell silent
    assert st.max_angle_rad < muted_at + 2.0 * DEG, (st.max_angle_rad / DEG, muted_at / DEG)
    print(f"mute drive: silent at {muted_at / DEG:.2f} deg, stopped by {st.max_angle_rad / DEG:.2f} deg")
    assert st.drive_state() in ("FAULT", "FAULT REACTION ACTIVE")
    assert insp.state is State.TRIPPED
    trips = [m for k, m in st.events() if k == "trip"]
    assert any("drive heartbeat lost" in m and "safe stop" in m for m in trips), trips
    g = insp.group
    assert g is not None and g.tilt is None  # the interrupted tilt gives no verdict
    # the drive comes back: the acknowledgement releases the safe stop, then clears the trip
    st.deck.clear_faults(FaultKind.DEVICE_SILENT, "drive")
    retry(insp.acknowledge_fault, "acknowledge after the drive came back")
    assert insp.monitor.latched is None
    st.finish_after_trip()


@pytest.fixture
def slow_tilt(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Station]:
    """A slow tilt (0.1 deg/s) and a short lock bound, so a log failure lands in mid-tilt."""
    import station.log.db as logdb
    import station.log.writer as logwriter

    monkeypatch.setattr(logdb, "BUSY_TIMEOUT_MS", 200)
    monkeypatch.setattr(logwriter, "LOCK_RETRY_S", 0.5)
    st = Station(tmp_path, tilt_rate_deg_s=0.1)
    try:
        yield st
    finally:
        st.close()


def _assert_log_trip_withholds_the_verdict(st: Station, before_abort: Callable[[], None] = lambda: None) -> None:
    insp = st.insp
    wait(lambda: insp.state is State.TRIPPED, "the trip's transition")
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "the log cannot take samples", trip
    assert insp.state is State.TRIPPED
    st.level_after_trip()
    assert st.max_angle_rad < TILT_DEG * DEG  # stopped in mid-tilt
    g = insp.group
    assert g is not None and g.tilt is None  # nothing measured from samples the log does not hold
    with pytest.raises(SafetyTrip, match="log cannot take samples"):
        insp.acknowledge_fault()  # the log is still failed: the trip stays
    assert any(e.kind == "trip" and "log cannot take samples" in e.text for e in insp.snapshot().events)
    assert insp.daq.sink_not_ready() is not None  # and no new tilt may start
    before_abort()
    insp.abort("the log failed")
    assert insp.state is State.ABORTED and insp.verdict is None


def test_a_locked_database_mid_tilt_stops_the_tilt_and_withholds_the_verdict(slow_tilt: Station) -> None:
    st, insp = slow_tilt, slow_tilt.insp
    st.to_tilting_tractor()
    wait(lambda: st.deck.world.deck_angle_rad > 0.3 * DEG, "the tilt under way")
    other = sqlite3.connect(st.db, timeout=10, isolation_level=None)
    locked = True

    def unlock() -> None:
        nonlocal locked
        if locked:
            other.execute("ROLLBACK")
            other.close()
            locked = False

    try:
        other.execute("BEGIN IMMEDIATE")  # another process holds the write lock
        wait(lambda: insp.monitor.latched is not None, "the trip on the locked log")
        assert st.ses.writer.lock_retries > 0  # it was retried before it failed
        _assert_log_trip_withholds_the_verdict(st, before_abort=unlock)
    finally:
        unlock()
    # the lock is gone: the trip's event reaches the log (its writer retries a locked database)
    wait(lambda: any(k == "trip" and "log cannot take samples" in m for k, m in st.events()), "the trip event")


def test_a_full_disk_mid_tilt_stops_the_tilt_and_withholds_the_verdict(slow_tilt: Station) -> None:
    from sqlalchemy import event

    st, insp = slow_tilt, slow_tilt.insp
    st.to_tilting_tractor()
    wait(lambda: st.deck.world.deck_angle_rad > 0.3 * DEG, "the tilt under way")
    engine = st.ses.repo.engine
    with engine.connect() as conn:
        pages = int(conn.exec_driver_sql("PRAGMA page_count").scalar() or 0)

    def full(dbapi_conn: Any, record: Any, proxy: Any) -> None:  # every connection now sees a full disk
        dbapi_conn.execute(f"PRAGMA max_page_count = {pages + 1}")

    event.listen(engine, "checkout", full)
    wait(lambda: insp.monitor.latched is not None, "the trip on the full log")
    _assert_log_trip_withholds_the_verdict(st)
    assert "full" in insp.monitor.trips[0].detail


def test_a_tilt_is_refused_when_the_log_has_no_room(station: Station) -> None:
    from sqlalchemy import event

    st, insp = station, station.insp
    st.begin()
    st.to_ready(0)
    retry(insp.weigh, "weigh")
    insp.next_group()
    st.to_ready(1)
    engine = st.ses.repo.engine
    event.listen(engine, "checkout", lambda c, r, p: c.execute("PRAGMA max_page_count = 1"))
    why = insp.guard_tilt_allowed()
    assert why is not None and "size limit" in why, why
    with pytest.raises(SequenceError, match="size limit"):
        insp.tilt()
    assert insp.state is State.READY and abs(st.deck.world.deck_angle_rad) < 0.1 * DEG


def _weigh_refused(insp: Any, match: str) -> None:
    with pytest.raises(SequenceError, match=match):
        insp.weigh()


def test_a_transient_dead_channel_at_weighing_repeats_the_weighing(station: Station) -> None:
    """A cell goes dead (0 N, channel fault) as the front axle settles, long enough for standstill to come back
    with it dead: the weighing is refused while its window holds the faulted readings, and repeated once it reads
    clean, giving the true load (the old station averaged the dead channel in: 32,737 N for about 48,930 N)."""
    from model.units import G0

    st, insp = station, station.insp
    st.begin()
    st.to_ready(0)
    st.deck.inject(Fault(FaultKind.LOADCELL_DEAD, "low_rear", duration_s=6.0))
    wait(lambda: bool(insp.daq.window_faults(0.1)), "the dead channel in the data")
    # standstill comes back with the channel dead (a steady wrong total): the weighing must still be refused
    wait(lambda: insp.state is State.READY and bool(insp.daq.window_faults(1.0)), "standstill with the dead channel")
    _weigh_refused(insp, "faulted in the weighing window|reports a fault")
    assert insp.group is not None and insp.group.zero_high_n is None
    wait(lambda: st.deck.faults.active(FaultKind.LOADCELL_DEAD, "low_rear") is None, "the channel back")
    wait(lambda: insp.state is State.READY and not insp.daq.window_faults(1.0), "a clean window")
    retry(insp.weigh, "the repeated weighing")
    g = insp.group
    assert g is not None and g.zero_high_n is not None and g.zero_low_n is not None
    truth_n = st.ses.scenario.vehicle.WAXL1 * G0
    assert g.zero_high_n + g.zero_low_n == pytest.approx(truth_n, rel=0.005)
    insp.abort("fault test over")


def test_a_saturated_channel_is_never_weighed_and_the_group_is_not_assessed(station: Station) -> None:
    st, insp = station, station.insp
    st.begin()
    st.to_ready(0)
    retry(insp.weigh, "weigh the front axle")
    insp.next_group()
    st.deck.inject(Fault(FaultKind.LOADCELL_SATURATED, "high_front"))
    st.to_ready(1)  # the saturated channel reads a steady full scale: standstill comes
    _weigh_refused(insp, r"overload")
    why = insp.guard_tilt_allowed()
    assert why is not None and "high_front" in why and "overload" in why
    with pytest.raises(SequenceError):
        insp.tilt()
    assert abs(st.deck.world.deck_angle_rad) < 0.1 * DEG
    insp.skip_group("not weighed: " + why)
    wait(lambda: insp.state is State.APPROACH, "the next group")
    insp.skip_group("fault test: trailer not driven on")
    assert insp.state is State.ENTRIES
    insp.submit_entries(st.ses.scenario.entries)
    summary = insp.result_summary()
    assert summary["verdict"] == "NOT_ASSESSED"
    assert any("tractor rear group not measured" in r and "overload" in r for r in summary["not_assessed"])
    assert not any("overload" in str(g["load_n"]) for g in summary["groups"])
    tractor = next(g for g in summary["groups"] if g["name"] == "tractor_rear")
    assert tractor["load_n"] is None  # no load from a saturated channel entered the record


def _tilting(st: Station, above_deg: float = 0.5) -> None:
    st.to_tilting_tractor()
    wait(lambda: st.deck.world.deck_angle_rad > above_deg * DEG, "the tilt under way")


def test_creep_is_caught_within_a_short_travel(station: Station) -> None:
    """The vehicle creeps at 2 cm/s during the tilt: the creep guard trips after a few cm (it took 0.38 m)."""
    st, insp = station, station.insp
    _tilting(st)
    x0, t0 = st.deck.world.vehicle.x_front_m, st.deck.world.t_s
    st.deck.inject(Fault(FaultKind.VEHICLE_CREEP, "vehicle", params={"speed_m_s": 0.02}))
    wait(lambda: insp.monitor.latched is not None, "the creep trip")
    x1, t1 = st.deck.world.vehicle.x_front_m, st.deck.world.t_s
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "vehicle creep", trip
    travel = abs(x1 - x0)
    print(f"creep detected after {travel * 1000:.0f} mm, {t1 - t0:.2f} s of data time")  # docs/hardware.md
    assert travel < 0.15
    st.deck.clear_faults()
    st.level_after_trip()
    assert insp.group is not None and insp.group.tilt is None


def test_a_small_inclinometer_step_is_caught(station: Station) -> None:
    """A 0.15 deg step of the inclinometer output (below the driver's 0.2 deg jump check and the 0.4 deg
    disagreement guard) trips the step guard: the deck holds, the tilt is not kept."""
    st, insp = station, station.insp
    _tilting(st)
    st.deck.inject(Fault(FaultKind.INCLINOMETER_JUMP, "inclinometer", params={"jump_deg": 0.15}))
    wait(lambda: insp.monitor.latched is not None and insp.state is State.TRIPPED, "the step trip")
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "inclinometer and jack angle disagree", trip
    assert "stepped by +0.1" in trip.detail, trip.detail
    wait(st.drive_stopped, "the hold")
    assert insp.group is not None and insp.group.tilt is None
    assert any(k == "trip" and "stepped" in m for k, m in st.events())


def test_a_cargo_shift_moves_the_loads_and_trips(station: Station) -> None:
    """sim: the cargo_shift fault now moves load to the high side (the hook was never assigned); the station
    trips on it and its tilt, kept, can never pass."""
    st, insp = station, station.insp
    _tilting(st)
    before = st.deck.truth().pad_loads_n
    st.deck.inject(Fault(FaultKind.CARGO_SHIFT, "vehicle", params={"dy_m": 0.15}))
    wait(lambda: insp.monitor.latched is not None and insp.state is State.TRIPPED, "the cargo-shift trip")
    after = st.deck.truth().pad_loads_n
    assert after[0] + after[1] > before[0] + before[1] + 1000.0  # the high side gained load
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "cargo shift", trip
    st.deck.clear_faults()
    st.level_after_trip()
    g = insp.group
    assert g is not None and g.tilt is not None and g.ended_by is not None and g.ended_by.value == "cargo shift"


def test_a_dead_simulation_is_a_device_failure_the_station_sees(station: Station) -> None:
    """The physics thread dies mid-tilt (here: a bug in a step): the devices fall silent and the data clock runs
    on, so the watchdogs fire and the station trips, instead of freezing with every timer stopped."""
    st, insp = station, station.insp
    _tilting(st)
    world = st.deck.world

    def broken(dt_s: float) -> None:
        raise RuntimeError("simulated physics bug")

    world.step = broken  # type: ignore[method-assign]
    wait(lambda: st.deck.physics_error is not None, "the physics thread to die")
    wait(lambda: insp.monitor.latched is not None and insp.state is State.TRIPPED, "the station to see it")
    trip = insp.monitor.latched
    assert trip is not None and "heartbeat lost" in trip.cause.value, trip
    assert any(k == "trip" for k, _ in st.events())


def test_samples_the_log_cannot_take_at_the_end_give_no_verdict(tmp_path: Path) -> None:
    """Issue 14, item 3 end to end: the writer fails on the inspection's last samples (the flush before the
    analysis raises). The verdict is withheld, the ticket says NOT ASSESSED with the reason, the deck is level."""
    from station.log.db import LogError

    cfg = load_station_config("config/station.toml")
    with SimSession(cfg, "test2", db=f"{tmp_path}/log.db", ticket_dir=f"{tmp_path}/t") as ses:
        sink = ses.inspection.daq.sink

        def failing_flush() -> None:
            raise LogError("the raw-sample log failed: disk I/O error", "check the database")

        sink.flush = failing_flush  # type: ignore[method-assign]
        summary = ses.run(step_timeout_s=600)
        assert abs(ses.inspection.daq.latest().angle_rad) < 0.2 * DEG  # the deck stays where the tilts left it
    assert summary["verdict"] == "NOT_ASSESSED", summary["verdict"]
    reasons = " ".join(summary.get("not_assessed") or [])
    assert "lost samples" in reasons and "could not be written" in reasons, reasons
