# servolab reference firmware. Targets:
#   make test   host unit tests of the core (gcc)
#   make host   build/servolab-device: the core over the emulated plant, on TCP or a pty
#   make avr    build/servolab-avr.{elf,hex} for the ATmega2560 (gcc-avr, avr-libc)
#   make sim    build/servolab-sim: the avr binary in simavr with a plant on its pins
#   make sim-speed  how fast simavr runs the avr build here (5 s free running, 5 s paced)
#   make flash  avrdude the hex to an Arduino Mega 2560 on $(PORT) (not run by the tests)
CC ?= gcc
AVR_CC = avr-gcc
AVR_OBJCOPY = avr-objcopy
AVR_SIZE = avr-size
MCU = atmega2560
F_CPU = 16000000UL
PORT ?= /dev/ttyACM0
BUILD = build
CSTD = -std=c99 -Wall -Wextra -Werror -pedantic
# no fused multiply-add: the host plant matches the Python emulator's doubles
HOST_CFLAGS = $(CSTD) -O2 -ffp-contract=off
AVR_CFLAGS = $(CSTD) -Os -mmcu=$(MCU) -DF_CPU=$(F_CPU) -ffunction-sections -fdata-sections
AVR_LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections
CORE = core/sl_cobs.c core/sl_crc.c core/sl_device.c
CORE_H = core/sl_cobs.h core/sl_crc.h core/sl_device.h core/sl_board.h
# ATmega2560: 256 KiB flash (8 KiB boot section on an Arduino), 8 KiB SRAM
FLASH_BYTES = 262144
RAM_BYTES = 8192

.PHONY: all test host avr sim sim-speed flash clean
all: test host

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/test_core: test/test_core.c $(CORE) $(CORE_H) | $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ test/test_core.c $(CORE)

test: $(BUILD)/test_core
	./$(BUILD)/test_core

host: $(BUILD)/servolab-device
$(BUILD)/servolab-device: host/main.c host/plant.c host/plant.h $(CORE) $(CORE_H) | $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ host/main.c host/plant.c $(CORE) -lm

avr: $(BUILD)/servolab-avr.hex
	@$(AVR_SIZE) -A $(BUILD)/servolab-avr.elf | awk -v fl=$(FLASH_BYTES) -v ram=$(RAM_BYTES) '\
	  $$1==".text"||$$1==".data" {flash+=$$2} $$1==".data"||$$1==".bss"||$$1==".noinit" {r+=$$2} \
	  END {printf "servolab-avr (%s): flash %d of %d bytes (%.1f%%), RAM %d of %d bytes (%.1f%%) static, stack not included\n", \
	  "$(MCU)", flash, fl, 100*flash/fl, r, ram, 100*r/ram}'
$(BUILD)/servolab-avr.elf: avr/board_avr.c avr/board_avr.h core/sl_loop.c $(CORE) $(CORE_H) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(CFLAGS_EXTRA) $(AVR_LDFLAGS) -o $@ avr/board_avr.c core/sl_loop.c $(CORE)
$(BUILD)/servolab-avr.hex: $(BUILD)/servolab-avr.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

sim: $(BUILD)/servolab-sim $(BUILD)/servolab-avr.hex
$(BUILD)/servolab-sim: sim/harness.c host/plant.c host/plant.h | $(BUILD)
	$(CC) -std=gnu99 -Wall -O2 -ffp-contract=off -I/usr/include/simavr -o $@ sim/harness.c host/plant.c \
	  -lsimavrparts -lsimavr -lpthread -lutil -lm

sim-speed: sim
	@for speed in 0 1; do ./$(BUILD)/servolab-sim --speed $$speed > /dev/null 2> $(BUILD)/sim-speed.txt & \
	  pid=$$!; sleep 5; kill -INT $$pid; wait $$pid; tail -1 $(BUILD)/sim-speed.txt; done

flash: $(BUILD)/servolab-avr.hex
	avrdude -p m2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
