"""pyserial's handler for `fieldpty://NAME`: the pseudo-terminal of a robot's emulated firmware
(host.field.emulated), whose reads wait on the field's clock rather than the wall's, so the
harness (which runs only while the field's clock steps it) can answer."""

from __future__ import annotations

import fcntl
import os
import struct
import termios
import tty

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from .emulated import lookup, pty_ready


class Serial(SerialBase):
    def open(self):
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self._field_port = lookup(str(self._port).split("://", 1)[-1])
        try:
            self._fd = os.open(self._field_port.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise SerialException(f"{self._port}: {exc}") from None
        tty.setraw(self._fd)
        self.is_open = True

    def close(self):
        if self.is_open:
            os.close(self._fd)
        self.is_open = False

    def _reconfigure_port(self):
        pass

    @property
    def in_waiting(self):
        if not self.is_open:
            raise PortNotOpenError()
        return struct.unpack("I", fcntl.ioctl(self._fd, termios.FIONREAD, b"\0\0\0\0"))[0]

    def read(self, size=1):
        if not self.is_open:
            raise PortNotOpenError()
        if not pty_ready(self._fd) and self._timeout:
            clock = self._field_port.clock
            clock.wait_until(clock.now + self._timeout, ready=lambda: pty_ready(self._fd))
        try:
            return os.read(self._fd, size)
        except BlockingIOError:
            return b""

    def write(self, data):
        if not self.is_open:
            raise PortNotOpenError()
        data = bytes(data)
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                continue
            view = view[n:]
        return len(data)

    def flush(self):
        pass

    def reset_input_buffer(self):
        pass

    def reset_output_buffer(self):
        pass
