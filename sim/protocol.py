"""Dynamixel Protocol 1.0 and 2.0 framing: CRC-16, checksum, byte stuffing, packet building and parsing."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["crc16", "checksum", "stuff", "unstuff", "Packet", "build_p2", "build_p1", "parse_p2", "parse_p1",
           "INST", "BROADCAST_ID", "P2_ERR", "P1_ERR", "STATUS"]

BROADCAST_ID = 0xFE
STATUS = 0x55


class INST:
    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class P2_ERR:
    ALERT = 0x80
    RESULT = 1
    INSTRUCTION = 2
    CRC = 3
    RANGE = 4
    LENGTH = 5
    LIMIT = 6
    ACCESS = 7


class P1_ERR:
    VOLTAGE = 1 << 0
    ANGLE = 1 << 1
    OVERHEAT = 1 << 2
    RANGE = 1 << 3
    CHECKSUM = 1 << 4
    OVERLOAD = 1 << 5
    INSTRUCTION = 1 << 6


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, initial value 0, not reflected)."""
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def checksum(body: bytes | bytearray) -> int:
    """Protocol 1.0 checksum of ID, LEN, INST/ERR and parameters."""
    return (~sum(body)) & 0xFF


def stuff(payload: bytes | bytearray) -> bytes:
    """Byte stuffing: every FF FF FD in the instruction-to-parameters span becomes FF FF FD FD."""
    out = bytearray()
    for b in payload:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes | bytearray) -> bytes:
    out = bytearray()
    i = 0
    while i < len(payload):
        b = payload[i]
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF and i + 1 < len(payload) \
                and payload[i + 1] == 0xFD:
            i += 1  # drop the stuffed byte
        i += 1
    return bytes(out)


@dataclass(frozen=True)
class Packet:
    """A parsed instruction (or status) packet: ``inst`` is the error byte for a status packet."""

    id: int
    inst: int
    params: bytes
    error: int = 0


def build_p2(dxl_id: int, inst: int, params: bytes = b"", error: int | None = None) -> bytes:
    """A Protocol 2.0 packet; with ``error`` it is a status packet (instruction 0x55)."""
    body = bytes([inst]) + (b"" if error is None else bytes([error])) + params
    body = stuff(body)
    length = len(body) + 2
    head = bytes([0xFF, 0xFF, 0xFD, 0x00, dxl_id, length & 0xFF, length >> 8])
    pkt = head + body
    crc = crc16(pkt)
    return pkt + bytes([crc & 0xFF, crc >> 8])


def build_p1(dxl_id: int, inst_or_error: int, params: bytes = b"") -> bytes:
    body = bytes([dxl_id, len(params) + 2, inst_or_error]) + params
    return bytes([0xFF, 0xFF]) + body + bytes([checksum(body)])


def parse_p2(buffer: bytearray) -> tuple[Packet | None, int, bool]:
    """Find one packet at the start of ``buffer``: (packet, bytes consumed, crc_ok).

    Returns (None, n, True) when more bytes are needed (n bytes of garbage may be dropped).
    """
    start = buffer.find(b"\xff\xff\xfd\x00")
    if start < 0:
        keep = max(len(buffer) - 3, 0)
        return None, keep, True
    if len(buffer) < start + 7:
        return None, start, True
    length = buffer[start + 5] | (buffer[start + 6] << 8)
    end = start + 7 + length
    if len(buffer) < end:
        return None, start, True
    raw = bytes(buffer[start:end])
    crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
    body = unstuff(raw[7:-2])
    return Packet(raw[4], body[0], body[1:]), end, crc_ok


def parse_p1(buffer: bytearray) -> tuple[Packet | None, int, bool]:
    start = buffer.find(b"\xff\xff")
    if start < 0:
        return None, max(len(buffer) - 1, 0), True
    if len(buffer) < start + 4:
        return None, start, True
    length = buffer[start + 3]
    end = start + 4 + length
    if len(buffer) < end:
        return None, start, True
    body = bytes(buffer[start + 2:end - 1])
    ok = checksum(body) == buffer[end - 1]
    return Packet(body[0], body[2], body[3:]), end, ok
