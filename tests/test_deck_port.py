"""HardwareDeckPort's commands after a quick stop, over a recording fake drive (the end-to-end check on the
simulated deck is tests/test_deck_port_trip_sim.py): nothing that could drive the jacks goes out before the drive
has reported them at rest, and jacks that do not come to rest leave the drive disabled with a clear error."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace
from typing import Any

import pytest

from drivers.cia402 import Cia402State
from drivers.errors import DeviceTimeout
from drivers.kinematics import DeckGeometry, DeckKinematics
from model.units import DEG
from station.deck_port import QUICK_STOP_REST_S, HardwareDeckPort

KIN = DeckKinematics(DeckGeometry())


class FakeDrive:
    """Records every call in order; ``at_rest``: what wait_at_rest does (True returns, False times out)."""

    max_velocity_m_s = 0.02

    def __init__(self, at_rest: bool = True) -> None:
        self.calls: list[str] = []
        self.state = Cia402State.OPERATION_ENABLED
        self.at_rest = at_rest
        self.done = threading.Event()

    def add_listener(self, cb: Any) -> None:
        pass

    def quick_stop(self) -> None:
        self.calls.append("quick_stop")
        self.state = Cia402State.QUICK_STOP_ACTIVE

    def wait_at_rest(self, timeout_s: float) -> None:
        self.calls.append(f"wait_at_rest {timeout_s:g}")
        if not self.at_rest:
            raise DeviceTimeout("drive", "the jacks are not at rest 2.0 s after the quick stop (QUICK STOP ACTIVE)")
        self.state = Cia402State.SWITCH_ON_DISABLED

    def disable(self) -> None:
        self.calls.append("disable")
        self.state = Cia402State.SWITCH_ON_DISABLED
        self.done.set()

    def enable(self) -> None:
        self.calls.append("enable")
        self.state = Cia402State.OPERATION_ENABLED

    def stop(self) -> None:
        self.calls.append("stop")

    def set_velocity(self, v: float) -> None:
        self.calls.append(f"set_velocity {'down' if v < 0 else 'up'}")
        self.done.set()


def _port(drive: FakeDrive) -> HardwareDeckPort:
    quiet = SimpleNamespace(add_listener=lambda cb: None, add_event_listener=lambda cb: None)
    hw = SimpleNamespace(kinematics=KIN, clock=None, drive=drive, inclinometer=quiet, strip=quiet, loadcells=quiet)
    return HardwareDeckPort(hw, max_angle_rad=7.5 * DEG, scale_length_m=8.0)


@pytest.mark.parametrize("seen_in", ["OPERATION ENABLED", "QUICK STOP ACTIVE"])
def test_a_trip_lowers_only_after_the_jacks_are_at_rest(seen_in: str) -> None:
    """Whether the port has seen the quick stop's statusword yet or not, the lowering waits for rest first."""
    drive = FakeDrive()
    port = _port(drive)
    try:
        port.stop_now()
        drive.state = Cia402State(seen_in)
        port.lower(0.25 * DEG)
        assert drive.done.wait(10.0)
        assert drive.calls == ["quick_stop", f"wait_at_rest {QUICK_STOP_REST_S:g}", "enable", "set_velocity down"]
        assert not port.command_errors
        drive.calls.clear()
        drive.done.clear()
        port.lower(0.25 * DEG)  # no quick stop since: no wait
        assert drive.done.wait(10.0)
        assert drive.calls == ["set_velocity down"]
    finally:
        port.close()


def test_jacks_not_at_rest_after_a_quick_stop_disable_the_drive_and_say_so() -> None:
    drive = FakeDrive(at_rest=False)
    port = _port(drive)
    try:
        port.stop_now()
        port.lower(0.25 * DEG)
        assert drive.done.wait(10.0)
        end = time.monotonic() + 10.0  # the error is recorded just after the disable
        while not port.command_errors and time.monotonic() < end:
            time.sleep(0.01)
        assert drive.calls == ["quick_stop", f"wait_at_rest {QUICK_STOP_REST_S:g}", "disable"]
        assert len(port.command_errors) == 1
        msg = port.command_errors[0]
        assert msg.startswith("lower: drive:") and "not at rest" in msg and "drive disabled, its brake holds" in msg
        assert "check the drive's quick stop" in msg
    finally:
        port.close()


def test_a_hold_after_a_trip_sends_no_stop_that_would_end_the_quick_stop() -> None:
    drive = FakeDrive()
    port = _port(drive)
    try:
        port.stop_now()
        port.hold()
        port.disable_drive()
        assert drive.done.wait(10.0)
        assert drive.calls == ["quick_stop", f"wait_at_rest {QUICK_STOP_REST_S:g}", "disable"]
    finally:
        port.close()
