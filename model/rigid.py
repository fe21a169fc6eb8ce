"""Rollover threshold of the rigid vehicle, axle by axle (docs/model.md, "Rigid limit").

With rigid tyres and suspensions the sprung masses do not shift, and with the fifth wheel and the tractor frame
acting as hinges (they carry forces but no roll moment) each axle group overturns on its own: its inside wheels
lift when the overturning moment of the masses it carries, a * sum(m z), reaches the restoring moment of its load
about the outside tyres. For duals of equal stiffness on a rigid axle the outside load is shared in proportion
to the tyres' distances from the inside inner tyre (the last to lift), which gives the effective arm
    d = T + A - 2 T A / (4 T + A)
from the axle centre (d = T for single tyres).
"""

from __future__ import annotations

from .vehicle import Vehicle


def effective_half_track(T: float, A: float) -> float:
    """Lever arm (m) of the axle load about the axle centre at inside-wheel lift on a rigid axle."""
    if A <= 0:
        return T
    return T + A - 2.0 * T * A / (4.0 * T + A)


def overturning_heights(v: Vehicle) -> tuple[float, float, float]:
    """Sum of mass x CG height (kg.m) of what each axle group carries with hinged joints."""
    m1 = v.WS1 * v.ZS1 + v.WFR * v.ZFR + v.WU1 * v.R1
    m2 = v.WS2 * v.ZS2 + v.W5 * v.Z5 - v.WFR * v.ZFR + v.WU2 * v.R2
    m3 = v.WS3 * v.ZS3 - v.W5 * v.Z5 + v.WU3 * v.R3
    return m1, m2, m3


def restoring_moments(v: Vehicle) -> tuple[float, float, float]:
    """Each axle group's load times its effective arm about its outside tyres (the rigid restoring moment)."""
    loads = (v.WAXL1, v.WAXL2, v.WAXL3)
    arms = (effective_half_track(v.T1, v.A1), effective_half_track(v.T2, v.A2), effective_half_track(v.T3, v.A3))
    return tuple(w * d for w, d in zip(loads, arms, strict=True))  # type: ignore[return-value]


def rigid_axle_thresholds(v: Vehicle) -> tuple[float, float, float]:
    """Lateral acceleration (g) at which each axle group's inside wheels lift, rigid vehicle, hinged joints."""
    return tuple(r / m for r, m in zip(restoring_moments(v), overturning_heights(v), strict=True))  # type: ignore[return-value]


def rigid_threshold(v: Vehicle) -> tuple[float, int]:
    """(threshold g, lifting axle 1-3) of the rigid vehicle."""
    a = rigid_axle_thresholds(v)
    k = min(range(3), key=lambda i: a[i])
    return a[k], k + 1
