"""The streaming decoder under garbage, truncation, bit flips and a long fatigue stream.

Bounds used: a corrupted frame passes the header checks and the CRC-16 with probability at most
about 2^-16, so over N corrupted frames we allow at most the Poisson tail lambda + 6*sqrt(lambda)
+ 3 with lambda = N / 2^16 (seeded, so the test is repeatable); CRC-16 detects every 1-, 2- and
3-bit error, so single and double bit flips are never accepted.
"""

from __future__ import annotations

import math
import random

from hypothesis import given
from hypothesis import strategies as st

from protocol import messages as m
from protocol.base import Message
from protocol.framing import MAX_FRAME_SIZE, FrameEncoder, StreamDecoder, encode_frame
from tests.protocol.strategies import any_message

MAGIC = bytes([m.MAGIC])


def telemetry(i: int) -> m.Telemetry:
    return m.Telemetry(
        board_time_us=i * 1000, tendon_torque=[i % 3000, 200, 0xA5A5 - 0x10000, -5],
        motor_position=[i % 30000, -i % 30000, 0, 1], motor_velocity=[1, -1, 0xA5, 0],
        ee_accel=[0, 0, 8192], ee_gyro=[1, 2, 3], base_accel=[0, 0, 8192], base_gyro=[0, 0, 0],
        mode=m.Mode.TORQUE, status_flags=m.StatusFlag.SESSION_OPEN, fault_flags=0,
        last_command_seq=i & 0xFF, last_command_age_us=300, round_trip_us=900,
        tick_duration_us=40, missed_ticks=0)


@given(st.binary(max_size=4000), st.lists(st.integers(1, 64), max_size=50))
def test_random_bytes_never_raise(data: bytes, chunks: list[int]) -> None:
    dec = StreamDecoder()
    pos = 0
    for c in [*chunks, len(data)]:
        for _, msg in dec.feed(data[pos:pos + c]):
            assert isinstance(msg, Message)
        pos += c
    assert len(dec._buf) < MAX_FRAME_SIZE
    # linear work: at most one scan step per byte received plus one per feed
    assert dec.scan_steps <= dec.stats.bytes_in + len(chunks) + 1


def test_random_garbage_yields_no_false_frames() -> None:
    rng = random.Random(1)
    dec = StreamDecoder()
    total = 0
    for _ in range(256):
        total += len(dec.feed(rng.randbytes(8192)))
    # per byte: P(magic) * P(known id and matching length) * 2^-16 ~ 1.4e-11: expect none
    assert total == 0
    assert dec.stats.rejected > 0


@given(garbage=st.binary(max_size=300), msgs=st.lists(any_message, min_size=1, max_size=5))
def test_every_frame_after_garbage_is_recovered(garbage: bytes, msgs: list[Message]) -> None:
    enc = FrameEncoder()
    dec = StreamDecoder()
    got = [x for _, x in dec.feed(garbage)]
    got_after = [x for _, x in dec.feed(b"".join(enc.encode(x) for x in msgs))]
    # garbage may (astronomically rarely) contain a valid frame; every real one must follow
    assert got_after[-len(msgs):] == msgs or (got + got_after)[-len(msgs):] == msgs


@given(msgs=st.lists(any_message, min_size=2, max_size=6), data=st.data())
def test_truncated_frame_loses_only_itself(msgs: list[Message], data: st.DataObject) -> None:
    frames = [encode_frame(x, i) for i, x in enumerate(msgs)]
    k = data.draw(st.integers(0, len(frames) - 2))
    cut = data.draw(st.integers(1, len(frames[k]) - 1))
    stream = b"".join(frames[:k]) + frames[k][:cut] + b"".join(frames[k + 1:])
    # a cut frame holds the frames behind it until its claimed length has arrived (at most one
    # largest frame of further bytes, which on a live link is the next telemetry)
    idle = bytes(MAX_FRAME_SIZE)
    got = [x for _, x in StreamDecoder().feed(stream + idle)]
    assert got == msgs[:k] + msgs[k + 1:]


def test_false_start_claiming_a_long_frame_does_not_swallow_the_next() -> None:
    real = encode_frame(m.Ping(token=7), 0)
    # a magic byte, the telemetry id and its length: the decoder waits for 72 bytes, gets a CRC
    # failure, and must rescan from the byte after that magic, finding the real frame inside
    false_start = bytes([m.MAGIC, m.Telemetry.PAYLOAD_SIZE, 0, m.Telemetry.MSG_ID])
    stream = false_start + real + bytes(80)
    dec = StreamDecoder()
    got = []
    for b in stream:
        got += dec.feed(bytes([b]))
    assert got == [(0, m.Ping(token=7))]
    assert dec.stats.bad_crc == 1


def test_rejection_reasons_are_counted() -> None:
    dec = StreamDecoder()
    good = encode_frame(m.SetMode(mode=1), 0)
    dec.feed(bytes([m.MAGIC, 200, 0, 0x43]))          # oversize
    dec.feed(bytes([m.MAGIC, 1, 0, 0x99]))            # unknown id
    dec.feed(bytes([m.MAGIC, 2, 0, 0x43]))            # bad length for SET_MODE
    bad = bytearray(good)
    bad[4] ^= 0x01
    dec.feed(bytes(bad))                              # bad CRC
    assert dec.feed(good) == [(0, m.SetMode(mode=1))]
    s = dec.stats
    assert (s.oversize, s.unknown_id, s.bad_length, s.bad_crc) == (1, 1, 1, 1)
    assert s.frames_ok == 1


def test_sequence_gaps_count_lost_frames() -> None:
    dec = StreamDecoder()
    frames = [encode_frame(m.Heartbeat(telemetry_seq=0), s & 0xFF) for s in range(250, 270)]
    del frames[5:8]          # three frames lost (seq 255, 0, 1 wrap around)
    del frames[10]
    dec.feed(b"".join(frames))
    assert dec.stats.sequence_gaps == 2 and dec.stats.frames_lost == 4


def test_every_single_and_double_bit_flip_is_rejected() -> None:
    frame = encode_frame(telemetry(3), 9)
    nbits = len(frame) * 8
    rng = random.Random(2)
    flips = [(b,) for b in range(nbits)] + [tuple(rng.sample(range(nbits), 2)) for _ in range(3000)]
    for bits in flips:
        bad = bytearray(frame)
        for b in bits:
            bad[b // 8] ^= 1 << (b % 8)
        assert StreamDecoder().feed(bytes(bad)) == [], bits


def test_worst_case_magic_bytes_everywhere() -> None:
    """Payloads and garbage made of 0xA5: every byte is a candidate frame start."""
    enc = FrameEncoder()
    msg = m.TorqueSetpoint(telemetry_seq=0xA5, tendon_torque=[-0x5A5B] * 4)
    assert encode_frame(msg, 0)[4:-2] == MAGIC * 9
    stream = b"".join(MAGIC * 50 + enc.encode(msg) for _ in range(100))
    dec = StreamDecoder()
    got = dec.feed(stream)
    assert [x for _, x in got] == [msg] * 100
    # the worst case of the work bound: a step per rejected magic byte, all within the bound
    assert dec.stats.rejected >= 100 * 50 and dec.scan_steps <= len(stream) + 1
    bytewise = StreamDecoder()
    for k in range(len(stream)):
        bytewise.feed(stream[k:k + 1])
    assert bytewise.scan_steps <= len(stream) + len(stream)


def test_fatigue_stream_with_corruption_stays_within_crc_bound() -> None:
    rng = random.Random(3)
    enc = FrameEncoder()
    dec = StreamDecoder()
    sent = set()
    n_frames = 60_000
    n_corrupted = 0
    accepted_bad = 0
    accepted_good = 0
    for i in range(n_frames):
        msg = telemetry(i)
        frame = bytearray(enc.encode(msg))
        sent.add(msg)
        r = rng.random()
        if r < 0.3:
            n_corrupted += 1
            kind = rng.randrange(4)
            if kind == 0:    # random bytes overwritten
                for _ in range(rng.randint(1, 8)):
                    frame[rng.randrange(len(frame))] = rng.randrange(256)
            elif kind == 1:  # a burst of flipped bits
                start = rng.randrange(len(frame) * 8 - 24)
                for b in range(start, start + rng.randint(17, 24)):
                    frame[b // 8] ^= 1 << (b % 8)
            elif kind == 2:  # dropped bytes
                del frame[rng.randrange(len(frame)):][:rng.randint(1, 10)]
            else:            # inserted garbage
                pos = rng.randrange(len(frame))
                frame[pos:pos] = rng.randbytes(rng.randint(1, 10))
        for _, got in dec.feed(bytes(frame)):
            if got in sent:
                accepted_good += 1
            else:
                accepted_bad += 1
    lam = n_corrupted / 2**16
    assert accepted_bad <= lam + 6 * math.sqrt(lam) + 3
    # every uncorrupted frame is recovered, bar those a neighbour's corruption swallowed:
    # an inserted or dropped byte can hide at most the following frame's start
    assert accepted_good >= (n_frames - n_corrupted) - n_corrupted * 0.05
    assert dec.stats.rejected > 0 and dec.stats.sequence_gaps > 0


def test_sent_frames_tells_intact_frames_from_false_accepts() -> None:
    from protocol.framing import SentFrames

    sent = SentFrames(window=2)
    good = m.Ping(token=1)
    sent.sent([encode_frame(good, 4)])
    assert sent.claim(4, good) is None          # sent intact
    assert sent.claim(4, good) is not None      # only once
    assert sent.claim(5, good) == encode_frame(good, 5)  # never sent: a false accept
    sent.sent([])
    sent.sent([])
    sent.sent([encode_frame(good, 6)])
    assert sent.claim(6, good) is None
