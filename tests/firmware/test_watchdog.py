"""The AVR watchdog resets a hung loop: the real Uno image, built with a loop that hangs 400 ms
after power-on (env uno_watchdog_test), runs in simavr; it must boot a second time, and that
banner must say the watchdog reset it."""
from __future__ import annotations

import re
import selectors
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from host.field.firmware_build import build_lock
from host.robot.protocol import crc8

ROOT = Path(__file__).resolve().parents[2]
PIO = ROOT / "tools" / "platformio" / "pio"
BANNER = re.compile(r"!BOOT ([^*\n]*)\*([0-9A-F]{2})")


@pytest.mark.slow
def test_watchdog_resets_a_hung_loop():
    missing = [p for p in ("avr-gcc", "simavr") if shutil.which(p) is None]
    if missing or not (ROOT / ".pio-core").is_dir():
        pytest.skip(f"{', '.join(missing) or 'PlatformIO stand-ins'} missing "
                    "(run tools/setup.sh test)")
    with build_lock():  # the repository's .pio/ takes one build at a time
        build = subprocess.run([str(PIO), "run", "-e", "uno_watchdog_test"], cwd=ROOT,
                               capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-4000:]
    elf = ROOT / ".pio" / "build" / "uno_watchdog_test" / "firmware.elf"
    # simavr's command line prints the UART on its stdout
    proc = subprocess.Popen(["simavr", "-m", "atmega328p", "-f", "16000000", str(elf)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    banners: list[str] = []
    text = b""
    try:
        deadline = time.monotonic() + 30
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        while len(banners) < 2 and time.monotonic() < deadline:
            if sel.select(timeout=0.5):
                chunk = proc.stdout.read1(4096)
                if not chunk:
                    break
                text += chunk
                found = BANNER.findall(text.decode("latin-1"))
                banners = [b for b, c in found if crc8(f"!BOOT {b}".encode()) == int(c, 16)]
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert len(banners) >= 2, f"no second boot: {text[-2000:]!r}"
    first, second = (dict(w.split("=", 1) for w in b.split()) for b in banners[:2])
    assert first["reset"] == "power"
    assert second["reset"] == "watchdog"
