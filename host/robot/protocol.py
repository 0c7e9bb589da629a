"""The firmware's serial protocol, version 1 (firmware/README.md), without any I/O.

Frames are ASCII lines ending in `*HH\\n`, HH the CRC-8/SMBUS of every byte before the `*`:
commands `>SEQ CMD ARGS`, replies `<SEQ OK VALUES` or `<SEQ ERR CODE NAME`, events `!NAME
FIELDS`. The error codes are read from the table the firmware's header is generated from,
firmware/protocol/error_codes.csv, and the commands from firmware/protocol/commands.csv
(host/robot/command_table.py), each by the reader the firmware's generators use
(harvester_common/firmware/), so the two sides cannot drift apart; the checksum is
harvester_common/firmware/crc8.py's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache

from harvester_common.firmware.crc8 import crc8, crc8_bitwise as _crc8_bitwise  # noqa: F401
from harvester_common.firmware.error_codes import ERROR_TABLE, read_error_codes  # noqa: F401 (ERROR_TABLE: re-exported)

from . import board
from .command_table import MAX_NUMBER_CHARS, NUMBER, motion_commands, read_fields as _fields

PROTOCOL_VERSION = 1  # the protocol this app speaks (the firmware's is in its banner)
MAX_COMMAND_BYTES = int(board.value("FRAME_MAX_LEN"))  # a framed line, before its \n
MAX_LINE_BYTES = 1024  # a line from the firmware (its longest, PARAMS, is about 300): more is noise
SEQ_MODULUS = 65536
MOTION_COMMANDS = motion_commands()

_TAIL = re.compile(rb"\*([0-9A-Fa-f]{2})\Z")
NOT_PRINTABLE = re.compile(rb"[^\x20-\x7e]")  # NUL, other controls, 8-bit: never in a frame

class FrameError(ValueError):
    """A line from the firmware that is not a valid frame (bad checksum, bad form)."""

def seal(body: bytes) -> bytes:
    """A frame's bytes: the body, `*`, its checksum in upper-case hex, `\\n`."""
    return body + b"*%02X\n" % crc8(body)

def format_arg(value) -> str:
    """Numbers as the firmware reads them: decimal, no exponent, at most 9 characters."""
    if isinstance(value, bool):
        raise ValueError("a command argument cannot be a bool")
    if isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        text = f"{value:.3f}".rstrip("0").rstrip(".")
        if text in ("-0", ""):
            text = "0"
    else:
        text = str(value)
    if not NUMBER.fullmatch(text) or len(text) > MAX_NUMBER_CHARS:
        raise ValueError(f"argument {value!r} is not a number the firmware reads (≤ 9 characters, no exponent)")
    return text

def encode_command(seq: int, command: str, *args) -> bytes:
    if not 0 <= seq < SEQ_MODULUS:
        raise ValueError(f"sequence number {seq} outside 0..{SEQ_MODULUS - 1}")
    if not command.isupper() or not command.isalpha():
        raise ValueError(f"command names are upper-case words, got {command!r}")
    body = " ".join([f">{seq}", command, *(format_arg(a) for a in args)]).encode("ascii")
    if len(body) + 3 > MAX_COMMAND_BYTES:
        raise ValueError(f"frame {body!r} would be longer than {MAX_COMMAND_BYTES} bytes")
    return seal(body)

def _split(text: str) -> list[str]:
    return text.split()

@dataclass(frozen=True)
class Reply:
    seq: int | None  # None when the firmware could not trust it ("-")
    ok: bool
    words: tuple[str, ...]  # after OK, or after ERR: (code, name)
    raw: str = ""

    @property
    def values(self) -> tuple[str, ...]:
        return self.words if self.ok else ()

    @property
    def fields(self) -> dict[str, str]:
        return _fields(list(self.words)) if self.ok else {}

    @property
    def error_code(self) -> int | None:
        return None if self.ok else int(self.words[0])

    @property
    def error_name(self) -> str | None:
        return None if self.ok else (self.words[1] if len(self.words) > 1 else error_name(int(self.words[0])))

@dataclass(frozen=True)
class Event:
    name: str
    words: tuple[str, ...]
    raw: str = ""
    fields: dict = field(default_factory=dict, compare=False)

    @property
    def seq(self) -> int | None:
        """DONE/STOPPED carry the motion command's SEQ first."""
        if self.name in ("DONE", "STOPPED") and self.words and self.words[0].isdigit() and len(self.words[0]) <= 5:
            return int(self.words[0])
        return None

    @property
    def command(self) -> str | None:
        return self.words[1] if self.name in ("DONE", "STOPPED") and len(self.words) > 1 else None

def parse_line(line: bytes) -> Reply | Event | None:
    """A line from the firmware (without or with its \\n/\\r): a Reply, an Event, or None for a
    line that is not framed (noise, bootloader bytes, an echo). Raises FrameError for a framed
    line whose checksum or form is wrong."""
    line = line.replace(b"\r", b"").rstrip(b"\n")
    if not line or line[:1] not in (b"<", b"!"):
        return None
    if len(line) > MAX_LINE_BYTES:
        raise FrameError(f"a line of {len(line)} bytes, longer than any frame ({MAX_LINE_BYTES}): {line[:40]!r}…")
    if NOT_PRINTABLE.search(line):
        raise FrameError(f"a control or non-ASCII byte in {line[:60]!r}")
    m = _TAIL.search(line)
    if not m:
        raise FrameError(f"no *HH checksum at the end of {line!r}")
    body = line[:m.start()]
    if crc8(body) != int(m.group(1), 16):
        raise FrameError(f"bad checksum in {line!r} (expected {crc8(body):02X})")
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        raise FrameError(f"non-ASCII bytes in {line!r}") from None
    words = _split(text[1:])
    raw = line.decode("ascii", "replace")
    if text[0] == "!":
        if not words:
            raise FrameError(f"an event without a name: {line!r}")
        return Event(words[0], tuple(words[1:]), raw, _fields(words[1:]))
    if len(words) < 2:
        raise FrameError(f"a reply needs a sequence number and OK/ERR: {line!r}")
    seq_text, status, rest = words[0], words[1], tuple(words[2:])
    if seq_text == "-":
        seq = None
    elif seq_text.isdigit() and len(seq_text) <= 5 and int(seq_text) < SEQ_MODULUS:
        seq = int(seq_text)
    else:
        raise FrameError(f"bad sequence number in {line!r}")
    if status == "OK":
        return Reply(seq, True, rest, raw)
    if status == "ERR" and rest and rest[0].isdigit() and len(rest[0]) <= 5:
        return Reply(seq, False, rest, raw)
    raise FrameError(f"a reply is OK or ERR CODE NAME: {line!r}")

@lru_cache(maxsize=1)
def error_codes() -> dict[int, tuple[str, str]]:
    """code → (NAME, meaning), from the firmware's table."""
    return {int(row["code"]): (row["name"], row["meaning"]) for row in read_error_codes()}

def error_name(code: int) -> str:
    try:
        return error_codes()[code][0]
    except (KeyError, OSError):
        return f"ERROR_{code}"

def error_meaning(code: int) -> str:
    try:
        return error_codes()[code][1]
    except (KeyError, OSError):
        return "unknown error code"

def error_code(name: str) -> int:
    for code, (n, _) in error_codes().items():
        if n == name:
            return code
    raise KeyError(name)
