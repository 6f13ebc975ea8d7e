"""Build-time and flash constants of the firmware (what a C build would `#define` or keep in
its calibration page). Integers only; physical meaning in each comment."""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol.messages import OVER_TENSION_MARGIN as OVER_TENSION_MARGIN
from protocol.messages import PARAMETER_DEFAULTS

FIRMWARE_VERSION = 0x00_01_00  # 0.1.0 as 0x00MMmmpp

# Default parameters in force after boot (raw catalogue units): the catalogue's
# [limits.parameters] defaults, generated into protocol.messages (PROTOCOL.md, "Hardware limits").
DEFAULT_INNER_GAIN_Q12 = PARAMETER_DEFAULTS["inner_gain"]        # 60 (rad/s)/(N*m)
DEFAULT_TORQUE_CEILING = PARAMETER_DEFAULTS["torque_ceiling"]    # 0.35 N*m
DEFAULT_PRETENSION_FLOOR = PARAMETER_DEFAULTS["pretension_floor"]  # 0.02 N*m
DEFAULT_VELOCITY_LIMIT = PARAMETER_DEFAULTS["velocity_limit"]    # 8 rad/s
DEFAULT_SLEW_LIMIT = PARAMETER_DEFAULTS["slew_limit"]            # 200 rad/s^2
DEFAULT_TELEMETRY_RATE_HZ = PARAMETER_DEFAULTS["telemetry_rate_hz"]  # the paper's 4 ms loop
DEFAULT_WATCHDOG_TIMEOUT_MS = PARAMETER_DEFAULTS["watchdog_timeout_ms"]  # PROTOCOL.md sec. 4

SLACK_THRESHOLD = 50                # 0.005 N*m: below this a tendon is reported slack
SENSOR_STUCK_TICKS = 200            # identical torque ADC readings for this many ticks: stuck
SENSOR_RAIL_TICKS = 10              # a torque ADC at 0 or 4095 for this many ticks: railed
IMU_STUCK_SAMPLES = 50              # identical IMU samples (read at the telemetry rate): stuck
STALL_TICKS = 250                   # commanded but no encoder motion for this many ticks
STALL_MIN_COMMAND = 1000            # 1 rad/s: a smaller command may not move the encoder
#: VELOCITY mode winds a tendon in at most at this gain times its margin to the ceiling, Q4.12
#: (60 (rad/s)/(N*m), the default inner gain: 6 rad/s at 0.1 N*m below the ceiling); without it
#: a torque-blind command at the velocity limit overshoots the ceiling by the servo's lag
CEILING_APPROACH_GAIN_Q12 = DEFAULT_INNER_GAIN_Q12
BOOT_TICKS = 2                      # ticks spent in BOOT before IDLE


@dataclass(frozen=True)
class FirmwareConfig:
    """Board constants: tick rate and the calibration page."""

    tick_rate_hz: int = 1000
    #: ADC counts at zero torque, per channel
    torque_offset_counts: tuple[int, int, int, int] = (200, 200, 200, 200)
    #: torque in 0.1 mN*m per ADC count, Q16 (default: 8000 counts per N*m, 1.25 units a count)
    torque_gain_q16: tuple[int, int, int, int] = (81920, 81920, 81920, 81920)
    #: motor angle in mrad per encoder count, Q16 (default 4096 counts/rev: 2*pi*1000/4096)
    encoder_mrad_per_count_q16: int = 100531
    capabilities: int = 0b1111       # TORQUE_SENSING | VELOCITY_MODE | EE_IMU | BASE_IMU
    extra_capabilities: int = 0      # e.g. LOCKSTEP, set by an emulated board
    firmware_version: int = FIRMWARE_VERSION
    defaults: dict[str, int] = field(default_factory=lambda: {
        "inner_gain": DEFAULT_INNER_GAIN_Q12,
        "torque_ceiling": DEFAULT_TORQUE_CEILING,
        "pretension_floor": DEFAULT_PRETENSION_FLOOR,
        "velocity_limit": DEFAULT_VELOCITY_LIMIT,
        "slew_limit": DEFAULT_SLEW_LIMIT,
        "telemetry_rate_hz": DEFAULT_TELEMETRY_RATE_HZ,
        "watchdog_timeout_ms": DEFAULT_WATCHDOG_TIMEOUT_MS,
    })
