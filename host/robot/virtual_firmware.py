"""A stand-in for the robot's firmware: the serial protocol of firmware/README.md spoken over
a pseudo-terminal, driving a simulated body instead of motors.

It serves `harvester robot --virtual` and the link's tests, which also inject the faults a
real cable shows: lost and garbled replies, noise, a reset, an unplugged port. The real
firmware, run in the simavr emulator, is tested against the same link in tests/robot.

What it shares with the firmware is read, not retyped: the commands, their arguments and ranges,
which are motions and which need the compass, the PARAMS keys from the command table
(firmware/protocol/commands.csv, host/robot/command_table.py), the speeds and limits from
board.h (host/robot/board.py). tests/robot/test_conformance.py runs the shared vectors,
sequences of commands, replies and events included, against it and against the real firmware.
"""

from __future__ import annotations

import math
import os
import re
import select
import tempfile
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import board
from .command_table import commands, params_keys
from .protocol import MAX_COMMAND_BYTES, NOT_PRINTABLE, PROTOCOL_VERSION, crc8, error_code, seal

DRIVE_CM_PER_S = float(board.value("ROBOT_SPEED_CM_PER_S"))
OBSTACLE_CM = float(board.value("OBSTACLE_CM"))
RANGE_MAX_CM = float(board.value("RANGE_MAX_CM"))
HEARTBEAT_DEFAULT_MS = int(board.value("HEARTBEAT_DEFAULT_MS"))
MOTOR_PWM_MAX = int(board.value("MOTOR_PWM_MAX"))
TURN_DEG_PER_S = 90.0  # the stand-in's own turning model (the firmware's is a controller)
_TAIL = re.compile(rb"\*([0-9A-Fa-f]{2})\Z")
_SEQ = re.compile(r"^[0-9]{1,5}$")


def _seq(text: str) -> int | None:
    """The firmware's rule (lib/protocol/frame.cpp): 1 to 5 digits, leading zeros allowed
    (`>007` is 7), at most 65535."""
    return int(text) if _SEQ.fullmatch(text) and int(text) <= 65535 else None


def wrap_deg(a: float) -> float:
    return a % 360.0


@dataclass
class Body:
    """The simulated robot: position in cm (x east, y north), compass heading in degrees
    (0 north, clockwise). range_fn(body) gives the ultrasonic reading (300 = nothing)."""
    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    range_fn: Callable[["Body"], float] | None = None
    left: int = 0
    right: int = 0
    # A real robot's wheels and compass are not perfect: it covers (1 + scale_error) of the
    # distance it reports, heading_bias degrees off the compass heading it holds.
    scale_error: float = 0.0
    heading_bias: float = 0.0
    farthest: float = 0.0  # the greatest distance from (0, 0) ever reached (the fence test)
    trail: deque = field(default_factory=lambda: deque(maxlen=20000))  # recent true positions

    @property
    def facing(self) -> float:
        """Where the chassis really points, compass degrees. `heading` is what its compass reads
        (the firmware's world); a body with a compass error faces elsewhere."""
        return self.heading

    def start_motion(self, command: str) -> None:
        """A motion begins (a body whose error differs from one drive to the next redraws it)."""

    def range_cm(self) -> float:
        return RANGE_MAX_CM if self.range_fn is None else max(2.0, min(RANGE_MAX_CM, self.range_fn(self)))

    def advance(self, cm: float) -> None:
        h = math.radians(self.heading + self.heading_bias)
        actual = cm * (1.0 + self.scale_error)
        self.x += actual * math.sin(h)
        self.y += actual * math.cos(h)
        self.farthest = max(self.farthest, math.hypot(self.x, self.y))
        self.trail.append((self.x, self.y))


@dataclass
class Motion:
    seq: int
    command: str
    started_ms: float
    target: float = 0.0  # ALIGN: heading; TURN: degrees left to turn; DRIVE: cm left; MOTORS/CAL: ms
    done_cm: float = 0.0


@dataclass
class Faults:
    """Faults to inject, each counted down as it is used."""
    drop_replies: int = 0  # replies never sent
    garble_replies: int = 0  # replies sent with a wrong checksum
    garble_commands: int = 0  # commands treated as if their bytes were corrupted on the wire
    noise_before_reply: bytes = b""  # bytes sent once before the next reply


class VirtualFirmware:
    """The protocol and the motions, stepped in simulated milliseconds."""

    def __init__(self, body: Body | None = None, params: dict | None = None, params_hash: str = "00000000",
                 protocol: int = PROTOCOL_VERSION, firmware: str = "0.1.0-virtual", magnetometer: str = "HMC5883L",
                 calibration: str = "ok"):
        """magnetometer "none" is a robot without a compass (ERR 9 for the commands that need one);
        calibration is what the banner and INFO say (ok, none, bad) until a CAL is done."""
        self.body = body or Body()
        self.params = params or {}
        self.params_hash = params_hash
        self.protocol = protocol
        self.firmware = firmware
        self.magnetometer = magnetometer
        self.calibration = calibration
        self.faults = Faults()
        self.now_ms = 0.0
        self.heartbeat_ms = HEARTBEAT_DEFAULT_MS
        self.last_frame_ms = 0.0
        self.motion: Motion | None = None
        self.last_error = 0
        self.frames_ok = 0
        self.log: list[str] = []  # every command line received, for tests

    # ------------------------------------------------------------------ boot and frames

    def boot(self, reason: str = "power") -> list[bytes]:
        self.motion = None
        self.body.left = self.body.right = 0
        self.heartbeat_ms = HEARTBEAT_DEFAULT_MS
        return [self._event(f"BOOT {self._identity()} reset={reason}")]

    def _identity(self) -> str:
        return (f"fw={self.firmware} proto={self.protocol} mag={self.magnetometer} cal={self.calibration} "
                f"hash={self.params_hash}")

    @property
    def has_compass(self) -> bool:
        return self.magnetometer != "none"

    def _event(self, text: str) -> bytes:
        return seal(b"!" + text.encode())

    def _reply(self, seq, text: str) -> bytes:
        out = seal(f"<{seq} {text}".encode())
        f = self.faults
        if f.noise_before_reply:
            out, f.noise_before_reply = f.noise_before_reply + out, b""
        if f.garble_replies:
            f.garble_replies -= 1
            out = out[:-3] + (b"00" if not out.endswith(b"00\n") else b"11") + b"\n"
        if f.drop_replies:
            f.drop_replies -= 1
            return b""
        return out

    def _err(self, seq, name: str) -> bytes:
        code = error_code(name)
        self.last_error = code
        return self._reply(seq, f"ERR {code} {name}")

    def handle_line(self, line: bytes) -> list[bytes]:
        """One line from the host (without its \\n) → the bytes to send back."""
        line = line.replace(b"\r", b"")
        if not line.startswith(b">"):
            return []
        if len(line) > MAX_COMMAND_BYTES:
            return [self._err("-", "LINE_TOO_LONG")]
        if NOT_PRINTABLE.search(line):
            return [self._err("-", "BAD_FRAME")]
        m = _TAIL.search(line)
        if not m:
            return [self._err("-", "BAD_FRAME")]
        body = line[:m.start()]
        if crc8(body) != int(m.group(1), 16) or self.faults.garble_commands:
            if self.faults.garble_commands:
                self.faults.garble_commands -= 1
            return [self._err("-", "BAD_CHECKSUM")]
        self.last_frame_ms = self.now_ms  # any checksummed frame feeds the heartbeat
        self.frames_ok += 1
        words = body[1:].decode().split()
        seq = _seq(words[0]) if words else None
        if seq is None:
            return [self._err("-", "BAD_SEQ")]
        self.log.append(" ".join(words[1:]))
        command = commands().get(words[1]) if len(words) > 1 else None
        handler = getattr(self, "_cmd_" + command.name, None) if command else None
        if handler is None:
            return [self._err(seq, "UNKNOWN_COMMAND")]
        # The firmware's order: arguments, the compass, a motion already running.
        values, error = command.parse_args(words[2:])
        if not error and command.compass and not self.has_compass:
            error = "NO_COMPASS"
        if not error and command.motion and self.motion is not None:
            error = "BUSY"
        if error:
            return [self._err(seq, error)]
        if command.motion:
            self.motion = Motion(seq, command.name, self.now_ms)
            self.last_frame_ms = self.now_ms
        return handler(seq, values)

    # ------------------------------------------------------------------ commands
    # One handler per command of the table, called with its checked arguments; a motion's
    # handler finds self.motion already started.

    def _cmd_PING(self, seq, args):
        return [self._reply(seq, "OK")]

    def _cmd_INFO(self, seq, args):
        return [self._reply(seq, f"OK {self._identity()}")]

    def _cmd_STATUS(self, seq, args):
        state = self.motion.command if self.motion else "IDLE"
        return [self._reply(seq, f"OK state={state} uptime={int(self.now_ms)} err={self.last_error} "
                                 f"hb={self.heartbeat_ms} left={self.body.left} right={self.body.right}")]

    def _cmd_HEADING(self, seq, args):
        return [self._reply(seq, f"OK {self._heading_text()}")]

    def _cmd_MAG(self, seq, args):
        h = math.radians(self.body.heading)
        return [self._reply(seq, f"OK x={int(400 * math.cos(h))} y={int(400 * math.sin(h))} z=-300")]

    def _cmd_RANGE(self, seq, args):
        return [self._reply(seq, f"OK {int(round(self.body.range_cm()))}")]

    def _cmd_PARAMS(self, seq, args):
        text = " ".join(f"{k}={float(self.params.get(k, 0.0)):.6e}" for k in params_keys())
        return [self._reply(seq, f'OK {text} hash={self.params_hash} format=1 distribution="virtual" robots=1 '
                                 f'error="none" information="on" fitness=0.000000e+00 seed=0')]

    def _cmd_HB(self, seq, args):
        self.heartbeat_ms = int(args[0])
        return [self._reply(seq, f"OK {self.heartbeat_ms}")]

    def _start_towards(self, seq, args):
        """ALIGN (heading), TURN (degrees), DRIVE (cm), CAL (ms): the argument is the target."""
        self.motion.target = args[0]
        self.body.start_motion(self.motion.command)
        return [self._reply(seq, "OK")]

    _cmd_ALIGN = _cmd_TURN = _cmd_DRIVE = _cmd_CAL = _start_towards

    def _cmd_MOTORS(self, seq, args):
        self.motion.target = args[2]
        self.body.left, self.body.right = int(args[0]), int(args[1])
        self.body.start_motion(self.motion.command)
        return [self._reply(seq, "OK")]

    def _cmd_STOP(self, seq, args):
        out = [self._reply(seq, "OK")]
        if self.motion is not None:
            out.append(self._end("STOPPED", "reason=stop"))
        return out

    def _heading_text(self) -> str:
        """One decimal in [0, 360): 359.96 reads 0.0, as on the firmware."""
        text = f"{wrap_deg(self.body.heading):.1f}"
        return "0.0" if text == "360.0" else text

    # ------------------------------------------------------------------ motion

    def _end(self, kind: str, extra: str = "") -> bytes:
        """The motion's closing event, with the fields of the command table (commands.csv)."""
        m = self.motion
        self.motion = None
        self.body.left = self.body.right = 0
        heading = [f"heading={self._heading_text()}"] if self.has_compass else []
        cal = ["ox=0", "oy=0", "sx=800", "sy=800"] if kind == "DONE" else []  # offsets only once done
        if m.command == "CAL" and kind == "DONE":
            self.calibration = "ok"
        fields = {"ALIGN": heading, "TURN": heading, "MOTORS": [], "CAL": cal,
                  "DRIVE": [f"cm={m.done_cm:.1f}"] + (heading if kind == "DONE" else [])}[m.command]
        if kind == "STOPPED" and m.command == "DRIVE":
            fields = fields + extra.split()[1:] + heading  # cm, range (an obstacle), heading
            extra = extra.split()[0]
        words = [kind, str(m.seq), m.command] + ([extra] if extra else []) + fields
        words.append(f"ms={int(self.now_ms - m.started_ms)}")
        return self._event(" ".join(words))

    def step(self, dt_ms: float, wall_since_frame_ms: float | None = None) -> list[bytes]:
        """Advances simulated time; returns any events. The heartbeat is judged on
        wall_since_frame_ms when given (a virtual robot may run faster than real time)."""
        self.now_ms += dt_ms
        m = self.motion
        if m is None:
            return []
        quiet = wall_since_frame_ms if wall_since_frame_ms is not None else self.now_ms - self.last_frame_ms
        if quiet > self.heartbeat_ms:
            return [self._end("STOPPED", "reason=heartbeat")]
        if m.command in ("ALIGN", "TURN"):
            if m.command == "ALIGN":
                err = (m.target - self.body.heading + 180.0) % 360.0 - 180.0
            else:
                err = m.target
            turn = math.copysign(min(abs(err), TURN_DEG_PER_S * dt_ms / 1000.0), err)
            self.body.heading = wrap_deg(self.body.heading + turn)
            if m.command == "TURN":
                m.target -= turn
            if abs(err - turn) < 0.05:
                return [self._end("DONE")]
        elif m.command == "DRIVE":
            if self.body.range_cm() < OBSTACLE_CM:
                return [self._end("STOPPED", f"reason=obstacle range={int(self.body.range_cm())}")]
            step = min(m.target - m.done_cm, DRIVE_CM_PER_S * dt_ms / 1000.0)
            self.body.advance(step)
            m.done_cm += step
            if m.done_cm >= m.target - 1e-9:
                return [self._end("DONE")]
        elif m.command == "MOTORS":
            # Both sides alike: straight at the PWM's share of full speed (backwards when negative);
            # the stand-in models no differential arc (the app turns with TURN and ALIGN).
            if self.body.left == self.body.right and self.body.left:
                elapsed = min(dt_ms, m.target - (self.now_ms - dt_ms - m.started_ms))
                self.body.advance(DRIVE_CM_PER_S * self.body.left / MOTOR_PWM_MAX * max(0.0, elapsed) / 1000.0)
            if self.now_ms - m.started_ms >= m.target:
                self.body.left = self.body.right = 0
                return [self._end("DONE")]
        elif self.now_ms - m.started_ms >= m.target:  # CAL
            return [self._end("DONE")]
        return []


class PtyPort:
    """Serves a VirtualFirmware on a pseudo-terminal. `path` is a stable symlink to the pty, like
    /dev/serial/by-id/…, so an unplug and replug can hand the host a new pty at the same name.

    time_scale > 1 runs the body's motions faster than real time (the heartbeat stays in real time).
    """

    def __init__(self, firmware: VirtualFirmware, time_scale: float = 1.0, path: Path | None = None,
                 boot_on_open: bool = True):
        self.firmware = firmware
        self.time_scale = time_scale
        self._dir = None
        if path is None:
            self._dir = tempfile.TemporaryDirectory(prefix="harvester-vport-")
            path = Path(self._dir.name) / "ttyVIRTUAL0"
        self.path = Path(path)
        self._lock = threading.RLock()
        self._master = self._slave = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._boot_on_open = boot_on_open
        self._offline_until = None  # during a reboot: when the firmware comes up

    def start(self) -> "PtyPort":
        self._plug(boot=self._boot_on_open)
        self._thread = threading.Thread(target=self._serve, name="virtual-firmware", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)
        self._unplug()
        if self._dir:
            self._dir.cleanup()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def _plug(self, boot: bool) -> None:
        with self._lock:
            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no newline translation: a plain byte pipe like USB serial
            tty.setraw(master)
            self._master, self._slave = master, slave
            tmp = self.path.with_name(self.path.name + ".new")
            if tmp.exists() or tmp.is_symlink():
                tmp.unlink()
            tmp.symlink_to(os.ttyname(slave))
            os.replace(tmp, self.path)
            self._buf = bytearray()
            self._last_frame_wall = time.monotonic()
            if boot:
                self._send(self.firmware.boot())

    def _unplug(self) -> None:
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self._master = self._slave = None
            if self.path.is_symlink():
                self.path.unlink()

    def unplug(self) -> None:
        """The cable is pulled: the port vanishes and the board loses power (motors off)."""
        with self._lock:
            self._unplug()
            self.firmware.motion = None
            self.firmware.body.left = self.firmware.body.right = 0

    def replug(self) -> None:
        """The cable is back: a new port at the same path, and the board boots."""
        self._plug(boot=True)

    def reset(self, reason: str = "external") -> None:
        """The board resets (as when the port is opened): the banner, all motion gone."""
        with self._lock:
            self._send(self.firmware.boot(reason))

    def reboot(self, delay_s: float, noise: bytes = b"") -> None:
        """A reset as opening an Uno's port causes: for delay_s the bootloader runs (what the
        host sends is lost, noise may come out), then the firmware boots and sends its banner."""
        with self._lock:
            self.firmware.motion = None
            self.firmware.body.left = self.firmware.body.right = 0
            self._send([noise])
            self._offline_until = time.monotonic() + delay_s

    def inject(self, data: bytes) -> None:
        """Raw bytes on the wire towards the host (noise)."""
        with self._lock:
            self._send([data])

    def _send(self, chunks) -> None:
        data = b"".join(chunks)
        if data and self._master is not None:
            try:
                os.write(self._master, data)
            except OSError:
                pass

    def _serve(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            master = self._master
            if master is None:
                time.sleep(0.005)
                last = time.monotonic()
                continue
            try:
                # Poll fast while a motion runs (its end is due), gently when idle.
                ready, _, _ = select.select([master], [], [], 0.001 if self.firmware.motion else 0.005)
                data = os.read(master, 4096) if ready else b""
            except OSError:
                data = b""
                time.sleep(0.005)
            with self._lock:
                if self._master is None:
                    continue
                if self._offline_until is not None:
                    if time.monotonic() < self._offline_until:
                        continue  # the bootloader: bytes from the host are lost
                    self._offline_until = None
                    self._buf = bytearray()
                    self._send(self.firmware.boot("external"))
                    continue
                self._buf.extend(data)
                while b"\n" in self._buf:
                    nl = self._buf.index(b"\n")
                    line = bytes(self._buf[:nl])
                    del self._buf[:nl + 1]
                    before = self.firmware.frames_ok
                    out = self.firmware.handle_line(line)
                    if self.firmware.frames_ok != before:
                        self._last_frame_wall = time.monotonic()
                    self._send(out)
                now = time.monotonic()
                dt = (now - last) * 1000.0
                last = now
                quiet = (now - self._last_frame_wall) * 1000.0
                self._send(self.firmware.step(dt * self.time_scale, wall_since_frame_ms=quiet))
