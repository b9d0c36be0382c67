# The reference firmware: the board image (Arduino Mega 2560), the host build (firmware in
# the loop, the codec tool, the simavr harness) and the core's unit tests.
#
#   make            board image + host programs (what CI builds)
#   make board      build/mega2560/firmware.hex, with its flash and RAM use
#   make host       build/host/fw_host, fw_codec, mega_sim (mega_sim needs libsimavr-dev)
#   make test       the core's unit tests (cmocka), compiled for the host and run
#   make size       flash and RAM use against the budget (fails if over)
#   make flash      avrdude through the Mega's bootloader (PORT=/dev/ttyACM0)
#
# Toolchain: Debian's gcc-avr, avr-libc, binutils-avr; gcc, libcmocka-dev, libsimavr-dev.

BUILD   ?= build
CORE    := core/crc16.c core/slip.c core/protocol.c core/film.c core/servo.c \
           core/servo_table.c core/fw.c
HEADERS := $(wildcard core/*.h host/*.h)

# -- host ---------------------------------------------------------------------------------------
CC      ?= cc
HOST_CFLAGS := -std=c99 -O2 -g -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion \
               -Wno-sign-conversion
HOSTDIR := $(BUILD)/host
SIMAVR_CFLAGS := -I/usr/include/simavr
HAVE_SIMAVR := $(wildcard /usr/include/simavr/sim_avr.h)

HOST_PROGRAMS := $(HOSTDIR)/fw_host $(HOSTDIR)/fw_codec
ifneq ($(HAVE_SIMAVR),)
HOST_PROGRAMS += $(HOSTDIR)/mega_sim
endif

# -- board --------------------------------------------------------------------------------------
MCU     := atmega2560
F_CPU   := 16000000UL
AVR_CC  := avr-gcc
AVR_OBJCOPY := avr-objcopy
AVR_SIZE := avr-size
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -O2 -flto -g -Wall -Wextra -Werror \
              -ffunction-sections -fdata-sections -fshort-enums
AVR_LDFLAGS := -mmcu=$(MCU) -O2 -flto -Wl,--gc-sections
BOARDDIR := $(BUILD)/mega2560
# The budget (README): at most half of the flash the bootloader leaves (256 KiB - 8 KiB) and
# half of the 8 KiB of RAM for data, bss and the deepest stack simavr measured.
FLASH_BYTES := 253952
RAM_BYTES := 8192

PORT ?= /dev/ttyACM0

.PHONY: all board host test size flash clean

all: board host

host: $(HOST_PROGRAMS)

$(HOSTDIR):
	mkdir -p $@

$(HOSTDIR)/fw_host: host/fw_host.c host/hostio.c host/sim_film.c $(CORE) $(HEADERS) | $(HOSTDIR)
	$(CC) $(HOST_CFLAGS) -o $@ host/fw_host.c host/hostio.c host/sim_film.c $(CORE) -lm

$(HOSTDIR)/fw_codec: host/fw_codec.c $(CORE) $(HEADERS) | $(HOSTDIR)
	$(CC) $(HOST_CFLAGS) -o $@ host/fw_codec.c $(CORE)

$(HOSTDIR)/mega_sim: simavr/mega_sim.c host/hostio.c host/sim_film.c $(HEADERS) | $(HOSTDIR)
	$(CC) -std=gnu99 -O2 -g -Wall -Wextra -Werror $(SIMAVR_CFLAGS) -o $@ simavr/mega_sim.c \
	    host/hostio.c host/sim_film.c -lsimavr -lm

# -- unit tests ---------------------------------------------------------------------------------
TESTS := test_crc16 test_slip test_protocol test_film test_servo test_fw
TEST_BINS := $(addprefix $(HOSTDIR)/,$(TESTS))

$(HOSTDIR)/test_%: tests/test_%.c tests/helpers.h host/sim_film.c $(CORE) $(HEADERS) | $(HOSTDIR)
	$(CC) $(HOST_CFLAGS) -Wno-conversion -Wno-unused-function -o $@ $< host/sim_film.c $(CORE) -lcmocka -lm

test: $(TEST_BINS)
	@set -e; for t in $(TEST_BINS); do echo "== $$t"; $$t; done

# -- board image --------------------------------------------------------------------------------
$(BOARDDIR):
	mkdir -p $@

$(BOARDDIR)/firmware.elf: board/mega2560/main.c $(CORE) $(HEADERS) | $(BOARDDIR)
	$(AVR_CC) $(AVR_CFLAGS) -std=gnu99 $(AVR_LDFLAGS) -o $@ board/mega2560/main.c $(CORE)

$(BOARDDIR)/firmware.hex: $(BOARDDIR)/firmware.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

board: $(BOARDDIR)/firmware.hex
	@$(MAKE) --no-print-directory size

size: $(BOARDDIR)/firmware.elf
	@$(AVR_SIZE) -A $< | awk -v flash=$(FLASH_BYTES) -v ram=$(RAM_BYTES) ' \
	    $$1 == ".text" { text = $$2 } $$1 == ".data" { data = $$2 } \
	    $$1 == ".bss" { bss = $$2 } $$1 == ".noinit" { noinit = $$2 } \
	    END { f = text + data; r = data + bss + noinit; \
	          printf "firmware.elf: flash %d B (%.1f %% of %d), RAM %d B static (%.1f %% of %d)\n", \
	                 f, 100 * f / flash, flash, r, 100 * r / ram, ram; \
	          if (f > flash / 2 || r > ram / 2) { print "over the 50 % budget"; exit 1 } }'

flash: $(BOARDDIR)/firmware.hex
	avrdude -c wiring -p m2560 -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
