"""The simulator's fault catalogue refuses what it cannot apply (issue 14 item 6): a mistyped target used to pass
validation and kill the physics thread at int(target)."""

from __future__ import annotations

import math

import pytest

from sim.faults import Fault, FaultConfigError, FaultKind, allowed_targets, fault_from_mapping


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"kind": "loadcell_dead", "target": "high_frnt"}, "high_frnt"),
        ({"kind": "loadcell_saturated", "target": "7"}, "'7'"),
        ({"kind": "device_silent", "target": "drives"}, "drives"),
        ({"kind": "drive_fault", "target": "inclinometer"}, "inclinometer"),
        ({"kind": "cargo_shift", "target": "tractor"}, "tractor"),
        ({"kind": "loadcell_noisy", "target": "low_rear", "sigma_n": math.inf}, "finite"),
        ({"kind": "vehicle_creep", "at_s": True}, "at_s"),
    ],
)
def test_a_fault_the_simulation_cannot_apply_is_refused(entry: dict[str, object], match: str) -> None:
    with pytest.raises(FaultConfigError, match=match):
        fault_from_mapping(entry, "scenario.faults[0]")


def test_a_live_injection_is_checked_too() -> None:
    with pytest.raises(FaultConfigError, match="high_frnt"):
        Fault(FaultKind.LOADCELL_DEAD, "high_frnt")


def test_every_kind_has_its_targets_and_the_defaults_pass() -> None:
    for kind in FaultKind:
        targets = allowed_targets(kind)
        assert targets
        for t in targets:
            assert Fault(kind, t).target == t
    assert "2" in allowed_targets(FaultKind.LOADCELL_DEAD) and "high_front" in allowed_targets(FaultKind.LOADCELL_DEAD)
    assert fault_from_mapping({"kind": "loadcell_dead", "target": 2}).target == "2"  # a channel number


class _NoLock:
    """A lock that must not be taken."""

    def __enter__(self) -> None:
        raise AssertionError("FaultState.active took the lock with no fault registered")

    def __exit__(self, *exc: object) -> None:
        return None


def test_active_answers_none_without_the_lock_when_no_fault_is_registered() -> None:
    from sim.faults import FaultState

    state = FaultState()
    real_lock = state._lock
    state._lock = _NoLock()  # type: ignore[assignment]
    for kind in FaultKind:
        assert state.active(kind) is None
        assert state.active(kind, "drive") is None
    assert not state.is_silent("drive")
    state._lock = real_lock
    creep = state.inject(Fault(FaultKind.VEHICLE_CREEP, "vehicle", 1.0, 2.0))
    noisy = state.inject(Fault(FaultKind.LOADCELL_NOISY, "low_rear"))  # from now (t = 0) on
    assert state.active(FaultKind.VEHICLE_CREEP) is None  # not yet
    assert state.active(FaultKind.LOADCELL_NOISY, "low_rear") is noisy
    assert state.active(FaultKind.LOADCELL_NOISY, "high_front") is None
    assert state.active(FaultKind.LOADCELL_NOISY) is noisy
    state.t_s = 1.5
    assert state.active(FaultKind.VEHICLE_CREEP) is creep
    state.t_s = 3.0
    assert state.active(FaultKind.VEHICLE_CREEP) is None  # over
    state.clear()
    state._lock = _NoLock()  # type: ignore[assignment]
    assert state.active(FaultKind.LOADCELL_NOISY, "low_rear") is None  # all cleared: none again, lock-free
