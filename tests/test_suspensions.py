"""Suspension catalogue, spacing defaults (3.5), spring tables and leaf springs (3.8), `station catalog`."""

import pytest

from model.suspensions import (
    STEEL_E_PA,
    SuspensionError,
    default_spring_spacing_m,
    front_spring_table,
    leaf_spring_rate_n_per_m,
    load_suspension_catalog,
    load_suspension_file,
)
from model.units import G0, IN_TO_M, LBF_TO_N
from model.vehicle import load_vehicle_toml
from station.cli import main

BUNDLED = load_suspension_catalog.__globals__["SUSPENSION_CATALOG_PATH"]
REQUIRED_IDS = {
    "steel-multileaf",
    "4-spring",
    "walking-beam",
    "air-low-roll",
    "air-high-roll",
    "hendrickson-rt",
    "neway-air",
    "chalmers",
    "international-4spring",
    "international-air",
}


@pytest.fixture
def cat():
    return load_suspension_catalog([BUNDLED])


def test_bundled_catalogue_has_the_classes_and_families(cat):
    assert set(cat.entries) >= REQUIRED_IDS
    assert all(e.typical for e in cat.entries.values())
    assert cat.get("Chalmers M 7000").id == "chalmers"
    assert cat.get("chalmers-854").id == "chalmers"


def test_filter_by_position(cat):
    trailer = {e.id for e in cat.for_position("trailer")}
    assert "walking-beam" not in trailer and "steel-multileaf" in trailer


def test_section_3_8_table_scaled_by_axle_rating(cat):
    """The 4-spring class is Test #2's SPRING #2 at 9071.85 kg: at that rating it is the report table."""
    e = cat.get("4-spring")
    ref = load_vehicle_toml("config/vehicles/test2.toml").spring2
    t = e.spring_table("tractor_rear", 9071.85)
    assert t.force == pytest.approx(ref.force, rel=1e-5, abs=0.1)
    assert t.deflection == pytest.approx(ref.deflection, rel=1e-5)
    half = e.spring_table("tractor_rear", 9071.85 / 2)
    assert half.force == pytest.approx([f / 2 for f in t.force])


def test_section_3_5_spacing_defaults():
    assert default_spring_spacing_m("front", "steel") == 0.88
    assert default_spring_spacing_m("tractor_rear", "steel") == 1.02
    assert default_spring_spacing_m("tractor_rear", "air") == 0.85
    assert default_spring_spacing_m("trailer", "steel", "wide") == 1.0
    assert default_spring_spacing_m("trailer", "steel", "8ft") == 0.85
    assert default_spring_spacing_m("trailer", "air", "wide") == 0.90
    assert default_spring_spacing_m("trailer", "air", "8ft") == 0.75


def test_wrong_position_and_unknown_id_are_clear(cat):
    with pytest.raises(SuspensionError, match="does not fit the trailer"):
        cat.get("walking-beam").spring_table("trailer", 9000)
    with pytest.raises(SuspensionError, match="did you mean"):
        cat.get("hendriksen")


def test_section_3_8_leaf_spring_formula():
    k = leaf_spring_rate_n_per_m(1.2, 0.076, 0.016, 8)
    assert k == pytest.approx(8 * STEEL_E_PA * 8 * 0.076 * 0.016**3 / (3 * 1.2**3))
    # full-length leaves are 1.5x as stiff as graduated ones
    assert leaf_spring_rate_n_per_m(1.2, 0.076, 0.016, 8, 8) == pytest.approx(1.5 * k)
    with pytest.raises(SuspensionError, match="metres"):
        leaf_spring_rate_n_per_m(1200, 76, 16, 8)


def test_section_3_8_front_spring_linear_10cm_at_capacity():
    t = front_spring_table(5500.0)
    assert t.static_deflection(5500.0 * G0 / 2) == pytest.approx(0.10)


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ("deflection_m = [0.0, 0.0, 0.1]\nforce_n = [0.0, 1.0, 50000.0]", "increase strictly"),
        ("deflection_m = [0.0, 0.05, 0.1]\nforce_n = [0.0, 60000.0, 50000.0]", "must not decrease"),
        ("deflection_m = [0.0, 0.05, 0.1]\nforce_n = [0.0, 40.0, 50.0]", "units"),
        ("deflection_m = [0.0, 0.05, 0.1]\nforce_n = [0.0, 30000.0, 30000.0]", "static load"),
    ],
)
def test_catalogue_curves_are_validated(tmp_path, body, words):
    f = tmp_path / "s.toml"
    f.write_text(
        'units = "SI"\n[[suspension]]\nid = "x"\nname = "X"\nkind = "steel"\npositions = ["trailer"]\n'
        f"[suspension.trailer]\nreference_rating_kg = 9000.0\n{body}\n"
    )
    with pytest.raises(SuspensionError, match=words):
        load_suspension_file(f)


def test_import_spring_appends_a_valid_entry(tmp_path, capsys):
    csv = tmp_path / "curve.csv"
    csv.write_text("deflection_in,force_lb\n-1,0\n0,0\n1,6000\n2,14000\n3,26000\n")
    target = tmp_path / "local.toml"
    argv = [
        "catalog",
        "import-spring",
        str(csv),
        "--id",
        "acme-hd",
        "--name",
        "Acme HD",
        "--positions",
        "tractor_rear,trailer",
        "--rating-kg",
        "9000",
        "--units",
        "US",
        "--catalog",
        str(target),
    ]
    assert main(argv) == 0
    entries = load_suspension_file(target)
    assert entries[0].id == "acme-hd" and not entries[0].typical
    t = entries[0].positions["trailer"].table
    assert t.force[2] == pytest.approx(6000 * LBF_TO_N, rel=1e-5)
    assert t.deflection[2] == pytest.approx(IN_TO_M, rel=1e-5)
    assert main(argv) == 2  # the id now exists
    assert "already exists" in capsys.readouterr().err


def test_import_spring_rejects_a_bad_curve(tmp_path, capsys):
    csv = tmp_path / "curve.csv"
    csv.write_text("deflection_m,force_n\n0,0\n0.05,60000\n0.04,70000\n")
    rc = main(
        [
            "catalog",
            "import-spring",
            str(csv),
            "--id",
            "bad",
            "--name",
            "B",
            "--positions",
            "trailer",
            "--rating-kg",
            "9000",
            "--catalog",
            str(tmp_path / "x.toml"),
        ]
    )
    assert rc == 2
    assert "increase strictly" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_catalog_list_filters_by_position(capsys):
    assert main(["catalog", "list", "--position", "trailer", "--catalog", str(BUNDLED)]) == 0
    out = capsys.readouterr().out
    assert "air-low-roll" in out and "walking-beam" not in out
