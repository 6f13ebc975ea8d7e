"""Bad input at the board: fuzzed frames fed to the emulated board's firmware, in process.

    python -m sim_board.fuzz --frames 1000000 --json

The stream is a mix of: valid frames of every catalogue id (host-to-board and board-to-host)
with in-range, boundary and out-of-range field values (``encode_frame(..., check=False)``);
bit-flipped, byte-overwritten and burst-damaged copies of valid frames; truncated frames glued
to the next one; frame starts with a valid header and a random CRC; unknown ids; and random
garbage. Some commands are made deliberately meaningful (a HELLO with the right schema hash, a
RESET with the right magic, SET_MODE to real modes) so the fuzz reaches the deep states
(session open, TORQUE, VELOCITY, HOLD, FAULT, ESTOP, resets), not only the NACK paths.

What is checked (and returned in the report):

- no exception, and the decoder's work is linear in the bytes received: its scan loop ran at
  most once per byte consumed plus once per feed (``scan_steps <= bytes_in + feeds``, the bound
  of ``protocol.framing.StreamDecoder``: each iteration reads at most one frame and consumes a
  byte or ends the feed), a count that does not depend on the machine's load; the longest
  chunk's wall time (``max_chunk_s``) is reported, not judged;
- the board keeps ticking and answers PING: every ``ping_every`` chunks and at the end;
- integrity: every frame the firmware's decoder accepts is compared with the frames sent
  intact; one that was not sent intact got through the CRC. The allowed count is the Poisson
  tail ``lambda + 6 sqrt(lambda) + 3`` with ``lambda = crc_trials / 2^16``, ``crc_trials`` being
  the candidate frames that reached the CRC check (the decoder's ``bad_crc`` plus the false
  accepts): CRC-16 passes a random corruption with probability ~2^-16 (the bound of
  ``tests/protocol/test_decoder_fuzz.py``);
- the motor command never exceeds the velocity limit in force.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any

from firmware_py.firmware import RESET_MAGIC, Firmware
from protocol import messages as m
from protocol.base import Message
from protocol.framing import SentFrames, StreamDecoder, encode_frame


def wire_ranges(cls: type[Message]) -> list[tuple[int, int]]:
    """The wire type's range of every flattened value of `cls` (generated from the catalogue:
    protocol.messages.WIRE_RANGES)."""
    out = list(m.WIRE_RANGES[cls.MSG_ID])
    assert len(out) == len(cls.VALUE_MIN), cls.NAME
    return out


ALL_CLASSES: list[type[Message]] = sorted(m.MESSAGES_BY_ID.values(), key=lambda c: c.MSG_ID)
_WIRE = {cls: wire_ranges(cls) for cls in ALL_CLASSES}
KNOWN_IDS = frozenset(cls.MSG_ID for cls in ALL_CLASSES)
UNKNOWN_IDS = [i for i in range(256) if i not in KNOWN_IDS]


def random_value(rng: random.Random, lo: int, hi: int, wlo: int, whi: int,
                 out_of_range: bool) -> int:
    """A value of a field: in [lo, hi] (often a boundary), or, with `out_of_range`, in the
    wire range but outside [lo, hi] when there is such a value."""
    if out_of_range and (wlo < lo or whi > hi):
        below = [wlo, lo - 1] if wlo < lo else []
        above = [hi + 1, whi] if whi > hi else []
        r = rng.random()
        pool = below + above
        if r < 0.5:
            return rng.choice(pool)
        if below and (not above or rng.random() < 0.5):
            return rng.randint(wlo, lo - 1)
        return rng.randint(hi + 1, whi)
    r = rng.random()
    if r < 0.25:
        return rng.choice((lo, hi, 0 if lo <= 0 <= hi else lo, min(hi, lo + 1), max(lo, hi - 1)))
    return rng.randint(lo, hi)


def random_message(rng: random.Random, cls: type[Message], out_of_range: bool) -> Message:
    """`cls` with random values; some commands are made meaningful so the fuzz goes deep."""
    values = []
    oor_index = rng.randrange(len(cls.VALUE_MIN)) if out_of_range else -1
    for i, ((lo, hi), wire) in enumerate(zip(zip(cls.VALUE_MIN, cls.VALUE_MAX, strict=True),
                                             _WIRE[cls], strict=True)):
        oor = i == oor_index or (out_of_range and rng.random() < 0.1)
        values.append(random_value(rng, lo, hi, wire[0], wire[1], oor))
    if not out_of_range:
        if cls is m.Hello and rng.random() < 0.6:
            values = [m.PROTOCOL_VERSION_MAJOR, rng.randrange(256), m.SCHEMA_HASH]
        elif cls is m.Reset and rng.random() < 0.02:
            values = [RESET_MAGIC]
        elif cls is m.SetParameters and rng.random() < 0.5:
            values[2] = rng.randint(0, values[1])  # floor <= ceiling: usually accepted
    return cls.from_values(values)


def damage(rng: random.Random, frame: bytes) -> bytes:
    """A corrupted copy of `frame`: bit flips, overwritten bytes, a burst, a dropped run."""
    b = bytearray(frame)
    kind = rng.randrange(5)
    if kind == 0:    # 1..3 bit flips: CRC-16 always catches these
        for bit in rng.sample(range(len(b) * 8), rng.randint(1, 3)):
            b[bit // 8] ^= 1 << (bit % 8)
    elif kind == 1:  # many bit flips
        for bit in rng.sample(range(len(b) * 8), min(len(b) * 8, rng.randint(4, 40))):
            b[bit // 8] ^= 1 << (bit % 8)
    elif kind == 2:  # random bytes overwritten (the header too)
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(len(b))] = rng.randrange(256)
    elif kind == 3:  # a burst of 17..32 flipped bits
        n = len(b) * 8
        start = rng.randrange(max(1, n - 32))
        for bit in range(start, min(n, start + rng.randint(17, 32))):
            b[bit // 8] ^= 1 << (bit % 8)
    else:            # a run of bytes dropped inside the frame
        pos = rng.randrange(1, len(b))
        del b[pos:pos + rng.randint(1, 10)]
    if bytes(b) == frame:  # (a flip pair can cancel) make sure it differs
        b[-1] ^= 0x01
    return bytes(b)


@dataclass
class FuzzStream:
    """Counts of what was generated."""

    frames: int = 0
    intact: int = 0
    out_of_range: int = 0
    corrupted: int = 0
    truncated: int = 0
    false_headers: int = 0
    garbage_chunks: int = 0
    garbage_bytes: int = 0
    unknown_id: int = 0
    #: damaged or cut frames that the following bytes completed again (so sent intact)
    reassembled: int = 0
    by_id: Counter[int] = field(default_factory=Counter)


def generate_chunk(rng: random.Random, n: int, classes: list[type[Message]], seq0: int,
                   counts: FuzzStream) -> tuple[bytes, list[bytes], int]:
    """`n` fuzz items as one byte string, the intact frames among them, the next seq.

    A damaged or cut frame that the bytes after it happen to complete again (a frame cut
    before a last byte 0xA5, glued to a frame starting with 0xA5) is a frame sent intact and
    is listed as such; the last item of a chunk is always a whole frame, so no frame is
    completed by the next chunk.
    """
    out = bytearray()
    intact: list[bytes] = []
    damaged: list[tuple[int, bytes]] = []
    seq = seq0
    for k in range(n):
        counts.frames += 1
        r = rng.random() if k < n - 1 else rng.random() * 0.55
        cls = rng.choice(classes)
        counts.by_id[cls.MSG_ID] += 1
        if r < 0.55:       # a valid frame, in range (35 %) or out of range (20 %)
            oor = r >= 0.35
            frame = encode_frame(random_message(rng, cls, oor), seq, check=False)
            counts.intact += 1
            counts.out_of_range += oor
            intact.append(frame)
            out += frame
        elif r < 0.75:     # a damaged frame
            frame = encode_frame(random_message(rng, cls, rng.random() < 0.3), seq, check=False)
            damaged.append((len(out), frame))
            out += damage(rng, frame)
            counts.corrupted += 1
        elif r < 0.85:     # a frame cut short, glued to whatever comes next
            frame = encode_frame(random_message(rng, cls, False), seq, check=False)
            damaged.append((len(out), frame))
            out += frame[:rng.randrange(1, len(frame))]
            counts.truncated += 1
        elif r < 0.92:     # a valid header (known id, right length), random payload and CRC
            body = bytes((m.MAGIC, cls.PAYLOAD_SIZE, seq & 0xFF, cls.MSG_ID))
            out += body + rng.randbytes(cls.PAYLOAD_SIZE + 2)
            counts.false_headers += 1
        elif r < 0.95:     # an unknown id or an oversize length
            length = rng.choice((rng.randrange(129), rng.randrange(129, 256)))
            out += bytes((m.MAGIC, length, seq & 0xFF, rng.choice(UNKNOWN_IDS)))
            out += rng.randbytes(rng.randrange(0, 40))
            counts.unknown_id += 1
        else:              # garbage, sometimes dense in magic bytes
            g = bytearray(rng.randbytes(rng.randint(1, 80)))
            if rng.random() < 0.3:
                for _ in range(rng.randint(1, 8)):
                    g[rng.randrange(len(g))] = m.MAGIC
            out += g
            counts.garbage_chunks += 1
            counts.garbage_bytes += len(g)
        seq = (seq + 1) & 0xFF
    for pos, frame in damaged:
        if out[pos:pos + len(frame)] == frame:  # completed again by what follows: intact
            intact.append(frame)
            counts.reassembled += 1
    return bytes(out), intact, seq


class _CheckingDecoder(StreamDecoder):
    """The firmware's decoder, also reporting what it accepted to the fuzz harness."""

    def __init__(self, accepted: list[tuple[int, Message]]) -> None:
        super().__init__()
        self.accepted = accepted
        self.feeds = 0

    def feed(self, data: bytes | bytearray | memoryview) -> list[tuple[int, Message]]:
        self.feeds += 1
        out = super().feed(data)
        self.accepted.extend(out)
        return out


def scan_is_linear(scan_steps: int, bytes_in: int, feeds: int) -> bool:
    """The decoder's work bound: at most one scan-loop iteration per byte received plus one per
    feed (protocol.framing.StreamDecoder's docstring says why a linear decoder meets it)."""
    return scan_steps <= bytes_in + feeds


@dataclass
class BoardFuzzReport:
    frames: int
    seed: int
    elapsed_s: float
    frames_per_s: float
    chunks: int
    ticks: int
    max_chunk_s: float
    exceptions: int
    first_exception: str | None
    accepted: int
    accepted_not_intact: int
    crc_trials: int
    crc_bound: float
    pings_sent: int
    pongs_ok: int
    final_pong: bool
    resets: int
    modes_seen: list[str]
    velocity_limit_violations: int
    #: the decoders' scan-loop iterations and feed calls (the work bound: scan_is_linear)
    scan_steps: int
    feeds: int
    #: the first false accepts (hex), for the record
    false_accepts: list[str]
    decoder: dict[str, int]
    stream: dict[str, Any]

    @property
    def scan_linear(self) -> bool:
        return scan_is_linear(self.scan_steps, self.decoder["bytes_in"], self.feeds)

    @property
    def ok(self) -> bool:
        return (self.exceptions == 0 and self.final_pong and self.pongs_ok == self.pings_sent
                and self.accepted_not_intact <= self.crc_bound
                and self.velocity_limit_violations == 0 and self.scan_linear)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["scan_linear"] = self.scan_linear
        d["ok"] = self.ok
        return d


def poisson_bound(lam: float) -> float:
    """The allowed count of false accepts for an expectation `lam`: lam + 6 sqrt(lam) + 3."""
    return lam + 6 * math.sqrt(lam) + 3


def run_board_fuzz(frames: int = 1_000_000, *, seed: int = 1, chunk: int = 20,
                   ping_every: int = 500, max_chunk_s_allowed: float = 2.0) -> BoardFuzzReport:
    """Feeds `frames` fuzz items to an `EmulatedBoard` (one tick per chunk of `chunk`)."""
    from sim_board.board import EmulatedBoard  # numpy and the plant: imported on use

    rng = random.Random(seed)
    board = EmulatedBoard(seed=seed)
    accepted: list[tuple[int, Message]] = []
    decoders: list[_CheckingDecoder] = []

    def install() -> None:
        dec = _CheckingDecoder(accepted)
        decoders.append(dec)
        board.firmware.decoder = dec

    install()
    fw = board.firmware
    host = StreamDecoder()
    counts = FuzzStream()
    recent = SentFrames()
    accepted_n = not_intact = exceptions = 0
    first_exc: str | None = None
    pings = pongs = 0
    vviol = 0
    false_accepts: list[str] = []
    modes: set[int] = set()
    max_chunk = 0.0
    seq = 0
    chunks = 0
    token = 0x1000
    t_start = time.perf_counter()
    done = 0
    idle = bytes(134)  # completes any frame the decoder is still waiting for

    def claim_accepted() -> None:
        """Matches the frames the board's decoder accepted against the frames sent."""
        nonlocal accepted_n, not_intact
        for s, msg in accepted:
            accepted_n += 1
            false_frame = recent.claim(s, msg)
            if false_frame is not None:
                not_intact += 1
                if len(false_accepts) < 20:
                    false_accepts.append(false_frame.hex())
        accepted.clear()

    def ping(tok: int) -> bool:
        """The liveness check: a PING each tick until its PONG. The board answers one PING per
        PONG_MIN_INTERVAL_US (R5), so one that follows a fuzzed PING too soon is dropped: a
        live board answers within that interval plus a few ticks."""
        nonlocal seq
        got = False
        for _ in range(m.PONG_MIN_INTERVAL_US // board.period_us + 3):
            frame = encode_frame(m.Ping(token=tok), seq)
            recent.sent([frame])
            board.feed_rx(idle + frame)
            seq = (seq + 1) & 0xFF
            board.step()
            claim_accepted()
            for _, msg in host.feed(board.take_tx()):
                if isinstance(msg, m.Pong) and msg.token == tok:
                    got = True
            if got:
                break
        return got

    while done < frames:
        n = min(chunk, frames - done)
        data, intact, seq = generate_chunk(rng, n, ALL_CLASSES, seq, counts)
        done += n
        recent.sent(intact)
        t0 = time.perf_counter()
        try:
            board.feed_rx(data)
            board.step()
            for _, msg in host.feed(board.take_tx()):
                if isinstance(msg, m.Telemetry):
                    modes.add(msg.mode)
        except Exception as e:  # the fuzz reports every exception
            exceptions += 1
            if first_exc is None:
                first_exc = f"{type(e).__name__}: {e}"
        dt = time.perf_counter() - t0
        max_chunk = max(max_chunk, dt)
        chunks += 1
        if board.firmware is not fw:  # a reset made a new firmware instance
            fw = board.firmware
            install()
        assert isinstance(fw, Firmware), "the fuzzer patches firmware_py's decoder"
        vlim = fw.velocity_limit
        if any(abs(v) > vlim for v in board.hal.motor_velocity_mrad_s):
            vviol += 1
        claim_accepted()
        if chunks % ping_every == 0:
            pings += 1
            token = (token + 1) & 0xFFFF_FFFF
            pongs += ping(token)
            if board.firmware is not fw:
                fw = board.firmware
                install()
    elapsed = time.perf_counter() - t_start
    final = ping(0xC0FFEE)
    trials = sum(d.stats.bad_crc for d in decoders) + not_intact
    dec_stats: Counter[str] = Counter()
    for d in decoders:
        dec_stats.update(d.stats.as_dict())
    stream = asdict(counts)
    stream["by_id"] = {f"0x{k:02X}": v for k, v in sorted(counts.by_id.items())}
    return BoardFuzzReport(
        frames=frames, seed=seed, elapsed_s=round(elapsed, 3),
        frames_per_s=round(frames / elapsed) if elapsed > 0 else 0.0, chunks=chunks,
        ticks=board.ticks, max_chunk_s=round(max_chunk, 6), exceptions=exceptions,
        first_exception=first_exc, accepted=accepted_n, accepted_not_intact=not_intact,
        crc_trials=trials, crc_bound=round(poisson_bound(trials / 2**16), 2), pings_sent=pings,
        pongs_ok=pongs, final_pong=final, resets=board.resets,
        modes_seen=sorted(m.Mode(x).name if x in m.Mode._value2member_map_ else str(x)
                          for x in modes),
        velocity_limit_violations=vviol, scan_steps=sum(d.scan_steps for d in decoders),
        feeds=sum(d.feeds for d in decoders), false_accepts=false_accepts, decoder=dict(dec_stats),
        stream=stream)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_board.fuzz", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=20, help="fuzz items per firmware tick")
    ap.add_argument("--json", action="store_true", help="print the report as one JSON object")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.chunk < 1:
        ap.error("--frames and --chunk must be >= 1")
    report = run_board_fuzz(args.frames, seed=args.seed, chunk=args.chunk)
    if args.json:
        print(json.dumps(report.as_dict()))
    else:
        for k, v in report.as_dict().items():
            print(f"{k:>26}: {v}")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
