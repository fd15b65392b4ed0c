"""Control tables of the supported Dynamixel models, as data, in one place.

Items are keyed by :class:`Item`; each model maps the items it has to (address,
size in bytes, access). Addresses below the torque-enable item are EEPROM, writable
only with torque off.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

__all__ = ["Item", "Access", "Entry", "ControlTable", "CONTROL_TABLES", "control_table", "model_by_number",
           "HardwareError", "X_SERIES_BAUD"]


class Item(enum.Enum):
    # members are singletons: identity hashing keeps the per-packet dict lookups cheap
    # (Enum's own __hash__ hashes the name in Python on every lookup)
    __hash__ = object.__hash__

    MODEL_NUMBER = "model_number"
    FIRMWARE_VERSION = "firmware_version"
    ID = "id"
    BAUD_RATE = "baud_rate"
    RETURN_DELAY_TIME = "return_delay_time"
    DRIVE_MODE = "drive_mode"
    OPERATING_MODE = "operating_mode"
    HOMING_OFFSET = "homing_offset"
    TEMPERATURE_LIMIT = "temperature_limit"
    VELOCITY_LIMIT = "velocity_limit"
    MAX_POSITION_LIMIT = "max_position_limit"
    MIN_POSITION_LIMIT = "min_position_limit"
    CW_ANGLE_LIMIT = "cw_angle_limit"
    CCW_ANGLE_LIMIT = "ccw_angle_limit"
    SHUTDOWN = "shutdown"
    TORQUE_ENABLE = "torque_enable"
    LED = "led"
    STATUS_RETURN_LEVEL = "status_return_level"
    HARDWARE_ERROR_STATUS = "hardware_error_status"
    BUS_WATCHDOG = "bus_watchdog"
    GOAL_VELOCITY = "goal_velocity"
    PROFILE_ACCELERATION = "profile_acceleration"
    PROFILE_VELOCITY = "profile_velocity"
    GOAL_POSITION = "goal_position"
    MOVING_SPEED = "moving_speed"
    TORQUE_LIMIT = "torque_limit"
    MOVING = "moving"
    PRESENT_CURRENT = "present_current"
    PRESENT_LOAD = "present_load"
    PRESENT_VELOCITY = "present_velocity"
    PRESENT_SPEED = "present_speed"
    PRESENT_POSITION = "present_position"
    PRESENT_INPUT_VOLTAGE = "present_input_voltage"
    PRESENT_VOLTAGE = "present_voltage"
    PRESENT_TEMPERATURE = "present_temperature"
    # the firmware's position controller (X series) and compliance (AX series)
    PWM_LIMIT = "pwm_limit"
    CURRENT_LIMIT = "current_limit"
    POSITION_D_GAIN = "position_d_gain"
    POSITION_I_GAIN = "position_i_gain"
    POSITION_P_GAIN = "position_p_gain"
    FEEDFORWARD_2ND_GAIN = "feedforward_2nd_gain"
    FEEDFORWARD_1ST_GAIN = "feedforward_1st_gain"
    PRESENT_PWM = "present_pwm"
    CW_COMPLIANCE_MARGIN = "cw_compliance_margin"
    CCW_COMPLIANCE_MARGIN = "ccw_compliance_margin"
    CW_COMPLIANCE_SLOPE = "cw_compliance_slope"
    CCW_COMPLIANCE_SLOPE = "ccw_compliance_slope"
    PUNCH = "punch"


class Access(enum.Enum):
    R = "r"
    RW = "rw"


@dataclass(frozen=True)
class Entry:
    address: int
    size: int
    access: Access
    default: int = 0
    signed: bool = False


class HardwareError(enum.IntFlag):
    """Bits of the X-series Hardware Error Status item."""

    INPUT_VOLTAGE = 1 << 0
    OVERHEATING = 1 << 2
    ENCODER = 1 << 3
    ELECTRICAL_SHOCK = 1 << 4
    OVERLOAD = 1 << 5


@dataclass(frozen=True)
class ControlTable:
    model: str
    model_number: int
    protocol: float
    items: dict[Item, Entry] = field(repr=False)
    size: int = 0
    eeprom_end: int = 0  # first RAM address (torque enable)
    position_resolution: int = 4096
    # units: velocity items in rev/min per unit; current in mA per unit
    velocity_unit_rpm: float = 0.229
    current_unit_ma: float = 2.69

    def entry(self, item: Item) -> Entry:
        try:
            return self.items[item]
        except KeyError:
            raise KeyError(f"{self.model} has no control-table item {item.value!r}; it has: "
                           + ", ".join(i.value for i in self.items)) from None

    def has(self, item: Item) -> bool:
        return item in self.items

    def baud_of(self, value: int) -> int | None:
        """The bit rate (bps) a BAUD_RATE item value sets, or None for a value the firmware does not define."""
        if self.protocol == 2.0:
            return X_SERIES_BAUD.get(int(value))
        return round(AX_BAUD_DIVIDEND / (int(value) + 1)) if 1 <= int(value) <= 254 else None

    def baud_value(self, bps: int) -> int | None:
        """The BAUD_RATE item value that sets ``bps``, or None when the firmware cannot run at it."""
        if self.protocol == 2.0:
            return next((v for v, b in X_SERIES_BAUD.items() if b == bps), None)
        v = round(AX_BAUD_DIVIDEND / bps) - 1
        return v if 1 <= v <= 254 and abs(AX_BAUD_DIVIDEND / (v + 1) - bps) / bps < AX_BAUD_TOLERANCE else None


R, RW = Access.R, Access.RW

# BAUD_RATE item (X-series e-manual, item 8): value -> bps
X_SERIES_BAUD = {0: 9600, 1: 57_600, 2: 115_200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000,
                 7: 4_500_000}
# AX-12A e-manual, item 4: bps = 2,000,000 / (value + 1); the firmware tolerates a few percent of error
AX_BAUD_DIVIDEND = 2_000_000
AX_BAUD_TOLERANCE = 0.03

_X_SERIES = {
    Item.MODEL_NUMBER: Entry(0, 2, R), Item.FIRMWARE_VERSION: Entry(6, 1, R, 46), Item.ID: Entry(7, 1, RW, 1),
    Item.BAUD_RATE: Entry(8, 1, RW, 1), Item.RETURN_DELAY_TIME: Entry(9, 1, RW, 250), Item.DRIVE_MODE: Entry(10, 1, RW),
    Item.OPERATING_MODE: Entry(11, 1, RW, 3), Item.HOMING_OFFSET: Entry(20, 4, RW, 0, True),
    Item.TEMPERATURE_LIMIT: Entry(31, 1, RW, 80), Item.VELOCITY_LIMIT: Entry(44, 4, RW, 200),
    Item.MAX_POSITION_LIMIT: Entry(48, 4, RW, 4095), Item.MIN_POSITION_LIMIT: Entry(52, 4, RW, 0),
    Item.SHUTDOWN: Entry(63, 1, RW, 52), Item.TORQUE_ENABLE: Entry(64, 1, RW), Item.LED: Entry(65, 1, RW),
    Item.STATUS_RETURN_LEVEL: Entry(68, 1, RW, 2), Item.HARDWARE_ERROR_STATUS: Entry(70, 1, R),
    Item.BUS_WATCHDOG: Entry(98, 1, RW), Item.GOAL_VELOCITY: Entry(104, 4, RW, 0, True),
    Item.PROFILE_ACCELERATION: Entry(108, 4, RW), Item.PROFILE_VELOCITY: Entry(112, 4, RW),
    Item.GOAL_POSITION: Entry(116, 4, RW, 2048, True), Item.MOVING: Entry(122, 1, R),
    Item.PRESENT_CURRENT: Entry(126, 2, R, 0, True), Item.PRESENT_VELOCITY: Entry(128, 4, R, 0, True),
    Item.PRESENT_POSITION: Entry(132, 4, R, 2048, True), Item.PRESENT_INPUT_VOLTAGE: Entry(144, 2, R, 120),
    Item.PRESENT_TEMPERATURE: Entry(146, 1, R, 30),
}

_AX_12A = {
    Item.MODEL_NUMBER: Entry(0, 2, R), Item.FIRMWARE_VERSION: Entry(2, 1, R, 24), Item.ID: Entry(3, 1, RW, 1),
    Item.BAUD_RATE: Entry(4, 1, RW, 1), Item.RETURN_DELAY_TIME: Entry(5, 1, RW, 250),
    Item.CW_ANGLE_LIMIT: Entry(6, 2, RW, 0), Item.CCW_ANGLE_LIMIT: Entry(8, 2, RW, 1023),
    Item.TEMPERATURE_LIMIT: Entry(11, 1, RW, 70), Item.STATUS_RETURN_LEVEL: Entry(16, 1, RW, 2),
    Item.SHUTDOWN: Entry(18, 1, RW, 36), Item.TORQUE_ENABLE: Entry(24, 1, RW), Item.LED: Entry(25, 1, RW),
    Item.GOAL_POSITION: Entry(30, 2, RW, 512), Item.MOVING_SPEED: Entry(32, 2, RW),
    Item.TORQUE_LIMIT: Entry(34, 2, RW, 1023), Item.PRESENT_POSITION: Entry(36, 2, R, 512),
    Item.PRESENT_SPEED: Entry(38, 2, R), Item.PRESENT_LOAD: Entry(40, 2, R), Item.PRESENT_VOLTAGE: Entry(42, 1, R, 120),
    Item.PRESENT_TEMPERATURE: Entry(43, 1, R, 30), Item.MOVING: Entry(46, 1, R),
}

def _x_series(p_gain: int, d_gain: int, pwm_limit: int = 885, **defaults: int) -> dict[Item, Entry]:
    """The X-series table with a model's own initial values (e-manual, "Control Table" of each model)."""
    table = dict(_X_SERIES)
    table.update({
        Item.PWM_LIMIT: Entry(36, 2, RW, pwm_limit), Item.POSITION_D_GAIN: Entry(80, 2, RW, d_gain),
        Item.POSITION_I_GAIN: Entry(82, 2, RW, 0), Item.POSITION_P_GAIN: Entry(84, 2, RW, p_gain),
        Item.FEEDFORWARD_2ND_GAIN: Entry(88, 2, RW, 0), Item.FEEDFORWARD_1ST_GAIN: Entry(90, 2, RW, 0),
        Item.PRESENT_PWM: Entry(124, 2, R, 0, True),
    })
    for name, value in defaults.items():
        item = Item(name)
        e = table[item]
        table[item] = Entry(e.address, e.size, e.access, value, e.signed)
    return table


# AX-12A compliance (e-manual): margins 1 tick, slopes 32 ticks, punch 32.
_AX_12A.update({Item.CW_COMPLIANCE_MARGIN: Entry(26, 1, RW, 1), Item.CCW_COMPLIANCE_MARGIN: Entry(27, 1, RW, 1),
                Item.CW_COMPLIANCE_SLOPE: Entry(28, 1, RW, 32), Item.CCW_COMPLIANCE_SLOPE: Entry(29, 1, RW, 32),
                Item.PUNCH: Entry(48, 2, RW, 32)})

# Initial values from each model's e-manual page: XM430-W350 P 800 D 0, velocity limit 350, current limit 1193;
# XL430-W250 P 640 D 4000, velocity limit 265, temperature limit 72; XL330-M288 P 400 D 0, velocity limit 445,
# temperature limit 70.
CONTROL_TABLES: dict[str, ControlTable] = {
    "XM430-W350": ControlTable("XM430-W350", 1020, 2.0, _x_series(800, 0, velocity_limit=350), 147, 64),
    "XL430-W250": ControlTable("XL430-W250", 1060, 2.0,
                               _x_series(640, 4000, velocity_limit=265, temperature_limit=72), 147, 64),
    "XL330-M288": ControlTable("XL330-M288", 1200, 2.0,
                               _x_series(400, 0, velocity_limit=445, temperature_limit=70), 147, 64),
    "AX-12A": ControlTable("AX-12A", 12, 1.0, _AX_12A, 50, 24, position_resolution=1024, velocity_unit_rpm=0.111),
}


def control_table(model: str) -> ControlTable:
    try:
        return CONTROL_TABLES[model]
    except KeyError:
        raise KeyError(f"unknown Dynamixel model {model!r}; known: {', '.join(CONTROL_TABLES)}") from None


def model_by_number(number: int) -> ControlTable | None:
    for table in CONTROL_TABLES.values():
        if table.model_number == number:
            return table
    return None
