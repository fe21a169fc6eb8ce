"""One tilt pass's bookkeeping: the data time at which each of its phases began (``TiltPass``, phases named by
``TiltPhase``), the sample directions that follow from them, the check that its rows have no gap, and the quick
CG fit shown to the operator. Times s of data time, angles rad unless named _deg."""

from __future__ import annotations

import enum
from collections.abc import Iterable
from typing import Any

import numpy as np

from model.units import DEG

TILT_GAP_S = 0.25  # station s without a load row that has an angle: a silent load-cell or inclinometer stream


class TiltPhase(enum.Enum):
    """The phases of one tilt pass, in the order they can begin (values: the names the log's directions and the
    older string keys use)."""

    UP = "up"  # the deck tilts towards the target angle
    HOLD = "hold"  # the target angle reached: the deck holds
    LOWER = "lower"  # the first lowering command (the hold over, the operator's, an abort's, a recovery's)
    TRIP = "trip"  # a trip that keeps the samples so far (station.inspection.KEEP_TILT_ON)
    LEVEL_STOP = "level_stop"  # the deck level after a trip that lowers it: the drive disabled


class TiltPass:
    """When (s of data time) each phase of the current tilt pass began. A new pass begins with ``TiltPass(t_s)``;
    ``TiltPass()`` is no tilt (a recovery or an abort may still lower). ``build_when_level``: a trip kept the
    samples so far, and the tilt is built once the deck is level."""

    def __init__(self, up_s: float | None = None) -> None:
        self._t: dict[TiltPhase, float] = {} if up_s is None else {TiltPhase.UP: up_s}
        self.build_when_level = False

    def __contains__(self, phase: object) -> bool:
        """Whether ``phase`` has begun; a TiltPhase or its value ("level_stop")."""
        if isinstance(phase, str):
            try:
                phase = TiltPhase(phase)
            except ValueError:
                return False
        return phase in self._t

    def __repr__(self) -> str:
        marks = ", ".join(f"{p.value}={t:.3f}" for p, t in self._t.items())
        return f"TiltPass({marks}{', build when level' if self.build_when_level else ''})"

    def mark(self, phase: TiltPhase, t_s: float) -> None:
        """``phase`` began at ``t_s`` (again: the later time)."""
        self._t[phase] = t_s

    def mark_first(self, phase: TiltPhase, t_s: float) -> None:
        """``phase`` began at ``t_s`` unless it had begun already (the first lowering command counts)."""
        self._t.setdefault(phase, t_s)

    def unmark(self, phase: TiltPhase) -> None:
        """``phase`` has not begun (a new trip may end at level again)."""
        self._t.pop(phase, None)

    def at(self, phase: TiltPhase) -> float:
        """When ``phase`` began; KeyError if it has not."""
        return self._t[phase]

    def get(self, phase: TiltPhase, default: float) -> float:
        """When ``phase`` began, or ``default`` if it has not."""
        return self._t.get(phase, default)

    def directions(self, t_s: Iterable[float], t_end_s: float) -> tuple[str, ...]:
        """'up', 'hold' or 'down' for samples at ``t_s``: up until the hold (or the lowering, or the trip), hold
        until the lowering (or the trip), down after; a phase that has not begun starts at ``t_end_s``."""
        t_lower = self.get(TiltPhase.LOWER, self.get(TiltPhase.TRIP, t_end_s))
        t_hold = self.get(TiltPhase.HOLD, t_lower)
        return tuple("up" if t < t_hold else "hold" if t < t_lower else "down" for t in t_s)


def data_gap(t_s: np.ndarray, t0_s: float, t1_s: float) -> str | None:
    """Why the tilt rows (station times, s) do not cover [t0_s, t1_s] without a gap, or None when they do."""
    if len(t_s) == 0:
        return "no samples"
    edges = np.concatenate(([t0_s], t_s, [t1_s]))
    worst = float(np.max(np.diff(edges)))
    if worst > TILT_GAP_S:
        return f"{worst:.2f} s without load-cell or inclinometer data"
    return None


def tilt_fit_text(g: Any) -> str:
    """'; apparent CG 1.62 m +-0.03, fit rms 0.4%, rigid body ok' for a group's tilt (model.cg, the method the
    analysis uses), or '' when it cannot be fitted yet. Tells the operator at once whether the tilt is usable."""
    if g.tilt is None or len(g.tilt) < 10 or not g.axles:
        return ": too few samples"
    try:
        from model.cg import analyse_tilt

        t = g.tilt
        res = analyse_tilt(
            np.asarray(t.theta_deg) * DEG,
            np.asarray(t.high_n),
            np.asarray(t.low_n),
            float(np.mean([a.track_m for a in g.axles])),
            t_s=np.asarray(t.t_s),
            direction=[d if d in ("up", "down") else "up" for d in t.direction],
        )
        b = res.best
    except Exception as exc:  # noqa: BLE001 - a note for the operator; the analysis decides
        return f": no CG fit ({getattr(exc, 'user_message', exc)})"
    rigid = "rigid body ok" if b.rigid_body_ok else "rigid body NO (body rolled on its springs)"
    return f": apparent CG {b.z_m:.2f} m +-{b.stderr_m:.2f}, rms {b.residual_rms * 100:.1f}% of load, {rigid}"
