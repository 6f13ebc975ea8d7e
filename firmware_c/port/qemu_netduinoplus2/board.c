/* The board-support layer for qemu's netduinoplus2 (an STM32F405): the firmware's HAL on what
 * qemu 7.2 models of it, and the synthetic plant (synthetic.c) for what it does not.
 *
 *   board time      TIM2's counter, free-running at 1 MHz (also the tick timer)
 *   1 ms tick       SysTick at 4 kHz runs fw_tick at each point of a 1 ms grid on TIM2
 *                   (qemu 7.2's TIMx update interrupts are unusable: see systick_handler)
 *   UART            USART1 (qemu's first -serial): RX interrupt into a ring; TX ring drained
 *                   by the main loop, polled (qemu raises no TXE interrupt, and each DR write
 *                   is a blocking write to the host, ~31 us)
 *   sensors, motors synthetic.c; no RCC, GPIO, I2C, IWDG (qemu models none of them), and
 *                   not its ADC (a counter stepping by 7 per read)
 *
 * No clock tree: qemu's timers count a fixed 1 GHz whatever RCC says (see QEMU_TIMER_HZ). */
#include <stddef.h>
#include <stdint.h>

#include "config.h"
#include "firmware.h"
#include "hal.h"
#include "ring.h"
#include "stm32f4.h"
#include "synthetic.h"

/* qemu's stm32f405 SoC clocks TIM2..5 at 1 GHz (a real board: the APB1 timer clock) */
#define QEMU_TIMER_HZ 1000000000u
#define TIMER_PSC_1MHZ (QEMU_TIMER_HZ / 1000000u - 1u)
#define TICK_PERIOD_US (1000000u / FW_TICK_RATE_HZ)
#define BOARD_UID 0x0E405F4Du
/* a RESET command's marker in .noinit (qemu models no RCC_CSR) */
#define RESET_MARKER_COMMAND 0x52535421u

#define TIM2 STM32_TIM2_BASE
#define USART1 STM32_USART1_BASE

#define RX_RING_SIZE 1024u
#define TX_RING_SIZE 1024u

static uint8_t rx_buf[RX_RING_SIZE];
static uint8_t tx_buf[TX_RING_SIZE];
static ring_t rx_ring = {0u, 0u, RX_RING_SIZE - 1u, rx_buf};
static ring_t tx_ring = {0u, 0u, TX_RING_SIZE - 1u, tx_buf};

static fw_t fw;
static uint32_t last_step_us;
static volatile uint32_t rx_dropped;
static volatile int reset_requested;
static volatile int reset_pending;
static uint8_t reset_cause;
/* ticks run, and those that started a period or more after their point of the grid: for a
 * debugger or qemu's monitor (`xp`); the figures of docs/firmware.md */
volatile uint32_t bsp_ticks, bsp_late_ticks;
__attribute__((section(".noinit"))) static uint32_t reset_marker;

/* ---- the HAL ---- */

uint32_t hal_now_us(void) { return REG32(TIM2 + TIM_CNT); }
uint32_t hal_tick_timer_us(void) { return REG32(TIM2 + TIM_CNT); }
void hal_read_torque_adc(int32_t adc[4]) { syn_torque_adc(adc); }
void hal_read_encoders(int32_t enc[4]) { syn_encoders(enc); }
void hal_read_imu_ee(int16_t imu[6]) { syn_imu(imu); }
void hal_read_imu_base(int16_t imu[6]) { syn_imu(imu); }
void hal_set_motor_velocity(const int32_t velocity_mrad_s[4]) { syn_set_velocity(velocity_mrad_s); }
void hal_set_motors_enabled(int enabled) { syn_set_enabled(enabled); }
size_t hal_uart_read(uint8_t *buf, size_t cap) { return ring_read(&rx_ring, buf, cap); }
int hal_uart_write(const uint8_t *data, size_t n) { return ring_put_all(&tx_ring, data, n); }
int hal_fault_line(void) { return 0; }
uint8_t hal_reset_cause(void) { return reset_cause; }
void hal_request_reset(void) { reset_requested = 1; }
uint32_t hal_board_uid(void) { return BOARD_UID; }

/* ---- interrupts ---- */

void usart1_irq_handler(void);
void systick_handler(void);

void usart1_irq_handler(void)
{
    while (REG32(USART1 + USART_SR) & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t b = (uint8_t)REG32(USART1 + USART_DR); /* clears RXNE (and ORE after SR) */
        if (!ring_put(&rx_ring, b)) {
            rx_dropped++;
        }
    }
}

/* The tick's interrupt. qemu 7.2's TIM2..5 cannot give it: their update alarm re-arms at the
 * previous hit time, so a periodic update interrupt becomes a storm of immediate ones (115
 * ticks/s measured, the CPU starved), and one re-armed by hand from its handler (CNT or EGR
 * written, or ARR moved ahead) fires 0.6 to 16 times a second (fixed in later qemu). The
 * Cortex-M4's SysTick (a qemu ptimer at the 168 MHz SYSCLK) runs steadily but slow (about 925
 * of 1 000 periods a second at a 1 ms reload). So SysTick interrupts at SAMPLE_HZ and the
 * handler runs fw_tick at each point of a 1 ms grid on TIM2, the board clock: ticks start at
 * most a sample period (+ latency) late and never drift. A tick that starts a period or more
 * after its point keeps the grid: the firmware counts the ticks that never ran (missed_ticks). */
#define SAMPLE_HZ 4000u
#define SYSCLK_HZ 168000000u
static uint32_t next_tick_us;

void systick_handler(void)
{
    uint32_t now = REG32(TIM2 + TIM_CNT);
    if (reset_pending || (int32_t)(now - next_tick_us) < 0) {
        return;
    }
    if ((int32_t)(now - next_tick_us) >= (int32_t)TICK_PERIOD_US) {
        bsp_late_ticks++;
    }
    do {
        next_tick_us += TICK_PERIOD_US;
    } while ((int32_t)(next_tick_us - now) <= 0);
    bsp_ticks++;
    syn_step(now - last_step_us);
    last_step_us = now;
    fw_tick(&fw);
    if (reset_requested) {
        reset_pending = 1; /* the main loop sends what is queued, then resets */
    }
}

/* ---- start-up ---- */

static void timers_init(void)
{
    /* board time: TIM2, 32-bit, free-running at 1 MHz */
    REG32(TIM2 + TIM_PSC) = TIMER_PSC_1MHZ;
    REG32(TIM2 + TIM_ARR) = 0xFFFFFFFFu;
    REG32(TIM2 + TIM_EGR) = TIM_EGR_UG; /* loads the prescaler, counter from 0 */
    REG32(TIM2 + TIM_CR1) = TIM_CR1_CEN;
}

static void usart1_init(void)
{
    /* qemu ignores the baud rate (bytes go to the host as fast as it writes them); BRR is
     * set for a real 84 MHz APB2 at 921600 baud all the same */
    REG32(USART1 + USART_BRR) = (5u << 4) | 11u;
    REG32(USART1 + USART_CR1) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
}

static void drain_tx_byte(void)
{
    uint8_t b;
    if ((REG32(USART1 + USART_SR) & USART_SR_TXE) && ring_get(&tx_ring, &b)) {
        REG32(USART1 + USART_DR) = b;
    }
}

int main(void)
{
    reset_cause = reset_marker == RESET_MARKER_COMMAND ? AECOM_RESET_CAUSE_COMMAND
                                                       : AECOM_RESET_CAUSE_POWER_ON;
    reset_marker = 0u;
    timers_init();
    usart1_init();
    syn_init(BOARD_UID);
    last_step_us = hal_now_us();
    fw_init(&fw);
    next_tick_us = hal_now_us() + TICK_PERIOD_US;
    /* the UART above the tick: a byte is taken even during a long tick */
    nvic_enable(STM32_IRQ_USART1, 1u);
    CORE_SHPR3_SYSTICK = 2u << 4;
    REG32(CORE_SYST_RVR) = SYSCLK_HZ / SAMPLE_HZ - 1u;
    REG32(CORE_SYST_CVR) = 0u;
    REG32(CORE_SYST_CSR) = CORE_SYST_CSR_ENABLE | CORE_SYST_CSR_TICKINT | CORE_SYST_CSR_CLKSOURCE;
    for (;;) {
        irq_disable();
        if (ring_used(&tx_ring) == 0u && !reset_pending) {
            wait_for_interrupt(); /* wakes on a pending interrupt, taken at irq_enable */
        }
        irq_enable();
        while (ring_used(&tx_ring) > 0u) {
            drain_tx_byte();
        }
        if (reset_pending) {
            while (!(REG32(USART1 + USART_SR) & USART_SR_TC)) {
            }
            reset_marker = RESET_MARKER_COMMAND;
            system_reset();
        }
    }
}
