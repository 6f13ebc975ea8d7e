# The firmware for an STM32F4DISCOVERY (STM32F407VG): `make` builds build/stm32f4discovery.elf;
# `make flash` writes it through the board's ST-LINK/V2 with openocd (or `make flash-stlink`
# with st-flash). Not verified on hardware: docs/firmware.md, "The real-board port".
PORT := stm32f4discovery
PORT_SOURCES := board.c
OPENOCD ?= openocd
STFLASH ?= st-flash
include ../stm32f4/rules.mk

.PHONY: flash flash-stlink
flash: $(ELF)
	$(OPENOCD) -f board/stm32f4discovery.cfg -c "program $(ELF) verify reset exit"

flash-stlink: $(BUILD)/$(PORT).bin
	$(STFLASH) --reset write $(BUILD)/$(PORT).bin 0x08000000
