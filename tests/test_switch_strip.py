"""The CiA 401 switch-strip driver: against scripted frames, and end to end against the simulated strip."""

from __future__ import annotations

import struct
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import can
import canopen
import pytest

from drivers.strip_decoder import StripGeometry
from drivers.switch_strip import SwitchStrip, closed_to_image, image_to_closed
from sim.strip_device import StripDevice
from sim.vehicle_motion import AxleLayout, StripPlacement, VehicleLayout, VehicleMotion, axle_tyres

NODE = 32
TPDO_IDS = (0x180 + NODE, 0x280 + NODE, 0x380 + NODE, 0x480 + NODE)
HEADER_ID = 0x1C0 + NODE
HB_PERIOD_S = 0.1


def wait_until(pred: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    """Poll ``pred`` (the receive thread runs asynchronously); the timeout is only a safety net."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


class FakeClock:
    """Data-time clock the test advances; sleeps are real and short so the watchdog thread idles."""

    def __init__(self) -> None:
        self.t = 0.0

    def now_s(self) -> float:
        return self.t

    def sleep_s(self, dt_s: float) -> None:
        time.sleep(0.001)


@pytest.fixture
def channel() -> str:
    return f"strip-{uuid.uuid4().hex}"


def _network(channel: str) -> Iterator[canopen.Network]:
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    net.NOTIFIER_CYCLE = 0.05  # a quick teardown
    net.connect()
    yield net
    net.disconnect()


@pytest.fixture
def host_network(channel: str) -> Iterator[canopen.Network]:
    yield from _network(channel)


@pytest.fixture
def deck_network(channel: str) -> Iterator[canopen.Network]:
    yield from _network(channel)


@pytest.fixture
def raw_bus(channel: str) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def strip(host_network: canopen.Network, clock: FakeClock) -> Iterator[SwitchStrip]:
    drv = SwitchStrip(host_network, NODE, clock=clock)
    yield drv
    drv.close()


def send(bus: can.BusABC, can_id: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def send_image(
    bus: can.BusABC, closed: set[int], counter: int, t_us: int, pdos: tuple[int, ...] = (0, 1, 2, 3)
) -> None:
    image = closed_to_image(closed, 32)
    for k in pdos:
        send(bus, TPDO_IDS[k], bytes(image[8 * k : 8 * k + 8]))
    send(bus, HEADER_ID, struct.pack("<II", counter, t_us))


def test_image_bits_round_trip() -> None:
    closed = {0, 7, 8, 100, 255}
    image = closed_to_image(closed, 32)
    assert image[0] == 0x81 and image[1] == 0x01
    assert image_to_closed(image, 256) == frozenset(closed)


class Script(can.Listener):
    """Scripted device: each expected frame (id, data) is answered with its replies; all must be consumed."""

    def __init__(self, bus: can.BusABC, steps: list[tuple[tuple[int, bytes], list[tuple[int, bytes]]]]) -> None:
        self.bus = bus
        self.steps = list(steps)
        self.unexpected: list[tuple[int, bytes]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        frame = (msg.arbitration_id, bytes(msg.data))
        with self.lock:
            if not self.steps or self.steps[0][0] != frame:
                self.unexpected.append(frame)
                return
            _, replies = self.steps.pop(0)
        for can_id, data in replies:
            send(self.bus, can_id, data)


def test_configure_sends_exactly_the_scripted_frames(host_network: canopen.Network, raw_bus: can.BusABC) -> None:
    script = Script(
        raw_bus,
        [
            (
                (0x600 + NODE, bytes([0x2B, 0x17, 0x10, 0x00, 100, 0, 0, 0])),
                [(0x580 + NODE, bytes([0x60, 0x17, 0x10, 0, 0, 0, 0, 0]))],
            ),
            (
                (0x600 + NODE, bytes([0x40, 0x00, 0x60, 0x00, 0, 0, 0, 0])),
                [(0x580 + NODE, bytes([0x4F, 0x00, 0x60, 0x00, 32, 0, 0, 0]))],
            ),
            ((0x000, bytes([0x01, NODE])), [(0x700 + NODE, bytes([0x05]))]),
        ],
    )
    notifier = can.Notifier(raw_bus, [script], timeout=0.05)
    drv = SwitchStrip(host_network, NODE)
    try:
        drv.configure()
        assert wait_until(lambda: drv.health().nmt_state == "OPERATIONAL")
    finally:
        drv.close()
        notifier.stop()
    assert script.steps == []
    assert script.unexpected == []


def test_scripted_images_make_stamped_events(strip: SwitchStrip, raw_bus: can.BusABC, clock: FakeClock) -> None:
    # a header before every input TPDO was seen cannot make an image
    send_image(raw_bus, {5}, counter=10, t_us=1_000, pdos=(0,))
    send_image(raw_bus, set(), counter=20, t_us=2_000)
    assert wait_until(lambda: strip.closed == frozenset() and strip.device_time_s > 0)
    clock.t = 5.0
    tyre = set(range(20, 46))  # bytes 2..5: all in TPDO1
    send_image(raw_bus, tyre, counter=30, t_us=3_000, pdos=(0,))  # change of state: only TPDO1
    assert wait_until(lambda: strip.closed == frozenset(tyre))
    events = strip.drain_events()
    assert [e.closed for e in events] == [frozenset(), frozenset(tyre)]
    assert events[1].device_t_s == pytest.approx(0.002)  # device time: scan time since the first header
    assert events[1].host_t_s == 5.0
    assert events[1].counter == 30
    send_image(raw_bus, set(), counter=40, t_us=253_000, pdos=(0,))
    assert wait_until(lambda: len(strip.contacts) == 1)
    c = strip.contacts[0]
    assert (c.first_switch, c.last_switch) == (20, 45)
    assert c.duration_s == pytest.approx(0.25)


def test_scan_time_wraps_and_reordered_images_are_dropped(strip: SwitchStrip, raw_bus: can.BusABC) -> None:
    send_image(raw_bus, set(), counter=1, t_us=0xFFFF_FF00)
    send_image(raw_bus, {100}, counter=2, t_us=0x0000_0100, pdos=(1,))  # wrapped: +0x200 us
    assert wait_until(lambda: strip.closed == frozenset({100}))
    assert strip.device_time_s == pytest.approx(0x200 * 1e-6)
    send_image(raw_bus, {101}, counter=3, t_us=0x0000_0080, pdos=(1,))  # older than the last: reordered
    send_image(raw_bus, {102}, counter=4, t_us=0x0000_0300, pdos=(1,))
    assert wait_until(lambda: strip.closed == frozenset({102}))
    assert strip.health().errors.get("reordered_images") == 1


def test_malformed_and_missing_frames_are_counted(strip: SwitchStrip, raw_bus: can.BusABC) -> None:
    send(raw_bus, TPDO_IDS[0], bytes(5))
    send(raw_bus, HEADER_ID, struct.pack("<II", 1, 100))  # header with no inputs before it
    send(raw_bus, TPDO_IDS[2], bytes(8))
    send(raw_bus, TPDO_IDS[2], bytes(8))  # a second copy before a header: a header was lost
    send(raw_bus, HEADER_ID, struct.pack("<II", 2, 200))
    assert wait_until(lambda: strip.health().errors.get("missing_headers") == 1)
    errors = strip.health().errors
    assert errors["bad_frames"] == 1
    assert errors["headers_without_inputs"] == 1
    assert "TPDO1 of 5 bytes" in (strip.health().last_error or "")


# ---- end to end against the simulated strip --------------------------------------------------------------


class Deck:
    """Device, vehicle and the driver's clock stepped together in data time."""

    def __init__(self, net: canopen.Network, strip: SwitchStrip, clock: FakeClock, motion: VehicleMotion) -> None:
        self.placement = StripPlacement(x_m=0.0, geometry=StripGeometry())
        self.motion = motion
        self.device = StripDevice(net, lambda: self.motion.closed_switches(self.placement), NODE)
        self.strip = strip
        self.clock = clock
        self.t_s = 0.0

    def step(self, dt_s: float = 0.002) -> None:
        self.motion.step(dt_s)
        self.t_s += dt_s
        self.clock.t = self.t_s
        hb = self.device.heartbeats_sent
        self.device.tick(self.t_s)
        # let the driver take in what this tick sent before data time moves on
        if self.device.heartbeats_sent > hb:
            assert wait_until(lambda: self.strip.health().heartbeat_age_s == 0.0)
        assert wait_until(lambda: self.strip.images == self.device.headers_sent)

    def run(self, duration_s: float, dt_s: float = 0.002) -> None:
        for _ in range(round(duration_s / dt_s)):
            self.step(dt_s)


def layout() -> VehicleLayout:
    dual = axle_tyres(0.757, 0.35, 0.28)
    return VehicleLayout(
        (
            AxleLayout("front", 0.0, axle_tyres(0.978, 0.0, 0.28)),
            AxleLayout("tractor_rear", 4.0, dual),
            AxleLayout("tractor_rear", 5.3, dual),
            AxleLayout("trailer", 12.0, dual),
        )
    )


@pytest.fixture
def deck(deck_network: canopen.Network, strip: SwitchStrip, clock: FakeClock) -> Iterator[Deck]:
    d = Deck(deck_network, strip, clock, VehicleMotion(layout(), x_front_m=-0.5, lateral_offset_m=0.1))
    d.step()
    strip.nmt_start()
    assert wait_until(lambda: d.device.nmt_state == 5)
    d.run(0.2)
    yield d
    d.device.close()


def test_vehicle_over_simulated_strip_decodes(deck: Deck) -> None:
    deck.motion.drive(1.5)
    deck.run(10.0, 0.004)
    groups = deck.strip.decode()
    assert [g.name for g in groups] == ["front", "tractor_rear", "trailer"]
    assert [len(g.axles) for g in groups] == [1, 2, 1]
    a = groups[1].axles[1]
    assert a.track_m == pytest.approx(2 * 0.757 + 0.35, rel=0.01)
    assert a.dual_spacing_m == pytest.approx(0.35, rel=0.04)
    assert a.spacing_to_previous_m == pytest.approx(1.3, rel=0.05)
    assert groups[0].axles[0].inner_half_track_m == pytest.approx(0.978, abs=0.012)
    assert deck.strip.health().healthy


def test_silent_strip_is_reported_within_three_heartbeats(deck: Deck) -> None:
    assert deck.strip.health().healthy
    deck.device.go_silent()
    t_silent = deck.t_s
    while deck.strip.health().heartbeat_ok:
        deck.step(0.01)
        assert deck.t_s - t_silent <= 3 * HB_PERIOD_S
    assert wait_until(lambda: deck.strip.health().errors.get("heartbeat_lost") == 1)
    assert not deck.strip.health().healthy
    deck.device.recover()
    deck.run(0.2, 0.01)
    assert deck.strip.health().heartbeat_ok


def test_stuck_switch_is_reported(deck: Deck) -> None:
    deck.device.stick_switch(17)
    t0 = deck.t_s
    while not deck.strip.health().errors.get("stuck_switches"):
        deck.step(0.01)
        assert deck.t_s - t0 <= deck.strip.tracker.stuck_after_s + 2 * HB_PERIOD_S
    assert deck.strip.health().fault
    assert 17 in deck.strip.readings()["suspect_switches"]
    deck.device.release_switch(17)
    deck.run(0.15, 0.01)
    assert not deck.strip.health().fault


def test_strip_not_operational_is_reported_as_stale(deck: Deck, host_network: canopen.Network) -> None:
    host_network.send_message(0x000, bytes([0x80, NODE]))  # NMT enter pre-operational: PDOs stop
    assert wait_until(lambda: deck.device.nmt_state == 127)
    t0 = deck.t_s
    while not deck.strip.health().errors.get("stale_inputs"):
        deck.step(0.01)
        wait_until(lambda: False, 0.002)  # give the watchdog thread a look at the new time
        assert deck.t_s - t0 <= 0.5
    assert deck.strip.health().fault
    assert deck.strip.health().nmt_state == "PRE-OPERATIONAL"


def test_inputs_and_configuration_by_sdo(deck: Deck) -> None:
    deck.device.stick_switch(9)
    deck.step(0.01)
    assert deck.strip.sdo_read(0x6000, 2) == 0x02  # switch 9 = bit 1 of the second input byte
    identity = deck.strip.read_identity()
    assert identity.product_code == 0x401
    deck.strip.sdo_write(0x1017, 50)  # heartbeat every 50 ms of data time from now
    before = deck.device.heartbeats_sent
    deck.run(0.5, 0.01)
    assert deck.device.heartbeats_sent - before == 10
    deck.strip.sdo_write(0x6005, 0)  # change of state off: only the 100 ms refresh sends
    headers = deck.device.headers_sent
    deck.device.stick_switch(30)
    deck.run(0.05, 0.01)
    assert 30 not in deck.strip.closed
    deck.run(0.1, 0.01)
    assert 30 in deck.strip.closed and deck.device.headers_sent > headers


def test_rebooted_strip_is_configured_and_started_again(deck: Deck) -> None:
    """A strip that lost power reboots PRE-OPERATIONAL with its scan time from zero: its boot-up message makes the
    driver configure and start it again (no technician), and its new images are taken in, not dropped as
    reordered."""
    deck.device.go_silent()
    deck.run(0.5, 0.01)
    assert not deck.strip.health().heartbeat_ok
    images = deck.strip.images
    deck.device.recover()
    for _ in range(2000):  # data-time steps: the restart runs on the driver's own thread
        deck.step(0.01)
        if deck.device.nmt_state == 5 and deck.strip.images > images + 3:
            break
    assert deck.device.nmt_state == 5
    assert wait_until(lambda: deck.strip.health().nmt_state == "OPERATIONAL")
    h = deck.strip.health()
    assert h.heartbeat_ok and h.errors.get("restarts") == 1  # (its first boot-up, before the start, is not one)
    assert "reordered_images" not in h.errors
    assert deck.strip.images > images + 3


# ---- the simulated strip's transmissions, frame by frame ----------------------------------------------------------


class _Frames(can.Listener):
    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []
        self.lock = threading.Lock()
        self.ignore = -1

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.ignore:
            return
        with self.lock:
            self.frames.append((msg.arbitration_id, bytes(msg.data)))

    def take(self, n: int) -> list[tuple[int, bytes]]:
        assert wait_until(lambda: len(self.frames) >= n)
        time.sleep(0.01)  # a frame more than expected would have arrived by now (checked by the caller)
        with self.lock:
            out, self.frames = self.frames, []
        return out


def test_strip_sends_on_change_and_on_its_event_timer_only(deck_network: canopen.Network, raw_bus: can.BusABC):
    """Change of state: the changed TPDO and the header in the scan that saw it (also for a source that mutates
    one set in place); nothing while the inputs stand; every TPDO and the header when the 100 ms timer runs out."""
    closed: set[int] = set()
    dev = StripDevice(deck_network, lambda: closed, NODE)
    frames = _Frames()
    notifier = can.Notifier(raw_bus, [frames], timeout=0.05)
    try:
        dev.tick(0.0)  # boot-up, heartbeat
        dev.node.nmt.enter(5)
        assert all(i == 0x700 + NODE for i, _ in frames.take(2))
        frames.ignore = 0x700 + NODE  # heartbeats from here on are not what this test is about
        dev.tick(0.001)  # first operational scan: every TPDO (nothing sent yet) and the header
        got = frames.take(5)
        assert [i for i, _ in got] == [*TPDO_IDS, HEADER_ID]
        closed.add(9)  # the same set object, changed in place
        dev.tick(0.002)
        assert frames.take(2) == [(TPDO_IDS[0], bytes([0, 0x02, 0, 0, 0, 0, 0, 0])), (HEADER_ID, frames_header(2))]
        for k in range(3, 101):  # inputs stand: silent up to the event timer (100 ms after the last send)
            dev.tick(k / 1000)
        time.sleep(0.02)
        assert frames.frames == []
        dev.tick(0.1015)  # TPDO1 was last sent at 2 ms, the others at 1 ms: theirs run out first
        assert [i for i, _ in frames.take(4)] == [*TPDO_IDS[1:], HEADER_ID]
    finally:
        notifier.stop()
        dev.close()


def frames_header(t_ms: int) -> bytes:
    """The header TPDO at data time t_ms: scan counter (1 ms scans) and scan time in us."""
    return struct.pack("<II", t_ms, t_ms * 1000)
