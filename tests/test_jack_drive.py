"""Jack drive driver: scripted frames (every sent frame expected, every expected frame consumed) and end to end
against the simulated drive."""

from __future__ import annotations

import struct
import threading
import uuid
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager

import can
import canopen
import pytest

from drivers.errors import DeviceError, DeviceFault, DeviceTimeout, HeartbeatLost
from drivers.jack_drive import JackDrive
from sim.deck import SimDeck, SimDeckConfig
from sim.faults import Fault, FaultKind

Frame = tuple[int, bytes]


class ScriptedPeer:
    """The device end of a virtual bus playing a script of (expected frame, replies)."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.script: deque[tuple[Frame, list[Frame]]] = deque()
        self.unexpected: list[Frame] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def expect(self, frame: Frame, replies: list[Frame] | None = None) -> None:
        with self._lock:
            self.script.append((frame, replies or []))

    def send(self, cob_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is None:
                continue
            got = (msg.arbitration_id, bytes(msg.data))
            with self._lock:
                if self.script and self.script[0][0] == got:
                    _, replies = self.script.popleft()
                else:
                    self.unexpected.append(got)
                    continue
            for cob, data in replies:
                self.send(cob, data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


def status(sw: int, pos_um: int = 100_000, counter: int = 1, vel_um_s: int = 0, di: int = 1) -> list[Frame]:
    return [(0x185, struct.pack("<HiH", sw, pos_um, counter)), (0x285, struct.pack("<iI", vel_um_s, di))]


def rpdo(cw: int, target_um_s: int = 0) -> Frame:
    return (0x205, struct.pack("<Hi", cw, target_um_s))


@contextmanager
def scripted_network(name: str) -> Iterator[tuple[canopen.Network, ScriptedPeer]]:
    """A canopen Network and a ScriptedPeer on a fresh virtual channel; on exit every scripted frame must have
    been sent and nothing else."""
    channel = f"test-{name}-{uuid.uuid4().hex}"
    peer = ScriptedPeer(channel)
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.1  # s: a quick shutdown of the receive thread
    net.connect()
    try:
        yield net, peer
    finally:
        net.disconnect()
        peer.close()
    assert not peer.unexpected, f"frames sent that the script did not expect: {peer.unexpected}"
    assert not peer.script, f"expected frames never sent: {list(peer.script)}"


@pytest.fixture
def scripted() -> Iterator[tuple[JackDrive, ScriptedPeer]]:
    with scripted_network("drive") as (net, peer):
        drive = JackDrive(net, 5, state_timeout_s=2.0)
        yield drive, peer
        drive.close()


def _enable(drive: JackDrive, peer: ScriptedPeer) -> None:
    peer.send(0x185, struct.pack("<HiH", 0x0240, 100_000, 0))
    peer.send(0x285, struct.pack("<iI", 0, 1))
    peer.expect(rpdo(0x06), status(0x0231, counter=1))
    peer.expect(rpdo(0x07), status(0x0233, counter=2))
    peer.expect(rpdo(0x0F), status(0x0237, counter=3))
    drive.enable()


def test_enable_sends_shutdown_switch_on_enable_operation(scripted: tuple[JackDrive, ScriptedPeer]) -> None:
    drive, peer = scripted
    _enable(drive, peer)
    assert drive.state == "OPERATION ENABLED"
    assert drive.sent_controlwords == [0x06, 0x07, 0x0F]


def test_run_stop_and_quick_stop_frames(scripted: tuple[JackDrive, ScriptedPeer]) -> None:
    drive, peer = scripted
    _enable(drive, peer)
    seen: list[float] = []
    drive.add_listener(lambda st: seen.append(st.velocity_m_s))
    peer.expect(rpdo(0x0F, 8_727), status(0x0237, counter=4, vel_um_s=8_727, di=0))
    drive.set_velocity(0.008727)
    peer.expect(rpdo(0x0F, 0), status(0x0237, counter=5))
    drive.stop()
    peer.expect(rpdo(0x02, 0), status(0x0217, counter=6))
    drive.quick_stop()
    drive._wait_state(("QUICK STOP ACTIVE",), "test")
    assert drive.sent_controlwords == [0x06, 0x07, 0x0F, 0x0F, 0x0F, 0x02]
    assert pytest.approx(0.008727) in seen


def test_fault_reset_sends_a_rising_edge_of_bit_7(scripted: tuple[JackDrive, ScriptedPeer]) -> None:
    drive, peer = scripted
    errors: list[DeviceError] = []
    drive.add_error_listener(errors.append)
    peer.send(0x85, struct.pack("<HB5s", 0x2310, 0x03, bytes(5)))
    peer.send(0x185, struct.pack("<HiH", 0x0208, 100_000, 0))
    peer.send(0x285, struct.pack("<iI", 0, 1))
    drive._wait_state(("FAULT",), "test")
    with pytest.raises(DeviceFault, match="fault reset first"):
        drive.enable()
    peer.expect(rpdo(0x00))
    peer.expect(rpdo(0x80), status(0x0240, counter=1))
    peer.expect(rpdo(0x00))
    drive.fault_reset()
    assert drive.state == "SWITCH ON DISABLED"
    assert drive.sent_controlwords == [0x00, 0x80, 0x00]
    assert any("EMCY 0x2310" in e.user_message for e in errors)


def test_set_velocity_beyond_the_limit_is_refused(scripted: tuple[JackDrive, ScriptedPeer]) -> None:
    drive, _ = scripted
    with pytest.raises(DeviceError, match="exceeds the limit"):
        drive.set_velocity(1.0)


# ---- end to end against the simulated drive -----------------------------------------------------------------
@pytest.fixture
def deck_drive() -> Iterator[tuple[SimDeck, JackDrive]]:
    deck = SimDeck(SimDeckConfig(time_scale=4.0, serial="none")).start()
    bus = deck.open_can_bus()
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.1  # s: a quick shutdown of the receive thread
    net.connect()
    drive = JackDrive(net, 5, clock=deck.clock)
    drive.configure()
    yield deck, drive
    drive.close()
    net.disconnect()
    deck.stop()


def test_end_to_end_enable_raise_quick_stop(deck_drive: tuple[SimDeck, JackDrive]) -> None:
    deck, drive = deck_drive
    ident = drive.read_identity()
    assert ident.product_code == 0x402 and ident.device_name == "TD-JD402 jack drive"
    drive.enable()
    assert deck.drive is not None and deck.drive.transitions == [2, 3, 4]
    drive.set_velocity(0.01)
    deck.wait_data_time(1.5)
    st = drive.status
    assert st is not None and st.velocity_m_s == pytest.approx(0.01, abs=1e-6)
    assert not st.lower_limit
    assert st.position_m == pytest.approx(deck.truth().jack_position_m, abs=0.002)
    drive.quick_stop()
    deck.wait_data_time(1.0)
    assert drive.state == "SWITCH ON DISABLED"
    assert deck.drive.transitions[-2:] == [11, 12]
    assert deck.truth().jack_velocity_m_s == 0.0


def test_lowering_stops_at_the_home_switch(deck_drive: tuple[SimDeck, JackDrive]) -> None:
    deck, drive = deck_drive
    drive.enable()
    drive.set_velocity(0.01)
    deck.wait_data_time(0.5)
    drive.set_velocity(-0.01)
    deck.wait_data_time(2.0)
    st = drive.status
    assert st is not None and st.lower_limit and st.internal_limit
    assert st.velocity_m_s == 0.0


def test_wait_at_rest_returns_once_the_quick_stop_has_stopped_the_jack(deck_drive: tuple[SimDeck, JackDrive]) -> None:
    """Before a quick stop (enabled and moving) it times out saying what it saw; after one, it returns once the
    jack is at rest, not before."""
    deck, drive = deck_drive
    drive.enable()
    drive.set_velocity(0.02)
    deck.wait_data_time(1.5)
    with pytest.raises(DeviceTimeout, match=r"not at rest 0\.1 s after the quick stop \(OPERATION ENABLED, \+20"):
        drive.wait_at_rest(0.1)
    drive.quick_stop()
    drive.wait_at_rest(2.0)
    assert abs(deck.truth().jack_velocity_m_s) < 1e-9
    assert drive.state == "SWITCH ON DISABLED" and deck.drive is not None and deck.drive.transitions[-2:] == [11, 12]


def test_drive_fault_with_emcy_is_reported_within_100_ms(deck_drive: tuple[SimDeck, JackDrive]) -> None:
    deck, drive = deck_drive
    seen: list[tuple[float, DeviceError]] = []
    drive.add_error_listener(lambda e: seen.append((deck.clock.now_s(), e)))
    drive.enable()
    fault = deck.inject(Fault(FaultKind.DRIVE_FAULT, "drive", params={"code": 0x7121}))
    deck.wait_data_time(0.3)
    assert seen and isinstance(seen[0][1], DeviceFault)
    assert fault.start_s is not None and seen[0][0] - fault.start_s <= 0.1
    assert any("EMCY 0x7121" in e.user_message for _, e in seen)
    assert drive.state == "FAULT" and drive.health().fault
    deck.clear_faults()
    drive.fault_reset()
    drive.enable()
    assert drive.state == "OPERATION ENABLED"


def test_silent_drive_is_reported_within_three_heartbeats(deck_drive: tuple[SimDeck, JackDrive]) -> None:
    deck, drive = deck_drive
    lost: list[float] = []
    drive.add_error_listener(lambda e: lost.append(deck.clock.now_s()) if isinstance(e, HeartbeatLost) else None)
    deck.wait_data_time(0.3)
    fault = deck.inject(Fault(FaultKind.DEVICE_SILENT, "drive"))
    deck.wait_data_time(0.6)
    assert lost and fault.start_s is not None
    assert lost[0] - fault.start_s <= 0.3
    assert not drive.health().heartbeat_ok
    deck.clear_faults()
    deck.wait_data_time(0.3)
    assert drive.health().heartbeat_ok


def test_drive_faults_when_the_station_heartbeat_stops() -> None:
    deck = SimDeck(SimDeckConfig(time_scale=4.0, serial="none")).start()
    net = canopen.Network(deck.open_can_bus())
    net.NOTIFIER_CYCLE = 0.1  # s: a quick shutdown of the receive thread
    net.connect()
    drive = JackDrive(net, 5, clock=deck.clock, master_node_id=127, consumer_timeout_ms=300)
    try:
        seen: list[tuple[float, DeviceError]] = []
        drive.add_error_listener(lambda e: seen.append((deck.clock.now_s(), e)))
        drive.configure()
        drive.enable()
        deck.wait_data_time(0.5)
        assert drive.state == "OPERATION ENABLED"  # the station's heartbeat keeps it alive
        stopped_s = deck.clock.now_s()
        drive.stop_master_heartbeat()
        deck.wait_data_time(0.6)
        assert drive.state == "FAULT"
        emcy = [t for t, e in seen if "EMCY 0x8130" in e.user_message]
        assert emcy and emcy[0] - stopped_s <= 0.3 + 0.1 + 0.05  # consumer time + last period + margin
    finally:
        drive.close()
        net.disconnect()
        deck.stop()
