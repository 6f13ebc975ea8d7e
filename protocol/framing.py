"""Framing: frame encoder, CRC, and the streaming decoder with resynchronisation.

Frame layout (little-endian), see PROTOCOL.md:

    magic 0xA5 | length N | seq | id | payload (N bytes) | CRC-16/MCRF4XX (2 bytes, LE)

The CRC covers magic, length, seq, id and payload. The decoder takes bytes in any chunking and
never raises on input; after a false frame start it rescans from the byte after that start.
"""

from __future__ import annotations

import binascii
import struct
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, fields
from itertools import repeat
from operator import itemgetter

import crcmod.predefined

from protocol.base import Message
from protocol.messages import (
    CRC_NAME,
    CRC_SIZE,
    FRAME_OVERHEAD,
    HEADER_SIZE,
    MAGIC,
    MAX_PAYLOAD_SIZE,
    MESSAGES_BY_ID,
)

#: CRC-16/MCRF4XX from crcmod's catalogue (poly 0x1021 reflected, init 0xFFFF, no final xor).
crc16: Callable[[bytes | bytearray | memoryview], int] = crcmod.predefined.mkPredefinedCrcFun(
    CRC_NAME
)

MAX_FRAME_SIZE = MAX_PAYLOAD_SIZE + FRAME_OVERHEAD
_MAGIC_BYTE = bytes((MAGIC,))
#: sequence numbers n, n+1, ... (mod 256) are _SEQ_CYCLE[n:n + k] for k <= 256
_SEQ_CYCLE = bytes(range(256)) * 2
#: runs of at least _RUN_MIN (at most _RUN_MAX) whole frames of one message are decoded in bulk
_RUN_MIN = 8
_RUN_MAX = 256
_FIRST = itemgetter(0)
#: The decoder's CRC check: binascii's CRC-16/XMODEM (polynomial 0x1021, not reflected) with
#: init 0xFFFF over bit-reversed bytes is CRC-16/MCRF4XX bit-reversed, so a frame's residue is
#: zero for both alike; binascii's loop is faster than crcmod's (crcmod stays the reference).
_BIT_REVERSED = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
assert binascii.crc_hqx(b"123456789".translate(_BIT_REVERSED), 0xFFFF) == 0x89F6  # 0x6F91 reversed

_Entry = tuple[int, type[Message], Callable[[bytearray, int], tuple[int, ...]], int,
               Callable[[bytes | bytearray], Iterator[tuple[int, ...]]], bytes, bytes,
               Callable[[bytes | bytearray], Iterator[tuple[bytes]]]]
#: per message id (0..255), None if unknown: (payload size, class, unpack_from, frame size,
#: iter_unpack of whole frames (header and CRC skipped), its length byte, its id byte,
#: iter_unpack of whole frames as bytes)
_BY_ID_TABLE: list[_Entry | None] = [None] * 256
for _cls in MESSAGES_BY_ID.values():
    _BY_ID_TABLE[_cls.MSG_ID] = (
        _cls.PAYLOAD_SIZE, _cls, _cls.STRUCT.unpack_from, _cls.PAYLOAD_SIZE + FRAME_OVERHEAD,
        struct.Struct("<4x" + _cls.STRUCT.format[1:] + "2x").iter_unpack,
        bytes((_cls.PAYLOAD_SIZE,)), bytes((_cls.MSG_ID,)),
        struct.Struct(f"{_cls.PAYLOAD_SIZE + FRAME_OVERHEAD}s").iter_unpack)
assert HEADER_SIZE == 4 and CRC_SIZE == 2  # the decoder's loop has these inlined


def encode_frame(msg: Message, seq: int, *, check: bool = True) -> bytes:
    """One whole frame for `msg` with sequence number `seq` (mod 256).

    With `check` (the default) a field outside its catalogue range raises FieldRangeError naming
    the field; `check=False` is for conformance tests that must send out-of-range values.
    """
    cls = type(msg)
    if check:
        for index, lo, hi in cls.NARROW_RANGES:
            value = msg[index]
            if value < lo or value > hi:
                msg.validate()
    try:
        body = cls.FRAME_STRUCT.pack(MAGIC, cls.PAYLOAD_SIZE, seq & 0xFF, cls.MSG_ID, *msg)
    except struct.error:
        msg.validate()  # names the field outside its wire type's range
        raise
    return body + crc16(body).to_bytes(2, "little")


class FrameEncoder:
    """Encodes frames with this sender's own sequence counter (one per direction of a link)."""

    __slots__ = ("seq",)

    def __init__(self, first_seq: int = 0) -> None:
        self.seq = first_seq & 0xFF

    def encode(self, msg: Message, *, check: bool = True) -> bytes:
        """The frame for `msg`; the counter advances only when encoding succeeds."""
        frame = encode_frame(msg, self.seq, check=check)
        self.seq = (self.seq + 1) & 0xFF
        return frame

    def next_seq(self) -> int:
        """The sequence number the next frame will carry."""
        return self.seq


@dataclass
class DecoderStats:
    """What the decoder saw. Every rejected frame start is counted under exactly one reason."""

    bytes_in: int = 0
    frames_ok: int = 0
    #: bytes skipped while hunting for a frame start (garbage, or bytes of rejected frames)
    garbage_bytes: int = 0
    bad_crc: int = 0
    #: a known id with a length that is not its catalogue length (and not oversize)
    bad_length: int = 0
    unknown_id: int = 0
    #: a length byte above MAX_PAYLOAD_SIZE
    oversize: int = 0
    #: number of times the sequence number jumped, and the frames those jumps imply were lost
    sequence_gaps: int = 0
    frames_lost: int = 0

    @property
    def rejected(self) -> int:
        return self.bad_crc + self.bad_length + self.unknown_id + self.oversize

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class StreamDecoder:
    """Bytes in, `(seq, message)` pairs out, in any chunking; never raises on input.

    Checks, in order, at every magic byte: length <= MAX_PAYLOAD_SIZE (else `oversize`), id in
    the catalogue (else `unknown_id`), length equal to that id's payload size (else
    `bad_length`), then, once the whole frame is in, the CRC (else `bad_crc`). Any rejection
    resumes the scan at the byte after the rejected magic byte, so a real frame hidden inside a
    false one is still found. Buffered bytes never exceed one maximum frame.

    Speed (same results): a good frame followed by at least _RUN_MIN more whole frames is checked
    together with those of them that repeat its magic, length and id back to back (strided
    slices, a CRC per frame in one map) and unpacked by one `iter_unpack`.

    Work: `scan_steps` counts the scan loop's iterations (not a DecoderStats counter: those are
    the C codec's too). Each iteration examines one frame start (reading at most one
    MAX_FRAME_SIZE frame, or a run of whole frames it then consumes) and either consumes at
    least one byte or ends the feed, so `scan_steps <= bytes consumed + feeds <= bytes_in +
    feeds` whatever the input: linear time. A decoder that re-reads bytes it has already
    passed (the quadratic resync bug) exceeds it.
    """

    __slots__ = ("_buf", "_expected_seq", "scan_steps", "stats")

    def __init__(self) -> None:
        self._buf = bytearray()
        self._expected_seq: int | None = None
        self.stats = DecoderStats()
        #: iterations of the scan loop over all feeds (see the class docstring)
        self.scan_steps = 0

    def reset(self) -> None:
        """Forgets buffered bytes and the sequence history (e.g. after a reconnect)."""
        self._buf.clear()
        self._expected_seq = None

    def feed(self, data: bytes | bytearray | memoryview) -> list[tuple[int, Message]]:
        """Consumes `data`; returns the complete valid frames found, oldest first."""
        stats = self.stats
        stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        n = len(buf)
        out: list[tuple[int, Message]] = []
        append = out.append
        table = _BY_ID_TABLE
        find = buf.find
        crc_hqx = binascii.crc_hqx
        rev = _BIT_REVERSED
        tnew = tuple.__new__
        expected = self._expected_seq
        magic = MAGIC
        max_payload = MAX_PAYLOAD_SIZE
        ok = garbage = bad_crc = bad_length = unknown_id = oversize = gaps = lost = 0
        steps = 0
        i = 0
        while True:
            steps += 1
            if i < n and buf[i] == magic:
                j = i
            else:
                j = find(_MAGIC_BYTE, i)
                if j < 0:
                    garbage += n - i
                    i = n
                    break
                garbage += j - i
            if n - j < 4:  # HEADER_SIZE
                i = j
                break
            length = buf[j + 1]
            entry = table[buf[j + 3]]
            if entry is not None and length == entry[0]:
                size = entry[3]
                end = j + size
                if end > n:
                    i = j
                    break
                # a reflected CRC with no final xor leaves a zero residue over data + its CRC
                if crc_hqx(buf[j:end].translate(rev), 0xFFFF):
                    bad_crc += 1
                else:
                    k = (n - j) // size
                    if k >= _RUN_MIN:
                        # More whole frames may follow back to back: the frames at j, j + size,
                        # ... that have this frame's magic, length and id and a good CRC are
                        # exactly what the one-frame path below would accept one by one.
                        k = self._run_length(buf, j, size, min(k, _RUN_MAX), entry)
                    else:
                        k = 1
                    if k > 1:
                        stop = j + k * size
                        seqs = buf[j + 2:stop:size]
                        first = seqs[0]
                        if ((expected is None or first == expected)
                                and seqs == _SEQ_CYCLE[first:first + k]):
                            expected = (first + k) & 0xFF
                        else:
                            for seq in seqs:
                                if seq != expected and expected is not None:
                                    gaps += 1
                                    lost += (seq - expected) & 0xFF
                                expected = (seq + 1) & 0xFF
                        ok += k
                        out += zip(seqs, map(tnew, repeat(entry[1], k), entry[4](buf[j:stop])),
                                   strict=True)
                        i = stop
                        continue
                    seq = buf[j + 2]
                    if seq != expected and expected is not None:
                        gaps += 1
                        lost += (seq - expected) & 0xFF
                    expected = (seq + 1) & 0xFF
                    ok += 1
                    append((seq, tnew(entry[1], entry[2](buf, j + 4))))
                    i = end
                    continue
            elif length > max_payload:
                oversize += 1
            elif entry is None:
                unknown_id += 1
            else:
                bad_length += 1
            garbage += 1
            i = j + 1
        if i:
            del buf[:i]
        self._expected_seq = expected
        self.scan_steps += steps
        stats.frames_ok += ok
        stats.garbage_bytes += garbage
        if bad_crc or bad_length or unknown_id or oversize or gaps:
            stats.bad_crc += bad_crc
            stats.bad_length += bad_length
            stats.unknown_id += unknown_id
            stats.oversize += oversize
            stats.sequence_gaps += gaps
            stats.frames_lost += lost
        return out

    @staticmethod
    def _run_length(buf: bytearray, j: int, size: int, k: int, entry: _Entry) -> int:
        """How many of the `k` whole frames of `size` bytes from `buf[j]` (whose first frame is
        known good) share its magic, length and id and have a good CRC, counted up to the first
        that does not: those the one-frame loop would accept back to back."""
        stop = j + k * size
        k -= max(len(buf[j:stop:size].lstrip(_MAGIC_BYTE)),
                 len(buf[j + 1:stop:size].lstrip(entry[5])),
                 len(buf[j + 3:stop:size].lstrip(entry[6])))
        if k > 1:
            stop = j + k * size
            frames = map(_FIRST, entry[7](buf[j + size:stop].translate(_BIT_REVERSED)))
            residues = bytes(map(bool, map(binascii.crc_hqx, frames, repeat(0xFFFF))))
            bad = residues.find(1)
            if bad >= 0:
                k = 1 + bad
        return k


class SentFrames:
    """What a fuzzer sent intact over its last few chunks, to tell real frames from false
    accepts: a decoded frame that re-encodes to one sent intact was sent as such; any other is
    corruption the header checks and the CRC let through."""

    __slots__ = ("_recent",)

    def __init__(self, window: int = 3) -> None:
        self._recent: deque[Counter[bytes]] = deque(maxlen=window)

    def sent(self, frames: Iterable[bytes]) -> None:
        """Records one chunk's intact frames (call once per chunk, before decoding it)."""
        self._recent.append(Counter(frames))

    def claim(self, seq: int, msg: Message) -> bytes | None:
        """Matches one decoded frame to a sent one: None if it was sent intact, else the
        re-encoded frame (a false accept)."""
        frame = encode_frame(msg, seq, check=False)
        for chunk in self._recent:
            if chunk[frame] > 0:
                chunk[frame] -= 1
                return None
        return frame
