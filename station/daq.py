"""Acquisition: one timebase for loads, angle, drive and strip events; ring buffers; raw samples to the log.

Each device's counter is unwrapped and mapped onto station time (s since the Daq started, in data time:
host time multiplied by the simulation's time scale) with a minimum-latency offset filter, so jitter in
the host receive time does not enter the data. Every raw sample goes to the sink (the log writer) as it
arrives, before anything is computed from it; then the ring buffers and the latest state are updated and
the listeners (safety monitor first) run, on the acquisition thread.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from .ports import (
    ZERO_LOADS,
    AngleSample,
    DeckPort,
    DriveSample,
    DriveState,
    InputEvent,
    LoadSample,
    PadLoads,
    RawSample,
    StripEvent,
)

log = logging.getLogger(__name__)

STREAMS = ("loads", "angle", "drive", "strip", "input")


def stream_of(raw: RawSample) -> str:
    """The stream name of a raw sample (one of STREAMS)."""
    if isinstance(raw, LoadSample):
        return "loads"
    if isinstance(raw, AngleSample):
        return "angle"
    if isinstance(raw, DriveSample):
        return "drive"
    if isinstance(raw, StripEvent):
        return "strip"
    return "input"


@dataclass(frozen=True)
class ClockSpec:
    """A device counter: tick (s per count), modulus (None: no wrap), periodic (one count per sample)."""

    tick_s: float
    modulus: int | None = None
    periodic: bool = True


# Defaults: indicator frames count at 100 Hz (16 bit), inclinometer and drive TPDOs carry no counter.
DEFAULT_CLOCKS: dict[str, ClockSpec] = {"loads": ClockSpec(0.01, 65536, True)}


class DeviceClock:
    """Maps one device's counter onto station time; counts lost samples (gaps) and counter resets."""

    # The offset may rise this fast (s per s) to follow a device clock that runs slow against the host.
    DRIFT_ALLOWANCE = 1e-4
    # A sample later than the filtered offset by more than this resynchronises (device restarted, s).
    RESYNC_S = 1.0

    def __init__(self, spec: ClockSpec | None):
        self.spec = spec
        self._last: int | None = None
        self._ticks = 0
        self._offset: float | None = None
        self._last_host: float | None = None
        self.lost = 0
        self.resets = 0

    def stamp(self, counter: int | None, host_s: float) -> float:
        """Station time (s) of a sample with device ``counter`` received at host time ``host_s`` (s, scaled)."""
        spec = self.spec
        if spec is None or counter is None:
            return host_s
        if self._last is None:
            self._last = counter
        else:
            delta = counter - self._last
            if spec.modulus is not None:
                delta %= spec.modulus
                if delta > spec.modulus // 2:  # went backwards: out of order or restarted
                    delta -= spec.modulus
            self._last = counter
            if delta <= 0:
                self.resets += 1
                log.warning("device counter went back by %d: resynchronising the timebase", -delta)
                self._offset = None
                delta = 1
            elif spec.periodic and delta > 1:
                self.lost += delta - 1
            self._ticks += delta
        device_s = self._ticks * spec.tick_s
        raw_offset = host_s - device_s
        if self._offset is None or self._last_host is None:
            self._offset = raw_offset
        else:
            grown = self._offset + self.DRIFT_ALLOWANCE * max(0.0, host_s - self._last_host)
            self._offset = min(grown, raw_offset)
            if raw_offset - self._offset > self.RESYNC_S:
                self.resets += 1
                log.warning("device clock %.2f s behind the host: resynchronising", raw_offset - self._offset)
                self._offset = raw_offset
        self._last_host = host_s
        return device_s + self._offset


class Ring:
    """Fixed-capacity ring of rows of floats (column 0 is station time, s)."""

    def __init__(self, capacity: int, width: int):
        self._buf = np.zeros((capacity, width))
        self._n = 0  # total rows ever pushed
        self.capacity = capacity
        self._last_t = -math.inf
        self._unordered_at = -1  # push count of the latest row older than the one before it (-1: none)

    def push(self, row: tuple[float, ...]) -> None:
        if row[0] < self._last_t:
            self._unordered_at = self._n
        self._last_t = row[0]
        self._buf[self._n % self.capacity] = row
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    def rows(self) -> np.ndarray:
        """All buffered rows, oldest first (a copy)."""
        n, c = self._n, self.capacity
        if n <= c:
            return self._buf[:n].copy()
        i = n % c
        return np.concatenate((self._buf[i:], self._buf[:i]))

    def since(self, t0_s: float, t1_s: float = math.inf) -> np.ndarray:
        """Rows with t0_s <= t <= t1_s, oldest first.

        Called for every load sample while a group stands on the scale (the standstill window): with times in
        order it bisects and copies only the window, not the whole ring (at x20 on the simulated deck the full
        copy took more CPU than the process has)."""
        n, c = self._n, self.capacity
        if self._unordered_at >= 0 and n - self._unordered_at <= c:  # an out-of-order row is still held
            r = self.rows()
            return r[(r[:, 0] >= t0_s) & (r[:, 0] <= t1_s)] if len(r) else r
        segments = (self._buf[:n],) if n <= c else (self._buf[n % c :], self._buf[: n % c])
        parts = []
        for seg in segments:
            t = seg[:, 0]
            lo, hi = np.searchsorted(t, t0_s, "left"), np.searchsorted(t, t1_s, "right")
            if hi > lo:
                parts.append(seg[lo:hi])
        if not parts:
            return np.zeros((0, self._buf.shape[1]))
        return parts[0].copy() if len(parts) == 1 else np.concatenate(parts)


@dataclass(frozen=True)
class DeckState:
    """The latest of everything, on station time (s). Immutable: safe to hand to any thread."""

    t_s: float = 0.0
    angle_rad: float = math.nan
    angle_t_s: float = -math.inf
    jack_angle_rad: float = math.nan
    velocity_rad_s: float = 0.0
    drive_state: DriveState = DriveState.UNKNOWN
    drive_t_s: float = -math.inf
    lower_limit: bool = False
    upper_limit: bool = False
    loads: PadLoads = ZERO_LOADS
    loads_t_s: float = -math.inf
    load_motion: bool = False
    load_faults: tuple[str, ...] = ()
    strip_closed: frozenset[int] = frozenset()
    log_error: str = ""  # why the raw-sample log cannot take samples ("" while it can): a safety trip
    inputs: tuple[tuple[str, bool], ...] = ()
    last_host_s: tuple[tuple[str, float], ...] = ()  # per stream: host time (unscaled, s) of the last sample

    def input_active(self, name: str) -> bool:
        return dict(self.inputs).get(name, False)

    def host_age_s(self, stream: str, now_host_s: float) -> float:
        """Host seconds since the last sample of ``stream`` (inf if none yet)."""
        t = dict(self.last_host_s).get(stream)
        return math.inf if t is None else now_host_s - t


@dataclass(frozen=True)
class StampedSample:
    """A raw sample with its station time (s)."""

    t_s: float
    stream: str
    raw: RawSample


class RawSink(Protocol):
    """Where raw samples go first (the log writer): must not block (it queues and batches). A sink that raises
    cannot take samples: the Daq puts the reason into DeckState.log_error (a safety trip) and stops writing until
    ``Daq.log_recovered()`` (the sink was reopened)."""

    def write(self, sample: StampedSample) -> None: ...


Listener = Callable[[StampedSample, DeckState], None]


@dataclass
class DaqCounters:
    samples: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STREAMS, 0))
    sink_errors: int = 0
    listener_errors: int = 0
    log_recoveries: int = 0


class Daq:
    """Acquisition over a DeckPort. ``start()`` subscribes; samples are processed on the caller's thread."""

    def __init__(
        self,
        port: DeckPort,
        sink: RawSink | None = None,
        *,
        clocks: dict[str, ClockSpec] | None = None,
        time_scale: float = 1.0,
        ring_s: float = 600.0,
        epoch_host_s: float | None = None,
    ):
        if not time_scale > 0:
            raise ValueError(f"time scale must be positive, got {time_scale}")
        self.port = port
        self.sink = sink
        self.time_scale = time_scale
        specs = DEFAULT_CLOCKS if clocks is None else clocks
        self.clocks = {s: DeviceClock(specs.get(s)) for s in STREAMS}
        self._epoch = epoch_host_s
        self._lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._state = DeckState()
        self._last_host: dict[str, float] = {}
        n_loads = int(ring_s * 100) + 1
        self.loads_ring = Ring(n_loads, 5)  # t, high_front, high_rear, low_front, low_rear
        self.angle_ring = Ring(n_loads, 2)  # t, angle_rad
        self.drive_ring = Ring(n_loads, 3)  # t, jack_angle_rad, velocity
        self.strip_events: deque[tuple[float, frozenset[int]]] = deque(maxlen=20000)
        # load samples that carried a fault (overload, channel fault, noisy): (t, faults), sparse
        self.load_fault_marks: deque[tuple[float, tuple[str, ...]]] = deque(maxlen=n_loads)
        self.counters = DaqCounters()
        self._started = False

    def start(self) -> None:
        if not self._started:
            self._started = True
            self.port.subscribe(self.on_raw)

    def add_listener(self, listener: Listener, first: bool = False) -> None:
        with self._lock:
            if first:
                self._listeners.insert(0, listener)
            else:
                self._listeners.append(listener)

    def latest(self) -> DeckState:
        with self._lock:
            return self._state

    @property
    def log_error(self) -> str:
        """Why the raw-sample log failed ("" while it takes samples)."""
        return self.latest().log_error

    def log_recovered(self) -> str:
        """The sink takes samples again (it was reopened): writing resumes with the next sample. Returns the
        failure that is cleared ("" if there was none)."""
        with self._lock:
            was = self._state.log_error
            if was:
                self._state = replace(self._state, log_error="")
                self.counters.log_recoveries += 1
        return was

    def sink_not_ready(self) -> str | None:
        """Why the sink could not take a tilt's samples now (its own ``not_ready()`` check: write access, free
        space), or None when it can or cannot tell."""
        if self._state.log_error:
            return f"the raw-sample log failed: {self._state.log_error}"
        check = getattr(self.sink, "not_ready", None)
        if check is None:
            return None
        try:
            reason: str | None = check()
        except Exception as exc:  # noqa: BLE001 - a check that fails is itself a reason
            reason = f"the log check failed: {exc}"
        return reason

    @property
    def lost_samples(self) -> int:
        return sum(c.lost for c in self.clocks.values())

    def on_raw(self, raw: RawSample) -> None:
        """Process one raw sample (the port's callback; any acquisition thread)."""
        stream = stream_of(raw)
        with self._lock:
            if self._epoch is None:
                self._epoch = raw.host_t_s
            host_s = (raw.host_t_s - self._epoch) * self.time_scale
            t_s = self.clocks[stream].stamp(raw.counter, host_s)
            stamped = StampedSample(t_s, stream, raw)
            if self.sink is not None and not self._state.log_error:
                try:
                    self.sink.write(stamped)
                except Exception as exc:  # noqa: BLE001 - a log failure must not stop the acquisition ...
                    # ... but it is a safety trip: raw samples are stored before anything is computed from them
                    self.counters.sink_errors += 1
                    why = getattr(exc, "user_message", None) or f"{type(exc).__name__}: {exc}"
                    log.error("raw-sample log failed, no more samples are written: %s", why, exc_info=exc)
                    self._state = replace(self._state, log_error=str(why))
            self.counters.samples[stream] += 1
            self._last_host[stream] = raw.host_t_s
            self._state = self._update(self._state, stamped)
            state = self._state
            listeners = tuple(self._listeners)
        for listener in listeners:  # outside the lock: listeners may take their own locks
            try:
                listener(stamped, state)
            except Exception:  # noqa: BLE001 - one faulty listener must not silence the others
                self.counters.listener_errors += 1
                log.exception("sample listener %r failed", listener)

    def _update(self, s: DeckState, st: StampedSample) -> DeckState:
        raw, t = st.raw, st.t_s
        hosts = tuple(sorted(self._last_host.items()))
        if isinstance(raw, LoadSample):
            ld = raw.loads
            self.loads_ring.push((t, ld.high_front_n, ld.high_rear_n, ld.low_front_n, ld.low_rear_n))
            if raw.faults:
                self.load_fault_marks.append((t, raw.faults))
            return replace(
                s, t_s=t, loads=ld, loads_t_s=t, load_motion=raw.motion, load_faults=raw.faults, last_host_s=hosts
            )
        if isinstance(raw, AngleSample):
            self.angle_ring.push((t, raw.angle_rad))
            return replace(s, t_s=t, angle_rad=raw.angle_rad, angle_t_s=t, last_host_s=hosts)
        if isinstance(raw, DriveSample):
            self.drive_ring.push((t, raw.jack_angle_rad, raw.velocity_rad_s))
            return replace(
                s,
                t_s=t,
                drive_state=raw.state,
                drive_t_s=t,
                jack_angle_rad=raw.jack_angle_rad,
                velocity_rad_s=raw.velocity_rad_s,
                lower_limit=raw.lower_limit,
                upper_limit=raw.upper_limit,
                last_host_s=hosts,
            )
        if isinstance(raw, StripEvent):
            self.strip_events.append((t, raw.closed))
            return replace(s, t_s=t, strip_closed=raw.closed, last_host_s=hosts)
        assert isinstance(raw, InputEvent)
        inputs = dict(s.inputs)
        inputs[raw.name] = raw.active
        return replace(s, t_s=t, inputs=tuple(sorted(inputs.items())), last_host_s=hosts)

    # --- windows ------------------------------------------------------------------------
    def load_window(self, duration_s: float) -> np.ndarray:
        """Load rows (t, hf, hr, lf, lr) of the last ``duration_s`` seconds of station time."""
        with self._lock:
            t_end = self._state.loads_t_s
            return self.loads_ring.since(t_end - duration_s)

    def load_faults_between(self, t0_s: float, t1_s: float = math.inf) -> list[str]:
        """The distinct load-cell faults of the samples in [t0_s, t1_s] (station time), in order of appearance."""
        found: list[tuple[str, ...]] = []
        with self._lock:
            for t, fs in reversed(self.load_fault_marks):  # newest first: stop at the window's start
                if t < t0_s:
                    break
                if t <= t1_s:
                    found.append(fs)
        return list(dict.fromkeys(f for fs in reversed(found) for f in fs))

    def window_faults(self, duration_s: float) -> list[str]:
        """The load-cell faults in the last ``duration_s`` of load samples (the weighing window)."""
        t_end = self.latest().loads_t_s
        return self.load_faults_between(t_end - duration_s, t_end)

    def tilt_rows(self, t0_s: float, t1_s: float) -> np.ndarray:
        """Load rows in [t0_s, t1_s] with the inclinometer angle at each load time (rad) as column 5.

        The angle is linearly interpolated between its samples (same timebase); rows outside the span of
        angle samples are dropped rather than extrapolated.
        """
        with self._lock:
            loads = self.loads_ring.since(t0_s, t1_s)
            ang = self.angle_ring.since(t0_s - 1.0, t1_s + 1.0)
        if len(loads) == 0 or len(ang) < 2:
            return np.zeros((0, 6))
        keep = (loads[:, 0] >= ang[0, 0]) & (loads[:, 0] <= ang[-1, 0])
        loads = loads[keep]
        theta = np.interp(loads[:, 0], ang[:, 0], ang[:, 1])
        return np.column_stack((loads, theta))
