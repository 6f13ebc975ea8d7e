"""Protocol benchmark: codec rates beside pymavlink's, wire overhead, line-rate limits.

    make bench            (or: .venv/bin/python bench/bench_protocol.py)

Both codecs are measured in this run, on this machine, with the same chunking (4096-byte reads
as from a serial port). pymavlink decodes MAVLink 2 ATTITUDE (28-byte payload) with its stock
`parse_buffer`; we decode TELEMETRY (66-byte payload) with `StreamDecoder.feed`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder

N_FRAMES = 100_000
CHUNK = 4096
REPEATS = 5


def best_rates(*fns: Callable[[], int]) -> list[float]:
    """Frames per second of each function, the fastest of REPEATS runs (the least disturbed by
    the host), the functions taking turns so a slow spell of the machine hits them alike."""
    best = [0.0] * len(fns)
    for _ in range(REPEATS):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            n = fn()
            best[k] = max(best[k], n / (time.perf_counter() - t0))
    return best


def sample_telemetry(i: int) -> m.Telemetry:
    return m.Telemetry(
        board_time_us=i * 1000, tendon_torque=[i % 3000, 1500, 1480, 1510],
        motor_position=[i % 30000, -(i % 30000), 12, -12], motor_velocity=[100, -100, 3, -3],
        ee_accel=[12, -40, 8180], ee_gyro=[3, -2, 1], base_accel=[1, 2, 8190],
        base_gyro=[0, 1, -1], mode=m.Mode.TORQUE, status_flags=m.StatusFlag.SESSION_OPEN,
        fault_flags=0, last_command_seq=i & 0xFF, last_command_age_us=310, round_trip_us=950,
        tick_duration_us=42, missed_ticks=0)


def main() -> None:
    msgs = [sample_telemetry(i) for i in range(N_FRAMES)]

    def ours_encode() -> int:
        enc = FrameEncoder()
        for x in msgs:
            enc.encode(x)
        return N_FRAMES

    enc = FrameEncoder()
    ours_stream = b"".join(enc.encode(x) for x in msgs)

    def ours_decode() -> int:
        dec = StreamDecoder()
        n = 0
        for k in range(0, len(ours_stream), CHUNK):
            n += len(dec.feed(ours_stream[k:k + CHUNK]))
        assert n == N_FRAMES and dec.stats.rejected == 0
        return n

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    att = [mav.attitude_encode(i, 0.1, -0.2, 0.3, 0.01, 0.02, -0.03) for i in range(N_FRAMES)]

    def mav_encode() -> int:
        tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        for a in att:
            a.pack(tx, force_mavlink1=False)
        return N_FRAMES

    mav_stream = b"".join(a.pack(mav) for a in att)

    def mav_decode() -> int:
        rx = mavlink2.MAVLink(None)
        rx.robust_parsing = True
        n = 0
        for k in range(0, len(mav_stream), CHUNK):
            n += len(rx.parse_buffer(mav_stream[k:k + CHUNK]) or [])
        assert n == N_FRAMES
        return n

    ours_enc, mav_enc = best_rates(ours_encode, mav_encode)
    ours_dec, mav_dec = best_rates(ours_decode, mav_decode)
    ours_len = len(ours_stream) // N_FRAMES
    mav_len = len(mav_stream) // N_FRAMES

    print("== protocol codec (python bench/bench_protocol.py) ==")
    print(f"{'codec':44s} {'encode frames/s':>16s} {'decode frames/s':>16s} {'bytes/frame':>12s}")
    print(f"{'aecom TELEMETRY (66 B payload, struct+crcmod)':44s} {ours_enc:16,.0f} "
          f"{ours_dec:16,.0f} {ours_len:12d}")
    print(f"{'pymavlink MAVLink2 ATTITUDE (28 B payload)':44s} {mav_enc:16,.0f} "
          f"{mav_dec:16,.0f} {mav_len:12d}")
    print(f"decode ratio aecom/pymavlink: {ours_dec / mav_dec:.1f}x (target >= 5x); "
          f"encode ratio: {ours_enc / mav_enc:.1f}x")
    print(f"wire overhead per frame: aecom {m.FRAME_OVERHEAD} B (magic, length, seq, id, CRC-16); "
          f"MAVLink 2 {mav_len - 28} B (unsigned)")
    print()
    print(f"highest telemetry rate per baud (8N1, {ours_len} B/frame = {ours_len * 10} bits):")
    for baud in (115200, 921600, 2000000):
        print(f"  {baud:>8d} baud: {baud // (ours_len * 10):5d} frames/s")


if __name__ == "__main__":
    main()
