"""The serial link to the firmware: pyserial wrapped once, the rest of the app talks to this.

What it takes care of (firmware/README.md, protocol version 1):
- request/reply matched by sequence number, with a reply timeout and retries; a reply with
  SEQ `-` (the firmware saw a corrupted frame) or a lost reply is answered by sending again;
- the handshake: opening the port resets an Uno, so the link waits for the `!BOOT` banner
  while probing with `INFO` (a board that did not reset answers the probe at once) and refuses
  a protocol version it does not speak, with a message that says what to do;
- resynchronisation: bytes before the first newline, unframed lines and lines with a bad
  checksum are dropped and counted, never taken for a reply;
- motions: the `OK` is followed by `!DONE`/`!STOPPED` for the same SEQ; while waiting the link
  sends `PING` often enough to feed the firmware's heartbeat (a silent host stops the motors);
- a vanished port: the link reopens it (the firmware has stopped its motors by then, through
  its heartbeat or its reset), repeats the handshake, commands STOP, and goes on; a motion that
  was running is reported lost, so the caller can do it again.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass

from harvester_common.errors import UserError

try:  # a port that vanishes mid-call can fail inside termios, which is not an OSError
    from termios import error as _TermiosError
except ImportError:  # pragma: no cover - not POSIX
    class _TermiosError(Exception):
        pass

from .clock import WALL_CLOCK, Clock
from .command_table import commands
from .protocol import (MOTION_COMMANDS, PROTOCOL_VERSION, SEQ_MODULUS, Event, FrameError, Reply,
                       encode_command, error_meaning, error_name, parse_line)

log = logging.getLogger(__name__)
BAUDRATE = 115200
MAX_LINE = 512  # longer runs of bytes without a newline are noise
MAX_READ_BLOCK_S = 0.5  # a read never blocks longer, so a closed or vanished port is noticed
# serial.SerialException is an OSError: pyserial itself is imported only where a port is used.
PORT_ERRORS = (OSError, _TermiosError)


class LinkError(UserError):
    """The link cannot do what was asked (no port, no answer, wrong firmware)."""


class ProtocolMismatch(LinkError):
    pass


class LinkTimeout(LinkError):
    pass


class MotionLost(LinkError):
    """A motion did not finish: the board reset or the port vanished while it ran."""


class FirmwareError(LinkError):
    """The firmware answered ERR: the command was understood and refused."""

    def __init__(self, command: str, code: int, name: str):
        self.command, self.code, self.name = command, code, name
        super().__init__(f"{command}: firmware refused with ERR {code} {name} ({error_meaning(code)})")


@dataclass(frozen=True)
class FirmwareInfo:
    firmware: str
    protocol: int
    magnetometer: str
    calibration: str
    params_hash: str
    fields: dict


class Link:
    def __init__(self, port: str, baudrate: int = BAUDRATE, reply_timeout: float = 0.5, retries: int = 3,
                 banner_timeout: float = 3.0, heartbeat_interval: float = 0.1, reconnect_timeout: float = 10.0,
                 probe_interval: float = 0.4, clock: Clock = WALL_CLOCK):
        self.port = port
        self.clock = clock  # every timeout and the heartbeat are counted on it
        self.baudrate = baudrate
        self.reply_timeout = reply_timeout
        self.retries = retries
        self.banner_timeout = banner_timeout
        self.heartbeat_interval = heartbeat_interval
        self.reconnect_timeout = reconnect_timeout
        self.probe_interval = probe_interval
        self.stats: Counter = Counter()
        self.events: deque[Event] = deque(maxlen=256)  # events nobody waited for, newest last
        self.info: FirmwareInfo | None = None
        self._serial = None
        self._buf = bytearray()
        self._seq = 0
        self._generation = 0  # bumped on every reconnect or unexpected boot

    # ------------------------------------------------------------------ opening and closing

    def open(self) -> FirmwareInfo:
        self._open_port()
        try:
            self.info = self._handshake()
        except PORT_ERRORS as exc:
            self.close()
            raise LinkError(f"{self.port}: the port failed during the handshake ({exc})") from None
        return self.info

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except PORT_ERRORS:
                pass
            self._serial = None

    def __enter__(self) -> "Link":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.stop_and_close()

    def stop_and_close(self) -> None:
        """Stops the motors if the port is open (one try: the link may be why we are closing),
        then closes the port."""
        if self._serial is not None:
            try:
                self.request("STOP", retries=0)
            except LinkError:
                pass
        self.close()

    def _open_port(self) -> None:
        import serial  # heavy: imported when a port is opened

        self.close()
        try:
            self._serial = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=0.02,
                                                 write_timeout=1.0)
        except (*PORT_ERRORS, ValueError) as exc:
            raise LinkError(f"cannot open serial port {self.port}: {exc}") from None
        self._buf.clear()

    def _handshake(self) -> FirmwareInfo:
        """Waits for the banner of a board that resets on open, probing with INFO meanwhile."""
        deadline = self.clock.monotonic() + self.banner_timeout
        next_probe = 0.0
        probe_seq = None
        while self.clock.monotonic() < deadline:
            now = self.clock.monotonic()
            if now >= next_probe:
                probe_seq = self._next_seq()
                self._write(encode_command(probe_seq, "INFO"))
                next_probe = now + self.probe_interval
            item = self._read_item(min(deadline, next_probe))
            if isinstance(item, Event) and item.name == "BOOT":
                self.stats["boots"] += 1
                self._check_version(item.fields, "banner")
                next_probe = 0.0  # ask INFO of the fresh boot at once
            elif isinstance(item, Reply) and item.ok and item.seq == probe_seq:
                fields = item.fields
                self._check_version(fields, "INFO reply")
                return FirmwareInfo(fields.get("fw", "?"), int(fields["proto"]), fields.get("mag", "?"),
                                    fields.get("cal", "?"), fields.get("hash", "?"), fields)
        raise LinkTimeout(f"{self.port}: no harvester firmware answered within {self.banner_timeout:g} s "
                          f"(no !BOOT banner, no reply to INFO at {self.baudrate} baud): is the robot's "
                          "firmware flashed and the port right?")

    def _check_version(self, fields: dict, where: str) -> None:
        proto = fields.get("proto")
        if proto is None or not proto.isdigit():
            raise ProtocolMismatch(f"{self.port}: the firmware's {where} carries no protocol version "
                                   "(is this harvester firmware?)")
        if int(proto) != PROTOCOL_VERSION:
            raise ProtocolMismatch(
                f"{self.port}: the firmware speaks protocol {proto} (firmware {fields.get('fw', '?')}), this "
                f"app speaks protocol {PROTOCOL_VERSION}: flash the firmware of this harvester version "
                "(tools/platformio/pio run -e uno -t upload) or install the harvester that matches the robot")

    def reconnect(self) -> FirmwareInfo:
        """Reopens the port until it answers (an unplugged cable, a reset board), then STOP."""
        self.stats["reconnects"] += 1
        self._generation += 1
        deadline = self.clock.monotonic() + self.reconnect_timeout
        last = None
        while self.clock.monotonic() < deadline:
            try:
                self._open_port()
                self.info = self._handshake()
                self._request_once_connected("STOP")
                log.warning("%s: reconnected (firmware %s)", self.port, self.info.firmware)
                return self.info
            except ProtocolMismatch:
                raise
            except (LinkError, *PORT_ERRORS) as exc:
                last = exc
                self.close()
                self.clock.sleep(0.2)
        raise LinkError(f"{self.port}: lost the robot and could not reconnect within "
                        f"{self.reconnect_timeout:g} s ({last})")

    # ------------------------------------------------------------------ bytes and lines

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % SEQ_MODULUS
        return self._seq

    def _write(self, data: bytes) -> None:
        if self._serial is None:
            import serial  # heavy: imported when a port is opened

            raise serial.SerialException("port is closed")
        self._serial.write(data)
        self._serial.flush()

    def _read_item(self, deadline: float) -> Reply | Event | None:
        """The next framed item before the deadline, or None; drops and counts what is not one."""
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[:nl + 1]
                try:
                    item = parse_line(line)
                except FrameError as exc:
                    self.stats["bad_frames"] += 1
                    log.debug("dropped %s", exc)
                    continue
                if item is None:
                    if line.strip(b"\r"):
                        self.stats["noise_lines"] += 1
                    continue
                return item
            if len(self._buf) > MAX_LINE:
                self.stats["noise_lines"] += 1
                self._buf.clear()
            if self._serial is None:
                import serial  # heavy: imported when a port is opened

                raise serial.SerialException("port is closed")
            waiting = self._serial.in_waiting
            if waiting:  # taken as it is, with the port's timeout untouched (setting it reconfigures the tty)
                self._buf.extend(self._serial.read(waiting))
                continue
            remaining = deadline - self.clock.monotonic()
            if remaining <= 0:
                return None
            # Block until the next byte or the deadline (not in 20 ms slices): one wake-up per
            # line on a robot, and on a virtual field's clock one hand-over instead of many.
            wait = max(0.001, round(min(remaining, MAX_READ_BLOCK_S), 3))
            if self._serial.timeout != wait:
                self._serial.timeout = wait
            chunk = self._serial.read(1)  # nothing was waiting: the next byte, or none by the timeout
            if chunk:
                self._buf.extend(chunk)

    def _note_event(self, event: Event) -> None:
        if event.name == "BOOT":
            # The board reset under us: whatever ran is gone and the heartbeat is back to 300 ms.
            self.stats["boots"] += 1
            self._generation += 1
            log.warning("%s: the firmware rebooted (%s)", self.port, event.raw)
        self.events.append(event)

    # ------------------------------------------------------------------ requests

    def request(self, command: str, *args, timeout: float | None = None, retries: int | None = None) -> Reply:
        """Sends a command and returns its OK reply; raises FirmwareError on ERR.

        A lost or garbled exchange is sent again (up to `retries` times); a vanished port is
        reopened first."""
        retries = self.retries if retries is None else retries
        attempt = 0
        while True:
            try:
                return self._request_once_connected(command, *args, timeout=timeout)
            except LinkTimeout:
                if attempt >= retries:
                    raise
                self.stats["retries"] += 1
            except PORT_ERRORS as exc:
                log.warning("%s: serial error (%s); reconnecting", self.port, exc)
                self.reconnect()
                if attempt >= retries:
                    raise LinkError(f"{command}: the port failed {attempt + 1} times") from None
            attempt += 1

    def _request_once_connected(self, command: str, *args, timeout: float | None = None) -> Reply:
        seq = self._next_seq()
        self._write(encode_command(seq, command, *args))
        deadline = self.clock.monotonic() + (self.reply_timeout if timeout is None else timeout)
        while True:
            item = self._read_item(deadline)
            if item is None:
                raise LinkTimeout(f"{command}: no reply within {self.reply_timeout:g} s")
            if isinstance(item, Event):
                self._note_event(item)
                continue
            if item.seq is None:
                # The firmware saw a corrupted frame; ours is the only one in flight.
                self.stats["rejected_frames"] += 1
                raise LinkTimeout(f"{command}: the firmware received a corrupted frame "
                                  f"(ERR {item.error_code} {item.error_name})")
            if item.seq != seq:
                self.stats["stale_replies"] += 1  # a late reply to an earlier attempt
                continue
            if not item.ok:
                raise FirmwareError(command, item.error_code, item.error_name or error_name(item.error_code))
            problem = _reply_problem(command, item)
            if problem is not None:  # values the protocol table does not allow: as garbled, asked again
                self.stats["bad_frames"] += 1
                raise LinkTimeout(f"{command}: a reply outside the protocol table ({problem}): {item.raw[:80]!r}")
            return item

    def move(self, command: str, *args, timeout: float = 30.0) -> Event:
        """Runs a motion to its end: returns the !DONE or !STOPPED event (check .name).

        Raises MotionLost when the board reset or the port was reopened meanwhile."""
        if command not in MOTION_COMMANDS:
            raise ValueError(f"{command} is not a motion command")
        generation = self._generation
        seqs = set()
        for attempt in range(self.retries + 1):
            try:
                reply = self._request_once_connected(command, *args)
                seqs.add(reply.seq)
                break
            except LinkTimeout:
                seqs.add(self._seq)
                self.stats["retries"] += 1
            except FirmwareError as exc:
                # BUSY on a retry: the first attempt was accepted, only its reply was lost.
                if exc.name == "BUSY" and seqs:
                    break
                raise
            except PORT_ERRORS:
                self.reconnect()
                generation = self._generation
        else:
            raise LinkTimeout(f"{command}: no reply after {self.retries + 1} attempts")
        return self._wait_motion(command, seqs, generation, timeout)

    def _wait_motion(self, command: str, seqs: set[int], generation: int, timeout: float) -> Event:
        deadline = self.clock.monotonic() + timeout
        next_ping = self.clock.monotonic() + self.heartbeat_interval
        while self.clock.monotonic() < deadline:
            try:
                ended = self._take_motion_end(seqs)
                if ended is not None:
                    return ended
                item = self._read_item(min(deadline, next_ping))
                if isinstance(item, Event):
                    self._note_event(item)
                if self.clock.monotonic() >= next_ping:
                    # Feeds the heartbeat; its OK reply is read by the request itself.
                    self._request_once_connected("PING")
                    next_ping = self.clock.monotonic() + self.heartbeat_interval
            except LinkTimeout:
                self.stats["retries"] += 1
            except PORT_ERRORS as exc:
                log.warning("%s: serial error during %s (%s); reconnecting", self.port, command, exc)
                self.reconnect()
                raise MotionLost(f"{command}: the port vanished while it ran; reconnected") from None
            if self._generation != generation:
                ended = self._take_motion_end(seqs)
                if ended is not None:
                    return ended
                raise MotionLost(f"{command}: the firmware rebooted while it ran")
        self.stop()
        raise LinkTimeout(f"{command}: not finished within {timeout:g} s; motors stopped")

    def _take_motion_end(self, seqs: set[int]) -> Event | None:
        """The DONE/STOPPED event of one of seqs, if it has come (possibly during a PING); one
        whose values the protocol table does not allow is dropped as a bad frame."""
        for event in list(self.events):
            if event.name in ("DONE", "STOPPED") and event.seq in seqs:
                problem = _event_problem(event)
                if problem is not None:
                    self.events.remove(event)
                    self.stats["bad_frames"] += 1
                    log.debug("dropped %s: %s", event.raw, problem)
                    continue
                self.events.remove(event)
                return event
        return None

    def stop(self) -> bool:
        """Commands the motors off; True when the firmware confirmed it."""
        try:
            self.request("STOP", retries=2)
            return True
        except LinkError as exc:
            log.error("%s: could not command STOP: %s", self.port, exc)
            return False

    # ------------------------------------------------------------------ typed helpers

    def heading(self) -> float:
        return float(self.request("HEADING").values[0])

    def range_cm(self) -> float:
        return float(self.request("RANGE").values[0])

    def status(self) -> dict:
        return self.request("STATUS").fields

    def params(self) -> dict:
        return self.request("PARAMS").fields


def _reply_problem(command: str, reply: Reply) -> str | None:
    spec = commands().get(command)
    return None if spec is None else spec.reply_problem(reply.words)


def _event_problem(event: Event) -> str | None:
    spec = commands().get(event.command or "")
    return None if spec is None else spec.event_problem(event.name, event.words[2:])
