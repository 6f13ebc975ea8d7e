/* Build-time and flash constants (firmware_py/config.py, FirmwareConfig's defaults). */
#ifndef AECOM_FW_CONFIG_H
#define AECOM_FW_CONFIG_H

#define FW_FIRMWARE_VERSION 0x000100u
#define FW_SLACK_THRESHOLD 50
#define FW_SENSOR_STUCK_TICKS 200u
#define FW_SENSOR_RAIL_TICKS 10u
#define FW_IMU_STUCK_SAMPLES 50u
#define FW_STALL_TICKS 250u
#define FW_STALL_MIN_COMMAND 1000
#define FW_CEILING_APPROACH_GAIN_Q12 24576
#define FW_BOOT_TICKS 2u

#ifndef FW_TICK_RATE_HZ
#define FW_TICK_RATE_HZ 1000u /* the board's calibration page may override these with -D */
#endif
#ifndef FW_TORQUE_OFFSET_COUNTS
#define FW_TORQUE_OFFSET_COUNTS 200
#endif
#ifndef FW_TORQUE_GAIN_Q16
#define FW_TORQUE_GAIN_Q16 81920
#endif
#ifndef FW_ENCODER_MRAD_PER_COUNT_Q16
#define FW_ENCODER_MRAD_PER_COUNT_Q16 100531
#endif
#define FW_CAPABILITIES 0x0Fu
#ifndef FW_EXTRA_CAPABILITIES
#define FW_EXTRA_CAPABILITIES 0u
#endif

#endif
