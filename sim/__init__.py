"""blendwalk sim: a byte-level emulation of a Dynamixel bus.

Arrives with the hardware-path issue; it may import only the control tables of
:mod:`drivers`. Today this package holds only its exception type.
"""

__all__ = ["SimError"]


class SimError(Exception):
    """Base class of every error raised by :mod:`sim`."""
