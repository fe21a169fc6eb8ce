"""Jack stroke <-> deck angle: exact triangle, inverse, Jacobian."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.kinematics import DeckGeometry, DeckKinematics

KIN = DeckKinematics(DeckGeometry(lever_arm_m=2.0, jack_base_x_m=2.0, jack_base_y_m=-1.2, stroke_at_level_m=0.1))


def test_level_deck_reads_the_level_stroke() -> None:
    assert KIN.stroke_from_angle(0.0) == pytest.approx(0.1, abs=1e-12)
    assert KIN.angle_from_stroke(0.1) == pytest.approx(0.0, abs=1e-12)


def test_known_geometry_jack_vertical_under_the_attachment() -> None:
    # attachment at (2cos t, 2sin t), base at (2, -1.2): length by Pythagoras; stroke = length - 1.2 + 0.1
    t = math.radians(6.0)
    length = math.hypot(2 * math.cos(t) - 2.0, 2 * math.sin(t) + 1.2)
    assert KIN.stroke_from_angle(t) == pytest.approx(length - 1.2 + 0.1, abs=1e-12)
    assert KIN.angle_from_stroke(length - 1.1) == pytest.approx(t, abs=1e-12)


def test_three_four_five_triangle() -> None:
    # arm 3 m, base 4 m from the pivot at -30 deg: at +60 deg the pivot angle is 90 deg and the jack is 5 m long
    b = math.radians(-30.0)
    k = DeckKinematics(DeckGeometry(3.0, 4.0 * math.cos(b), 4.0 * math.sin(b), 0.0))
    level = math.sqrt(9.0 + 16.0 - 24.0 * math.cos(b))
    assert k.stroke_from_angle(math.radians(60.0)) == pytest.approx(5.0 - level, abs=1e-12)
    assert k.angle_from_stroke(5.0 - level) == pytest.approx(math.radians(60.0), abs=1e-12)


@given(st.floats(min_value=-0.2, max_value=0.2))
def test_round_trip_angle_stroke_angle(angle_rad: float) -> None:
    assert KIN.angle_from_stroke(KIN.stroke_from_angle(angle_rad)) == pytest.approx(angle_rad, abs=1e-10)


@given(st.floats(min_value=0.02, max_value=0.45))
def test_round_trip_stroke_angle_stroke(stroke_m: float) -> None:
    assert KIN.stroke_from_angle(KIN.angle_from_stroke(stroke_m)) == pytest.approx(stroke_m, abs=1e-10)


@pytest.mark.parametrize("angle_deg", [0.0, 3.0, 7.5])
def test_jacobian_matches_finite_difference_and_rates_invert(angle_deg: float) -> None:
    a = math.radians(angle_deg)
    h = 1e-6
    fd = (KIN.stroke_from_angle(a + h) - KIN.stroke_from_angle(a - h)) / (2 * h)
    assert KIN.stroke_per_angle(a) == pytest.approx(fd, rel=1e-6)
    v = KIN.jack_velocity_for_rate(a, math.radians(0.25))
    assert KIN.rate_for_jack_velocity(a, v) == pytest.approx(math.radians(0.25), rel=1e-12)


def test_stroke_out_of_reach_is_an_error() -> None:
    with pytest.raises(ValueError, match="outside the deck geometry"):
        KIN.angle_from_stroke(10.0)


def test_bad_geometry_names_the_key() -> None:
    with pytest.raises(ValueError, match="jack_base_y_m"):
        DeckGeometry(jack_base_y_m=0.5)
