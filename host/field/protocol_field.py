"""pyserial's handler for `field://NAME`: a robot's serial port in the virtual field
(host.field.serialport). pyserial finds it by this module's name once `host.field` is in
serial.protocol_handler_packages, which importing host.field.serialport does."""

from __future__ import annotations

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from .serialport import lookup


class Serial(SerialBase):
    def open(self):
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        name = str(self._port).split("://", 1)[-1]
        self._field_port = lookup(name)
        self._session = self._field_port.host_open()
        self.is_open = True

    def close(self):
        if self.is_open:
            self._field_port.host_close(self._session)
        self.is_open = False

    def _reconfigure_port(self):
        pass

    @property
    def in_waiting(self):
        if not self.is_open:
            raise PortNotOpenError()
        return self._field_port.host_waiting(self._session)

    def read(self, size=1):
        if not self.is_open:
            raise PortNotOpenError()
        return self._field_port.host_read(self._session, size, self._timeout)

    def write(self, data):
        if not self.is_open:
            raise PortNotOpenError()
        data = bytes(data)
        self._field_port.host_write(self._session, data)
        return len(data)

    def flush(self):
        if not self.is_open:
            raise PortNotOpenError()

    def reset_input_buffer(self):
        pass

    def reset_output_buffer(self):
        pass
