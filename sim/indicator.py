"""The simulated 4-channel weighing indicator: the device end of the load-cell serial wire.

It writes the frames of drivers/serial_frames.py at its configured rate in DATA time and answers the host's
commands (zero and span really change what it reports). Its channel inputs come from
``load_source(t_s) -> (ch0, ch1, ch2, ch3)`` in N (the world's pad loads). Two ways to run it:

- stepped: the physics thread calls ``emit(t_s)`` with the data time; every frame due up to t_s is written;
- free running: ``start(time_scale)`` runs its own thread on the host clock (data time = host time x scale).

Transports: a file descriptor (the master side of a pty, see ``open_pty_pair``) or a TCP server on
127.0.0.1 that a driver reaches as ``socket://127.0.0.1:PORT`` through ``serial.serial_for_url``.
Fault hooks: ``set_dead`` (fault flag or frozen), ``set_saturated``, ``set_noise``, ``set_crc_error_rate``,
``dropout``, ``set_silent``, ``inject_garbage``, ``clear_faults``.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import socket
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from drivers.serial_frames import (
    COUNTS_PER_N,
    N_CHANNELS,
    RESULT_BAD_COMMAND,
    RESULT_OK,
    RESULT_REFUSED,
    SEQ_MODULO,
    Command,
    DataFrame,
    FrameError,
    LineSplitter,
    ReplyFrame,
    counts_from_n,
    encode_data,
    encode_reply,
    parse_command,
)

log = logging.getLogger(__name__)

LoadSource = Callable[[float], tuple[float, float, float, float]]

RATE_MIN_HZ, RATE_MAX_HZ = 1, 200
SATURATION_FRACTION = 1.05  # the A/D range ends at 105 % of the cells' full scale
ZERO_RANGE_FRACTION = 0.2  # zero accepted only within +/-20 % of full scale (an empty deck)
SPAN_MIN_FRACTION = 0.01  # span weight must read at least 1 % of full scale
MOTION_WINDOW_S = 0.25
MOTION_BAND_FRACTION = 5e-4  # 50 N on a 100 kN cell


class Transport(Protocol):
    def send(self, data: bytes) -> None: ...

    def receive(self) -> bytes: ...

    def close(self) -> None: ...


def open_pty_pair() -> tuple[int, str]:
    """A raw pseudo-terminal: (master fd for the simulated indicator, slave path for the driver's serial.Serial).

    The slave is put in raw mode at once, so bytes written before the driver opens it are not echoed
    back to the master or mangled by the line discipline.
    """
    master_fd, slave_fd = os.openpty()
    try:
        tty.setraw(slave_fd)
        path = os.ttyname(slave_fd)
    finally:
        os.close(slave_fd)
    os.set_blocking(master_fd, False)
    return master_fd, path


class FdTransport:
    """Non-blocking file descriptor (pty master). Output that does not fit the kernel buffer is dropped and counted."""

    def __init__(self, fd: int, close_fd: bool = True):
        self.fd = fd
        self.close_fd = close_fd
        self.dropped_bytes = 0
        self.sent_bytes = 0  # bytes the kernel took (the station's reader will see them)
        os.set_blocking(fd, False)

    def send(self, data: bytes) -> None:
        try:
            n = os.write(self.fd, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            if exc.errno != errno.EIO:  # EIO: nobody has the slave open
                raise
            n = 0
        self.sent_bytes += n
        self.dropped_bytes += len(data) - n

    def receive(self) -> bytes:
        try:
            return os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise

    def close(self) -> None:
        if self.close_fd and self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class TcpServerTransport:
    """A loopback TCP server with one client at a time (the driver opens ``socket://127.0.0.1:PORT``).

    Frames written while no client is connected are dropped, like a serial line with nothing plugged in.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"the simulated indicator listens on loopback only, not {host!r}")
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((host, port))
        self._server.listen(1)
        self._server.setblocking(False)
        self._client: socket.socket | None = None
        self.dropped_bytes = 0
        self.sent_bytes = 0

    @property
    def port(self) -> int:
        return int(self._server.getsockname()[1])

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def _accept(self) -> None:
        try:
            conn, _ = self._server.accept()
        except (BlockingIOError, OSError):
            return
        if self._client is not None:
            self._client.close()
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = conn

    def _drop_client(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def send(self, data: bytes) -> None:
        self._accept()
        if self._client is None:
            self.dropped_bytes += len(data)
            return
        try:
            n = self._client.send(data)
        except BlockingIOError:
            n = 0
        except OSError:
            self._drop_client()
            n = 0
        self.sent_bytes += n
        self.dropped_bytes += len(data) - n

    def receive(self) -> bytes:
        self._accept()
        if self._client is None:
            return b""
        try:
            data = self._client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            self._drop_client()
            return b""
        if not data:  # orderly close by the client
            self._drop_client()
        return data

    def close(self) -> None:
        self._drop_client()
        self._server.close()


@dataclass
class _Channel:
    zero_counts: float = 0.0  # gross A/D value (0.1 N) that reads zero
    span: float = 1.0  # net = (gross - zero) * span
    dead: Literal["fault", "frozen"] | None = None
    frozen_counts: int = 0
    saturated: bool = False
    noise_n: float = 0.0  # extra fault noise (1 sigma, N)


@dataclass(frozen=True)
class IndicatorIdentity:
    model: str = "TDI-4 sim"
    serial: str = "SIM-0001"
    firmware: str = "1.0.0"


class SimIndicator:
    """Simulated indicator. `full_scale_n`: the cells' range (N); `adc_noise_n`: 1 sigma A/D noise (N), which
    keeps a healthy channel flickering as a real one does; `seed`: RNG seed (noise and injected CRC errors)."""

    def __init__(
        self,
        load_source: LoadSource,
        transport: Transport,
        *,
        rate_hz: int = 100,
        full_scale_n: float = 100_000.0,
        adc_noise_n: float = 0.5,
        seed: int = 0,
        identity: IndicatorIdentity | None = None,
        t0_s: float = 0.0,
    ):
        if not RATE_MIN_HZ <= rate_hz <= RATE_MAX_HZ:
            raise ValueError(f"indicator rate {rate_hz} Hz is outside {RATE_MIN_HZ}..{RATE_MAX_HZ}")
        if not full_scale_n > 0:
            raise ValueError(f"full scale {full_scale_n} N must be positive")
        self.load_source = load_source
        self.transport = transport
        self.rate_hz = int(rate_hz)
        self.full_scale_n = float(full_scale_n)
        self.adc_noise_n = float(adc_noise_n)
        self.identity = identity or IndicatorIdentity()
        self._rng = np.random.default_rng(seed)
        self._channels = [_Channel() for _ in range(N_CHANNELS)]
        self._lines = LineSplitter()
        self._lock = threading.RLock()  # the world thread steps, the instructor injects faults
        self._seq = 0
        self._next_t = t0_s
        self._t_s = t0_s
        self._last_gross = [0.0] * N_CHANNELS
        self._last_counts: tuple[int, int, int, int] = (0, 0, 0, 0)
        self._motion_hist: deque[tuple[int, int, int, int]] = deque(maxlen=self._motion_len())
        self._crc_error_rate = 0.0
        self._dropout_until_s = -math.inf
        self._silent = False
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.frames_emitted = 0  # produced (seq advanced), whether or not they reached the wire
        self.frames_sent = 0
        self.commands_answered = 0

    def _motion_len(self) -> int:
        return max(2, math.ceil(MOTION_WINDOW_S * self.rate_hz))

    # --- fault hooks ----------------------------------------------------------------------
    def set_dead(self, channel: int, mode: Literal["fault", "frozen"] | None = "fault") -> None:
        """Kill a channel: "fault" sets its fault flag (value 0); "frozen" repeats its last value; None revives."""
        with self._lock:
            ch = self._channels[channel]
            ch.dead = mode
            ch.frozen_counts = self._last_counts[channel]

    def set_saturated(self, channel: int, on: bool = True) -> None:
        """Drive a channel into saturation: the A/D limit value with the overload flag."""
        with self._lock:
            self._channels[channel].saturated = on

    def set_noise(self, channel: int, sigma_n: float) -> None:
        """Add Gaussian noise of `sigma_n` N (1 sigma) to a channel (0 removes it)."""
        with self._lock:
            self._channels[channel].noise_n = max(0.0, float(sigma_n))

    def set_crc_error_rate(self, fraction: float) -> None:
        """Corrupt the CRC of this fraction (0..1) of frames, at random (seeded)."""
        with self._lock:
            self._crc_error_rate = min(1.0, max(0.0, float(fraction)))

    def dropout(self, duration_s: float) -> None:
        """Lose every frame for `duration_s` of data time from now (the sequence counter keeps counting)."""
        with self._lock:
            self._dropout_until_s = self._t_s + duration_s

    def set_silent(self, on: bool = True) -> None:
        """Fall silent (no frames, no answers) until called with False; the counter keeps counting."""
        with self._lock:
            self._silent = on

    def inject_garbage(self, data: bytes) -> None:
        """Write raw bytes to the wire (line noise)."""
        with self._lock:
            self.transport.send(data)

    def clear_faults(self) -> None:
        with self._lock:
            for ch in self._channels:
                ch.dead, ch.saturated, ch.noise_n = None, False, 0.0
            self._crc_error_rate = 0.0
            self._dropout_until_s = -math.inf
            self._silent = False

    # --- stepping -------------------------------------------------------------------------
    def due(self, t_s: float) -> bool:
        """A frame is due at data time ``t_s`` (s)."""
        return self._next_t <= t_s + 1e-9

    def emit(self, t_s: float) -> int:
        """Answer pending commands, then write every frame due up to data time `t_s` (s). Returns frames produced."""
        with self._lock:
            self.service()
            n = 0
            wires: list[bytes] = []
            while self._next_t <= t_s + 1e-9:
                wire = self._frame(self._next_t)
                if wire is not None:
                    wires.append(wire)
                self._next_t += 1.0 / self.rate_hz
                n += 1
            if wires:  # one write for the call's frames: the same bytes, in order
                self.transport.send(wires[0] if len(wires) == 1 else b"".join(wires))
            self._t_s = max(self._t_s, t_s)
            return n

    def service(self) -> None:
        """Read and answer the host's commands (emit does this too)."""
        with self._lock:
            data = self.transport.receive()
            if not data:
                return
            for line in self._lines.feed(data):
                reply = self._answer(line)
                if reply is not None and not self._silent:
                    self.transport.send(encode_reply(reply))
                    self.commands_answered += 1

    def _gross_n(self, t_s: float) -> list[float]:
        loads = self.load_source(t_s)
        if len(loads) != N_CHANNELS:
            raise ValueError(f"load_source returned {len(loads)} values, expected {N_CHANNELS}")
        noise = self._rng.standard_normal(N_CHANNELS)
        out = []
        for i in range(N_CHANNELS):
            ch = self._channels[i]
            out.append(float(loads[i]) + noise[i] * math.hypot(self.adc_noise_n, ch.noise_n))
        return out

    def _frame(self, t_s: float) -> bytes | None:
        """Produce the frame due at data time t_s: its bytes for the wire, or None when it is lost."""
        gross = self._gross_n(t_s)
        self._last_gross = gross
        limit_counts = SATURATION_FRACTION * self.full_scale_n * COUNTS_PER_N
        counts: list[int] = []
        overload = fault = 0
        for i, ch in enumerate(self._channels):
            g = gross[i] * COUNTS_PER_N
            if ch.saturated:
                g = limit_counts
            if abs(g) >= self.full_scale_n * COUNTS_PER_N:
                overload |= 1 << i
            g = max(-limit_counts, min(limit_counts, g))
            net = counts_from_n((g - ch.zero_counts) * ch.span / COUNTS_PER_N)
            if ch.dead == "fault":
                fault |= 1 << i
                net = 0
            elif ch.dead == "frozen":
                net = ch.frozen_counts
            counts.append(net)
        c4 = (counts[0], counts[1], counts[2], counts[3])
        self._motion_hist.append(c4)
        band = MOTION_BAND_FRACTION * self.full_scale_n * COUNTS_PER_N
        old = self._motion_hist[0]
        motion = any(abs(a - b) > band for a, b in zip(c4, old, strict=True))
        self._last_counts = c4
        frame = DataFrame(
            seq=self._seq, rate_hz=self.rate_hz, counts=c4, overload_mask=overload, fault_mask=fault, motion=motion
        )
        self._seq = (self._seq + 1) % SEQ_MODULO
        self.frames_emitted += 1
        if self._silent or t_s < self._dropout_until_s:
            return None
        wire = encode_data(frame)
        if self._crc_error_rate > 0 and self._rng.random() < self._crc_error_rate:
            wire = wire[:-1] + bytes((wire[-1] ^ 0xFF,))
        self.frames_sent += 1
        return wire

    @property
    def motion(self) -> bool:
        """The motion flag of the last frame."""
        h = self._motion_hist
        band = MOTION_BAND_FRACTION * self.full_scale_n * COUNTS_PER_N
        return len(h) > 1 and any(abs(a - b) > band for a, b in zip(h[-1], h[0], strict=True))

    # --- commands -------------------------------------------------------------------------
    def _answer(self, line: bytes) -> ReplyFrame | None:
        try:
            cmd = parse_command(line)
        except FrameError as exc:
            tag = _leading_tag(line)
            log.info("sim indicator: bad command %r: %s", line, exc)
            return None if tag is None else ReplyFrame(tag, RESULT_BAD_COMMAND, str(exc))
        try:
            return self._execute(cmd)
        except (ValueError, IndexError) as exc:
            return ReplyFrame(cmd.tag, RESULT_BAD_COMMAND, f"{cmd.verb}: {exc}")

    def _execute(self, cmd: Command) -> ReplyFrame:
        ok = lambda text: ReplyFrame(cmd.tag, RESULT_OK, text)  # noqa: E731
        refuse = lambda text: ReplyFrame(cmd.tag, RESULT_REFUSED, text)  # noqa: E731
        if cmd.verb == "IDN?":
            ident = self.identity
            return ok(f"{ident.model},{ident.serial},{ident.firmware}")
        if cmd.verb == "RATE":
            (word,) = cmd.args
            rate = int(word)
            if not RATE_MIN_HZ <= rate <= RATE_MAX_HZ:
                return refuse(f"rate {rate} outside {RATE_MIN_HZ}..{RATE_MAX_HZ} Hz")
            self.rate_hz = rate
            self._motion_hist = deque(self._motion_hist, maxlen=self._motion_len())
            return ok(f"RATE {rate}")
        if cmd.verb == "ZERO":
            if len(cmd.args) > 1:
                raise ValueError("ZERO takes at most one channel")
            chans = [_channel_arg(cmd.args[0])] if cmd.args else list(range(N_CHANNELS))
            if self.motion:
                return refuse("MOTION")
            zr = ZERO_RANGE_FRACTION * self.full_scale_n
            for i in chans:
                if abs(self._last_gross[i]) > zr:
                    return refuse(f"ZERO_RANGE channel {i} reads {self._last_gross[i]:.0f} N")
                if self._channels[i].dead is not None:
                    return refuse(f"FAULT channel {i}")
            for i in chans:
                self._channels[i].zero_counts = self._last_gross[i] * COUNTS_PER_N
            return ok("ZERO " + " ".join(map(str, chans)))
        if cmd.verb == "SPAN":
            if len(cmd.args) != 2:
                raise ValueError("SPAN needs a channel and a load in N")
            i = _channel_arg(cmd.args[0])
            known_n = float(cmd.args[1])
            if not (math.isfinite(known_n) and known_n > 0):
                raise ValueError(f"span load {cmd.args[1]} N must be positive")
            if self.motion:
                return refuse("MOTION")
            ch = self._channels[i]
            if ch.dead is not None:
                return refuse(f"FAULT channel {i}")
            net_unspanned_n = (self._last_gross[i] * COUNTS_PER_N - ch.zero_counts) / COUNTS_PER_N
            if net_unspanned_n < SPAN_MIN_FRACTION * self.full_scale_n:
                return refuse(f"SPAN_LOW channel {i} reads {net_unspanned_n:.0f} N")
            ch.span = known_n / net_unspanned_n
            return ok(f"SPAN {i} {ch.span:.6f}")
        raise ValueError(f"unknown verb {cmd.verb}")  # parse_command admits only known verbs

    # --- free running ---------------------------------------------------------------------
    def start(self, time_scale: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        """Run on the host clock in a thread: data time = (clock() - start) * time_scale + t0."""
        if self._thread is not None:
            return
        if not time_scale > 0:
            raise ValueError(f"time scale {time_scale} must be positive")
        self._stop.clear()
        host0, data0 = clock(), self._t_s

        def run() -> None:
            while not self._stop.is_set():
                self.emit(data0 + (clock() - host0) * time_scale)
                self._stop.wait(min(0.005, 0.5 / (self.rate_hz * time_scale)))

        self._thread = threading.Thread(target=run, name="sim-indicator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        """Stop and close the transport."""
        self.stop()
        self.transport.close()


def _channel_arg(word: str) -> int:
    i = int(word)
    if not 0 <= i < N_CHANNELS:
        raise ValueError(f"channel {i} does not exist (0..{N_CHANNELS - 1})")
    return i


def _leading_tag(line: bytes) -> int | None:
    words = line.split()
    if words and words[0].isdigit():
        tag = int(words[0])
        if 1 <= tag < SEQ_MODULO:
            return tag
    return None
