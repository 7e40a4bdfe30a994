# The Nucleo side of the protocol (PROTOCOL.md): the codec, the control-cycle logic and
# the drives' frames, the board port, and their tests.
#   make test       build and run the host tests (shared vectors, logic, drives, 1e6-frame fuzz)
#   make lib        the shared library the Nucleo emulator loads (fwfr-takeoff nucleo-emulator)
#   make arm        the firmware of BOARD (default nucleo_f446re) for the Cortex-M4:
#                   build/arm/fwfr_$(BOARD).elf and .bin, with the flash and RAM they use
#   make qemu-test  the host tests bare-metal on a Cortex-M4F under qemu-system-arm
#                   (mps2-an386, semihosting; the fuzz at 200 000 frames)
#   make pil        the same board's image for the emulated STM32F4 of the firmware-in-
#                   the-loop runs (qemu-system-arm -M netduinoplus2; board.c's seams,
#                   pil/: the sensors and drives over USART3): build/pil/fwfr_$(BOARD)_pil.elf
#   make sanitize   the host tests and the fuzz (10⁶ frames) under AddressSanitizer and
#                   UndefinedBehaviorSanitizer: any finding stops them (exit 1)
#   make flash      write the .bin to the board over its ST-LINK (Debian's stlink-tools)
#   PC_BAUD=B       (arm, flash) the PC link at B bit/s instead of 230400
# Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm stlink-tools
CC ?= cc
CFLAGS = -std=c99 -O2 -Wall -Wextra -Werror -pedantic -Wconversion -Iinclude
BOARD ?= nucleo_f446re
ARM_CC = arm-none-eabi-gcc
CPU_FLAGS = -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
ARM_FLAGS = -std=c99 -Os -g -Wall -Wextra -Werror -pedantic -Wconversion -Iinclude \
	$(CPU_FLAGS) -ffunction-sections -fdata-sections
SOURCES = src/fwfr_protocol.c src/fwfr_firmware.c src/fwfr_drives.c
BOARD_SOURCES = $(wildcard boards/$(BOARD)/*.c)
BUILD = build
# the PC link's rate (bit/s): PROTOCOL.md's 230400, or another the board's clock makes
# within 2 % (`make arm PC_BAUD=921600`; a folder of its own, so that it is rebuilt)
PC_BAUD ?= 230400
ARM_DIR = $(BUILD)/arm$(if $(filter-out 230400,$(PC_BAUD)),-$(PC_BAUD))
IMAGE = $(ARM_DIR)/fwfr_$(BOARD)

test: $(BUILD)/test_firmware
	$(BUILD)/test_firmware test/vectors.txt 1000000

lib: $(BUILD)/libfwfr_firmware.so

arm: $(IMAGE).bin
	@arm-none-eabi-size $(IMAGE).elf
	@arm-none-eabi-size -A $(IMAGE).elf | awk \
	  '/^\.(isr_vector|text|ARM.exidx|data) / { flash += $$2 } /^\.(data|bss) / { ram += $$2 } \
	   END { printf "flash %d of 524288 bytes (%.1f %%), RAM %d of 131072 bytes (%.1f %%)\n", \
	         flash, 100 * flash / 524288, ram, 100 * ram / 131072 }'

$(IMAGE).elf: $(SOURCES) $(BOARD_SOURCES) boards/$(BOARD)/*.h boards/$(BOARD)/linker.ld include/*.h
	@mkdir -p $(ARM_DIR)
	$(ARM_CC) $(ARM_FLAGS) -DBOARD_PC_BAUD=$(PC_BAUD)u -Iboards/$(BOARD) -nostartfiles --specs=nano.specs \
	  --specs=nosys.specs -Wl,--gc-sections -Wl,-T,boards/$(BOARD)/linker.ld \
	  $(SOURCES) $(BOARD_SOURCES) -o $@

PIL_IMAGE = $(BUILD)/pil/fwfr_$(BOARD)_pil
pil: $(PIL_IMAGE).elf
	@arm-none-eabi-size $<

$(PIL_IMAGE).elf: $(SOURCES) $(BOARD_SOURCES) pil/*.c pil/*.h boards/$(BOARD)/*.h boards/$(BOARD)/linker.ld include/*.h
	@mkdir -p $(BUILD)/pil
	$(ARM_CC) $(ARM_FLAGS) -DFWFR_PIL -Iboards/$(BOARD) -Ipil -nostartfiles --specs=nano.specs \
	  --specs=nosys.specs -Wl,--gc-sections -Wl,-T,boards/$(BOARD)/linker.ld \
	  $(SOURCES) $(BOARD_SOURCES) pil/pil_link.c -o $@

$(IMAGE).bin: $(IMAGE).elf
	arm-none-eabi-objcopy -O binary $< $@

$(BUILD)/qemu/test_firmware.elf: $(SOURCES) test/test_firmware.c qemu/startup.c qemu/mps2_an386.ld include/*.h
	@mkdir -p $(BUILD)/qemu
	$(ARM_CC) $(ARM_FLAGS) -std=gnu99 -DFWFR_VECTORS='"test/vectors.txt"' -nostartfiles \
	  --specs=rdimon.specs -Wl,-T,qemu/mps2_an386.ld $(SOURCES) test/test_firmware.c \
	  qemu/startup.c -lrdimon -o $@

qemu-test: $(BUILD)/qemu/test_firmware.elf
	timeout 600 qemu-system-arm -M mps2-an386 -nographic -monitor none -serial none \
	  -semihosting-config enable=on,target=native -kernel $< | tee $(BUILD)/qemu/report.txt
	grep -q 'all passed' $(BUILD)/qemu/report.txt

flash: $(IMAGE).bin
	st-flash --reset write $< 0x08000000

$(BUILD)/test_firmware: $(SOURCES) test/test_firmware.c include/*.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(SOURCES) test/test_firmware.c -o $@

SANITIZE = -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g
sanitize: $(BUILD)/sanitize/test_firmware
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
	  $(BUILD)/sanitize/test_firmware test/vectors.txt 1000000

$(BUILD)/sanitize/test_firmware: $(SOURCES) test/test_firmware.c include/*.h
	@mkdir -p $(BUILD)/sanitize
	$(CC) $(CFLAGS) $(SANITIZE) $(SOURCES) test/test_firmware.c -o $@

$(BUILD)/libfwfr_firmware.so: $(SOURCES) include/*.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -shared -fPIC $(SOURCES) -o $@

clean:
	rm -rf $(BUILD)

.PHONY: test lib arm qemu-test pil sanitize flash clean
