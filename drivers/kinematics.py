"""Jack stroke <-> deck angle: a pure transform with its inverse, from the deck geometry.

Frame (a section across the deck, lateral tilt): the pivot at the origin, x towards the jack, y up. The jack is
attached to the deck at ``(lever_arm_m, 0)`` when level and stands on the ground at
``(jack_base_x_m, jack_base_y_m)`` (y < 0). Raising the high side turns the attachment about the pivot by the
deck angle theta (rad, positive = high side up). The jack's length is the side opposite the pivot in the triangle
pivot-attachment-base; the stroke reading is the length offset so that the level deck reads ``stroke_at_level_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DeckGeometry:
    """Deck geometry in m: pivot-to-attachment lever arm, jack base position, stroke reading at level."""

    lever_arm_m: float = 2.0
    jack_base_x_m: float = 2.0
    jack_base_y_m: float = -1.2
    stroke_at_level_m: float = 0.1

    def __post_init__(self) -> None:
        if self.lever_arm_m <= 0:
            raise ValueError(f"deck.lever_arm_m must be > 0, got {self.lever_arm_m}")
        if self.jack_base_y_m >= 0:
            raise ValueError(f"deck.jack_base_y_m must be < 0 (base below the pivot), got {self.jack_base_y_m}")
        if self.stroke_at_level_m < 0:
            raise ValueError(f"deck.stroke_at_level_m must be >= 0, got {self.stroke_at_level_m}")


class DeckKinematics:
    """angle_rad = f(stroke_m) from the triangle, and its inverse; rates through the Jacobian."""

    def __init__(self, geometry: DeckGeometry) -> None:
        g = geometry
        self.geometry = g
        self._L = g.lever_arm_m
        self._d = math.hypot(g.jack_base_x_m, g.jack_base_y_m)
        self._beta = math.atan2(g.jack_base_y_m, g.jack_base_x_m)  # angle of pivot->base, < 0
        self._len_level = self._length(0.0)

    def _length(self, angle_rad: float) -> float:
        phi = angle_rad - self._beta
        return math.sqrt(self._L**2 + self._d**2 - 2.0 * self._L * self._d * math.cos(phi))

    def stroke_from_angle(self, angle_rad: float) -> float:
        """Jack stroke reading in m for a deck angle in rad (valid for angle - beta in [0, pi])."""
        return self._length(angle_rad) - self._len_level + self.geometry.stroke_at_level_m

    def angle_from_stroke(self, stroke_m: float) -> float:
        """Deck angle in rad for a jack stroke reading in m; ``ValueError`` if the triangle cannot close."""
        length = stroke_m - self.geometry.stroke_at_level_m + self._len_level
        c = (self._L**2 + self._d**2 - length**2) / (2.0 * self._L * self._d)
        if not -1.0 <= c <= 1.0:
            raise ValueError(f"jack stroke {stroke_m:.4f} m is outside the deck geometry's reach")
        return self._beta + math.acos(c)

    def stroke_per_angle(self, angle_rad: float) -> float:
        """d stroke / d angle in m/rad at a deck angle."""
        phi = angle_rad - self._beta
        return self._L * self._d * math.sin(phi) / self._length(angle_rad)

    def jack_velocity_for_rate(self, angle_rad: float, rate_rad_s: float) -> float:
        """Jack velocity in m/s that gives a deck rate in rad/s at a deck angle."""
        return self.stroke_per_angle(angle_rad) * rate_rad_s

    def rate_for_jack_velocity(self, angle_rad: float, velocity_m_s: float) -> float:
        """Deck rate in rad/s for a jack velocity in m/s at a deck angle."""
        return velocity_m_s / self.stroke_per_angle(angle_rad)
