# Shared build rules of the STM32F4 ports (included by each port's Makefile, which sets PORT,
# PORT_SOURCES and optionally PORT_CFLAGS). Output in $(BUILD)/ (default: build/ beside the
# port's Makefile; the tests pass a temporary folder).
CC := arm-none-eabi-gcc
SIZE := arm-none-eabi-size
OBJCOPY := arm-none-eabi-objcopy
HERE := $(dir $(lastword $(MAKEFILE_LIST)))
FW := $(HERE)../..
ROOT := $(FW)/..
BUILD ?= build
CFLAGS := -mcpu=cortex-m4 -mthumb -O2 -g -Wall -Wextra -Werror -std=c99 -pedantic \
	-ffunction-sections -fdata-sections -ffreestanding \
	-I$(FW) -I$(ROOT)/protocol/c -I$(HERE) -I. $(PORT_CFLAGS)
LDFLAGS := -mcpu=cortex-m4 -mthumb -nostartfiles --specs=nano.specs -Wl,--gc-sections \
	-T $(HERE)stm32f4.ld -Wl,-Map=$(BUILD)/$(PORT).map
SOURCES := $(PORT_SOURCES) $(HERE)startup.c $(FW)/firmware.c $(ROOT)/protocol/c/aecom_protocol.c
OBJECTS := $(addprefix $(BUILD)/,$(notdir $(SOURCES:.c=.o)))
ELF := $(BUILD)/$(PORT).elf

vpath %.c $(sort $(dir $(SOURCES)))

.PHONY: all size clean
all: $(ELF)

$(BUILD)/%.o: %.c | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(ELF): $(OBJECTS) $(HERE)stm32f4.ld
	$(CC) $(LDFLAGS) $(OBJECTS) -lgcc -o $@
	$(SIZE) $@

$(BUILD)/$(PORT).bin: $(ELF)
	$(OBJCOPY) -O binary $< $@

$(BUILD):
	mkdir -p $@

size: $(ELF)
	$(SIZE) -A $(ELF)

clean:
	rm -rf $(BUILD)
