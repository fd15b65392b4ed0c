"""Exception tree of the drivers package. Every bus failure names the servo and the SDK's words."""

from __future__ import annotations

__all__ = ["DriverError", "BusError", "PortError", "BaudRateError", "CommError", "ServoError", "HardwareFault",
           "ServoMismatch", "SafetyStop"]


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


class PortError(BusError):
    """The port cannot be opened, is busy, or vanished."""


class BaudRateError(PortError):
    """The SDK cannot set this baud rate."""


class CommError(BusError):
    """No (valid) status packet after the retries: timeout or corrupt packet."""


class ServoError(BusError):
    """The servo answered with an error in its status packet (range, access, limit...)."""


class HardwareFault(BusError):
    """A servo reports a hardware error (overload, overheating, ...)."""

    def __init__(self, message: str, servo_id: int | None = None, sdk_result: str = "", bits: int = 0) -> None:
        super().__init__(message, servo_id, sdk_result)
        self.bits = bits


class ServoMismatch(DriverError):
    """The servos found on the bus do not match the servo map."""


class SafetyStop(DriverError):
    """The streamer stopped the motion to keep the servos safe; ``reason`` says why."""

    def __init__(self, reason: str, cause: BaseException | None = None) -> None:
        self.reason = reason
        self.cause = cause
        super().__init__(reason)
