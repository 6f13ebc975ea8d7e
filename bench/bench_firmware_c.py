"""firmware_c on the Cortex-M4: instructions per tick by kind (counted under unicorn, a code
hook per instruction) against the budget of a 168 MHz Cortex-M4 at 1 kHz (168 000 cycles a
tick; assumed 2 cycles per instruction, so 84 000 instructions; the target: the worst tick
within 25 % of the budget, <= 21 000 instructions); the emulated board's lockstep real-time
factor with the ELF (unicorn), the host library and firmware_py in the same run; the ELF's
flash and RAM (arm-none-eabi-size). Figures only, no assertion on time.

    .venv/bin/python bench/bench_firmware_c.py [--ticks N]
"""

from __future__ import annotations

import argparse
import ctypes
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from protocol import messages as m
from protocol.framing import FrameEncoder, StreamDecoder
from sim_board import firmware_c as fc
from sim_board.board import EmulatedBoard
from sim_board.fwc_build import FirmwareCUnavailable, build, elf_size

CPU_HZ, TICK_HZ, CYCLES_PER_INSTRUCTION = 168_000_000, 1000, 2
BUDGET_CYCLES = CPU_HZ // TICK_HZ
TARGET_INSTRUCTIONS = BUDGET_CYCLES // 4 // CYCLES_PER_INSTRUCTION  # 25 % of the budget


def _hello(enc: FrameEncoder) -> bytes:
    return enc.encode(m.Hello(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                              protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=m.SCHEMA_HASH))


def instructions_by_kind(ticks: int) -> dict[str, list[int]]:
    """A session on the ELF (HELLO, TORQUE with setpoints on ticks between telemetry, HELLOs
    again now and then): each tick's instruction count, by kind."""
    target = fc.UnicornTarget(build("unicorn"), count_instructions=True)
    mb = target.mb
    enc = FrameEncoder(0)
    dec = StreamDecoder()
    kinds: dict[str, list[int]] = {}
    mb.tx_room = fc.TX_CAP
    target.call(fc.ENTRY_BOOT)
    last_seq = 0
    for t in range(ticks):
        rx, kind = b"", ""
        if t == 3 or (t > 100 and t % 250 == 101):
            rx, kind = _hello(enc), "HELLO"
        elif t == 8:
            rx = enc.encode(m.SetMode(mode=m.Mode.TORQUE))
        elif t > 8 and t % 4 == 2:
            rx = enc.encode(m.TorqueSetpoint(telemetry_seq=last_seq,
                                             tendon_torque=[200 + t % 500, 300, 250, 400]))
            kind = "setpoint"
        mb.now_us = mb.timer_us[0] = mb.timer_us[1] = (t + 1) * 1000
        mb.adc[:] = [1800 + (t * 7 + 3 * k) % 23 for k in range(4)]
        mb.enc[:] = [t * (k + 1) for k in range(4)]
        mb.imu_ee[:] = [t % 7, 1, 4096, 3, t % 5, 5]
        mb.imu_base[:] = [1, t % 3, 4096, 3, 4, t % 11]
        mb.rx_len = len(rx)
        ctypes.memmove(ctypes.addressof(mb) + fc.Mailbox.rx.offset, rx, len(rx))
        mb.tx_room = fc.TX_CAP
        before = target.instructions
        target.call(fc.ENTRY_TICK)
        n = target.instructions - before
        telemetry = False
        for seq, msg in dec.feed(bytes(mb.tx[:mb.tx_len])):
            if isinstance(msg, m.Telemetry):
                telemetry, last_seq = True, seq
        if not kind:
            kind = "telemetry" if telemetry else "quiet"
        elif telemetry:
            kind += "+telemetry"
        if t >= 3:
            kinds.setdefault(kind, []).append(n)
    return kinds


def real_time_factor(firmware: str, ticks: int) -> float:
    """Board seconds per wall second of an in-process lockstep board (firmware + plant), a
    host streaming setpoints in TORQUE: what a lockstep board process does at most."""
    board = EmulatedBoard(seed=1, lockstep=True, firmware=firmware)
    enc = FrameEncoder(0)
    dec = StreamDecoder()
    last_seq = 0
    board.feed_rx(_hello(enc) + enc.encode(m.SetMode(mode=m.Mode.TORQUE)))
    t0 = time.perf_counter()
    for t in range(ticks):
        board.step(1)
        for seq, msg in dec.feed(board.take_tx()):
            if isinstance(msg, m.Telemetry):
                last_seq = seq
                board.feed_rx(enc.encode(m.TorqueSetpoint(
                    telemetry_seq=last_seq, tendon_torque=[300 + t % 400, 300, 300, 300])))
    wall = time.perf_counter() - t0
    return ticks / board.tick_rate_hz / wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=3000, help="ticks per measurement")
    args = ap.parse_args()
    print("firmware_c on the Cortex-M4 (bench/bench_firmware_c.py)")
    try:
        kinds = instructions_by_kind(args.ticks)
    except FirmwareCUnavailable as e:
        print(f"  skipped: {e}")
        return 0
    print(f"  instructions per tick under unicorn ({args.ticks} ticks, TORQUE at 250 Hz "
          "telemetry; budget: 168 MHz / 1 kHz = 168 000 cycles, assumed "
          f"{CYCLES_PER_INSTRUCTION} cycles/instruction; target <= {TARGET_INSTRUCTIONS})")
    worst = 0
    for kind, ns in sorted(kinds.items()):
        worst = max(worst, max(ns))
        print(f"    {kind:20s} n={len(ns):5d}  median {statistics.median(ns):7.0f}  "
              f"max {max(ns):6d}")
    cycles = worst * CYCLES_PER_INSTRUCTION
    print(f"  worst tick: {worst} instructions = {cycles} cycles = "
          f"{100 * cycles / BUDGET_CYCLES:.1f} % of the 1 kHz budget "
          f"({'within' if worst <= TARGET_INSTRUCTIONS else 'OVER'} the 25 % target)")
    sizes = elf_size(build("unicorn"))
    print(f"  ELF: flash {sizes['flash']} B (text {sizes['text']}, data {sizes['data']}); "
          f"RAM {sizes['ram']} B (data + bss, of it the {ctypes.sizeof(fc.Mailbox)} B mailbox; "
          "stack not counted)")
    print(f"  lockstep real-time factor, in-process board + plant, {args.ticks} ticks:")
    for firmware in ("py", "c-host", "c"):
        print(f"    --firmware {firmware:7s} {real_time_factor(firmware, args.ticks):6.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
