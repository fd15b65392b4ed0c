"""Exception tree of the drivers package."""

from __future__ import annotations

__all__ = ["BusError", "DriverError"]


class DriverError(Exception):
    """Base class of every error raised by :mod:`drivers`."""


class BusError(DriverError):
    """A bus operation failed; carries the servo ID and the SDK's result text when known."""

    def __init__(self, message: str, servo_id: int | None = None, sdk_result: str = "") -> None:
        self.servo_id = servo_id
        self.sdk_result = sdk_result
        detail = "" if servo_id is None else f" (servo {servo_id})"
        extra = f": {sdk_result}" if sdk_result else ""
        super().__init__(f"{message}{detail}{extra}")
