"""Driver against the simulated indicator, end to end over a real pseudo-terminal (and once over loopback TCP).

Fault tests step the simulated indicator in data time and move the driver's clock with it, so "detected within
100 ms of data time" is checked in data time, independent of how fast this machine is.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import serial

from drivers.errors import DeviceFault, DeviceTimeout, ProtocolError
from drivers.loadcells import LoadCellHealth, LoadCells, PadLoads
from sim.indicator import FdTransport, SimIndicator, TcpServerTransport, open_pty_pair

RATE_HZ = 100
PERIOD_S = 1.0 / RATE_HZ
ALLOWED_S = max(0.1, 3 * PERIOD_S)  # detection budget in data time
HOST0 = 1000.0


class FakeClock:
    def __init__(self) -> None:
        self.t = HOST0

    def __call__(self) -> float:
        return self.t


class Loads:
    """A mutable load source: four channel loads in N."""

    def __init__(self, *values: float) -> None:
        self.values = tuple(values)

    def __call__(self, _t_s: float) -> tuple[float, float, float, float]:
        v = self.values
        return (v[0], v[1], v[2], v[3])


def wait_for(pred: Callable[[], bool], what: str, limit_s: float = 5.0) -> None:
    """Wait on a predicate (a deadlock guard, not a timing assertion)."""
    deadline = time.monotonic() + limit_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.001)


@dataclass
class Rig:
    sim: SimIndicator
    drv: LoadCells
    clock: FakeClock
    loads: Loads
    t_s: float = 0.0

    def consumed(self) -> bool:
        c = self.drv.counters
        return c.frames_ok + c.crc_errors + c.duplicate_frames + c.reordered_frames >= self.sim.frames_sent

    def step(self) -> None:
        """Advance data time by one frame period, emit, and wait until the driver has read what was sent."""
        self.t_s += PERIOD_S
        self.clock.t = HOST0 + self.t_s
        self.sim.emit(self.t_s)
        wait_for(self.consumed, "the driver to read the frames")

    def run_until(self, t_s: float) -> None:
        while self.t_s < t_s - 1e-9:
            self.step()

    def detect(self, cond: Callable[[LoadCellHealth], bool], limit_s: float = 1.0) -> float:
        """Step until health satisfies cond; return the data time it took."""
        t0 = self.t_s
        while not cond(self.drv.health()):
            if self.t_s - t0 > limit_s:
                raise AssertionError(f"fault not detected within {limit_s} s of data time: {self.drv.health()}")
            self.step()
        return self.t_s - t0


@pytest.fixture
def pty_link() -> Iterator[tuple[FdTransport, serial.Serial]]:
    master, path = open_pty_pair()
    transport = FdTransport(master)
    port = serial.Serial(path, 115200, timeout=0.02)
    yield transport, port
    port.close()
    transport.close()


@pytest.fixture
def rig(pty_link) -> Iterator[Rig]:
    transport, port = pty_link
    loads = Loads(20_000.0, 21_000.0, 19_000.0, 18_000.0)
    sim = SimIndicator(loads, transport, rate_hz=RATE_HZ, seed=3)
    clock = FakeClock()
    drv = LoadCells(port, clock=clock).start()
    r = Rig(sim, drv, clock, loads)
    r.run_until(0.3)
    assert drv.health().ok, drv.health()
    yield r
    drv.stop()
    sim.stop()


def test_healthy_stream_has_no_losses_and_true_values(rig: Rig):
    got: list[PadLoads] = []
    rig.drv.add_listener(got.append)
    rig.run_until(1.0)
    c = rig.drv.counters
    assert (c.lost_frames, c.crc_errors, c.garbage_bytes, c.reordered_frames) == (0, 0, 0, 0)
    assert c.frames_ok == rig.sim.frames_sent
    last = got[-1]
    assert last.high_front_n == pytest.approx(20_000.0, abs=3.0)
    assert last.low_rear_n == pytest.approx(18_000.0, abs=3.0)
    assert [b.device_t_s - a.device_t_s for a, b in zip(got, got[1:], strict=False)] == pytest.approx(
        [PERIOD_S] * (len(got) - 1)
    )


@pytest.mark.parametrize(
    "inject, cond",
    [
        (lambda s: s.set_dead(1, "fault"), lambda h: h.channel("high_rear").fault),
        (lambda s: s.set_dead(2, "frozen"), lambda h: h.channel("low_front").frozen),
        (lambda s: s.set_saturated(3), lambda h: h.channel("low_rear").overload),
        (lambda s: s.set_noise(0, 2000.0), lambda h: h.channel("high_front").noisy),
        (lambda s: s.set_crc_error_rate(1.0), lambda h: any(isinstance(e, ProtocolError) for e in h.errors)),
        (lambda s: s.dropout(0.5), lambda h: h.stale),
        (lambda s: s.set_silent(), lambda h: h.stale),
    ],
    ids=["dead-fault-flag", "dead-frozen", "saturated", "noisy", "crc-errors", "dropout", "silent"],
)
def test_every_injected_fault_is_detected_within_budget(rig: Rig, inject, cond):
    inject(rig.sim)
    took = rig.detect(cond)
    assert took <= ALLOWED_S + 1e-9
    h = rig.drv.health()
    assert not h.ok and h.errors
    assert all(e.device == "loadcells" and e.user_message for e in h.errors)


def test_a_dead_channel_is_reported_as_a_device_fault_naming_the_pad(rig: Rig):
    rig.sim.set_dead(0, "fault")
    rig.detect(lambda h: h.channel("high_front").fault)
    errs = rig.drv.health().errors
    assert any(isinstance(e, DeviceFault) and "high_front" in e.user_message for e in errs)
    assert rig.drv.last is not None and rig.drv.last.fault[0]


def test_dropout_is_counted_when_frames_resume(rig: Rig):
    rig.sim.dropout(0.3)
    rig.detect(lambda h: h.stale)
    rig.detect(lambda h: not h.stale, limit_s=0.5)
    c = rig.drv.counters
    assert c.dropouts == 1
    assert c.lost_frames == pytest.approx(30, abs=1)
    assert c.stale_events == 1


def test_silence_is_a_device_timeout_and_recovers(rig: Rig):
    rig.sim.set_silent()
    rig.detect(lambda h: h.stale)
    assert isinstance(rig.drv.health().errors[0], DeviceTimeout)
    rig.sim.set_silent(False)
    rig.detect(lambda h: h.ok, limit_s=1.5)


def test_line_noise_is_skipped(rig: Rig):
    rig.sim.inject_garbage(b"\x00\xff\xa5\x13\x37garbage")
    rig.run_until(rig.t_s + 0.1)
    c = rig.drv.counters
    assert c.garbage_bytes >= 10 and c.lost_frames == 0


# --- commands, with the indicator free running on the host clock ------------------------------------


@pytest.fixture
def live(pty_link) -> Iterator[tuple[SimIndicator, LoadCells, Loads]]:
    transport, port = pty_link
    loads = Loads(1000.0, 2000.0, 3000.0, 4000.0)
    sim = SimIndicator(loads, transport, rate_hz=RATE_HZ, seed=5)
    drv = LoadCells(port).start()
    sim.start(time_scale=1.0)
    yield sim, drv, loads
    drv.stop()
    sim.stop()


def next_sample(drv: LoadCells) -> PadLoads:
    """The first sample decoded after this call (so after any command that has returned)."""
    box: list[PadLoads] = []
    done = threading.Event()

    def grab(s: PadLoads) -> None:
        if not done.is_set():
            box.append(s)
            done.set()

    drv.add_listener(grab)
    try:
        assert done.wait(5.0), "no sample from the indicator"
    finally:
        drv.remove_listener(grab)
    return box[0]


def still(drv: LoadCells, pred: Callable[[PadLoads], bool] = lambda s: True) -> PadLoads:
    """Wait for a sample without the motion flag that satisfies `pred`."""
    s = next_sample(drv)
    deadline = time.monotonic() + 5.0
    while s.motion or not pred(s):
        assert time.monotonic() < deadline, "the indicator never settled"
        s = next_sample(drv)
    return s


def test_identify_over_the_pty(live):
    _, drv, _ = live
    ident = drv.identify()
    assert ident.model.startswith("TDI-4") and ident.serial and ident.firmware


def test_zero_and_span_change_what_the_indicator_reports(live):
    sim, drv, loads = live
    before = still(drv)
    assert before.high_rear_n == pytest.approx(2000.0, abs=3.0)
    drv.zero()
    s = next_sample(drv)
    assert s.high_front_n == pytest.approx(0.0, abs=3.0) and s.low_rear_n == pytest.approx(0.0, abs=3.0)
    # a known 10 kN weight on channel 1, which reads 2 % low: span it to the certified value
    loads.values = (1000.0, 2000.0 + 0.98 * 10_000.0, 3000.0, 4000.0)
    assert still(drv, lambda s: s.high_rear_n > 5000.0).high_rear_n == pytest.approx(9800.0, abs=3.0)
    drv.span("high_rear", 10_000.0)
    s = next_sample(drv)
    assert s.high_rear_n == pytest.approx(10_000.0, abs=3.0)
    assert s.high_front_n == pytest.approx(0.0, abs=3.0)


def test_zero_with_a_load_on_the_deck_is_refused(live):
    sim, drv, loads = live
    loads.values = (30_000.0, 0.0, 0.0, 0.0)
    still(drv, lambda s: s.high_front_n > 29_000.0)
    with pytest.raises(DeviceFault, match="ZERO_RANGE"):
        drv.zero()


def test_set_rate_changes_the_frame_period(live):
    _, drv, _ = live
    drv.set_rate(50)
    # frames already in flight at 100 Hz may still arrive after the acknowledgement: skip them
    gaps = []
    a = next_sample(drv)
    for _ in range(10):
        b = next_sample(drv)
        gaps.append(b.device_t_s - a.device_t_s)
        a = b
    assert gaps[-3:] == pytest.approx([0.02, 0.02, 0.02])
    assert drv.health().rate_hz == 50


def test_socket_transport_on_loopback():
    transport = TcpServerTransport()
    sim = SimIndicator(Loads(5.0, 6.0, 7.0, 8.0), transport, seed=1)
    port = serial.serial_for_url(transport.url, timeout=0.02)
    drv = LoadCells(port).start()
    try:
        sim.start(time_scale=1.0)
        assert drv.identify().serial == "SIM-0001"
        s = next_sample(drv)
        assert s.low_rear_n == pytest.approx(8.0, abs=3.0)
    finally:
        drv.stop()
        sim.close()
        port.close()


def test_time_scaled_free_run_delivers_every_frame(pty_link):
    transport, port = pty_link
    sim = SimIndicator(Loads(100.0, 200.0, 300.0, 400.0), transport, seed=9)
    drv = LoadCells(port, time_scale=20.0, min_host_timeout_s=0.5).start()
    got: list[PadLoads] = []
    drv.add_listener(got.append)
    try:
        sim.start(time_scale=20.0)
        wait_for(lambda: len(got) >= 600, "six seconds of data time")
    finally:
        sim.stop()
        drv.stop()
    c = drv.counters
    assert (c.lost_frames, c.crc_errors, c.garbage_bytes) == (0, 0, 0)
    assert transport.dropped_bytes == 0
    steps = np.diff([s.device_t_s for s in got])
    assert steps == pytest.approx(np.full(len(steps), PERIOD_S))


class _Wire:
    """A transport that keeps what is written, write by write."""

    def __init__(self) -> None:
        self.writes: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.writes.append(bytes(data))

    def receive(self) -> bytes:
        return b""

    def close(self) -> None:
        pass


def test_frames_due_in_one_emit_go_out_in_one_write_with_the_same_bytes():
    """Emitting 50 ms at once writes the five frames as one write, byte for byte what five emits write."""
    loads = Loads(20_000.0, 21_000.0, 19_000.0, 18_000.0)
    one, many = _Wire(), _Wire()
    a = SimIndicator(loads, one, rate_hz=RATE_HZ, seed=5)
    b = SimIndicator(loads, many, rate_hz=RATE_HZ, seed=5)
    a.set_crc_error_rate(0.3)  # the seeded corruption draws in the same order either way
    b.set_crc_error_rate(0.3)
    assert a.emit(0.05) == 6  # frames at 0, 10, .., 50 ms
    for k in range(6):
        b.emit(k * PERIOD_S)
    assert len(one.writes) == 1 and len(many.writes) == 6
    assert one.writes[0] == b"".join(many.writes)
    assert a.frames_sent == b.frames_sent == 6
    a.set_silent(True)
    a.emit(0.1)
    assert len(one.writes) == 1 and a.frames_emitted == 11 and a.frames_sent == 6  # lost frames: no write
