"""Fault catalogue of the simulated deck: injectable from config (scenario ``[[faults]]``) or live.

A fault has a kind, a target (device or load-cell pad/channel), a start in data time (None = now) and an optional
duration (None = until cleared), plus kind-specific parameters. The world and the simulated devices ask
``FaultState.active(kind, target)`` every step.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from model.inputs import UserInputError


class FaultKind(Enum):
    DEVICE_SILENT = "device_silent"  # target: drive | inclinometer | strip | loadcells; heartbeat and data stop
    DRIVE_FAULT = "drive_fault"  # params: code (EMCY error code, default 0x2310 overcurrent)
    INCLINOMETER_STUCK = "inclinometer_stuck"  # the output freezes at its current value
    INCLINOMETER_JUMP = "inclinometer_jump"  # params: jump_deg (default 1.0), a step added to the output
    LOADCELL_DEAD = "loadcell_dead"  # target: pad name or channel number; reads 0 with channel fault
    LOADCELL_SATURATED = "loadcell_saturated"  # reads full scale with overload
    LOADCELL_NOISY = "loadcell_noisy"  # params: sigma_n (default 2000 N)
    SERIAL_CRC_ERRORS = "serial_crc_errors"  # params: rate (fraction of frames corrupted, default 0.2)
    SERIAL_DROPOUT = "serial_dropout"  # no frames at all
    VEHICLE_CREEP = "vehicle_creep"  # params: speed_m_s (default 0.02)
    CARGO_SHIFT = "cargo_shift"  # params: dy_m (lateral CG shift, default 0.1), dz_m (default 0)


DEVICES = ("drive", "inclinometer", "strip", "loadcells")
PADS = ("high_front", "high_rear", "low_front", "low_rear")  # load-cell targets by pad corner ...
CHANNELS = ("0", "1", "2", "3")  # ... or by indicator channel
CARGO_GROUPS = ("front", "tractor_rear", "trailer")
_LOADCELL_KINDS = frozenset({"loadcell_dead", "loadcell_saturated", "loadcell_noisy"})
_DEFAULT_TARGET = {
    FaultKind.DRIVE_FAULT: "drive",
    FaultKind.INCLINOMETER_STUCK: "inclinometer",
    FaultKind.INCLINOMETER_JUMP: "inclinometer",
    FaultKind.SERIAL_CRC_ERRORS: "loadcells",
    FaultKind.SERIAL_DROPOUT: "loadcells",
    FaultKind.VEHICLE_CREEP: "vehicle",
    FaultKind.CARGO_SHIFT: "vehicle",
}


def allowed_targets(kind: FaultKind) -> tuple[str, ...]:
    """The targets a fault of ``kind`` can have: anything else is refused before it reaches the physics."""
    if kind is FaultKind.DEVICE_SILENT:
        return DEVICES
    if kind.value in _LOADCELL_KINDS:
        return PADS + CHANNELS
    if kind is FaultKind.CARGO_SHIFT:
        return ("vehicle", *CARGO_GROUPS)
    return (_DEFAULT_TARGET[kind],)


class FaultConfigError(UserInputError):
    """A fault description that cannot be used; the message names the entry and the key."""


@dataclass(frozen=True)
class Fault:
    """One fault: times in s of data time."""

    kind: FaultKind
    target: str
    start_s: float | None = None
    duration_s: float | None = None
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.kind, FaultKind):
            raise FaultConfigError(f"fault kind {self.kind!r} is not one of {', '.join(k.value for k in FaultKind)}")
        allowed = allowed_targets(self.kind)
        if self.target not in allowed:
            raise FaultConfigError(
                f"{self.kind.value}: target {self.target!r} is not known; use one of {', '.join(allowed)}"
            )
        for key, val in (("at_s", self.start_s), ("duration_s", self.duration_s)):
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise FaultConfigError(f"{self.kind.value}.{key}: expected a number >= 0, got {val!r}")
        for k, v in self.params.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise FaultConfigError(f"{self.kind.value}.{k}: expected a finite number, got {v!r}")

    def param(self, name: str, default: float) -> float:
        return float(self.params.get(name, default))

    def active_at(self, t_s: float) -> bool:
        start = self.start_s if self.start_s is not None else float("-inf")
        if t_s < start:
            return False
        return self.duration_s is None or t_s < start + self.duration_s


def fault_from_mapping(data: Mapping[str, Any], where: str = "fault") -> Fault:
    """Build a fault from a TOML table: kind, target, at_s, duration_s, and parameters."""
    if "kind" not in data:
        raise FaultConfigError(f"{where}: missing key 'kind' (one of {', '.join(k.value for k in FaultKind)})")
    try:
        kind = FaultKind(data["kind"])
    except ValueError:
        raise FaultConfigError(
            f"{where}.kind: unknown fault {data['kind']!r}; use one of {', '.join(k.value for k in FaultKind)}"
        ) from None
    target = str(data.get("target", _DEFAULT_TARGET.get(kind, "")))
    if not target:
        raise FaultConfigError(f"{where}.target: {kind.value} needs a target")
    if target not in allowed_targets(kind):
        what = "a device" if kind is FaultKind.DEVICE_SILENT else f"a target of {kind.value}"
        raise FaultConfigError(
            f"{where}.target: {target!r} is not {what}; use one of {', '.join(allowed_targets(kind))}"
        )
    params: dict[str, float] = {}
    for k, v in data.items():
        if k in ("kind", "target", "at_s", "duration_s"):
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise FaultConfigError(f"{where}.{k}: expected a finite number, got {v!r}")
        params[k] = float(v)
    at = data.get("at_s")
    dur = data.get("duration_s")
    for key, val in (("at_s", at), ("duration_s", dur)):
        if val is not None and (not isinstance(val, (int, float)) or isinstance(val, bool) or not val >= 0):
            raise FaultConfigError(f"{where}.{key}: expected a number >= 0, got {val!r}")
    return Fault(kind, target, None if at is None else float(at), None if dur is None else float(dur), params)


class FaultState:
    """The faults injected in a world; thread-safe (the physics thread reads, an instructor injects)."""

    def __init__(self, faults: Iterable[Fault] = ()) -> None:
        self._lock = threading.Lock()
        self._faults: list[Fault] = list(faults)
        self.t_s = 0.0  # the world's data time, updated every step

    def inject(self, fault: Fault) -> Fault:
        """Add a fault; a fault without start begins at the current data time."""
        if fault.start_s is None:
            fault = Fault(fault.kind, fault.target, self.t_s, fault.duration_s, dict(fault.params))
        with self._lock:
            self._faults.append(fault)
        return fault

    def clear(self, kind: FaultKind | None = None, target: str | None = None) -> None:
        """Remove faults of a kind and/or target (all faults with no arguments)."""
        with self._lock:
            self._faults = [
                f
                for f in self._faults
                if not ((kind is None or f.kind is kind) and (target is None or f.target == target))
            ]

    def active(self, kind: FaultKind, target: str | None = None) -> Fault | None:
        """The first active fault of a kind (and target), or None."""
        if not self._faults:  # asked ~6 times a physics step: no lock while nothing was ever registered or all cleared
            return None
        t = self.t_s
        with self._lock:
            for f in self._faults:
                if f.kind is kind and (target is None or f.target == target) and f.active_at(t):
                    return f
        return None

    def is_silent(self, device: str) -> bool:
        return self.active(FaultKind.DEVICE_SILENT, device) is not None

    def all(self) -> list[Fault]:
        with self._lock:
            return list(self._faults)
