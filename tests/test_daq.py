"""Acquisition: the timebase from device counters, ring buffers, and raw samples to the sink first."""

from __future__ import annotations

import numpy as np
import pytest

from station.daq import ClockSpec, Daq, DeviceClock, Ring, StampedSample
from station.ports import AngleSample, LoadSample, PadLoads
from tests.test_sequencer import FakeDeck


def test_counter_unwraps_across_the_modulus_and_counts_gaps() -> None:
    clock = DeviceClock(ClockSpec(0.01, 256, True))
    times = []
    counter, host = 250, 0.0
    for i in range(20):
        step = 3 if i == 10 else 1  # two frames lost
        counter = (counter + step) % 256
        host += 0.01 * step
        times.append(clock.stamp(counter, host))
    d = np.diff(times)
    assert d == pytest.approx([0.01] * 9 + [0.03] + [0.01] * 9)
    assert clock.lost == 2


def test_timebase_rejects_host_jitter() -> None:
    rng = np.random.default_rng(42)
    clock = DeviceClock(ClockSpec(0.01, 65536, True))
    true_t = np.arange(2000) * 0.01
    latency = 0.002 + rng.exponential(0.004, true_t.size)  # USB/serial receive latency, always > 0
    stamped = np.array(
        [clock.stamp(i % 65536, t + lat) for i, (t, lat) in enumerate(zip(true_t, latency, strict=True))]
    )
    err = stamped - true_t
    # after the first frames the offset follows the smallest latency seen: order kept, jitter gone
    assert np.all(np.diff(stamped) > 0)
    assert np.ptp(err[100:]) < 1e-3
    assert np.ptp(latency) > 0.01  # the jitter that was removed


def test_counter_going_back_resynchronises() -> None:
    clock = DeviceClock(ClockSpec(0.01, 65536, True))
    for i in range(10):
        clock.stamp(100 + i, 0.01 * i)
    t = clock.stamp(5, 0.2)  # the device restarted
    assert clock.resets == 1
    assert t == pytest.approx(0.2, abs=0.02)


def test_ring_keeps_the_newest_rows_in_order() -> None:
    r = Ring(5, 2)
    for i in range(12):
        r.push((float(i), float(i * 10)))
    rows = r.rows()
    assert list(rows[:, 0]) == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert list(r.since(9.0)[:, 1]) == [90.0, 100.0, 110.0]


class _Sink:
    def __init__(self) -> None:
        self.samples: list[StampedSample] = []
        self.fail = False

    def write(self, sample: StampedSample) -> None:
        if self.fail:
            raise RuntimeError("disk full")
        self.samples.append(sample)


def test_sink_gets_every_sample_before_any_listener() -> None:
    deck = FakeDeck()
    sink = _Sink()
    daq = Daq(deck, sink)
    seen_by_listener: list[int] = []
    daq.add_listener(lambda s, st: seen_by_listener.append(len(sink.samples)))
    daq.start()
    deck.step(10)
    assert len(sink.samples) == 30 == daq.counters.samples["loads"] * 3
    assert seen_by_listener == list(range(1, 31))  # each listener call saw its sample already in the sink


def test_a_failing_sink_does_not_stop_the_acquisition() -> None:
    deck = FakeDeck()
    sink = _Sink()
    sink.fail = True
    daq = Daq(deck, sink)
    calls = []
    daq.add_listener(lambda s, st: calls.append((s, st)))
    daq.start()
    deck.step(3)
    # the acquisition goes on (the safety monitor must see the deck), but the first failure is a failed log:
    # it is reported once in the state (a safety trip, station.safety.guard_log) and not tried again
    assert len(calls) == 9 and daq.counters.sink_errors == 1
    assert "disk full" in daq.latest().log_error and all(st.log_error for _, st in calls)
    why = daq.sink_not_ready()
    assert why is not None and "disk full" in why


def test_tilt_rows_put_the_angle_on_the_load_timebase() -> None:
    deck = FakeDeck()
    daq = Daq(deck, epoch_host_s=0.0, clocks={})
    daq.start()
    # angle samples at 50 Hz, loads at 100 Hz, offset by 3 ms; angle = 0.1 rad/s * t
    for k in range(200):
        t = k * 0.01 + 0.003
        daq.on_raw(LoadSample(None, t, PadLoads(1.0, 2.0, 3.0, 4.0)))
        if k % 2 == 0:
            daq.on_raw(AngleSample(None, k * 0.01, 0.1 * k * 0.01))
    rows = daq.tilt_rows(0.5, 1.5)
    assert len(rows) == 100  # loads at 0.503 ... 1.493 s
    assert rows[:, 5] == pytest.approx(0.1 * rows[:, 0], abs=1e-12)
    assert rows[0, 1:5] == pytest.approx([1.0, 2.0, 3.0, 4.0])


def test_time_scale_puts_samples_in_data_time() -> None:
    deck = FakeDeck()
    daq = Daq(deck, time_scale=20.0, epoch_host_s=0.0, clocks={})
    daq.on_raw(AngleSample(None, 0.5, 0.0))
    assert daq.latest().angle_t_s == pytest.approx(10.0)
    with pytest.raises(ValueError, match="time scale"):
        Daq(deck, time_scale=0.0)
