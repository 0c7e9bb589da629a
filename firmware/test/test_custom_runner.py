# `pio test` runner: googletest output parsed by PlatformIO's own googletest runner, but without
# the registry library that runner would add (google/googletest): the native build links the
# googletest installed on the system (Debian: libgtest-dev), so it works offline as well.
from platformio.test.runners.googletest import GoogletestTestRunner


class CustomTestRunner(GoogletestTestRunner):
    EXTRA_LIB_DEPS = None
