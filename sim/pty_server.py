"""The simulated bus behind a pseudo-terminal, for programs in other processes (``blendwalk sim serve``)."""

from __future__ import annotations

import os
import select
import threading
import tty

from .bus import PortVanished, SimBus

__all__ = ["PtyServer"]

_POLL_S = 0.0005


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
                        pending.extend(self.bus.transact(data))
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


