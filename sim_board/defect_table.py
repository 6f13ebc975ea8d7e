"""The defect table: what each deliberately defective board does wrong, the requirement IDs of
protocol/PROTOCOL.md it breaks, the conformance checks that must fail it, and the board
arguments it needs (data only; the defects themselves are in `sim_board.defects`)."""

from __future__ import annotations

#: bad-seq: one sequence number skipped after this many frames
SEQ_SKIP_EVERY = 97
#: bad-crc: one frame in this many has its CRC damaged
CRC_CORRUPT_EVERY = 50
#: watchdog-late / watchdog-early: the shift of the watchdog's firing, us
WATCHDOG_SHIFT_US = 50_000

DEFECTS: dict[str, str] = {
    "no-watchdog": "the host watchdog never fires",
    "bad-seq": f"the frame counter skips a number every {SEQ_SKIP_EVERY} frames",
    "bad-crc": f"one frame in {CRC_CORRUPT_EVERY} goes out with a wrong CRC",
    "no-nack": "out-of-range commands are ACKed instead of NACK OUT_OF_RANGE",
    "flags-clamp-without-clamping": "TORQUE_CLAMPED set but the setpoint beyond the ceiling "
                                    "driven (and no over-tension fault)",
    "ignores-velocity-limit": "motor velocities not limited to velocity_limit",
    "ignores-slew-limit": "motor velocities not slew-limited",
    "hold-winds-out": "HOLD regulates to the floor both ways (winds out)",
    "watchdog-late": f"the watchdog fires {WATCHDOG_SHIFT_US} us after its timeout",
    "watchdog-early": f"the watchdog fires {WATCHDOG_SHIFT_US} us before its timeout",
    "clears-latch-while-cause-persists": "SET_MODE IDLE clears FAULT/ESTOP whatever persists",
    "accepts-parameters-beyond-limits": "SET_PARAMETERS beyond the hardware limits ACKed",
    "no-lockout": "never enters LOCKOUT",
    "pong-flood-starves-telemetry": "every PING answered at once (no PONG rate limit)",
    "bad-resync": "after a rejected frame the decoder skips the claimed length (MAVLink's bug)",
    "seq-not-consumed-on-drop": "a frame dropped on a full TX queue gives its number to the next",
    "telemetry-divider-floor": "telemetry every floor(tick / rate)-th tick instead of ceil",
    "clock-fast": "telemetry's board_time_us runs 5 % fast",
    "slack-inverted": "SLACK_Tn set when the tendon is not slack",
    "clamp-flag-per-setpoint": "TORQUE_CLAMPED only after a received setpoint, not per tick",
    "saturation-flag-missing": "VELOCITY_SATURATED never set",
    "last-command-seq-frozen": "telemetry's last_command_seq stays 0",
    "bad-boot": "a TELEMETRY frame in BOOT, before the boot's BOARD_INFO",
    "no-session-check": "commands taken without a session",
    "hello-resets-mode": "a HELLO in an open session puts the board in IDLE",
    "strict-schema": "HELLO refused on any other schema hash (the v1.0 rule)",
    "wrong-schema-hash": "BOARD_INFO carries a wrong schema hash",
    "wrong-nack-precedence": "the session checked before the wire range, the hardware limits "
                             "before the mode",
    "wrong-nack-detail": "NACK BAD_MAGIC carries the low half of the magic as detail",
    "nack-feeds-watchdog": "a NACKed command feeds the watchdog",
    "acks-setpoints": "TORQUE_SETPOINT is ACKed",
    "ping-feeds-watchdog": "PING feeds the watchdog",
    "watchdog-flag-not-kept": "WATCHDOG_EXPIRED only in the first frame after the watchdog",
    "watchdog-in-idle": "the watchdog also fires in IDLE",
    "watchdog-detail-zero": "FAULT_EVENT WATCHDOG carries detail 0",
    "reset-ignores-magic": "RESET with any magic reboots",
    "reset-keeps-parameters": "the parameters survive a RESET",
    "pong-wrong-token": "PONG carries the token with its lowest bit flipped",
    "idle-refuses-hold": "SET_MODE HOLD from IDLE refused",
    "setpoint-in-any-mode": "TORQUE_SETPOINT taken (silently) in VELOCITY too",
    "not-bumpless": "entering TORQUE keeps the setpoint of the previous TORQUE stint",
    "velocity-entry-keeps-command": "entering VELOCITY keeps the previous velocity command",
    "init-stops": "INIT leaves the motors still",
    "latch-leaks": "SET_MODE TORQUE leaves ESTOP",
    "estop-never-clears": "SET_MODE IDLE out of a commanded ESTOP refused (FAULT_PERSISTS)",
    "accepts-floor-above-ceiling": "SET_PARAMETERS with pretension_floor > torque_ceiling ACKed",
}

#: defect -> the requirements of protocol/PROTOCOL.md it breaks
BREAKS: dict[str, tuple[str, ...]] = {
    "no-watchdog": ("BRD-WDG-2",),
    "bad-seq": ("BRD-SEQ-1",),
    "bad-crc": ("BRD-FRM-1",),
    "no-nack": ("BRD-RNG-1",),
    "flags-clamp-without-clamping": ("BRD-CLAMP-1",),
    "ignores-velocity-limit": ("BRD-VEL-1",),
    "ignores-slew-limit": ("BRD-VEL-2",),
    "hold-winds-out": ("BRD-WDG-3",),
    "watchdog-late": ("BRD-WDG-2",),
    "watchdog-early": ("BRD-WDG-2",),
    "clears-latch-while-cause-persists": ("BRD-LATCH-2",),
    "accepts-parameters-beyond-limits": ("BRD-LIM-1",),
    "no-lockout": ("BRD-LOCK-1", "BRD-LOCK-2"),
    "pong-flood-starves-telemetry": ("BRD-PONG-1", "BRD-PONG-2"),
    "bad-resync": ("BRD-FRM-2",),
    "seq-not-consumed-on-drop": ("BRD-SEQ-2",),
    "telemetry-divider-floor": ("BRD-TEL-1",),
    "clock-fast": ("BRD-TEL-2",),
    "slack-inverted": ("BRD-TEL-3",),
    "clamp-flag-per-setpoint": ("BRD-CLAMP-2",),
    "saturation-flag-missing": ("BRD-VEL-3",),
    "last-command-seq-frozen": ("BRD-TEL-5",),
    "bad-boot": ("BRD-BOOT-1",),
    "no-session-check": ("BRD-SES-1",),
    "hello-resets-mode": ("BRD-SES-2",),
    "strict-schema": ("BRD-VER-1",),
    "wrong-schema-hash": ("BRD-VER-2",),
    "wrong-nack-precedence": ("BRD-NACK-1",),
    "wrong-nack-detail": ("BRD-NACK-2",),
    "nack-feeds-watchdog": ("BRD-NACK-3",),
    "acks-setpoints": ("BRD-CMD-1",),
    "ping-feeds-watchdog": ("BRD-WDG-1",),
    "watchdog-flag-not-kept": ("BRD-WDG-4",),
    "watchdog-in-idle": ("BRD-WDG-5",),
    "watchdog-detail-zero": ("BRD-FLT-3",),
    "reset-ignores-magic": ("BRD-RST-1",),
    "reset-keeps-parameters": ("BRD-RST-2",),
    "pong-wrong-token": ("BRD-PING-1",),
    "idle-refuses-hold": ("BRD-MODE-1",),
    "setpoint-in-any-mode": ("BRD-MODE-2",),
    "not-bumpless": ("BRD-MODE-3",),
    "velocity-entry-keeps-command": ("BRD-MODE-4",),
    "init-stops": ("BRD-MODE-5",),
    "latch-leaks": ("BRD-LATCH-1",),
    "estop-never-clears": ("BRD-LATCH-3",),
    "accepts-floor-above-ceiling": ("BRD-LIM-2",),
}

#: defect -> the checks of aecom-conformance that must FAIL on it (the defect matrix)
MUST_FAIL: dict[str, tuple[str, ...]] = {
    "no-watchdog": ("watchdog",),
    "bad-seq": ("sequence",),
    "bad-crc": ("integrity",),
    "no-nack": ("out-of-range",),
    "flags-clamp-without-clamping": ("out-of-range",),
    "ignores-velocity-limit": ("velocity-limit",),
    "ignores-slew-limit": ("slew-limit",),
    "hold-winds-out": ("hold",),
    "watchdog-late": ("watchdog",),
    "watchdog-early": ("watchdog",),
    "clears-latch-while-cause-persists": ("stuck-sensor",),
    "accepts-parameters-beyond-limits": ("limits",),
    "no-lockout": ("lockout",),
    "pong-flood-starves-telemetry": ("ping-flood",),
    "bad-resync": ("malformed",),
    "seq-not-consumed-on-drop": ("tx-overflow",),
    "telemetry-divider-floor": ("telemetry-rate",),
    "clock-fast": ("telemetry-rate",),
    "slack-inverted": ("integrity",),
    "clamp-flag-per-setpoint": ("out-of-range",),
    "saturation-flag-missing": ("velocity-limit", "slew-limit",),
    "last-command-seq-frozen": ("watchdog",),
    "bad-boot": ("boot",),
    "no-session-check": ("handshake",),
    "hello-resets-mode": ("handshake",),
    "strict-schema": ("handshake",),
    "wrong-schema-hash": ("handshake",),
    "wrong-nack-precedence": ("nacks",),
    "wrong-nack-detail": ("nacks",),
    "nack-feeds-watchdog": ("watchdog",),
    "acks-setpoints": ("transitions",),
    "ping-feeds-watchdog": ("watchdog",),
    "watchdog-flag-not-kept": ("watchdog",),
    "watchdog-in-idle": ("watchdog",),
    "watchdog-detail-zero": ("watchdog",),
    "reset-ignores-magic": ("reset",),
    "reset-keeps-parameters": ("reset",),
    "pong-wrong-token": ("ping",),
    "idle-refuses-hold": ("transitions",),
    "setpoint-in-any-mode": ("transitions",),
    "not-bumpless": ("bumpless",),
    "velocity-entry-keeps-command": ("bumpless",),
    "init-stops": ("bumpless",),
    "latch-leaks": ("latch",),
    "estop-never-clears": ("latch",),
    "accepts-floor-above-ceiling": ("out-of-range",),
}
#: the board arguments a defect needs (a fault the check must meet)
BOARD_ARGS: dict[str, tuple[str, ...]] = {
    "clears-latch-while-cause-persists": ("--fault", "stuck_torque:channel=0@0.3"),
    "no-lockout": ("--fault", "motor_stall:channel=0"),
}


def defects_table() -> str:
    """The defect table of docs/conformance.md (markdown; `python -m sim_board.defects`)."""
    rows = ["| defect | what the board does wrong | breaks | must fail |",
            "| --- | --- | --- | --- |"]
    for name, what in DEFECTS.items():
        extra = " ".join(BOARD_ARGS.get(name, ()))
        fails = ", ".join(f"`{c}`" for c in MUST_FAIL[name]) + (
            f" (board with `{extra}`)" if extra else "")
        rows.append(f"| `{name}` | {what} | {', '.join(BREAKS[name])} | {fails} |")
    return "\n".join(rows) + "\n"
