"""The simulated bus behind a pseudo-terminal, for programs in other processes (``blendwalk sim serve``)."""

from __future__ import annotations

import os
import select
import termios
import threading
import tty

from .bus import PortVanished, SimBus

__all__ = ["PtyServer"]

_POLL_S = 0.0005
# termios speed constants -> bps, for the rates the host may set on the pty (its master sees the slave's settings)
_SPEEDS = {getattr(termios, f"B{b}"): b for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000,
                                                  921600, 1000000, 1152000, 1500000, 2000000, 2500000, 3000000,
                                                  3500000, 4000000) if hasattr(termios, f"B{b}")}


class PtyServer:
    """Serves ``bus`` on a pty; :attr:`device` is the path to open (e.g. /dev/pts/3)."""

    def __init__(self, bus: SimBus) -> None:
        self.bus = bus
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes pass unchanged
        tty.setraw(self.master)
        self.device = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.packets = 0

    def _host_baud(self) -> int | None:
        """The bit rate the program on the other side set (None when the pty cannot tell: a custom rate)."""
        try:
            return _SPEEDS.get(termios.tcgetattr(self.master)[5])
        except termios.error:
            return None

    def serve_forever(self) -> None:
        pending: list[tuple[float, bytes]] = []
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], _POLL_S if pending else 0.05)
            if ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    data = b""
                if data:
                    try:
                        pending.extend(self.bus.transact(data, host_baud=self._host_baud()))
                    except PortVanished:
                        break
            now = self.bus.clock()
            while pending and pending[0][0] <= now:
                os.write(self.master, pending.pop(0)[1])
            if not ready and not pending:
                self.bus.advance()

    def start(self) -> PtyServer:
        self._thread = threading.Thread(target=self.serve_forever, name="blendwalk-sim-pty", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


