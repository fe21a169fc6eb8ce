"""Scenarios: every file loads, agrees with its vehicle, decodes on the simulated strip, and bad files are
clear errors."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from drivers.strip_decoder import ContactTracker, StripGeometry, decode_groups
from model.units import IN_TO_M
from sim.scenarios import SCENARIO_DIR, ScenarioError, load_scenario, scenario_from_mapping, scenario_names
from sim.vehicle_motion import ScaleSection, StripPlacement

REQUIRED = {"test1", "test2", "empty_van", "loaded_dry_van", "tanker", "high_cg_hay", "lifts_below_max"}
ALL = scenario_names()


def raw(name: str) -> dict[str, Any]:
    return tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8"))


def test_required_scenarios_exist() -> None:
    assert set(ALL) >= REQUIRED


@pytest.mark.parametrize("name", ALL)
def test_layout_agrees_with_the_vehicle(name: str) -> None:
    s = load_scenario(name)
    v = s.vehicle
    true = s.true_axles()
    assert len(true["front"]) == 1
    assert len(true["tractor_rear"]) == v.NA2
    assert len(true["trailer"]) == v.NA3
    for g, i in (("front", 1), ("tractor_rear", 2), ("trailer", 3)):
        for a in true[g]:
            assert a.inner_half_track_m == pytest.approx(getattr(v, f"T{i}"))
            assert a.dual_spacing_m == pytest.approx(getattr(v, f"A{i}"))
            assert a.tyres_per_side == (2 if getattr(v, f"A{i}") > 0 else 1)
    assert set(s.entries.suspensions) == {"tractor_rear", "trailer"}
    assert set(s.entries.tyres) == {"front", "tractor_rear", "trailer"}
    assert s.truth()["vehicle"]["vehicle"]["ZS3"] == pytest.approx(v.ZS3)


def test_report_vehicles_are_converted_from_us_units() -> None:
    t2 = load_scenario("test2")
    assert pytest.approx(27.15 * IN_TO_M) == t2.vehicle.T2
    assert t2.true_axles()["tractor_rear"][0].track_m == pytest.approx((2 * 27.15 + 13.4) * IN_TO_M)
    assert t2.true_axles()["tractor_rear"][1].spacing_to_previous_m == pytest.approx(1.32)


@pytest.mark.parametrize("name", ALL)
def test_scenario_vehicle_decodes_on_the_simulated_strip(name: str) -> None:
    s = load_scenario(name)
    strip = StripPlacement(x_m=0.0, geometry=StripGeometry())
    m = s.motion(x_front_m=-0.5)
    tracker = ContactTracker(strip.geometry)
    contacts = []
    m.drive(s.approach_speed_mps)
    last = s.layout.axles[-1].behind_front_m
    t = 0.0
    while m.x_front_m < last + 1.0:
        m.step(0.004)
        t += 0.004
        contacts += tracker.feed(t, m.closed_switches(strip))
    groups = decode_groups(contacts, strip.geometry)
    true = s.true_axles()
    assert [g.name for g in groups] == list(true)
    for g in groups:
        for got, want in zip(g.axles, true[g.name], strict=True):
            assert got.tyres_per_side == want.tyres_per_side
            assert abs(got.track_m - want.track_m) / want.track_m <= 0.01
            if want.tyres_per_side == 2:
                assert abs(got.dual_spacing_m - want.dual_spacing_m) / want.dual_spacing_m <= 0.04
            assert got.offset_m == pytest.approx(s.lateral_offset_m, abs=strip.geometry.pitch_m)


def test_each_group_can_stand_alone_on_a_short_scale() -> None:
    scale = ScaleSection(4.0, 7.0)
    s = load_scenario("test2")
    m = s.motion()
    for g in ("front", "tractor_rear", "trailer"):
        m.x_front_m = m.front_position_for_group(g, scale)
        assert m.only_group_on_scale(scale) == g


def test_lifts_below_max_is_dangerous_and_marked_fail() -> None:
    s = load_scenario("lifts_below_max")
    assert s.expected_verdict == "FAIL"
    assert 0.11 <= s.true_threshold_g() <= 0.13


def test_vehicle_classes() -> None:
    assert load_scenario("tanker").vehicle_class == "dangerous_goods"
    assert load_scenario("test1").vehicle_class == "general"


def test_inline_vehicle_table() -> None:
    data = raw("test1")
    vdata = tomllib.loads((SCENARIO_DIR / "../vehicles/test1.toml").read_text(encoding="utf-8"))
    data["vehicle"] = vdata["vehicle"]
    data["units"] = vdata["units"]
    data["spring"] = vdata["spring"]
    s = scenario_from_mapping(data, "inline.toml", SCENARIO_DIR)
    assert s.vehicle_source == "inline"
    assert pytest.approx(load_scenario("test1").vehicle.ZS3) == s.vehicle.ZS3


def mutate(name: str, path: tuple[str, ...], value: Any) -> dict[str, Any]:
    data = raw(name)
    d = data
    for k in path[:-1]:
        d = d[k]
    if value is None:
        del d[path[-1]]
    else:
        d[path[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("entries", "suspensions", "trailer"), "bogus-air", "not in the suspension catalogue"),
        (("entries", "suspensions", "trailer"), "hendrickson-rt", "not made for the trailer position"),
        (("entries", "tyres", "front"), "11R99", "not in the tyre catalogue"),
        (("entries", "tyres", "middle"), "11R22.5", "unknown group 'middle'"),
        (("entries", "tractor_size"), "huge", "tractor_size"),
        (("layout", "trailer", "behind_front_m"), [15.2], "NA3 = 2"),
        (("layout", "trailer", "inner_half_track_m"), 0.75, "disagrees with the vehicle's T3"),
        (("layout", "trailer", "tyre_width_m"), 0.36, "overlap"),
        (("layout", "front", "tyre_width_m"), "wide", "expected a number"),
        (("layout", "tractor_rear"), None, "missing [tractor_rear]"),
        (("vehicle",), "../vehicles/nope.toml", "cannot read vehicle file"),
        (("vehicle_class",), "ambulance", "vehicle_class must be one of"),
        (("expected_verdict",), "OK", "expected_verdict must be one of"),
        (("colour",), "red", "unknown key(s) colour"),
        (("sensors", "tilt_lag_s"), -1.0, "outside"),
        (("faults",), [{"kind": "meteor"}], "unknown fault 'meteor'"),
    ],
)
def test_bad_scenarios_are_clear_errors(path: tuple[str, ...], value: Any, message: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        scenario_from_mapping(mutate("test2", path, value), "bad.toml", SCENARIO_DIR)
    assert message in exc.value.user_message
    assert "bad.toml" in exc.value.user_message or "nope.toml" in exc.value.user_message


def test_faults_are_loaded() -> None:
    data = mutate("test2", ("faults",), [{"kind": "device_silent", "target": "strip", "at_s": 5.0}])
    s = scenario_from_mapping(data, "f.toml", SCENARIO_DIR)
    assert s.faults[0].target == "strip" and s.faults[0].start_s == 5.0


def test_unknown_scenario_and_broken_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no scenario named 'nope'.*test2"):
        load_scenario("nope")
    bad = tmp_path / "broken.toml"
    bad.write_text("name = [", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


def test_sim_deck_carries_the_scenario_vehicle() -> None:
    from model.units import G0
    from sim.deck import SimDeckConfig
    from sim.scenarios import build_sim_deck

    deck = build_sim_deck("test2", SimDeckConfig(serial="none"), strip_x_m=3.0, scale_start_m=4.0, scale_end_m=7.5)
    deck.start(run=False)
    try:
        assert deck.strip is not None
        deck.advance(0.01)  # the strip boots
        deck.strip.node.nmt.enter(5)  # as if the station had started it
        motion = deck.world.vehicle
        scale = ScaleSection(4.0, 7.5)
        motion.drive_to(motion.front_position_for_group("tractor_rear", scale), 1.5)
        while not motion.arrived:
            deck.advance(0.05)
        assert motion.only_group_on_scale(scale) == "tractor_rear"
        assert deck.strip.headers_sent > 0  # the front and the tandem crossed the strip
        cells = deck.truth().pad_loads_n
        tare = deck.config.pad_tare_high_n + deck.config.pad_tare_low_n
        assert sum(cells) - tare == pytest.approx(load_scenario("test2").vehicle.WAXL2 * G0, rel=0.01)
    finally:
        deck.stop()
