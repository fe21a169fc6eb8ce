"""The vehicle's motion along the deck: a pure model stepped in data time (no threads, no clock).

Deck frame: ``x`` along the deck in the direction of travel (m), ``y`` across it from the centreline (m,
the switch strip's lateral coordinate). The vehicle's own frame puts its front axle at 0 and every other axle
``behind_front_m`` behind it; tyre lateral centres are from the vehicle centreline. The vehicle sits on the
deck at ``x_front_m`` with a lateral offset ``lateral_offset_m``.

A tyre closes the strip's switches under its width while its contact patch (``contact_patch_length_m`` long)
overlaps the strip (``width_m`` along travel); an axle is on the scale when its whole patch is on the pads.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

from drivers.strip_decoder import GROUP_NAMES, StripGeometry
from model.inputs import UserInputError

logger = logging.getLogger(__name__)

STANDSTILL_MPS = 1e-4  # below this the vehicle is at standstill, m/s
ARRIVE_TOL_M = 1e-3  # drive_to() stops within this distance of its target, m


class LayoutError(UserInputError):
    """An impossible axle layout; the message names the axle."""


@dataclass(frozen=True)
class TyreLayout:
    """One tyre: lateral centre from the vehicle centreline (m, + = right) and section width (m)."""

    centre_m: float
    width_m: float


@dataclass(frozen=True)
class AxleLayout:
    """One axle: its group, distance behind the front axle (m) and its tyres (left to right)."""

    group: str  # "front" | "tractor_rear" | "trailer"
    behind_front_m: float
    tyres: tuple[TyreLayout, ...]


def axle_tyres(inner_half_track_m: float, dual_spacing_m: float, tyre_width_m: float) -> tuple[TyreLayout, ...]:
    """Symmetric tyres of one axle from the roll model's T (m) and A (m, 0 = single tyres), left to right."""
    t, a, w = inner_half_track_m, dual_spacing_m, tyre_width_m
    if a <= 0:
        return (TyreLayout(-t, w), TyreLayout(t, w))
    return (TyreLayout(-t - a, w), TyreLayout(-t, w), TyreLayout(t, w), TyreLayout(t + a, w))


@dataclass(frozen=True)
class VehicleLayout:
    """Axles in order from the front, and the contact-patch length of its tyres (m)."""

    axles: tuple[AxleLayout, ...]
    contact_patch_length_m: float = 0.20

    def __post_init__(self) -> None:
        if not self.axles:
            raise LayoutError("vehicle layout: no axles")
        if not 0.05 <= self.contact_patch_length_m <= 0.5:
            raise LayoutError(
                f"vehicle layout: contact_patch_length_m must be 0.05..0.5 m, got {self.contact_patch_length_m!r}"
            )
        order = [GROUP_NAMES.index(a.group) if a.group in GROUP_NAMES else -1 for a in self.axles]
        for k, a in enumerate(self.axles):
            where = f"vehicle layout: axle {k + 1} ({a.group})"
            if order[k] < 0:
                raise LayoutError(f"{where}: group must be one of {', '.join(GROUP_NAMES)}")
            if k == 0 and a.behind_front_m != 0:
                raise LayoutError(f"{where}: the first axle is the front axle, behind_front_m must be 0")
            if k > 0 and not a.behind_front_m > self.axles[k - 1].behind_front_m + self.contact_patch_length_m:
                raise LayoutError(f"{where}: behind_front_m {a.behind_front_m:g} m must be beyond the axle before")
            if k > 0 and order[k] < order[k - 1]:
                raise LayoutError(f"{where}: groups must come in the order front, tractor_rear, trailer")
            if len(a.tyres) not in (2, 4):
                raise LayoutError(f"{where}: expected 2 (single) or 4 (dual) tyres, got {len(a.tyres)}")
            ys = [t.centre_m for t in a.tyres]
            if ys != sorted(ys):
                raise LayoutError(f"{where}: tyres must be listed left to right")
            for t1, t2 in zip(a.tyres, a.tyres[1:], strict=False):
                if t2.centre_m - t2.width_m / 2 <= t1.centre_m + t1.width_m / 2:
                    raise LayoutError(f"{where}: tyres at {t1.centre_m:+.3f} m and {t2.centre_m:+.3f} m overlap")
            for t in a.tyres:
                if not 0.1 <= t.width_m <= 0.6:
                    raise LayoutError(f"{where}: tyre width {t.width_m:g} m is outside 0.1..0.6 m")

    def group_axles(self, group: str) -> tuple[int, ...]:
        """Indices of the axles of a group."""
        return tuple(k for k, a in enumerate(self.axles) if a.group == group)

    @property
    def groups(self) -> tuple[str, ...]:
        """Group names present, front first."""
        return tuple(g for g in GROUP_NAMES if self.group_axles(g))


@dataclass(frozen=True)
class StripPlacement:
    """The switch strip on the deck: its centre along the deck (m), its own width along travel (m) and its
    lateral geometry."""

    x_m: float
    width_m: float = 0.02
    geometry: StripGeometry = field(default_factory=StripGeometry)


@dataclass(frozen=True)
class ScaleSection:
    """The weighing pads' extent along the deck, m."""

    start_m: float
    end_m: float

    @property
    def centre_m(self) -> float:
        return (self.start_m + self.end_m) / 2


class VehicleMotion:
    """A vehicle driven along the deck at a commanded speed, with an acceleration limit.

    ``drive(v)`` commands a speed, ``drive_to(x, v)`` drives the front axle to a position and stops there,
    ``stop()`` brakes, ``creep(v)`` injects a small uncommanded speed (the driver's foot off the brake during
    a tilt) that adds to the command until ``creep(0)``. ``step(dt_s)`` advances data time.
    """

    def __init__(
        self,
        layout: VehicleLayout,
        *,
        x_front_m: float = 0.0,
        lateral_offset_m: float = 0.0,
        max_accel_mps2: float = 0.8,
    ):
        if not max_accel_mps2 > 0:
            raise LayoutError(f"max_accel_mps2 must be positive, got {max_accel_mps2!r}")
        self.layout = layout
        self.x_front_m = x_front_m
        self.lateral_offset_m = lateral_offset_m
        self.max_accel_mps2 = max_accel_mps2
        self.speed_mps = 0.0
        self.t_s = 0.0
        self.commanded_mps = 0.0
        self.creep_mps = 0.0
        self._target_x_m: float | None = None
        # closed_switches' last answer: (x_front_m, lateral_offset_m, strip, switches)
        self._closed: tuple[float, float, StripPlacement | None, frozenset[int]] = (math.nan, 0.0, None, frozenset())

    # --- commands -----------------------------------------------------------------------
    def drive(self, speed_mps: float) -> None:
        """Command a steady speed, m/s (negative reverses)."""
        self._target_x_m = None
        self.commanded_mps = speed_mps

    def drive_to(self, x_front_m: float, speed_mps: float = 1.0) -> None:
        """Drive the front axle to ``x_front_m`` (m) at up to ``speed_mps`` (m/s) and stop there."""
        self._target_x_m = x_front_m
        self.commanded_mps = abs(speed_mps)

    def stop(self) -> None:
        """Brake to standstill at the acceleration limit."""
        self._target_x_m = None
        self.commanded_mps = 0.0

    def creep(self, speed_mps: float) -> None:
        """Inject an uncommanded speed, m/s (a fault for training; 0 ends it)."""
        self.creep_mps = speed_mps

    def set_lateral_offset(self, offset_m: float) -> None:
        """Where the vehicle centreline is across the deck, m from the deck centreline."""
        self.lateral_offset_m = offset_m

    @property
    def arrived(self) -> bool:
        """True when no drive_to() is pending."""
        return self._target_x_m is None

    def front_position_for_group(self, group: str, scale: ScaleSection | Any) -> float:
        """Front-axle position (m) that puts ``group`` alone on the scale pads, as near centred as possible.

        Falls back to the centred position when no position keeps the other axles off the pads (pads longer
        than the gap to the neighbouring axles): ``only_group_on_scale`` then tells."""
        idx = self.layout.group_axles(group)
        if not idx:
            raise LayoutError(f"the vehicle has no {group} group")
        axles = self.layout.axles
        half = self.layout.contact_patch_length_m / 2
        mid_behind = (axles[idx[0]].behind_front_m + axles[idx[-1]].behind_front_m) / 2
        centred = scale.centre_m + mid_behind
        if not hasattr(scale, "start_m"):  # only a centre is known
            return centred
        # x_front range with every axle of the group fully on the pads
        lo = scale.start_m + half + axles[idx[-1]].behind_front_m
        hi = scale.end_m - half + axles[idx[0]].behind_front_m
        for k, a in enumerate(axles):
            if k in idx:
                continue
            if a.behind_front_m < axles[idx[0]].behind_front_m:  # ahead of the group: must be past the pads
                lo = max(lo, scale.end_m + half + a.behind_front_m + ARRIVE_TOL_M)
            else:  # behind the group: must not have reached the pads
                hi = min(hi, scale.start_m - half + a.behind_front_m - ARRIVE_TOL_M)
        if lo > hi:
            return centred
        return min(max(centred, lo), hi)

    # --- stepping -----------------------------------------------------------------------
    def _target_speed(self) -> float:
        if self._target_x_m is None:
            return self.commanded_mps
        d = self._target_x_m - self.x_front_m
        # the speed from which braking at the limit stops exactly on the target
        v_brake = math.sqrt(2 * self.max_accel_mps2 * abs(d))
        return math.copysign(min(self.commanded_mps, v_brake), d)

    def step(self, dt_s: float) -> None:
        """Advance data time by ``dt_s`` (s > 0)."""
        if not dt_s > 0:
            raise ValueError(f"step: dt_s must be positive, got {dt_s!r}")
        target = self._target_speed() + self.creep_mps
        dv = max(-self.max_accel_mps2 * dt_s, min(self.max_accel_mps2 * dt_s, target - self.speed_mps))
        v0, v1 = self.speed_mps, self.speed_mps + dv
        self.x_front_m += (v0 + v1) / 2 * dt_s
        self.speed_mps = v1
        self.t_s += dt_s
        if self._target_x_m is not None:
            d = self._target_x_m - self.x_front_m
            if abs(d) < ARRIVE_TOL_M and abs(self.speed_mps) < self.max_accel_mps2 * dt_s * 2:
                self.x_front_m = self._target_x_m
                self.speed_mps = self.creep_mps if abs(self.creep_mps) > 0 else 0.0
                self._target_x_m = None
                self.commanded_mps = 0.0
                logger.debug("vehicle arrived at x_front = %.3f m", self.x_front_m)

    # --- observations -------------------------------------------------------------------
    @property
    def standstill(self) -> bool:
        return abs(self.speed_mps) < STANDSTILL_MPS

    def axle_x_m(self, k: int) -> float:
        """Position of axle ``k`` along the deck, m."""
        return self.x_front_m - self.layout.axles[k].behind_front_m

    def closed_switches(self, strip: StripPlacement) -> frozenset[int]:
        """The switches closed now by tyres whose contact patch overlaps the strip (the same object while the
        vehicle has not moved: the strip is scanned at 1 kHz)."""
        x, y0, s0, cached = self._closed
        if x == self.x_front_m and y0 == self.lateral_offset_m and s0 is strip:
            return cached
        half = (self.layout.contact_patch_length_m + strip.width_m) / 2
        closed: set[int] = set()
        for k, axle in enumerate(self.layout.axles):
            if abs(self.axle_x_m(k) - strip.x_m) >= half:
                continue
            for t in axle.tyres:
                y = self.lateral_offset_m + t.centre_m
                closed.update(strip.geometry.covered(y - t.width_m / 2, y + t.width_m / 2))
        out = frozenset(closed)
        self._closed = (self.x_front_m, self.lateral_offset_m, strip, out)
        return out

    def axles_on_scale(self, scale: ScaleSection) -> tuple[int, ...]:
        """Axles whose whole contact patch is on the pads."""
        half = self.layout.contact_patch_length_m / 2
        return tuple(
            k
            for k in range(len(self.layout.axles))
            if scale.start_m <= self.axle_x_m(k) - half and self.axle_x_m(k) + half <= scale.end_m
        )

    def axles_touching_scale(self, scale: ScaleSection) -> tuple[int, ...]:
        """Axles whose contact patch is at least partly on the pads."""
        half = self.layout.contact_patch_length_m / 2
        return tuple(
            k
            for k in range(len(self.layout.axles))
            if self.axle_x_m(k) + half > scale.start_m and self.axle_x_m(k) - half < scale.end_m
        )

    def groups_on_scale(self, scale: ScaleSection) -> tuple[str, ...]:
        """Groups whose every axle is fully on the pads (and no axle of another group touches them)."""
        on = set(self.axles_on_scale(scale))
        return tuple(g for g in self.layout.groups if set(self.layout.group_axles(g)) <= on)

    def only_group_on_scale(self, scale: ScaleSection) -> str | None:
        """The group alone on the pads (every axle of it fully on, no other axle touching), else None."""
        touching = set(self.axles_touching_scale(scale))
        for g in self.groups_on_scale(scale):
            if touching == set(self.layout.group_axles(g)):
                return g
        return None
