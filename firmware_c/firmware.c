/* The tendon board's firmware in C99: a line-for-line port of firmware_py (firmware.py for the
 * dispatch and the tick, core.py for the state, output and fault detection). The tick's order
 * is firmware_py's (see firmware_py/firmware.py's docstring and docs/firmware.md, "C port"). */
#include <string.h>

#include "config.h"
#include "firmware.h"
#include "fixedpoint.h"
#include "hal.h"
#include "modes.h"

static const uint16_t allowed_transitions[FW_MODE_COUNT] = FW_ALLOWED_TRANSITIONS_INIT;
static const uint32_t torque_sensor_flags[4] = {
    AECOM_FAULT_TORQUE_SENSOR_T1, AECOM_FAULT_TORQUE_SENSOR_T2, AECOM_FAULT_TORQUE_SENSOR_T3,
    AECOM_FAULT_TORQUE_SENSOR_T4};
static const uint32_t slack_flags[4] = {
    AECOM_STATUS_SLACK_T1, AECOM_STATUS_SLACK_T2, AECOM_STATUS_SLACK_T3, AECOM_STATUS_SLACK_T4};

#define FW_PARAM_INDEX_PRETENSION_FLOOR 2
#define FW_PARAM_INDEX_TELEMETRY_RATE_HZ 5

/* ---- parameters ---- */

static void derive_parameters(fw_t *fw)
{
    uint32_t rate = FW_TICK_RATE_HZ;
    uint32_t div = (rate + (uint32_t)fw->telemetry_rate_hz - 1u) / (uint32_t)fw->telemetry_rate_hz;
    int32_t slew = (int32_t)(((uint32_t)fw->slew_limit * 100u) / rate);
    int32_t trip = fw->torque_ceiling + AECOM_OVER_TENSION_MARGIN;
    fw->telemetry_divider = div < 1u ? 1u : div;
    fw->slew_per_tick = slew < 1 ? 1 : slew;
    fw->over_tension_trip = trip < AECOM_OVER_TENSION_TRIP ? trip : AECOM_OVER_TENSION_TRIP;
}

/* ---- output ---- */

/* Queues one frame; returns its sequence number (a full TX queue drops it, counted; the
 * dropped frame keeps its number). After an accepted RESET: nothing. */
static uint8_t send(fw_t *fw, uint8_t id, const aecom_message_t *msg)
{
    uint8_t buf[AECOM_MAX_FRAME_SIZE];
    uint8_t seq = fw->tx_seq;
    int n;
    if (fw->resetting) {
        return seq;
    }
    n = aecom_encode(id, msg, seq, buf, sizeof buf);
    if (n < 0) {
        return seq; /* unreachable: every field is masked or saturated to its range */
    }
    fw->tx_seq = (uint8_t)(seq + 1u);
    if (!hal_uart_write(buf, (size_t)n)) {
        fw->events |= AECOM_STATUS_TX_OVERFLOW;
    }
    return seq;
}

static void nack(fw_t *fw, uint8_t id, uint8_t seq, uint8_t error, uint32_t detail)
{
    aecom_message_t msg;
    msg.nack.command_id = id;
    msg.nack.command_seq = seq;
    msg.nack.error = error;
    msg.nack.detail = (uint16_t)(detail & 0xFFFFu);
    send(fw, AECOM_ID_NACK, &msg);
}

static void ack(fw_t *fw, uint8_t id, uint8_t seq)
{
    aecom_message_t msg;
    msg.ack.command_id = id;
    msg.ack.command_seq = seq;
    send(fw, AECOM_ID_ACK, &msg);
}

static void send_fault_event(fw_t *fw, uint32_t now, uint8_t code, uint8_t before,
                             uint8_t after, int32_t detail)
{
    aecom_message_t msg;
    msg.fault_event.board_time_us = now;
    msg.fault_event.fault_code = code;
    msg.fault_event.mode_before = before;
    msg.fault_event.mode_after = after;
    msg.fault_event.detail = detail;
    send(fw, AECOM_ID_FAULT_EVENT, &msg);
}

static void send_board_info(fw_t *fw)
{
    aecom_message_t msg;
    msg.board_info.protocol_major = AECOM_PROTOCOL_VERSION_MAJOR;
    msg.board_info.protocol_minor = AECOM_PROTOCOL_VERSION_MINOR;
    msg.board_info.schema_hash = AECOM_SCHEMA_HASH;
    msg.board_info.firmware_version = FW_FIRMWARE_VERSION;
    msg.board_info.board_id = hal_board_uid();
    msg.board_info.capabilities = FW_CAPABILITIES | FW_EXTRA_CAPABILITIES;
    msg.board_info.tick_rate_hz = FW_TICK_RATE_HZ;
    msg.board_info.telemetry_rate_hz = (uint16_t)fw->telemetry_rate_hz;
    msg.board_info.watchdog_timeout_ms = (uint16_t)fw->watchdog_timeout_ms;
    msg.board_info.reset_cause = fw->reset_cause;
    send(fw, AECOM_ID_BOARD_INFO, &msg);
}

static void send_parameters(fw_t *fw)
{
    aecom_message_t msg;
    msg.parameters.inner_gain = (uint16_t)fw->inner_gain;
    msg.parameters.torque_ceiling = (int16_t)fw->torque_ceiling;
    msg.parameters.pretension_floor = (int16_t)fw->pretension_floor;
    msg.parameters.velocity_limit = (uint16_t)fw->velocity_limit;
    msg.parameters.slew_limit = (uint16_t)fw->slew_limit;
    msg.parameters.telemetry_rate_hz = (uint16_t)fw->telemetry_rate_hz;
    msg.parameters.watchdog_timeout_ms = (uint16_t)fw->watchdog_timeout_ms;
    send(fw, AECOM_ID_PARAMETERS, &msg);
}

static void enter_lockout(fw_t *fw, uint32_t episodes, uint32_t now)
{
    uint8_t before = fw->mode;
    fw->mode = AECOM_MODE_LOCKOUT;
    hal_set_motors_enabled(0);
    fw->motor_command[0] = fw->motor_command[1] = fw->motor_command[2] = 0;
    fw->motor_command[3] = 0;
    hal_set_motor_velocity(fw->motor_command);
    send_fault_event(fw, now, AECOM_FAULT_CODE_LOCKOUT, before, AECOM_MODE_LOCKOUT,
                     (int32_t)episodes);
}

/* R3: counts a fault episode; LOCKOUT_FAULTS of them within the window -> LOCKOUT. */
static void count_episode(fw_t *fw, uint32_t now)
{
    uint32_t recent[AECOM_LOCKOUT_FAULTS];
    uint32_t n = 0, i, keep;
    uint32_t t = fw->tick_count;
    for (i = 0; i < fw->episode_count; i++) {
        if (t - fw->episode_ticks[i] <= fw->lockout_window_ticks) {
            recent[n++] = fw->episode_ticks[i];
        }
    }
    recent[n++] = t;
    fw->fault_episodes++;
    if (n >= AECOM_LOCKOUT_FAULTS) {
        enter_lockout(fw, n, now);
    }
    keep = n < AECOM_LOCKOUT_FAULTS - 1u ? n : AECOM_LOCKOUT_FAULTS - 1u;
    for (i = 0; i < keep; i++) {
        fw->episode_ticks[i] = recent[n - keep + i];
    }
    fw->episode_count = keep;
}

/* Latches a fault bit; on its rising edge sends FAULT_EVENT and enters FAULT (ESTOP for the
 * fault line; LOCKOUT stays LOCKOUT); a fault episode counts toward the lockout. */
static void raise_fault(fw_t *fw, uint32_t flag, uint8_t code, int32_t detail, uint32_t now)
{
    int episode;
    uint8_t before;
    if (fw->fault_flags & flag) {
        return;
    }
    episode = fw->fault_flags == 0u && code != AECOM_FAULT_CODE_WATCHDOG &&
              code != AECOM_FAULT_CODE_LOCKOUT;
    fw->fault_flags |= flag;
    before = fw->mode;
    if (before == AECOM_MODE_LOCKOUT) {
        episode = 0;
    } else if (code == AECOM_FAULT_CODE_ESTOP_LINE) {
        fw->mode = AECOM_MODE_ESTOP;
        hal_set_motors_enabled(0);
    } else if (before != AECOM_MODE_ESTOP) {
        fw->mode = AECOM_MODE_FAULT;
    }
    send_fault_event(fw, now, code, before, fw->mode, detail);
    if (episode) {
        count_episode(fw, now);
    }
}

static int32_t max4(const int32_t v[4], int *index)
{
    int i, k = 0;
    for (i = 1; i < 4; i++) {
        if (v[i] > v[k]) {
            k = i;
        }
    }
    if (index != NULL) {
        *index = k;
    }
    return v[k];
}

/* R2: the fault-flag bits whose cause is present now. */
static uint32_t persisting_causes(const fw_t *fw)
{
    uint32_t bits = 0;
    int i;
    for (i = 0; i < 4; i++) {
        if (fw->adc_same[i] >= FW_SENSOR_STUCK_TICKS || fw->adc_rail[i]) {
            bits |= torque_sensor_flags[i];
        }
    }
    if (fw->imu_same[0] >= FW_IMU_STUCK_SAMPLES) {
        bits |= AECOM_FAULT_IMU_EE;
    }
    if (fw->imu_same[1] >= FW_IMU_STUCK_SAMPLES) {
        bits |= AECOM_FAULT_IMU_BASE;
    }
    if (max4(fw->torque, NULL) > fw->over_tension_trip) {
        bits |= AECOM_FAULT_OVER_TENSION;
    }
    if (hal_fault_line()) {
        bits |= AECOM_FAULT_ESTOP_LINE;
    }
    return bits;
}

/* ---- input bookkeeping ---- */

static void note_reply(fw_t *fw, uint8_t telemetry_seq, uint32_t now)
{
    if (fw->telemetry_pending[telemetry_seq]) {
        fw->telemetry_pending[telemetry_seq] = 0;
        fw->round_trip_us = now - fw->telemetry_sent_us[telemetry_seq];
        if ((int16_t)telemetry_seq == fw->last_telemetry_seq) {
            fw->reply_pending = 0;
        }
    }
}

static void feed_watchdog(fw_t *fw, uint8_t seq, uint32_t now)
{
    fw->last_feed_us = now;
    fw->last_command_seq = seq;
    fw->last_command_us = now;
}

/* ---- fault detection ---- */

static void check_imus(fw_t *fw, uint32_t now)
{
    int k;
    for (k = 0; k < 2; k++) {
        const int16_t *sample = k == 0 ? fw->imu_ee : fw->imu_base;
        if (fw->imu_seen[k] && memcmp(sample, fw->imu_last[k], sizeof fw->imu_last[k]) == 0) {
            fw->imu_same[k] = fw_add_sat_u32(fw->imu_same[k], 1u);
            if (fw->imu_same[k] >= FW_IMU_STUCK_SAMPLES) {
                if (k == 0) {
                    raise_fault(fw, AECOM_FAULT_IMU_EE, AECOM_FAULT_CODE_IMU_EE, 0, now);
                } else {
                    raise_fault(fw, AECOM_FAULT_IMU_BASE, AECOM_FAULT_CODE_IMU_BASE, 0, now);
                }
            }
        } else {
            fw->imu_same[k] = 0;
            memcpy(fw->imu_last[k], sample, sizeof fw->imu_last[k]);
            fw->imu_seen[k] = 1;
        }
    }
}

static void detect_faults(fw_t *fw, const int32_t adc[4], const int32_t enc[4], uint32_t now,
                          uint32_t ticks)
{
    int i, k;
    for (i = 0; i < 4; i++) {
        int32_t a = adc[i];
        if (a == fw->adc_last[i]) {
            fw->adc_same[i] = fw_add_sat_u32(fw->adc_same[i], ticks);
            if (fw->adc_same[i] >= FW_SENSOR_STUCK_TICKS) {
                raise_fault(fw, torque_sensor_flags[i], AECOM_FAULT_CODE_TORQUE_SENSOR, i, now);
            }
        } else {
            fw->adc_same[i] = 0;
            fw->adc_last[i] = a;
        }
        if (a <= 0 || a >= 4095) {
            fw->adc_rail[i] = fw_add_sat_u32(fw->adc_rail[i], ticks);
            if (fw->adc_rail[i] >= FW_SENSOR_RAIL_TICKS) {
                raise_fault(fw, torque_sensor_flags[i], AECOM_FAULT_CODE_TORQUE_SENSOR, i, now);
            }
        } else if (fw->adc_rail[i]) {
            fw->adc_rail[i] = 0;
        }
    }
    if (max4(fw->torque, &k) > fw->over_tension_trip) {
        raise_fault(fw, AECOM_FAULT_OVER_TENSION, AECOM_FAULT_CODE_OVER_TENSION, k, now);
    }
    for (i = 0; i < 4; i++) {
        int32_t v = fw->motor_command[i];
        if ((v >= FW_STALL_MIN_COMMAND || v <= -FW_STALL_MIN_COMMAND) && enc[i] == fw->enc_last[i]) {
            fw->enc_still[i] = fw_add_sat_u32(fw->enc_still[i], ticks);
            if (fw->enc_still[i] >= FW_STALL_TICKS) {
                raise_fault(fw, AECOM_FAULT_MOTOR_STALL, AECOM_FAULT_CODE_MOTOR_STALL, i, now);
            }
        } else if (fw->enc_still[i]) {
            fw->enc_still[i] = 0;
        }
    }
    memcpy(fw->enc_last, enc, sizeof fw->enc_last);
    if (hal_fault_line()) {
        raise_fault(fw, AECOM_FAULT_ESTOP_LINE, AECOM_FAULT_CODE_ESTOP_LINE, 0, now);
    }
}

/* ---- boot ---- */

void fw_init(fw_t *fw)
{
    aecom_set_parameters_t d;
    int i;
    memset(fw, 0, sizeof *fw);
    fw->period_us = 1000000u / FW_TICK_RATE_HZ;
    aecom_decoder_init(&fw->decoder);
    fw->mode = AECOM_MODE_BOOT;
    fw->reset_cause = hal_reset_cause();
    aecom_parameter_defaults(&d);
    fw->inner_gain = d.inner_gain;
    fw->torque_ceiling = d.torque_ceiling;
    fw->pretension_floor = d.pretension_floor;
    fw->velocity_limit = d.velocity_limit;
    fw->slew_limit = d.slew_limit;
    fw->telemetry_rate_hz = d.telemetry_rate_hz;
    fw->watchdog_timeout_ms = d.watchdog_timeout_ms;
    derive_parameters(fw);
    for (i = 0; i < 4; i++) {
        fw->torque_setpoint[i] = fw->pretension_floor;
        fw->adc_last[i] = -1;
    }
    hal_read_encoders(fw->encoder_zero);
    memcpy(fw->enc_last, fw->encoder_zero, sizeof fw->enc_last);
    fw->last_feed_us = hal_now_us();
    fw->last_command_us = fw->last_feed_us;
    fw->last_telemetry_seq = -1;
    fw->lockout_window_ticks = (uint32_t)(((uint64_t)AECOM_LOCKOUT_WINDOW_MS * FW_TICK_RATE_HZ) /
                                          1000u);
    fw->last_pong_us = fw->last_feed_us - (uint32_t)AECOM_PONG_MIN_INTERVAL_US;
}

/* ---- host commands ---- */

static void on_ping(fw_t *fw, const aecom_ping_t *p, uint32_t now)
{
    if (now - fw->last_pong_us >= (uint32_t)AECOM_PONG_MIN_INTERVAL_US) {
        aecom_message_t msg;
        fw->last_pong_us = now;
        fw->pongs_sent++;
        msg.pong.token = p->token;
        msg.pong.board_time_us = now;
        send(fw, AECOM_ID_PONG, &msg);
    } else {
        fw->pongs_dropped++;
        fw->events |= AECOM_STATUS_PONG_DROPPED;
    }
}

static void handle_hello(fw_t *fw, uint8_t seq, const aecom_hello_t *h, uint32_t now)
{
    uint8_t error = AECOM_ERROR_NONE;
    if (h->protocol_major != AECOM_PROTOCOL_VERSION_MAJOR) {
        error = AECOM_ERROR_VERSION_MISMATCH;
    } else if (h->protocol_minor == AECOM_PROTOCOL_VERSION_MINOR &&
               h->schema_hash != AECOM_SCHEMA_HASH) {
        error = AECOM_ERROR_SCHEMA_MISMATCH;
    }
    if (error) {
        nack(fw, AECOM_ID_HELLO, seq, error,
             (AECOM_PROTOCOL_VERSION_MAJOR << 8) | AECOM_PROTOCOL_VERSION_MINOR);
        send_board_info(fw);
        return;
    }
    fw->session_open = 1;
    if (fw->mode == AECOM_MODE_BOOT) {
        fw->mode = AECOM_MODE_IDLE;
    }
    feed_watchdog(fw, seq, now);
    send_board_info(fw);
    send_parameters(fw);
    ack(fw, AECOM_ID_HELLO, seq);
}

static void handle_set_mode(fw_t *fw, uint8_t seq, uint8_t requested, uint32_t now)
{
    uint8_t current = fw->mode;
    uint8_t after;
    int clear;
    if (current >= FW_MODE_COUNT || !FW_IN(allowed_transitions[current], requested)) {
        nack(fw, AECOM_ID_SET_MODE, seq, AECOM_ERROR_INVALID_TRANSITION, current);
        return;
    }
    clear = FW_IN(FW_LATCHED_MODES, current) && requested == AECOM_MODE_IDLE;
    if (clear) {
        uint32_t persists = persisting_causes(fw);
        if (persists) {
            fw->clears_refused++;
            nack(fw, AECOM_ID_SET_MODE, seq, AECOM_ERROR_FAULT_PERSISTS, persists);
            return;
        }
    }
    feed_watchdog(fw, seq, now);
    if (requested == AECOM_MODE_ESTOP) {
        hal_set_motors_enabled(0);
    }
    after = FW_IN(FW_STICKY_MODES, current) ? current : requested;
    if (after != current) {
        int i;
        if (clear) {
            fw->fault_flags = 0;
            hal_set_motors_enabled(1);
        }
        if (requested == AECOM_MODE_TORQUE) {
            int32_t lo = fw->pretension_floor, hi = fw->torque_ceiling;
            for (i = 0; i < 4; i++) {
                int32_t t = fw->torque[i];
                fw->torque_setpoint[i] = t < lo ? lo : (t > hi ? hi : t);
            }
        } else if (requested == AECOM_MODE_VELOCITY) {
            for (i = 0; i < 4; i++) {
                fw->velocity_command[i] = 0;
            }
        }
        fw->mode = after;
    }
    if (requested != AECOM_MODE_HOLD) {
        fw->watchdog_expired = 0;
    }
    ack(fw, AECOM_ID_SET_MODE, seq);
}

static void handle_set_parameters(fw_t *fw, uint8_t seq, const aecom_set_parameters_t *p,
                                  uint32_t now)
{
    int bad;
    if (!FW_IN(FW_PARAMETER_MODES, fw->mode)) {
        nack(fw, AECOM_ID_SET_PARAMETERS, seq, AECOM_ERROR_NOT_ALLOWED_IN_MODE, fw->mode);
        return;
    }
    bad = aecom_set_parameters_beyond_limits(p);
    if (bad != AECOM_NO_BAD_FIELD) {
        nack(fw, AECOM_ID_SET_PARAMETERS, seq, AECOM_ERROR_OUT_OF_RANGE, (uint32_t)bad);
        return;
    }
    if (p->pretension_floor > p->torque_ceiling) {
        nack(fw, AECOM_ID_SET_PARAMETERS, seq, AECOM_ERROR_OUT_OF_RANGE,
             FW_PARAM_INDEX_PRETENSION_FLOOR);
        return;
    }
    if (p->telemetry_rate_hz > FW_TICK_RATE_HZ) {
        nack(fw, AECOM_ID_SET_PARAMETERS, seq, AECOM_ERROR_OUT_OF_RANGE,
             FW_PARAM_INDEX_TELEMETRY_RATE_HZ);
        return;
    }
    fw->inner_gain = p->inner_gain;
    fw->torque_ceiling = p->torque_ceiling;
    fw->pretension_floor = p->pretension_floor;
    fw->velocity_limit = p->velocity_limit;
    fw->slew_limit = p->slew_limit;
    fw->telemetry_rate_hz = p->telemetry_rate_hz;
    fw->watchdog_timeout_ms = p->watchdog_timeout_ms;
    derive_parameters(fw);
    feed_watchdog(fw, seq, now);
    ack(fw, AECOM_ID_SET_PARAMETERS, seq);
    send_parameters(fw);
}

static void on_reset(fw_t *fw, uint8_t seq, const aecom_reset_t *r)
{
    if (fw->mode == AECOM_MODE_LOCKOUT) {
        nack(fw, AECOM_ID_RESET, seq, AECOM_ERROR_NOT_ALLOWED_IN_MODE, fw->mode);
        return;
    }
    if (r->magic != (uint32_t)AECOM_RESET_MAGIC) {
        nack(fw, AECOM_ID_RESET, seq, AECOM_ERROR_BAD_MAGIC, 0);
        return;
    }
    ack(fw, AECOM_ID_RESET, seq);
    fw->resetting = 1;
    hal_request_reset();
}

static void dispatch(fw_t *fw, const aecom_frame_t *f, uint32_t now)
{
    const aecom_message_t *msg = &f->msg;
    uint8_t id = f->id, seq = f->seq;
    int bad;
    int i;
    if (aecom_direction(id) != AECOM_DIR_HOST_TO_BOARD) {
        nack(fw, id, seq, AECOM_ERROR_WRONG_DIRECTION, 0);
        return;
    }
    if (id == AECOM_ID_PING) {
        on_ping(fw, &msg->ping, now);
        return;
    }
    bad = aecom_bad_field(id, msg);
    if (bad != AECOM_NO_BAD_FIELD) {
        nack(fw, id, seq, AECOM_ERROR_OUT_OF_RANGE, (uint32_t)bad);
        return;
    }
    if (id == AECOM_ID_HELLO) {
        handle_hello(fw, seq, &msg->hello, now);
        return;
    }
    if (!fw->session_open) {
        nack(fw, id, seq, AECOM_ERROR_NO_SESSION, 0);
        return;
    }
    switch (id) {
    case AECOM_ID_TORQUE_SETPOINT:
        if (fw->mode != AECOM_MODE_TORQUE) {
            nack(fw, id, seq, AECOM_ERROR_NOT_ALLOWED_IN_MODE, fw->mode);
            return;
        }
        for (i = 0; i < 4; i++) {
            fw->torque_setpoint[i] = msg->torque_setpoint.tendon_torque[i];
        }
        feed_watchdog(fw, seq, now);
        note_reply(fw, msg->torque_setpoint.telemetry_seq, now);
        break;
    case AECOM_ID_VELOCITY_COMMAND:
        if (fw->mode != AECOM_MODE_VELOCITY) {
            nack(fw, id, seq, AECOM_ERROR_NOT_ALLOWED_IN_MODE, fw->mode);
            return;
        }
        for (i = 0; i < 4; i++) {
            fw->velocity_command[i] = msg->velocity_command.motor_velocity[i];
        }
        feed_watchdog(fw, seq, now);
        note_reply(fw, msg->velocity_command.telemetry_seq, now);
        break;
    case AECOM_ID_HEARTBEAT:
        feed_watchdog(fw, seq, now);
        note_reply(fw, msg->heartbeat.telemetry_seq, now);
        break;
    case AECOM_ID_SET_MODE:
        handle_set_mode(fw, seq, msg->set_mode.mode, now);
        break;
    case AECOM_ID_SET_PARAMETERS:
        handle_set_parameters(fw, seq, &msg->set_parameters, now);
        break;
    case AECOM_ID_RESET:
        on_reset(fw, seq, &msg->reset);
        break;
    default:
        break; /* every host-to-board id of the catalogue is above */
    }
}

/* ---- the tick ---- */

void fw_service_uart(fw_t *fw, uint32_t now)
{
    uint8_t rx[256];
    size_t n;
    while ((n = hal_uart_read(rx, sizeof rx)) > 0u) {
        const uint8_t *p = rx;
        size_t used;
        aecom_frame_t frame;
        while (aecom_decoder_next(&fw->decoder, p, n, &used, &frame)) {
            p += used;
            n -= used;
            if (fw->resetting) {
                return; /* BRD-RST-2: the bytes behind an accepted RESET are lost */
            }
            dispatch(fw, &frame, now);
        }
    }
}

static void send_telemetry(fw_t *fw, uint32_t now)
{
    aecom_message_t msg;
    aecom_telemetry_t *t = &msg.telemetry;
    uint32_t status = fw->events;
    uint32_t age;
    uint8_t seq;
    int i;
    for (i = 0; i < 4; i++) {
        int64_t dp = fw->position_mrad[i] - fw->position_at_telemetry[i];
        fw->velocity_mrad_s[i] = fw_sat_q15((dp * (int64_t)FW_TICK_RATE_HZ) /
                                            (int64_t)fw->telemetry_divider);
        fw->position_at_telemetry[i] = fw->position_mrad[i];
        if (fw->torque[i] < FW_SLACK_THRESHOLD) {
            status |= slack_flags[i];
        }
    }
    if (fw->watchdog_expired) {
        status |= AECOM_STATUS_WATCHDOG_EXPIRED;
    }
    if (fw->session_open) {
        status |= AECOM_STATUS_SESSION_OPEN;
    }
    if (FW_EXTRA_CAPABILITIES & AECOM_CAPABILITIES_LOCKSTEP) {
        status |= AECOM_STATUS_LOCKSTEP;
    }
    fw->events = 0;
    t->board_time_us = now;
    for (i = 0; i < 4; i++) {
        t->tendon_torque[i] = (int16_t)fw->torque[i];
        t->motor_position[i] = (int16_t)fw_sat_q15(fw->position_mrad[i]);
        t->motor_velocity[i] = (int16_t)fw->velocity_mrad_s[i];
    }
    for (i = 0; i < 3; i++) {
        t->ee_accel[i] = fw->imu_ee[i];
        t->ee_gyro[i] = fw->imu_ee[3 + i];
        t->base_accel[i] = fw->imu_base[i];
        t->base_gyro[i] = fw->imu_base[3 + i];
    }
    t->mode = fw->mode;
    t->status_flags = (uint16_t)(status & 0xFFFFu);
    t->fault_flags = (uint16_t)(fw->fault_flags & 0xFFFFu);
    t->last_command_seq = fw->last_command_seq;
    age = now - fw->last_command_us;
    t->last_command_age_us = (uint16_t)(age > 0xFFFFu ? 0xFFFFu : age);
    t->round_trip_us = (uint16_t)(fw->round_trip_us > 0xFFFFu ? 0xFFFFu : fw->round_trip_us);
    t->tick_duration_us = (uint16_t)(fw->max_tick_us > 0xFFFFu ? 0xFFFFu : fw->max_tick_us);
    t->missed_ticks = (uint16_t)(fw->missed_ticks & 0xFFFFu);
    fw->max_tick_us = 0;
    seq = send(fw, AECOM_ID_TELEMETRY, &msg);
    fw->telemetry_sent_us[seq] = hal_now_us();
    fw->telemetry_pending[seq] = 1;
    fw->last_telemetry_seq = seq;
    fw->reply_pending = 1;
}

/* P law of eq. 24-25: v = k_t,p * sat16(e), Q4.12 gain on raw counts */
static int32_t p_law(int32_t k, int32_t e)
{
    return fw_mul_shift_round_sat16(k, fw_sat_q15(e), 12);
}

void fw_tick(fw_t *fw)
{
    uint32_t t0 = hal_tick_timer_us();
    uint32_t now = hal_now_us();
    uint32_t period = fw->period_us;
    uint32_t elapsed_ticks = 1, telemetry_index, duration;
    int32_t adc[4], enc[4], desired[4];
    int32_t floor_, ceiling, k;
    uint32_t events = 0;
    int telemetry_tick, stopped = 0, i;
    uint8_t mode;

    if (!fw->started) { /* the first tick starts the grid */
        fw->started = 1;
        fw->slot_us = now;
    } else {
        /* late by the time past this tick's slot on the grid (signed: one started before its
         * slot is not late); a period or more late: the ticks in between never ran */
        uint32_t slot = fw->slot_us + period;
        uint32_t late = now - slot;
        if (late < 0x80000000u && late >= period) {
            uint32_t skipped = late / period;
            fw->missed_ticks += skipped;
            /* the tick count follows the board clock, so telemetry stays on its time grid */
            fw->tick_count += skipped;
            elapsed_ticks += skipped;
            fw->events |= AECOM_STATUS_MISSED_TICK;
            slot += skipped * period;
        }
        fw->slot_us = slot;
    }
    fw->tick_count++;

    /* 1. host input */
    fw_service_uart(fw, now);

    /* 2. sensors and calibration */
    hal_read_torque_adc(adc);
    hal_read_encoders(enc);
    telemetry_index = fw->tick_count / fw->telemetry_divider;
    telemetry_tick = telemetry_index != fw->telemetry_index;
    if (telemetry_tick) {
        fw->telemetry_index = telemetry_index;
        hal_read_imu_ee(fw->imu_ee);
        hal_read_imu_base(fw->imu_base);
        check_imus(fw, now);
    }
    for (i = 0; i < 4; i++) {
        int64_t raw = ((int64_t)adc[i] - FW_TORQUE_OFFSET_COUNTS) * FW_TORQUE_GAIN_Q16;
        int64_t counts = fw_wrap_sub_i32(enc[i], fw->encoder_zero[i]);
        fw->torque[i] = fw_sat_q15(fw_asr64(raw + 0x8000, 16));
        fw->position_mrad[i] = fw_asr64(counts * FW_ENCODER_MRAD_PER_COUNT_Q16 + 0x8000, 16);
    }

    /* 3. faults; 4. boot and watchdog */
    detect_faults(fw, adc, enc, now, elapsed_ticks);
    mode = fw->mode;
    if (mode == AECOM_MODE_BOOT && fw->tick_count >= FW_BOOT_TICKS) {
        fw->mode = mode = AECOM_MODE_IDLE;
        if (!fw->session_open) {
            send_board_info(fw);
        }
    }
    if (FW_IN(FW_WATCHDOG_MODES, mode) &&
        now - fw->last_feed_us >= (uint32_t)fw->watchdog_timeout_ms * 1000u) {
        fw->watchdog_expired = 1;
        fw->mode = AECOM_MODE_HOLD;
        send_fault_event(fw, now, AECOM_FAULT_CODE_WATCHDOG, mode, AECOM_MODE_HOLD,
                         (int32_t)((now - fw->last_feed_us) & 0x7FFFFFFFu));
        mode = AECOM_MODE_HOLD;
    }

    /* 5. the mode's control law -> desired motor velocities (mrad/s) */
    floor_ = fw->pretension_floor;
    ceiling = fw->torque_ceiling;
    k = fw->inner_gain;
    if (mode == AECOM_MODE_TORQUE) {
        for (i = 0; i < 4; i++) {
            int32_t target = fw->torque_setpoint[i];
            if (target < floor_) {
                target = floor_;
                events |= AECOM_STATUS_TORQUE_CLAMPED;
            } else if (target > ceiling) {
                target = ceiling;
                events |= AECOM_STATUS_TORQUE_CLAMPED;
            }
            desired[i] = p_law(k, target - fw->torque[i]);
        }
    } else if (mode == AECOM_MODE_INIT) {
        for (i = 0; i < 4; i++) {
            desired[i] = p_law(k, floor_ - fw->torque[i]);
        }
    } else if (mode == AECOM_MODE_HOLD) {
        for (i = 0; i < 4; i++) {
            int32_t v = p_law(k, floor_ - fw->torque[i]);
            desired[i] = v > 0 ? v : 0;
        }
    } else if (mode == AECOM_MODE_VELOCITY) {
        for (i = 0; i < 4; i++) {
            desired[i] = fw->velocity_command[i];
        }
    } else if (mode == AECOM_MODE_FAULT && (fw->fault_flags & AECOM_FAULT_OVER_TENSION)) {
        /* over-tension relief: pay out toward the ceiling, never wind in; a channel whose
         * sensor is itself faulty is left still */
        for (i = 0; i < 4; i++) {
            int32_t v = p_law(k, ceiling - fw->torque[i]);
            desired[i] = (fw->fault_flags & torque_sensor_flags[i]) ? 0 : (v < 0 ? v : 0);
        }
    } else {
        stopped = 1;
    }

    /* 6. limits */
    if (!stopped) {
        int32_t vlim = fw->velocity_limit;
        int32_t slew = fw->slew_per_tick;
        for (i = 0; i < 4; i++) {
            int32_t v = desired[i];
            int32_t prev = fw->motor_command[i];
            int32_t t = fw->torque[i];
            if (v > vlim) {
                v = vlim;
                events |= AECOM_STATUS_VELOCITY_SATURATED;
            } else if (v < -vlim) {
                v = -vlim;
                events |= AECOM_STATUS_VELOCITY_SATURATED;
            }
            if (v > 0 && t >= ceiling) {
                v = 0;
                events |= AECOM_STATUS_TORQUE_CLAMPED;
            }
            if (v > prev + slew) {
                v = prev + slew;
                events |= AECOM_STATUS_VELOCITY_SATURATED;
            } else if (v < prev - slew) {
                v = prev - slew;
                events |= AECOM_STATUS_VELOCITY_SATURATED;
            }
            if (v > vlim) {
                v = vlim;
            } else if (v < -vlim) {
                v = -vlim;
            }
            if (v > 0) {
                if (t >= ceiling) {
                    v = 0;
                } else if (mode == AECOM_MODE_VELOCITY) {
                    int32_t cap = fw_mul_shift_round_sat16(FW_CEILING_APPROACH_GAIN_Q12,
                                                           (int64_t)ceiling - t, 12);
                    if (v > cap) {
                        v = cap;
                        events |= AECOM_STATUS_TORQUE_CLAMPED;
                    }
                } else if (mode == AECOM_MODE_FAULT) {
                    v = 0;
                }
            } else if (v < 0 && mode == AECOM_MODE_HOLD) {
                v = 0;
            }
            fw->motor_command[i] = v;
        }
    } else {
        fw->motor_command[0] = fw->motor_command[1] = fw->motor_command[2] = 0;
        fw->motor_command[3] = 0;
    }
    if (events) {
        fw->events |= events;
    }

    /* 7. motor commands and telemetry */
    hal_set_motor_velocity(fw->motor_command);
    if (telemetry_tick && mode != AECOM_MODE_BOOT) {
        send_telemetry(fw, now);
    }

    /* 8. the tick's own duration */
    duration = hal_tick_timer_us() - t0;
    fw->last_tick_duration_us = duration;
    if (duration > fw->max_tick_us) {
        fw->max_tick_us = duration;
    }
    if (duration > period) {
        fw->missed_ticks++;
        fw->events |= AECOM_STATUS_MISSED_TICK;
    }
}
