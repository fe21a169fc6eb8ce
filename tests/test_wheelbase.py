"""The tractor wheelbase from the switch strip: axle positions from crossing times and speed, their precision and
their refusal when the crossings were not steady; the estimate's use of them (operator entry first, then the strip,
then the typical value with a note) and the recording that carries them to the replay."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import pytest

from drivers.strip_decoder import (
    DEFAULT_CONTACT_LENGTH_M,
    DEFAULT_CONTACT_LENGTH_PREC_REL,
    Contact,
    ContactTracker,
    StripGeometry,
    decode_groups,
)
from model.estimate import (
    FIFTH_WHEEL_AHEAD_PREC_M,
    FIFTH_WHEEL_AHEAD_TYPICAL_M,
    WHEELBASE_PREC_M,
    WHEELBASE_TYPICAL_M,
    estimate_vehicle,
    measured_wheelbase,
)
from model.recording import AxleGeometry, GroupRecord, OperatorEntries, Recording, loads_recording
from model.units import G0, LB_TO_KG
from model.vehicle import load_vehicle_toml
from sim.scenarios import load_scenario, scenario_names
from sim.vehicle_motion import StripPlacement

GEOM = StripGeometry()
SCAN_S = 0.001
PATCH_M = 0.20
STRIP_WIDTH_M = 0.02  # along the travel: patch + strip = the decoder's default contact length, 0.22 m
# behind the front axle (m): a single steer axle, a tandem drive group (wheelbase 4.56 m), a tandem trailer group
BEHIND = (0.0, 3.9, 5.22, 15.2, 16.44)
DUALS = (False, True, True, True, True)


def _tyres(dual: bool) -> list[tuple[float, float]]:
    """(lateral centre, width) of an axle's tyres, m."""
    if not dual:
        return [(-1.0, 0.28), (1.0, 0.28)]
    return [(-1.0, 0.28), (-0.66, 0.28), (0.66, 0.28), (1.0, 0.28)]


def strip_images(x_front: Callable[[float], float], t_end_s: float) -> list[tuple[float, frozenset[int]]]:
    """The strip's images (device time, closed switches) as the front axle moves by ``x_front(t)`` (m past the
    strip's centre line), one image per scan: a tyre closes its switches while its patch covers the strip."""
    reach = (PATCH_M + STRIP_WIDTH_M) / 2
    out = []
    for i in range(int(t_end_s / SCAN_S) + 1):
        t = i * SCAN_S
        x = x_front(t)
        closed: set[int] = set()
        for b, dual in zip(BEHIND, DUALS, strict=True):
            if abs(x - b) < reach:
                for y, w in _tyres(dual):
                    closed |= set(GEOM.covered(y - w / 2, y + w / 2))
        out.append((t, frozenset(closed)))
    return out


def decode(images: list[tuple[float, frozenset[int]]], **kw):  # type: ignore[no-untyped-def]
    tracker = ContactTracker(GEOM)
    contacts = []
    for t, closed in images:
        contacts += tracker.feed(t, closed)
    return decode_groups(contacts, GEOM, scan_period_s=SCAN_S, **kw)


def steady(v_mps: float, x0_m: float = -1.0) -> Callable[[float], float]:
    return lambda t: x0_m + v_mps * t


def test_steady_crossing_gives_every_axle_its_distance_behind_the_front_with_its_precision() -> None:
    groups = decode(strip_images(steady(1.5), 13.0))
    axles = [a for g in groups for a in g.axles]
    assert [len(g.axles) for g in groups] == [1, 2, 2]
    for a, b in zip(axles, BEHIND, strict=True):
        assert a.behind_front_m == pytest.approx(b, abs=0.01), (a.behind_front_m, b)
        assert a.position_note == ""
        # the contact length (one error for every distance) dominates; the scans add a little
        assert a.behind_front_precision_m == pytest.approx(DEFAULT_CONTACT_LENGTH_PREC_REL * b, rel=0.1, abs=0.005)
    geo = AxleGeometry(**groups[1].axles[1].as_geometry_dict())
    assert geo.behind_front_m == pytest.approx(5.22, abs=0.01)
    assert geo.behind_front_precision_m == pytest.approx(0.15 * 5.22, rel=0.1)


def test_a_wrong_contact_length_scales_every_distance_within_the_stated_precision() -> None:
    # the tyres' real patch is 10% longer than the decoder assumes: the speed, so every distance, 10% long
    groups = decode(strip_images(steady(1.2), 15.0), contact_length_m=DEFAULT_CONTACT_LENGTH_M * 1.1)
    rear = groups[1].axles
    L = (rear[0].behind_front_m + rear[1].behind_front_m) / 2
    assert pytest.approx(4.56 * 1.1, rel=0.005) == L
    assert abs(L - 4.56) < rear[0].behind_front_precision_m


def test_an_accelerating_vehicle_is_measured_with_the_speed_change_in_its_precision() -> None:
    a = 0.01  # m/s2: 1.50 -> 1.53 m/s between the front and drive axles, within the steadiness test
    groups = decode(strip_images(lambda t: -1.0 + 1.5 * t + a * t * t / 2, 12.0))
    rear = groups[1].axles[0]
    assert rear.behind_front_m == pytest.approx(3.9, abs=0.01)
    assert rear.behind_front_precision_m > 0.15 * 3.9


def test_a_stop_over_the_strip_leaves_the_axles_after_it_unmeasured() -> None:
    # the vehicle stops for 3 s with its front axle on the strip, then drives on at the same speed (a stop with a
    # tandem axle on the strip splits the tandem into two groups: drivers.strip_decoder.decode_groups)
    v, t_stop = 1.5, 1.0 / 1.5

    def x(t: float) -> float:
        if t < t_stop:
            return -1.0 + v * t
        if t < t_stop + 3.0:
            return -1.0 + v * t_stop
        return -1.0 + v * (t - 3.0)

    groups = decode(strip_images(x, 16.0))
    front, rear = groups[0].axles[0], groups[1].axles
    assert front.behind_front_m == 0.0
    assert front.speed_mps < 0.1
    assert all(a.behind_front_m is None and a.behind_front_precision_m is None for a in rear)
    assert "speed changed" in rear[0].position_note
    assert AxleGeometry(**rear[0].as_geometry_dict()).behind_front_m is None


def test_a_stop_between_the_crossings_seen_on_the_pads_leaves_them_unmeasured() -> None:
    # stopped for 20 s with the front axle on the pads, the drive axles not yet at the strip: the strip alone
    # cannot see it (each axle crosses at 1.5 m/s); the station's pads can (rest intervals, device time)
    v, t_stop = 1.5, 3.0

    def x(t: float) -> float:
        return -1.0 + v * (t if t < t_stop else max(t_stop, t - 20.0))

    images = strip_images(x, 33.0)
    blind = decode(images)
    assert blind[1].axles[0].behind_front_m == pytest.approx(3.9 + 20 * v, abs=0.2)  # why the stops are needed
    groups = decode(images, stops_s=((t_stop + 0.5, t_stop + 19.5),))
    assert all(a.behind_front_m is None for g in groups[1:] for a in g.axles)
    assert "stood still" in groups[1].axles[0].position_note


# --- the estimate ----------------------------------------------------------------------------------------------

REF = load_vehicle_toml("config/vehicles/test2.toml")
ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "4-spring", "trailer": "4-spring"},
    front_axle_capacity_kg=12000 * LB_TO_KG,
    axle_rating_kg={"tractor_rear": 20000 * LB_TO_KG, "trailer": 20000 * LB_TO_KG},
)


def _group(name: str, kg: float, behind: tuple[float | None, ...], prec_rel: float = 0.15) -> GroupRecord:
    axles = tuple(
        AxleGeometry(1.7, 0.34, 2, 0.69, None, b, None if b is None else prec_rel * b + 0.002) for b in behind
    )
    return GroupRecord(name, axles, kg * G0 / 2, kg * G0 / 2)


def _groups(drive: tuple[float | None, ...] = (3.9, 5.22)) -> list[GroupRecord]:
    return [
        _group("front", REF.WAXL1, (0.0,)),
        _group("tractor_rear", REF.WAXL2, drive),
        _group("trailer", REF.WAXL3, (None, None)),
    ]


def _share_rel(e: float, e_prec: float, L: float, L_prec: float) -> float:
    return math.hypot(e_prec / L, e * L_prec / L**2) / (1 - e / L)


def test_the_estimate_takes_the_measured_wheelbase_with_its_precision() -> None:
    gs = _groups()
    L, prec = measured_wheelbase(gs[0], gs[1])  # type: ignore[misc]
    assert pytest.approx(4.56) == L
    assert prec == pytest.approx(0.15 * 4.56 + 0.004)
    est = estimate_vehicle(gs, ENTRIES, ZS3_m=REF.ZS3)
    wb = est.parameters["tractor_wheelbase"]
    assert (wb.value, wb.source) == (pytest.approx(4.56), "measured")
    assert wb.precision_rel == pytest.approx(prec / L)
    share = est.parameters["fifth_wheel_rear_share"]
    e = FIFTH_WHEEL_AHEAD_TYPICAL_M
    assert share.value == pytest.approx(1 - e / 4.56)
    assert share.precision_rel == pytest.approx(_share_rel(e, FIFTH_WHEEL_AHEAD_PREC_M, L, prec))
    # ... and so WS3 (the Monte Carlo draws WS3 at its precision: the wheelbase's share of it is this one)
    w5 = est.vehicle.W5
    ws3_prec = est.parameters["WS3"].precision_rel
    assert ws3_prec >= w5 * share.precision_rel / est.vehicle.WS3
    assert not any("wheelbase not measured" in n for n in est.notes)


def test_an_entered_wheelbase_wins_and_an_unmeasured_one_falls_back_to_typical_with_a_note() -> None:
    entered = estimate_vehicle(_groups(), replace(ENTRIES, tractor_wheelbase_m=4.4), ZS3_m=REF.ZS3)
    wb = entered.parameters["tractor_wheelbase"]
    assert (wb.value, wb.source) == (4.4, "operator")
    unmeasured = estimate_vehicle(_groups((None, None)), ENTRIES, ZS3_m=REF.ZS3)
    wb = unmeasured.parameters["tractor_wheelbase"]
    assert (wb.value, wb.source) == (WHEELBASE_TYPICAL_M, "default")
    assert wb.precision_rel == pytest.approx(WHEELBASE_PREC_M / WHEELBASE_TYPICAL_M)
    assert any("wheelbase not measured" in n and "stopped" in n for n in unmeasured.notes)
    # the measured wheelbase narrows WS3 against the typical one
    measured = estimate_vehicle(_groups(), ENTRIES, ZS3_m=REF.ZS3)
    assert measured.parameters["WS3"].precision_rel < unmeasured.parameters["WS3"].precision_rel


def test_the_recording_carries_the_measured_positions_to_the_replay() -> None:
    rec = Recording(station={}, inspection={}, groups=tuple(_groups()), entries=ENTRIES)
    back = loads_recording(rec.dumps())
    assert back.groups == rec.groups
    assert back.groups[1].axles[1].behind_front_m == 5.22
    # a recording made before the positions were kept reads as not measured
    old = rec.to_json_dict()
    for g in old["groups"]:
        for a in g["axles"]:
            del a["behind_front_m"], a["behind_front_precision_m"]
    import json

    older = loads_recording(json.dumps(old))
    assert older.groups[1].axles[0].behind_front_m is None


# --- the simulated deck's vehicles -----------------------------------------------------------------------------


def _drive_across(name: str) -> tuple[float, float, float, float]:
    """Drive the scenario's vehicle steadily over the simulated strip; (true wheelbase, measured with the default
    contact length, its precision, measured with the scenario's true contact length), m."""
    s = load_scenario(name)
    strip = StripPlacement(x_m=0.0, width_m=STRIP_WIDTH_M, geometry=StripGeometry.centred())
    m = s.motion(x_front_m=-(s.approach_speed_mps**2 / (2 * 0.8) + 1.0))  # at speed before the strip
    m.drive(s.approach_speed_mps)
    last = max(a.behind_front_m for a in s.layout.axles)
    tracker = ContactTracker(strip.geometry)
    contacts, t = [], 0.0
    for _ in range(200_000):
        m.step(SCAN_S)
        t += SCAN_S
        contacts += tracker.feed(t, m.closed_switches(strip))
        if m.x_front_m > last + 1.0:
            break
    rear = [s.layout.axles[k].behind_front_m for k in s.layout.group_axles("tractor_rear")]
    truth = sum(rear) / len(rear)

    def wheelbase(contact_m: float) -> tuple[float, float]:
        gs = {g.name: g for g in decode_groups(contacts, strip.geometry, contact_length_m=contact_m)}
        f, r = (
            GroupRecord(n, tuple(AxleGeometry(**a.as_geometry_dict()) for a in gs[n].axles), 1.0, 1.0)
            for n in ("front", "tractor_rear")
        )
        got = measured_wheelbase(f, r)
        assert got is not None, name
        return got

    L, prec = wheelbase(DEFAULT_CONTACT_LENGTH_M)
    L_true_contact, _ = wheelbase(s.layout.contact_patch_length_m + STRIP_WIDTH_M)
    return truth, L, prec, L_true_contact


@pytest.mark.parametrize("name", scenario_names())
def test_the_simulated_vehicles_wheelbase_from_a_steady_crossing(name: str) -> None:
    truth, L, prec, L_true_contact = _drive_across(name)
    # the timing is good to a few cm; the contact length the decoder assumes is what the precision is made of
    assert L_true_contact == pytest.approx(truth, abs=0.03), (name, L_true_contact, truth)
    assert abs(L - truth) <= prec, (name, L, truth, prec)


# --- across a stop: the pads (station.strip_positions through the deck port) ----------------------------------

AXLE_N = (50_000.0, 60_000.0, 60_000.0, 70_000.0, 70_000.0)  # each axle's load, N
STRIP_TO_CELLS_M = 1.0  # the pads' entry-end cell line 1 m past the strip, their far-end cells 8 m further
CELL_SPACING_M = 8.0


def _port_over(  # type: ignore[no-untyped-def]
    x_front: Callable[[float], float],
    t_end_s: float,
    strip_to_scale_m: float | None,
    then: Callable[[object], None] | None = None,
):
    """A HardwareDeckPort over fake devices fed the strip's images and the pads' loads as the vehicle moves by
    ``x_front(t)``; its decoded groups once the vehicle has crossed."""
    from types import SimpleNamespace

    from station.deck_port import HardwareDeckPort

    now = [0.0]
    listeners: dict[str, Callable[[object], None]] = {}
    tracker = ContactTracker(GEOM)
    contacts: list[Contact] = []
    strip = SimpleNamespace(
        add_event_listener=lambda cb: listeners.__setitem__("strip", cb),
        contacts=contacts,
        decode=lambda stops_s=(): decode_groups(contacts, GEOM, scan_period_s=SCAN_S, stops_s=stops_s),
        reset_contacts=contacts.clear,
    )
    quiet = SimpleNamespace(add_listener=lambda cb: None)
    loadcells = SimpleNamespace(add_listener=lambda cb: listeners.__setitem__("loads", cb))
    hw = SimpleNamespace(
        kinematics=None, clock=None, drive=quiet, inclinometer=quiet, strip=strip, loadcells=loadcells, safe_stop=None
    )
    port = HardwareDeckPort(
        hw, max_angle_rad=0.13, scale_length_m=CELL_SPACING_M, clock=lambda: now[0], strip_to_scale_m=strip_to_scale_m
    )
    try:
        images = strip_images(x_front, t_end_s)
        last: frozenset[int] | None = None
        device_offset_s = 100.0  # the strip's device clock is not the host's
        for i, (t, closed) in enumerate(images):
            now[0] = t
            contacts += tracker.feed(t + device_offset_s, closed)
            if closed != last:
                listeners["strip"](SimpleNamespace(device_t_s=t + device_offset_s, closed=closed))
                last = closed
            if i % 10 == 0:  # the indicator at 100 Hz
                x = x_front(t)
                on = [(x - b - STRIP_TO_CELLS_M, w) for b, w in zip(BEHIND, AXLE_N, strict=True)]
                on = [(p, w) for p, w in on if 0.1 < p < CELL_SPACING_M - 0.1]
                total = sum(w for _, w in on)
                far = sum(w * p / CELL_SPACING_M for p, w in on)
                moving = abs(x_front(t + 0.01) - x) > 1e-6
                listeners["loads"](
                    SimpleNamespace(
                        high_front_n=far / 2,
                        high_rear_n=(total - far) / 2,
                        low_front_n=far / 2,
                        low_rear_n=(total - far) / 2,
                        overload=(False,) * 4,
                        fault=(False,) * 4,
                        motion=moving,
                        seq=i // 10,
                    )
                )
        if then is not None:
            port.decoded_groups()
            then(port)
        return dict(port.decoded_groups())
    finally:
        port.close()


def _stopped_to_weigh_the_front(t: float, v: float = 1.5, x_stop: float = 3.0, stop_s: float = 20.0) -> float:
    t_stop = (x_stop + 1.0) / v
    return -1.0 + v * (t if t < t_stop else max(t_stop, t - stop_s))


def test_the_pads_place_the_drive_axles_across_the_stop_to_weigh_the_front_axle() -> None:
    t_end = 20.0 + 18.5 / 1.5
    blind = _port_over(_stopped_to_weigh_the_front, t_end, None)
    # the port saw the vehicle at rest on its pads: the strip's distance across the stop is not taken
    assert all(a.behind_front_m is None for a in blind["tractor_rear"])
    groups = _port_over(_stopped_to_weigh_the_front, t_end, STRIP_TO_CELLS_M)
    rear = groups["tractor_rear"]
    assert [a.behind_front_m for a in rear] == [pytest.approx(3.9, abs=0.02), pytest.approx(5.22, abs=0.02)]
    assert all(0.02 < a.behind_front_precision_m < 0.1 for a in rear)  # type: ignore[operator]
    got = measured_wheelbase(
        GroupRecord("front", groups["front"], 1.0, 1.0), GroupRecord("tractor_rear", rear, 1.0, 1.0)
    )
    assert got is not None and got[0] == pytest.approx(4.56, abs=0.02) and got[1] < 0.1


def test_the_pads_place_nothing_when_they_carry_more_than_they_can_tell_apart() -> None:
    from station.strip_positions import PadGeometry, PadSample, front_position_at

    geo = PadGeometry(STRIP_TO_CELLS_M, CELL_SPACING_M)
    alone = 50_000.0
    # the front axle alone, 2.9 m past the entry cells: 3.9 m past the strip
    one = [PadSample(t, alone * 2.9 / 8.0, alone) for t in (0.99, 1.0, 1.01)]
    got = front_position_at(one, 1.0, geo, alone, 1.5)
    assert got is not None and got[0] == pytest.approx(3.9) and got[1] == pytest.approx(0.05, abs=0.02)
    assert front_position_at(one, 1.2, geo, alone, 1.5) is None  # no sample near the crossing
    # a load the pads' total does not match (another group weighed), or two unknown axles besides the front one
    assert front_position_at(one, 1.0, geo, 2 * alone, 1.5) is None
    both = [PadSample(t, 0.0, 3 * alone) for t in (0.99, 1.0, 1.01)]
    assert front_position_at(both, 1.0, geo, alone, 1.5, behind=((1.0, 0.03), (1.3, 0.03))) is None


def test_a_placed_drive_axle_keeps_its_place_when_its_samples_leave_the_ring() -> None:
    """A long stop (the tilts) pushes the samples around the drive axles' crossing out of the pads' ring; a new
    rest decodes again: the measured positions must not fall back to unmeasured (review finding)."""

    def long_stop(port: object) -> None:
        port._pad_samples.clear()  # type: ignore[attr-defined]  # ten minutes later
        port._rest_host.append([1e4, 1e4 + 1.0, 1e5, 10])  # type: ignore[attr-defined]  # another hold

    t_end = 20.0 + 18.5 / 1.5
    rear = _port_over(_stopped_to_weigh_the_front, t_end, STRIP_TO_CELLS_M, then=long_stop)["tractor_rear"]
    assert [a.behind_front_m for a in rear] == [pytest.approx(3.9, abs=0.02), pytest.approx(5.22, abs=0.02)]
