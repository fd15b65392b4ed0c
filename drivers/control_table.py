"""Control tables of the supported Dynamixel models, as data, in one place.

Items are keyed by :class:`Item`; each model maps the items it has to (address,
size in bytes, access). Addresses below the torque-enable item are EEPROM, writable
only with torque off.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

__all__ = ["Item", "Access", "Entry", "ControlTable", "CONTROL_TABLES", "control_table", "model_by_number",
           "HardwareError", "X_SERIES_BAUD", "IndirectBlock", "OperatingMode", "EXTENDED_POSITION_RANGE",
           "CLEAR_MULTI_TURN_PARAMS"]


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
    # the rest of each e-manual table: modelled so that a client reads the firmware's values, not zeros
    MODEL_INFORMATION = "model_information"
    SECONDARY_ID = "secondary_id"
    PROTOCOL_TYPE = "protocol_type"
    MOVING_THRESHOLD = "moving_threshold"
    MAX_VOLTAGE_LIMIT = "max_voltage_limit"
    MIN_VOLTAGE_LIMIT = "min_voltage_limit"
    STARTUP_CONFIGURATION = "startup_configuration"
    PWM_SLOPE = "pwm_slope"
    REGISTERED_INSTRUCTION = "registered_instruction"
    VELOCITY_I_GAIN = "velocity_i_gain"
    VELOCITY_P_GAIN = "velocity_p_gain"
    GOAL_PWM = "goal_pwm"
    GOAL_CURRENT = "goal_current"
    REALTIME_TICK = "realtime_tick"
    MOVING_STATUS = "moving_status"
    VELOCITY_TRAJECTORY = "velocity_trajectory"
    POSITION_TRAJECTORY = "position_trajectory"
    BACKUP_READY = "backup_ready"
    MAX_TORQUE = "max_torque"
    ALARM_LED = "alarm_led"
    LOCK = "lock"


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


@dataclass(frozen=True)
class IndirectBlock:
    """Indirect Address n (2 bytes each from ``address_start``) names the byte that Indirect Data n (1 byte each from
    ``data_start``) reads and writes; at the factory Indirect Address n names Indirect Data n itself (e-manual,
    "Indirect Address")."""

    address_start: int
    data_start: int
    count: int

    def address_of(self, n: int) -> int:
        """The control-table address of Indirect Address n (0-based within the block)."""
        return self.address_start + 2 * n


class OperatingMode(enum.IntEnum):
    """X series item 11 (e-manual "Operating Mode"); the simulator moves in the position modes."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16


# Extended Position Control Mode: goals within +-256 revolutions (e-manual, "Goal Position")
EXTENDED_POSITION_RANGE = (-1_048_575, 1_048_575)
# Clear instruction (Protocol 2.0, 0x10): parameter 1 = 0x01 clears the multi-turn count, then this fixed key
CLEAR_MULTI_TURN_PARAMS = bytes([0x01, 0x44, 0x58, 0x4C, 0x22])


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
    indirect: tuple[IndirectBlock, ...] = ()
    # EEPROM rules (e-manual): X series write EEPROM only with torque off; the AX-12A at any time, unless Lock (47)
    # is set, which leaves only addresses 24-35 writable until the power is cycled
    eeprom_needs_torque_off: bool = True
    lock_keeps_writable: tuple[int, int] | None = None  # (first, last) address writable while locked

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

# X series at firmware v46 (e-manual control tables of the XM430-W350, XL430-W250 and XL330-M288; the v46 layout has
# Startup Configuration at 60 where older XM430 firmware had an Acceleration Limit at 40). Items a model lacks or
# sets differently are changed in _x_series().
_X_SERIES = {
    Item.MODEL_NUMBER: Entry(0, 2, R), Item.MODEL_INFORMATION: Entry(2, 4, R), Item.FIRMWARE_VERSION: Entry(6, 1, R, 46),
    Item.ID: Entry(7, 1, RW, 1), Item.BAUD_RATE: Entry(8, 1, RW, 1), Item.RETURN_DELAY_TIME: Entry(9, 1, RW, 250),
    Item.DRIVE_MODE: Entry(10, 1, RW), Item.OPERATING_MODE: Entry(11, 1, RW, 3), Item.SECONDARY_ID: Entry(12, 1, RW, 255),
    Item.PROTOCOL_TYPE: Entry(13, 1, RW, 2), Item.HOMING_OFFSET: Entry(20, 4, RW, 0, True),
    Item.MOVING_THRESHOLD: Entry(24, 4, RW, 10), Item.TEMPERATURE_LIMIT: Entry(31, 1, RW, 80),
    Item.MAX_VOLTAGE_LIMIT: Entry(32, 2, RW, 160), Item.MIN_VOLTAGE_LIMIT: Entry(34, 2, RW, 95),
    Item.VELOCITY_LIMIT: Entry(44, 4, RW, 200),
    Item.MAX_POSITION_LIMIT: Entry(48, 4, RW, 4095), Item.MIN_POSITION_LIMIT: Entry(52, 4, RW, 0),
    Item.STARTUP_CONFIGURATION: Entry(60, 1, RW, 0),
    Item.SHUTDOWN: Entry(63, 1, RW, 52), Item.TORQUE_ENABLE: Entry(64, 1, RW), Item.LED: Entry(65, 1, RW),
    Item.STATUS_RETURN_LEVEL: Entry(68, 1, RW, 2), Item.REGISTERED_INSTRUCTION: Entry(69, 1, R),
    Item.HARDWARE_ERROR_STATUS: Entry(70, 1, R),
    Item.BUS_WATCHDOG: Entry(98, 1, RW), Item.GOAL_PWM: Entry(100, 2, RW, 885, True),
    Item.GOAL_VELOCITY: Entry(104, 4, RW, 0, True),
    Item.PROFILE_ACCELERATION: Entry(108, 4, RW), Item.PROFILE_VELOCITY: Entry(112, 4, RW),
    Item.GOAL_POSITION: Entry(116, 4, RW, 2048, True), Item.REALTIME_TICK: Entry(120, 2, R),
    Item.MOVING: Entry(122, 1, R), Item.MOVING_STATUS: Entry(123, 1, R),
    Item.PRESENT_CURRENT: Entry(126, 2, R, 0, True), Item.PRESENT_VELOCITY: Entry(128, 4, R, 0, True),
    Item.PRESENT_POSITION: Entry(132, 4, R, 2048, True), Item.VELOCITY_TRAJECTORY: Entry(136, 4, R, 0, True),
    Item.POSITION_TRAJECTORY: Entry(140, 4, R, 2048, True), Item.PRESENT_INPUT_VOLTAGE: Entry(144, 2, R, 120),
    Item.PRESENT_TEMPERATURE: Entry(146, 1, R, 30), Item.BACKUP_READY: Entry(147, 1, R),
}
# Indirect Address 1-28 at 168 (data at 224) and 29-56 at 578 (data at 634); the XL330 has 1-20 (data at 208)
_X_INDIRECT = (IndirectBlock(168, 224, 28), IndirectBlock(578, 634, 28))
_XL330_INDIRECT = (IndirectBlock(168, 208, 20),)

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
    # the rest of the AX-12A's table (e-manual): voltage limits 6.0-14.0 V, max torque, alarm LED, registered, lock
    Item.MIN_VOLTAGE_LIMIT: Entry(12, 1, RW, 60), Item.MAX_VOLTAGE_LIMIT: Entry(13, 1, RW, 140),
    Item.MAX_TORQUE: Entry(14, 2, RW, 1023), Item.ALARM_LED: Entry(17, 1, RW, 36),
    Item.REGISTERED_INSTRUCTION: Entry(44, 1, R), Item.LOCK: Entry(47, 1, RW),
}

def _x_series(p_gain: int, d_gain: int, velocity_i: int, velocity_p: int, pwm_limit: int = 885,
              current_limit: int | None = 1193, **defaults: int) -> dict[Item, Entry]:
    """The X-series table with a model's own initial values (e-manual, "Control Table" of each model)."""
    table = dict(_X_SERIES)
    table.update({
        Item.PWM_LIMIT: Entry(36, 2, RW, pwm_limit), Item.VELOCITY_I_GAIN: Entry(76, 2, RW, velocity_i),
        Item.VELOCITY_P_GAIN: Entry(78, 2, RW, velocity_p), Item.POSITION_D_GAIN: Entry(80, 2, RW, d_gain),
        Item.POSITION_I_GAIN: Entry(82, 2, RW, 0), Item.POSITION_P_GAIN: Entry(84, 2, RW, p_gain),
        Item.FEEDFORWARD_2ND_GAIN: Entry(88, 2, RW, 0), Item.FEEDFORWARD_1ST_GAIN: Entry(90, 2, RW, 0),
        Item.PRESENT_PWM: Entry(124, 2, R, 0, True),
    })
    if current_limit is not None:  # the XL430 has no current sensing: no Current Limit, no Goal Current
        table[Item.CURRENT_LIMIT] = Entry(38, 2, RW, current_limit)
        table[Item.GOAL_CURRENT] = Entry(102, 2, RW, 0, True)
    for name, value in defaults.items():
        item = Item(name)
        e = table[item]
        table[item] = Entry(e.address, e.size, e.access, value, e.signed)
    return table


# AX-12A compliance (e-manual): margins 1 tick, slopes 32 ticks, punch 32.
_AX_12A.update({Item.CW_COMPLIANCE_MARGIN: Entry(26, 1, RW, 1), Item.CCW_COMPLIANCE_MARGIN: Entry(27, 1, RW, 1),
                Item.CW_COMPLIANCE_SLOPE: Entry(28, 1, RW, 32), Item.CCW_COMPLIANCE_SLOPE: Entry(29, 1, RW, 32),
                Item.PUNCH: Entry(48, 2, RW, 32)})

# Initial values from each model's e-manual page: XM430-W350 position P 800 D 0, velocity PI 1920 / 100, velocity
# limit 350, current limit 1193; XL430-W250 P 640 D 4000, velocity PI 1000 / 100, velocity limit 265, temperature
# limit 72, voltage limits 14.0 / 6.0 V, no current limit; XL330-M288 P 400 D 0, velocity PI 1600 / 180, velocity
# limit 445, temperature limit 70, voltage limits 7.0 / 3.5 V, current limit 1750 (1 mA units), shutdown 53, PWM
# slope 140, 20 indirect addresses.
_XL330 = _x_series(400, 0, 1600, 180, current_limit=1750, velocity_limit=445, temperature_limit=70,
                   max_voltage_limit=70, min_voltage_limit=35, shutdown=53)
_XL330[Item.PWM_SLOPE] = Entry(62, 1, RW, 140)
CONTROL_TABLES: dict[str, ControlTable] = {
    "XM430-W350": ControlTable("XM430-W350", 1020, 2.0, _x_series(800, 0, 1920, 100, velocity_limit=350), 662, 64,
                               indirect=_X_INDIRECT),
    "XL430-W250": ControlTable("XL430-W250", 1060, 2.0,
                               _x_series(640, 4000, 1000, 100, current_limit=None, velocity_limit=265,
                                         temperature_limit=72, max_voltage_limit=140, min_voltage_limit=60),
                               662, 64, indirect=_X_INDIRECT),
    "XL330-M288": ControlTable("XL330-M288", 1200, 2.0, _XL330, 228, 64, current_unit_ma=1.0,
                               indirect=_XL330_INDIRECT),
    "AX-12A": ControlTable("AX-12A", 12, 1.0, _AX_12A, 50, 24, position_resolution=1024, velocity_unit_rpm=0.111,
                           eeprom_needs_torque_off=False, lock_keeps_writable=(24, 35)),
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
