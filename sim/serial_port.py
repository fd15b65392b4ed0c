"""The simulated bus as a serial port: an object with pyserial's interface, and a URL scheme.

``blendwalksim://NAME`` opens the :class:`~sim.bus.SimBus` registered under NAME with
:func:`register`; any code that opens ports with ``serial.serial_for_url`` (for example
``drivers.UrlPortHandler``) then talks to the simulator unchanged.
"""

from __future__ import annotations

import errno
import termios
from collections.abc import Callable

import serial

from .bus import PortVanished, SimBus

__all__ = ["SimSerial", "register", "unregister", "url_for", "SCHEME"]

SCHEME = "blendwalksim"
_REGISTRY: dict[str, SimBus] = {}


def register(name: str, bus: SimBus) -> str:
    """Make ``bus`` reachable as ``blendwalksim://name``; returns the URL."""
    _REGISTRY[name] = bus
    return url_for(name)


def unregister(name: str) -> None:
    _REGISTRY.pop(name, None)


def url_for(name: str) -> str:
    return f"{SCHEME}://{name}"


def lookup(name: str) -> SimBus:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise serial.SerialException(f"no simulated bus named {name!r}; registered: {', '.join(_REGISTRY) or 'none'}"
                                     ) from None


class SimSerial:
    """Replies become readable once the simulated clock reaches their time on the wire."""

    def __init__(self, bus: SimBus, clock: Callable[[], float] | None = None) -> None:
        self.bus = bus
        self.clock = clock or bus.clock
        self._pending: list[tuple[float, bytes]] = []
        self._rx = bytearray()
        self.is_open = True
        self.baud: int | None = None  # the host's bit rate (None: the bus's own)

    def _check(self) -> None:
        if self.bus.faults.vanished:
            self.is_open = False
            raise serial.SerialException("device disconnected (simulated: the port vanished)")

    def write(self, data: bytes | bytearray | list[int]) -> int:
        self._check()
        raw = bytes(data)
        try:
            self._pending.extend(self.bus.transact(raw, self.clock(), self.baud))
        except PortVanished as exc:
            raise serial.SerialException(str(exc)) from None
        return len(raw)

    def _collect(self) -> None:
        if not self._pending:
            return
        now = self.clock()
        while self._pending and self._pending[0][0] <= now:
            self._rx.extend(self._pending.pop(0)[1])

    def read(self, size: int = 1) -> bytes:
        self._check()
        self._collect()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    @property
    def in_waiting(self) -> int:
        self._collect()
        return len(self._rx)

    def reset_input_buffer(self) -> None:
        if self.bus.faults.vanished:  # pyserial's tcflush on an unplugged USB adapter: termios.error, not OSError
            self.is_open = False
            raise termios.error(errno.EIO, "Input/output error")
        self._collect()
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.is_open = False


class UrlSerial(serial.SerialBase):
    """pyserial ``Serial`` for the ``blendwalksim://`` scheme (found through protocol_handler_packages)."""

    def open(self) -> None:
        if self._port is None:
            raise serial.SerialException("port must be set")
        name = str(self._port).split("://", 1)[-1]
        self._sim = SimSerial(lookup(name))
        self._sim.baud = self._baudrate
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self) -> None:
        if getattr(self, "_sim", None) is not None:  # the host changed its bit rate
            self._sim.baud = self._baudrate

    @property
    def in_waiting(self) -> int:
        return self._sim.in_waiting

    def read(self, size: int = 1) -> bytes:
        return self._sim.read(size)

    def write(self, data: bytes) -> int:  # type: ignore[override]
        return self._sim.write(data)

    def reset_input_buffer(self) -> None:
        self._sim.reset_input_buffer()

    def reset_output_buffer(self) -> None:
        pass


def install_url_handler() -> None:
    if "sim.urlhandler" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("sim.urlhandler")


