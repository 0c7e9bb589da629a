"""The protocol's checksum, CRC-8/SMBUS (polynomial 0x07, initial 0, not reflected, no final XOR),
for every Python side: the host's frames, the shared test vectors' generator and the emulator
tests' client. The firmware's is the C of firmware/lib/protocol/crc8.h; the catalogue's check
value (0xF4 for "123456789") holds both to the standard (tests/robot, firmware/test)."""

from __future__ import annotations


def crc8_bitwise(data: bytes) -> int:
    """The definition, bit by bit."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


CRC8_TABLE = bytes(crc8_bitwise(bytes([b])) for b in range(256))  # the CRC of each byte alone


def crc8(data: bytes) -> int:
    """The same value as crc8_bitwise, a byte at a time from the table, at a tenth of its cost."""
    crc = 0
    table = CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc
