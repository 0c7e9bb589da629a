# The emulator for the firmware's end-to-end tests (tests/emulator): simavr and its headers for
# the robot harness, Debian's AVR toolchain and Arduino core for the harness's probe sketch.
# Test-only; the harness itself is compiled by the tests (make, into build/emulator).
if [ "$PURPOSE" = test ]; then
  apt_install simavr libsimavr-dev libelf-dev gcc-avr avr-libc arduino-core-avr socat \
    make gcc libc6-dev pkg-config
fi
