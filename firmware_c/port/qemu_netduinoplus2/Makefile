# The firmware for qemu's netduinoplus2 (STM32F405): `make` builds build/qemu_netduinoplus2.elf;
# `make run` boots it with the UART on a pty (qemu prints the pty's path).
PORT := qemu_netduinoplus2
PORT_SOURCES := board.c synthetic.c
QEMU ?= qemu-system-arm
include ../stm32f4/rules.mk

.PHONY: run
run: $(ELF)
	$(QEMU) -M netduinoplus2 -nographic -monitor none -serial pty -kernel $(ELF)
