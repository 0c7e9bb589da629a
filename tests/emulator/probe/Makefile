# Builds the probe sketch for the Uno with Debian's avr-gcc and Arduino core (no PlatformIO),
# so the robot harness can be tested on its own.  make BUILD=<dir>  ->  <dir>/probe.elf
CORE ?= /usr/share/arduino/hardware/arduino/avr
BUILD ?= build
MCU = -mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
INC = -I$(CORE)/cores/arduino -I$(CORE)/variants/standard -I$(CORE)/libraries/Wire/src \
      -I$(CORE)/libraries/Wire/src/utility
COMMON = -Os -g -ffunction-sections -fdata-sections -flto $(MCU) $(INC)
CFLAGS = $(COMMON) -std=gnu11 -fno-fat-lto-objects
# Debian's avr-gcc 5.4 <float.h> defines DECIMAL_DIG only for C; WString.cpp needs it.
CXXFLAGS = $(COMMON) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics \
           -DDECIMAL_DIG=__DECIMAL_DIG__
SRC_C = $(wildcard $(CORE)/cores/arduino/*.c) $(CORE)/libraries/Wire/src/utility/twi.c
SRC_S = $(CORE)/cores/arduino/wiring_pulse.S
SRC_CXX = $(wildcard $(CORE)/cores/arduino/*.cpp) $(CORE)/libraries/Wire/src/Wire.cpp
OBJ = $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(SRC_C) $(SRC_S) $(SRC_CXX))

$(BUILD)/probe.elf: $(BUILD)/probe.o $(BUILD)/core.a
	avr-gcc -Os -flto -fuse-linker-plugin -Wl,--gc-sections -mmcu=atmega328p -o $@.$$$$.tmp $^ -lm \
		&& mv -f $@.$$$$.tmp $@

$(BUILD)/probe.o: probe.cpp
	@mkdir -p $(dir $@)
	avr-g++ -c $(CXXFLAGS) $< -o $@

$(BUILD)/core.a: $(OBJ)
	avr-gcc-ar rcs $@ $^

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(dir $@)
	avr-gcc -c $(CFLAGS) $< -o $@
$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(dir $@)
	avr-gcc -c -x assembler-with-cpp $(MCU) $(INC) $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(dir $@)
	avr-g++ -c $(CXXFLAGS) $< -o $@
