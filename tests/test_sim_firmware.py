"""The simulated servos hold the firmware's control table: e-manual defaults, indirect addresses, extended position
mode and the Clear instruction, EEPROM rules per series. Exercised through the SDK's own packet handler."""

from __future__ import annotations

import pytest

from drivers import CONTROL_TABLES, Item
from tests.conftest import open_sim_bus

COMM_SUCCESS = 0
ERR_RESULT, ERR_RANGE, ERR_LIMIT, ERR_ACCESS = 1, 4, 6, 7


def _rw(bus):  # type: ignore[no-untyped-def]
    """(read(id, address, size) -> value, write(id, address, size, value) -> error byte) via the SDK's handler."""
    def read(dxl_id: int, address: int, size: int) -> int:
        fn = {1: bus.packet.read1ByteTxRx, 2: bus.packet.read2ByteTxRx, 4: bus.packet.read4ByteTxRx}[size]
        value, result, error = fn(bus.port, dxl_id, address)
        assert result == COMM_SUCCESS and error == 0, (address, result, error)
        return int(value)

    def write(dxl_id: int, address: int, size: int, value: int) -> int:
        fn = {1: bus.packet.write1ByteTxRx, 2: bus.packet.write2ByteTxRx, 4: bus.packet.write4ByteTxRx}[size]
        result, error = fn(bus.port, dxl_id, address, value & ((1 << (8 * size)) - 1))
        assert result == COMM_SUCCESS
        return int(error)
    return read, write


@pytest.mark.parametrize(("model", "expected"), [
    ("XM430-W350", {84: (2, 800), 76: (2, 1920), 78: (2, 100), 24: (4, 10), 32: (2, 160), 34: (2, 95),
                    38: (2, 1193), 44: (4, 350), 12: (1, 255), 13: (1, 2), 168: (2, 224), 222: (2, 251),
                    578: (2, 634), 632: (2, 661)}),
    ("XL430-W250", {84: (2, 640), 80: (2, 4000), 76: (2, 1000), 31: (1, 72), 32: (2, 140), 34: (2, 60),
                    44: (4, 265), 168: (2, 224)}),
    ("XL330-M288", {84: (2, 400), 76: (2, 1600), 78: (2, 180), 38: (2, 1750), 62: (1, 140), 63: (1, 53),
                    168: (2, 208), 206: (2, 227)}),
])
def test_every_item_starts_at_the_e_manual_default(model: str, expected: dict[int, tuple[int, int]]) -> None:
    _, bus, _ = open_sim_bus(ids=(1,), model=model)
    read, _ = _rw(bus)
    for address, (size, value) in expected.items():
        assert read(1, address, size) == value, (model, address)
    table = CONTROL_TABLES[model]
    for item, entry in table.items.items():  # and every modelled item reads what the table says
        if entry.access.value == "rw" and item not in (Item.ID, Item.BAUD_RATE):  # those two the bus sets
            assert read(1, entry.address, entry.size) == entry.default & ((1 << (8 * entry.size)) - 1), item


def test_ax12a_defaults_and_its_lock() -> None:
    _, bus, _ = open_sim_bus(ids=(4,), model="AX-12A", protocol=1.0)
    read, write = _rw(bus)
    assert (read(4, 12, 1), read(4, 13, 1), read(4, 14, 2), read(4, 17, 1)) == (60, 140, 1023, 36)
    assert write(4, 24, 1, 1) == 0  # torque on: the AX-12A still takes EEPROM writes (no torque-off rule)
    assert write(4, 8, 2, 1000) == 0 and read(4, 8, 2) == 1000
    assert write(4, 47, 1, 1) == 0  # Lock: from now on only 24..35 are writable
    assert write(4, 8, 2, 900) != 0 and read(4, 8, 2) == 1000
    assert write(4, 30, 2, 600) == 0 and read(4, 30, 2) == 600


def test_x_series_eeprom_needs_the_torque_off() -> None:
    _, bus, _ = open_sim_bus(ids=(1,))
    read, write = _rw(bus)
    assert write(1, 64, 1, 1) == 0
    assert write(1, 11, 1, 4) == ERR_ACCESS and read(1, 11, 1) == 3
    assert write(1, 64, 1, 0) == 0 and write(1, 11, 1, 4) == 0 and read(1, 11, 1) == 4


def test_indirect_addresses_read_and_write_the_bytes_they_name() -> None:
    _, bus, clock = open_sim_bus(ids=(1,))
    read, write = _rw(bus)
    for n in range(4):  # Indirect Address 1..4 -> Goal Position (116..119), 5..8 -> Present Position (132..135)
        assert write(1, 168 + 2 * n, 2, 116 + n) == 0
        assert write(1, 168 + 2 * (n + 4), 2, 132 + n) == 0
    assert write(1, 168 + 2 * 8, 2, 64) == 0  # Indirect Address 9 -> Torque Enable
    assert write(1, 224 + 8, 1, 1) == 0 and read(1, 64, 1) == 1  # torque on through Indirect Data 9
    assert write(1, 224, 4, 3000) == 0 and read(1, 116, 4) == 3000  # the goal through Indirect Data 1..4
    clock.sleep_until(3.0)
    assert abs(read(1, 228, 4) - 3000) <= 1  # the present position through Indirect Data 5..8
    assert write(1, 224, 4, 5000) == ERR_LIMIT and read(1, 116, 4) == 4095  # the goal's own limits still hold
    assert write(1, 170, 2, 12) == ERR_RANGE and read(1, 170, 2) == 117  # an address outside 64..661
    assert write(1, 578, 2, 65) == 0 and read(1, 634, 1) == read(1, 65, 1)  # the second block (29..56)


def test_extended_position_mode_and_clear_multi_turn() -> None:
    _, bus, clock = open_sim_bus(ids=(1,))
    read, write = _rw(bus)
    assert write(1, 116, 4, 10_000) == ERR_LIMIT  # position mode: within Min/Max Position Limit
    assert write(1, 11, 1, 4) == 0 and write(1, 64, 1, 1) == 0
    assert write(1, 112, 4, 200) == 0  # a profile velocity, so that it is still moving below
    assert write(1, 116, 4, 10_000) == 0
    clock.sleep_until(0.5)
    result, error = bus.packet.clearMultiTurn(bus.port, 1)
    assert result == COMM_SUCCESS and error == ERR_RESULT  # refused while it moves
    clock.sleep_until(20.0)
    assert abs(read(1, 132, 4) - 10_000) <= 1  # more than two turns
    result, error = bus.packet.clearMultiTurn(bus.port, 1)
    assert result == COMM_SUCCESS and error == 0
    present = read(1, 132, 4)
    assert 0 <= present < 4096 and abs(present - 10_000 % 4096) <= 1
    clock.sleep_until(21.0)
    assert abs(read(1, 132, 4) - present) <= 1 and read(1, 122, 1) == 0  # it stays where it was
