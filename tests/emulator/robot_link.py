"""The host side of the firmware's serial protocol (firmware/README.md, protocol version 1), as
the end-to-end tests need it: frames with CRC-8/SMBUS, replies matched by sequence number,
events collected as they arrive, and a heartbeat kept while a motion runs.

Written from the protocol document on purpose, not shared with the firmware, so the tests catch
a firmware that drifts from what it documents. The checksum is the Python side's one CRC-8
(harvester_common/firmware/crc8.py), held to the standard's check value by tests/robot; the
firmware's is its own C.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

from harvester_common.firmware.crc8 import crc8
from robot_harness import RobotSim


def frame(body: str | bytes) -> bytes:
    """`>SEQ CMD ...` (or any bytes) with its `*HH` checksum and newline."""
    data = body.encode() if isinstance(body, str) else body
    return data + b"*%02X\n" % crc8(data)


_FRAME = re.compile(rb"^(?P<body>[<!].*)\*(?P<crc>[0-9A-Fa-f]{2})$")


class ProtocolViolation(AssertionError):
    """The firmware sent something its own protocol document does not allow."""


@dataclass
class Line:
    raw: str
    kind: str                     # "<" reply, "!" event
    words: list[str]
    seq: int | None = None        # replies: None for "-"

    @property
    def ok(self) -> bool:
        return self.kind == "<" and self.words[0] == "OK"

    @property
    def error_code(self) -> int | None:
        if self.kind == "<" and self.words[0] == "ERR":
            return int(self.words[1])
        return None

    @property
    def fields(self) -> dict[str, str]:
        return dict(w.split("=", 1) for w in self.words if "=" in w)

    @property
    def name(self) -> str:        # events: BOOT, DONE, STOPPED
        return self.words[0]

    @property
    def event_seq(self) -> int | None:
        return int(self.words[1]) if self.kind == "!" and len(self.words) > 1 and \
            self.words[1].isdigit() else None


def parse(raw: str) -> Line:
    match = _FRAME.match(raw.encode("latin-1"))
    if not match:
        raise ProtocolViolation(f"not a frame: {raw!r}")
    body = match["body"]
    if crc8(body) != int(match["crc"], 16):
        raise ProtocolViolation(f"bad checksum from the firmware: {raw!r}")
    text = body.decode("ascii")
    kind, rest = text[0], text[1:]
    words = rest.split()
    if kind == "<":
        seq_word, words = words[0], words[1:]
        seq = None if seq_word == "-" else int(seq_word)
        if not words or words[0] not in ("OK", "ERR"):
            raise ProtocolViolation(f"reply is neither OK nor ERR: {raw!r}")
        return Line(raw, kind, words, seq)
    return Line(raw, kind, words)


@dataclass
class Link:
    robot: RobotSim
    seq: int = 0
    events: list[Line] = field(default_factory=list)
    replies: list[Line] = field(default_factory=list)
    keepalive_s: float = 0.05     # wall seconds between heartbeats while waiting on a motion
    _beats: set[int] = field(default_factory=set)

    def send(self, body: str) -> int:
        self.seq = (self.seq + 1) % 65536
        self.robot.serial.write(frame(f">{self.seq} {body}"))
        return self.seq

    def pump(self, timeout: float) -> Line | None:
        raw = self.robot.read_line(timeout)
        if raw is None:
            return None
        line = parse(raw)
        (self.events if line.kind == "!" else self.replies).append(line)
        return line

    def reply_to(self, seq: int | None, timeout: float = 10.0) -> Line:
        """The reply carrying `seq` (None: the next reply with SEQ '-')."""
        end = time.monotonic() + timeout
        while True:
            for i, line in enumerate(self.replies):
                if line.seq == seq:
                    return self.replies.pop(i)
            if time.monotonic() > end:
                raise AssertionError(f"no reply to seq {seq} within {timeout} s")
            self.pump(0.05)

    def next_reply(self, timeout: float = 10.0) -> Line:
        """The oldest reply not yet taken, whatever its SEQ."""
        end = time.monotonic() + timeout
        while not self.replies:
            if time.monotonic() > end:
                raise AssertionError(f"no reply within {timeout} s")
            self.pump(0.05)
        return self.replies.pop(0)

    def call(self, body: str, timeout: float = 10.0) -> Line:
        return self.reply_to(self.send(body), timeout)

    def sync(self, timeout: float = 20.0) -> None:
        """Waits until the firmware answers (after boot the port may have lost the banner)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            seq = self.send("PING")
            try:
                self.reply_to(seq, timeout=1.0)
                self.replies.clear()
                return
            except AssertionError:
                continue
        raise AssertionError("firmware never answered PING")

    def wait_event(self, names: str | tuple[str, ...], seq: int | None = None,
                   timeout: float = 60.0, keepalive: bool = True) -> Line:
        """Waits for an event named `names` (of motion `seq`), sending PING heartbeats
        meanwhile unless `keepalive` is False."""
        names = (names,) if isinstance(names, str) else names
        end = time.monotonic() + timeout
        next_beat = 0.0
        while True:
            for i, ev in enumerate(self.events):
                if ev.name in names and (seq is None or ev.event_seq == seq):
                    self.settle()
                    return self.events.pop(i)
            if time.monotonic() > end:
                raise AssertionError(f"no {names} event within {timeout} s; events: "
                                     f"{[e.raw for e in self.events]}")
            if keepalive and time.monotonic() >= next_beat:
                self._beats.add(self.send("PING"))
                next_beat = time.monotonic() + self.keepalive_s
            line = self.pump(0.02)
            if line is not None and line.kind == "<" and line.seq in self._beats:
                self._beats.discard(line.seq)
                self.replies.remove(line)
                if not line.ok:
                    raise ProtocolViolation(f"heartbeat PING refused: {line.raw}")

    def settle(self, timeout: float = 10.0) -> None:
        """Waits for the reply to every heartbeat still in flight, so that nothing is
        half-sent when a test resets the robot next (a reset cuts a line short)."""
        end = time.monotonic() + timeout
        while self._beats:
            if time.monotonic() > end:
                raise AssertionError(f"heartbeats {sorted(self._beats)} unanswered")
            for line in [r for r in self.replies if r.seq in self._beats]:
                self._beats.discard(line.seq)
                self.replies.remove(line)
            if self._beats:
                self.pump(0.02)

    def motion(self, body: str, timeout: float = 60.0) -> tuple[int, Line]:
        """Starts a motion, keeps the heartbeat; returns its seq and !DONE or !STOPPED."""
        seq = self.send(body)
        reply = self.reply_to(seq)
        assert reply.ok, f"{body} refused: {reply.raw}"
        return seq, self.wait_event(("DONE", "STOPPED"), seq, timeout)
