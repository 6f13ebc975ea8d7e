/* The unicorn port's flat memory map (the STM32F405's): 1 MB flash at 0x08000000, 112 kB SRAM1
 * at 0x20000000 (data, bss, stack), the mailbox alone in the 16 kB SRAM2 at 0x2001C000. The
 * driver maps exactly these three regions: any other access is an emulator error (a board fault). */
ENTRY(Reset_Handler)
EXTERN(fwc_entry fwc_idle)

MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 112K
    MBOX (rw)  : ORIGIN = 0x2001C000, LENGTH = 16K
}

_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : {
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx .ARM.exidx.* .gnu.linkonce.armexidx.*) } > FLASH
    _sidata = LOADADDR(.data);
    .data : {
        . = ALIGN(4);
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH
    .bss (NOLOAD) : {
        . = ALIGN(4);
        _sbss = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM
    .mailbox (NOLOAD) : {
        fwc_mailbox_base = .;
        KEEP(*(.mailbox))
    } > MBOX
}
