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

    def stop_master_heartbeat(self) -> None:
        self.calls.append("stop_master_heartbeat")

    def nmt_stop(self) -> None:
        self.calls.append("nmt_stop")


def _port(drive: FakeDrive) -> HardwareDeckPort:
    quiet = SimpleNamespace(add_listener=lambda cb: None, add_event_listener=lambda cb: None)
    safe_stop = SimpleNamespace(name="none", wired=False, trip=lambda reason: drive.calls.append("safe_stop_output"))
    hw = SimpleNamespace(
        kinematics=KIN, clock=None, drive=drive, inclinometer=quiet, strip=quiet, loadcells=quiet, safe_stop=safe_stop
    )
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
        # every channel left: disabled, the station's heartbeat stopped (the drive's watchdog), NMT stop, the
        # safe-stop output; then the quick stop once more, after the command's own frames
        rest = f"wait_at_rest {QUICK_STOP_REST_S:g}"
        expected = ["quick_stop", rest, "disable", "stop_master_heartbeat", "nmt_stop", "safe_stop_output"]
        while drive.calls != [*expected, "quick_stop"] and time.monotonic() < end:
            time.sleep(0.01)
        assert drive.calls == [*expected, "quick_stop"]
        assert len(port.command_errors) == 1
        msg = port.command_errors[0]
        assert msg.startswith("lower: drive:") and "not at rest" in msg and "drive disabled, its brake holds" in msg
        assert "check the drive's quick stop" in msg and "NMT stop sent" in msg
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


def test_a_quick_stop_overtaken_by_a_running_tilt_command_is_sent_again_after_its_frames() -> None:
    """The monitor's quick stop can land while the command thread is inside a tilt command; that command's own
    velocity frame (ENABLE OPERATION) would then leave QUICK STOP ACTIVE (CiA 402 transition 16) and drive the
    deck on: the port sends the quick stop again after it, before the trip's lowering runs."""
    drive = FakeDrive()
    inside, go_on = threading.Event(), threading.Event()
    plain_set_velocity = drive.set_velocity

    def slow_set_velocity(v: float) -> None:
        inside.set()
        assert go_on.wait(10.0)
        plain_set_velocity(v)

    drive.set_velocity = slow_set_velocity  # type: ignore[method-assign]
    port = _port(drive)
    try:
        port.command_tilt_rate(0.25 * DEG)
        assert inside.wait(10.0)
        port.stop_now()  # the trip, from the monitor's thread, while the tilt command sends its frame
        drive.done.clear()
        go_on.set()
        port.lower(0.25 * DEG)
        end = time.monotonic() + 10.0
        while drive.calls[-1:] != ["set_velocity down"] and time.monotonic() < end:
            time.sleep(0.01)
        rest = f"wait_at_rest {QUICK_STOP_REST_S:g}"
        assert drive.calls == ["quick_stop", "set_velocity up", "quick_stop", rest, "enable", "set_velocity down"]
    finally:
        port.close()


def test_a_failed_deck_command_becomes_a_fault_event_of_the_inspection() -> None:
    """Every fault leaves a logged event: the inspection's watchdog tick turns the command thread's errors into
    fault events, each once."""
    from tests.test_sequencer import FakeDeck, make_inspection

    deck = FakeDeck()
    deck.command_errors = []  # type: ignore[attr-defined]
    insp = make_inspection(deck)
    try:
        deck.command_errors.append("lower: drive: the jacks are not at rest 2.0 s after the quick stop")  # type: ignore[attr-defined]
        insp.tick()
        insp.tick()
        texts = [e.text for e in insp.snapshot().events if e.kind == "fault"]
        assert texts == ["deck command failed: lower: drive: the jacks are not at rest 2.0 s after the quick stop"]
    finally:
        insp.close()
