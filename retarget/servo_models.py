"""Position resolution of the supported servo models (what a tick means).

Only unit facts live here; control-table addresses belong to :mod:`drivers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SERVO_MODELS", "ServoModel", "servo_model"]


@dataclass(frozen=True)
class ServoModel:
    """``ticks_per_range`` ticks span ``range_rad``; ``center_tick`` is the zero angle; ``protocols`` are those
    blendwalk's control tables cover for it; ``baud_rates`` those its firmware can be set to."""

    name: str
    ticks_per_range: int
    range_rad: float
    center_tick: int
    max_tick: int
    protocols: tuple[float, ...]
    baud_rates: tuple[int, ...]

    @property
    def rad_per_tick(self) -> float:
        return self.range_rad / self.ticks_per_range


# X series (e-manual, control table item 8 "Baud Rate": values 0-7). Their firmware can also speak Protocol 1.0
# (item 13), whose control table blendwalk does not model: Protocol 2.0 only.
_X_BAUD = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)
_X = dict(ticks_per_range=4096, range_rad=2.0 * math.pi, center_tick=2048, max_tick=4095, protocols=(2.0,),
          baud_rates=_X_BAUD)
# AX-12A (e-manual, item 4: 2,000,000 / (value + 1) bps; the table of its usual values)
_AX_BAUD = (9600, 19200, 57600, 115200, 200_000, 250_000, 400_000, 500_000, 1_000_000)
SERVO_MODELS: dict[str, ServoModel] = {
    "XM430-W350": ServoModel("XM430-W350", **_X),  # type: ignore[arg-type]
    "XL430-W250": ServoModel("XL430-W250", **_X),  # type: ignore[arg-type]
    "XL330-M288": ServoModel("XL330-M288", **_X),  # type: ignore[arg-type]
    # AX-12A: 1024 ticks over 300 degrees, centre 512, Protocol 1 only.
    "AX-12A": ServoModel("AX-12A", 1024, math.radians(300.0), 512, 1023, (1.0,), _AX_BAUD),
}


def servo_model(name: str) -> ServoModel:
    try:
        return SERVO_MODELS[name]
    except KeyError:
        raise KeyError(f"unknown servo model {name!r}; known: {', '.join(SERVO_MODELS)}") from None
