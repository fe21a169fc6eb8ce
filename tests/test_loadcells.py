"""Load-cell driver against scripted bytes: every expected command sent, every scripted answer consumed."""

from __future__ import annotations

import threading

import pytest

from drivers.errors import ConfigurationError, DeviceFault, DeviceTimeout, ProtocolError
from drivers.loadcells import ChannelMap, LoadCells, PadLoads
from drivers.serial_frames import (
    RESULT_BAD_COMMAND,
    RESULT_OK,
    RESULT_REFUSED,
    DataFrame,
    ReplyFrame,
    counts_from_n,
    encode_data,
    encode_reply,
)


class ScriptedPort:
    """A fake serial port playing a script of (bytes the driver must send, bytes the device answers).

    A pair with an empty `sent` is played as soon as the pair before it is done (unsolicited data).
    Anything written that the script does not expect is recorded and fails the test.
    """

    def __init__(self, script: list[tuple[bytes, bytes]]):
        self.script = list(script)
        self.timeout = 0.02
        self._rx = bytearray()
        self._tx = bytearray()
        self._cv = threading.Condition()
        self.unexpected: list[bytes] = []
        self._play_unsolicited()

    def _play_unsolicited(self) -> None:
        while self.script and self.script[0][0] == b"":
            self._rx += self.script.pop(0)[1]

    def push(self, data: bytes) -> None:
        """Make the device send `data` now (unsolicited frames)."""
        with self._cv:
            self._rx += data
            self._cv.notify_all()

    def write(self, data: bytes) -> int:
        with self._cv:
            self._tx += data
            while self.script and self.script[0][0] and self._tx.startswith(self.script[0][0]):
                sent, answer = self.script.pop(0)
                del self._tx[: len(sent)]
                self._rx += answer
                self._play_unsolicited()
            if self._tx and not (self.script and self.script[0][0].startswith(bytes(self._tx))):
                self.unexpected.append(bytes(self._tx))
                self._tx.clear()
            self._cv.notify_all()
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        with self._cv:
            if not self._rx:
                self._cv.wait(self.timeout)
            out = bytes(self._rx[:size])
            del self._rx[:size]
            return out

    def assert_done(self) -> None:
        assert not self.unexpected, f"driver sent unexpected bytes: {self.unexpected}"
        assert not self.script, f"script not consumed: {self.script}"
        assert not self._rx, f"answers never read: {bytes(self._rx)!r}"


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def scripted():
    """Factory: scripted(script, **driver_kwargs) -> (port, started driver); checks the script at teardown."""
    made: list[tuple[ScriptedPort, LoadCells]] = []

    def make(script, **kw):
        port = ScriptedPort(script)
        drv = LoadCells(port, **kw).start()
        made.append((port, drv))
        return port, drv

    yield make
    for port, drv in made:
        drv.stop()
        port.assert_done()


def reply(tag: int, text: str, result: int = RESULT_OK) -> bytes:
    return encode_reply(ReplyFrame(tag, result, text))


def data(seq: int, n=(1.0, 2.0, 3.0, 4.0), rate: int = 100, **kw) -> bytes:
    return encode_data(DataFrame(seq, rate, tuple(counts_from_n(x) for x in n), **kw))


def test_identify_sends_idn_and_parses_the_answer(scripted):
    _, drv = scripted([(b"1 IDN?\n", reply(1, "TDI-4,SN 0421,2.1.0"))])
    ident = drv.identify()
    assert (ident.model, ident.serial, ident.firmware) == ("TDI-4", "SN 0421", "2.1.0")


def test_commands_use_the_channel_map_and_increasing_tags(scripted):
    cmap = ChannelMap(high_front=3, high_rear=2, low_front=1, low_rear=0)
    _, drv = scripted(
        [
            (b"1 ZERO\n", reply(1, "ZERO 0 1 2 3")),
            (b"2 ZERO 2\n", reply(2, "ZERO 2")),
            (b"3 SPAN 1 49033.25\n", reply(3, "SPAN 1 1.001")),
            (b"4 RATE 50\n", reply(4, "RATE 50")),
            (b"5 ZERO 0\n", reply(5, "ZERO 0")),
        ],
        channel_map=cmap,
    )
    drv.zero()
    drv.zero("high_rear")
    drv.span("low_front", 49033.25)
    drv.set_rate(50)
    drv.zero(0)


def test_refusal_is_a_device_fault_with_advice(scripted):
    _, drv = scripted([(b"1 ZERO\n", reply(1, "MOTION", RESULT_REFUSED))])
    with pytest.raises(DeviceFault) as exc:
        drv.zero()
    assert "MOTION" in exc.value.user_message
    assert "empty deck" in exc.value.user_message


def test_not_understood_is_a_protocol_error(scripted):
    _, drv = scripted([(b"1 RATE 20\n", reply(1, "RATE: bad", RESULT_BAD_COMMAND))])
    with pytest.raises(ProtocolError, match="not understood"):
        drv.set_rate(20)


def test_no_answer_times_out(scripted):
    _, drv = scripted([(b"1 IDN?\n", b"")])
    with pytest.raises(DeviceTimeout, match="no answer to IDN"):
        drv.identify(timeout_s=0.1)


def test_a_stale_reply_with_another_tag_is_ignored(scripted):
    _, drv = scripted([(b"1 IDN?\n", reply(9, "old") + reply(1, "A,B,C"))])
    assert drv.identify().serial == "B"
    assert drv.counters.unexpected_replies == 1


def test_bad_identity_answer_is_a_protocol_error(scripted):
    _, drv = scripted([(b"1 IDN?\n", reply(1, "just a name"))])
    with pytest.raises(ProtocolError, match="model,serial,firmware"):
        drv.identify()


def test_unsolicited_frames_reach_listeners_as_named_pad_loads(scripted):
    got: list[PadLoads] = []
    done = threading.Event()

    def listener(s: PadLoads) -> None:
        got.append(s)
        if len(got) == 3:
            done.set()

    port = ScriptedPort([])
    drv = LoadCells(port, ChannelMap(high_front=1, high_rear=0, low_front=3, low_rear=2))
    drv.add_listener(listener)
    with drv:
        port.push(data(0) + b"\x00junk" + data(1) + data(2))
        assert done.wait(5.0)
    port.assert_done()
    s = got[0]
    assert (s.high_front_n, s.high_rear_n, s.low_front_n, s.low_rear_n) == (2.0, 1.0, 4.0, 3.0)
    assert s.high_n == 3.0 and s.low_n == 7.0
    assert [g.seq for g in got] == [0, 1, 2]
    assert drv.counters.garbage_bytes == 5


# --- decoding and health, fed directly (deterministic, no thread) ----------------------------------


def make(**kw) -> tuple[LoadCells, FakeClock]:
    clock = FakeClock()
    return LoadCells(ScriptedPort([]), clock=clock, **kw), clock


def test_sequence_gaps_duplicates_and_reordering_are_counted():
    drv, _ = make()
    seen: list[int] = []
    drv.add_listener(lambda s: seen.append(s.seq))
    for seq in (0, 1, 4, 4, 3, 5):
        drv.feed(data(seq))
    assert seen == [0, 1, 4, 5]
    c = drv.counters
    assert (c.lost_frames, c.duplicate_frames, c.reordered_frames, c.dropouts) == (2, 1, 1, 0)


def test_device_time_is_unwrapped_across_the_counter_wrap_and_follows_rate_changes():
    drv, _ = make()
    times: list[float] = []
    drv.add_listener(lambda s: times.append(s.device_t_s))
    for seq in (65534, 65535, 0, 1):
        drv.feed(data(seq))
    drv.feed(data(2, rate=50))
    steps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert steps == pytest.approx([0.01, 0.01, 0.01, 0.02])
    assert drv.counters.lost_frames == 0


def test_crc_errors_are_counted_and_data_goes_on():
    drv, _ = make()
    bad = bytearray(data(1))
    bad[-1] ^= 1
    drv.feed(data(0) + bytes(bad) + data(2))
    assert drv.counters.crc_errors == 1
    assert drv.counters.lost_frames == 1
    assert drv.last is not None and drv.last.seq == 2


def test_crc_errors_and_lost_frames_stay_in_health_for_a_second_of_data_time():
    drv, clock = make()
    bad = bytearray(data(1))
    bad[-1] ^= 1
    drv.feed(data(0) + bytes(bad) + data(2))
    msgs = [e.user_message for e in drv.health().errors if isinstance(e, ProtocolError)]
    assert any("CRC" in m for m in msgs) and any("frames lost" in m for m in msgs)
    for seq in range(3, 104):  # a clean second of data
        clock.t += 0.01
        drv.feed(data(seq, n=(1.0 + seq, 2.0 + seq, 3.0 + seq, 4.0 + seq)))
    assert drv.health().ok, drv.health().errors


def test_a_long_gap_counts_as_a_dropout():
    drv, _ = make()
    drv.feed(data(0))
    drv.feed(data(21))
    assert drv.counters.lost_frames == 20
    assert drv.counters.dropouts == 1


def test_overload_flag_and_full_scale_reading_are_reported_on_the_right_pad():
    drv, clock = make(channel_map=ChannelMap(high_front=2, high_rear=3, low_front=0, low_rear=1))
    drv.feed(data(0, overload_mask=0b0100))
    h = drv.health()
    assert h.channel("high_front").overload and not h.channel("low_front").overload
    assert any("high_front" in e.user_message and "overloaded" in e.user_message for e in h.errors)
    drv.feed(data(1, n=(100_000.0, 0, 0, 0)))  # at full scale without the flag
    h = drv.health()
    assert h.channel("low_front").overload and not h.channel("high_front").overload
    assert drv.last is not None and not drv.last.valid
    assert drv.counters.overload_events == 2


def test_channel_fault_flag_is_a_device_fault():
    drv, _ = make()
    drv.feed(data(0, fault_mask=0b0010))
    h = drv.health()
    assert not h.ok and h.channel("high_rear").fault
    assert isinstance(h.errors[0], DeviceFault)
    assert drv.last is not None and drv.last.fault == (False, True, False, False)


def test_a_channel_frozen_for_eight_frames_is_dead():
    drv, _ = make()
    for seq in range(7):
        drv.feed(data(seq, n=(1.0 + seq, 2.0 + seq, 7.0, 4.0 + seq)))
    assert not drv.health().channel("low_front").frozen
    drv.feed(data(7, n=(9.0, 10.0, 7.0, 12.0)))
    h = drv.health()
    assert h.channel("low_front").frozen and not h.channel("high_front").frozen
    assert drv.counters.frozen_events == 1
    drv.feed(data(8, n=(9.0, 10.0, 7.1, 12.0)))
    assert drv.health().ok


def test_noise_is_detected_but_a_single_load_step_is_not():
    drv, _ = make(noise_limit_n=100.0)
    for k in range(10):  # slow ramps, and an axle arriving on channel 0 as one 20 kN step
        drv.feed(
            data(k, n=(1000.0 + 5 * k + (20_000.0 if k >= 5 else 0.0), 2000.0 + 0.3 * k, 3000.0 + 3 * k, 4000.0 + k))
        )
    assert drv.health().ok
    for k in range(6):
        drv.feed(data(10 + k, n=(1000.0, 2000.0 + (600.0 if k % 2 else -600.0), 3000.0, 4000.0 + k)))
    h = drv.health()
    assert h.channel("high_rear").noisy and not h.channel("high_front").noisy
    assert drv.counters.noisy_events == 1


def test_silence_makes_the_data_stale_in_data_time():
    drv, clock = make()
    assert drv.health().stale  # nothing received yet
    drv.feed(data(0, n=(1, 2, 3, 4)))
    clock.t += 0.05
    assert drv.health().ok
    clock.t += 0.04
    h = drv.health()
    assert h.stale and isinstance(h.errors[0], DeviceTimeout)
    drv.health()
    assert drv.counters.stale_events == 1
    drv.feed(data(1, n=(1.5, 2, 3, 4)))
    assert not drv.health().stale


def test_silence_watchdog_follows_the_time_scale_and_low_rates():
    fast, clock = make(time_scale=20.0)
    fast.feed(data(0))
    clock.t += 0.005  # 0.1 s of data time at x20
    assert fast.health().stale
    floored, clock = make(time_scale=20.0, min_host_timeout_s=0.05)
    floored.feed(data(0))
    clock.t += 0.04
    assert not floored.health().stale
    clock.t += 0.02
    assert floored.health().stale
    slow, clock = make()
    slow.feed(data(0, rate=10))
    clock.t += 0.25  # under three frame periods at 10 Hz
    assert not slow.health().stale
    clock.t += 0.1
    assert slow.health().stale


def test_a_failing_listener_is_counted_and_does_not_stop_the_others():
    drv, _ = make()
    seen: list[int] = []

    def bad(_s: PadLoads) -> None:
        raise RuntimeError("listener bug")

    drv.add_listener(bad)
    drv.add_listener(lambda s: seen.append(s.seq))
    drv.feed(data(0) + data(1))
    assert seen == [0, 1]
    assert drv.counters.listener_errors == 2
    drv.remove_listener(bad)
    drv.feed(data(2))
    assert drv.counters.listener_errors == 2


@pytest.mark.parametrize(
    "mapping, msg",
    [
        ({"high_front": 0, "high_rear": 0, "low_front": 2, "low_rear": 3}, "twice"),
        ({"high_front": 0, "high_rear": 1, "low_front": 2, "low_rear": 4}, "not an indicator channel"),
        ({"high_front": 0, "high_rear": 1, "low_front": 2}, "missing"),
        ({"high_front": 0, "high_rear": 1, "low_front": 2, "low_rear": 3, "middle": 1}, "unknown"),
    ],
)
def test_bad_channel_maps_are_configuration_errors(mapping, msg):
    with pytest.raises(ConfigurationError, match=msg):
        ChannelMap.from_mapping(mapping)


def test_channel_map_from_config():
    m = ChannelMap.from_mapping({"high_front": 3, "high_rear": 2, "low_front": 1, "low_rear": 0})
    assert m.as_tuple() == (3, 2, 1, 0)
    assert m.pad_of(1) == "low_front"


def test_impossible_command_arguments_are_refused_before_sending():
    drv, _ = make()
    with pytest.raises(ConfigurationError, match="frame rate"):
        drv.set_rate(0)
    with pytest.raises(ConfigurationError, match="span weight"):
        drv.span(0, -5.0)
    with pytest.raises(ConfigurationError, match="unknown pad"):
        drv.zero("middle")
    with pytest.raises(ConfigurationError, match="full scale"):
        LoadCells(ScriptedPort([]), full_scale_n=0.0)
    drv.port.assert_done()  # type: ignore[attr-defined]


def test_one_rogue_frame_far_ahead_does_not_blind_the_cells():
    """A CRC-valid frame with seq + 20000 (200 s ahead of a stream that moved 10 ms) is dropped, and every good
    frame after it is taken (issue 14 item 7: the old check dropped 3,000 good frames as "reordered")."""
    drv, clock = make()
    seen: list[int] = []
    drv.add_listener(lambda s: seen.append(s.seq))
    for seq in range(0, 10):
        clock.t += 0.01
        drv.feed(data(seq))
    clock.t += 0.01
    drv.feed(data(9 + 20000))  # the rogue
    for seq in range(10, 3010):
        clock.t += 0.01
        drv.feed(data(seq))
    assert seen == list(range(3010))
    assert drv.counters.implausible_jumps == 1 and drv.counters.lost_frames == 0


def test_a_rogue_frame_behind_and_a_restarted_counter_resynchronise():
    drv, clock = make()
    seen: list[int] = []
    drv.add_listener(lambda s: seen.append(s.seq))
    for seq in range(30000, 30010):
        clock.t += 0.01
        drv.feed(data(seq))
    drv.feed(data(30009 + 40000 - 65536))  # far behind: dropped like a late frame
    for seq in range(30010, 30020):
        clock.t += 0.01
        drv.feed(data(seq))
    assert seen == list(range(30000, 30020))
    # the indicator restarts its counter: three frames in sequence are the stream, taken up from the third
    for seq in range(0, 100):
        clock.t += 0.01
        drv.feed(data(seq))
    assert seen[20:] == list(range(2, 100))
    assert drv.counters.resyncs == 1
