"""pyserial's handler for `fieldpty://NAME`: the pseudo-terminal of a robot's emulated firmware
(host.field.emulated), whose reads wait on the field's clock rather than the wall's, so the
harness (which runs only while the field's clock steps it) can answer."""

from __future__ import annotations

import fcntl
import os
import struct
import termios
import tty

from serial.serialutil import SerialException

from .emulated import EmulatedPort, pty_ready
from .serialport import FieldSerialBase


class Serial(FieldSerialBase):
    def open(self):
        self._field_port = self._lookup(EmulatedPort)
        try:
            self._fd = os.open(self._field_port.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise SerialException(f"{self._port}: {exc}") from None
        tty.setraw(self._fd)
        self._field_port.opened()
        self.is_open = True

    def close(self):
        if self.is_open:
            os.close(self._fd)
        self.is_open = False

    @property
    def in_waiting(self):
        self._check_open()
        self._field_port.settle(self._fd)
        return struct.unpack("I", fcntl.ioctl(self._fd, termios.FIONREAD, b"\0\0\0\0"))[0]

    def read(self, size=1):
        self._check_open()
        self._field_port.settle(self._fd)
        if not pty_ready(self._fd) and self._timeout:
            clock = self._field_port.clock
            clock.wait_until(clock.now + self._timeout, ready=self._ready)
        try:
            data = os.read(self._fd, size)
        except BlockingIOError:
            return b""
        self._field_port.received += len(data)
        return data

    def _ready(self) -> bool:
        self._field_port.settle(self._fd)
        return pty_ready(self._fd)

    def write(self, data):
        self._check_open()
        data = bytes(data)
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                continue
            self._field_port.written += n
            view = view[n:]
        return len(data)
