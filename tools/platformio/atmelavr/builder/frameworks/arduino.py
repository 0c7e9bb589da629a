# `framework = arduino` for the offline `atmelavr` stand-in: builds Debian's Arduino AVR core
# (package arduino-core-avr) and offers its bundled libraries (Wire, EEPROM, ...) to the LDF.
import os
from os.path import isdir, join

from SCons.Script import DefaultEnvironment

env = DefaultEnvironment()
board = env.BoardConfig()

CORE_ROOT = os.environ.get("HARVESTER_ARDUINO_AVR", "/usr/share/arduino/hardware/arduino/avr")
if not isdir(join(CORE_ROOT, "cores", "arduino")):
    raise SystemExit(f"Error: the Arduino AVR core is missing at {CORE_ROOT} "
                     "(apt-get install arduino-core-avr)")

core_dir = join(CORE_ROOT, "cores", board.get("build.core", "arduino"))
variant_dir = join(CORE_ROOT, "variants", board.get("build.variant", "standard"))

env.Append(
    CPPDEFINES=[("ARDUINO", 10807), "ARDUINO_ARCH_AVR"],
    CPPPATH=[core_dir, variant_dir],
    LIBSOURCE_DIRS=[join(CORE_ROOT, "libraries")],
)
env.Prepend(LIBS=[env.BuildLibrary(join("$BUILD_DIR", "FrameworkArduino"), core_dir)])
