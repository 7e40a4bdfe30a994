# The Nucleo side of the protocol (PROTOCOL.md): the codec and the control-cycle logic.
#   make test    build and run the host tests (shared vectors, logic, 1e6-frame fuzz)
#   make lib     the shared library the Nucleo emulator loads (fwfr-takeoff nucleo-emulator)
#   make arm     cross-compile for the Cortex-M4 (arm-none-eabi-gcc) and print the code size
CC ?= cc
CFLAGS = -std=c99 -O2 -Wall -Wextra -Werror -pedantic -Wconversion -Iinclude
ARM_FLAGS = -std=c99 -Os -Wall -Wextra -Werror -pedantic -Iinclude -mcpu=cortex-m4 -mthumb \
	-mfloat-abi=hard -mfpu=fpv4-sp-d16 -ffunction-sections -fdata-sections
SOURCES = src/fwfr_protocol.c src/fwfr_firmware.c
BUILD = build

test: $(BUILD)/test_firmware
	$(BUILD)/test_firmware test/vectors.txt 1000000

lib: $(BUILD)/libfwfr_firmware.so

arm: $(SOURCES)
	@mkdir -p $(BUILD)/arm
	arm-none-eabi-gcc $(ARM_FLAGS) -c src/fwfr_protocol.c -o $(BUILD)/arm/fwfr_protocol.o
	arm-none-eabi-gcc $(ARM_FLAGS) -c src/fwfr_firmware.c -o $(BUILD)/arm/fwfr_firmware.o
	arm-none-eabi-size $(BUILD)/arm/*.o

$(BUILD)/test_firmware: $(SOURCES) test/test_firmware.c include/*.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(SOURCES) test/test_firmware.c -o $@

$(BUILD)/libfwfr_firmware.so: $(SOURCES) include/*.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -shared -fPIC $(SOURCES) -o $@

clean:
	rm -rf $(BUILD)

.PHONY: test lib arm clean
