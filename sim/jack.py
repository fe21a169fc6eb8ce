"""Simulated screw jack: velocity command with rate and acceleration limits, limit switches, jack-to-angle."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.kinematics import DeckKinematics


@dataclass
class JackLimits:
    """Jack limits in m, m/s, m/s^2; switch positions are stroke readings (m)."""

    max_velocity_m_s: float = 0.02
    max_accel_m_s2: float = 0.02
    lower_switch_m: float = 0.1005  # home: the deck rests level at stroke_at_level_m
    upper_switch_m: float = 0.372
    lower_stop_m: float = 0.1  # hard stops: the jack cannot travel past these
    upper_stop_m: float = 0.38


class Jack:
    """Jack stroke state stepped in data time; the drive sets ``command_velocity_m_s`` and the decel to use."""

    def __init__(self, kinematics: DeckKinematics, limits: JackLimits, position_m: float | None = None) -> None:
        self.kin = kinematics
        self.limits = limits
        self.position_m = kinematics.geometry.stroke_at_level_m if position_m is None else position_m
        self.velocity_m_s = 0.0
        self.command_velocity_m_s = 0.0
        self.decel_m_s2: float | None = None  # None: the profile acceleration; set for quick stop / fault reaction

    @property
    def lower_switch(self) -> bool:
        return self.position_m <= self.limits.lower_switch_m

    @property
    def upper_switch(self) -> bool:
        return self.position_m >= self.limits.upper_switch_m

    @property
    def angle_rad(self) -> float:
        """The deck angle in rad the jack stroke gives."""
        return self.kin.angle_from_stroke(self.position_m)

    def step(self, dt_s: float) -> None:
        lim = self.limits
        target = max(-lim.max_velocity_m_s, min(lim.max_velocity_m_s, self.command_velocity_m_s))
        # the drive stops motion into an active limit switch
        if (target < 0 and self.lower_switch) or (target > 0 and self.upper_switch):
            target = 0.0
        accel = self.decel_m_s2 if self.decel_m_s2 is not None else lim.max_accel_m_s2
        dv = target - self.velocity_m_s
        max_dv = accel * dt_s
        self.velocity_m_s += max(-max_dv, min(max_dv, dv))
        pos = self.position_m + self.velocity_m_s * dt_s
        if pos <= lim.lower_stop_m:
            pos, self.velocity_m_s = lim.lower_stop_m, max(0.0, self.velocity_m_s)
        elif pos >= lim.upper_stop_m:
            pos, self.velocity_m_s = lim.upper_stop_m, min(0.0, self.velocity_m_s)
        self.position_m = pos

    @property
    def at_rest(self) -> bool:
        return abs(self.velocity_m_s) < 1e-7
