/* The host build's HAL over one mailbox, and the entry points the ctypes driver calls. */
#include <string.h>

#include "firmware.h"
#include "hal.h"
#include "hal_mailbox.h"

FWC_MAILBOX_SECTION static fwc_mailbox_t mb;
static fw_t fw;

static void (*request_cb)(uint32_t what);

void fwc_set_request_callback(void (*cb)(uint32_t what)) { request_cb = cb; }

/* Kept out of line (and not folded into a caller) so that a driver can hook its address. */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
void fwc_request(uint32_t what)
{
    if (request_cb) {
        request_cb(what);
    }
}

static void out_push(int32_t v)
{
    if (mb.out_len < FWC_OUT_CAP) {
        mb.out[mb.out_len++] = v;
    }
}

uint32_t hal_now_us(void) { return mb.now_us; }

uint32_t hal_tick_timer_us(void)
{
    uint32_t v;
    if (mb.timer_calls) {
        fwc_request(FWC_REQUEST_TIMER);
    }
    v = mb.timer_us[mb.timer_calls ? 1 : 0];
    mb.timer_calls++;
    return v;
}

void hal_read_torque_adc(int32_t adc[4]) { memcpy(adc, mb.adc, sizeof mb.adc); }
void hal_read_encoders(int32_t enc[4]) { memcpy(enc, mb.enc, sizeof mb.enc); }
void hal_read_imu_ee(int16_t imu[6])
{
    fwc_request(FWC_REQUEST_IMU_EE);
    memcpy(imu, mb.imu_ee, sizeof mb.imu_ee);
}

void hal_read_imu_base(int16_t imu[6])
{
    fwc_request(FWC_REQUEST_IMU_BASE);
    memcpy(imu, mb.imu_base, sizeof mb.imu_base);
}

void hal_set_motor_velocity(const int32_t velocity_mrad_s[4])
{
    int i;
    out_push(1);
    for (i = 0; i < 4; i++) {
        out_push(velocity_mrad_s[i]);
    }
}

void hal_set_motors_enabled(int enabled)
{
    out_push(2);
    out_push(enabled ? 1 : 0);
}

size_t hal_uart_read(uint8_t *buf, size_t cap)
{
    size_t n = mb.rx_len > FWC_RX_CAP ? FWC_RX_CAP : mb.rx_len;
    n = n > mb.rx_pos ? n - mb.rx_pos : 0u;
    if (n > cap) {
        n = cap;
    }
    memcpy(buf, mb.rx + mb.rx_pos, n);
    mb.rx_pos += (uint32_t)n;
    return n;
}

int hal_uart_write(const uint8_t *data, size_t n)
{
    if (n > mb.tx_room || mb.tx_len + n > FWC_TX_CAP) {
        return 0;
    }
    memcpy(mb.tx + mb.tx_len, data, n);
    mb.tx_len += (uint32_t)n;
    mb.tx_room -= (uint32_t)n;
    return 1;
}

int hal_fault_line(void) { return mb.fault_line != 0; }
uint8_t hal_reset_cause(void) { return (uint8_t)mb.reset_cause; }
void hal_request_reset(void) { mb.reset_requested = 1; }
uint32_t hal_board_uid(void) { return mb.board_uid; }

/* ---- entry points ---- */

fwc_mailbox_t *fwc_mailbox(void) { return &mb; }
unsigned fwc_mailbox_size(void) { return (unsigned)sizeof mb; }
unsigned fwc_state_size(void) { return (unsigned)sizeof fw; }

static void begin(void)
{
    mb.rx_pos = 0;
    mb.timer_calls = 0;
    mb.tx_len = 0;
    mb.out_len = 0;
    mb.reset_requested = 0;
}

static void status(void)
{
    const aecom_decoder_stats_t *d = &fw.decoder.stats;
    uint32_t *s = mb.status;
    s[0] = fw.mode;
    s[1] = fw.fault_flags;
    s[2] = fw.clears_refused;
    s[3] = fw.fault_episodes;
    s[4] = fw.pongs_sent;
    s[5] = fw.pongs_dropped;
    s[6] = fw.session_open;
    s[7] = fw.reply_pending;
    s[8] = (uint32_t)(int32_t)fw.last_telemetry_seq;
    s[9] = d->bytes_in;
    s[10] = d->frames_ok;
    s[11] = d->garbage_bytes;
    s[12] = d->bad_crc;
    s[13] = d->bad_length;
    s[14] = d->unknown_id;
    s[15] = d->oversize;
    s[16] = d->sequence_gaps;
    s[17] = d->frames_lost;
}

/* A boot (power-on or the reboot after a RESET): a new firmware instance. */
void fwc_boot(void)
{
    begin();
    fw_init(&fw);
    status();
}

/* One tick on the mailbox's inputs. */
void fwc_tick(void)
{
    begin();
    fw_tick(&fw);
    status();
}

/* The UART's idle-line interrupt between ticks: the frames received so far, stamped with the
 * mailbox's clock (firmware_py's service_uart() with now=None). */
void fwc_service_uart(void)
{
    begin();
    fw_service_uart(&fw, hal_now_us());
    status();
}

/* Counters for the test's coverage: mode, fault flags, clears refused, fault episodes,
 * pongs sent, pongs dropped, decoder frames_ok, garbage_bytes, bad_crc, bad_length,
 * unknown_id, oversize. */
void fwc_counters(uint32_t out[12])
{
    out[0] = fw.mode;
    out[1] = fw.fault_flags;
    out[2] = fw.clears_refused;
    out[3] = fw.fault_episodes;
    out[4] = fw.pongs_sent;
    out[5] = fw.pongs_dropped;
    out[6] = fw.decoder.stats.frames_ok;
    out[7] = fw.decoder.stats.garbage_bytes;
    out[8] = fw.decoder.stats.bad_crc;
    out[9] = fw.decoder.stats.bad_length;
    out[10] = fw.decoder.stats.unknown_id;
    out[11] = fw.decoder.stats.oversize;
}
