/* The host build's HAL: every HAL call is served from one mailbox struct per tick (the
 * differential test and, later, the emulated board). Semantics: docs/firmware.md, "C port". */
#ifndef AECOM_FW_HAL_MAILBOX_H
#define AECOM_FW_HAL_MAILBOX_H

#include <stdint.h>

#define FWC_RX_CAP 4096u
#define FWC_TX_CAP 8192u
#define FWC_OUT_CAP 64u
#define FWC_STATUS_LEN 20u

/* fwc_request(what): the HAL is about to read a field the driver fills on demand (the emulated
 * board's IMU models draw noise per reading; a wall clock's second timer value is known only
 * when it is read). The host build calls the driver's callback; under unicorn the driver hooks
 * fwc_request's address. A driver that preloaded the fields ignores it. */
#define FWC_REQUEST_IMU_EE 1u
#define FWC_REQUEST_IMU_BASE 2u
#define FWC_REQUEST_TIMER 3u

/* The mailbox's placement: the unicorn port puts it at a fixed address (its own section). */
#ifndef FWC_MAILBOX_SECTION
#define FWC_MAILBOX_SECTION
#endif

typedef struct {
    /* inputs, set by the driver before each tick (and before a boot) */
    uint32_t now_us;          /* hal_now_us(): constant within the tick */
    uint32_t timer_us[2];     /* hal_tick_timer_us(): the tick's first call, then every later one */
    int32_t adc[4];
    int32_t enc[4];
    int16_t imu_ee[6];
    int16_t imu_base[6];
    int32_t fault_line;
    uint32_t reset_cause;
    uint32_t board_uid;
    uint32_t tx_room;         /* bytes the TX queue takes this tick; a write that does not fit fails */
    uint32_t rx_len;          /* bytes received since the last tick, in rx */
    uint8_t rx[FWC_RX_CAP];
    /* bookkeeping the driver clears before each tick */
    uint32_t rx_pos;
    uint32_t timer_calls;
    /* outputs of the tick */
    uint32_t tx_len;
    uint8_t tx[FWC_TX_CAP];
    uint32_t out_len;         /* motor calls: 1, v0..v3 (set_motor_velocity); 2, e (enabled) */
    int32_t out[FWC_OUT_CAP];
    uint32_t reset_requested;
    /* the firmware's state after the call: mode, fault flags, clears refused, fault episodes,
     * pongs sent, pongs dropped, session open, reply pending, last telemetry seq (int16 as
     * uint32; 0xFFFFFFFF none), then the decoder's bytes_in, frames_ok, garbage_bytes, bad_crc,
     * bad_length, unknown_id, oversize, sequence_gaps, frames_lost; then 2 spare */
    uint32_t status[FWC_STATUS_LEN];
} fwc_mailbox_t;

void fwc_boot(void);
void fwc_tick(void);
void fwc_service_uart(void);
void fwc_counters(uint32_t out[12]);
void fwc_request(uint32_t what);
void fwc_set_request_callback(void (*cb)(uint32_t what));

#endif
