"""Builds and runs the simavr robot harness (harness/robot_sim.c) for the end-to-end tests.

`RobotSim` starts the harness on a firmware ELF in its own process group, opens the firmware's
serial port (a raw pseudo-terminal) with pyserial and talks to the harness's control channel
(its stdin/stdout, one JSON reply per command).  `close()` always ends the process group; it is
also registered with `atexit`, and the harness itself exits when its stdin closes or its parent
dies, so no simulator is left spinning when a test fails or pytest is killed.
"""
from __future__ import annotations

import atexit
import json
import os
import queue
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from harvester_common.errors import UserError
from host.field import firmware_build

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BUILD = firmware_build.BUILD
BAUD = 115200


def _toolchain_missing(*programs: str) -> str | None:
    missing = [p for p in programs if shutil.which(p) is None]
    if missing:
        return f"{', '.join(missing)} not installed (run tools/setup.sh test)"
    if subprocess.run(["pkg-config", "--exists", "simavr"]).returncode != 0:
        return "libsimavr-dev not installed (run tools/setup.sh test)"
    return None


def _make(directory: Path, *args: str) -> None:
    with firmware_build.build_lock():  # two test processes never build into build/ at once
        proc = subprocess.run(["make", "-s", "-C", str(directory), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"make in {directory} failed:\n{proc.stdout}\n{proc.stderr}")


def build_harness() -> Path:
    """Compiles robot_sim (make decides whether anything changed) and returns its path."""
    reason = _toolchain_missing("make", "cc", "pkg-config")
    if reason:
        pytest.skip(reason)
    _make(HERE / "harness", f"OUT={BUILD}")
    return BUILD / "robot_sim"


def build_probe() -> Path:
    """Compiles the probe sketch with Debian's avr-gcc and Arduino core."""
    reason = _toolchain_missing("make", "avr-gcc", "pkg-config")
    if reason:
        pytest.skip(reason)
    if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir():
        pytest.skip("arduino-core-avr not installed (run tools/setup.sh test)")
    _make(HERE / "probe", f"BUILD={BUILD / 'probe'}")
    return BUILD / "probe" / "probe.elf"


def build_firmware() -> Path:
    """The robot firmware's Uno image, built with the project's PlatformIO set-up
    (`tools/platformio/pio run -e uno`) only when its sources changed since the last build, by
    whichever process came first (host/field/firmware_build.py); HARVESTER_FIRMWARE_ELF names a
    prebuilt one."""
    if not os.environ.get("HARVESTER_FIRMWARE_ELF") and not firmware_build.PIO.exists():
        pytest.skip("tools/platformio/pio not found")
    try:
        return firmware_build.firmware_elf()
    except UserError as exc:
        raise RuntimeError(str(exc)) from None


class HarnessError(RuntimeError):
    pass


_live: set["RobotSim"] = set()


@atexit.register
def _close_all() -> None:
    for sim in list(_live):
        sim.close()


class RobotSim:
    """One simulated robot: the firmware in simavr plus the robot model around it."""

    def __init__(self, harness: Path, elf: Path, *, mag: str = "hmc",
                 offset: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
                 wall: float | None = None, speed: float = 0.0, hold: bool = False,
                 open_serial: bool = True, extra: tuple[str, ...] = (),
                 log: Path | None = None):
        args = [str(harness), "--mag", mag, "--offset", f"{offset[0]},{offset[1]}",
                "--heading", str(heading), "--speed", str(speed), *extra]
        if hold:
            args.append("--hold")
        if wall is not None:
            args += ["--wall", str(wall)]
        self.log_path = log
        self._log = open(log, "wb") if log else subprocess.DEVNULL
        self.proc = subprocess.Popen(args + [str(elf)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._log,
                                     start_new_session=True)
        _live.add(self)
        self.serial = None
        self._rx = b""
        self._replies: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        try:
            hello = self._reply(timeout=20)
            self.pty = hello["pty"]
            if open_serial:   # False: another client (the host app) opens the port itself
                import serial  # pyserial, from the project's host extra
                self.serial = serial.Serial(self.pty, BAUD, timeout=0.02)
        except BaseException:
            self.close()
            raise

    # ---- control channel
    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._replies.put(line)
        self._replies.put(b"")

    def _reply(self, timeout: float) -> dict:
        try:
            line = self._replies.get(timeout=timeout)
        except queue.Empty:
            raise HarnessError(f"harness gave no reply within {timeout} s") from None
        if not line:
            raise HarnessError(f"harness exited (code {self.proc.poll()}); see {self.log_path}")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise HarnessError(reply.get("error", "harness refused a command"))
        return reply

    def command(self, line: str, timeout: float = 30.0) -> dict:
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()
        return self._reply(timeout)

    def state(self) -> dict:
        return self.command("state")

    def wait(self, sim_seconds: float) -> dict:
        """Lets the simulated clock advance; returns the state at the end."""
        return self.command(f"wait {sim_seconds}", timeout=60 + 5 * sim_seconds)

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
    def write_line(self, text: str | bytes) -> None:
        data = text.encode() if isinstance(text, str) else text
        self.serial.write(data + b"\n")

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
        if self not in _live:
            return
        _live.discard(self)
        if self.serial is not None:
            try:
                self.serial.close()
            except OSError:
                pass
        try:
            if self.proc.poll() is None:
                try:
                    self.proc.stdin.write(b"quit\n")
                    self.proc.stdin.close()
                except (BrokenPipeError, OSError, ValueError):
                    pass
                try:
                    self.proc.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    pass
        finally:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                if self.proc.poll() is not None:
                    break
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    continue
            if self._log is not subprocess.DEVNULL:
                self._log.close()

    def __enter__(self) -> "RobotSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
