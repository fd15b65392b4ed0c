"""pyserial looks for ``Serial`` in ``protocol_<scheme>`` modules."""

from sim.serial_port import UrlSerial as Serial

__all__ = ["Serial"]
