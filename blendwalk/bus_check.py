"""``blendwalk check --port``: the servo map against what the servos on the bus say about themselves.

Every difference is one line naming the servo, what the map says, what the servo says and the fix: a servo that
does not answer (and, when it answers at another baud rate, which), another model, an operating mode other than
position control, firmware position limits narrower than the map's (the firmware would stop a motion the planner
counts on) or a firmware velocity limit below the map's.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from drivers import SUPPORTED_BAUD_RATES, BusError, DynamixelBus, Item, control_table
from retarget import ServoMap, ServoSpec

__all__ = ["POSITION_CONTROL_MODE", "bus_differences"]

POSITION_CONTROL_MODE = 3  # X series, item 11 "Operating Mode" (e-manual): 3 = position control
TICK_SLACK = 2  # ticks of rounding between the map's limits and the firmware's


def _map_tick_range(spec: ServoSpec) -> tuple[int, int]:
    a, b = spec.rad_to_tick(spec.min_position_rad), spec.rad_to_tick(spec.max_position_rad)
    return min(a, b), max(a, b)


def _servo_differences(bus: DynamixelBus, spec: ServoSpec) -> list[str]:
    table = control_table(spec.model.name)
    who = f"servo {spec.id} ({spec.joint})"
    out = []
    if table.has(Item.OPERATING_MODE):
        mode = bus.read(spec.id, Item.OPERATING_MODE)
        if mode != POSITION_CONTROL_MODE:
            out.append(f"{who}: operating mode {mode}, blendwalk streams positions: set Operating Mode (item 11) to "
                       f"{POSITION_CONTROL_MODE} (position control) with torque off")
    lo_item, hi_item = ((Item.MIN_POSITION_LIMIT, Item.MAX_POSITION_LIMIT) if table.has(Item.MIN_POSITION_LIMIT)
                        else (Item.CW_ANGLE_LIMIT, Item.CCW_ANGLE_LIMIT))
    fw_lo, fw_hi = bus.read(spec.id, lo_item), bus.read(spec.id, hi_item)
    map_lo, map_hi = _map_tick_range(spec)
    if map_lo < fw_lo - TICK_SLACK or map_hi > fw_hi + TICK_SLACK:
        out.append(f"{who}: the servo map allows ticks {map_lo}..{map_hi} ({spec.min_position_rad:.3f}.."
                   f"{spec.max_position_rad:.3f} rad) but the firmware stops at {fw_lo}..{fw_hi} "
                   f"({lo_item.value}, {hi_item.value}): widen the firmware's limits or narrow min/max_position_rad "
                   "(or calibrate: a wrong zero offset shifts the map's ticks)")
    if table.has(Item.VELOCITY_LIMIT):
        unit_rad_s = table.velocity_unit_rpm * 2.0 * math.pi / 60.0
        fw_v = bus.read(spec.id, Item.VELOCITY_LIMIT) * unit_rad_s
        if fw_v + unit_rad_s < spec.max_velocity_rad_s:
            out.append(f"{who}: the firmware's Velocity Limit is {fw_v:.2f} rad/s, below the map's max_velocity_rad_s "
                       f"{spec.max_velocity_rad_s:.2f}: raise item {table.entry(Item.VELOCITY_LIMIT).address} or lower "
                       "the map's")
    return out


def bus_differences(bus: DynamixelBus, servo_map: ServoMap,
                    open_at: Callable[[int], DynamixelBus] | None = None) -> list[str]:
    """Every difference between ``servo_map`` and the servos ``bus`` reaches (at the map's protocol and baud rate).
    ``open_at(baud)`` opens the same port at another rate, to say where a silent servo is."""
    found = bus.scan([s.id for s in servo_map.servos])
    out = []
    silent = [s for s in servo_map.servos if s.id not in found]
    for spec in servo_map.servos:
        info = found.get(spec.id)
        if info is None:
            continue
        if info.model and info.model != spec.model.name:
            out.append(f"servo {spec.id} ({spec.joint}) is a {info.model}, the servo map says {spec.model.name}: fix "
                       "the map's model (or the servo's ID)")
            continue
        try:
            out += _servo_differences(bus, spec)
        except BusError as exc:
            out.append(f"servo {spec.id} ({spec.joint}): its control table could not be read ({exc})")
    elsewhere: dict[int, int] = {}
    if silent and open_at is not None:
        rates = {b for s in silent for b in s.model.baud_rates} & set(SUPPORTED_BAUD_RATES)  # what the SDK can set
        for baud in sorted(rates - {servo_map.bus.baud_rate}):
            other = open_at(baud)
            try:
                for sid in other.scan([s.id for s in silent if s.id not in elsewhere]):
                    elsewhere[sid] = baud
            finally:
                other.close()
    for spec in silent:
        if spec.id in elsewhere:
            out.append(f"servo {spec.id} ({spec.joint}) answers at {elsewhere[spec.id]} baud, the servo map says "
                       f"{servo_map.bus.baud_rate}: set its Baud Rate item (Dynamixel Wizard) or the map's "
                       "[bus] baud_rate")
        else:
            out.append(f"servo {spec.id} ({spec.joint}, {spec.model.name}) does not answer: check its cable, power "
                       "and ID (blendwalk scan --port PORT --baud B)")
    return out
