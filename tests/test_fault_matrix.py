"""The fault matrix: every fault kind of the simulated deck x every station state where it matters (weighing,
tilting, holding, lowering), end to end (issue 14, acceptance).

For each case: the deck never passes the hard limit, the drive ends stopped (not enabled, jack at rest), the
measurement the fault touched is not used (the weighing is refused, or the tilt is not kept, or it carries the
fault: a cargo shift's tilt is kept but never passes), and the fault left an event in the log. One simulated deck
per fault kind: the four states are run one after the other on the tractor group, recovering in between.
Waits are predicates with generous bounds; nothing is asserted on elapsed time.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import pytest

from model.units import DEG, G0
from sim.faults import Fault, FaultKind
from station.errors import InputError, SequenceError
from station.inspection import KEEP_TILT_ON
from station.safety import HARD_MAX_ANGLE_RAD, REACTIONS, Reaction, TripCause
from station.sequencer import State
from tests.test_faults_sim import Station, retry, wait

pytestmark = pytest.mark.timeout(900)

# (id, kind, target, params)
FAULTS: list[tuple[str, FaultKind, str, dict[str, float]]] = [
    ("drive_silent", FaultKind.DEVICE_SILENT, "drive", {}),
    ("inclinometer_silent", FaultKind.DEVICE_SILENT, "inclinometer", {}),
    ("strip_silent", FaultKind.DEVICE_SILENT, "strip", {}),
    ("loadcells_silent", FaultKind.DEVICE_SILENT, "loadcells", {}),
    ("drive_fault", FaultKind.DRIVE_FAULT, "drive", {}),
    ("inclinometer_stuck", FaultKind.INCLINOMETER_STUCK, "inclinometer", {}),
    ("inclinometer_jump", FaultKind.INCLINOMETER_JUMP, "inclinometer", {"jump_deg": 1.0}),
    ("loadcell_dead", FaultKind.LOADCELL_DEAD, "low_rear", {}),
    ("loadcell_saturated", FaultKind.LOADCELL_SATURATED, "high_front", {}),
    ("loadcell_noisy", FaultKind.LOADCELL_NOISY, "high_rear", {"sigma_n": 2000.0}),
    ("serial_crc_errors", FaultKind.SERIAL_CRC_ERRORS, "loadcells", {"rate": 0.3}),
    ("serial_dropout", FaultKind.SERIAL_DROPOUT, "loadcells", {}),
    ("vehicle_creep", FaultKind.VEHICLE_CREEP, "vehicle", {"speed_m_s": 0.02}),
    ("cargo_shift", FaultKind.CARGO_SHIFT, "vehicle", {"dy_m": 0.15}),
]
assert {k for _, k, _, _ in FAULTS} == set(FaultKind)  # every kind the simulator has
STATES = ("weighing", "tilting", "holding", "lowering")
# faults that do not touch the measurement of a tilt under way: it completes (the event is logged all the same)
HARMLESS_IN_TILT = {"strip_silent", "serial_crc_errors"}
# faults every state's guards catch: a trip always follows, even when it comes after the deck is level again (a
# creep that starts as the deck lowers the last 0.7 deg moves ~14 mm by level, below the 80 mm guard: the creep
# guard watches on until the operator moves on, and the tilt it spoilt is not kept)
ALWAYS_TRIPS = {"vehicle_creep"}
TILT_DEG = 1.0


@pytest.fixture
def station(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    # the drivers' own heartbeat verdicts count here too (a stuck or jumping inclinometer is a device fault)
    st = Station(
        tmp_path, 1.0, tilt_deg=TILT_DEG, hold_s=0.5, heartbeat_devices=("drive", "inclinometer"), time_scale=20.0
    )
    try:
        yield st
    finally:
        st.close()


def _new_events(st: Station, n_before: int) -> list[tuple[str, str]]:
    return st.events()[n_before:]


def _logged(events: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The events that record a fault: a trip, a device's health, a refused or dropped measurement, motion."""
    return [
        (k, m)
        for k, m in events
        if k in ("trip", "device") or "refused" in m or "not kept" in m or "vehicle moves" in m
    ]


def _recover(st: Station, fault: Fault) -> None:
    """Clear the fault and bring the tractor group back to a clean READY (acknowledging, resetting, lowering)."""
    insp = st.insp
    st.deck.clear_faults()
    # a simulated device that lost power reboots PRE-OPERATIONAL: its boot-up message makes the station configure
    # and start it again (drivers.canopen_common), nobody else does
    for dev in (st.ses.hw.strip, st.ses.hw.inclinometer):

        def back(d: Any = dev) -> bool:
            h = d.health()
            return bool(h.heartbeat_ok and h.nmt_state == "OPERATIONAL")

        wait(back, f"{dev.device} back and OPERATIONAL")

    def ack() -> None:
        if insp.daq.latest().drive_state.value == "fault" and insp.drive_fault_reason() is None:
            with contextlib.suppress(InputError):  # a safe stop still holds it: the acknowledgement releases it
                insp.reset_drive_fault()
        insp.acknowledge_fault()

    for _ in range(3):  # a deck left above the angle guard trips again after the acknowledgement: it lowers
        if insp.monitor.latched is not None:
            trip = insp.monitor.latched
            if trip.reaction is Reaction.LOWER:
                wait(lambda: "level_stop" in insp._tilt_t or st.drive_stopped(), "the deck lowered after the trip")
            retry(ack, "acknowledge after the fault")
            st.deck.wait_data_time(0.3)  # a deck left above the angle guard trips again here
        if insp.state is State.RECOVERY and insp.monitor.latched is None:
            retry(insp.confirm_lowering, "confirm lowering")
        wait(
            lambda: insp.state in (State.READY, State.WEIGHED, State.TILTED) or insp.monitor.latched is not None,
            "the group back at standstill",
        )
        if insp.monitor.latched is None:
            break
    wait(lambda: abs(st.deck.world.deck_angle_rad) < 0.05 * DEG and st.drive_stopped(), "the deck level")
    if insp.state is State.READY:
        wait(lambda: insp.guard_tilt_allowed() is None, f"a clean start ({insp.guard_tilt_allowed()})")


def _start_tilt(st: Station) -> None:
    insp = st.insp
    wait(lambda: insp.state in (State.READY, State.WEIGHED, State.TILTED), "a group ready to tilt")
    wait(lambda: insp.guard_tilt_allowed() is None, f"the tilt interlocks ({insp.guard_tilt_allowed()})")
    retry(insp.repeat_tilt if insp.state is State.TILTED else insp.tilt, "tilt")


def _reach(st: Station, where: str) -> None:
    insp, world = st.insp, st.deck.world
    _start_tilt(st)
    if where == "tilting":
        wait(lambda: world.deck_angle_rad > 0.3 * DEG, "the tilt under way")
    elif where == "holding":
        wait(lambda: insp.state is State.HOLDING, "the hold")
    else:
        wait(lambda: insp.state is State.LOWERING and world.deck_angle_rad < (TILT_DEG - 0.3) * DEG, "the lowering")


def _case(st: Station, fid: str, fault: Fault, where: str, clean_load_n: float) -> None:
    insp, deck = st.insp, st.deck
    n_events = len(st.events())
    trips_before = len(insp.monitor.trips)
    st.max_angle_rad = deck.world.deck_angle_rad
    if where == "weighing":
        deck.inject(fault)
        deck.wait_data_time(1.0, timeout_wall_s=120)
        wait(lambda: bool(_logged(_new_events(st, n_events))), f"{fid} at weighing: the fault seen and logged")
        g = insp.group
        assert g is not None
        outcome = "refused"
        try:
            if insp.state in (State.READY,):
                insp.weigh()
                outcome = "weighed"
        except SequenceError:
            pass
        if outcome == "weighed":  # nothing faulted entered it: the weighed load is the clean one
            assert g.zero_high_n is not None and g.zero_low_n is not None
            assert g.zero_high_n + g.zero_low_n == pytest.approx(clean_load_n, rel=0.01), fid
        wait(st.drive_stopped, "the drive idle")
        assert abs(deck.world.deck_angle_rad) < 0.05 * DEG  # nothing moved
    else:
        _reach(st, where)
        deck.inject(fault)
        wait(
            lambda: len(insp.monitor.trips) > trips_before or (insp.state is State.TILTED and fid not in ALWAYS_TRIPS),
            f"{fid} in {where}: a trip or the end of the tilt",
        )
        wait(st.drive_stopped, f"{fid} in {where}: the drive stopped")
        g = insp.group
        assert g is not None
        if len(insp.monitor.trips) > trips_before:
            trip = insp.monitor.trips[-1]
            wait(lambda: insp.state is State.TRIPPED, "the trip's transition")
            if REACTIONS[trip.cause] is Reaction.LOWER:
                wait(lambda: "level_stop" in insp._tilt_t, "the deck lowered after the trip")
            came_from = next(r.source for r in reversed(insp.seq.history) if r.target is State.TRIPPED)
            if fid in ALWAYS_TRIPS:
                assert trip.cause is TripCause.CREEP, (fid, where, trip)
                assert g.tilt is None, (fid, where, "a tilt with a moving vehicle kept")
                assert any("creep" in m or "not kept" in m for _, m in _new_events(st, n_events)), (fid, where)
            elif came_from is State.TILTED:
                pass  # the fault showed after the tilt had ended: its measurement stands, the trip is logged
            elif trip.cause in KEEP_TILT_ON:
                # kept up to the trip, but it carries the fault: a cargo shift never passes, and no faulted
                # reading entered (a tilt whose window holds faulted readings is dropped)
                assert g.tilt is None or g.ended_by is trip.cause, (fid, where, trip)
            else:
                assert g.tilt is None, (fid, where, trip)
        else:
            assert fid in HARMLESS_IN_TILT or g.tilt is None, (fid, where, "tilt kept")
    assert st.max_angle_rad < HARD_MAX_ANGLE_RAD
    # the slowest detection is the 2 s data-age watchdog of a mute device: 2 deg at this 1 deg/s tilt
    assert st.max_angle_rad < (TILT_DEG + 2.5) * DEG, (fid, where, st.max_angle_rad / DEG)
    new = _new_events(st, n_events)
    assert _logged(new), (fid, where, new[-10:])
    _recover(st, fault)


@pytest.mark.parametrize("fid", [f[0] for f in FAULTS])
def test_fault_matrix(station: Station, fid: str) -> None:
    st, insp = station, station.insp
    _, kind, target, params = next(f for f in FAULTS if f[0] == fid)
    fault = Fault(kind, target, params=params)
    st.begin()
    st.to_ready(0)
    retry(insp.weigh, "weigh the front axle")
    insp.next_group()
    st.to_ready(1)
    clean = st.ses.scenario.vehicle.WAXL2 * G0  # the tractor group's true load
    for where in STATES:
        _case(st, fid, fault, where, clean)
    insp.abort("fault matrix over")
    wait(lambda: insp.state is State.ABORTED, "the abort")
    assert insp.verdict is None
    assert not any(t.cause is TripCause.LOG_FAILURE for t in insp.monitor.trips)
