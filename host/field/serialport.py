"""A robot's serial cable in the virtual field: the stand-in firmware at one end, on the field's
clock, and a pyserial port at the other (`field://NAME`), so the robot app's link opens it with
`serial.serial_for_url` exactly as it opens `/dev/ttyACM0`.

Bytes from the host reach the firmware at once and its replies come back at once (the cable's
few milliseconds are not modelled); the firmware's motions run, and its events come out, as the
field's clock steps it. Opening the port resets the board (the banner comes again), as opening an
Uno's USB port does; unplugging the cable cuts the board's power (motors off) and makes every
open handle fail, as a vanished tty does.
"""

from __future__ import annotations

import threading

import serial
import serial.serialutil

from host.robot.virtual_firmware import VirtualFirmware

from .clock import SimClock

_PORTS: dict[str, "FieldPort"] = {}
_PORTS_LOCK = threading.Lock()
if "host.field" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("host.field")  # field://NAME → host.field.protocol_field


def register(name: str, port) -> None:
    """Makes a port of the field reachable by its name (field://NAME, fieldpty://NAME)."""
    with _PORTS_LOCK:
        _PORTS[name] = port


def unregister(name: str, port) -> None:
    with _PORTS_LOCK:
        if _PORTS.get(name) is port:
            del _PORTS[name]


def lookup(name: str, kind: type | None = None):
    with _PORTS_LOCK:
        port = _PORTS.get(name)
    if port is None or (kind is not None and not isinstance(port, kind)):
        raise serial.SerialException(f"{name}: no such port in the field")
    return port


class FieldSerialBase(serial.serialutil.SerialBase):
    """What the field's pyserial handlers share: the name looked up on open, no line settings."""

    def _lookup(self, kind: type):
        if self.is_open:
            raise serial.SerialException("Port is already open.")
        if self._port is None:
            raise serial.SerialException("Port must be configured before it can be used.")
        return lookup(str(self._port).split("://", 1)[-1], kind)

    def _check_open(self) -> None:
        if not self.is_open:
            raise serial.serialutil.PortNotOpenError()

    def _reconfigure_port(self):
        pass  # a virtual cable has no baud rate, parity or stop bits

    def flush(self):
        self._check_open()

    def reset_input_buffer(self):
        pass

    def reset_output_buffer(self):
        pass


class FieldPort:
    def __init__(self, name: str, firmware: VirtualFirmware, clock: SimClock):
        self.name = name
        self.url = f"field://{name}"
        self.firmware = firmware
        self.clock = clock
        self.plugged = True
        self.unplugs = 0
        self._rx = bytearray()  # towards the host
        self._tx = bytearray()  # from the host, until a newline
        self._session = 0  # bumped by every open and unplug: older handles are dead
        self._open_session: int | None = None
        register(name, self)
        clock.add_world(self.step)

    def close(self) -> None:
        unregister(self.name, self)

    # ------------------------------------------------------------------ the host's end

    def host_open(self) -> int:
        if not self.plugged:
            raise serial.SerialException(f"{self.url}: no such port (unplugged)")
        self._session += 1
        self._open_session = self._session
        self._rx.clear()
        self._tx.clear()
        self._rx += b"".join(self.firmware.boot("external"))  # opening the port resets the board
        return self._session

    def host_close(self, session: int) -> None:
        if self._open_session == session:
            self._open_session = None

    def _check(self, session: int) -> None:
        if not self.plugged or self._open_session != session:
            raise serial.SerialException(f"{self.url}: the port vanished")

    def host_write(self, session: int, data: bytes) -> None:
        self._check(session)
        self._tx += data
        while b"\n" in self._tx:
            nl = self._tx.index(b"\n")
            line = bytes(self._tx[:nl])
            del self._tx[:nl + 1]
            self._rx += b"".join(self.firmware.handle_line(line))

    def host_waiting(self, session: int) -> int:
        self._check(session)
        return len(self._rx)

    def host_read(self, session: int, size: int, timeout: float | None) -> bytes:
        self._check(session)
        if not self._rx and timeout:
            self.clock.wait_until(self.clock.now + timeout, ready=lambda: bool(self._rx) or not self.plugged)
            self._check(session)
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    # ------------------------------------------------------------------ the cable and the board

    def step(self, t0: float, t1: float) -> None:
        if not self.plugged:
            return
        events = self.firmware.step((t1 - t0) * 1000.0)
        if events and self._open_session is not None:
            self._rx += b"".join(events)

    def unplug(self) -> None:
        """The cable is pulled: the port vanishes and the board loses power (motors off)."""
        self.plugged = False
        self.unplugs += 1
        self._open_session = None
        self.firmware.motion = None
        self.firmware.body.left = self.firmware.body.right = 0

    def replug(self) -> None:
        """The cable is back: the board powers up (its banner reaches whoever opens the port)."""
        self.plugged = True
        self.firmware.boot("power")
