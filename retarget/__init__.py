"""blendwalk retarget: joint radians <-> servo units, servo maps (and, as they land, mocap retargeting).

May import :mod:`planner` value types; never imports drivers or sim.
"""

from .servo_map import BusConfig, ServoMap, ServoSpec, load_servo_map
from .servo_models import SERVO_MODELS, ServoModel, servo_model

__all__ = ["SERVO_MODELS", "BusConfig", "ServoMap", "ServoModel", "ServoSpec", "load_servo_map", "servo_model"]
