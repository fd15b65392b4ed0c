"""The FTDI USB latency timer on Linux (default 16 ms; 1 ms is what a servo loop wants)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["latency_timer_ms", "latency_warning", "RECOMMENDED_LATENCY_MS"]

RECOMMENDED_LATENCY_MS = 1
SYSFS = Path("/sys/bus/usb-serial/devices")


def latency_timer_ms(port: str, sysfs: Path = SYSFS) -> int | None:
    """The latency timer of ``port`` (e.g. /dev/ttyUSB0), or None when it is not an FTDI device on Linux."""
    if "://" in port:
        return None
    name = os.path.basename(os.path.realpath(port))
    path = sysfs / name / "latency_timer"
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def latency_warning(port: str, sysfs: Path = SYSFS) -> str | None:
    """A warning (with the fix) when the latency timer is above 1 ms, else None."""
    ms = latency_timer_ms(port, sysfs)
    if ms is None or ms <= RECOMMENDED_LATENCY_MS:
        return None
    name = os.path.basename(os.path.realpath(port))
    return (f"{port}: the USB latency timer is {ms} ms, which caps the loop rate; set it to 1 ms with "
            f"'echo 1 | sudo tee /sys/bus/usb-serial/devices/{name}/latency_timer' (or a udev rule: "
            f"ACTION==\"add\", SUBSYSTEM==\"usb-serial\", DRIVER==\"ftdi_sio\", ATTR{{latency_timer}}=\"1\")")
