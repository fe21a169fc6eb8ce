"""A trip while tilting, on the simulated deck (real drivers, HardwareDeckPort, Daq, SafetyMonitor, Inspection, the
SQLite log): the quick stop stops the deck with the drive's quick-stop deceleration, and only then does the deck
lower to level. The lowering used to re-enable the drive straight after the quick stop, so the rest of the stop
ran at the 5x gentler profile deceleration: the deck rose 0.29 deg instead of 0.06 deg past the trip.

The deck's truth is recorded at every physics step (data time), so nothing here depends on host speed.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from model.units import DEG
from sim.faults import Fault, FaultKind
from tests.test_faults_sim import Station, _tilting, wait

pytestmark = pytest.mark.timeout(600)

QUICK_STOP = 11  # CiA 402 transition 11: OPERATION ENABLED -> QUICK STOP ACTIVE, taken by the simulated drive
# Above the quick-stop travel: the deck is sampled after each 1 ms physics step, so the step that takes the quick
# stop may still run at the trip velocity (0.02 mm, 0.0006 deg), and the lowering starts from |v| <= 0.5 mm/s
# (drivers.jack_drive.REST_VELOCITY_M_S) at the profile deceleration (6 um). 0.005 deg covers both with room;
# the defect's overshoot was 0.23 deg above the bound.
ALLOWANCE_RAD = 0.005 * DEG


class Recorder:
    """Wraps the simulated jack's step: (data time s, deck angle rad from the jack, jack velocity m/s, transitions
    the drive has taken so far) after every physics step."""

    def __init__(self, st: Station) -> None:
        self.rows: list[tuple[float, float, float, int]] = []
        jack, drive, world = st.deck.jack, st.deck.drive, st.deck.world
        step = jack.step

        def recorded(dt_s: float) -> None:
            step(dt_s)
            self.rows.append((world.t_s, jack.angle_rad, jack.velocity_m_s, len(drive.transitions)))

        jack.step = recorded  # type: ignore[method-assign]


@pytest.fixture
def station(tmp_path: Path) -> Iterator[Station]:
    st = Station(tmp_path, tilt_rate_deg_s=1.0)  # the tests' quick rate: the jacks at their full 0.02 m/s
    try:
        yield st
    finally:
        st.close()


def test_a_trip_while_tilting_stops_with_the_quick_stop_ramp_before_lowering(station: Station) -> None:
    st, insp = station, station.insp
    rec = Recorder(st)
    _tilting(st, 1.5)
    st.deck.inject(Fault(FaultKind.CARGO_SHIFT, "vehicle", params={"dy_m": 0.15}))  # reaction: stop, then lower
    wait(lambda: insp.monitor.latched is not None, "the cargo-shift trip")
    trip = insp.monitor.latched
    assert trip is not None and trip.cause.value == "cargo shift", trip
    st.deck.clear_faults()
    st.level_after_trip()  # the deck lowered to level, the drive disabled there

    rows = list(rec.rows)
    transitions = st.deck.drive.transitions
    k = next(i for i, r in enumerate(rows) if QUICK_STOP in transitions[: r[3]])  # the step it took the stop
    _, trip_angle, _, _ = rows[k]
    v0 = max(rows[k - 1][2], rows[k][2])  # jack velocity when the quick stop came, m/s
    assert v0 > 0.015, v0  # the deck was rising at nearly full speed
    top = max(r[1] for r in rows[k:])
    # the quick stop's travel: v0^2 / (2 a) of stroke at the drive's quick-stop deceleration (0x6085), as angle
    decel = st.deck.drive.node.object_dictionary[0x6085].default * 1e-6
    kin = st.deck.kinematics
    travel = kin.angle_from_stroke(kin.stroke_from_angle(trip_angle) + v0**2 / (2 * decel)) - trip_angle
    print(
        f"trip at {trip_angle / DEG:.3f} deg, {v0 * 1000:.1f} mm/s: top {top / DEG:.3f} deg"
        f" (+{(top - trip_angle) / DEG:.4f} deg; quick-stop travel {travel / DEG:.4f} deg)"
    )  # docs/hardware.md, "Trip reaction"
    assert top <= trip_angle + travel + ALLOWANCE_RAD, ((top - trip_angle) / DEG, travel / DEG)
    # the lowering began only once the jacks were at rest: the deck never rose again after it came down
    down = next(i for i in range(k, len(rows)) if rows[i][2] < 0)
    assert max(r[1] for r in rows[down:]) <= rows[down][1] + 1e-9
    assert abs(st.deck.world.deck_angle_rad) < 0.2 * DEG
    events = st.events()
    assert any(kind == "trip" and "cargo shift" in m and "lowering" in m for kind, m in events), events
    assert any("deck level after the trip" in m for _, m in events), events
    assert not st.ses.port.command_errors, st.ses.port.command_errors
