"""blendwalk sim: a byte-level emulation of a Dynamixel bus.

It answers Protocol 1.0 and 2.0 exactly as servos do, moves each servo with a motion
model, can model wire timing and inject faults, and is reachable in-process as the
pyserial URL ``blendwalksim://NAME`` or from another process through a pty. It may
import only the control tables of :mod:`drivers`.
"""

from .bus import Faults, PortVanished, SimBus
from .errors import SimError
from .pty_server import PtyServer
from .serial_port import SimSerial, install_url_handler, register, unregister, url_for
from .servo import MotionModel, SimServo

install_url_handler()

__all__ = ["Faults", "MotionModel", "PortVanished", "PtyServer", "SimBus", "SimError", "SimSerial", "SimServo",
           "install_url_handler", "register", "unregister", "url_for"]
