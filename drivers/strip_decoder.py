"""Track-width switch strip: pure decoding of switch images into tyre contacts, axles and axle groups.

No I/O. Lateral positions ``y`` are in m in the deck frame, measured across the deck from its centreline;
switch ``i`` has its centre at ``first_centre_m + i * pitch_m``. Times are in s on the device timebase.

A switch counts as closed when a tyre covers its centre, so a tyre edge is known to +/- pitch/2 and a tyre
centre (mean of its first and last closed switch centres) to better than +/- pitch/2. A dual centre is the
mean of two tyre centres, so the track (between dual centres) and the dual spacing (between the two tyre
centres of a pair, averaged over both sides) are each known to better than +/- one pitch: at 12 mm pitch
+/-0.7 % on a 1.7 m track and +/-4 % on a 0.30 m dual spacing (report, section 3.4).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from .errors import DeviceError

logger = logging.getLogger(__name__)

GROUP_NAMES = ("front", "tractor_rear", "trailer")  # same names as model/recording.py
DEFAULT_N_SWITCHES = 256
DEFAULT_PITCH_M = 0.012
DEFAULT_CONTACT_LENGTH_M = 0.22  # tyre contact-patch length (~0.20 m) plus the strip's own width along travel
DEFAULT_GROUP_GAP_M = 1.8  # axles closer than this belong to one group
DEFAULT_MAX_DUAL_SPACING_M = 0.6  # two tyres on one side further apart than this are not a dual pair
DEFAULT_MIN_TYRE_WIDTH_M = 0.10  # a run narrower than this is not a tyre (a stuck switch, a stone, a heel)
# Along the travel the strip is one line of switches: distances come from times and the speed, and the speed from
# the contact duration over the contact length (patch + strip width), which varies with the tyre and its load:
# 0.19-0.26 m for truck tyres, so +/-15% (95%) on every distance unless the contact length is known.
DEFAULT_CONTACT_LENGTH_PREC_REL = 0.15
DEFAULT_SCAN_PERIOD_S = 0.001  # the strip's scan period (EDS 0x2010 default 1 ms): the time resolution, s
# two consecutive axles whose speeds (from their contact durations) differ by more than this did not cross at a
# steady speed: the distance between them is not measured
DEFAULT_STEADY_SPEED_REL = 0.10
_HINT = "drive the vehicle over the strip again, slowly and steadily, along the middle of the deck"


class DecodeError(DeviceError):
    """The strip's contacts do not make a vehicle that can be measured; the message says why and what to do."""

    def __init__(self, message: str, hint: str = _HINT):
        super().__init__("strip", message, hint)


@dataclass(frozen=True)
class StripGeometry:
    """Where the switches are: ``n_switches`` at ``pitch_m`` (m), switch 0 centred at ``first_centre_m`` (m)."""

    n_switches: int = DEFAULT_N_SWITCHES
    pitch_m: float = DEFAULT_PITCH_M
    first_centre_m: float = -(DEFAULT_N_SWITCHES - 1) / 2 * DEFAULT_PITCH_M

    def __post_init__(self) -> None:
        if not isinstance(self.n_switches, int) or not 2 <= self.n_switches <= 4096:
            raise DecodeError(
                f"strip geometry: n_switches must be a whole number 2..4096, got {self.n_switches!r}",
                "fix the strip section of the station config",
            )
        if not (math.isfinite(self.pitch_m) and 0.001 <= self.pitch_m <= 0.1):
            raise DecodeError(
                f"strip geometry: pitch_m must be 0.001..0.1 m, got {self.pitch_m!r}",
                "fix the strip section of the station config",
            )
        if not math.isfinite(self.first_centre_m):
            raise DecodeError(
                "strip geometry: first_centre_m must be a finite number of metres",
                "fix the strip section of the station config",
            )

    @classmethod
    def centred(cls, n_switches: int = DEFAULT_N_SWITCHES, pitch_m: float = DEFAULT_PITCH_M) -> StripGeometry:
        """A strip centred on the deck centreline."""
        return cls(n_switches, pitch_m, -(n_switches - 1) / 2 * pitch_m)

    def centre_m(self, i: int) -> float:
        """Lateral position of the centre of switch ``i``, m."""
        return self.first_centre_m + i * self.pitch_m

    @property
    def left_end_m(self) -> float:
        """Lateral position of the outer edge of switch 0, m."""
        return self.first_centre_m - self.pitch_m / 2

    @property
    def right_end_m(self) -> float:
        """Lateral position of the outer edge of the last switch, m."""
        return self.centre_m(self.n_switches - 1) + self.pitch_m / 2

    def covered(self, left_m: float, right_m: float) -> range:
        """Switches whose centre lies within [left_m, right_m] (m): those a tyre spanning it closes."""
        lo = math.ceil((left_m - self.first_centre_m) / self.pitch_m - 1e-9)
        hi = math.floor((right_m - self.first_centre_m) / self.pitch_m + 1e-9)
        return range(max(lo, 0), min(hi, self.n_switches - 1) + 1)

    def run_extent_m(self, first: int, last: int) -> tuple[float, float]:
        """Lateral extent (left edge, right edge) of a run of closed switches first..last, m."""
        return self.centre_m(first) - self.pitch_m / 2, self.centre_m(last) + self.pitch_m / 2


def find_runs(closed: Iterable[int], bridge: int = 1) -> list[tuple[int, int]]:
    """Runs (first, last) of adjacent closed switches, sorted. Runs separated by at most ``bridge`` open
    switches are merged: one broken (stuck-open) switch must not split a tyre in two."""
    idx = sorted(set(closed))
    runs: list[tuple[int, int]] = []
    for i in idx:
        if runs and i - runs[-1][1] <= bridge + 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    return runs


@dataclass(frozen=True)
class Contact:
    """One tyre crossing the strip: lateral extent (m), time on and off (s, device time)."""

    left_m: float
    right_m: float
    t_on_s: float
    t_off_s: float
    first_switch: int = -1  # -1 when not known (contact given in metres only)
    last_switch: int = -1

    @property
    def centre_m(self) -> float:
        return (self.left_m + self.right_m) / 2

    @property
    def width_m(self) -> float:
        return self.right_m - self.left_m

    @property
    def duration_s(self) -> float:
        return self.t_off_s - self.t_on_s


@dataclass
class _Active:
    first: int
    last: int
    t_on_s: float
    t_last_s: float  # last image in which the run was seen


@dataclass
class ContactTracker:
    """Turns a stream of switch images (device time, closed set) into completed tyre contacts.

    A run that overlaps a run of the previous image continues it (its extent is the union of what was
    seen); a run that disappears ends its contact at the time of the first image without it. Runs narrower
    than ``min_tyre_width_m`` that stay closed longer than ``stuck_after_s`` mark their switches suspect
    (stuck closed); suspect switches are ignored while they stay closed.
    """

    geometry: StripGeometry = field(default_factory=StripGeometry)
    bridge: int = 1
    min_tyre_width_m: float = DEFAULT_MIN_TYRE_WIDTH_M
    stuck_after_s: float = 0.3
    suspect: set[int] = field(default_factory=set)
    rejected_narrow: int = 0  # contacts dropped for being narrower than a tyre
    _active: list[_Active] = field(default_factory=list)
    _last_t_s: float = -math.inf

    def feed(self, t_s: float, closed: Iterable[int]) -> list[Contact]:
        """Add one image; return the contacts that ended with it."""
        closed_set = set(closed)
        self.suspect &= closed_set  # a suspect switch that opened is trusted again
        runs = find_runs(closed_set - self.suspect, self.bridge)
        done: list[Contact] = []
        still: list[_Active] = []
        used = [False] * len(runs)
        for a in self._active:
            hits = [k for k, (f, l) in enumerate(runs) if f <= a.last and l >= a.first]
            if not hits:
                c = self._finish(a, t_s)
                if c is not None:
                    done.append(c)
                continue
            for k in hits:
                f, l = runs[k]
                a.first, a.last = min(a.first, f), max(a.last, l)
                used[k] = True
            a.t_last_s = t_s
            still.append(a)
        # two contacts grown into one run: keep one, with the union extent
        merged: list[_Active] = []
        for a in sorted(still, key=lambda a: a.first):
            if merged and a.first <= merged[-1].last:
                m = merged[-1]
                m.last, m.t_on_s = max(m.last, a.last), min(m.t_on_s, a.t_on_s)
            else:
                merged.append(a)
        for k, (f, l) in enumerate(runs):
            if not used[k]:
                merged.append(_Active(f, l, t_s, t_s))
        self._active = merged
        self._mark_stuck(t_s)
        self._last_t_s = t_s
        return done

    def _width_m(self, a: _Active) -> float:
        return (a.last - a.first + 1) * self.geometry.pitch_m

    def _mark_stuck(self, t_s: float) -> None:
        keep: list[_Active] = []
        for a in self._active:
            if self._width_m(a) < self.min_tyre_width_m and t_s - a.t_on_s > self.stuck_after_s:
                new = set(range(a.first, a.last + 1))
                logger.warning(
                    "strip: switch(es) %s closed for %.2f s without a tyre: suspect stuck", sorted(new), t_s - a.t_on_s
                )
                self.suspect |= new
            else:
                keep.append(a)
        self._active = keep

    def _finish(self, a: _Active, t_off_s: float) -> Contact | None:
        if self._width_m(a) < self.min_tyre_width_m:
            self.rejected_narrow += 1
            return None
        left, right = self.geometry.run_extent_m(a.first, a.last)
        return Contact(left, right, a.t_on_s, t_off_s, a.first, a.last)

    @property
    def active_count(self) -> int:
        """Runs closed right now (tyres on the strip)."""
        return len(self._active)


@dataclass(frozen=True)
class Tyre:
    """One tyre as seen on the strip: lateral centre and width, m."""

    centre_m: float
    width_m: float


@dataclass(frozen=True)
class DecodedAxle:
    """One axle: tyres on the left (negative y) and right side, sorted outer to inner, and its geometry (m)."""

    t_on_s: float  # mean arrival time of its tyres, s (device time)
    duration_s: float  # mean contact duration, s
    left: tuple[Tyre, ...]  # outer first
    right: tuple[Tyre, ...]  # outer first
    speed_mps: float  # speed used for its spacing, m/s
    spacing_to_previous_m: float | None = None  # within its group; None for a group's first axle
    # distance behind the vehicle's first axle and its 95% half-width (m), both None where it is not measured (a
    # stop or a change of speed between this axle and the first crossing the strip): ``position_note`` says why
    behind_front_m: float | None = None
    behind_front_precision_m: float | None = None
    position_note: str = ""

    @property
    def tyres_per_side(self) -> int:
        return len(self.left)

    @property
    def left_centre_m(self) -> float:
        """Centre of the left dual pair (or single tyre), m."""
        return sum(t.centre_m for t in self.left) / len(self.left)

    @property
    def right_centre_m(self) -> float:
        return sum(t.centre_m for t in self.right) / len(self.right)

    @property
    def track_m(self) -> float:
        """Between dual centres (report convention) or single-tyre centres, m."""
        return self.right_centre_m - self.left_centre_m

    @property
    def dual_spacing_m(self) -> float:
        """Centre to centre of the two tyres of a pair, mean of both sides; 0 for singles, m."""
        if self.tyres_per_side == 1:
            return 0.0
        return ((self.left[1].centre_m - self.left[0].centre_m) + (self.right[0].centre_m - self.right[1].centre_m)) / 2

    @property
    def inner_left_m(self) -> float:
        return self.left[-1].centre_m

    @property
    def inner_right_m(self) -> float:
        return self.right[-1].centre_m

    @property
    def inner_half_track_m(self) -> float:
        """Half distance between the inner tyre centres: the roll model's T, m."""
        return (self.inner_right_m - self.inner_left_m) / 2

    @property
    def offset_m(self) -> float:
        """Lateral offset of the axle centre from the deck centreline, m."""
        return (self.left_centre_m + self.right_centre_m) / 2

    def as_geometry_dict(self) -> dict[str, Any]:
        """Keyword arguments of model.recording.AxleGeometry: ``AxleGeometry(**axle.as_geometry_dict())``."""
        return {
            "track_m": self.track_m,
            "dual_spacing_m": self.dual_spacing_m,
            "tyres_per_side": self.tyres_per_side,
            "inner_half_track_m": self.inner_half_track_m,
            "spacing_to_previous_m": self.spacing_to_previous_m,
            "behind_front_m": self.behind_front_m,
            "behind_front_precision_m": self.behind_front_precision_m,
        }


@dataclass(frozen=True)
class DecodedGroup:
    """One axle group, in order of arrival: index 0 is the front axle(s)."""

    index: int
    name: str  # one of GROUP_NAMES
    axles: tuple[DecodedAxle, ...]


G = TypeVar("G")


def axle_geometries(group: DecodedGroup, factory: Callable[..., G]) -> tuple[G, ...]:
    """The group's axles as AxleGeometry objects: ``axle_geometries(group, AxleGeometry)`` (drivers may not
    import model/, so the station passes the class)."""
    return tuple(factory(**a.as_geometry_dict()) for a in group.axles)


def _cluster(contacts: Sequence[Contact]) -> list[list[Contact]]:
    """Contacts of one axle all overlap in time; a contact overlapping some but not all is an error."""
    axles: list[list[Contact]] = []
    for c in sorted(contacts, key=lambda c: (c.t_on_s, c.left_m)):
        if axles and c.t_on_s < min(x.t_off_s for x in axles[-1]):
            axles[-1].append(c)
        elif axles and c.t_on_s < max(x.t_off_s for x in axles[-1]):
            raise DecodeError(
                f"tyre contacts of two axles overlap in time near t = {c.t_on_s:.2f} s (a vehicle stopping or "
                "reversing on the strip, or axles too close to tell apart)"
            )
        else:
            axles.append([c])
    return axles


def _sides(cs: list[Contact], geometry: StripGeometry, max_dual_spacing_m: float) -> tuple[list[Tyre], list[Tyre]]:
    t = cs[0].t_on_s
    for c in cs:
        touches_end = (c.first_switch == 0 or c.last_switch == geometry.n_switches - 1) or (
            c.left_m <= geometry.left_end_m + 1e-9 or c.right_m >= geometry.right_end_m - 1e-9
        )
        if touches_end:
            raise DecodeError(
                f"a tyre of the axle at t = {t:.2f} s reaches the end of the strip ({c.centre_m:+.3f} m): its "
                "width and position are unknown (vehicle too far to one side)"
            )
    cs = sorted(cs, key=lambda c: c.centre_m)
    for a, b in zip(cs, cs[1:], strict=False):
        if b.left_m < a.right_m:
            raise DecodeError(
                f"two tyre contacts near t = {t:.2f} s overlap across the deck at {b.left_m:+.3f} m: two axles "
                "overlap in time on the strip"
            )
    if len(cs) < 2:
        raise DecodeError(f"the axle at t = {t:.2f} s shows one tyre only (a wheel off the strip?)")
    gaps = [b.centre_m - a.centre_m for a, b in zip(cs, cs[1:], strict=False)]
    k = max(range(len(gaps)), key=gaps.__getitem__)
    left = [Tyre(c.centre_m, c.width_m) for c in cs[: k + 1]]
    right = [Tyre(c.centre_m, c.width_m) for c in cs[k + 1 :]]
    for name, side in (("left", left), ("right", right)):
        if len(side) > 2:
            raise DecodeError(
                f"the axle at t = {t:.2f} s shows {len(side)} tyres on the {name} side (at most 2: a dual pair); "
                "a tyre with a broken tread, debris on the strip or a faulty switch"
            )
        if len(side) == 2 and side[1].centre_m - side[0].centre_m > max_dual_spacing_m:
            raise DecodeError(
                f"the axle at t = {t:.2f} s has two {name} tyres {side[1].centre_m - side[0].centre_m:.2f} m apart: "
                f"too far for a dual pair (max {max_dual_spacing_m:.2f} m)"
            )
    if len(left) != len(right):
        raise DecodeError(
            f"the axle at t = {t:.2f} s shows {len(left)} tyre(s) on the left and {len(right)} on the right "
            "(a tyre missed the strip or a switch is faulty)"
        )
    left.sort(key=lambda y: y.centre_m)  # outer (most negative) first
    right.sort(key=lambda y: -y.centre_m)  # outer (most positive) first
    return left, right


def decode_axles(
    contacts: Sequence[Contact],
    geometry: StripGeometry | None = None,
    *,
    speed_mps: float | None = None,
    contact_length_m: float = DEFAULT_CONTACT_LENGTH_M,
    max_dual_spacing_m: float = DEFAULT_MAX_DUAL_SPACING_M,
) -> list[DecodedAxle]:
    """Axles in order of arrival. Speed is ``speed_mps`` (m/s) if given, else estimated per axle from its
    contact duration: ``contact_length_m`` / duration. Spacings assume a steady speed between two axles.
    Raises DecodeError for a side with 3 tyres, a tyre at the end of the strip, axles overlapping in time."""
    geometry = geometry or StripGeometry()
    if speed_mps is not None and not (math.isfinite(speed_mps) and speed_mps > 0):
        raise DecodeError(f"speed must be a positive number of m/s, got {speed_mps!r}", "")
    out: list[DecodedAxle] = []
    for cs in _cluster(contacts):
        left, right = _sides(cs, geometry, max_dual_spacing_m)
        t_on = sum(c.t_on_s for c in cs) / len(cs)
        dur = sum(c.duration_s for c in cs) / len(cs)
        if speed_mps is not None:
            v = speed_mps
        elif dur > 0:
            v = contact_length_m / dur
        else:
            raise DecodeError(f"the axle at t = {t_on:.2f} s has contacts of zero duration: no speed estimate")
        out.append(DecodedAxle(t_on, dur, tuple(left), tuple(right), v))
    return out


@dataclass(frozen=True)
class AxlePosition:
    """An axle's distance behind the first axle (m) and its 95% half-width (m); None and a reason when the
    crossings between them were not steady."""

    behind_front_m: float | None
    precision_m: float | None
    note: str = ""


def _mid_s(a: DecodedAxle) -> float:
    """Time the axle's centre was over the strip, s (its tyres' mean arrival plus half the contact)."""
    return a.t_on_s + a.duration_s / 2


def axle_positions(
    axles: Sequence[DecodedAxle],
    *,
    stops_s: Sequence[tuple[float, float]] = (),
    contact_length_prec_rel: float = DEFAULT_CONTACT_LENGTH_PREC_REL,
    scan_period_s: float = DEFAULT_SCAN_PERIOD_S,
    steady_speed_rel: float = DEFAULT_STEADY_SPEED_REL,
    speed_given: bool = False,
) -> list[AxlePosition]:
    """Each axle's distance behind the first (m), from the times its centre crossed the strip and the speed:
    between two consecutive axles the mean of their speeds times the time between them (exact for a steady
    acceleration). 95% half-width from the contact length (``contact_length_prec_rel`` of every distance, one
    error for all), the contact durations' and crossing times' resolution (``scan_period_s``), and the speed
    change between the two axles (half of it, over their time apart). A step is not measured, and neither is any
    axle after it, when the two axles' speeds differ by more than ``steady_speed_rel`` (the vehicle braked or
    stopped on the strip) or the vehicle stood still between them (``stops_s``: intervals of device time, s, at
    rest, as the station saw on its pads). With ``speed_given`` (a measured speed) the speed is taken as exact.
    Axles whose contact lengths differ (a light steer axle's patch against a laden drive axle's) look like a change of
    speed: such a vehicle's distances are refused rather than guessed."""
    out: list[AxlePosition] = []
    pos, var_abs, broken = 0.0, 0.0, ""
    dur_rel = 0.0
    for k, a in enumerate(axles):
        if k == 0:
            out.append(AxlePosition(0.0, 0.0))
            continue
        prev = axles[k - 1]
        t0, t1 = _mid_s(prev), _mid_s(a)
        if not broken:
            v0, v1 = prev.speed_mps, a.speed_mps
            vm = (v0 + v1) / 2
            if any(s < t1 and e > t0 for s, e in stops_s):
                broken = (
                    f"the vehicle stood still between the axles crossing the strip at t = {t0:.2f} s and "
                    f"{t1:.2f} s: the distance between them is not measured"
                )
            elif abs(v1 - v0) > steady_speed_rel * vm:
                broken = (
                    f"the speed changed from {v0:.2f} to {v1:.2f} m/s between the axles crossing the strip at "
                    f"t = {t0:.2f} s and {t1:.2f} s (braking, or a stop on the strip): the distance between them "
                    "is not measured"
                )
            else:
                dt = t1 - t0
                pos += vm * dt
                # crossing times to one scan each; the speed change bounds how far the mean speed is off
                var_abs += (math.sqrt(2) * vm * scan_period_s) ** 2 + (abs(v1 - v0) / 2 * dt) ** 2
                if not speed_given:
                    dur = min(prev.duration_s, a.duration_s)
                    dur_rel = max(dur_rel, scan_period_s / dur if dur > 0 else math.inf)
        if broken:
            out.append(AxlePosition(None, None, broken))
            continue
        scale_rel = 0.0 if speed_given else math.hypot(contact_length_prec_rel, dur_rel)
        out.append(AxlePosition(pos, math.sqrt(var_abs + (pos * scale_rel) ** 2)))
    return out


def decode_groups(
    contacts: Sequence[Contact],
    geometry: StripGeometry | None = None,
    *,
    speed_mps: float | None = None,
    contact_length_m: float = DEFAULT_CONTACT_LENGTH_M,
    max_dual_spacing_m: float = DEFAULT_MAX_DUAL_SPACING_M,
    group_gap_m: float = DEFAULT_GROUP_GAP_M,
    stops_s: Sequence[tuple[float, float]] = (),
    contact_length_prec_rel: float = DEFAULT_CONTACT_LENGTH_PREC_REL,
    scan_period_s: float = DEFAULT_SCAN_PERIOD_S,
) -> list[DecodedGroup]:
    """Axles grouped by longitudinal spacing (< ``group_gap_m`` within a group), named in order of arrival
    front, tractor_rear, trailer. A stop between two axles lengthens their apparent spacing: pass the
    measured ``speed_mps`` if the vehicle does not cross the strip steadily. Each axle carries its distance
    behind the first axle with its precision (``axle_positions``; ``stops_s``: device-time intervals, s, in which
    the vehicle was seen at rest), or None and the reason where the crossings were not steady."""
    axles = decode_axles(
        contacts,
        geometry,
        speed_mps=speed_mps,
        contact_length_m=contact_length_m,
        max_dual_spacing_m=max_dual_spacing_m,
    )
    positions = axle_positions(
        axles,
        stops_s=stops_s,
        contact_length_prec_rel=contact_length_prec_rel,
        scan_period_s=scan_period_s,
        speed_given=speed_mps is not None,
    )
    axles = [
        replace(a, behind_front_m=p.behind_front_m, behind_front_precision_m=p.precision_m, position_note=p.note)
        for a, p in zip(axles, positions, strict=True)
    ]
    groups: list[list[DecodedAxle]] = []
    for k, a in enumerate(axles):
        if k == 0:
            groups.append([a])
            continue
        prev = axles[k - 1]
        # a stop only lengthens durations, so the faster of the two estimates is the better one
        v = speed_mps if speed_mps is not None else max(prev.speed_mps, a.speed_mps)
        spacing = v * (a.t_on_s - prev.t_on_s)
        if spacing < group_gap_m:
            groups[-1].append(replace(a, speed_mps=v, spacing_to_previous_m=spacing))
        else:
            groups.append([a])
    if len(groups) > len(GROUP_NAMES):
        raise DecodeError(
            f"{len(groups)} axle groups crossed the strip; this station measures at most {len(GROUP_NAMES)} "
            "(front, tractor rear, trailer)",
            "inspect one tractor-semitrailer at a time",
        )
    return [DecodedGroup(i, GROUP_NAMES[i], tuple(g)) for i, g in enumerate(groups)]
