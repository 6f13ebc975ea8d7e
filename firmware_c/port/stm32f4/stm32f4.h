/* The STM32F405/407 registers the ports use (RM0090; the Cortex-M4 core's from the ARMv7-M
 * ARM). Every STM32_*_BASE, register offset, bit and IRQ number below is checked against the
 * vendor's SVD (STM32F40x.svd, pip cmsis-svd) by tests/firmware_c/test_ports.py, which reads
 * this file by its naming rules:
 *   STM32_<PERIPHERAL>_BASE   the SVD peripheral's base address
 *   <GROUP>_<REG>             a register's offset in a peripheral of that group
 *   <GROUP>_<REG>_<FIELD>     a one-bit field, (1u << bit); _Pos: a multi-bit field's offset
 *   STM32_IRQ_<NAME>          the SVD interrupt's number
 * (the core's registers, CORE_*, are outside the SVD). No CMSIS header: the build needs nothing
 * but the compiler and newlib. */
#ifndef AECOM_STM32F4_H
#define AECOM_STM32F4_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* ---- peripheral base addresses ---- */
#define STM32_TIM2_BASE 0x40000000u
#define STM32_TIM3_BASE 0x40000400u
#define STM32_TIM4_BASE 0x40000800u
#define STM32_TIM5_BASE 0x40000C00u
#define STM32_TIM6_BASE 0x40001000u
#define STM32_IWDG_BASE 0x40003000u
#define STM32_USART2_BASE 0x40004400u
#define STM32_I2C3_BASE 0x40005C00u
#define STM32_PWR_BASE 0x40007000u
#define STM32_TIM1_BASE 0x40010000u
#define STM32_TIM8_BASE 0x40010400u
#define STM32_USART1_BASE 0x40011000u
#define STM32_ADC1_BASE 0x40012000u
#define STM32_ADC_COMMON_BASE 0x40012300u
#define STM32_GPIOA_BASE 0x40020000u
#define STM32_GPIOB_BASE 0x40020400u
#define STM32_GPIOC_BASE 0x40020800u
#define STM32_GPIOD_BASE 0x40020C00u
#define STM32_GPIOE_BASE 0x40021000u
#define STM32_RCC_BASE 0x40023800u
#define STM32_FLASH_BASE 0x40023C00u

/* ---- TIMx (general purpose and advanced: the same offsets) ---- */
#define TIM_CR1 0x00u
#define TIM_SMCR 0x08u
#define TIM_DIER 0x0Cu
#define TIM_SR 0x10u
#define TIM_EGR 0x14u
#define TIM_CCMR1 0x18u
#define TIM_CCMR2 0x1Cu
#define TIM_CCER 0x20u
#define TIM_CNT 0x24u
#define TIM_PSC 0x28u
#define TIM_ARR 0x2Cu
#define TIM_CCR1 0x34u
#define TIM_CCR2 0x38u
#define TIM_CCR3 0x3Cu
#define TIM_CCR4 0x40u
#define TIM_BDTR 0x44u /* TIM1 and TIM8 only */
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_DIER_UIE (1u << 0)
#define TIM_SR_UIF (1u << 0)
#define TIM_EGR_UG (1u << 0)
#define TIM_SMCR_SMS_Pos 0u
#define TIM_CCMR1_CC1S_Pos 0u
#define TIM_CCMR1_CC2S_Pos 8u
#define TIM_CCMR1_OC1M_Pos 4u
#define TIM_CCMR1_OC1PE (1u << 3)
#define TIM_CCMR1_OC2M_Pos 12u
#define TIM_CCMR1_OC2PE (1u << 11)
#define TIM_CCER_CC1E (1u << 0)
#define TIM_CCER_CC2E (1u << 4)
#define TIM_CCER_CC3E (1u << 8)
#define TIM_CCER_CC4E (1u << 12)
#define TIM_BDTR_MOE (1u << 15)

/* ---- USART ---- */
#define USART_SR 0x00u
#define USART_DR 0x04u
#define USART_BRR 0x08u
#define USART_CR1 0x0Cu
#define USART_CR2 0x10u
#define USART_CR3 0x14u
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TC (1u << 6)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)

/* ---- RCC ---- */
#define RCC_CR 0x00u
#define RCC_PLLCFGR 0x04u
#define RCC_CFGR 0x08u
#define RCC_AHB1ENR 0x30u
#define RCC_APB1ENR 0x40u
#define RCC_APB2ENR 0x44u
#define RCC_CSR 0x74u
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_PLLM_Pos 0u
#define RCC_PLLCFGR_PLLN_Pos 6u
#define RCC_PLLCFGR_PLLP_Pos 16u
#define RCC_PLLCFGR_PLLSRC (1u << 22)
#define RCC_PLLCFGR_PLLQ_Pos 24u
#define RCC_CFGR_SW_Pos 0u
#define RCC_CFGR_SWS_Pos 2u
#define RCC_CFGR_HPRE_Pos 4u
#define RCC_CFGR_PPRE1_Pos 10u
#define RCC_CFGR_PPRE2_Pos 13u
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_AHB1ENR_GPIOCEN (1u << 2)
#define RCC_AHB1ENR_GPIODEN (1u << 3)
#define RCC_AHB1ENR_GPIOEEN (1u << 4)
#define RCC_APB1ENR_TIM2EN (1u << 0)
#define RCC_APB1ENR_TIM3EN (1u << 1)
#define RCC_APB1ENR_TIM4EN (1u << 2)
#define RCC_APB1ENR_TIM5EN (1u << 3)
#define RCC_APB1ENR_TIM6EN (1u << 4)
#define RCC_APB1ENR_USART2EN (1u << 17)
#define RCC_APB1ENR_I2C3EN (1u << 23)
#define RCC_APB1ENR_PWREN (1u << 28)
#define RCC_APB2ENR_TIM1EN (1u << 0)
#define RCC_APB2ENR_TIM8EN (1u << 1)
#define RCC_APB2ENR_USART1EN (1u << 4)
#define RCC_APB2ENR_ADC1EN (1u << 8)
#define RCC_CSR_RMVF (1u << 24)
#define RCC_CSR_BORRSTF (1u << 25)
#define RCC_CSR_PADRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_WDGRSTF (1u << 29)

/* ---- PWR, FLASH, IWDG ---- */
#define PWR_CR 0x00u
#define PWR_CR_VOS (1u << 14)
#define FLASH_ACR 0x00u
#define FLASH_ACR_LATENCY_Pos 0u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)
#define IWDG_KR 0x00u
#define IWDG_PR 0x04u
#define IWDG_RLR 0x08u

/* ---- GPIO ---- */
#define GPIO_MODER 0x00u
#define GPIO_OTYPER 0x04u
#define GPIO_OSPEEDR 0x08u
#define GPIO_PUPDR 0x0Cu
#define GPIO_IDR 0x10u
#define GPIO_ODR 0x14u
#define GPIO_BSRR 0x18u
#define GPIO_AFRL 0x20u
#define GPIO_AFRH 0x24u

/* ---- ADC (ADC1; ADC_COMMON for the shared prescaler) ---- */
#define ADC_SR 0x00u
#define ADC_CR1 0x04u
#define ADC_CR2 0x08u
#define ADC_SMPR1 0x0Cu
#define ADC_SMPR2 0x10u
#define ADC_JSQR 0x38u
#define ADC_JDR1 0x3Cu
#define ADC_JDR2 0x40u
#define ADC_JDR3 0x44u
#define ADC_JDR4 0x48u
#define ADC_DR 0x4Cu
#define ADC_SR_JEOC (1u << 2)
#define ADC_CR1_SCAN (1u << 8)
#define ADC_CR2_ADON (1u << 0)
#define ADC_CR2_JSWSTART (1u << 22)
#define ADC_JSQR_JL_Pos 20u
#define ADC_COMMON_CCR 0x04u
#define ADC_COMMON_CCR_ADCPRE_Pos 16u

/* ---- I2C (v1, the F4's) ---- */
#define I2C_CR1 0x00u
#define I2C_CR2 0x04u
#define I2C_DR 0x10u
#define I2C_SR1 0x14u
#define I2C_SR2 0x18u
#define I2C_CCR 0x1Cu
#define I2C_TRISE 0x20u
#define I2C_CR1_PE (1u << 0)
#define I2C_CR1_START (1u << 8)
#define I2C_CR1_STOP (1u << 9)
#define I2C_CR1_ACK (1u << 10)
#define I2C_CR1_SWRST (1u << 15)
#define I2C_SR1_SB (1u << 0)
#define I2C_SR1_ADDR (1u << 1)
#define I2C_SR1_BTF (1u << 2)
#define I2C_SR1_RXNE (1u << 6)
#define I2C_SR1_TXE (1u << 7)
#define I2C_SR1_AF (1u << 10)
#define I2C_SR2_BUSY (1u << 1)
#define I2C_CCR_F_S (1u << 15)

/* ---- interrupt numbers (NVIC lines) ---- */
#define STM32_IRQ_TIM2 28u
#define STM32_IRQ_TIM3 29u
#define STM32_IRQ_TIM4 30u
#define STM32_IRQ_USART1 37u
#define STM32_IRQ_USART2 38u
#define STM32_IRQ_TIM5 50u
#define STM32_IRQ_TIM6_DAC 54u
/* vectors after the core's 16 */
#define STM32_IRQ_COUNT 82u

/* ---- Cortex-M4 core (ARMv7-M ARM, not in the vendor SVD) ---- */
#define CORE_NVIC_ISER0 0xE000E100u
#define CORE_NVIC_IPR0 0xE000E400u
#define CORE_SCB_VTOR 0xE000ED08u
#define CORE_SCB_AIRCR 0xE000ED0Cu
#define CORE_SCB_AIRCR_RESET 0x05FA0004u /* VECTKEY | SYSRESETREQ */
#define CORE_SCB_SHPR3 0xE000ED20u
#define CORE_SHPR3_SYSTICK (*(volatile uint8_t *)(uintptr_t)(CORE_SCB_SHPR3 + 3u))
#define CORE_SYST_CSR 0xE000E010u
#define CORE_SYST_RVR 0xE000E014u
#define CORE_SYST_CVR 0xE000E018u
#define CORE_SYST_CSR_ENABLE (1u << 0)
#define CORE_SYST_CSR_TICKINT (1u << 1)
#define CORE_SYST_CSR_CLKSOURCE (1u << 2) /* the processor clock */

static inline void nvic_enable(uint32_t irq, uint8_t priority)
{
    /* 4 priority bits on the STM32F4: the high nibble of the byte */
    *(volatile uint8_t *)(uintptr_t)(CORE_NVIC_IPR0 + irq) = (uint8_t)(priority << 4);
    REG32(CORE_NVIC_ISER0 + 4u * (irq >> 5)) = 1u << (irq & 31u);
}

static inline void irq_disable(void) { __asm__ volatile("cpsid i" ::: "memory"); }
static inline void irq_enable(void) { __asm__ volatile("cpsie i" ::: "memory"); }
static inline void wait_for_interrupt(void) { __asm__ volatile("wfi"); }

static inline void system_reset(void)
{
    __asm__ volatile("dsb" ::: "memory");
    REG32(CORE_SCB_AIRCR) = CORE_SCB_AIRCR_RESET;
    __asm__ volatile("dsb" ::: "memory");
    for (;;) {
    }
}

#endif
