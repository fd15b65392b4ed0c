"""blendwalk drivers: Dynamixel buses through dynamixel-sdk.

Knows servos, not plans: a bus (items by name, group reads and writes, retries, typed
errors), the control tables as data, and a streamer that plays servo trajectories at
a fixed rate while enforcing position and velocity limits itself.
"""

from .bus import DynamixelBus, ExchangeFault, ServoInfo
from .clock import Clock, ManualClock, MonotonicClock
from .control_table import CONTROL_TABLES, ControlTable, HardwareError, Item, control_table, model_by_number
from .errors import (
    BaudRateError,
    BusError,
    CommError,
    DriverError,
    HardwareFault,
    PortError,
    SafetyStop,
    ServoError,
    ServoMismatch,
)
from .latency import latency_timer_ms, latency_warning
from .port import SUPPORTED_BAUD_RATES, UrlPortHandler, make_port_handler
from .streamer import ServoLimits, Streamer, StreamHooks, StreamReport

__all__ = [
    "CONTROL_TABLES", "SUPPORTED_BAUD_RATES", "BaudRateError", "BusError", "Clock", "CommError", "ControlTable",
    "DriverError", "DynamixelBus", "ExchangeFault", "HardwareError", "HardwareFault", "Item", "ManualClock",
    "MonotonicClock", "PortError", "SafetyStop", "ServoError", "ServoInfo", "ServoLimits", "ServoMismatch", "StreamHooks",
    "StreamReport", "Streamer", "UrlPortHandler", "control_table", "latency_timer_ms", "latency_warning",
    "make_port_handler", "model_by_number",
]
