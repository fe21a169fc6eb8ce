"""The pure strip decoder: switch images -> contacts -> axles and groups, at the report's precision."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.strip_decoder import (
    Contact,
    ContactTracker,
    DecodeError,
    StripGeometry,
    axle_geometries,
    decode_axles,
    decode_groups,
    find_runs,
)
from model.recording import AxleGeometry

GEOM = StripGeometry()
PITCH = GEOM.pitch_m


@dataclass(frozen=True)
class TrueAxle:
    behind_m: float
    tyres: tuple[tuple[float, float], ...]  # (lateral centre, width), left to right, deck frame


def axle(behind_m: float, track_m: float, dual_m: float, width_m: float, offset_m: float) -> TrueAxle:
    if dual_m == 0:
        ys = (-track_m / 2, track_m / 2)
    else:
        ys = (-track_m / 2 - dual_m / 2, -track_m / 2 + dual_m / 2, track_m / 2 - dual_m / 2, track_m / 2 + dual_m / 2)
    return TrueAxle(behind_m, tuple((offset_m + y, width_m) for y in ys))


def contacts_of(axles: list[TrueAxle], speed_mps: float = 1.0, contact_m: float = 0.22) -> list[Contact]:
    """Contacts as a tracker would report them: runs of covered switches, times from steady speed."""
    out = []
    for a in axles:
        t_on = a.behind_m / speed_mps
        for y, w in a.tyres:
            r = GEOM.covered(y - w / 2, y + w / 2)
            left, right = GEOM.run_extent_m(r[0], r[-1])
            out.append(Contact(left, right, t_on, t_on + contact_m / speed_mps, r[0], r[-1]))
    return out


def test_geometry_covered_and_extent() -> None:
    g = StripGeometry.centred(256, 0.012)
    assert g.left_end_m == pytest.approx(-1.536)
    assert g.right_end_m == pytest.approx(1.536)
    r = g.covered(-0.005, 0.031)  # switch 127 is centred at -0.006, 130 at +0.030
    assert list(r) == [128, 129, 130]
    assert g.run_extent_m(128, 130) == pytest.approx((0.0, 0.036))


def test_bad_geometry_is_a_clear_error() -> None:
    with pytest.raises(DecodeError, match="pitch_m"):
        StripGeometry(256, 0.0, 0.0)


def test_find_runs_bridges_one_open_switch() -> None:
    assert find_runs({1, 2, 3, 5, 6, 10}) == [(1, 6), (10, 10)]
    assert find_runs({1, 2, 3, 5, 6, 10}, bridge=0) == [(1, 3), (5, 6), (10, 10)]
    assert find_runs(set()) == []


def test_tracker_contact_from_images() -> None:
    tr = ContactTracker(GEOM)
    tyre = set(range(20, 45))
    assert tr.feed(0.0, set()) == []
    assert tr.feed(0.1, tyre) == []
    assert tr.feed(0.2, tyre | {45}) == []  # the contact's extent grows
    done = tr.feed(0.3, set())
    assert len(done) == 1
    c = done[0]
    assert (c.first_switch, c.last_switch) == (20, 45)
    assert (c.t_on_s, c.t_off_s) == (0.1, 0.3)
    assert c.width_m == pytest.approx(26 * PITCH)


def test_tracker_flags_a_stuck_switch_and_ignores_it() -> None:
    tr = ContactTracker(GEOM, stuck_after_s=0.3)
    for k in range(5):
        tr.feed(0.1 * k, {7})
    assert tr.suspect == {7}
    tr.feed(0.5, {7} | set(range(60, 85)))
    done = tr.feed(0.7, {7})
    assert [(c.first_switch, c.last_switch) for c in done] == [(60, 84)]
    tr.feed(0.8, set())
    assert tr.suspect == set()


def test_tracker_drops_narrow_runs() -> None:
    tr = ContactTracker(GEOM)
    tr.feed(0.0, {3, 4})
    assert tr.feed(0.05, set()) == []
    assert tr.rejected_narrow == 1


def test_tractor_semitrailer_decodes_into_named_groups() -> None:
    axles = [
        axle(0.0, 2.04, 0.0, 0.28, 0.05),
        axle(4.2, 1.83, 0.33, 0.28, 0.05),
        axle(5.5, 1.83, 0.33, 0.28, 0.05),
        axle(13.0, 2.0, 0.0, 0.385, 0.05),
        axle(14.25, 2.0, 0.0, 0.385, 0.05),
        axle(15.5, 2.0, 0.0, 0.385, 0.05),
    ]
    groups = decode_groups(contacts_of(axles, speed_mps=1.5), GEOM)
    assert [g.name for g in groups] == ["front", "tractor_rear", "trailer"]
    assert [len(g.axles) for g in groups] == [1, 2, 3]
    rear = groups[1].axles
    assert rear[0].tyres_per_side == 2
    assert rear[1].spacing_to_previous_m == pytest.approx(1.3, rel=0.05)
    assert rear[0].spacing_to_previous_m is None
    assert rear[0].offset_m == pytest.approx(0.05, abs=PITCH)
    geo = axle_geometries(groups[1], AxleGeometry)
    assert isinstance(geo[0], AxleGeometry)
    assert geo[0].track_m == pytest.approx(1.83, rel=0.01)
    assert geo[0].inner_half_track_m == pytest.approx((1.83 - 0.33) / 2, abs=PITCH)
    assert groups[2].axles[0].dual_spacing_m == 0.0


@st.composite
def vehicles(draw: st.DrawFn) -> tuple[list[TrueAxle], list[tuple[int, float, float, float]]]:
    offset = draw(st.floats(-0.2, 0.2))
    truth: list[tuple[int, float, float, float]] = []  # (group, track, dual, width) per axle
    axles: list[TrueAxle] = []
    x = 0.0
    for g in range(3):
        n = 1 if g == 0 else draw(st.integers(1, 3))
        dual = g > 0 and draw(st.booleans())
        spacing = draw(st.floats(0.30, 0.40)) if dual else 0.0
        # a dual pair needs a gap between its tyres (real: 40-60 mm)
        width = draw(st.floats(0.2, min(0.45, spacing - 0.04))) if dual else draw(st.floats(0.2, 0.45))
        # legal overall width 2.6 m keeps every tyre on the 3.07 m strip at +/-0.2 m offset
        track = draw(st.floats(1.7, min(2.1, 2.6 - spacing - width)))
        axle_gap = draw(st.floats(1.1, 1.5))
        for k in range(n):
            axles.append(axle(x, track, spacing, width, offset))
            truth.append((g, track, spacing, width))
            x += axle_gap if k < n - 1 else draw(st.floats(3.0, 8.0))
    return axles, truth


@settings(max_examples=200, deadline=None, derandomize=True)
@given(vehicles(), st.floats(0.5, 2.5))
def test_random_layouts_decode_within_report_precision(vehicle, speed_mps: float) -> None:
    axles, truth = vehicle
    groups = decode_groups(contacts_of(axles, speed_mps), GEOM)
    decoded = [(g.index, a) for g in groups for a in g.axles]
    assert [gi for gi, _ in decoded] == [t[0] for t in truth]
    for (_, a), (_, track, dual, _w) in zip(decoded, truth, strict=True):
        assert a.tyres_per_side == (2 if dual else 1)
        assert abs(a.track_m - track) / track <= 0.01
        if dual:
            assert abs(a.dual_spacing_m - dual) / dual <= 0.04
            assert a.inner_half_track_m == pytest.approx((track - dual) / 2, abs=PITCH)
        else:
            assert a.inner_half_track_m == pytest.approx(track / 2, abs=PITCH)


def test_three_tyres_on_a_side_is_an_error() -> None:
    a = axle(0.0, 1.83, 0.33, 0.25, 0.0)
    extra = TrueAxle(0.0, (*a.tyres, (a.tyres[-1][0] + 0.3, 0.22)))
    with pytest.raises(DecodeError, match="3 tyres on the right"):
        decode_axles(contacts_of([extra]), GEOM)


def test_wheel_at_the_end_of_the_strip_is_an_error() -> None:
    a = axle(0.0, 2.1, 0.38, 0.3, 0.0)
    moved = TrueAxle(0.0, tuple((y + 0.4, w) for y, w in a.tyres))
    with pytest.raises(DecodeError, match="end of the strip"):
        decode_axles(contacts_of([moved]), GEOM)


def test_overlapping_axles_are_an_error() -> None:
    a1 = contacts_of([axle(0.0, 2.0, 0.0, 0.3, 0.0)])
    short = Contact(a1[0].left_m, a1[0].right_m, 0.0, 0.1, a1[0].first_switch, a1[0].last_switch)
    # the next axle's tyre arrives after one tyre left but while the other is still on the strip
    late = Contact(a1[0].left_m, a1[0].right_m, 0.15, 0.4, a1[0].first_switch, a1[0].last_switch)
    with pytest.raises(DecodeError, match="overlap in time"):
        decode_axles([short, a1[1], late], GEOM)


def test_one_sided_dual_and_lone_tyre_are_errors() -> None:
    a = axle(0.0, 1.83, 0.33, 0.25, 0.0)
    with pytest.raises(DecodeError, match="2 tyre\\(s\\) on the left and 1"):
        decode_axles(contacts_of([TrueAxle(0.0, a.tyres[:3])]), GEOM)
    with pytest.raises(DecodeError, match="one tyre only"):
        decode_axles(contacts_of([TrueAxle(0.0, a.tyres[:1])]), GEOM)


def test_more_than_three_groups_is_an_error() -> None:
    axles = [axle(x, 2.0, 0.0, 0.3, 0.0) for x in (0.0, 5.0, 10.0, 15.0)]
    with pytest.raises(DecodeError, match="4 axle groups"):
        decode_groups(contacts_of(axles), GEOM)


def test_given_speed_overrides_the_estimate() -> None:
    cs = contacts_of([axle(0.0, 2.0, 0.0, 0.3, 0.0), axle(1.3, 2.0, 0.0, 0.3, 0.0)], speed_mps=1.0)
    # a wrong contact length gives a wrong spacing; the measured speed gives the right one
    bad = decode_groups(cs, GEOM, contact_length_m=0.5)
    assert len(bad) == 2
    good = decode_groups(cs, GEOM, contact_length_m=0.5, speed_mps=1.0)
    assert len(good) == 1 and good[0].axles[1].spacing_to_previous_m == pytest.approx(1.3)
