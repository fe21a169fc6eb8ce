"""Wire codec of the 4-channel weighing indicator: pure functions and a stream decoder, bytes in/out.

Device -> host: binary frames, all integers little-endian::

    A5 5A | type u8 | len u8 | payload (len bytes) | crc u16
    crc = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over type, len, payload

    type 0x01 DATA  (len 22): seq u16 | rate_hz u16 | ch0..ch3 i32 in 0.1 N | status u16
                    status bits 0-3 overload ch0-3, bits 4-7 fault ch0-3, bit 8 motion
    type 0x02 REPLY (len 3..131): tag u16 | result u8 (0 ok, 1 refused, 2 bad command) | ASCII text

Host -> device: ASCII lines ``<tag> <VERB> [args]\\n`` (tag 1..65535, decimal), each answered by one REPLY
carrying the same tag: ``ZERO [ch]``, ``SPAN ch known_load_n``, ``RATE hz``, ``IDN?``.
docs/hardware-loadcells.md is the integrator's description of the same format.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

SYNC = b"\xa5\x5a"
TYPE_DATA = 0x01
TYPE_REPLY = 0x02
DATA_PAYLOAD_LEN = 22
REPLY_MAX_TEXT = 128
HEADER_LEN = 4  # sync (2) + type + len
CRC_LEN = 2
DATA_FRAME_LEN = HEADER_LEN + DATA_PAYLOAD_LEN + CRC_LEN  # 28 bytes

N_CHANNELS = 4
COUNTS_PER_N = 10  # channel values are sent in 0.1 N
SEQ_MODULO = 1 << 16
I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1

STATUS_OVERLOAD_SHIFT = 0
STATUS_FAULT_SHIFT = 4
STATUS_MOTION = 1 << 8

RESULT_OK = 0
RESULT_REFUSED = 1
RESULT_BAD_COMMAND = 2

VERBS = ("ZERO", "SPAN", "RATE", "IDN?")
MAX_COMMAND_LINE = 80

_DATA = struct.Struct("<HH4iH")
_REPLY_HEAD = struct.Struct("<HB")
_CRC = struct.Struct("<H")


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of `data` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True, slots=True)
class DataFrame:
    """One measurement frame: `counts` in 0.1 N per indicator channel; flags as bit masks over channels."""

    seq: int
    rate_hz: int
    counts: tuple[int, int, int, int]
    overload_mask: int = 0
    fault_mask: int = 0
    motion: bool = False

    @property
    def loads_n(self) -> tuple[float, float, float, float]:
        """Channel values in N."""
        c = self.counts
        return (c[0] / COUNTS_PER_N, c[1] / COUNTS_PER_N, c[2] / COUNTS_PER_N, c[3] / COUNTS_PER_N)

    @property
    def status(self) -> int:
        return (
            (self.overload_mask & 0xF) << STATUS_OVERLOAD_SHIFT
            | (self.fault_mask & 0xF) << STATUS_FAULT_SHIFT
            | (STATUS_MOTION if self.motion else 0)
        )


@dataclass(frozen=True, slots=True)
class ReplyFrame:
    """The answer to the command line carrying `tag`; `result` is RESULT_OK, RESULT_REFUSED or RESULT_BAD_COMMAND."""

    tag: int
    result: int
    text: str


@dataclass(frozen=True, slots=True)
class Command:
    """A parsed host command line. `args` are the raw words after the verb."""

    tag: int
    verb: str
    args: tuple[str, ...]


class FrameError(ValueError):
    """A frame or command cannot be encoded or parsed; the message says which field is wrong."""


def counts_from_n(load_n: float) -> int:
    """Load in N -> wire counts (0.1 N), rounded and clamped to the signed 32-bit range."""
    c = round(load_n * COUNTS_PER_N)
    return max(I32_MIN, min(I32_MAX, c))


def _wrap(frame_type: int, payload: bytes) -> bytes:
    body = bytes((frame_type, len(payload))) + payload
    return SYNC + body + _CRC.pack(crc16_ccitt_false(body))


def encode_data(frame: DataFrame) -> bytes:
    """DataFrame -> 28 wire bytes."""
    if not 0 <= frame.seq < SEQ_MODULO:
        raise FrameError(f"sequence counter {frame.seq} is outside 0..65535")
    if not 1 <= frame.rate_hz <= 0xFFFF:
        raise FrameError(f"rate {frame.rate_hz} Hz is outside 1..65535")
    if len(frame.counts) != N_CHANNELS:
        raise FrameError(f"a data frame carries {N_CHANNELS} channels, got {len(frame.counts)}")
    try:
        payload = _DATA.pack(frame.seq, frame.rate_hz, *frame.counts, frame.status)
    except struct.error as exc:
        raise FrameError(f"channel value out of the signed 32-bit range: {exc}") from None
    return _wrap(TYPE_DATA, payload)


def encode_reply(reply: ReplyFrame) -> bytes:
    """ReplyFrame -> wire bytes (text is ASCII, at most 128 characters)."""
    if not 0 <= reply.tag < SEQ_MODULO:
        raise FrameError(f"reply tag {reply.tag} is outside 0..65535")
    text = reply.text.encode("ascii", errors="replace")[:REPLY_MAX_TEXT]
    return _wrap(TYPE_REPLY, _REPLY_HEAD.pack(reply.tag, reply.result) + text)


def decode_payload(frame_type: int, payload: bytes) -> DataFrame | ReplyFrame:
    """Payload of a CRC-checked frame -> DataFrame or ReplyFrame; FrameError if the layout is wrong."""
    if frame_type == TYPE_DATA:
        if len(payload) != DATA_PAYLOAD_LEN:
            raise FrameError(f"data frame payload is {len(payload)} bytes, expected {DATA_PAYLOAD_LEN}")
        seq, rate, c0, c1, c2, c3, status = _DATA.unpack(payload)
        if rate == 0:
            raise FrameError("data frame with rate 0 Hz")
        return DataFrame(
            seq=seq,
            rate_hz=rate,
            counts=(c0, c1, c2, c3),
            overload_mask=(status >> STATUS_OVERLOAD_SHIFT) & 0xF,
            fault_mask=(status >> STATUS_FAULT_SHIFT) & 0xF,
            motion=bool(status & STATUS_MOTION),
        )
    if frame_type == TYPE_REPLY:
        if len(payload) < _REPLY_HEAD.size:
            raise FrameError(f"reply payload is {len(payload)} bytes, at least {_REPLY_HEAD.size} needed")
        tag, result = _REPLY_HEAD.unpack_from(payload)
        return ReplyFrame(tag=tag, result=result, text=payload[_REPLY_HEAD.size :].decode("ascii", "replace"))
    raise FrameError(f"unknown frame type 0x{frame_type:02x}")


def _plausible_length(frame_type: int, length: int) -> bool:
    if frame_type == TYPE_DATA:
        return length == DATA_PAYLOAD_LEN
    if frame_type == TYPE_REPLY:
        return _REPLY_HEAD.size <= length <= _REPLY_HEAD.size + REPLY_MAX_TEXT
    return False


class FrameDecoder:
    """Incremental device->host stream decoder that resynchronises on garbage.

    feed(bytes) returns the frames completed so far. Counters: `garbage_bytes` (bytes skipped while hunting
    for a sync pattern), `crc_errors` (frames with a plausible header whose CRC failed), `bad_frames` (CRC
    right but layout wrong). After a CRC failure the decoder restarts its hunt one byte after the failed
    sync, so a false sync inside a payload never swallows the next real frame.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.garbage_bytes = 0
        self.crc_errors = 0
        self.bad_frames = 0
        self.frames = 0

    def feed(self, data: bytes) -> list[DataFrame | ReplyFrame]:
        buf = self._buf
        buf += data
        out: list[DataFrame | ReplyFrame] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # keep a trailing first sync byte: it may start a frame split across reads
                keep = 1 if n > pos and buf[n - 1] == SYNC[0] else 0
                self.garbage_bytes += n - pos - keep
                pos = n - keep
                break
            self.garbage_bytes += start - pos
            pos = start
            if n - pos < HEADER_LEN:
                break
            ftype, length = buf[pos + 2], buf[pos + 3]
            if not _plausible_length(ftype, length):
                self.garbage_bytes += 1
                pos += 1
                continue
            end = pos + HEADER_LEN + length + CRC_LEN
            if n < end:
                break
            body = bytes(buf[pos + 2 : end - CRC_LEN])
            (crc,) = _CRC.unpack_from(buf, end - CRC_LEN)
            if crc != crc16_ccitt_false(body):
                self.crc_errors += 1
                pos += 1
                continue
            try:
                out.append(decode_payload(ftype, body[2:]))
                self.frames += 1
            except FrameError:
                self.bad_frames += 1
            pos = end
        del buf[:pos]
        return out


# --- host -> device command lines -----------------------------------------------------------


def encode_command(tag: int, verb: str, *args: float | int | str) -> bytes:
    """One command line, e.g. encode_command(7, "SPAN", 2, 49033.25) -> b"7 SPAN 2 49033.25\\n"."""
    if not 1 <= tag < SEQ_MODULO:
        raise FrameError(f"command tag {tag} is outside 1..65535")
    if verb not in VERBS:
        raise FrameError(f"unknown command {verb!r} (known: {', '.join(VERBS)})")
    words = [str(tag), verb]
    for a in args:
        words.append(format(a, ".10g") if isinstance(a, float) else str(a))
    line = " ".join(words) + "\n"
    if len(line) > MAX_COMMAND_LINE:
        raise FrameError(f"command line longer than {MAX_COMMAND_LINE} characters")
    return line.encode("ascii")


def parse_command(line: bytes) -> Command:
    """One command line (without or with its newline) -> Command; FrameError names what is wrong."""
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        raise FrameError("command line is not ASCII") from None
    words = text.split()
    if len(words) < 2:
        raise FrameError(f"command line {text!r} needs a tag and a verb")
    try:
        tag = int(words[0])
    except ValueError:
        raise FrameError(f"command tag {words[0]!r} is not a number") from None
    if not 1 <= tag < SEQ_MODULO:
        raise FrameError(f"command tag {tag} is outside 1..65535")
    verb = words[1].upper()
    if verb not in VERBS:
        raise FrameError(f"unknown command {words[1]!r}")
    return Command(tag=tag, verb=verb, args=tuple(words[2:]))


class LineSplitter:
    """Incremental splitter of host->device bytes into command lines (overlong lines are dropped)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.overlong = 0

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        lines: list[bytes] = []
        while True:
            i = self._buf.find(b"\n")
            if i < 0:
                if len(self._buf) > MAX_COMMAND_LINE:
                    self._buf.clear()
                    self.overlong += 1
                break
            line = bytes(self._buf[:i]).rstrip(b"\r")
            del self._buf[: i + 1]
            if len(line) > MAX_COMMAND_LINE:
                self.overlong += 1
            elif line.strip():
                lines.append(line)
        return lines
