"""CRC-8 SAE J1850, the checksum of the command frames' end-to-end protection (:mod:`autopilot.bus.e2e`).

The CRC covers the 29-bit identifier (4 bytes, little-endian) followed by the other payload bytes
(:meth:`autopilot.bus.dbc.MessageDef.crc`), so a frame delivered under another identifier fails it.
"""

from __future__ import annotations

_CRC8_POLY = 0x1D  # SAE J1850: x^8 + x^4 + x^3 + x^2 + 1
_CRC8_INIT = 0xFF
_CRC8_XOR_OUT = 0xFF


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF, not reflected) of ``data``."""
    crc = _CRC8_INIT
    for byte in data:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc ^ _CRC8_XOR_OUT
