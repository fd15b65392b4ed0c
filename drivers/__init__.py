"""blendwalk drivers: Dynamixel buses through dynamixel-sdk.

Knows servos, not plans. The bus, streamer and control tables arrive with the
hardware-path issue; today this package holds only its exception tree.
"""

from .errors import BusError, DriverError

__all__ = ["BusError", "DriverError"]
