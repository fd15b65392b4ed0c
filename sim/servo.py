"""A simulated Dynamixel servo: control-table memory with the real addresses, and a motion model.

The memory holds every item of the model's e-manual table at its initial value, with the firmware's rules:
read-only items, EEPROM writable only as the series allows (X: torque off; AX-12A: unless locked), indirect
addresses (Indirect Data n reads and writes the byte Indirect Address n names), and goals kept within the position
limits, or within +-256 turns in Extended Position Control Mode, where the Clear instruction drops the turn count.

Position modes only: the goal is tracked with the profile velocity and acceleration
(trapezoidal, as the real firmware does), then a first-order lag; present current
grows with acceleration and a constant load, the temperature with the current squared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from drivers.control_table import EXTENDED_POSITION_RANGE, ControlTable, HardwareError, Item, OperatingMode

__all__ = ["SimServo", "MotionModel", "FirmwareState"]


class FirmwareState(NamedTuple):
    """A servo's firmware inputs at one instant: torque, goal (ticks), the profile's velocity (ticks/s) and
    acceleration (ticks/s²; inf where the profile is off), and the controller's four settings: X series P, I, D
    gains and PWM limit; AX series compliance margin, slope, punch and torque limit."""

    torque_on: bool
    goal_ticks: float
    profile_velocity_ticks_s: float
    profile_acceleration_ticks_s2: float
    gain_a: int
    gain_b: int
    gain_c: int
    gain_d: int


@dataclass
class MotionModel:
    lag_s: float = 0.02  # first-order lag of the present position behind the profile
    load_current_ma: float = 120.0  # holding a limb against gravity
    current_per_accel_ma: float = 0.01  # per tick/s^2
    stall_current_ma: float = 2300.0
    max_accel_ticks_s2: float = 40000.0  # what the motor manages when the profile asks for "infinite"
    ambient_c: float = 30.0
    heating_c_per_a2_s: float = 1.5
    cooling_per_s: float = 0.01
    default_velocity_ticks_s: float = 2000.0  # when profile velocity and velocity limit are 0


class SimServo:
    def __init__(self, dxl_id: int, table: ControlTable, model: MotionModel | None = None) -> None:
        self.table = table
        self.model = model or MotionModel()
        self._dirty = False
        self._current_ma = 0.0
        self.memory = bytearray(table.size)
        self._layout = {item: (e.address, e.size, e.signed) for item, e in table.items.items()}
        self._readonly = bytearray(table.size)  # 1 where a byte is read-only
        for e in table.items.values():
            if e.access.value == "r":
                self._readonly[e.address:e.address + e.size] = b"\x01" * e.size
        self._registered: tuple[int, bytes] | None = None
        self.locked = False  # AX-12A Lock (47): set once, cleared only by a power cycle (a new SimServo)
        self.uptime_s = 0.0
        # Indirect Data address -> the address of its Indirect Address item, and the spans they cover
        self._indirect = {b.data_start + n: b.address_of(n) for b in table.indirect for n in range(b.count)}
        self._indirect_spans = tuple((b.data_start, b.data_start + b.count) for b in table.indirect)
        self._indirect_address_spans = tuple((b.address_start, b.address_start + 2 * b.count) for b in table.indirect)
        self._id_address = table.entry(Item.ID).address
        goal = table.entry(Item.GOAL_POSITION)
        self._goal_span = (goal.address, goal.address + goal.size)
        self._stale = True  # the control inputs of step() must be re-read from memory
        self.settings_epoch = 0  # counts writes that may change the firmware's settings (not goal writes)
        self._inputs = (False, 0, 0.0, 0.0, 0.0)
        self._limits_cached = (0, 0)
        self._hardware_error = self._status_level = self._return_delay = 0
        self.factory_reset()
        self.write_item(Item.ID, dxl_id)
        self.silent = False
        self.position = float(self.read_item(Item.PRESENT_POSITION))
        self.profile_position = self.position
        self.velocity = 0.0
        self.temperature = self.model.ambient_c
        self.watchdog_idle_s = 0.0
        self.pwm_share = 0.0  # the duty the controller applies, in [-1, 1] (with a physics twin)

    # -- memory -----------------------------------------------------------------------------
    def factory_reset(self, keep_id: bool = False, keep_baud: bool = False) -> None:
        """Every item back to the firmware's default (the baud rate too: X-series 57,600 bps) but the ID and the baud
        rate when asked (Protocol 2.0 Factory Reset parameter 0x01: all but the ID; 0x02: all but ID and baud)."""
        kept = {item: self.read_item(item) for item, keep in ((Item.ID, keep_id), (Item.BAUD_RATE, keep_baud))
                if keep and self.table.has(item)}
        self.memory[:] = bytes(self.table.size)
        for item, entry in self.table.items.items():
            value = self.table.model_number if item is Item.MODEL_NUMBER else entry.default
            self._put(entry.address, entry.size, value)
        for b in self.table.indirect:  # Indirect Address n names Indirect Data n at the factory
            for n in range(b.count):
                self._put(b.address_of(n), 2, b.data_start + n)
        for item, value in kept.items():
            entry = self.table.entry(item)
            self._put(entry.address, entry.size, value)

    def _put(self, address: int, size: int, value: int) -> None:
        self._stale = True
        self.settings_epoch += 1
        self.memory[address:address + size] = int(value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

    @property
    def registered(self) -> tuple[int, bytes] | None:
        """The write a REG_WRITE left for ACTION (the Registered Instruction item says whether there is one)."""
        return self._registered

    @registered.setter
    def registered(self, value: tuple[int, bytes] | None) -> None:
        self._registered = value
        if self.table.has(Item.REGISTERED_INSTRUCTION):
            self._set_present(Item.REGISTERED_INSTRUCTION, 0 if value is None else 1)

    @property
    def id(self) -> int:
        return self.memory[self._id_address]

    def read_item(self, item: Item) -> int:
        """An item's value as the host would read it (present values brought up to date first)."""
        if self._dirty:
            self._publish()
        return self._get(item)

    def raw_item(self, item: Item) -> int:
        """An item's value as stored (present values may lag until the next read)."""
        return self._get(item)

    def _get(self, item: Item) -> int:
        address, size, signed = self._layout[item]
        raw = int.from_bytes(self.memory[address:address + size], "little")
        if signed and raw >= 1 << (8 * size - 1):
            raw -= 1 << (8 * size)
        return raw

    def _set_present(self, item: Item, value: int) -> None:
        """Write a present-value item (read-only to the host, never an input of step())."""
        address, size, _ = self._layout[item]
        self.memory[address:address + size] = int(value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

    def write_item(self, item: Item, value: int) -> None:
        self._stale = True
        self.settings_epoch += 1
        address, size, _ = self._layout[item]
        self.memory[address:address + size] = int(value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

    def read(self, address: int, length: int) -> bytes | None:
        if self._dirty:
            self._publish()
        if address < 0 or address + length > self.table.size:
            return None
        data = bytes(self.memory[address:address + length])
        for lo, hi in self._indirect_spans:
            if address < hi and lo < address + length:  # Indirect Data: the bytes the indirect addresses name
                out = bytearray(data)
                for a in range(max(lo, address), min(hi, address + length)):
                    target = int.from_bytes(self.memory[self._indirect[a]:self._indirect[a] + 2], "little")
                    out[a - address] = self.memory[target] if 0 <= target < self.table.size else 0
                data = bytes(out)
        return data

    def write(self, address: int, data: bytes) -> str:
        """Write from the wire. Returns "" or the reason it was refused ("range", "access", "eeprom", "watchdog")."""
        if address == self._goal_span[0] and address + len(data) == self._goal_span[1]:
            return self._write_goal(data)
        if address < 0 or address + len(data) > self.table.size:
            return "range"
        if any(address < hi and lo < address + len(data) for lo, hi in self._indirect_spans):
            return self._write_indirect(address, data)
        torque = self._get(Item.TORQUE_ENABLE)
        if self._readonly.find(1, address, address + len(data)) >= 0:
            return "access"
        t = self.table
        if address < t.eeprom_end and (torque and t.eeprom_needs_torque_off):
            return "access"
        if self.locked and t.lock_keeps_writable is not None and not (
                t.lock_keeps_writable[0] <= address and address + len(data) - 1 <= t.lock_keeps_writable[1]):
            return "access"
        for lo, hi in self._indirect_address_spans:  # an indirect address names a byte of the RAM area
            if address < hi and lo < address + len(data):
                return self._write_indirect_addresses(address, data, lo, hi)
        if self.table.has(Item.BUS_WATCHDOG) and self._get(Item.BUS_WATCHDOG) == 0xFF:
            goal = self.table.entry(Item.GOAL_POSITION)
            if address <= goal.address < address + len(data):
                return "watchdog"
        if self.hardware_error():
            te = self.table.entry(Item.TORQUE_ENABLE)
            if address <= te.address < address + len(data) and data[te.address - address] == 1:
                return "access"  # torque cannot come back while a hardware error stands (reboot clears it)
        self.memory[address:address + len(data)] = data
        if t.has(Item.LOCK) and address <= t.entry(Item.LOCK).address < address + len(data) and \
                self._get(Item.LOCK):
            self.locked = True
        if not (self._goal_span[0] <= address and address + len(data) <= self._goal_span[1]):
            self._stale = True  # anything but a goal write may change step()'s inputs
            self.settings_epoch += 1
        if self.table.has(Item.GOAL_POSITION):
            goal = self.table.entry(Item.GOAL_POSITION)
            if address <= goal.address < address + len(data):
                lo, hi = self._limits()
                g = self._get(Item.GOAL_POSITION)
                if not lo <= g <= hi:  # the firmware refuses goals outside its position limits
                    self.write_item(Item.GOAL_POSITION, min(max(g, lo), hi))
                    return "limit"
        return ""

    def _write_indirect(self, address: int, data: bytes) -> str:
        """A write that covers Indirect Data: each such byte goes where its indirect address points, as runs of
        consecutive targets (so that a 4-byte goal through four indirect bytes is one write, checked as one)."""
        runs: list[tuple[int, bytearray]] = []
        for k, b in enumerate(data):
            a = address + k
            if a in self._indirect:
                target = int.from_bytes(self.memory[self._indirect[a]:self._indirect[a] + 2], "little")
            else:
                target = a
            if runs and runs[-1][0] + len(runs[-1][1]) == target:
                runs[-1][1].append(b)
            else:
                runs.append((target, bytearray([b])))
        worst = ""
        for target, chunk in runs:
            if any(target < hi and lo < target + len(chunk) for lo, hi in self._indirect_spans):
                why = "access"  # an indirect address pointing at indirect data: the firmware does not chain them
            else:
                why = self.write(target, bytes(chunk))
            worst = worst or why
        return worst

    def _write_indirect_addresses(self, address: int, data: bytes, lo: int, hi: int) -> str:
        """Indirect Address items take 64 (the RAM area) .. the table's last address (e-manual: 64 ~ 661)."""
        merged = bytearray(self.memory[lo:hi])
        merged[max(address, lo) - lo:min(address + len(data), hi) - lo] = data[max(address, lo) - address:
                                                                             min(address + len(data), hi) - address]
        first = max(address, lo) - lo
        last = min(address + len(data), hi) - lo
        for n in range(first // 2, (last + 1) // 2):
            value = int.from_bytes(merged[2 * n:2 * n + 2], "little")
            if not self.table.eeprom_end <= value < self.table.size:
                return "range"
        self.memory[address:address + len(data)] = data
        return ""

    def clear_multi_turn(self) -> bool:
        """The Clear instruction: the present position back within one turn (0..4095), the goal with it so that the
        servo stays where it is. Refused (False) while it moves."""
        if self._dirty:
            self._publish()
        if self._get(Item.MOVING):
            return False
        turn = self.table.position_resolution
        shift = math.floor(self.position / turn) * turn
        self.position -= shift
        self.profile_position -= shift
        self.write_item(Item.GOAL_POSITION, int(round(self._get(Item.GOAL_POSITION) - shift)))
        self._dirty = True
        return True

    def _write_goal(self, data: bytes) -> str:
        """The every-cycle case of write(): exactly the goal position (RAM, writable, no side effects)."""
        if self._stale:
            self._read_inputs()
        if self._inputs[1] == 0xFF:
            return "watchdog"
        self.memory[self._goal_span[0]:self._goal_span[1]] = data
        lo, hi = self._limits_cached
        g = self._get(Item.GOAL_POSITION)
        if not lo <= g <= hi:  # the firmware refuses goals outside its position limits
            self.write_item(Item.GOAL_POSITION, min(max(g, lo), hi))
            return "limit"
        return ""

    def _limits(self) -> tuple[int, int]:
        if self.table.has(Item.MIN_POSITION_LIMIT):
            if self._get(Item.OPERATING_MODE) == OperatingMode.EXTENDED_POSITION:  # the limits do not apply
                return EXTENDED_POSITION_RANGE
            return self._get(Item.MIN_POSITION_LIMIT), self._get(Item.MAX_POSITION_LIMIT)
        return self._get(Item.CW_ANGLE_LIMIT), self._get(Item.CCW_ANGLE_LIMIT)

    def hardware_error(self) -> int:
        return self.settings()[0]

    def raise_hardware_error(self, bits: HardwareError) -> None:
        if self.table.has(Item.HARDWARE_ERROR_STATUS):
            self.write_item(Item.HARDWARE_ERROR_STATUS, self.hardware_error() | int(bits))
        self.write_item(Item.TORQUE_ENABLE, 0)

    def reboot(self) -> None:
        if self.table.has(Item.HARDWARE_ERROR_STATUS):
            self.write_item(Item.HARDWARE_ERROR_STATUS, 0)
        self.write_item(Item.TORQUE_ENABLE, 0)
        if self.table.has(Item.BUS_WATCHDOG):
            self.write_item(Item.BUS_WATCHDOG, 0)
        self.velocity = 0.0
        self.registered = None
        if self.table.has(Item.OPERATING_MODE) and self._get(Item.OPERATING_MODE) != OperatingMode.EXTENDED_POSITION:
            self.position %= self.table.position_resolution  # a reboot forgets the turns outside extended mode
        self.profile_position = self.position
        self._dirty = True

    def move_by_hand(self, position_ticks: float) -> None:
        """An outside force puts the output shaft here (a person moving a released limb)."""
        self.position = self.profile_position = float(position_ticks)
        self.velocity = 0.0
        self._dirty = True

    def heard_from_host(self) -> None:
        self.watchdog_idle_s = 0.0

    # -- motion ---------------------------------------------------------------------------------
    def _read_inputs(self) -> tuple[bool, int, float, float, float]:
        """What step() and the wire need from the control table, re-read only after a write that may change it
        (a goal write cannot; goal writes come every cycle, the others rarely)."""
        t = self.table
        self._stale = False
        self._inputs = (self._get(Item.TORQUE_ENABLE) == 1,
                        self._get(Item.BUS_WATCHDOG) if t.has(Item.BUS_WATCHDOG) else 0,
                        self._velocity_limit_ticks_s(), self._accel_limit_ticks_s2(),
                        float(self._get(Item.TEMPERATURE_LIMIT)))
        self._limits_cached = self._limits()
        self._hardware_error = self._get(Item.HARDWARE_ERROR_STATUS) if t.has(Item.HARDWARE_ERROR_STATUS) else 0
        self._status_level = self._get(Item.STATUS_RETURN_LEVEL)
        self._return_delay = self._get(Item.RETURN_DELAY_TIME)
        return self._inputs

    def settings(self) -> tuple[int, int, int]:
        """(hardware error status, status return level, return delay) as the firmware holds them now."""
        if self._stale:
            self._read_inputs()
        return self._hardware_error, self._status_level, self._return_delay

    def watchdog_step(self, dt: float) -> None:
        """The bus watchdog: with torque on and no packet for longer than its setting, it trips and the servo
        stops where it is (Goal Position := Present Position, later goal writes refused until it is cleared)."""
        torque, wd = (self._read_inputs() if self._stale else self._inputs)[:2]
        if wd and torque and 0 < wd < 0xFF:
            self.watchdog_idle_s += dt
            if self.watchdog_idle_s > wd * 0.020:
                self.write_item(Item.BUS_WATCHDOG, 0xFF)
                self.write_item(Item.GOAL_POSITION, int(round(self.position)))
                self.profile_position = self.position
                self.velocity = 0.0

    def heat(self, dt: float, current_ma: float) -> None:
        """The winding's temperature over ``dt`` at ``current_ma``; past the limit the servo stops (overheating)."""
        m = self.model
        torque, temperature_limit = self._inputs[0], self._inputs[4]
        self.temperature += dt * (m.heating_c_per_a2_s * (current_ma / 1000.0) ** 2
                                  - m.cooling_per_s * (self.temperature - m.ambient_c))
        self._current_ma = current_ma
        self._dirty = True
        if torque and self.temperature > temperature_limit:
            self.raise_hardware_error(HardwareError.OVERHEATING)

    def firmware(self) -> FirmwareState:
        """What the firmware's profile and controller use now, from the control table."""
        torque, _, _, _, _ = self._read_inputs() if self._stale else self._inputs
        t = self.table
        pv = self._get(Item.PROFILE_VELOCITY) if t.has(Item.PROFILE_VELOCITY) else self._get(Item.MOVING_SPEED)
        pa = self._get(Item.PROFILE_ACCELERATION) if t.has(Item.PROFILE_ACCELERATION) else 0
        ticks_per_rev = t.position_resolution * (360.0 / 300.0 if t.position_resolution == 1024 else 1.0)
        v = pv * t.velocity_unit_rpm * ticks_per_rev / 60.0 if pv > 0 else math.inf
        a = pa * 214.577 * t.position_resolution / 3600.0 if pa > 0 else math.inf
        if t.has(Item.POSITION_P_GAIN):
            gains = (self._get(Item.POSITION_P_GAIN), self._get(Item.POSITION_I_GAIN), self._get(Item.POSITION_D_GAIN),
                     self._get(Item.PWM_LIMIT))
        else:  # AX series: compliance margin, slope, punch, torque limit (the CW side; CCW is taken equal)
            gains = (self._get(Item.CW_COMPLIANCE_MARGIN), self._get(Item.CW_COMPLIANCE_SLOPE), self._get(Item.PUNCH),
                     self._get(Item.TORQUE_LIMIT))
        return FirmwareState(bool(torque), float(self._get(Item.GOAL_POSITION)), v, a, *gains)

    def goal_ticks(self) -> float:
        return float(self._get(Item.GOAL_POSITION))

    def set_from_body(self, position_ticks: float, velocity_ticks_s: float, pwm_share: float) -> None:
        """The output shaft's state as the physics twin computed it (the present values a read returns)."""
        self.position = float(position_ticks)
        self.velocity = float(velocity_ticks_s)
        self.pwm_share = float(pwm_share)
        self._dirty = True

    def step(self, dt: float) -> None:
        if dt <= 0:
            return
        self.uptime_s += dt
        m = self.model
        torque, wd, vmax, amax, temperature_limit = self._read_inputs() if self._stale else self._inputs
        if wd:
            self.watchdog_step(dt)
        accel = 0.0
        if torque:
            goal = float(self._get(Item.GOAL_POSITION))
            err = goal - self.profile_position
            stop_dist = self.velocity**2 / (2 * amax) if math.isfinite(amax) else 0.0
            direction = math.copysign(1.0, err) if err != 0 else 0.0
            if abs(err) <= stop_dist and self.velocity * direction > 0:
                target_v = 0.0
            else:
                target_v = direction * vmax
            dv = target_v - self.velocity
            max_dv = amax * dt
            if abs(dv) > max_dv:
                dv = math.copysign(max_dv, dv)
            new_v = self.velocity + dv
            new_p = self.profile_position + new_v * dt
            if (goal - new_p) * direction <= 0:  # reached or passed the goal this step
                new_p, new_v = goal, 0.0
            accel = (new_v - self.velocity) / dt
            self.velocity, self.profile_position = new_v, new_p
            alpha = 1.0 - math.exp(-dt / m.lag_s)
            self.position += alpha * (self.profile_position - self.position)
        else:
            self.velocity = 0.0
            self.profile_position = self.position
        current = min((m.load_current_ma if torque else 0.0) + m.current_per_accel_ma * abs(accel), m.stall_current_ma)
        self.heat(dt, current)

    def _velocity_limit_ticks_s(self) -> float:
        t = self.table
        ticks_per_rev = t.position_resolution * (360.0 / 300.0 if t.position_resolution == 1024 else 1.0)
        unit = t.velocity_unit_rpm * ticks_per_rev / 60.0
        pv = self._get(Item.PROFILE_VELOCITY) if t.has(Item.PROFILE_VELOCITY) else self._get(Item.MOVING_SPEED)
        limit = self._get(Item.VELOCITY_LIMIT) if t.has(Item.VELOCITY_LIMIT) else 0
        v = pv if pv > 0 else limit
        return v * unit if v > 0 else self.model.default_velocity_ticks_s

    def _accel_limit_ticks_s2(self) -> float:
        t = self.table
        if not t.has(Item.PROFILE_ACCELERATION):
            return self.model.max_accel_ticks_s2
        pa = self._get(Item.PROFILE_ACCELERATION)
        # unit: 214.577 rev/min^2
        return pa * 214.577 * t.position_resolution / 3600.0 if pa > 0 else self.model.max_accel_ticks_s2

    def _publish(self) -> None:
        """Write the motion state into the present-value items."""
        self._dirty = False
        current_ma = self._current_ma
        t = self.table
        self._set_present(Item.PRESENT_POSITION, int(round(self.position)))
        ticks_per_rev = t.position_resolution * (360.0 / 300.0 if t.position_resolution == 1024 else 1.0)
        v_units = int(round(self.velocity / (t.velocity_unit_rpm * ticks_per_rev / 60.0)))
        goal = self._get(Item.GOAL_POSITION)
        moving = abs(self.velocity) > 1.0 or abs(goal - self.position) > 2.0
        self._set_present(Item.MOVING, 1 if (moving and self._get(Item.TORQUE_ENABLE)) else 0)
        if t.has(Item.REALTIME_TICK):  # a millisecond clock that wraps at 32,767
            self._set_present(Item.REALTIME_TICK, int(self.uptime_s * 1000.0) % 32768)
            self._set_present(Item.POSITION_TRAJECTORY, int(round(self.profile_position)))
            self._set_present(Item.VELOCITY_TRAJECTORY, int(round(self.velocity / (t.velocity_unit_rpm * ticks_per_rev
                                                                                    / 60.0))))
            in_position = abs(goal - self.position) <= 2.0
            self._set_present(Item.MOVING_STATUS, (1 if in_position else 0) | (2 if moving else 0))
        self._set_present(Item.PRESENT_TEMPERATURE, int(round(self.temperature)))
        if t.has(Item.PRESENT_PWM):
            self._set_present(Item.PRESENT_PWM, int(round(self.pwm_share * 885)))
        if t.has(Item.PRESENT_VELOCITY):
            self._set_present(Item.PRESENT_VELOCITY, v_units)
            self._set_present(Item.PRESENT_CURRENT, int(round(current_ma / t.current_unit_ma)))
        else:
            self._set_present(Item.PRESENT_SPEED, min(abs(v_units), 1023) | (1024 if v_units < 0 else 0))
            self._set_present(Item.PRESENT_LOAD, min(int(current_ma / 2), 1023))
