"""Parameter estimation by the rules of report section 3, and the Test #2 (Table B2) round trip."""

from dataclasses import replace

import pytest

from model.estimate import TYPICAL_CONSTANTS, EstimationError, estimate_vehicle
from model.precision import DEFAULT_PRECISIONS, load_precisions
from model.recording import AxleGeometry, GroupRecord, OperatorEntries
from model.tyres import lookup_tyre
from model.units import G0, LB_TO_KG
from model.vehicle import SCALAR_FIELDS, load_vehicle_toml

REF = load_vehicle_toml("config/vehicles/test2.toml")


def group(name, waxl_kg, t_half, dual, n, high_share=0.5):
    axle = AxleGeometry(2 * t_half + dual, dual, 2 if dual else 1, t_half)
    w = waxl_kg * G0
    return GroupRecord(name, (axle,) * n, w * high_share, w * (1 - high_share))


def groups_of_test2():
    return [
        group("front", REF.WAXL1, REF.T1, REF.A1, 1),
        group("tractor_rear", REF.WAXL2, REF.T2, REF.A2, REF.NA2),
        group("trailer", REF.WAXL3, REF.T3, REF.A3, REF.NA3),
    ]


ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "4-spring", "trailer": "4-spring"},
    front_axle_capacity_kg=12000 * LB_TO_KG,
    axle_rating_kg={"tractor_rear": 20000 * LB_TO_KG, "trailer": 20000 * LB_TO_KG},
    tractor_size="large",
    trailer_width="wide",
    fifth_wheel_ahead_m=0.0,  # Test #2 carries no fifth-wheel load forward (WFR = 0 in Table B2)
)


@pytest.fixture
def est():
    return estimate_vehicle(groups_of_test2(), ENTRIES, ZS3_m=REF.ZS3)


def test_round_trip_test2_reproduces_ws3_exactly_and_the_rest_within_precision(est):
    v = est.vehicle
    assert pytest.approx(REF.WS3, rel=1e-9) == v.WS3
    for name in SCALAR_FIELDS:
        p = est.parameters[name]
        ref = getattr(REF, name)
        if name == "T1":  # Table B2 prints 48 in; the file holds 40 in, the geometry we fed in
            continue
        if ref == 0:
            assert getattr(v, name) == 0, name
        else:
            assert getattr(v, name) == pytest.approx(ref, rel=max(p.precision_rel, 1e-9)), name
    for i in (1, 2, 3):
        load = (getattr(REF, f"WAXL{i}") - getattr(REF, f"WU{i}")) * G0 / 2 / (1 if i == 1 else 2)
        got = getattr(v, f"spring{i}").static_deflection(load)
        want = getattr(REF, f"spring{i}").static_deflection(load)
        assert got == pytest.approx(want, rel=est.parameters[f"spring{i}"].precision_rel)


def test_every_value_has_source_precision_and_section(est):
    for name in (*SCALAR_FIELDS, "spring1", "spring2", "spring3"):
        p = est.parameters[name]
        assert p.source in ("measured", "operator", "catalogue", "default")
        assert p.section.startswith("3.")
        assert p.precision_rel >= 0
    assert est.to_dict()["parameters"]["spring2"]["value"]["force_n"]


def test_section_3_2_axle_loads_from_h0_plus_l0():
    gs = groups_of_test2()
    gs[2] = replace(gs[2], zero_high_n=70000.0, zero_low_n=90000.0)
    e = estimate_vehicle(gs, ENTRIES, ZS3_m=2.0)
    assert pytest.approx(160000.0 / G0) == e.vehicle.WAXL3
    assert e.parameters["WAXL3"].precision_rel == 0.005 and e.parameters["WAXL3"].source == "measured"


def test_section_3_3_unsprung_masses_from_axle_count_and_tyre_size(est):
    t = lookup_tyre("11R22.5")
    assert pytest.approx(2 * t.axle_mass_kg["drive"]) == est.vehicle.WU2
    assert pytest.approx(2 * t.axle_mass_kg["trailer"]) == est.vehicle.WU3
    ss = estimate_vehicle(
        groups_of_test2(), replace(ENTRIES, tyres={**ENTRIES.tyres, "trailer": "445/50R22.5"}), ZS3_m=2
    )
    assert pytest.approx(2 * lookup_tyre("445/50R22.5").axle_mass_kg["trailer"]) == ss.vehicle.WU3
    assert ss.vehicle.WU3 != est.vehicle.WU3


def test_section_3_3_tractor_rear_sprung_mass_small_or_large():
    small = estimate_vehicle(groups_of_test2(), replace(ENTRIES, tractor_size="small"), ZS3_m=2.0)
    large = estimate_vehicle(groups_of_test2(), ENTRIES, ZS3_m=2.0)
    assert pytest.approx(2000 * LB_TO_KG) == small.vehicle.WS2
    assert pytest.approx(2500 * LB_TO_KG) == large.vehicle.WS2
    # trailer sprung mass from the loads: WS3 = WAXL2 - WU2 - WS2 + WAXL3 - WU3
    assert pytest.approx(500 * LB_TO_KG) == small.vehicle.WS3 - large.vehicle.WS3


def test_section_3_4_track_and_dual_spacing_from_the_strip(est):
    assert pytest.approx(REF.T2) == est.vehicle.T2 and pytest.approx(REF.A3) == est.vehicle.A3
    assert est.parameters["T3"].precision_rel == 0.01 and est.parameters["A3"].precision_rel == 0.04


def test_section_3_5_spring_spacing_defaults_and_taped_values():
    air = replace(ENTRIES, suspensions={"tractor_rear": "air-low-roll", "trailer": "air-low-roll"})
    e = estimate_vehicle(groups_of_test2(), air, ZS3_m=2.0)
    assert pytest.approx(0.44) == e.vehicle.S1
    assert pytest.approx(0.425) == e.vehicle.S2 and pytest.approx(0.45) == e.vehicle.S3
    e8 = estimate_vehicle(groups_of_test2(), replace(ENTRIES, trailer_width="8ft"), ZS3_m=2.0)
    assert pytest.approx(0.51) == e8.vehicle.S2 and pytest.approx(0.425) == e8.vehicle.S3
    taped = estimate_vehicle(groups_of_test2(), replace(ENTRIES, spring_spacing_m={"tractor_rear": 0.98}), ZS3_m=2.0)
    assert pytest.approx(0.49) == taped.vehicle.S2 and taped.parameters["S2"].source == "operator"


def test_section_3_6_roll_centre_from_tyre_diameter(est):
    d = lookup_tyre("11R22.5").diameter_m
    assert pytest.approx(0.5 * d) == est.vehicle.HR1
    assert pytest.approx(0.75 * d) == est.vehicle.HR2 and pytest.approx(0.75 * d) == est.vehicle.HR3
    assert est.parameters["HR2"].precision_rel == 0.05


def test_section_3_7_tyre_properties_from_the_catalogue(est):
    t = lookup_tyre("11R22.5")
    assert pytest.approx(t.kt_n_per_m) == est.vehicle.KT21
    assert est.parameters["KT21"].precision_rel == 0.01
    odd = estimate_vehicle(groups_of_test2(), replace(ENTRIES, tyres={"tractor_rear": "425/65R22.5"}), ZS3_m=2.0)
    assert odd.parameters["KT21"].precision_rel == 0.05
    assert any("drive axle" in n for n in odd.notes)  # other groups default to the drive tyres


def test_section_3_8_front_spring_linear_from_capacity(est):
    cap = ENTRIES.front_axle_capacity_kg
    assert est.vehicle.spring1.static_deflection(cap * G0 / 2) == pytest.approx(0.10)


def test_section_3_8_rear_tables_by_id_and_rating():
    e = estimate_vehicle(groups_of_test2(), ENTRIES, ZS3_m=2.0)
    heavier = estimate_vehicle(
        groups_of_test2(), replace(ENTRIES, axle_rating_kg={"tractor_rear": 10000.0, "trailer": 9071.85}), ZS3_m=2.0
    )
    assert heavier.vehicle.spring2.force[-1] / e.vehicle.spring2.force[-1] == pytest.approx(10000 / (20000 * LB_TO_KG))


def test_section_3_8_leaf_spring_from_dimensions():
    leaf = {"length_m": 1.3, "width_m": 0.089, "thickness_m": 0.018, "leaves": 10}
    ent = replace(ENTRIES, suspensions={"trailer": "4-spring"}, leaf_springs={"tractor_rear": leaf})
    e = estimate_vehicle(groups_of_test2(), ent, ZS3_m=2.0)
    assert e.parameters["spring2"].precision_rel == DEFAULT_PRECISIONS["spring_leaf"].rel
    assert e.parameters["spring2"].source == "operator"


def test_section_3_9_typical_constants(est):
    for sym in ("ZS1", "Z5", "ZFR", "KFR", "COULFR", "M5", "FWR", "LASH5"):
        assert getattr(est.vehicle, sym) == pytest.approx(TYPICAL_CONSTANTS[sym])
        assert est.parameters[sym].section == "3.9"
    assert pytest.approx(lookup_tyre("11R22.5").diameter_m / 2) == est.vehicle.R2


def test_section_3_1_zs3_from_the_apparent_cg_with_the_axles_removed():
    e = estimate_vehicle(groups_of_test2(), ENTRIES, {"trailer": 2.0})
    v = e.vehicle
    assert pytest.approx((2.0 * v.WAXL3 - v.R3 * v.WU3) / (v.WAXL3 - v.WU3)) == v.ZS3
    assert e.parameters["ZS3"].precision_rel == 0.10


def test_precisions_are_configurable(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[S2]\nrel = 0.03\nsource = "survey"\n')
    e = estimate_vehicle(groups_of_test2(), ENTRIES, ZS3_m=2.0, precisions=load_precisions(f))
    assert e.parameters["S2"].precision_rel == 0.03
    assert load_precisions() == DEFAULT_PRECISIONS  # the shipped file holds the defaults


@pytest.mark.parametrize(
    ("entries", "apparent", "words"),
    [
        (replace(ENTRIES, suspensions={"tractor_rear": "nope", "trailer": "4-spring"}), None, "unknown suspension"),
        (replace(ENTRIES, suspensions={"tractor_rear": "4-spring", "trailer": "walking-beam"}), None, "does not fit"),
        (replace(ENTRIES, tyres={"tractor_rear": "11X22"}), None, "not a size code"),
        (replace(ENTRIES, tyres={}), None, "drive axle"),
        (replace(ENTRIES, front_axle_capacity_kg=None), None, "front axle suspension capacity"),
        (replace(ENTRIES, axle_rating_kg={}), None, "axle rating is missing"),
        (replace(ENTRIES, suspensions={}), None, "not identified"),
        (ENTRIES, {}, "trailer group's CG height"),
    ],
)
def test_inconsistent_entries_get_clear_errors(entries, apparent, words):
    with pytest.raises(EstimationError) as e:
        estimate_vehicle(groups_of_test2(), entries, apparent)
    assert words in e.value.user_message


def test_unsprung_mass_above_the_measured_load_is_an_error():
    gs = groups_of_test2()
    gs[0] = group("front", 400.0, REF.T1, 0.0, 1)
    with pytest.raises(EstimationError, match="not below the measured load"):
        estimate_vehicle(gs, ENTRIES, ZS3_m=2.0)
