# Firmware: the AVR toolchain and Arduino core from Debian, googletest for the desktop tests,
# and PlatformIO's offline stand-ins in the project-local core directory (.pio-core/).
# Sourced by tools/setup.sh with PURPOSE, ROOT, VENV and apt_install.
if [ "$PURPOSE" = test ]; then
  apt_install gcc-avr avr-libc arduino-core-avr avrdude libgtest-dev g++
  "$ROOT/tools/platformio/register.sh"
fi
