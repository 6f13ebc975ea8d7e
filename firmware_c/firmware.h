/* The tendon board's firmware in C99 (a port of firmware_py/firmware.py and core.py):
 * protocol dispatch, mode machine, latches R1-R5, watchdog, limits, fault detection,
 * telemetry, parameters. Integer-only, no heap; one fw_t per boot (a reset is fw_init again). */
#ifndef AECOM_FW_FIRMWARE_H
#define AECOM_FW_FIRMWARE_H

#include <stdint.h>
#include "aecom_protocol.h"

typedef struct {
    uint32_t period_us;
    aecom_decoder_t decoder;
    uint8_t tx_seq;
    uint8_t mode;
    uint8_t reset_cause;
    uint8_t session_open;
    uint8_t resetting;
    /* parameters in force (raw) */
    int32_t inner_gain, torque_ceiling, pretension_floor, velocity_limit, slew_limit;
    int32_t telemetry_rate_hz, watchdog_timeout_ms;
    uint32_t telemetry_divider;
    int32_t slew_per_tick;
    int32_t over_tension_trip;
    /* setpoints and outputs */
    int32_t torque_setpoint[4];
    int32_t velocity_command[4];
    int32_t motor_command[4];
    /* sensors (calibrated) */
    int32_t torque[4];
    int64_t position_mrad[4];
    int32_t velocity_mrad_s[4];
    int16_t imu_ee[6];
    int16_t imu_base[6];
    int32_t encoder_zero[4];
    int64_t position_at_telemetry[4];
    uint32_t events;
    uint32_t fault_flags;
    /* watchdog and host command bookkeeping */
    uint32_t last_feed_us;
    uint8_t watchdog_expired;
    uint8_t last_command_seq;
    uint32_t last_command_us;
    uint32_t telemetry_sent_us[256];
    uint8_t telemetry_pending[256];
    uint32_t round_trip_us;
    int16_t last_telemetry_seq; /* -1: none yet */
    uint8_t reply_pending;
    /* tick bookkeeping */
    uint32_t tick_count;
    uint32_t telemetry_index;
    uint32_t missed_ticks;
    uint32_t max_tick_us;
    uint32_t last_tick_duration_us;
    uint8_t started;
    uint32_t slot_us; /* the tick timer's grid: the slot of the last tick run */
    /* fault detection */
    int32_t adc_last[4];
    uint32_t adc_same[4];
    uint32_t adc_rail[4];
    int16_t imu_last[2][6];
    uint8_t imu_seen[2];
    uint32_t imu_same[2];
    int32_t enc_last[4];
    uint32_t enc_still[4];
    /* the lockout (R3): tick counts of the last LOCKOUT_FAULTS - 1 episodes */
    uint32_t episode_ticks[AECOM_LOCKOUT_FAULTS];
    uint32_t episode_count;
    uint32_t lockout_window_ticks;
    uint32_t fault_episodes;
    uint32_t clears_refused;
    /* R5 */
    uint32_t last_pong_us;
    uint32_t pongs_sent;
    uint32_t pongs_dropped;
} fw_t;

/* One boot: reads the reset cause, the encoders and the clock through the HAL. */
void fw_init(fw_t *fw);
/* Dispatches the complete frames received so far at board time now. */
void fw_service_uart(fw_t *fw, uint32_t now);
/* One control period (firmware_py Firmware.tick). */
void fw_tick(fw_t *fw);

#endif
