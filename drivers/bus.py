"""A Dynamixel bus on dynamixel-sdk: items by name, group reads and writes, retries, typed errors.

The port handler is injected (a device path, a pyserial URL such as the simulator's,
or any :class:`dynamixel_sdk.PortHandler`), so the simulator and a real U2D2 run
exactly the same code.
"""

from __future__ import annotations

import termios
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import fastcrc
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler

from .control_table import ControlTable, HardwareError, Item, control_table, model_by_number
from .errors import BaudRateError, BusError, CommError, HardwareFault, PortError, ServoError
from .port import SUPPORTED_BAUD_RATES, make_port_handler

__all__ = ["DynamixelBus", "ServoInfo", "ExchangeFault", "DEFAULT_RETRIES"]

DEFAULT_RETRIES = 2
_RETRYABLE = (COMM_RX_TIMEOUT, COMM_RX_CORRUPT)
# What a failing port raises below the SDK: pyserial's SerialException (an OSError), a plain OSError, and
# termios.error, which is not an OSError (tcflush/tcsetattr on an unplugged USB adapter raise it).
PORT_FAILURES: tuple[type[Exception], ...] = (OSError, termios.error)
_OPEN_FAILURES: tuple[type[Exception], ...] = (OSError, termios.error, ValueError)  # pyserial: ValueError for bad settings
_ALERT = 0x80
_EXCHANGE_NAMES = {"readTxRx": "read", "writeTxRx": "write", "read1ByteTxRx": "read", "read2ByteTxRx": "read",
                   "read4ByteTxRx": "read", "write1ByteTxRx": "write", "write2ByteTxRx": "write",
                   "write4ByteTxRx": "write", "reboot": "reboot", "ping": "ping"}
WATCHDOG_UNIT_MS = 20
RETURN_DELAY_UNIT_US = 2


@dataclass(frozen=True)
class ServoInfo:
    id: int
    model_number: int
    model: str  # "" when the model number is unknown


@dataclass(frozen=True)
class ExchangeFault:
    """One exchange whose status packet did not come back, or came back corrupt."""

    what: str  # the exchange: "ping", "read", "write", "sync read", ...
    servo_id: int | None  # whose status packet (None: not known, as for a fast sync read's single packet)
    kind: str  # "no reply" or "corrupt"
    sdk_result: str  # the SDK's words
    retried: bool  # the bus tried again (False: the retries were spent, the exchange failed)


def _signed(value: int, size: int) -> int:
    return value - (1 << (8 * size)) if value >= 1 << (8 * size - 1) else value


class _Protocol2Handler(Protocol2PacketHandler):  # type: ignore[misc]
    """The SDK's Protocol 2.0 handler with its CRC computed natively.

    The SDK's ``updateCRC`` rebuilds a 256-entry table and loops in Python for every packet
    (about 27 us for a 20-servo fast sync read reply); Protocol 2.0's CRC is CRC-16/UMTS
    (polynomial 0x8005, no reflection, initial value 0), which ``fastcrc`` computes in
    well under a microsecond. Everything else is the SDK's own code.
    """

    def updateCRC(self, crc_accum: int, data_blk_ptr: Sequence[int], data_blk_size: int) -> int:
        return int(fastcrc.crc16.umts(bytes(data_blk_ptr[:data_blk_size]), initial=crc_accum))


def _packet_handler(protocol: float) -> Any:  # the SDK is untyped
    return _Protocol2Handler() if protocol == 2.0 else PacketHandler(protocol)


class DynamixelBus:
    """One serial bus. ``models`` (ID -> model name) may be given or found by :meth:`scan`."""

    def __init__(self, port: str | PortHandler, protocol: float = 2.0, baud_rate: int = 1_000_000,
                 models: Mapping[int, str] | None = None, retries: int = DEFAULT_RETRIES) -> None:
        if protocol not in (1.0, 2.0):
            raise BusError(f"protocol must be 1.0 or 2.0, got {protocol}")
        self.port = make_port_handler(port) if isinstance(port, str) else port
        self.protocol = protocol
        self.packet = _packet_handler(protocol)
        self.baud_rate = baud_rate
        self.retries = retries
        self.tables: dict[int, ControlTable] = {i: control_table(m) for i, m in (models or {}).items()}
        self.retry_count = 0
        # every exchange that lost or garbled its status packet, as it happens (the streamer logs them)
        self.on_exchange_fault: Callable[[ExchangeFault], None] | None = None
        self.exchange_fault_count = 0
        self.alerts: set[int] = set()  # servos whose status packets carried the alert bit
        # the first port failure, kept: later calls report it (the SDK would say "Port is in use!" because its
        # busy flag stays set after an exception mid-exchange)
        self.port_failure: PortError | None = None
        self._write_groups: dict[tuple[int, int], GroupSyncWrite] = {}
        self._read_groups: dict[tuple[int, int, tuple[int, ...]], GroupSyncRead] = {}

    # -- port --------------------------------------------------------------------------------
    def open(self) -> DynamixelBus:
        if self.baud_rate not in SUPPORTED_BAUD_RATES:
            raise BaudRateError(f"dynamixel-sdk cannot set {self.baud_rate} baud; choose one of "
                                + ", ".join(str(b) for b in SUPPORTED_BAUD_RATES))
        name = self.port.getPortName()
        try:
            if not self.port.setBaudRate(self.baud_rate):
                raise BaudRateError(f"cannot set {self.baud_rate} baud on {name}")
        except _OPEN_FAILURES as exc:
            text = str(exc)
            busy = "busy" in text.lower() or "lock" in text.lower()
            raise PortError(f"cannot open {name}: {'the port is busy' if busy else 'no such port or no access'}",
                            None, text) from None
        self.port_failure = None
        return self

    def close(self) -> None:
        """Close the port; a port that already failed is closed as far as it can be, without raising."""
        if self.port.is_open:
            try:
                self.port.closePort()
            except PORT_FAILURES:
                self.port.is_open = False

    def __enter__(self) -> DynamixelBus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers -------------------------------------------------------------------------------
    def table(self, dxl_id: int) -> ControlTable:
        try:
            return self.tables[dxl_id]
        except KeyError:
            raise BusError("unknown model: scan the bus or pass models=", dxl_id) from None

    def _text(self, result: int) -> str:
        return str(self.packet.getTxRxResult(result))

    def _check(self, dxl_id: int, result: int, error: int, what: str) -> None:
        """Raise on a failed exchange or a refused instruction. The alert bit (a hardware error stands) does
        not fail the instruction, which the servo executed: it is recorded in :attr:`alerts`."""
        if result != COMM_SUCCESS:
            raise CommError(f"{what} failed", dxl_id, self._text(result))
        if error & _ALERT and self.protocol == 2.0:
            self.alerts.add(dxl_id)
        if error & ~_ALERT if self.protocol == 2.0 else error:
            raise ServoError(f"{what} refused", dxl_id, str(self.packet.getRxPacketError(error)))

    def raise_for_hardware_errors(self, ids: Iterable[int]) -> None:
        """Raise :class:`HardwareFault` for the first servo whose Hardware Error Status is not zero."""
        for dxl_id in ids:
            if self.table(dxl_id).has(Item.HARDWARE_ERROR_STATUS):
                bits = self.read(dxl_id, Item.HARDWARE_ERROR_STATUS)
                if bits:
                    raise HardwareFault(f"hardware error {HardwareError(bits)!r}", dxl_id, "", bits)

    def _exchange_fault(self, what: str, dxl_id: int | None, result: int, retried: bool) -> None:
        self.exchange_fault_count += 1
        if self.on_exchange_fault is not None:
            kind = "corrupt" if result == COMM_RX_CORRUPT else "no reply"
            self.on_exchange_fault(ExchangeFault(what, dxl_id, kind, self._text(result), retried))

    def _port_call(self, what: str, fn: Callable[..., Any], *args: Any, dxl_id: int | None = None) -> Any:
        """Call something that touches the port. Any failure of the port itself becomes a :class:`PortError`
        naming its true cause; it is kept, and every later call raises it again instead of touching the port."""
        if self.port_failure is not None:
            raise PortError(f"{what}: the port failed earlier", dxl_id, self.port_failure.sdk_result)
        try:
            return fn(*args)
        except PORT_FAILURES as exc:
            cause = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            self.port_failure = PortError(f"{what}: the port failed", dxl_id, cause)
            raise self.port_failure from None

    def _io(self, dxl_id: int, fn, *args):  # type: ignore[no-untyped-def]
        """Call an SDK TxRx function with bounded retries on a missed or corrupt status packet."""
        attempt = 0
        while True:
            what = _EXCHANGE_NAMES.get(getattr(fn, "__name__", ""), "exchange")
            out = self._port_call(what, fn, self.port, dxl_id, *args, dxl_id=dxl_id)
            result = out[-2] if isinstance(out, tuple) and len(out) == 3 else out[0]
            if result in _RETRYABLE:
                retry = attempt < self.retries
                self._exchange_fault(what, dxl_id, result, retry)
                if retry:
                    attempt += 1
                    self.retry_count += 1
                    continue
            return out

    def _answers(self, dxl_id: int) -> bool:
        """A ping with the bus's retries: used to name the servo behind a failed group read (a single ping on a
        lossy bus blames whichever servo's reply happened to be lost)."""
        for _ in range(self.retries + 1):
            try:
                _, result, _ = self._port_call("ping", self.packet.ping, self.port, dxl_id, dxl_id=dxl_id)
            except PortError:
                return False
            if result == COMM_SUCCESS:
                return True
            if result in _RETRYABLE:
                self._exchange_fault("ping", dxl_id, result, True)
        return False

    def _silent_in(self, ids: Sequence[int], lacking: Sequence[int | None]) -> int | None:
        """The servo behind a sync read that failed every attempt. A plain sync read reads the replies one by one
        and leaves the first missing one empty: the servos each attempt lacked are the suspects, the most often
        lacking first, confirmed by pings with the bus's retries (on a lossy bus a healthy servo's reply is lost now
        and then, a silent one's always). A fast sync read's replies come as one packet: every servo is pinged."""
        times_lacking = Counter(i for i in lacking if i is not None)
        suspects = [i for i, _ in times_lacking.most_common()]  # ties in the order first lacking (the read's order)
        for dxl_id in suspects + [i for i in ids if i not in times_lacking]:
            if not self._answers(dxl_id):
                return dxl_id
        return None

    # -- discovery -------------------------------------------------------------------------------
    def ping(self, dxl_id: int) -> ServoInfo:
        model_number, result, error = self._io(dxl_id, self.packet.ping)
        self._check(dxl_id, result, error & ~_ALERT, "ping")
        table = model_by_number(int(model_number)) if self.protocol == 2.0 else None
        if self.protocol == 1.0:
            value, r2, e2 = self._io(dxl_id, self.packet.read2ByteTxRx, 0)
            self._check(dxl_id, r2, e2, "read model number")
            model_number = int(value)
            table = model_by_number(model_number)
        if table is not None:
            self.tables.setdefault(dxl_id, table)
        return ServoInfo(dxl_id, int(model_number), table.model if table else "")

    def scan(self, ids: Iterable[int] = range(0, 253)) -> dict[int, ServoInfo]:
        """Ping every ID (one retry less: absent servos cost a timeout each)."""
        found: dict[int, ServoInfo] = {}
        saved, self.retries = self.retries, 0
        try:
            for dxl_id in ids:
                try:
                    found[dxl_id] = self.ping(dxl_id)
                except CommError:
                    continue
        finally:
            self.retries = saved
        return found

    # -- items -------------------------------------------------------------------------------------
    def read(self, dxl_id: int, item: Item) -> int:
        e = self.table(dxl_id).entry(item)
        fn = {1: self.packet.read1ByteTxRx, 2: self.packet.read2ByteTxRx, 4: self.packet.read4ByteTxRx}[e.size]
        value, result, error = self._io(dxl_id, fn, e.address)
        self._check(dxl_id, result, error, f"read {item.value}")
        return _signed(int(value), e.size) if e.signed else int(value)

    def write(self, dxl_id: int, item: Item, value: int) -> None:
        e = self.table(dxl_id).entry(item)
        fn = {1: self.packet.write1ByteTxRx, 2: self.packet.write2ByteTxRx, 4: self.packet.write4ByteTxRx}[e.size]
        raw = int(value) & ((1 << (8 * e.size)) - 1)
        result, error = self._io(dxl_id, fn, e.address, raw)
        self._check(dxl_id, result, error, f"write {item.value}={value}")

    def torque(self, ids: Iterable[int], on: bool) -> None:
        for dxl_id in ids:
            self.write(dxl_id, Item.TORQUE_ENABLE, 1 if on else 0)

    def hardware_error(self, dxl_id: int) -> HardwareError:
        return HardwareError(self.read(dxl_id, Item.HARDWARE_ERROR_STATUS))

    def reboot(self, dxl_id: int) -> None:
        result, error = self._io(dxl_id, self.packet.reboot)
        self._check(dxl_id, result, error & ~_ALERT, "reboot")

    def set_watchdog(self, ids: Iterable[int], timeout_ms: int) -> None:
        """Arm the bus watchdog (X-series): a servo that hears nothing for ``timeout_ms`` stops. 0 disarms."""
        units = 0 if timeout_ms <= 0 else max(1, min(127, round(timeout_ms / WATCHDOG_UNIT_MS)))
        for dxl_id in ids:
            if self.table(dxl_id).has(Item.BUS_WATCHDOG):
                self.write(dxl_id, Item.BUS_WATCHDOG, units)

    def set_return_delay(self, ids: Iterable[int], delay_us: int) -> None:
        for dxl_id in ids:
            self.write(dxl_id, Item.RETURN_DELAY_TIME, max(0, min(254, delay_us // RETURN_DELAY_UNIT_US)))

    def set_profile(self, ids: Iterable[int], velocity: int, acceleration: int) -> None:
        for dxl_id in ids:
            t = self.table(dxl_id)
            if t.has(Item.PROFILE_VELOCITY):
                self.write(dxl_id, Item.PROFILE_ACCELERATION, acceleration)
                self.write(dxl_id, Item.PROFILE_VELOCITY, velocity)
            else:
                self.write(dxl_id, Item.MOVING_SPEED, velocity)

    # -- groups ------------------------------------------------------------------------------------
    def sync_write(self, item: Item, values: Mapping[int, int]) -> None:
        """One sync-write packet setting ``item`` on every servo of ``values`` (no status replies)."""
        if not values:
            return
        first = next(iter(values))
        e = self.table(first).entry(item)
        group = self._write_groups.get((e.address, e.size))
        if group is None:
            group = self._write_groups[(e.address, e.size)] = GroupSyncWrite(self.port, self.packet, e.address, e.size)
        group.clearParam()
        for dxl_id, value in values.items():
            raw = int(value) & ((1 << (8 * e.size)) - 1)
            group.addParam(dxl_id, list(raw.to_bytes(e.size, "little")))
        result = self._port_call(f"sync write of {item.value}", group.txPacket)
        if result != COMM_SUCCESS:
            raise CommError(f"sync write of {item.value} failed", None, self._text(result))

    def sync_write_goals(self, goals: Mapping[int, int]) -> None:
        self.sync_write(Item.GOAL_POSITION, goals)

    def read_items(self, ids: Sequence[int], items: Sequence[Item], fast: bool = True) -> dict[int, dict[Item, int]]:
        """Read a contiguous span covering ``items`` from every servo: fast sync read, sync read, or per servo
        (Protocol 1). A missed reply is retried, then raises :class:`CommError` naming the servo."""
        if not ids:
            return {}
        table = self.table(ids[0])
        entries = [table.entry(i) for i in items]
        start = min(e.address for e in entries)
        length = max(e.address + e.size for e in entries) - start
        raw: dict[int, bytes] = {}
        if self.protocol == 1.0:
            for dxl_id in ids:
                data, result, error = self._io(dxl_id, self.packet.readTxRx, start, length)
                self._check(dxl_id, result, error, "read")
                raw[dxl_id] = bytes(data)
        else:
            key = (start, length, tuple(ids))
            group = self._read_groups.get(key)
            if group is None:  # the SDK's groups are kept: they are built once per set of servos and span
                group = self._read_groups[key] = GroupSyncRead(self.port, self.packet, start, length)
                for dxl_id in ids:
                    group.addParam(dxl_id)
            attempt = 0
            lacking: list[int | None] = []  # per failed attempt, the servo whose reply it lacked (plain sync read)
            while True:
                result = self._port_call("sync read", group.fastSyncRead if fast else group.txRxPacket)
                if result == COMM_SUCCESS:
                    break
                # a fast sync read's replies are one packet: whose part was lost is not known
                missing = None if fast else next((i for i in ids if len(group.data_dict.get(i, ())) < length), None)
                lacking.append(missing)
                retry = result in _RETRYABLE and attempt < self.retries
                if result in _RETRYABLE:
                    self._exchange_fault("fast sync read" if fast else "sync read", missing, result, retry)
                if retry:
                    attempt += 1
                    self.retry_count += 1
                    self._port_call("sync read", self.port.clearPort)
                    continue
                raise CommError("sync read failed", self._silent_in(ids, lacking), self._text(result))
            for dxl_id in ids:
                raw[dxl_id] = bytes(group.data_dict[dxl_id])
        out: dict[int, dict[Item, int]] = {}
        for dxl_id, data in raw.items():
            row = {}
            for item, e in zip(items, entries, strict=True):
                v = int.from_bytes(data[e.address - start:e.address - start + e.size], "little")
                row[item] = _signed(v, e.size) if e.signed else v
            out[dxl_id] = row
        return out
