"""A protocol demo: a board/host exchange encoded, damaged on the way, and decoded.

    aecom-protocol-demo [--seed N] [--corrupt FRACTION]

Prints every decoded frame and the decoder's counters, so one can see the framing resynchronise
after garbage and a corrupted frame being rejected.
"""

from __future__ import annotations

import argparse
import random

from protocol import messages as m
from protocol.base import Message
from protocol.framing import FrameEncoder, StreamDecoder
from protocol.handshake import own_hello
from protocol.release import version_line


def exchange() -> list[Message]:
    """A plausible start of a session, board and host frames interleaved as on a cable."""
    msgs: list[Message] = [
        own_hello(),
        m.BoardInfo(protocol_major=m.PROTOCOL_VERSION_MAJOR,
                    protocol_minor=m.PROTOCOL_VERSION_MINOR, schema_hash=m.SCHEMA_HASH,
                    firmware_version=0x000100, board_id=0xAEC0, capabilities=0b1111,
                    tick_rate_hz=1000, telemetry_rate_hz=250, watchdog_timeout_ms=100,
                    reset_cause=m.ResetCause.POWER_ON),
        m.Ack(command_id=m.Hello.MSG_ID, command_seq=0),
        m.SetMode(mode=m.Mode.TORQUE),
    ]
    for k in range(6):
        msgs.append(m.Telemetry(
            board_time_us=4000 * k, tendon_torque=[200 + k, 210, 195, 205],
            motor_position=[k, -k, 0, 0], motor_velocity=[10, -10, 0, 0],
            ee_accel=[3, -5, 8190], ee_gyro=[1, 0, -1], base_accel=[0, 1, 8192],
            base_gyro=[0, 0, 0], mode=m.Mode.TORQUE, status_flags=m.StatusFlag.SESSION_OPEN,
            fault_flags=0, last_command_seq=k, last_command_age_us=250, round_trip_us=800,
            tick_duration_us=38, missed_ticks=0))
        msgs.append(m.TorqueSetpoint(telemetry_seq=k, tendon_torque=[300, 200, 100, 200]))
    return msgs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--version", action="version", version=version_line("aecom-protocol-demo"))
    ap.add_argument("--seed", type=int, default=1, help="seed of the damage (default 1)")
    ap.add_argument("--corrupt", type=float, default=0.2,
                    help="fraction of frames to damage, 0..1 (default 0.2)")
    args = ap.parse_args(argv)
    if not 0.0 <= args.corrupt <= 1.0:
        ap.error("--corrupt must be between 0 and 1")
    rng = random.Random(args.seed)
    # one stream per wire: what the board sends (host reads it) and what the host sends
    encoders = {"board_to_host": FrameEncoder(), "host_to_board": FrameEncoder()}
    wires = {"board_to_host": bytearray(rng.randbytes(7)), "host_to_board": bytearray()}
    for msg in exchange():
        direction = msg.DIRECTION.value
        frame = bytearray(encoders[direction].encode(msg))
        if rng.random() < args.corrupt:
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            print(f"  (damaging one bit of {msg.NAME} seq {frame[2]})")
        wires[direction] += frame
    for direction, wire in wires.items():
        dec = StreamDecoder()
        print(f"{direction.replace('_', ' ')}: {len(wire)} bytes on the wire (7 bytes of line "
              f"noise first on the board's), decoded:" if direction == "board_to_host" else
              f"{direction.replace('_', ' ')}: {len(wire)} bytes on the wire, decoded:")
        for seq, msg in dec.feed(bytes(wire)):
            print(f"  seq {seq:3d}  {msg!r}")
        print("  decoder counters:", dec.stats.as_dict())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
