"""Tyre size codes and the tyre catalogue (report section 3.7)."""

import pytest

from model.tyres import (
    BASE_KT_N_PER_M,
    KNOWN_PRECISION,
    UNKNOWN_PRECISION,
    TyreError,
    load_tyre_catalog,
    lookup_tyre,
    parse_tyre_code,
)
from model.units import IN_TO_M, LB_TO_KG, LBF_PER_IN_TO_N_PER_M


@pytest.mark.parametrize(
    ("code", "norm", "diameter_m"),
    [
        ("295/75R22.5", "295/75R22.5", 22.5 * IN_TO_M + 2 * 0.295 * 0.75),
        ("385/65 r 22.5", "385/65R22.5", 22.5 * IN_TO_M + 2 * 0.385 * 0.65),
        ("445/50R22.5", "445/50R22.5", 22.5 * IN_TO_M + 2 * 0.445 * 0.50),
        ("275/80R22.5", "275/80R22.5", 22.5 * IN_TO_M + 2 * 0.275 * 0.80),
        ("315/80R22.5", "315/80R22.5", 22.5 * IN_TO_M + 2 * 0.315 * 0.80),
        ("11r22.5", "11R22.5", (22.5 + 2 * 11 * 0.88) * IN_TO_M),
        ("11R24.5", "11R24.5", (24.5 + 2 * 11 * 0.88) * IN_TO_M),
        ("12 R 22.5", "12R22.5", (22.5 + 2 * 12 * 0.88) * IN_TO_M),
        ("11R22.5 LP", "11R22.5 LP", (22.5 + 2 * 11 * 0.80) * IN_TO_M),
        ("ml 11R22.5", "11R22.5 LP", (22.5 + 2 * 11 * 0.80) * IN_TO_M),
    ],
)
def test_section_3_7_size_codes_give_the_diameter(code, norm, diameter_m):
    s = parse_tyre_code(code)
    assert s.code == norm
    assert s.diameter_m == pytest.approx(diameter_m, rel=1e-9)


def test_11r22_5_is_about_1_05_m_with_the_stated_aspect():
    s = parse_tyre_code("11R22.5")
    assert s.aspect_assumed and s.aspect == 0.88
    assert 1.04 < s.diameter_m < 1.07


def test_super_single_forms():
    assert parse_tyre_code("SS 445/50R22.5").super_single
    assert parse_tyre_code("445/50R22.5").super_single
    assert not parse_tyre_code("295/75R22.5").super_single


def test_section_3_7_catalogued_baseline_is_the_report_value_at_1_percent():
    t = lookup_tyre("11R22.5")
    assert t.kt_n_per_m == pytest.approx(5000 * LBF_PER_IN_TO_N_PER_M, rel=1e-6)
    assert t.kyt_n_per_m == pytest.approx(3000 * LBF_PER_IN_TO_N_PER_M, rel=1e-6)
    assert t.precision_rel == KNOWN_PRECISION
    assert t.axle_mass_kg["drive"] == pytest.approx(2500 * LB_TO_KG, rel=1e-6)
    assert "catalogue" in t.source


def test_unknown_parseable_code_scaled_with_lower_precision_and_a_note():
    t = lookup_tyre("425/65R22.5")
    assert t.precision_rel == UNKNOWN_PRECISION
    assert "not in the tyre catalogue" in t.note
    assert t.kt_n_per_m > BASE_KT_N_PER_M  # a wide single is stiffer per tyre
    assert set(t.axle_mass_kg) == {"steer", "drive", "trailer"}


def test_super_single_stiffer_per_tyre_than_a_dual():
    assert lookup_tyre("445/50R22.5").kt_n_per_m > 1.3 * lookup_tyre("11R22.5").kt_n_per_m


@pytest.mark.parametrize("code", ["11R225", "295/75X22.5", "banana", "", "1R22.5"])
def test_unparseable_code_gets_suggestions(code):
    with pytest.raises(TyreError) as e:
        lookup_tyre(code)
    msg = e.value.user_message
    assert "did you mean" in msg or "e.g." in msg or "examples" in msg


def test_typo_suggests_the_close_catalogue_code():
    with pytest.raises(TyreError, match="11R22.5"):
        lookup_tyre("11R225")


def test_catalogue_validation(tmp_path):
    bad = tmp_path / "t.toml"
    bad.write_text(
        'units = "SI"\n[[tyre]]\ncode = "11R22.5"\nkt_n_per_m = -1\nkyt_n_per_m = 1\n'
        "kovt_nm_per_rad = 1\naxle_mass_kg = { drive = 1000 }\n"
    )
    with pytest.raises(TyreError, match="kt_n_per_m"):
        load_tyre_catalog(bad)
    bad.write_text('units = "US"\n')
    with pytest.raises(TyreError, match="SI"):
        load_tyre_catalog(bad)
