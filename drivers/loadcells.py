"""Driver of the 4-channel serial weighing indicator under the scale pads (frame format: drivers/serial_frames.py).

The driver takes an already-open pyserial port (or anything with read/write/in_waiting), runs one reader thread
that decodes frames, checks CRC, sequence (lost, duplicate, reordered frames), overload, channel faults, frozen
and noisy channels, and hands named pad loads in N to listeners. Commands (zero, span, rate, identify) wait for
the indicator's tagged acknowledgement. Nothing here raises from the reader thread: problems go into `counters`
and `health()`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

from .errors import ConfigurationError, DeviceError, DeviceFault, DeviceTimeout, ProtocolError
from .serial_frames import (
    COUNTS_PER_N,
    N_CHANNELS,
    RESULT_OK,
    RESULT_REFUSED,
    SEQ_MODULO,
    DataFrame,
    FrameDecoder,
    FrameError,
    ReplyFrame,
    encode_command,
)

log = logging.getLogger(__name__)

DEVICE = "loadcells"
PAD_NAMES = ("high_front", "high_rear", "low_front", "low_rear")
DEFAULT_FULL_SCALE_N = 100_000.0
DEFAULT_COMMAND_TIMEOUT_S = 2.0  # generous: pty and USB-serial latency can spike above 100 ms
DEFAULT_STALE_AFTER_S = 0.08  # data time without a valid frame before the data is stale (>= 3 periods)
DEFAULT_FROZEN_AFTER_S = 0.08  # identical value on a channel for this long (>= 3 frames) -> frozen
DEFAULT_NOISE_LIMIT_FRACTION = 1e-3  # median |second difference| above this fraction of full scale -> noisy
ERROR_WINDOW_S = 1.0  # data time during which a CRC error or lost frame stays reported in health
NOISE_WINDOW = 5  # samples in the median; a single step (two large second differences) does not trip it
MIN_STALE_PERIODS = 3
# Frames the counter check dropped (out of order, or a jump the elapsed host time cannot explain) that follow one
# another in sequence this many times are the stream itself: resynchronise on them (a rogue CRC-valid frame or
# a restarted indicator must not blind the cells until the counter wraps).
RESYNC_FRAMES = 3
JUMP_SLACK_S = 1.0  # a forward counter jump may exceed the elapsed data time by this much (s)
RATE_MIN_HZ, RATE_MAX_HZ = 1, 200
READ_TIMEOUT_S = 0.05


class SerialPort(Protocol):
    """The part of pyserial's Serial the driver uses."""

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes, /) -> int | None: ...

    @property
    def in_waiting(self) -> int: ...


@dataclass(frozen=True)
class ChannelMap:
    """Which indicator channel (0..3) sits under each pad corner."""

    high_front: int = 0
    high_rear: int = 1
    low_front: int = 2
    low_rear: int = 3

    def __post_init__(self) -> None:
        chans = self.as_tuple()
        for name, ch in zip(PAD_NAMES, chans, strict=True):
            if not isinstance(ch, int) or isinstance(ch, bool) or not 0 <= ch < N_CHANNELS:
                raise ConfigurationError(
                    DEVICE, f"channel map: {name} = {ch!r} is not an indicator channel", "use 0, 1, 2 or 3"
                )
        if len(set(chans)) != N_CHANNELS:
            raise ConfigurationError(
                DEVICE,
                f"channel map uses a channel twice: {dict(zip(PAD_NAMES, chans, strict=True))}",
                "give each of high_front, high_rear, low_front, low_rear its own channel 0..3",
            )

    def as_tuple(self) -> tuple[int, int, int, int]:
        """Indicator channel of (high_front, high_rear, low_front, low_rear)."""
        return (self.high_front, self.high_rear, self.low_front, self.low_rear)

    def pad_of(self, channel: int) -> str:
        """Pad name wired to indicator `channel`."""
        return PAD_NAMES[self.as_tuple().index(channel)]

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "channel map") -> ChannelMap:
        """From a config table {high_front = 0, high_rear = 1, low_front = 2, low_rear = 3}."""
        unknown = set(data) - set(PAD_NAMES)
        missing = [n for n in PAD_NAMES if n not in data]
        if unknown or missing:
            raise ConfigurationError(
                DEVICE,
                f"{source}: "
                + (f"unknown key(s) {sorted(unknown)} " if unknown else "")
                + (f"missing key(s) {missing}" if missing else ""),
                "the table needs exactly high_front, high_rear, low_front, low_rear",
            )
        return cls(**{n: data[n] for n in PAD_NAMES})


@dataclass(frozen=True, slots=True)
class PadLoads:
    """One indicator sample as pad loads in N (perpendicular to the deck), stamped with device and host time.

    device_t_s: sequence counter / rate, unwrapped across counter wrap, from the first frame seen (s).
    host_t_s: the driver clock (time.monotonic by default) when the frame was decoded (s).
    channels_n: the raw indicator channels 0..3 in N. overload/fault/noisy: per pad, in PAD_NAMES order.
    """

    seq: int
    device_t_s: float
    host_t_s: float
    high_front_n: float
    high_rear_n: float
    low_front_n: float
    low_rear_n: float
    channels_n: tuple[float, float, float, float]
    overload: tuple[bool, bool, bool, bool]
    fault: tuple[bool, bool, bool, bool]
    motion: bool
    noisy: tuple[bool, bool, bool, bool] = (False, False, False, False)  # the channel's noise detector, per pad

    @property
    def high_n(self) -> float:
        """High-side pad load (front + rear cell), N."""
        return self.high_front_n + self.high_rear_n

    @property
    def low_n(self) -> float:
        """Low-side pad load, N."""
        return self.low_front_n + self.low_rear_n

    @property
    def total_n(self) -> float:
        return self.high_n + self.low_n

    @property
    def valid(self) -> bool:
        """No overload and no channel fault on any pad."""
        return not (any(self.overload) or any(self.fault))


@dataclass(frozen=True, slots=True)
class Identity:
    model: str
    serial: str
    firmware: str


@dataclass
class LoadCellCounters:
    """Running totals since start (the reader thread writes, anyone reads)."""

    frames_ok: int = 0
    crc_errors: int = 0
    garbage_bytes: int = 0
    bad_frames: int = 0
    lost_frames: int = 0
    duplicate_frames: int = 0
    reordered_frames: int = 0
    implausible_jumps: int = 0  # counter jumps ahead of the elapsed time: the frame is dropped
    resyncs: int = 0  # the counter check resynchronised on the incoming stream
    dropouts: int = 0  # gaps of at least the stale time, seen when frames resume
    stale_events: int = 0
    overload_events: int = 0
    fault_events: int = 0
    frozen_events: int = 0
    noisy_events: int = 0
    replies: int = 0
    unexpected_replies: int = 0
    listener_errors: int = 0
    read_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class ChannelHealth:
    pad: str
    channel: int
    overload: bool
    fault: bool
    frozen: bool
    noisy: bool

    @property
    def ok(self) -> bool:
        return not (self.overload or self.fault or self.frozen or self.noisy)


@dataclass(frozen=True)
class LoadCellHealth:
    """Snapshot of the indicator's state. `errors` holds one DeviceError per current problem."""

    ok: bool
    stale: bool
    last_frame_age_s: float | None
    rate_hz: int | None
    last_device_t_s: float | None
    channels: tuple[ChannelHealth, ...]
    errors: tuple[DeviceError, ...]
    counters: dict[str, int] = field(default_factory=dict)

    def channel(self, pad: str) -> ChannelHealth:
        for c in self.channels:
            if c.pad == pad:
                return c
        raise KeyError(pad)


class _ChannelWatch:
    """Frozen and noise detectors of one channel (cheap: a few comparisons and a 5-value median per frame)."""

    __slots__ = ("last", "same", "hist", "d2", "frozen", "noisy")

    def __init__(self) -> None:
        self.last: int | None = None
        self.same = 0
        self.hist: deque[int] = deque(maxlen=3)
        self.d2: deque[int] = deque(maxlen=NOISE_WINDOW)
        self.frozen = False
        self.noisy = False

    def reset(self) -> None:
        self.last, self.same, self.frozen, self.noisy = None, 0, False, False
        self.hist.clear()
        self.d2.clear()


class LoadCells:
    """Reader of the weighing indicator on an open port.

    full_scale_n: the cells' range in N (a reading at or beyond it counts as overload).
    time_scale: data seconds per host second (a simulated deck run faster than real time); the silence
    watchdog allows stale_after_s of data time, i.e. stale_after_s / time_scale of host time, but never less
    than min_host_timeout_s of host time (host scheduling jitter; 0 = no floor).
    clock: host clock in s (inject a fake one in tests).
    """

    def __init__(
        self,
        port: SerialPort,
        channel_map: ChannelMap | None = None,
        *,
        full_scale_n: float = DEFAULT_FULL_SCALE_N,
        stale_after_s: float = DEFAULT_STALE_AFTER_S,
        frozen_after_s: float = DEFAULT_FROZEN_AFTER_S,
        noise_limit_n: float | None = None,
        time_scale: float = 1.0,
        min_host_timeout_s: float = 0.0,
        command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
    ):
        if not (math.isfinite(full_scale_n) and full_scale_n > 0):
            raise ConfigurationError(DEVICE, f"full scale {full_scale_n!r} N must be a positive number")
        for name, val in (
            ("stale_after_s", stale_after_s),
            ("frozen_after_s", frozen_after_s),
            ("time_scale", time_scale),
            ("command_timeout_s", command_timeout_s),
        ):
            if not (math.isfinite(val) and val > 0):
                raise ConfigurationError(DEVICE, f"{name} = {val!r} must be a positive number")
        self.port = port
        self.channel_map = channel_map or ChannelMap()
        self.full_scale_n = float(full_scale_n)
        self.stale_after_s = stale_after_s
        self.frozen_after_s = frozen_after_s
        self.noise_limit_n = (
            noise_limit_n if noise_limit_n is not None else DEFAULT_NOISE_LIMIT_FRACTION * self.full_scale_n
        )
        self.time_scale = time_scale
        if not (math.isfinite(min_host_timeout_s) and min_host_timeout_s >= 0):
            raise ConfigurationError(DEVICE, f"min_host_timeout_s = {min_host_timeout_s!r} must be >= 0")
        self.min_host_timeout_s = min_host_timeout_s
        self.command_timeout_s = command_timeout_s
        self.clock = clock
        self.counters = LoadCellCounters()
        self.bytes_consumed = 0  # bytes read and fully decoded (their samples delivered): a simulation paces on it
        self.on_consumed: Callable[[], None] | None = None  # called after each chunk is consumed (a simulation's gate)
        self._decoder = FrameDecoder()
        self._map = self.channel_map.as_tuple()
        self._listeners: list[Callable[[PadLoads], None]] = []
        self._lock = threading.Lock()  # guards state shared with health() and commands
        self._cmd_lock = threading.Lock()  # one command on the wire at a time
        self._pending: dict[int, tuple[threading.Event, list[ReplyFrame]]] = {}
        self._tag = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        # sequence / time state
        self._last_seq: int | None = None
        self._dropped_seq: int | None = None  # the last frame the counter check dropped, and how many in a row
        self._dropped_run = 0
        self._device_t_s = 0.0
        self._rate_hz: int | None = None
        self._last_host_t: float | None = None
        self._stale = False
        self._last: PadLoads | None = None
        self._watch = [_ChannelWatch() for _ in range(N_CHANNELS)]
        self._overload_mask = 0
        self._fault_mask = 0
        self._last_crc_host_t: float | None = None  # host time of the latest CRC error / lost frame
        self._last_loss_host_t: float | None = None

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> LoadCells:
        """Start the reader thread (idempotent). Returns self."""
        if self._thread is not None:
            return self
        if getattr(self.port, "timeout", 0) is None:
            # a blocking read would keep the reader from ever seeing stop()
            self.port.timeout = READ_TIMEOUT_S  # type: ignore[attr-defined]
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="loadcells-reader", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the reader thread; the port stays open (its owner closes it)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> LoadCells:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                n = self.port.in_waiting
                data = self.port.read(n if n > 0 else 1)
                if n <= 0 and data:  # woke on a frame's first byte: take the rest of it too (one decode)
                    n = self.port.in_waiting
                    if n > 0:
                        data += self.port.read(n)
            except Exception as exc:  # a dead port must not kill the thread silently
                self.counters.read_errors += 1
                level = logging.WARNING if self.counters.read_errors == 1 else logging.DEBUG
                log.log(level, "load-cell port read failed: %s", exc)
                if self._stop.wait(READ_TIMEOUT_S):
                    break
                continue
            if data:
                self.feed(data)

    # --- decoding --------------------------------------------------------------------------
    def feed(self, data: bytes, host_t_s: float | None = None) -> None:
        """Process received bytes (the reader thread calls this; tests may call it directly)."""
        t = self.clock() if host_t_s is None else host_t_s
        frames = self._decoder.feed(data)
        c = self.counters
        if self._decoder.crc_errors != c.crc_errors:
            self._last_crc_host_t = t
        c.crc_errors = self._decoder.crc_errors
        c.garbage_bytes = self._decoder.garbage_bytes
        c.bad_frames = self._decoder.bad_frames
        try:
            for fr in frames:
                if isinstance(fr, DataFrame):
                    self._on_data(fr, t)
                else:
                    self._on_reply(fr)
        finally:
            self.bytes_consumed += len(data)
            hook = self.on_consumed
            if hook is not None:
                hook()

    def _on_data(self, fr: DataFrame, host_t: float) -> None:
        c = self.counters
        with self._lock:
            if self._last_seq is None:
                self._device_t_s = fr.seq / fr.rate_hz
            else:
                d = (fr.seq - self._last_seq) % SEQ_MODULO
                if d == 0:
                    c.duplicate_frames += 1
                    return
                last_host = self._last_host_t if self._last_host_t is not None else host_t
                elapsed_s = (host_t - last_host) * self.time_scale
                jump = 1 < d < SEQ_MODULO // 2 and d / fr.rate_hz > elapsed_s + JUMP_SLACK_S
                if d >= SEQ_MODULO // 2 or jump:
                    if not self._resync(fr.seq):
                        if jump:
                            c.implausible_jumps += 1
                            log.debug("load-cell frame %d jumps %d ahead of %d: dropped", fr.seq, d, self._last_seq)
                        else:
                            c.reordered_frames += 1
                            log.debug("load-cell frame %d arrived after %d: dropped", fr.seq, self._last_seq)
                        return
                    d = 1  # resynchronised: this frame follows the stream it belongs to
                if d > 1:
                    c.lost_frames += d - 1
                    self._last_loss_host_t = host_t
                    gap_s = d / fr.rate_hz
                    if gap_s > self._stale_limit_s(fr.rate_hz):
                        c.dropouts += 1
                        log.warning("load cells: %d frames (%.3f s) missing before seq %d", d - 1, gap_s, fr.seq)
                self._device_t_s += d / fr.rate_hz
            self._last_seq = fr.seq
            self._dropped_seq, self._dropped_run = None, 0
            self._rate_hz = fr.rate_hz
            self._last_host_t = host_t
            self._stale = False
            c.frames_ok += 1
            new_faults = fr.fault_mask & ~self._fault_mask
            if new_faults:
                c.fault_events += 1
                log.warning("load cells: channel fault, mask 0x%x", fr.fault_mask)
            self._fault_mask = fr.fault_mask
            frozen_n = max(MIN_STALE_PERIODS, math.ceil(self.frozen_after_s * fr.rate_hz - 1e-9))
            noise_limit_counts = self.noise_limit_n * COUNTS_PER_N
            fs_counts = self.full_scale_n * COUNTS_PER_N
            overload_mask = fr.overload_mask
            for ch in range(N_CHANNELS):
                v = fr.counts[ch]
                if abs(v) >= fs_counts:
                    overload_mask |= 1 << ch
                w = self._watch[ch]
                if (fr.fault_mask | overload_mask) >> ch & 1:
                    # a faulted or saturated channel's value says nothing: restart its detectors
                    w.reset()
                    continue
                w.same = w.same + 1 if v == w.last else 1
                w.last = v
                frozen = w.same >= frozen_n
                if frozen and not w.frozen:
                    c.frozen_events += 1
                    log.warning("load-cell channel %d frozen at %d x 0.1 N", ch, v)
                w.frozen = frozen
                h = w.hist
                h.append(v)
                if len(h) == 3:
                    w.d2.append(abs(h[2] - 2 * h[1] + h[0]))
                    if len(w.d2) == NOISE_WINDOW:
                        noisy = sorted(w.d2)[NOISE_WINDOW // 2] > noise_limit_counts
                        if noisy and not w.noisy:
                            c.noisy_events += 1
                            log.warning("load-cell channel %d is noisy", ch)
                        w.noisy = noisy
            if overload_mask & ~self._overload_mask:
                c.overload_events += 1
                log.warning("load cells: overload on channel mask 0x%x", overload_mask)
            self._overload_mask = overload_mask
            m = self._map
            loads = fr.loads_n
            sample = PadLoads(
                seq=fr.seq,
                device_t_s=self._device_t_s,
                host_t_s=host_t,
                high_front_n=loads[m[0]],
                high_rear_n=loads[m[1]],
                low_front_n=loads[m[2]],
                low_rear_n=loads[m[3]],
                channels_n=loads,
                overload=(
                    bool(overload_mask >> m[0] & 1),
                    bool(overload_mask >> m[1] & 1),
                    bool(overload_mask >> m[2] & 1),
                    bool(overload_mask >> m[3] & 1),
                ),
                fault=(
                    bool(fr.fault_mask >> m[0] & 1),
                    bool(fr.fault_mask >> m[1] & 1),
                    bool(fr.fault_mask >> m[2] & 1),
                    bool(fr.fault_mask >> m[3] & 1),
                ),
                motion=fr.motion,
                noisy=(
                    self._watch[m[0]].noisy,
                    self._watch[m[1]].noisy,
                    self._watch[m[2]].noisy,
                    self._watch[m[3]].noisy,
                ),
            )
            self._last = sample
            listeners = tuple(self._listeners)
        for cb in listeners:
            try:
                cb(sample)
            except Exception:
                c.listener_errors += 1
                log.exception("load-cell listener %r failed", cb)

    def _on_reply(self, fr: ReplyFrame) -> None:
        self.counters.replies += 1
        with self._lock:
            slot = self._pending.get(fr.tag)
        if slot is None:
            self.counters.unexpected_replies += 1
            log.debug("load cells: reply with unknown tag %d: %s", fr.tag, fr.text)
            return
        slot[1].append(fr)
        slot[0].set()

    def _resync(self, seq: int) -> bool:
        """Count a dropped frame; True once RESYNC_FRAMES dropped frames in a row follow one another in
        sequence (the stream really is there: take it up from this frame). Call with the lock held."""
        if self._dropped_seq is not None and (seq - self._dropped_seq) % SEQ_MODULO == 1:
            self._dropped_run += 1
        else:
            self._dropped_run = 1
        self._dropped_seq = seq
        if self._dropped_run < RESYNC_FRAMES:
            return False
        self.counters.resyncs += 1
        log.warning("load cells: frame counter resynchronised at %d (was %s)", seq, self._last_seq)
        return True

    def _stale_limit_s(self, rate_hz: int) -> float:
        return max(self.stale_after_s, MIN_STALE_PERIODS / rate_hz)

    # --- listeners and state ---------------------------------------------------------------
    def add_listener(self, callback: Callable[[PadLoads], None]) -> None:
        """Call `callback(sample)` from the reader thread for every accepted frame; keep it short."""
        with self._lock:
            self._listeners.append(callback)

    def remove_listener(self, callback: Callable[[PadLoads], None]) -> None:
        with self._lock:
            if callback in self._listeners:
                self._listeners.remove(callback)

    @property
    def last(self) -> PadLoads | None:
        """The latest accepted sample, or None before the first."""
        return self._last

    def health(self, now_s: float | None = None) -> LoadCellHealth:
        """Current health; `now_s` is the driver clock (default: read it now)."""
        now = self.clock() if now_s is None else now_s
        errors: list[DeviceError] = []
        with self._lock:
            rate = self._rate_hz
            age = None if self._last_host_t is None else now - self._last_host_t
            # silence allowed in host time = stale data time / time scale
            limit = max(self._stale_limit_s(rate or 100) / self.time_scale, self.min_host_timeout_s)
            stale = age is None or age > limit
            if stale and not self._stale and age is not None:
                self.counters.stale_events += 1
                log.warning("load cells: no valid frame for %.3f s", age)
            self._stale = stale and age is not None
            chans: list[ChannelHealth] = []
            for pad, ch in zip(PAD_NAMES, self._map, strict=True):
                w = self._watch[ch]
                chans.append(
                    ChannelHealth(
                        pad=pad,
                        channel=ch,
                        overload=bool(self._overload_mask >> ch & 1),
                        fault=bool(self._fault_mask >> ch & 1),
                        frozen=w.frozen,
                        noisy=w.noisy,
                    )
                )
            device_t = self._device_t_s if self._last_seq is not None else None
        if age is None:
            errors.append(DeviceTimeout(DEVICE, "no frame received yet", "check the serial cable, port and baud rate"))
        elif stale:
            errors.append(
                DeviceTimeout(
                    DEVICE,
                    f"no valid frame for {age * self.time_scale:.3f} s",
                    "check the indicator's power and the serial cable",
                )
            )
        window = ERROR_WINDOW_S / self.time_scale
        if self._last_crc_host_t is not None and now - self._last_crc_host_t <= window:
            errors.append(
                ProtocolError(
                    DEVICE,
                    f"CRC errors on the serial line ({self.counters.crc_errors} so far)",
                    "check the cable, its shield and the baud rate",
                )
            )
        if self._last_loss_host_t is not None and now - self._last_loss_host_t <= window:
            errors.append(
                ProtocolError(
                    DEVICE,
                    f"frames lost ({self.counters.lost_frames} so far)",
                    "check the cable; a busy host may also drop serial data",
                )
            )
        if not stale:
            for chh in chans:
                where = f"channel {chh.channel} ({chh.pad})"
                if chh.fault:
                    errors.append(DeviceFault(DEVICE, f"{where} reports a fault", "check that cell and its cable"))
                if chh.overload:
                    errors.append(
                        DeviceFault(
                            DEVICE,
                            f"{where} is overloaded (beyond {self.full_scale_n:.0f} N)",
                            "unload the pad; check the cell",
                        )
                    )
                if chh.frozen:
                    errors.append(
                        DeviceFault(
                            DEVICE,
                            f"{where} reads exactly the same value for over {self.frozen_after_s:.2f} s",
                            "the cell or its A/D channel is dead; check it",
                        )
                    )
                if chh.noisy:
                    errors.append(
                        DeviceFault(
                            DEVICE,
                            f"{where} is noisy (beyond {self.noise_limit_n:.0f} N)",
                            "check the cell's cable, shield and ground",
                        )
                    )
        return LoadCellHealth(
            ok=not errors,
            stale=stale,
            last_frame_age_s=age,
            rate_hz=rate,
            last_device_t_s=device_t,
            channels=tuple(chans),
            errors=tuple(errors),
            counters=self.counters.as_dict(),
        )

    # --- commands --------------------------------------------------------------------------
    def _channel_index(self, channel: int | str) -> int:
        if isinstance(channel, str):
            if channel not in PAD_NAMES:
                raise ConfigurationError(DEVICE, f"unknown pad {channel!r}", f"use one of {', '.join(PAD_NAMES)}")
            return self._map[PAD_NAMES.index(channel)]
        if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel < N_CHANNELS:
            raise ConfigurationError(DEVICE, f"indicator channel {channel!r} does not exist", "use 0, 1, 2 or 3")
        return channel

    def command(self, verb: str, *args: float | int | str, timeout_s: float | None = None) -> str:
        """Send one command and wait for its acknowledgement; returns the reply text.

        Raises DeviceTimeout without an answer, DeviceFault if the indicator refuses (e.g. motion),
        ProtocolError if it does not understand the command.
        """
        timeout = self.command_timeout_s if timeout_s is None else timeout_s
        with self._cmd_lock:
            self._tag = self._tag % (SEQ_MODULO - 1) + 1
            tag = self._tag
            try:
                line = encode_command(tag, verb, *args)
            except FrameError as exc:
                raise ProtocolError(DEVICE, str(exc)) from None
            event = threading.Event()
            box: list[ReplyFrame] = []
            with self._lock:
                self._pending[tag] = (event, box)
            try:
                self.port.write(line)
                if not event.wait(timeout):
                    raise DeviceTimeout(
                        DEVICE,
                        f"no answer to {verb} within {timeout:.1f} s",
                        "check the indicator is powered and its RX line is wired",
                    )
            finally:
                with self._lock:
                    self._pending.pop(tag, None)
        reply = box[0]
        if reply.result == RESULT_OK:
            log.info("load cells: %s %s -> %s", verb, " ".join(map(str, args)), reply.text)
            return reply.text
        if reply.result == RESULT_REFUSED:
            raise DeviceFault(DEVICE, f"{verb} refused: {reply.text}", _REFUSAL_HINTS.get(verb, ""))
        raise ProtocolError(DEVICE, f"{verb} not understood: {reply.text}", "driver and indicator firmware disagree")

    def zero(self, channel: int | str | None = None, timeout_s: float | None = None) -> None:
        """Zero all channels, or one (indicator channel number or pad name), on an empty, still deck."""
        if channel is None:
            self.command("ZERO", timeout_s=timeout_s)
        else:
            self.command("ZERO", self._channel_index(channel), timeout_s=timeout_s)

    def span(self, channel: int | str, known_load_n: float, timeout_s: float | None = None) -> None:
        """Span-calibrate one channel: the known weight now on it reads `known_load_n` (N, > 0) from now on."""
        if not (math.isfinite(known_load_n) and 0 < known_load_n <= self.full_scale_n):
            raise ConfigurationError(
                DEVICE,
                f"span weight {known_load_n!r} N is not within 0..{self.full_scale_n:.0f} N",
                "give the certified test weight in N",
            )
        self.command("SPAN", self._channel_index(channel), float(known_load_n), timeout_s=timeout_s)

    def set_rate(self, rate_hz: int, timeout_s: float | None = None) -> None:
        """Set the frame rate in Hz (whole number, 1..200 at 115200 baud)."""
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, int) or not RATE_MIN_HZ <= rate_hz <= RATE_MAX_HZ:
            raise ConfigurationError(
                DEVICE, f"frame rate {rate_hz!r} Hz is not possible", f"use a whole number {RATE_MIN_HZ}..{RATE_MAX_HZ}"
            )
        self.command("RATE", rate_hz, timeout_s=timeout_s)

    def identify(self, timeout_s: float | None = None) -> Identity:
        """Model, serial number and firmware version of the indicator."""
        text = self.command("IDN?", timeout_s=timeout_s)
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 3 or not all(parts):
            raise ProtocolError(DEVICE, f"identity reply {text!r} is not 'model,serial,firmware'")
        return Identity(model=parts[0], serial=parts[1], firmware=parts[2])


_REFUSAL_HINTS = {
    "ZERO": "zero only an empty deck that is standing still",
    "SPAN": "put the known weight on that pad, wait for it to settle, and try again",
    "RATE": "use a rate the indicator supports",
}
