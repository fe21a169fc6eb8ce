"""One set of operator-entry ranges (model.entry_ranges): a value refused in one place is refused in every other.

The places: the console's vehicle screen (tui.vehicle.check_entries), the training scenarios
(sim.scenarios), the recordings' reader (model.recording.entries_from_mapping), the station's entry guard
(Inspection.guard_entries_valid) and the estimation (model.estimate, model.suspensions).
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace
from typing import Any

import pytest

from model import entry_ranges as er
from model.estimate import EstimationError, _Builder, _spacing
from model.inputs import UserInputError, read_toml
from model.precision import load_precisions
from model.recording import OperatorEntries, entries_from_mapping
from model.suspensions import SuspensionError, leaf_spring_rate_n_per_m
from model.tyres import lookup_tyre
from sim.scenarios import SCENARIO_DIR, ScenarioError, scenario_from_mapping
from station.inspection import Inspection
from tui.vehicle import check_entries

SUSPENSION_IDS = {"tractor_rear": ["steel-multileaf"], "trailer": ["steel-multileaf"]}
CONSOLE = {
    "tyre_front": "11R22.5",
    "tyre_tractor_rear": "11R22.5",
    "tyre_trailer": "11R22.5",
    "susp_tractor_rear": "steel-multileaf",
    "susp_trailer": "unknown",
    "leaf_trailer": "1.2, 0.076, 0.016, 8",
    "spacing_tractor_rear": "1.016",
    "rating_tractor_rear": "9071.85",
    "front_capacity": "5443",
}
SCENARIO = read_toml(SCENARIO_DIR / "test1.toml", "scenario", ScenarioError)


def edges(rng: er.EntryRange) -> list[float]:
    """Values on, just inside and just outside each bound, a mid value, and a non-finite one."""
    span = rng.hi - rng.lo
    return [rng.lo - 0.01 * span, rng.lo, rng.lo + 0.5 * span, rng.hi, rng.hi + 0.01 * span, math.nan]


def console_refuses(field: str, text: str) -> bool:
    _, errors, _ = check_entries({**CONSOLE, field: text}, lookup_tyre, SUSPENSION_IDS)
    return field in errors


def scenario_refuses(key: str, x: float) -> bool:
    data: dict[str, Any] = copy.deepcopy(dict(SCENARIO))
    if key in ("spring_spacing_m", "axle_rating_kg"):
        data["entries"][key]["tractor_rear"] = x
    else:
        data["entries"][key] = x
    try:
        scenario_from_mapping(data, "test1.toml", SCENARIO_DIR)
    except ScenarioError:
        return True
    return False


def reader_refuses(entries: dict[str, Any]) -> bool:
    try:
        entries_from_mapping(entries, "entries", UserInputError)
    except UserInputError:
        return True
    return False


def guard_refuses(entries: OperatorEntries) -> bool:
    return Inspection.guard_entries_valid(SimpleNamespace(_pending_entries=entries)) is not None  # type: ignore[arg-type]


def estimation_refuses_spacing(x: float) -> bool:
    try:
        _spacing(_Builder(load_precisions()), {}, OperatorEntries(spring_spacing_m={"tractor_rear": x}), "tractor_rear",
                 "steel", 2)  # fmt: skip
    except EstimationError:
        return True
    return False


@pytest.mark.parametrize("x", edges(er.SPRING_SPACING_M) + [1.8])  # 1.8 m: the scenarios refused it, the console not
def test_spring_spacing_is_refused_everywhere_or_nowhere(x: float) -> None:
    refused = x not in er.SPRING_SPACING_M
    assert console_refuses("spacing_tractor_rear", repr(x)) is refused
    assert scenario_refuses("spring_spacing_m", x) is refused
    assert reader_refuses({"spring_spacing_m": {"tractor_rear": x}}) is refused
    assert guard_refuses(OperatorEntries(spring_spacing_m={"tractor_rear": x})) is refused
    assert estimation_refuses_spacing(x) is refused


@pytest.mark.parametrize("x", edges(er.AXLE_RATING_KG))
def test_axle_rating_is_refused_everywhere_or_nowhere(x: float) -> None:
    refused = x not in er.AXLE_RATING_KG
    assert console_refuses("rating_tractor_rear", repr(x)) is refused
    assert scenario_refuses("axle_rating_kg", x) is refused
    assert reader_refuses({"axle_rating_kg": {"tractor_rear": x}}) is refused
    assert guard_refuses(OperatorEntries(axle_rating_kg={"tractor_rear": x})) is refused


@pytest.mark.parametrize("x", edges(er.FRONT_AXLE_CAPACITY_KG) + [18000.0])  # the scenarios took 18 t, the console not
def test_front_axle_capacity_is_refused_everywhere_or_nowhere(x: float) -> None:
    refused = x not in er.FRONT_AXLE_CAPACITY_KG
    assert console_refuses("front_capacity", repr(x)) is refused
    assert scenario_refuses("front_axle_capacity_kg", x) is refused
    assert reader_refuses({"front_axle_capacity_kg": x}) is refused
    assert guard_refuses(OperatorEntries(front_axle_capacity_kg=x)) is refused


@pytest.mark.parametrize("key", ["length_m", "width_m", "thickness_m"])
def test_leaf_spring_dimensions_are_refused_everywhere_or_nowhere(key: str) -> None:
    good = {"length_m": 1.2, "width_m": 0.076, "thickness_m": 0.016}
    rng = er.LEAF_RANGES[key]
    for x in edges(rng):
        refused = x not in rng
        dims = {**good, key: x}
        text = ", ".join(repr(dims[k]) for k in ("length_m", "width_m", "thickness_m")) + ", 8"
        assert console_refuses("leaf_trailer", text) is refused, (key, x)
        assert reader_refuses({"leaf_springs": {"trailer": {**dims, "leaves": 8}}}) is refused, (key, x)
        try:
            leaf_spring_rate_n_per_m(dims["length_m"], dims["width_m"], dims["thickness_m"], 8)
            rate_refused = False
        except SuspensionError:
            rate_refused = True
        assert rate_refused is refused, (key, x)


def test_the_console_says_the_range_it_checks() -> None:
    _, errors, _ = check_entries({**CONSOLE, "spacing_tractor_rear": "2.5"}, lookup_tyre, SUSPENSION_IDS)
    assert errors["spacing_tractor_rear"] == f"must be {er.SPRING_SPACING_M.text}" == "must be 0.3..2 m"
