"""pyserial's handler for `field://NAME`: a robot's serial port in the virtual field
(host.field.serialport). pyserial finds it by this module's name once `host.field` is in
serial.protocol_handler_packages, which importing host.field.serialport does."""

from __future__ import annotations

from .serialport import FieldPort, FieldSerialBase


class Serial(FieldSerialBase):
    def open(self):
        self._field_port = self._lookup(FieldPort)
        self._session = self._field_port.host_open()
        self.is_open = True

    def close(self):
        if self.is_open:
            self._field_port.host_close(self._session)
        self.is_open = False

    @property
    def in_waiting(self):
        self._check_open()
        return self._field_port.host_waiting(self._session)

    def read(self, size=1):
        self._check_open()
        return self._field_port.host_read(self._session, size, self._timeout)

    def write(self, data):
        self._check_open()
        data = bytes(data)
        self._field_port.host_write(self._session, data)
        return len(data)
