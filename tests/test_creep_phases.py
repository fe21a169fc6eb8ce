"""Creep at a constant deck angle (issue 14, the creep guard): end to end on the simulated deck.

One simulated station (scenario test1, a 3 deg tilt at 0.5 deg/s, a 3 s hold, lowering at 1 deg/s), the tractor
group tilted three times: the vehicle creeps at 2 cm/s (1) from the middle of the hold, (2) for 0.7 s in the last
0.7 deg of the lowering, then stands still again, (3) from 2 deg on the way down. Each is caught by the
constant-angle creep checks (station.safety.STILL_CREEP_FRACTION: the hold, the way down against the way up at the
same angle, the deck level) well below the 80 mm the tilt's own threshold needs; the tilt is not kept.
The travel at detection is printed (docs/hardware.md, "Creep: what each phase detects"). No timing is asserted.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from model.units import DEG
from sim.faults import Fault, FaultKind
from station.sequencer import State
from tests.test_faults_sim import Station, retry, wait

# one worker runs the whole module (make test: --dist loadgroup): its tests share one station
pytestmark = [pytest.mark.timeout(600), pytest.mark.xdist_group("test_creep_phases")]
CREEP_M_S = 0.02


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    st = Station(tmp_path_factory.mktemp("creep"), hold_s=3.0)
    try:
        st.begin()
        st.to_ready(0)
        retry(st.insp.weigh, "weigh")
        st.insp.next_group()
        st.to_ready(1)
        yield st
    finally:
        st.close()


def _creep_trip(st: Station, duration_s: float | None) -> tuple[float, str]:
    """Inject the creep now; the travel (m) when the guard trips, and the trip's detail."""
    insp, world = st.insp, st.deck.world
    x0 = world.vehicle.x_front_m
    st.deck.inject(Fault(FaultKind.VEHICLE_CREEP, "vehicle", duration_s=duration_s, params={"speed_m_s": CREEP_M_S}))
    wait(lambda: insp.monitor.latched is not None, "the creep trip")
    travel = abs(world.vehicle.x_front_m - x0)
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "vehicle creep", trip
    st.deck.clear_faults()
    return travel, trip.detail


def _after_the_trip(st: Station) -> None:
    insp = st.insp
    st.level_after_trip()  # lowered to level, the drive stopped there
    g = insp.group
    assert g is not None and g.tilt is None  # the tilt is not kept
    retry(insp.acknowledge_fault, "acknowledge the creep")
    if insp.state is State.RECOVERY:
        retry(insp.confirm_lowering, "confirm lowering")
    wait(lambda: insp.state is State.READY, "standstill after the creep")


def test_creep_during_the_hold_is_caught_within_a_few_cm(station: Station) -> None:
    st, insp = station, station.insp
    st.tilt()
    wait(lambda: insp.state is State.HOLDING, "the hold")
    st.deck.wait_data_time(1.0, timeout_wall_s=120)  # the hold's own reference is taken in its first 0.35 s
    travel, detail = _creep_trip(st, None)
    print(f"creep during the hold detected after {travel * 1000:.0f} mm")  # docs/hardware.md
    assert "held its angle" in detail, detail
    assert travel < 0.03  # the tilt's own threshold needs 80 mm
    _after_the_trip(st)


def test_creep_in_the_last_part_of_the_lowering_is_caught_at_level(station: Station) -> None:
    """14 mm of creep (2 cm/s for 0.7 s), all of it in the last 0.7 deg of the lowering, then none: below the
    tilt's own threshold (the field probe found it below every guard), caught on the way down against the way
    up at the same angle, or once the deck is level (the load transfer is back where it started)."""
    st, insp = station, station.insp
    st.tilt()
    wait(lambda: insp.state is State.LOWERING and st.deck.world.deck_angle_rad < 0.7 * DEG, "the end of the lowering")
    travel, detail = _creep_trip(st, 0.7)
    print(f"creep in the last 0.7 deg of the lowering detected after {travel * 1000:.0f} mm ({detail})")
    assert "deck level" in detail or "on the way down" in detail, detail
    assert travel < 0.03
    _after_the_trip(st)


def test_creep_on_the_way_down_is_caught_before_the_deck_is_level(station: Station) -> None:
    """2 cm/s from 2 deg on the way down (lowering at 1 deg/s: 40 mm by level, below the tilt's own 80 mm; before
    the way-down check it was caught only at level): caught off level, against the loads of the way up at the same
    angle (the same load transfer), within a few cm."""
    st, insp = station, station.insp
    st.tilt()
    wait(lambda: insp.state is State.LOWERING and st.deck.world.deck_angle_rad < 2.0 * DEG, "the lowering under way")
    travel, detail = _creep_trip(st, None)
    at_deg = st.deck.world.deck_angle_rad / DEG
    print(f"creep on the way down detected after {travel * 1000:.0f} mm, deck near {at_deg:.2f} deg ({detail})")
    assert "on the way down" in detail, detail
    assert travel < 0.03
    assert at_deg > 0.5  # well before level
    _after_the_trip(st)
