"""The vehicle's motion along the deck: speed and acceleration limits, stops, creep, strip and scale."""

from __future__ import annotations

import pytest

from drivers.strip_decoder import ContactTracker, StripGeometry, decode_groups
from sim.vehicle_motion import (
    AxleLayout,
    LayoutError,
    ScaleSection,
    StripPlacement,
    TyreLayout,
    VehicleLayout,
    VehicleMotion,
    axle_tyres,
)

STRIP = StripPlacement(x_m=0.0, width_m=0.02, geometry=StripGeometry())
SCALE = ScaleSection(0.5, 4.5)


def tractor_semitrailer() -> VehicleLayout:
    dual = axle_tyres(0.75, 0.33, 0.28)
    return VehicleLayout(
        (
            AxleLayout("front", 0.0, axle_tyres(1.0, 0.0, 0.3)),
            AxleLayout("tractor_rear", 4.0, dual),
            AxleLayout("tractor_rear", 5.3, dual),
            AxleLayout("trailer", 13.0, axle_tyres(1.0, 0.0, 0.385)),
            AxleLayout("trailer", 14.3, axle_tyres(1.0, 0.0, 0.385)),
        )
    )


def test_speed_follows_command_within_the_acceleration_limit() -> None:
    m = VehicleMotion(tractor_semitrailer(), max_accel_mps2=0.5)
    m.drive(1.0)
    speeds = []
    for _ in range(300):
        m.step(0.01)
        speeds.append(m.speed_mps)
    steps = [b - a for a, b in zip([0.0, *speeds], speeds, strict=False)]
    assert max(steps) <= 0.5 * 0.01 + 1e-12
    assert speeds[-1] == pytest.approx(1.0)
    assert m.x_front_m == pytest.approx(2.0, abs=1e-9)  # 2 s ramp (1 m) + 1 s at 1 m/s
    m.stop()
    while not m.standstill:
        m.step(0.01)
    assert m.x_front_m == pytest.approx(2.0 + 1.0, abs=0.01)  # braking from 1 m/s at 0.5 m/s^2: 1 m


def test_drive_to_stops_on_target_and_group_is_on_scale() -> None:
    m = VehicleMotion(tractor_semitrailer(), x_front_m=-2.0)
    for group in ("front", "tractor_rear", "trailer"):
        target = m.front_position_for_group(group, SCALE)
        m.drive_to(target, 1.5)
        for _ in range(100_000):
            if m.arrived:
                break
            m.step(0.005)
        assert m.arrived and m.standstill
        assert m.x_front_m == pytest.approx(target, abs=1e-3)
        assert m.only_group_on_scale(SCALE) == group
        assert m.groups_on_scale(SCALE) == (group,)


def test_axle_half_on_the_pads_is_not_on_scale() -> None:
    m = VehicleMotion(tractor_semitrailer(), x_front_m=SCALE.start_m)  # front patch straddles the pad edge
    assert 0 not in m.axles_on_scale(SCALE)
    assert 0 in m.axles_touching_scale(SCALE)
    assert m.only_group_on_scale(SCALE) is None


def test_creep_moves_a_stopped_vehicle() -> None:
    m = VehicleMotion(tractor_semitrailer(), x_front_m=3.0)
    m.creep(0.02)
    for _ in range(200):
        m.step(0.01)
    assert not m.standstill
    assert m.x_front_m > 3.0
    m.creep(0.0)
    for _ in range(100):
        m.step(0.01)
    assert m.standstill


def test_tyres_close_switches_under_them_while_on_the_strip() -> None:
    m = VehicleMotion(tractor_semitrailer(), x_front_m=-1.0, lateral_offset_m=0.1)
    assert m.closed_switches(STRIP) == frozenset()
    m2 = VehicleMotion(tractor_semitrailer(), x_front_m=0.0, lateral_offset_m=0.1)
    closed = m2.closed_switches(STRIP)
    g = STRIP.geometry
    left = g.covered(0.1 - 1.0 - 0.15, 0.1 - 1.0 + 0.15)
    right = g.covered(0.1 + 1.0 - 0.15, 0.1 + 1.0 + 0.15)
    assert closed == frozenset(left) | frozenset(right)


def test_driving_across_the_strip_decodes_the_layout() -> None:
    m = VehicleMotion(tractor_semitrailer(), x_front_m=-1.0, lateral_offset_m=-0.12)
    tracker = ContactTracker(STRIP.geometry)
    contacts = []
    m.drive(1.2)
    t = 0.0
    while m.x_front_m < 16.0:
        m.step(0.002)
        t += 0.002
        contacts += tracker.feed(t, m.closed_switches(STRIP))
    groups = decode_groups(contacts, STRIP.geometry)
    assert [len(g.axles) for g in groups] == [1, 2, 2]
    rear = groups[1].axles[1]
    assert rear.track_m == pytest.approx(1.5 + 0.33, rel=0.01)
    assert rear.dual_spacing_m == pytest.approx(0.33, rel=0.04)
    assert rear.inner_half_track_m == pytest.approx(0.75, abs=0.012)
    assert rear.spacing_to_previous_m == pytest.approx(1.3, rel=0.05)
    assert rear.offset_m == pytest.approx(-0.12, abs=0.012)


def test_bad_layouts_are_clear_errors() -> None:
    with pytest.raises(LayoutError, match="overlap"):
        VehicleLayout((AxleLayout("front", 0.0, (TyreLayout(-0.2, 0.3), TyreLayout(0.0, 0.3))),))
    with pytest.raises(LayoutError, match="order"):
        VehicleLayout(
            (
                AxleLayout("front", 0.0, axle_tyres(1.0, 0.0, 0.3)),
                AxleLayout("trailer", 5.0, axle_tyres(1.0, 0.0, 0.3)),
                AxleLayout("tractor_rear", 9.0, axle_tyres(1.0, 0.0, 0.3)),
            )
        )
    with pytest.raises(LayoutError, match="no trailer group"):
        VehicleMotion(VehicleLayout((AxleLayout("front", 0.0, axle_tyres(1.0, 0.0, 0.3)),))).front_position_for_group(
            "trailer", SCALE
        )


def test_closed_switches_follow_every_move_and_repeat_while_standing() -> None:
    m = VehicleMotion(tractor_semitrailer(), x_front_m=0.0, lateral_offset_m=0.0)
    standing = m.closed_switches(STRIP)
    assert standing and m.closed_switches(STRIP) is standing  # scanned at 1 kHz: the same answer, not rebuilt
    m.set_lateral_offset(0.1)
    moved = m.closed_switches(STRIP)
    assert moved != standing and moved == VehicleMotion(m.layout, lateral_offset_m=0.1).closed_switches(STRIP)
    other = StripPlacement(x_m=2.0, width_m=0.02, geometry=StripGeometry())
    assert m.closed_switches(other) == frozenset()
    m.drive(1.0)
    for _ in range(1000):
        m.step(0.001)
    assert m.x_front_m > 0.2 and m.closed_switches(STRIP) == frozenset()  # the front tyres rolled off the strip
