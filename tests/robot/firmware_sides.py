"""The two sides of the serial protocol for the shared tests: the stand-in firmware
(host/robot/virtual_firmware.py) and the real firmware's Uno image in the simavr robot harness
(tests/emulator), each on simulated time; the shared vectors (firmware/protocol/vectors.txt),
sequences included; and the check of a line against the command table (commands.csv).

The emulator's fixtures (harness_bin, firmware_elf) are tests/emulator/conftest.py's, loaded as
they are: they skip when the toolchain or simavr is missing.
"""
from __future__ import annotations

import importlib.util
import re
import select
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from host.field.emulated import PTY_DELIVERY_S  # wall time a byte may take through the kernel's pty
from host.robot.command_table import Field, commands
from host.robot.protocol import Event, Reply, parse_line
from host.robot.virtual_firmware import VirtualFirmware
from vector_text import unescape  # noqa: F401 (the vectors' escapes; test_conformance takes it from here)

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "firmware" / "protocol" / "vectors.txt"
EMULATOR = ROOT / "tests" / "emulator"
STEP_MS = 10  # simulated time advances in steps of this much on both sides

if str(EMULATOR) not in sys.path:
    sys.path.insert(0, str(EMULATOR))
_spec = importlib.util.spec_from_file_location("emulator_fixtures", EMULATOR / "conftest.py")
emulator_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(emulator_fixtures)


def strategy_hash() -> str:
    """The hash of the committed strategy, which the firmware reports."""
    text = (ROOT / "firmware" / "include" / "cpfa_params.h").read_text()
    return re.search(r'#define CPFA_PARAMS_HASH "([0-9a-f]{8})"', text)[1]


# ---------------------------------------------------------------- the vectors

@dataclass(frozen=True)
class Step:
    lineno: int
    action: str  # send, expect, quiet
    args: tuple[str, ...]


def single_vectors(direction: str) -> list[tuple[int, bytes, list[str], bytes | None]]:
    """(line number, line, meaning words, exact reply or None) of one direction."""
    rows = []
    for n, line in enumerate(VECTORS.read_text().splitlines(), start=1):
        fields = line.split("\t")
        if line and not line.startswith("#") and fields[0] == direction:
            reply = unescape(fields[3]) if len(fields) > 3 else None
            rows.append((n, unescape(fields[1]), fields[2].split(), reply))
    return rows


def sequences() -> dict[str, list[Step]]:
    out: dict[str, list[Step]] = {}
    for n, line in enumerate(VECTORS.read_text().splitlines(), start=1):
        fields = line.split("\t")
        if line and not line.startswith("#") and fields[0] == "sequence":
            if len(fields) < 4 or fields[2] not in ("send", "expect", "quiet"):
                raise ValueError(f"vectors.txt:{n}: a sequence line is 'sequence NAME send|expect|quiet ARG'")
            out.setdefault(fields[1], []).append(Step(n, fields[2], tuple(fields[3:])))
    return out


# ---------------------------------------------------------------- the sides

class StandIn:
    """The stand-in firmware as the vectors' robot: an HMC5883L, no calibration, the committed
    strategy's hash, version 0.1.0, facing north, nothing in range."""
    name = "stand-in"

    def __init__(self):
        self.fresh()

    def fresh(self) -> bytes:
        self.firmware = VirtualFirmware(firmware="0.1.0", magnetometer="HMC5883L", calibration="none",
                                        params_hash=strategy_hash())
        self._out = bytearray()
        return b"".join(self.firmware.boot()).rstrip(b"\n")

    def send(self, data: bytes) -> None:
        *lines, _rest = data.split(b"\n")  # as PtyPort: a line is answered at its \n
        for line in lines:
            self._out += b"".join(self.firmware.handle_line(line))

    def advance(self, ms: float) -> None:
        for _ in range(max(1, round(ms / STEP_MS))):
            self._out += b"".join(self.firmware.step(STEP_MS))

    def take_lines(self) -> list[bytes]:
        *lines, rest = bytes(self._out).split(b"\n")
        self._out = bytearray(rest)
        return lines

    def close(self) -> None:
        pass


class Emulated:
    """The firmware's Uno image in the simavr harness, stepped (`--stepped`): its MCU runs only
    while a `wait` is pending, so simulated time is the test's."""
    name = "firmware"

    def __init__(self, harness: Path, elf: Path, log: Path):
        from robot_harness import RobotSim

        self.robot = RobotSim(harness, elf, extra=("--stepped",), log=log)
        self._rx = b""
        self._received = 0  # bytes read off the port, against the harness's tx_bytes
        self._booted = False

    def fresh(self) -> bytes:
        """A freshly booted robot facing north, its EEPROM calibration erased; the banner."""
        r = self.robot
        r.set_pose(0, 0, 0)
        r.set_wall(None)
        if self._booted:
            r.eeprom(0, 0xFF)  # a wrong magic: "no calibration"
            r.reset()
        self._booted = True
        for _ in range(300):
            self.advance(STEP_MS)
            for line in self.take_lines():
                if line.startswith(b"!BOOT"):
                    r.set_pose(0, 0, 0)
                    return line
        raise AssertionError("the emulated firmware sent no !BOOT within 3 s")

    def send(self, data: bytes) -> None:
        self.robot.write(data)

    def advance(self, ms: float) -> None:
        sent = self.robot.wait(ms / 1000.0)["tx_bytes"]
        self._read(sent)

    def _read(self, sent: int = 0) -> None:
        """Takes what the port holds, waiting (wall time) for any of the `sent` bytes the
        firmware wrote in its waits that the kernel's pty has not handed over yet: a wait of
        a sleeping MCU can end before they come."""
        serial = self.robot.serial
        deadline = time.monotonic() + PTY_DELIVERY_S
        while True:
            if serial.in_waiting:
                data = serial.read(serial.in_waiting)
                self._rx += data
                self._received += len(data)
            elif self._received >= sent:
                return
            elif time.monotonic() >= deadline:
                raise AssertionError(f"the firmware wrote {sent} bytes in all and {self._received} "
                                     f"came off the port within {PTY_DELIVERY_S} s")
            else:
                select.select([serial.fileno()], [], [], 0.01)

    def take_lines(self) -> list[bytes]:
        self._read()
        *lines, self._rx = self._rx.split(b"\n")
        return [line.rstrip(b"\r") for line in lines]

    def close(self) -> None:
        self.robot.close()


# ---------------------------------------------------------------- checks

_WORD = re.compile(r'[^\s"=]+="[^"]*"|\S+')


def words_of(line: bytes) -> list[str]:
    """A frame's body split into words, a quoted value (`distribution="power law"`) kept whole."""
    body = line.rstrip(b"\r\n").rpartition(b"*")[0].decode("ascii")
    return _WORD.findall(body[1:])


def _matches_fields(words: list[str], fields: tuple[Field, ...]) -> str | None:
    """None if the words are these fields in order (optional ones may be left out), else why not."""
    i = 0
    for f in fields:
        word = words[i] if i < len(words) else None
        if f.key is None:
            if word is None or "=" in word:
                return f"a {f.kind} value expected, found {word!r}"
            value = word
        else:
            if word is None or not word.startswith(f.key + "="):
                if f.optional:
                    continue
                return f"field {f.key}= expected, found {word!r}"
            value = word.split("=", 1)[1]
            if f.kind == "QUOTED":
                if not (len(value) >= 2 and value[0] == value[-1] == '"'):
                    return f"field {f.key} should be quoted: {word!r}"
                value = value[1:-1]
        if not f.matches(value):
            return f"{word!r} is not a {f.kind}"
        i += 1
    if i < len(words):
        return f"words the table does not list: {words[i:]}"
    return None


def table_violation(line: bytes, sent: dict[int, str]) -> str | None:
    """Why a line from the robot disagrees with the command table, or None. `sent`: seq → the
    command sent with it (the replies to be checked)."""
    item = parse_line(line)
    words = words_of(line)
    table = commands()
    if isinstance(item, Reply):
        if not item.ok or item.seq not in sent:
            return None
        return _matches_fields(words[2:], table[sent[item.seq]].reply)
    if isinstance(item, Event) and item.name in ("DONE", "STOPPED"):
        command = table.get(item.command or "")
        if command is None or not command.motion:
            return f"an event of {item.command!r}, which is not a motion of the table"
        rest = words[3:]
        if item.name == "DONE":
            return _matches_fields(rest, command.done_fields)
        if not rest or not rest[0].startswith("reason="):
            return "a !STOPPED without reason= first"
        if rest[0][len("reason="):] not in command.stop_reasons:
            return f"{rest[0]} is not one of {command.name}'s stop reasons {command.stop_reasons}"
        return _matches_fields(rest[1:], command.stopped_fields)
    return None


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def pattern_mismatch(line: bytes, pattern: str) -> str | None:
    """None if the line's body is the pattern's words (KEY=* any value, KEY=LO..HI or LO..HI a
    number in that closed range), else why not."""
    if line[:1].decode("latin-1") != pattern[0]:
        return f"not a {pattern[0]!r} line"
    got, want = words_of(line), pattern[1:].split()
    if len(got) != len(want):
        return f"{len(got)} words where {len(want)} were expected"
    for g, w in zip(got, want):
        key_w, _, value_w = w.rpartition("=") if "=" in w else ("", "", w)
        key_g, _, value_g = g.rpartition("=") if "=" in g else ("", "", g)
        if key_w != key_g:
            return f"{g!r} where {w!r} was expected"
        if value_w == "*" or value_w == value_g:
            continue
        if ".." in value_w:
            lo, hi = map(float, value_w.split(".."))
            v = _number(value_g)
            if v is not None and lo <= v <= hi:
                continue
        return f"{g!r} where {w!r} was expected"
    return None


BUILD_LOGS = ROOT / "build" / "emulator" / "logs"
