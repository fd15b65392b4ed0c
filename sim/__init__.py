"""blendwalk sim: a byte-level emulation of a Dynamixel bus.

It answers Protocol 1.0 and 2.0 exactly as servos do, moves each servo with a motion
model — kinematic, or a physics twin (MuJoCo: the robot's body on a floor among the
scene's obstacles, driven by a model of each servo's firmware and motor) — can model wire
timing and inject faults, and is reachable in-process as the pyserial URL
``blendwalksim://NAME`` or from another process through a pty. It may import the control
tables of :mod:`drivers` and the robot and scene loaders of :mod:`planner`.
"""

import os

# MuJoCo picks its OpenGL backend when it is imported: without a display, render offscreen with OSMesa
# (Debian's libosmesa6), unless the user chose one.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "osmesa")

from .body import BodyModel, build_body, on_the_floor
from .bus import Body, Faults, InjectedFault, PortVanished, SimBus
from .errors import SimError
from .motors import MOTORS, X_PWM_FULL_SCALE, MotorSpec, compliance_gains, motor_spec, x_series_gains
from .pty_server import PtyServer
from .serial_port import SimSerial, install_url_handler, register, unregister, url_for
from .servo import FirmwareState, MotionModel, SimServo
from .twin import RECORD_PERIOD_S, ContactEvent, ImuReading, PhysicsTwin, TwinServo, TwinTrace

install_url_handler()

__all__ = ["Faults", "MotionModel", "PortVanished", "PtyServer", "SimBus", "SimError", "SimSerial", "SimServo",
           "install_url_handler", "register", "unregister", "url_for", "Body", "BodyModel", "build_body",
           "on_the_floor", "MOTORS", "MotorSpec", "motor_spec", "x_series_gains", "compliance_gains",
           "X_PWM_FULL_SCALE", "FirmwareState", "RECORD_PERIOD_S", "ContactEvent",
           "ImuReading", "InjectedFault", "PhysicsTwin", "TwinServo", "TwinTrace"]
