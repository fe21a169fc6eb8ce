"""Vehicle description: TOML in both unit systems, and clear errors that name the field."""

import tomllib
from pathlib import Path

import pytest

from model.units import DEG, IN_TO_M, LB_TO_KG
from model.vehicle import VehicleError, load_vehicle_toml, vehicle_from_mapping, vehicle_to_mapping

CONFIG = Path(__file__).resolve().parents[1] / "config" / "vehicles"


def _test1() -> dict:
    return tomllib.loads((CONFIG / "test1.toml").read_text())


def test_us_file_converts_to_si():
    v = load_vehicle_toml(CONFIG / "test1.toml")
    assert pytest.approx(66.4 * IN_TO_M) == v.ZS3
    assert pytest.approx(36700 * LB_TO_KG) == v.WS3
    assert v.LASH5 == 0.0
    assert v.spring2.deflection[0] == pytest.approx(-4.0 * IN_TO_M)


def test_si_and_us_round_trip_to_the_same_vehicle():
    v = load_vehicle_toml(CONFIG / "test2.toml")
    again = vehicle_from_mapping(vehicle_to_mapping(v, "SI"))
    for name in ("ZS3", "KRS2", "M5", "LASH5", "KT21", "COULFR"):
        assert getattr(again, name) == pytest.approx(getattr(v, name), rel=1e-12)
    assert pytest.approx(1.5 * DEG) == again.LASH5


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["vehicle"].pop("ZS3"), "ZS3"),
        (lambda d: d["vehicle"].__setitem__("ZZ9", 1.0), "ZZ9"),
        (lambda d: d["vehicle"].__setitem__("T3", 0.0), "T3"),
        (lambda d: d["vehicle"].__setitem__("KT21", -5.0), "KT21"),
        (lambda d: d["vehicle"].__setitem__("WU2", 25000.0), "WU2"),
        (lambda d: d["vehicle"].__setitem__("ZS3", 20.0), "ZS3"),
        (lambda d: d["spring"][1].__setitem__("deflection", [-4, -2, -2.5, 0.6, 1, 1.5, 1.9, 2]), "spring"),
    ],
)
def test_bad_input_names_the_field(mutate, field):
    d = _test1()
    mutate(d)
    with pytest.raises(VehicleError) as err:
        vehicle_from_mapping(d, "test1.toml")
    assert field in str(err.value)


def test_missing_spring_table_is_named():
    d = _test1()
    d["spring"] = d["spring"][:2]
    with pytest.raises(VehicleError, match="axle 3"):
        vehicle_from_mapping(d)
