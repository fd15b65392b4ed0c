"""The simulated bus: servos behind one wire, answering Protocol 1.0 or 2.0 byte for byte.

``SimBus.transact(data, now)`` takes the bytes the host wrote and returns the status
bytes with the simulated time at which each reply is complete on the wire (with
``wire_timing``: bytes x 10 bits / baud plus each servo's return delay). Faults can be
injected: dropped or corrupted status packets at a rate, silent servos, hardware
errors, and a port that vanishes.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from drivers.control_table import CLEAR_MULTI_TURN_PARAMS, HardwareError, Item, control_table

from . import protocol as pr
from .motors import motor_spec
from .servo import MotionModel, SimServo

__all__ = ["SimBus", "Faults", "PortVanished", "Body", "InjectedFault"]

BITS_PER_BYTE = 10
CONTROL_PERIOD_S = 0.001  # the servos' control loop
MAX_STEPS = 50
RETURN_DELAY_UNIT_S = 2e-6


class PortVanished(OSError):
    """The simulated USB adapter was unplugged."""


@dataclass
class Faults:
    """Faults the bus injects. The ``*_at_s`` ones strike at a time, in seconds since the bus was made."""

    drop_status_rate: float = 0.0
    corrupt_status_rate: float = 0.0
    silent_ids: set[int] = field(default_factory=set)
    vanished: bool = False
    silent_at_s: dict[int, float] = field(default_factory=dict)  # servo ID -> when it stops answering
    overload_at_s: dict[int, float] = field(default_factory=dict)  # servo ID -> when it reports an overload
    vanish_at_s: float | None = None  # when the port vanishes


class InjectedFault(NamedTuple):
    """A status packet the bus dropped or corrupted: when (bus clock), whose, how."""

    t_s: float
    servo_id: int
    kind: str  # "dropped" or "corrupted"


class Body(Protocol):
    """A physical body behind the servos (the physics twin): it runs their control loops and sets their present
    values."""

    def sync_servos(self, servos: Mapping[int, SimServo]) -> None: ...

    def advance(self, servos: Mapping[int, SimServo], n_steps: int, dt_s: float) -> None: ...


def unloaded_motion(model: str) -> MotionModel:
    """The motion model of an unloaded servo of ``model``: with the profile off it accelerates at its stall torque
    over its output's inertia (sim.motors: the e-manual's stall torque, the armature fitted for MuJoCo Menagerie)."""
    spec = motor_spec(model)
    table = control_table(model)
    ticks_per_rev = table.position_resolution * (360.0 / 300.0 if table.position_resolution == 1024 else 1.0)
    accel_rad_s2 = spec.stall_torque_nm / spec.armature_kg_m2
    return MotionModel(max_accel_ticks_s2=accel_rad_s2 * ticks_per_rev / (2.0 * math.pi))


class SimBus:
    def __init__(self, servos: Iterable[tuple[int, str]], protocol: float = 2.0, baud_rate: int = 1_000_000,
                 clock: Callable[[], float] = time.monotonic, wire_timing: bool = False, seed: int = 0,
                 motion: MotionModel | None = None, body: Body | None = None) -> None:
        self.protocol = protocol
        self.baud_rate = baud_rate
        self.clock = clock
        self.wire_timing = wire_timing
        self.faults = Faults()
        self.rng = random.Random(seed)
        self.servos: dict[int, SimServo] = {}
        for dxl_id, model in servos:
            table = control_table(model)
            if table.protocol != protocol:
                raise ValueError(f"{model} speaks protocol {table.protocol}, the bus is {protocol}")
            self.servos[dxl_id] = SimServo(dxl_id, table, motion or unloaded_motion(model))
            code = table.baud_value(baud_rate)
            if code is None:
                raise ValueError(f"a {model} cannot be set to {baud_rate} baud")
            self.servos[dxl_id].write_item(Item.BAUD_RATE, code)  # the bus's servos are configured at its rate
        self._buffer = bytearray()
        self._last_t = self.t0_s = clock()
        self._wire_busy_until = 0.0  # with wire timing: when the last byte on the wire ends
        self.lock = threading.Lock()
        self.received_packets = 0
        self._host_baud = baud_rate
        self.goal_log: list[tuple[float, int, int]] = []  # (time, id, goal) of every accepted goal write
        self.fault_log: list[InjectedFault] = []  # every status packet the faults dropped or corrupted
        # a person moving the limbs: time since a servo's torque went off -> {id: position in ticks}, applied to
        # servos with torque off (kinesthetic teaching on the simulator)
        self.backdrive: Callable[[float], Mapping[int, float]] | None = None
        self._released_at: dict[int, float] = {}  # when each servo went from torque on to off
        self._held: set[int] = set()  # servos seen with torque on
        self.body = body  # with a body, the servos' motion is physics, stepped at every control period
        if body is not None:
            body.sync_servos(self.servos)

    # -- simulated time ---------------------------------------------------------------------
    def advance(self, now: float | None = None) -> None:
        """Run the servos' control loops up to ``now``, in ticks of CONTROL_PERIOD_S (as the firmware does)."""
        t = self.clock() if now is None else now
        n = int((t - self._last_t) / CONTROL_PERIOD_S)
        if n <= 0:
            return
        if self.body is not None:  # physics: every control period, however long the gap
            for s in self.servos.values():
                s.watchdog_step(n * CONTROL_PERIOD_S)
            self.body.advance(self.servos, n, CONTROL_PERIOD_S)
        else:
            # long gaps are integrated in coarser steps (at most MAX_STEPS per call) to stay cheap
            steps = min(n, MAX_STEPS)
            dt = n * CONTROL_PERIOD_S / steps
            for _ in range(steps):
                for s in self.servos.values():
                    s.step(dt)
        self._last_t += n * CONTROL_PERIOD_S
        if self.backdrive is not None:
            self._apply_backdrive(self._last_t)

    def _apply_backdrive(self, t: float) -> None:
        for dxl_id, s in self.servos.items():
            if s.raw_item(Item.TORQUE_ENABLE):
                self._held.add(dxl_id)
                self._released_at.pop(dxl_id, None)
                continue
            if dxl_id not in self._held:  # never held since boot: nobody released it
                continue
            t0 = self._released_at.setdefault(dxl_id, t)
            assert self.backdrive is not None
            target = self.backdrive(t - t0).get(dxl_id)
            if target is not None:
                s.move_by_hand(float(target))

    def byte_time_s(self) -> float:
        return BITS_PER_BYTE / self.baud_rate

    # -- faults -------------------------------------------------------------------------------
    def inject_hardware_error(self, dxl_id: int, bits: HardwareError = HardwareError.OVERLOAD) -> None:
        self.servos[dxl_id].raise_hardware_error(bits)

    def set_silent(self, dxl_id: int, silent: bool = True) -> None:
        (self.faults.silent_ids.add if silent else self.faults.silent_ids.discard)(dxl_id)

    def _strike_scheduled(self, t: float) -> None:
        """Apply the faults whose time has come (each once)."""
        f, elapsed = self.faults, t - self.t0_s
        for dxl_id, at in list(f.silent_at_s.items()):
            if elapsed >= at:
                f.silent_ids.add(dxl_id)
                del f.silent_at_s[dxl_id]
        for dxl_id, at in list(f.overload_at_s.items()):
            if elapsed >= at and dxl_id in self.servos:
                self.inject_hardware_error(dxl_id, HardwareError.OVERLOAD)
                del f.overload_at_s[dxl_id]
        if f.vanish_at_s is not None and elapsed >= f.vanish_at_s:
            f.vanished, f.vanish_at_s = True, None

    # -- the wire -------------------------------------------------------------------------------
    def transact(self, data: bytes, now: float | None = None, host_baud: int | None = None,
                 ) -> list[tuple[float, bytes]]:
        """Feed host bytes sent at ``host_baud`` (None: at the bus's rate); returns (ready_time, reply bytes) in wire
        order. A servo hears only what is sent at the rate its BAUD_RATE item sets (at another rate the bytes are
        noise to its UART: it neither acts nor answers)."""
        t = self.clock() if now is None else now
        self._host_baud = self.baud_rate if host_baud is None else int(host_baud)
        f = self.faults
        if f.silent_at_s or f.overload_at_s or f.vanish_at_s is not None:
            self._strike_scheduled(t)
        if f.vanished:
            raise PortVanished("the simulated port vanished")
        with self.lock:
            self.advance(t)
            self._buffer.extend(data)
            out: list[tuple[float, bytes]] = []
            # the host's bytes go out once the wire is free, then the replies follow one another
            wire_t = max(t, self._wire_busy_until) + len(data) * self.byte_time_s() if self.wire_timing else t
            while True:
                parse = pr.parse_p2 if self.protocol == 2.0 else pr.parse_p1
                pkt, used, ok = parse(self._buffer)
                if pkt is None:
                    del self._buffer[:used]
                    break
                del self._buffer[:used]
                self.received_packets += 1
                for dxl_id, reply in self._handle(pkt, ok, t):
                    s = self.servos.get(dxl_id)
                    delay = s.settings()[2] * RETURN_DELAY_UNIT_S if s is not None else 0.0
                    if self.wire_timing:
                        wire_t += delay + len(reply) * self.byte_time_s()
                    reply = self._maybe_fault(reply, t)
                    if reply:
                        out.append((wire_t, reply))
            self._wire_busy_until = wire_t
            return out

    def _maybe_fault(self, reply: bytes, t: float) -> bytes:
        """The reply as the faults leave it; each dropped or corrupted one goes into ``fault_log``."""
        sender = reply[4] if self.protocol == 2.0 else reply[2]
        if self.faults.drop_status_rate and self.rng.random() < self.faults.drop_status_rate:
            self.fault_log.append(InjectedFault(t, sender, "dropped"))
            return b""
        if self.faults.corrupt_status_rate and self.rng.random() < self.faults.corrupt_status_rate:
            b = bytearray(reply)
            b[-1] ^= 0x5A
            self.fault_log.append(InjectedFault(t, sender, "corrupted"))
            return bytes(b)
        return reply

    def _hears(self, s: SimServo) -> bool:
        return s.table.baud_of(s.raw_item(Item.BAUD_RATE)) == self._host_baud  # EEPROM: no present values needed

    def _alive(self, dxl_id: int) -> SimServo | None:
        s = self.servos.get(dxl_id)
        if s is None or dxl_id in self.faults.silent_ids or not self._hears(s):
            return None
        return s

    def _status(self, s: SimServo, params: bytes = b"", err: int = 0) -> tuple[int, bytes]:
        if self.protocol == 2.0:
            if s.hardware_error():
                err |= pr.P2_ERR.ALERT
            return s.id, pr.build_p2(s.id, pr.STATUS, params, err)
        hw = 0
        if s.table.has(Item.HARDWARE_ERROR_STATUS) and s.hardware_error() & HardwareError.OVERHEATING:
            hw |= pr.P1_ERR.OVERHEAT
        return s.id, pr.build_p1(s.id, err | hw, params)

    def _level_allows(self, s: SimServo, inst: int) -> bool:
        level = s.settings()[1]
        if inst == pr.INST.PING:
            return True
        if level == 0:
            return False
        if level == 1:
            return inst in (pr.INST.READ, pr.INST.SYNC_READ, pr.INST.BULK_READ, pr.INST.FAST_SYNC_READ,
                            pr.INST.FAST_BULK_READ)
        return True

    def _err(self, kind: str) -> int:
        if self.protocol == 2.0:
            return {"": 0, "range": pr.P2_ERR.RANGE, "access": pr.P2_ERR.ACCESS, "limit": pr.P2_ERR.LIMIT,
                    "watchdog": pr.P2_ERR.RESULT, "length": pr.P2_ERR.LENGTH, "crc": pr.P2_ERR.CRC,
                    "instruction": pr.P2_ERR.INSTRUCTION, "data": pr.P2_ERR.RANGE, "result": pr.P2_ERR.RESULT}[kind]
        return {"": 0, "range": pr.P1_ERR.RANGE, "access": pr.P1_ERR.RANGE, "limit": pr.P1_ERR.ANGLE,
                "watchdog": pr.P1_ERR.RANGE, "length": pr.P1_ERR.RANGE, "crc": pr.P1_ERR.CHECKSUM,
                "instruction": pr.P1_ERR.INSTRUCTION, "data": pr.P1_ERR.RANGE, "result": pr.P1_ERR.RANGE}[kind]

    def _write(self, s: SimServo, address: int, data: bytes, t: float) -> str:
        why = s.write(address, data)
        if not why and s.table.has(Item.GOAL_POSITION):
            g = s.table.entry(Item.GOAL_POSITION)
            if address <= g.address < address + len(data):
                self.goal_log.append((t, s.id, s.raw_item(Item.GOAL_POSITION)))
        return why

    def _handle(self, pkt: pr.Packet, crc_ok: bool, t: float) -> list[tuple[int, bytes]]:
        """Execute one instruction; the replies in the order the servos send them."""
        inst, p = pkt.inst, pkt.params
        broadcast = pkt.id == pr.BROADCAST_ID
        targets = [s for s in self.servos.values() if s.id not in self.faults.silent_ids and self._hears(s)] \
            if broadcast \
            else [s for s in [self._alive(pkt.id)] if s is not None]
        for s in targets:
            s.heard_from_host()
        if not crc_ok:
            return [] if broadcast else [self._status(s, b"", self._err("crc")) for s in targets]
        u16 = (lambda i: p[i] | (p[i + 1] << 8)) if self.protocol == 2.0 else (lambda i: p[i])
        replies: list[tuple[int, bytes]] = []

        # the status return level in force when the instruction arrived decides whether a servo answers
        allowed = {s.id: self._level_allows(s, inst) for s in targets}

        def reply(s: SimServo, params: bytes = b"", err: int = 0) -> None:
            if not broadcast and allowed.get(s.id, False):
                replies.append(self._status(s, params, err))

        if inst == pr.INST.PING:
            for s in sorted(targets, key=lambda x: x.id):
                params = b""
                if self.protocol == 2.0:
                    params = s.table.model_number.to_bytes(2, "little") + bytes([s.read_item(Item.FIRMWARE_VERSION)])
                replies.append(self._status(s, params))
            return replies
        if inst == pr.INST.READ:
            addr, n = (u16(0), u16(2)) if self.protocol == 2.0 else (p[0], p[1])
            for s in targets:
                data = s.read(addr, n)
                reply(s, data or b"", 0 if data is not None else self._err("range"))
            return replies
        if inst in (pr.INST.WRITE, pr.INST.REG_WRITE):
            off = 2 if self.protocol == 2.0 else 1
            addr = u16(0) if self.protocol == 2.0 else p[0]
            for s in targets:
                if inst == pr.INST.WRITE:
                    why = self._write(s, addr, p[off:], t)
                else:
                    s.registered = (addr, p[off:])
                    why = ""
                reply(s, b"", self._err(why))
            return replies
        if inst == pr.INST.ACTION:
            for s in targets:
                if s.registered is not None:
                    self._write(s, s.registered[0], s.registered[1], t)
                    s.registered = None
                reply(s)
            return replies
        if inst == pr.INST.FACTORY_RESET:
            for s in targets:
                keep_id = bool(p) and p[0] in (0x01, 0x02)
                reply(s)
                s.factory_reset(keep_id=keep_id, keep_baud=bool(p) and p[0] == 0x02)
            return replies
        if inst == pr.INST.REBOOT:
            for s in targets:
                s.reboot()
                reply(s)
            return replies
        if inst == pr.INST.CLEAR and self.protocol == 2.0:
            for s in targets:
                if bytes(p) != CLEAR_MULTI_TURN_PARAMS:  # the only Clear the X series has
                    reply(s, b"", self._err("data"))
                elif not s.clear_multi_turn():  # while moving: Result Fail
                    reply(s, b"", self._err("result"))
                else:
                    reply(s)
            return replies
        if inst == pr.INST.SYNC_WRITE:
            if self.protocol == 2.0:
                addr, n, k = u16(0), u16(2), 4
            else:
                addr, n, k = p[0], p[1], 2
            while k + 1 + n <= len(p):
                sv = self._alive(p[k])
                if sv is not None:
                    sv.heard_from_host()
                    self._write(sv, addr, p[k + 1:k + 1 + n], t)
                k += 1 + n
            return []
        if inst in (pr.INST.SYNC_READ, pr.INST.FAST_SYNC_READ) and self.protocol == 2.0:
            addr, n = u16(0), u16(2)
            ids = list(p[4:])
            if inst == pr.INST.SYNC_READ:
                for dxl_id in ids:
                    sv = self._alive(dxl_id)
                    if sv is not None:
                        sv.heard_from_host()
                        data = sv.read(addr, n)
                        replies.append(self._status(sv, data or b"", 0 if data is not None else self._err("range")))
                return replies
            return self._fast_read([(i, addr, n) for i in ids])
        if inst in (pr.INST.BULK_READ, pr.INST.FAST_BULK_READ) and self.protocol == 2.0:
            items = [(p[k], u16(k + 1), u16(k + 3)) for k in range(0, len(p) - 4, 5)]
            if inst == pr.INST.BULK_READ:
                for dxl_id, addr, n in items:
                    sv = self._alive(dxl_id)
                    if sv is not None:
                        sv.heard_from_host()
                        replies.append(self._status(sv, sv.read(addr, n) or b""))
                return replies
            return self._fast_read(items)
        if inst == pr.INST.BULK_WRITE and self.protocol == 2.0:
            k = 0
            while k + 5 <= len(p):
                dxl_id, addr, n = p[k], u16(k + 1), u16(k + 3)
                sv = self._alive(dxl_id)
                if sv is not None:
                    sv.heard_from_host()
                    self._write(sv, addr, p[k + 5:k + 5 + n], t)
                k += 5 + n
            return []
        for s in targets:
            reply(s, b"", self._err("instruction"))
        return replies

    def _fast_read(self, items: list[tuple[int, int, int]]) -> list[tuple[int, bytes]]:
        """One status packet from the broadcast ID: [ERR ID DATA CRC] per servo, the last CRC the packet's."""
        alive = [(self.servos[i], a, n) for i, a, n in items if self._alive(i) is not None]
        if len(alive) != len(items):
            return []  # a silent servo leaves a hole: the host sees a timeout
        n_total = sum(n + 4 for _, _, n in alive)
        length = 1 + n_total  # instruction + (ERR ID DATA CRC) per servo, the last CRC being the packet's
        head = bytes([0xFF, 0xFF, 0xFD, 0x00, pr.BROADCAST_ID, length & 0xFF, length >> 8, pr.STATUS])
        pkt = bytearray(head)
        crc = pr.crc16(head)
        for k, (s, a, n) in enumerate(alive):
            s.heard_from_host()
            err = pr.P2_ERR.ALERT if s.hardware_error() else 0
            part = bytes([err, s.id]) + (s.read(a, n) or bytes(n))
            pkt += part
            crc = pr.crc16(part, crc)  # each servo appends the running CRC of the packet so far
            if k < len(alive) - 1:
                crc_bytes = bytes([crc & 0xFF, crc >> 8])
                pkt += crc_bytes
                crc = pr.crc16(crc_bytes, crc)
        return [(alive[-1][0].id, bytes(pkt) + bytes([crc & 0xFF, crc >> 8]))]

