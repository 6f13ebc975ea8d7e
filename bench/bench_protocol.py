"""Protocol benchmark: decoders on a real run's bytes, beside pymavlink's, plus the C codec.

    make bench            (or: .venv/bin/python bench/bench_protocol.py)

Input: tests/fixtures/demo_board_tx.bin, every byte the emulated board sent during an
`aecom run demo` (tests/fixtures/capture_demo.py records it): TELEMETRY with the run's torques,
accelerations near 1 g and motor angles, plus its BOARD_INFO, PARAMETERS and ACKs. pymavlink
decodes the same number of MAVLink 2 HIGHRES_IMU frames (63-byte payload, 75 bytes a frame, ours
are 72) carrying the same samples in SI, with its own `parse_buffer`. Python decoders read
4096-byte chunks as from a serial port. The C decoder (protocol/c/, built here with gcc -O2)
runs through ctypes, the whole capture in one call and one call per frame, and in a pure-C
loop. All are measured in this run, on this machine, taking turns, best of REPEATS.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from protocol import c_harness  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.framing import FrameEncoder, StreamDecoder  # noqa: E402

CAPTURE = ROOT / "tests" / "fixtures" / "demo_board_tx.bin"
CHUNK = 4096
REPEATS = 7
#: each timed run decodes the capture this many times (about 0.1 s for the Python decoder)
PASSES = 8
TARGET = 5.0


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


def highres_imu_of(mav: mavlink2.MAVLink, t: m.Telemetry) -> mavlink2.MAVLink_highres_imu_message:
    """The telemetry sample as HIGHRES_IMU in SI: EE IMU accel and gyro, base accel as 'mag',
    torques and a motor as pressure, altitude and temperature (all fields non-zero, so MAVLink
    2 does not truncate the payload)."""
    sa = m.Telemetry.SCALE["ee_accel"]
    sg = m.Telemetry.SCALE["ee_gyro"]
    return mav.highres_imu_encode(
        t.board_time_us, *(x * sa for x in t.ee_accel), *(x * sg for x in t.ee_gyro),
        *(x * sa for x in t.base_accel), 1013.25 + t.tendon_torque[0] * 1e-3,
        0.5 + t.tendon_torque[1] * 1e-4, 100.0 + t.motor_position[0] * 1e-3,
        25.0 + t.motor_velocity[0] * 1e-3, 0x1FFF, 1)


def c_rates(data: bytes, frames: int) -> dict[str, float] | str:
    """frames/s of the C decoder: ctypes whole buffer, ctypes per frame, pure C; or why not."""
    cc = c_harness.compiler("gcc")
    if cc is None:
        return "skipped: gcc not found"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        dec = c_harness.CDecoder(c_harness.build_shared(out, cc))
        exe = c_harness.build_program(out, "bench_c", c_harness.BENCH_C, cc, ("-O2", "-std=c99"))

        def whole() -> int:
            n = 0
            for _ in range(PASSES):
                dec.init()
                n += dec.feed_count(data)
            return n

        def per_frame() -> int:
            n = 0
            for _ in range(PASSES):
                dec.init()
                n += dec.feed_per_frame(data)
            return n

        assert whole() == PASSES * frames and per_frame() == PASSES * frames
        rate_whole, rate_frame = best_rates(whole, per_frame)
        reps = 200
        line = subprocess.run([str(exe), str(CAPTURE), str(reps)], capture_output=True,
                              text=True, check=True).stdout.split()
        n_c, _, secs = int(line[0]), int(line[1]), float(line[2])
        assert n_c == frames
        return {"ctypes, whole capture per call": rate_whole,
                "ctypes, one call per frame": rate_frame,
                "pure C loop (gcc -O2)": n_c * reps / secs}


def main() -> None:
    data = CAPTURE.read_bytes()
    frames = StreamDecoder().feed(data)
    n_frames = len(frames)
    telemetry = [x for _, x in frames if isinstance(x, m.Telemetry)]

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    imu = [highres_imu_of(mav, t) for t in telemetry]
    mav_frames = [x.pack(mav) for x in imu]
    mav_stream = b"".join(mav_frames)
    n_mav = len(mav_frames)

    def ours_decode() -> int:
        n = 0
        for _ in range(PASSES):
            dec = StreamDecoder()
            for k in range(0, len(data), CHUNK):
                n += len(dec.feed(data[k:k + CHUNK]))
        return n

    def mav_decode() -> int:
        n = 0
        for _ in range(PASSES):
            rx = mavlink2.MAVLink(None)
            rx.robust_parsing = True
            for k in range(0, len(mav_stream), CHUNK):
                n += len(rx.parse_buffer(mav_stream[k:k + CHUNK]) or [])
        return n

    def ours_encode() -> int:
        enc = FrameEncoder()
        for x in telemetry:
            enc.encode(x)
        return len(telemetry)

    def mav_encode() -> int:
        tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        for x in imu:
            x.pack(tx, force_mavlink1=False)
        return n_mav

    assert ours_decode() == PASSES * n_frames and mav_decode() == PASSES * n_mav
    ours_dec, mav_dec = best_rates(ours_decode, mav_decode)
    ours_enc, mav_enc = best_rates(ours_encode, mav_encode)
    ours_len = len(data) / n_frames
    mav_len = len(mav_stream) / n_mav
    c = c_rates(data, n_frames)

    print("== protocol decoders on a real run (python bench/bench_protocol.py) ==")
    print(f"input: {CAPTURE.relative_to(ROOT)}, {len(data)} bytes, {n_frames} frames "
          f"({len(telemetry)} TELEMETRY) of an `aecom run demo`; pymavlink: {n_mav} "
          f"HIGHRES_IMU frames of the same samples")
    print(f"{'decoder':52s} {'frames/s':>12s} {'MB/s':>8s} {'B/frame':>8s}")
    print(f"{'aecom StreamDecoder, pure Python (4 KiB reads)':52s} {ours_dec:12,.0f} "
          f"{ours_dec * ours_len / 1e6:8.2f} {ours_len:8.1f}")
    print(f"{'pymavlink MAVLink2 HIGHRES_IMU parse_buffer (4 KiB)':52s} {mav_dec:12,.0f} "
          f"{mav_dec * mav_len / 1e6:8.2f} {mav_len:8.1f}")
    if isinstance(c, str):
        print(f"aecom C decoder (protocol/c/): {c}")
    else:
        for name, rate in c.items():
            print(f"{'aecom C decoder, ' + name:52s} {rate:12,.0f} "
                  f"{rate * ours_len / 1e6:8.2f} {ours_len:8.1f}")
    ratio = ours_dec / mav_dec
    byte_ratio = ours_dec * ours_len / (mav_dec * mav_len)
    print(f"pure-Python decode ratio aecom/pymavlink: {ratio:.2f}x frames/s, {byte_ratio:.2f}x "
          f"bytes/s (target >= {TARGET:.0f}x: {'met' if ratio >= TARGET else 'NOT met'})")
    if not isinstance(c, str):
        pure_c = c["pure C loop (gcc -O2)"]
        print(f"C decoder: {pure_c / ours_dec:.0f}x the Python decoder, "
              f"{pure_c / mav_dec:.0f}x pymavlink (pure C loop)")
    print(f"encode TELEMETRY {ours_enc:,.0f} frames/s, pymavlink HIGHRES_IMU {mav_enc:,.0f} "
          f"frames/s: {ours_enc / mav_enc:.1f}x")
    print(f"wire overhead per frame: aecom {m.FRAME_OVERHEAD} B (magic, length, seq, id, "
          f"CRC-16); MAVLink 2 {len(mav_frames[0]) - mav_frames[0][1]} B (unsigned)")
    print()
    tel = m.Telemetry.PAYLOAD_SIZE + m.FRAME_OVERHEAD
    print(f"highest telemetry rate per baud (8N1, {tel} B/frame = {tel * 10} bits):")
    for baud in (115200, 921600, 2000000):
        print(f"  {baud:>8d} baud: {baud // (tel * 10):5d} frames/s")


if __name__ == "__main__":
    main()
