"""The simavr robot harness (tests/emulator/harness, robot_sim.c): building it and the firmware's
Uno image, and its client. One client for both users: the virtual field's emulated firmware
(host.field.emulated) and the emulator tests (tests/emulator/robot_harness.py).

A harness is one process: the unmodified firmware in simavr inside a model of the robot, its
serial port a pseudo-terminal, its control channel stdin/stdout (one command a line, one JSON
reply a line, `{"ok": true, …}` or `{"ok": false, "error": …}`; the first reply, unasked, names
the pty). A thread reads the replies, so every wait for one has a timeout. Each process runs in
its own process group; close() ends it (quit, then SIGTERM, then SIGKILL), and an atexit hook
closes any left open, so no simulator outlives its caller.
"""

from __future__ import annotations

import atexit
import json
import os
import queue
import signal
import subprocess
import threading
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.firmware import SOURCE_ROOT

from . import firmware_build

HARNESS_DIR = SOURCE_ROOT / "tests" / "emulator" / "harness"
BUILD = SOURCE_ROOT / "build" / "emulator"
PIO = SOURCE_ROOT / "tools" / "platformio" / "pio"
FIRMWARE_ELF = SOURCE_ROOT / ".pio" / "build" / "uno" / "firmware.elf"


class HarnessError(RuntimeError):
    """The harness or the firmware did not build, or the harness failed or refused a command."""

    def __init__(self, message: str, stdout: str = "", stderr: str = ""):
        super().__init__(message)
        self.stdout, self.stderr = stdout, stderr


def make(directory: Path, *args: str) -> None:
    """`make -s -C directory args…` (make decides whether anything changed), never two processes
    building into build/ at once."""
    with firmware_build.build_lock():
        proc = subprocess.run(["make", "-s", "-C", str(directory), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise HarnessError(f"make in {directory} failed:\n{proc.stdout}\n{proc.stderr}", proc.stdout, proc.stderr)


def build_harness() -> Path:
    """Compiles robot_sim into build/emulator and returns its path."""
    make(HARNESS_DIR, f"OUT={BUILD}")
    return BUILD / "robot_sim"


def build_firmware() -> Path:
    """The firmware's Uno image, built with the project's PlatformIO set-up (`tools/platformio/pio
    run -e uno`) only when its sources changed (host/field/firmware_build.py);
    HARVESTER_FIRMWARE_ELF names a prebuilt one instead."""
    try:
        return firmware_build.firmware_elf()
    except UserError as exc:
        raise HarnessError(str(exc), str(exc), "") from None


_live: set["HarnessProcess"] = set()


@atexit.register
def _close_all() -> None:
    for h in list(_live):
        h.close()


class HarnessProcess:
    """One robot_sim process on a firmware image: send() and reply(), or command() for both."""

    def __init__(self, harness: Path, elf: Path, args: tuple[str, ...] = (), log: Path | None = None,
                 hello_timeout: float = 20.0):
        self.log_path = log
        self._log = open(log, "wb") if log else subprocess.DEVNULL
        self.proc = subprocess.Popen([str(harness), *args, str(elf)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._log, start_new_session=True)
        _live.add(self)
        self._replies: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        try:
            self.pty: str = self.reply(hello_timeout)["pty"]
        except BaseException:
            self.close()
            raise

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._replies.put(line)
        self._replies.put(b"")

    def send(self, line: str) -> None:
        """A command, without waiting for its reply (several harnesses can then work at once)."""
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()

    def reply(self, timeout: float) -> dict:
        """The next reply; HarnessError if none comes within timeout, the harness exited, or it refused."""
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
        self.send(line)
        return self.reply(timeout)

    def close(self) -> None:
        if self not in _live:
            return
        _live.discard(self)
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
