"""Port handlers: dynamixel-sdk's own for device paths, and one for pyserial URLs."""

from __future__ import annotations

import serial
from dynamixel_sdk import PortHandler

__all__ = ["UrlPortHandler", "ExclusivePortHandler", "make_port_handler", "SUPPORTED_BAUD_RATES"]

# The rates dynamixel-sdk 4.1's PortHandler.setBaudRate accepts (others return False).
SUPPORTED_BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000,
                        2000000, 2500000, 3000000, 3500000, 4000000)


class UrlPortHandler(PortHandler):  # type: ignore[misc]
    """A :class:`dynamixel_sdk.PortHandler` that opens ``serial.serial_for_url`` (``loop://``, ``socket://``,
    ``blendwalksim://``...) instead of a device path."""

    def setupPort(self, cflag_baud: int) -> bool:
        if self.is_open:  # type: ignore[has-type]
            self.closePort()
        self.ser = serial.serial_for_url(self.port_name, baudrate=self.baudrate, bytesize=serial.EIGHTBITS, timeout=0)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True


class ExclusivePortHandler(PortHandler):  # type: ignore[misc]
    """The SDK's handler for a device path, but holding an exclusive lock on the port, so that a second
    program cannot stream to the same servos at the same time (it gets "busy")."""

    def setupPort(self, cflag_baud: int) -> bool:
        if self.is_open:  # type: ignore[has-type]
            self.closePort()
        self.ser = serial.Serial(port=self.port_name, baudrate=self.baudrate, bytesize=serial.EIGHTBITS, timeout=0,
                                 exclusive=True)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True


def make_port_handler(port: str) -> PortHandler:
    """:class:`ExclusivePortHandler` for a device path, :class:`UrlPortHandler` for anything with ``://``."""
    return UrlPortHandler(port) if "://" in port else ExclusivePortHandler(port)
