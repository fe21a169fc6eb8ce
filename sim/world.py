"""ONE physical model of the simulated deck, stepped in data time (1 kHz by default).

It holds the jack (moved by the simulated drive), the deck angle from the jack-to-angle transform, the
inclinometer's sensor element (mounting offset + first-order lag of the true angle), the vehicle on the deck
(optional: sim/vehicle_motion.py), the pad loads (tare, plus the vehicle's loads from a pad-load model when there
is one), and the fault state. Devices read it; only the physics thread steps it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drivers.kinematics import DeckKinematics
from sim.faults import FaultKind, FaultState
from sim.jack import Jack

PadLoadModel = Callable[["World"], tuple[float, float, float, float]]  # (high_front, high_rear, low_front, low_rear)


@dataclass
class InclinometerMount:
    """Mounting offset in rad (the sensor's zero error on the deck) and its first-order lag in s of data time."""

    offset_rad: float = math.radians(0.05)
    tau_s: float = 0.05


@dataclass
class PadTare:
    """Empty-pad loads in N (the pad's own weight on its two cells)."""

    high_n: float = 8000.0
    low_n: float = 8000.0


@dataclass
class Truth:
    """The world's true values at one data time (what tests compare against)."""

    t_s: float
    jack_position_m: float
    jack_velocity_m_s: float
    deck_angle_rad: float
    inclinometer_element_rad: float
    lower_switch: bool
    upper_switch: bool
    pad_loads_n: tuple[float, float, float, float]
    vehicle_x_front_m: float | None
    active_faults: list[str] = field(default_factory=list)


class World:
    """The deck's physics in data time."""

    def __init__(
        self,
        kinematics: DeckKinematics,
        jack: Jack,
        faults: FaultState,
        *,
        mount: InclinometerMount | None = None,
        tare: PadTare | None = None,
        vehicle: Any = None,
        pad_load_model: PadLoadModel | None = None,
    ) -> None:
        self.kin = kinematics
        self.jack = jack
        self.faults = faults
        self.mount = mount or InclinometerMount()
        self.tare = tare or PadTare()
        self.vehicle = vehicle
        self.pad_load_model = pad_load_model
        self.t_s = 0.0
        self.deck_angle_rad = jack.angle_rad
        self.inclinometer_element_rad = self.deck_angle_rad + self.mount.offset_rad
        self._creeping = False
        self._cargo_fault: object | None = None
        # called with the CARGO_SHIFT fault when one starts and None when it ends (the pad-load model applies it)
        self.cargo_shift_hook: Callable[[Any], None] | None = None

    def step(self, dt_s: float) -> None:
        """Advance data time by dt_s."""
        self.t_s += dt_s
        self.faults.t_s = self.t_s
        self.jack.step(dt_s)
        self.deck_angle_rad = self.jack.angle_rad
        target = self.deck_angle_rad + self.mount.offset_rad
        a = dt_s / (self.mount.tau_s + dt_s) if self.mount.tau_s > 0 else 1.0
        self.inclinometer_element_rad += a * (target - self.inclinometer_element_rad)
        if self.vehicle is not None:
            creep = self.faults.active(FaultKind.VEHICLE_CREEP)
            if (creep is not None) != self._creeping:
                self._creeping = creep is not None
                self.vehicle.creep(creep.param("speed_m_s", 0.02) if creep is not None else 0.0)
            self.vehicle.step(dt_s)
        shift = self.faults.active(FaultKind.CARGO_SHIFT)
        if shift is not self._cargo_fault:
            self._cargo_fault = shift
            if self.cargo_shift_hook is not None:
                self.cargo_shift_hook(shift)

    def pad_loads_n(self) -> tuple[float, float, float, float]:
        """Cell loads in N: (high_front, high_rear, low_front, low_rear), tare included."""
        if self.pad_load_model is not None:
            return self.pad_load_model(self)
        h, lo = self.tare.high_n / 2.0, self.tare.low_n / 2.0
        return (h, h, lo, lo)

    def truth(self) -> Truth:
        return Truth(
            t_s=self.t_s,
            jack_position_m=self.jack.position_m,
            jack_velocity_m_s=self.jack.velocity_m_s,
            deck_angle_rad=self.deck_angle_rad,
            inclinometer_element_rad=self.inclinometer_element_rad,
            lower_switch=self.jack.lower_switch,
            upper_switch=self.jack.upper_switch,
            pad_loads_n=self.pad_loads_n(),
            vehicle_x_front_m=None if self.vehicle is None else float(self.vehicle.x_front_m),
            active_faults=[f"{f.kind.value}:{f.target}" for f in self.faults.all() if f.active_at(self.t_s)],
        )
