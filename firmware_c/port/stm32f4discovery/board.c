/* The firmware's HAL on an STM32F4DISCOVERY (STM32F407VGT6, 8 MHz HSE crystal, ST-LINK/V2 on
 * board). Built in CI, NOT VERIFIED ON HARDWARE (docs/firmware.md, "The real-board port").
 *
 * Clock tree: HSE 8 MHz -> PLL (M 8, N 336, P 2, Q 7) -> SYSCLK 168 MHz, 48 MHz for USB;
 * AHB 168 MHz, APB1 42 MHz (timers 84 MHz), APB2 84 MHz (timers 168 MHz); flash 5 wait states.
 *
 * Pin map (free pins of the DISCOVERY board; AF = alternate function):
 *   USART2   PA2 TX, PA3 RX (AF7), 921600 baud 8N1, to a 3.3 V USB-serial adapter
 *   torque   ADC1 injected group: T1 PA1 (IN1), T2 PB0 (IN8), T3 PB1 (IN9), T4 PC1 (IN11)
 *   IMUs     I2C3 PA8 SCL, PC9 SDA (AF4, open drain, 4.7 k pull-ups), 400 kHz;
 *            MPU-6050 end effector at 0x68 (AD0 low), base at 0x69 (AD0 high)
 *   motors   PWM TIM1 CH1..CH4 PE9, PE11, PE13, PE14 (AF1), 20 kHz; direction PE7, PE8, PE10,
 *            PE12 (high: wind in); driver enable PE15 (high: enabled)
 *   encoders quadrature on TIM2 PA15/PB3 (AF1), TIM3 PB4/PB5 (AF2), TIM4 PB6/PB7 (AF2; the
 *            audio DAC's I2C pins: the CS43L22 stays in reset, PD4 low), TIM8 PC6/PC7 (AF3)
 *   fault    PA0, the blue user button (active high, pulled down on the board): the e-stop
 *   LED      PD12 (green) toggles at 1 Hz while the tick runs
 * Timers: TIM5 board time (32-bit, 1 MHz, also the tick timer); TIM6 the 1 kHz tick interrupt;
 * IWDG 50 ms, fed by the tick. */
#include <stddef.h>
#include <stdint.h>

#include "config.h"
#include "firmware.h"
#include "hal.h"
#include "ring.h"
#include "stm32f4.h"

#define HSE_HZ 8000000u
#define SYSCLK_HZ 168000000u
#define APB1_HZ 42000000u
#define APB1_TIMER_HZ 84000000u
#define APB2_TIMER_HZ 168000000u
#define BAUD 921600u
#define PWM_HZ 20000u
#define PWM_PERIOD (APB2_TIMER_HZ / PWM_HZ) /* 8400 counts */
/* the motor velocity at full duty (the 20 g servo's no-load speed, about 10 rad/s) */
#define FULL_SCALE_MRAD_S 10000
#define IMU_EE_ADDR 0x68u
#define IMU_BASE_ADDR 0x69u
#define MPU_PWR_MGMT_1 0x6Bu
#define MPU_ACCEL_XOUT_H 0x3Bu
#define I2C_TIMEOUT 20000u
#define ADC_TIMEOUT 2000u
#define RESET_MARKER_COMMAND 0x52535421u
#define UID_BASE 0x1FFF7A10u

#define GPIOA STM32_GPIOA_BASE
#define GPIOB STM32_GPIOB_BASE
#define GPIOC STM32_GPIOC_BASE
#define GPIOD STM32_GPIOD_BASE
#define GPIOE STM32_GPIOE_BASE
#define RCC STM32_RCC_BASE
#define USART2 STM32_USART2_BASE
#define I2C3 STM32_I2C3_BASE
#define ADC1 STM32_ADC1_BASE
#define TIM1 STM32_TIM1_BASE
#define TIM5 STM32_TIM5_BASE
#define TIM6 STM32_TIM6_BASE
#define IWDG STM32_IWDG_BASE

#define RX_RING_SIZE 1024u
#define TX_RING_SIZE 1024u

static uint8_t rx_buf[RX_RING_SIZE];
static uint8_t tx_buf[TX_RING_SIZE];
static ring_t rx_ring = {0u, 0u, RX_RING_SIZE - 1u, rx_buf};
static ring_t tx_ring = {0u, 0u, TX_RING_SIZE - 1u, tx_buf};

static fw_t fw;
static volatile int reset_requested;
static volatile int reset_pending;
static uint8_t reset_cause;
__attribute__((section(".noinit"))) static uint32_t reset_marker;

/* the encoders' timers and their 16-bit counts extended to int32 */
static const uint32_t encoder_timer[4] = {STM32_TIM2_BASE, STM32_TIM3_BASE, STM32_TIM4_BASE,
                                          STM32_TIM8_BASE};
static uint16_t encoder_last[4];
static int32_t encoder_count[4];

/* the IMUs, read by the main loop between ticks: the latest complete sample of each */
static volatile int16_t imu_sample[2][6];
static volatile uint32_t imu_version[2]; /* odd while a sample is written */

/* ---- GPIO ---- */

enum { MODE_INPUT = 0, MODE_OUTPUT = 1, MODE_AF = 2, MODE_ANALOG = 3 };

static void pin_mode(uint32_t port, unsigned pin, unsigned mode, unsigned af, int open_drain)
{
    REG32(port + GPIO_MODER) = (REG32(port + GPIO_MODER) & ~(3u << (2u * pin))) |
                               (mode << (2u * pin));
    REG32(port + GPIO_OSPEEDR) |= 2u << (2u * pin); /* fast */
    if (open_drain) {
        REG32(port + GPIO_OTYPER) |= 1u << pin;
    }
    if (mode == MODE_AF) {
        uint32_t afr = port + (pin < 8u ? GPIO_AFRL : GPIO_AFRH);
        unsigned shift = 4u * (pin & 7u);
        REG32(afr) = (REG32(afr) & ~(15u << shift)) | (af << shift);
    }
}

static void pin_write(uint32_t port, unsigned pin, int high)
{
    REG32(port + GPIO_BSRR) = high ? (1u << pin) : (1u << (pin + 16u));
}

/* ---- clock tree ---- */

static void clock_init(void)
{
    REG32(RCC + RCC_CR) |= RCC_CR_HSEON;
    while (!(REG32(RCC + RCC_CR) & RCC_CR_HSERDY)) {
    }
    REG32(RCC + RCC_APB1ENR) |= RCC_APB1ENR_PWREN;
    REG32(STM32_PWR_BASE + PWR_CR) |= PWR_CR_VOS; /* scale 1: 168 MHz allowed */
    REG32(STM32_FLASH_BASE + FLASH_ACR) = (5u << FLASH_ACR_LATENCY_Pos) | FLASH_ACR_PRFTEN |
                                          FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    /* AHB /1, APB1 /4, APB2 /2 */
    REG32(RCC + RCC_CFGR) = (0u << RCC_CFGR_HPRE_Pos) | (5u << RCC_CFGR_PPRE1_Pos) |
                            (4u << RCC_CFGR_PPRE2_Pos);
    /* PLL: VCO = HSE / M * N = 336 MHz; SYSCLK = VCO / P (P=2: field 0); USB = VCO / Q */
    REG32(RCC + RCC_PLLCFGR) = ((HSE_HZ / 1000000u) << RCC_PLLCFGR_PLLM_Pos) |
                               (336u << RCC_PLLCFGR_PLLN_Pos) | (0u << RCC_PLLCFGR_PLLP_Pos) |
                               RCC_PLLCFGR_PLLSRC | (7u << RCC_PLLCFGR_PLLQ_Pos);
    REG32(RCC + RCC_CR) |= RCC_CR_PLLON;
    while (!(REG32(RCC + RCC_CR) & RCC_CR_PLLRDY)) {
    }
    REG32(RCC + RCC_CFGR) |= 2u << RCC_CFGR_SW_Pos; /* SYSCLK from the PLL */
    while (((REG32(RCC + RCC_CFGR) >> RCC_CFGR_SWS_Pos) & 3u) != 2u) {
    }
}

/* ---- peripherals ---- */

static void gpio_init(void)
{
    unsigned i;
    static const unsigned pwm_pins[4] = {9u, 11u, 13u, 14u};
    static const unsigned dir_pins[4] = {7u, 8u, 10u, 12u};
    REG32(RCC + RCC_AHB1ENR) |= RCC_AHB1ENR_GPIOAEN | RCC_AHB1ENR_GPIOBEN | RCC_AHB1ENR_GPIOCEN |
                                RCC_AHB1ENR_GPIODEN | RCC_AHB1ENR_GPIOEEN;
    pin_mode(GPIOA, 2u, MODE_AF, 7u, 0); /* USART2 TX */
    pin_mode(GPIOA, 3u, MODE_AF, 7u, 0); /* USART2 RX */
    pin_mode(GPIOA, 1u, MODE_ANALOG, 0u, 0);
    pin_mode(GPIOB, 0u, MODE_ANALOG, 0u, 0);
    pin_mode(GPIOB, 1u, MODE_ANALOG, 0u, 0);
    pin_mode(GPIOC, 1u, MODE_ANALOG, 0u, 0);
    pin_mode(GPIOA, 8u, MODE_AF, 4u, 1); /* I2C3 SCL */
    pin_mode(GPIOC, 9u, MODE_AF, 4u, 1); /* I2C3 SDA */
    for (i = 0; i < 4u; i++) {
        pin_mode(GPIOE, pwm_pins[i], MODE_AF, 1u, 0);
        pin_write(GPIOE, dir_pins[i], 0);
        pin_mode(GPIOE, dir_pins[i], MODE_OUTPUT, 0u, 0);
    }
    pin_write(GPIOE, 15u, 0); /* drivers off until the firmware enables them */
    pin_mode(GPIOE, 15u, MODE_OUTPUT, 0u, 0);
    pin_mode(GPIOA, 15u, MODE_AF, 1u, 0); /* TIM2 encoder */
    pin_mode(GPIOB, 3u, MODE_AF, 1u, 0);
    pin_mode(GPIOB, 4u, MODE_AF, 2u, 0); /* TIM3 */
    pin_mode(GPIOB, 5u, MODE_AF, 2u, 0);
    pin_mode(GPIOB, 6u, MODE_AF, 2u, 0); /* TIM4 */
    pin_mode(GPIOB, 7u, MODE_AF, 2u, 0);
    pin_mode(GPIOC, 6u, MODE_AF, 3u, 0); /* TIM8 */
    pin_mode(GPIOC, 7u, MODE_AF, 3u, 0);
    pin_mode(GPIOA, 0u, MODE_INPUT, 0u, 0); /* the fault line */
    pin_write(GPIOD, 4u, 0);                /* the audio DAC in reset */
    pin_mode(GPIOD, 4u, MODE_OUTPUT, 0u, 0);
    pin_mode(GPIOD, 12u, MODE_OUTPUT, 0u, 0);
}

static void timers_init(void)
{
    unsigned i;
    REG32(RCC + RCC_APB1ENR) |= RCC_APB1ENR_TIM2EN | RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN |
                                RCC_APB1ENR_TIM5EN | RCC_APB1ENR_TIM6EN;
    REG32(RCC + RCC_APB2ENR) |= RCC_APB2ENR_TIM1EN | RCC_APB2ENR_TIM8EN;
    /* board time: TIM5, 32-bit, free-running at 1 MHz */
    REG32(TIM5 + TIM_PSC) = APB1_TIMER_HZ / 1000000u - 1u;
    REG32(TIM5 + TIM_ARR) = 0xFFFFFFFFu;
    REG32(TIM5 + TIM_EGR) = TIM_EGR_UG;
    REG32(TIM5 + TIM_CR1) = TIM_CR1_CEN;
    /* the tick: TIM6's update at 1 kHz */
    REG32(TIM6 + TIM_PSC) = APB1_TIMER_HZ / 1000000u - 1u;
    REG32(TIM6 + TIM_ARR) = 1000000u / FW_TICK_RATE_HZ - 1u;
    REG32(TIM6 + TIM_EGR) = TIM_EGR_UG;
    REG32(TIM6 + TIM_SR) = 0u;
    /* motor PWM: TIM1 CH1..CH4, mode 1, preloaded, main output on */
    REG32(TIM1 + TIM_PSC) = 0u;
    REG32(TIM1 + TIM_ARR) = PWM_PERIOD - 1u;
    REG32(TIM1 + TIM_CCMR1) = (6u << TIM_CCMR1_OC1M_Pos) | TIM_CCMR1_OC1PE |
                              (6u << TIM_CCMR1_OC2M_Pos) | TIM_CCMR1_OC2PE;
    REG32(TIM1 + TIM_CCMR2) = (6u << TIM_CCMR1_OC1M_Pos) | TIM_CCMR1_OC1PE |
                              (6u << TIM_CCMR1_OC2M_Pos) | TIM_CCMR1_OC2PE;
    REG32(TIM1 + TIM_CCER) = TIM_CCER_CC1E | TIM_CCER_CC2E | TIM_CCER_CC3E | TIM_CCER_CC4E;
    REG32(TIM1 + TIM_BDTR) = TIM_BDTR_MOE;
    REG32(TIM1 + TIM_EGR) = TIM_EGR_UG;
    REG32(TIM1 + TIM_CR1) = TIM_CR1_ARPE | TIM_CR1_CEN;
    /* encoders: both edges of both channels (SMS 3), TI1/TI2 on their own inputs */
    for (i = 0; i < 4u; i++) {
        uint32_t t = encoder_timer[i];
        REG32(t + TIM_SMCR) = 3u << TIM_SMCR_SMS_Pos;
        REG32(t + TIM_CCMR1) = (1u << TIM_CCMR1_CC1S_Pos) | (1u << TIM_CCMR1_CC2S_Pos);
        REG32(t + TIM_ARR) = 0xFFFFu; /* TIM2 counts 32 bits but is read as 16 like the rest */
        REG32(t + TIM_CNT) = 0u;
        REG32(t + TIM_CR1) = TIM_CR1_CEN;
        encoder_last[i] = 0u;
        encoder_count[i] = 0;
    }
}

static void usart2_init(void)
{
    /* BRR = APB1 / baud rounded (mantissa << 4 | sixteenths): 46, 913 kbaud (-0.9 %) */
    uint32_t div16 = (APB1_HZ + BAUD / 2u) / BAUD;
    REG32(RCC + RCC_APB1ENR) |= RCC_APB1ENR_USART2EN;
    REG32(USART2 + USART_BRR) = div16;
    REG32(USART2 + USART_CR1) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
}

static void adc_init(void)
{
    REG32(RCC + RCC_APB2ENR) |= RCC_APB2ENR_ADC1EN;
    REG32(STM32_ADC_COMMON_BASE + ADC_COMMON_CCR) = 1u << ADC_COMMON_CCR_ADCPRE_Pos; /* /4 */
    REG32(ADC1 + ADC_CR1) = ADC_CR1_SCAN;
    /* 84 cycles per sample: IN1, IN8, IN9 (SMPR2), IN11 (SMPR1) */
    REG32(ADC1 + ADC_SMPR2) = (4u << 3u) | (4u << 24u) | (4u << 27u);
    REG32(ADC1 + ADC_SMPR1) = 4u << 3u;
    /* four injected conversions in order IN1, IN8, IN9, IN11 -> JDR1..JDR4 */
    REG32(ADC1 + ADC_JSQR) = (3u << ADC_JSQR_JL_Pos) | (1u << 0) | (8u << 5) | (9u << 10) |
                             (11u << 15);
    REG32(ADC1 + ADC_CR2) = ADC_CR2_ADON;
}

static void i2c3_init(void)
{
    REG32(RCC + RCC_APB1ENR) |= RCC_APB1ENR_I2C3EN;
    REG32(I2C3 + I2C_CR1) = I2C_CR1_SWRST;
    REG32(I2C3 + I2C_CR1) = 0u;
    REG32(I2C3 + I2C_CR2) = APB1_HZ / 1000000u;
    REG32(I2C3 + I2C_CCR) = I2C_CCR_F_S | (APB1_HZ / (3u * 400000u)); /* 400 kHz, duty 2 */
    REG32(I2C3 + I2C_TRISE) = (APB1_HZ / 1000000u) * 300u / 1000u + 1u;
    REG32(I2C3 + I2C_CR1) = I2C_CR1_PE;
}

static void iwdg_init(void)
{
    REG32(IWDG + IWDG_KR) = 0x5555u; /* unlock PR and RLR */
    REG32(IWDG + IWDG_PR) = 0u;      /* LSI 32 kHz / 4 */
    REG32(IWDG + IWDG_RLR) = 400u;   /* 50 ms */
    REG32(IWDG + IWDG_KR) = 0xAAAAu;
    REG32(IWDG + IWDG_KR) = 0xCCCCu; /* start: runs until the next reset */
}

/* ---- I2C (polled, RM0090's sequences; from the main loop only) ---- */

static int i2c_wait(uint32_t flag)
{
    uint32_t n = I2C_TIMEOUT;
    while (!(REG32(I2C3 + I2C_SR1) & flag)) {
        if ((REG32(I2C3 + I2C_SR1) & I2C_SR1_AF) || --n == 0u) {
            REG32(I2C3 + I2C_SR1) = 0u;
            REG32(I2C3 + I2C_CR1) |= I2C_CR1_STOP;
            return 0;
        }
    }
    return 1;
}

static int i2c_start(uint8_t addr_rw)
{
    REG32(I2C3 + I2C_CR1) |= I2C_CR1_START;
    if (!i2c_wait(I2C_SR1_SB)) {
        return 0;
    }
    REG32(I2C3 + I2C_DR) = addr_rw;
    return i2c_wait(I2C_SR1_ADDR);
}

static int i2c_write_reg(uint8_t addr, uint8_t reg, uint8_t value)
{
    if (!i2c_start((uint8_t)(addr << 1))) {
        return 0;
    }
    (void)REG32(I2C3 + I2C_SR2); /* clears ADDR */
    REG32(I2C3 + I2C_DR) = reg;
    if (!i2c_wait(I2C_SR1_TXE)) {
        return 0;
    }
    REG32(I2C3 + I2C_DR) = value;
    if (!i2c_wait(I2C_SR1_BTF)) {
        return 0;
    }
    REG32(I2C3 + I2C_CR1) |= I2C_CR1_STOP;
    return 1;
}

/* n >= 3 bytes from reg: the "N > 2" method (ACK cleared after byte N-2 is in DR and N-1 in the
 * shift register, both BTF waits; interrupts off around the last two bytes' critical part) */
static int i2c_read_regs(uint8_t addr, uint8_t reg, uint8_t *out, unsigned n)
{
    unsigned i = 0;
    if (!i2c_start((uint8_t)(addr << 1))) {
        return 0;
    }
    (void)REG32(I2C3 + I2C_SR2);
    REG32(I2C3 + I2C_DR) = reg;
    if (!i2c_wait(I2C_SR1_BTF)) {
        return 0;
    }
    REG32(I2C3 + I2C_CR1) |= I2C_CR1_ACK;
    if (!i2c_start((uint8_t)((addr << 1) | 1u))) {
        return 0;
    }
    (void)REG32(I2C3 + I2C_SR2);
    while (n - i > 3u) {
        if (!i2c_wait(I2C_SR1_RXNE)) {
            return 0;
        }
        out[i++] = (uint8_t)REG32(I2C3 + I2C_DR);
    }
    if (!i2c_wait(I2C_SR1_BTF)) { /* N-2 in DR, N-1 in the shift register */
        return 0;
    }
    REG32(I2C3 + I2C_CR1) &= ~I2C_CR1_ACK;
    irq_disable();
    out[i++] = (uint8_t)REG32(I2C3 + I2C_DR);
    REG32(I2C3 + I2C_CR1) |= I2C_CR1_STOP;
    out[i++] = (uint8_t)REG32(I2C3 + I2C_DR);
    irq_enable();
    if (!i2c_wait(I2C_SR1_RXNE)) {
        return 0;
    }
    out[i] = (uint8_t)REG32(I2C3 + I2C_DR);
    return 1;
}

/* One MPU-6050 sample (accel x, y, z, temperature, gyro x, y, z, big-endian) into imu_sample;
 * a failed read keeps the last one (the firmware's IMU check then sees it stuck). */
static void imu_poll(unsigned which, uint8_t addr)
{
    uint8_t raw[14];
    unsigned k;
    if (!i2c_read_regs(addr, MPU_ACCEL_XOUT_H, raw, sizeof raw)) {
        return;
    }
    imu_version[which]++;
    for (k = 0; k < 6u; k++) {
        unsigned at = k < 3u ? 2u * k : 2u * k + 2u; /* skip the temperature */
        imu_sample[which][k] = (int16_t)(uint16_t)((raw[at] << 8) | raw[at + 1u]);
    }
    imu_version[which]++;
}

static void imu_copy(unsigned which, int16_t imu[6])
{
    uint32_t v;
    unsigned k;
    do {
        v = imu_version[which];
        for (k = 0; k < 6u; k++) {
            imu[k] = imu_sample[which][k];
        }
    } while ((v & 1u) || v != imu_version[which]);
}

/* ---- the HAL ---- */

uint32_t hal_now_us(void) { return REG32(TIM5 + TIM_CNT); }
uint32_t hal_tick_timer_us(void) { return REG32(TIM5 + TIM_CNT); }

void hal_read_torque_adc(int32_t adc[4])
{
    uint32_t n = ADC_TIMEOUT;
    REG32(ADC1 + ADC_SR) = 0u;
    REG32(ADC1 + ADC_CR2) |= ADC_CR2_JSWSTART;
    while (!(REG32(ADC1 + ADC_SR) & ADC_SR_JEOC) && --n) {
    }
    /* a timeout gives the last conversions: a stuck reading the firmware then flags */
    adc[0] = (int32_t)(REG32(ADC1 + ADC_JDR1) & 0xFFFu);
    adc[1] = (int32_t)(REG32(ADC1 + ADC_JDR2) & 0xFFFu);
    adc[2] = (int32_t)(REG32(ADC1 + ADC_JDR3) & 0xFFFu);
    adc[3] = (int32_t)(REG32(ADC1 + ADC_JDR4) & 0xFFFu);
}

void hal_read_encoders(int32_t enc[4])
{
    unsigned i;
    for (i = 0; i < 4u; i++) {
        uint16_t now = (uint16_t)REG32(encoder_timer[i] + TIM_CNT);
        int16_t delta = (int16_t)(uint16_t)(now - encoder_last[i]);
        encoder_last[i] = now;
        encoder_count[i] = (int32_t)((uint32_t)encoder_count[i] + (uint32_t)(int32_t)delta);
        enc[i] = encoder_count[i];
    }
}

void hal_read_imu_ee(int16_t imu[6]) { imu_copy(0u, imu); }
void hal_read_imu_base(int16_t imu[6]) { imu_copy(1u, imu); }

void hal_set_motor_velocity(const int32_t velocity_mrad_s[4])
{
    static const unsigned dir_pins[4] = {7u, 8u, 10u, 12u};
    static const uint32_t ccr[4] = {TIM_CCR1, TIM_CCR2, TIM_CCR3, TIM_CCR4};
    unsigned i;
    for (i = 0; i < 4u; i++) {
        int32_t v = velocity_mrad_s[i];
        uint32_t mag = (uint32_t)(v < 0 ? -v : v);
        uint32_t duty = mag >= (uint32_t)FULL_SCALE_MRAD_S
                            ? PWM_PERIOD
                            : mag * PWM_PERIOD / (uint32_t)FULL_SCALE_MRAD_S;
        pin_write(GPIOE, dir_pins[i], v > 0);
        REG32(TIM1 + ccr[i]) = duty;
    }
}

void hal_set_motors_enabled(int enabled) { pin_write(GPIOE, 15u, enabled); }

size_t hal_uart_read(uint8_t *buf, size_t cap) { return ring_read(&rx_ring, buf, cap); }

int hal_uart_write(const uint8_t *data, size_t n)
{
    if (!ring_put_all(&tx_ring, data, n)) {
        return 0;
    }
    REG32(USART2 + USART_CR1) |= USART_CR1_TXEIE; /* the interrupt drains the ring */
    return 1;
}

int hal_fault_line(void) { return (REG32(GPIOA + GPIO_IDR) & 1u) != 0u; }
uint8_t hal_reset_cause(void) { return reset_cause; }
void hal_request_reset(void) { reset_requested = 1; }

uint32_t hal_board_uid(void)
{
    return REG32(UID_BASE) ^ REG32(UID_BASE + 4u) ^ REG32(UID_BASE + 8u);
}

/* ---- interrupts ---- */

void usart2_irq_handler(void);
void tim6_dac_irq_handler(void);

void usart2_irq_handler(void)
{
    uint32_t sr = REG32(USART2 + USART_SR);
    uint8_t b;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        (void)ring_put(&rx_ring, (uint8_t)REG32(USART2 + USART_DR));
    }
    if ((sr & USART_SR_TXE) && (REG32(USART2 + USART_CR1) & USART_CR1_TXEIE)) {
        if (ring_get(&tx_ring, &b)) {
            REG32(USART2 + USART_DR) = b;
        } else {
            REG32(USART2 + USART_CR1) &= ~USART_CR1_TXEIE;
        }
    }
}

void tim6_dac_irq_handler(void)
{
    static uint32_t led;
    REG32(TIM6 + TIM_SR) = ~TIM_SR_UIF;
    if (reset_pending) {
        return;
    }
    REG32(IWDG + IWDG_KR) = 0xAAAAu;
    fw_tick(&fw);
    if (++led == FW_TICK_RATE_HZ / 2u) {
        led = 0u;
        REG32(GPIOD + GPIO_ODR) ^= 1u << 12;
    }
    if (reset_requested) {
        reset_pending = 1;
    }
}

/* ---- start-up ---- */

static uint8_t read_reset_cause(void)
{
    uint32_t csr = REG32(RCC + RCC_CSR);
    uint8_t cause = AECOM_RESET_CAUSE_POWER_ON;
    if (csr & RCC_CSR_WDGRSTF) {
        cause = AECOM_RESET_CAUSE_WATCHDOG;
    } else if ((csr & RCC_CSR_BORRSTF) && !(csr & RCC_CSR_PORRSTF)) {
        cause = AECOM_RESET_CAUSE_BROWNOUT;
    } else if ((csr & RCC_CSR_SFTRSTF) && reset_marker == RESET_MARKER_COMMAND) {
        cause = AECOM_RESET_CAUSE_COMMAND;
    }
    REG32(RCC + RCC_CSR) |= RCC_CSR_RMVF;
    reset_marker = 0u;
    return cause;
}

int main(void)
{
    reset_cause = read_reset_cause();
    clock_init();
    gpio_init();
    timers_init();
    usart2_init();
    adc_init();
    i2c3_init();
    (void)i2c_write_reg(IMU_EE_ADDR, MPU_PWR_MGMT_1, 0x01u); /* awake, gyro X PLL */
    (void)i2c_write_reg(IMU_BASE_ADDR, MPU_PWR_MGMT_1, 0x01u);
    imu_poll(0u, IMU_EE_ADDR);
    imu_poll(1u, IMU_BASE_ADDR);
    fw_init(&fw);
    iwdg_init();
    nvic_enable(STM32_IRQ_USART2, 1u);
    nvic_enable(STM32_IRQ_TIM6_DAC, 2u);
    REG32(TIM6 + TIM_DIER) = TIM_DIER_UIE;
    REG32(TIM6 + TIM_CR1) = TIM_CR1_CEN;
    for (;;) {
        /* the IMUs between ticks (each read ~0.4 ms at 400 kHz; the tick preempts it) */
        imu_poll(0u, IMU_EE_ADDR);
        imu_poll(1u, IMU_BASE_ADDR);
        if (reset_pending) {
            while (ring_used(&tx_ring) > 0u || !(REG32(USART2 + USART_SR) & USART_SR_TC)) {
            }
            reset_marker = RESET_MARKER_COMMAND;
            system_reset();
        }
    }
}
