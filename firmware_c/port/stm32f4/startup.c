/* Vector table and reset handler of an STM32F405/407 (both ports): copies .data from flash,
 * zeroes .bss, then calls main(). Every handler a port does not define is a weak alias of
 * default_handler, which stops there (a debugger shows where). */
#include <stdint.h>

#include "stm32f4.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void reset_handler(void);
void default_handler(void);

void default_handler(void)
{
    for (;;) {
    }
}

#define WEAK_HANDLER(name) void name(void) __attribute__((weak, alias("default_handler")))
WEAK_HANDLER(nmi_handler);
WEAK_HANDLER(hardfault_handler);
WEAK_HANDLER(memmanage_handler);
WEAK_HANDLER(busfault_handler);
WEAK_HANDLER(usagefault_handler);
WEAK_HANDLER(svc_handler);
WEAK_HANDLER(pendsv_handler);
WEAK_HANDLER(systick_handler);
WEAK_HANDLER(tim2_irq_handler);
WEAK_HANDLER(tim3_irq_handler);
WEAK_HANDLER(tim4_irq_handler);
WEAK_HANDLER(tim5_irq_handler);
WEAK_HANDLER(tim6_dac_irq_handler);
WEAK_HANDLER(usart1_irq_handler);
WEAK_HANDLER(usart2_irq_handler);

typedef void (*handler_t)(void);

/* the stack pointer, then the 15 core exceptions and the STM32F40x's 82 interrupts */
typedef struct {
    uint32_t *initial_sp;
    handler_t core[15];
    handler_t irq[STM32_IRQ_COUNT];
} vector_table_t;

__attribute__((section(".isr_vector"), used)) const vector_table_t vector_table = {
    &_estack,
    {reset_handler, nmi_handler, hardfault_handler, memmanage_handler, busfault_handler,
     usagefault_handler, 0, 0, 0, 0, svc_handler, default_handler, 0, pendsv_handler,
     systick_handler},
    {
        [STM32_IRQ_TIM2] = tim2_irq_handler,
        [STM32_IRQ_TIM3] = tim3_irq_handler,
        [STM32_IRQ_TIM4] = tim4_irq_handler,
        [STM32_IRQ_USART1] = usart1_irq_handler,
        [STM32_IRQ_USART2] = usart2_irq_handler,
        [STM32_IRQ_TIM5] = tim5_irq_handler,
        [STM32_IRQ_TIM6_DAC] = tim6_dac_irq_handler,
    },
};

void reset_handler(void)
{
    const uint32_t *src = &_sidata;
    uint32_t *dst;
    for (dst = &_sdata; dst < &_edata; dst++) {
        *dst = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; dst++) {
        *dst = 0u;
    }
    REG32(CORE_SCB_VTOR) = (uint32_t)(uintptr_t)&vector_table;
    (void)main();
    for (;;) {
    }
}
