/* The unicorn port's startup and entry stub (docs/firmware.md, "C port").
 *
 * Unicorn has no NVIC and no timers: the driver (sim_board/firmware_c.py) runs Reset_Handler once
 * until the PC reaches fwc_idle, then plays the tick interrupt by starting the CPU at fwc_entry
 * with r0 = a command, SP = the vector table's initial stack and LR = fwc_idle, until the PC is
 * back at fwc_idle. Everything the firmware reads or writes crosses the mailbox at FWC_MAILBOX
 * (linker script: SRAM2 at 0x2001C000). */
#include <stdint.h>

#include "hal_mailbox.h"

#define FWC_ENTRY_BOOT 1u
#define FWC_ENTRY_TICK 2u
#define FWC_ENTRY_SERVICE_UART 3u

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

void Reset_Handler(void);
void fwc_idle(void);
void fwc_entry(uint32_t command);

typedef struct {
    uint32_t *initial_sp;
    void (*reset)(void);
} vectors_t;

/* The two words a Cortex-M reads at power-on: the initial SP and the reset vector. */
__attribute__((section(".isr_vector"), used)) const vectors_t fwc_vectors = {&_estack, Reset_Handler};

/* Where every call returns: a real MCU would sleep here until the next interrupt. Out of line:
 * the driver stops when the PC reaches its address. */
__attribute__((noinline)) void fwc_idle(void)
{
    for (;;) {
    }
}

/* Copies .data from flash, zeroes .bss, then idles. */
void Reset_Handler(void)
{
    const uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; dst++) {
        *dst = 0u;
    }
    fwc_idle();
}

/* The tick interrupt (and the boot, and the UART's idle-line interrupt), as the driver calls it. */
void fwc_entry(uint32_t command)
{
    switch (command) {
    case FWC_ENTRY_BOOT:
        fwc_boot();
        break;
    case FWC_ENTRY_TICK:
        fwc_tick();
        break;
    case FWC_ENTRY_SERVICE_UART:
        fwc_service_uart();
        break;
    default:
        break;
    }
}
