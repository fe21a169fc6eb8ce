"""The indicator's wire codec: layout, CRC, round trips, and a decoder that resynchronises on garbage."""

import random
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.serial_frames import (
    DATA_FRAME_LEN,
    RESULT_OK,
    RESULT_REFUSED,
    Command,
    DataFrame,
    FrameDecoder,
    FrameError,
    LineSplitter,
    ReplyFrame,
    counts_from_n,
    crc16_ccitt_false,
    encode_command,
    encode_data,
    encode_reply,
    parse_command,
)


def _frame(seq: int = 7, counts=(10, -10, 0, 1_000_000), **kw) -> DataFrame:
    return DataFrame(seq=seq, rate_hz=100, counts=counts, **kw)


def test_crc_is_ccitt_false_check_value():
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc16_ccitt_false(b"") == 0xFFFF


def test_data_frame_layout_matches_the_documented_bytes():
    wire = encode_data(_frame(overload_mask=0b0010, fault_mask=0b1000, motion=True))
    assert len(wire) == DATA_FRAME_LEN == 28
    assert wire[:4] == bytes([0xA5, 0x5A, 0x01, 22])
    seq, rate, c0, c1, c2, c3, status = struct.unpack("<HH4iH", wire[4:26])
    assert (seq, rate, c0, c1, c2, c3) == (7, 100, 10, -10, 0, 1_000_000)
    assert status == 0b0010 | 0b1000 << 4 | 1 << 8
    assert struct.unpack("<H", wire[26:])[0] == crc16_ccitt_false(wire[2:26])


def test_counts_are_tenths_of_newtons_rounded_and_clamped():
    assert counts_from_n(1.26) == 13
    assert counts_from_n(-0.04) == 0
    assert counts_from_n(1e12) == 2**31 - 1
    assert _frame(counts=(15, -3, 0, 1_000_000)).loads_n == (1.5, -0.3, 0.0, 100_000.0)


@given(
    seq=st.integers(0, 65535),
    rate=st.integers(1, 65535),
    counts=st.tuples(*[st.integers(-(2**31), 2**31 - 1)] * 4),
    ov=st.integers(0, 15),
    fa=st.integers(0, 15),
    motion=st.booleans(),
)
def test_data_frames_round_trip(seq, rate, counts, ov, fa, motion):
    f = DataFrame(seq, rate, counts, ov, fa, motion)
    assert FrameDecoder().feed(encode_data(f)) == [f]


@given(tag=st.integers(0, 65535), result=st.integers(0, 2), text=st.text(alphabet="ABC xyz,.0123", max_size=128))
def test_replies_round_trip(tag, result, text):
    r = ReplyFrame(tag, result, text)
    assert FrameDecoder().feed(encode_reply(r)) == [r]


def test_out_of_range_fields_are_refused_with_a_message():
    with pytest.raises(FrameError, match="sequence"):
        encode_data(_frame(seq=70000))
    with pytest.raises(FrameError, match="32-bit"):
        encode_data(_frame(counts=(2**31, 0, 0, 0)))
    with pytest.raises(FrameError, match="rate"):
        encode_data(DataFrame(1, 0, (0, 0, 0, 0)))


def test_decoder_resynchronises_on_garbage_and_split_reads():
    frames = [_frame(seq=i) for i in range(20)]
    rng = random.Random(4)
    stream = bytearray()
    garbage = 0
    for f in frames:
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 12)))
        # a stray plausible header right before a real frame must not swallow it
        junk = junk + b"\xa5\x5a\x01\x16" if f.seq % 5 == 0 else junk
        garbage += len(junk)
        stream += junk + encode_data(f)
    dec = FrameDecoder()
    out = []
    pos = 0
    while pos < len(stream):
        n = rng.randrange(1, 40)
        out += dec.feed(bytes(stream[pos : pos + n]))
        pos += n
    assert out == frames
    assert dec.crc_errors == 4  # the four stray headers
    assert dec.garbage_bytes == garbage - 4  # every junk byte but the stray syncs' first, retried after the CRC


def test_bad_crc_is_counted_and_the_next_frame_still_decodes():
    good1, bad, good2 = encode_data(_frame(1)), bytearray(encode_data(_frame(2))), encode_data(_frame(3))
    bad[10] ^= 0x40
    dec = FrameDecoder()
    out = dec.feed(good1 + bytes(bad) + good2)
    assert [f.seq for f in out] == [1, 3]
    assert dec.crc_errors == 1


def test_truncated_frame_waits_for_the_rest():
    wire = encode_data(_frame(9))
    dec = FrameDecoder()
    assert dec.feed(wire[:27]) == []
    assert dec.feed(wire[27:]) == [_frame(9)]
    assert dec.garbage_bytes == 0


def test_commands_encode_and_parse():
    assert encode_command(7, "SPAN", 2, 49033.25) == b"7 SPAN 2 49033.25\n"
    assert encode_command(1, "ZERO") == b"1 ZERO\n"
    assert parse_command(b"12 rate 50\r") == Command(12, "RATE", ("50",))
    assert parse_command(b"3 IDN?") == Command(3, "IDN?", ())


@pytest.mark.parametrize(
    "line, msg",
    [(b"ZERO", "tag and a verb"), (b"x ZERO", "not a number"), (b"0 ZERO", "outside"), (b"5 FLY", "unknown")],
)
def test_bad_command_lines_say_what_is_wrong(line, msg):
    with pytest.raises(FrameError, match=msg):
        parse_command(line)


def test_unknown_verb_is_not_encoded():
    with pytest.raises(FrameError, match="unknown command"):
        encode_command(1, "REBOOT")


def test_line_splitter_handles_partial_lines_and_drops_overlong_ones():
    sp = LineSplitter()
    assert sp.feed(b"1 ZE") == []
    assert sp.feed(b"RO\r\n2 IDN?\n\n") == [b"1 ZERO", b"2 IDN?"]
    assert sp.feed(b"9" * 100) == []
    assert sp.overlong == 1
    assert sp.feed(b"3 RATE 10\n") == [b"3 RATE 10"]


def test_reply_results_are_kept():
    dec = FrameDecoder()
    out = dec.feed(encode_reply(ReplyFrame(4, RESULT_REFUSED, "MOTION")) + encode_reply(ReplyFrame(5, RESULT_OK, "")))
    assert out == [ReplyFrame(4, RESULT_REFUSED, "MOTION"), ReplyFrame(5, RESULT_OK, "")]
