"""Builds and runs the simavr robot harness (harness/robot_sim.c) for the end-to-end tests.

`RobotSim` starts the harness on a firmware ELF in its own process group, opens the firmware's
serial port (a raw pseudo-terminal) with pyserial and talks to the harness's control channel
(its stdin/stdout, one JSON reply per command) through the one client the virtual field uses too
(host/field/harness.py). `close()` always ends the process group; it is also registered with
`atexit`, and the harness itself exits when its stdin closes or its parent dies, so no simulator
is left spinning when a test fails or pytest is killed. The builds skip the test when the
toolchain is missing.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from host.field import harness as field_harness
from host.field.harness import BUILD, HarnessError, HarnessProcess  # noqa: F401 (HarnessError: the tests' name)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BAUD = 115200


def _toolchain_missing(*programs: str) -> str | None:
    missing = [p for p in programs if shutil.which(p) is None]
    if missing:
        return f"{', '.join(missing)} not installed (run tools/setup.sh test)"
    if subprocess.run(["pkg-config", "--exists", "simavr"]).returncode != 0:
        return "libsimavr-dev not installed (run tools/setup.sh test)"
    return None


def build_harness() -> Path:
    """Compiles robot_sim (make decides whether anything changed) and returns its path."""
    reason = _toolchain_missing("make", "cc", "pkg-config")
    if reason:
        pytest.skip(reason)
    return field_harness.build_harness()


def build_probe() -> Path:
    """Compiles the probe sketch with Debian's avr-gcc and Arduino core."""
    reason = _toolchain_missing("make", "avr-gcc", "pkg-config")
    if reason:
        pytest.skip(reason)
    if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir():
        pytest.skip("arduino-core-avr not installed (run tools/setup.sh test)")
    field_harness.make(HERE / "probe", f"BUILD={BUILD / 'probe'}")
    return BUILD / "probe" / "probe.elf"


def build_firmware() -> Path:
    """The robot firmware's Uno image, built with the project's PlatformIO set-up
    (`tools/platformio/pio run -e uno`); HARVESTER_FIRMWARE_ELF names a prebuilt one."""
    if not os.environ.get("HARVESTER_FIRMWARE_ELF") and not field_harness.PIO.exists():
        pytest.skip("tools/platformio/pio not found")
    return field_harness.build_firmware()


class RobotSim(HarnessProcess):
    """One simulated robot: the firmware in simavr plus the robot model around it, with the
    firmware's serial port opened (unless open_serial=False) and the harness's commands by name."""

    def __init__(self, harness: Path, elf: Path, *, mag: str = "hmc",
                 offset: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
                 wall: float | None = None, speed: float = 0.0, hold: bool = False,
                 open_serial: bool = True, extra: tuple[str, ...] = (),
                 log: Path | None = None):
        args = ["--mag", mag, "--offset", f"{offset[0]},{offset[1]}",
                "--heading", str(heading), "--speed", str(speed), *extra]
        if hold:
            args.append("--hold")
        if wall is not None:
            args += ["--wall", str(wall)]
        self.serial = None
        self._rx = b""
        self.written = 0  # bytes written through write(): a stepped wait first takes them all in
        super().__init__(harness, elf, tuple(args), log)
        try:
            if open_serial:   # False: another client (the host app) opens the port itself
                import serial  # pyserial, from the project's host extra
                self.serial = serial.Serial(self.pty, BAUD, timeout=0.02)
        except BaseException:
            self.close()
            raise

    # ---- control channel (send, reply and command are HarnessProcess')
    def state(self) -> dict:
        return self.command("state")

    def wait(self, sim_seconds: float) -> dict:
        """Lets the simulated clock advance; returns the state at the end. Every byte written
        through write() is on the firmware's wire first, however late the kernel's pty hands
        it to the harness."""
        return self.command(f"wait {sim_seconds} {self.written}", timeout=60 + 5 * sim_seconds)

    def go(self) -> None:
        """Releases an MCU started with hold=True from reset."""
        self.command("go")

    def set_wall(self, cm: float | None) -> None:
        self.command("wall none" if cm is None else f"wall {cm}")

    def set_heading(self, degrees: float) -> None:
        self.command(f"heading {degrees}")

    def set_pose(self, x: float, y: float, degrees: float) -> None:
        self.command(f"pose {x} {y} {degrees}")

    def set_offset(self, x_mg: float, y_mg: float) -> None:
        self.command(f"offset {x_mg} {y_mg}")

    def reset(self) -> None:
        """Presses the reset button (the harness counts it as external, not in `resets`)."""
        self.command("reset")

    def unplug_magnetometer(self, unplugged: bool = True) -> None:
        """The chip stops answering; plugged back in it starts from its power-on registers."""
        self.command("mag off" if unplugged else "mag on")

    def wedge_i2c_bus(self, stuck: bool = True) -> None:
        """No I2C transfer step completes while stuck (a slave holding the bus)."""
        self.command("twi stuck" if stuck else "twi ok")

    def eeprom(self, address: int, value: int | None = None) -> int:
        """Reads (or writes, then reads) one byte of the MCU's EEPROM."""
        suffix = "" if value is None else f" {value}"
        return self.command(f"eeprom {address}{suffix}")["value"]

    def log_tail(self, lines: int = 8) -> str:
        if not self.log_path or not self.log_path.exists():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def motor_events(self, since: int = 0) -> list[tuple[int, float, int, int]]:
        """Every change of the motor duties: (sequence, sim time, left, right)."""
        return [tuple(e) for e in self.command(f"events {since}")["events"]]

    def rx_line_times(self, since: int = 0) -> list[float]:
        """Simulated times at which host lines (their '\\n') reached the firmware's UART."""
        return self.command(f"rxlines {since}")["times"]

    # ---- serial port
    def write(self, data: bytes) -> None:
        self.written += self.serial.write(data)
        self.serial.flush()

    def write_line(self, text: str | bytes) -> None:
        data = text.encode() if isinstance(text, str) else text
        self.write(data + b"\n")

    def read_line(self, timeout: float = 10.0) -> str | None:
        """The next line from the firmware (without its line ending), or None on timeout."""
        end = time.monotonic() + timeout
        while b"\n" not in self._rx:
            if time.monotonic() >= end:
                return None           # a partial line stays buffered for the next call
            self._rx += self.serial.read(max(1, self.serial.in_waiting))
        line, self._rx = self._rx.split(b"\n", 1)
        return line.decode("latin-1").rstrip("\r")

    def ask(self, text: str, timeout: float = 10.0) -> str | None:
        self.write_line(text)
        return self.read_line(timeout)

    # ---- lifetime
    def close(self) -> None:
        if self.serial is not None:
            try:
                self.serial.close()
            except OSError:
                pass
            self.serial = None
        super().close()

    def __enter__(self) -> "RobotSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
