"""Build-time and flash constants of the firmware (what a C build would `#define` or keep in
its calibration page). Integers only; physical meaning in each comment."""

from __future__ import annotations

from dataclasses import dataclass, field

FIRMWARE_VERSION = 0x00_01_00  # 0.1.0 as 0x00MMmmpp

# Default parameters in force after boot (raw catalogue units; see PROTOCOL.md PARAMETERS).
DEFAULT_INNER_GAIN_Q12 = 24576      # k_t,p = 60 (rad/s)/(N*m)  (24576 * 10 / 4096)
DEFAULT_TORQUE_CEILING = 3500       # 0.35 N*m: 80 % of the 0.441 N*m stall torque
DEFAULT_PRETENSION_FLOOR = 200      # 0.02 N*m: the slack-prevention floor
DEFAULT_VELOCITY_LIMIT = 8000       # 8 rad/s, below the 20 g servo's no-load speed
DEFAULT_SLEW_LIMIT = 2000           # 200 rad/s^2
DEFAULT_TELEMETRY_RATE_HZ = 250     # the paper's 4 ms loop
DEFAULT_WATCHDOG_TIMEOUT_MS = 100   # see PROTOCOL.md, section 4

SLACK_THRESHOLD = 50                # 0.005 N*m: below this a tendon is reported slack
OVER_TENSION_MARGIN = 500           # 0.05 N*m above the ceiling raises OVER_TENSION
SENSOR_STUCK_TICKS = 200            # identical torque ADC readings for this many ticks: stuck
IMU_STUCK_SAMPLES = 50              # identical IMU samples (read at the telemetry rate): stuck
STALL_TICKS = 250                   # commanded but no encoder motion for this many ticks
STALL_MIN_COMMAND = 1000            # 1 rad/s: a smaller command may not move the encoder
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
