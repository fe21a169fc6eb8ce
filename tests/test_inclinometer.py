"""Inclinometer driver: scripted frames and end to end against the simulated sensor."""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator

import canopen
import pytest

from drivers.errors import DeviceError, DeviceFault, HeartbeatLost
from drivers.inclinometer import Inclinometer
from sim.deck import SimDeck, SimDeckConfig
from sim.faults import Fault, FaultKind
from tests.test_jack_drive import ScriptedPeer, scripted_network


@pytest.fixture
def scripted() -> Iterator[tuple[Inclinometer, ScriptedPeer]]:
    with scripted_network("incl") as (net, peer):
        incl = Inclinometer(net, 16, stuck_samples=5)
        yield incl, peer
        incl.close()


def _tpdo(raw: int, counter: int, status: int = 0) -> bytes:
    return struct.pack("<hHB", raw, counter, status)


def _wait_counter(incl: Inclinometer, counter: int) -> None:
    for _ in range(2000):
        r = incl.reading
        if r is not None and r.stamp.device_counter == counter:
            return
        incl.clock.sleep_s(0.001)
    raise AssertionError(f"sample {counter} never arrived")


def test_slope_scaled_and_stamped_and_gaps_counted(scripted: tuple[Inclinometer, ScriptedPeer]) -> None:
    incl, peer = scripted
    got: list[float] = []
    incl.add_listener(lambda r: got.append(r.angle_rad))
    peer.send(0x190, _tpdo(6000, 1))
    peer.send(0x190, _tpdo(6001, 2))
    peer.send(0x190, _tpdo(6002, 5))  # 3 and 4 lost
    _wait_counter(incl, 5)
    assert got[0] == pytest.approx(math.radians(6.0), abs=1e-12)
    assert incl.angle_rad == pytest.approx(math.radians(6.002), abs=1e-12)
    assert incl.health().errors["lost_samples"] == 2


def test_stuck_and_jump_are_reported(scripted: tuple[Inclinometer, ScriptedPeer]) -> None:
    incl, peer = scripted
    errors: list[DeviceError] = []
    incl.add_error_listener(errors.append)
    for i in range(1, 6):
        peer.send(0x190, _tpdo(100, i))
    _wait_counter(incl, 5)
    assert incl.stuck and any("frozen" in e.user_message for e in errors)
    peer.send(0x190, _tpdo(1500, 6))  # 1.4 deg in 10 ms
    _wait_counter(incl, 6)
    assert not incl.stuck
    assert any("jumped" in e.user_message for e in errors)
    assert all(isinstance(e, DeviceFault) for e in errors)


def test_zero_writes_the_preset_and_reads_the_offset(scripted: tuple[Inclinometer, ScriptedPeer]) -> None:
    incl, peer = scripted
    # SDO expedited download 0x6012:0 = 0 (2 bytes), then upload 0x6013:0 -> -50 (0.05 deg offset)
    peer.expect(
        (0x610, bytes([0x2B, 0x12, 0x60, 0x00, 0, 0, 0, 0])), [(0x590, bytes([0x60, 0x12, 0x60, 0, 0, 0, 0, 0]))]
    )
    up = bytes([0x4B, 0x13, 0x60, 0x00]) + struct.pack("<h", -50) + bytes(2)
    peer.expect((0x610, bytes([0x40, 0x13, 0x60, 0x00, 0, 0, 0, 0])), [(0x590, up)])
    assert incl.zero() == pytest.approx(math.radians(-0.05), abs=1e-12)


@pytest.fixture
def deck_incl() -> Iterator[tuple[SimDeck, Inclinometer]]:
    deck = SimDeck(SimDeckConfig(time_scale=4.0, serial="none")).start()
    net = canopen.Network(deck.open_can_bus())
    net.NOTIFIER_CYCLE = 0.1  # s: a quick shutdown of the receive thread
    net.connect()
    incl = Inclinometer(net, 16, clock=deck.clock)
    incl.configure()
    yield deck, incl
    incl.close()
    net.disconnect()
    deck.stop()


def test_end_to_end_zero_on_a_level_deck(deck_incl: tuple[SimDeck, Inclinometer]) -> None:
    deck, incl = deck_incl
    deck.wait_data_time(0.5)
    assert incl.angle_rad == pytest.approx(math.radians(0.05), abs=math.radians(0.015))  # the mounting offset
    offset = incl.zero()
    assert offset == pytest.approx(math.radians(-0.05), abs=math.radians(0.015))
    deck.wait_data_time(0.3)
    assert incl.angle_rad == pytest.approx(0.0, abs=math.radians(0.015))
    h = incl.health()
    assert h.healthy and h.errors.get("lost_samples", 0) == 0


@pytest.mark.parametrize(
    ("fault", "limit_s", "kind"),
    [
        (Fault(FaultKind.INCLINOMETER_JUMP, "inclinometer", params={"jump_deg": 1.0}), 0.1, DeviceFault),
        (Fault(FaultKind.INCLINOMETER_STUCK, "inclinometer"), 0.3, DeviceFault),
        (Fault(FaultKind.DEVICE_SILENT, "inclinometer"), 0.3, HeartbeatLost),
    ],
)
def test_injected_faults_are_detected_in_time(
    deck_incl: tuple[SimDeck, Inclinometer], fault: Fault, limit_s: float, kind: type[DeviceError]
) -> None:
    deck, incl = deck_incl
    seen: list[tuple[float, DeviceError]] = []
    incl.add_error_listener(lambda e: seen.append((deck.clock.now_s(), e)))
    deck.wait_data_time(0.3)
    injected = deck.inject(fault)
    deck.wait_data_time(0.6)
    assert injected.start_s is not None
    hits = [t for t, e in seen if isinstance(e, kind)]
    assert hits and hits[0] - injected.start_s <= limit_s
