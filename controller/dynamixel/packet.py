"""Protocol 2.0 framing: CRC-16, byte stuffing and the frame around a packet's body.

Plain functions over bytes, without the SDK: the bus builds its instruction packets with them,
and the servo emulator (``sim.emulator.protocol2``) its status packets.

Frame (e-Manual, https://emanual.robotis.com/docs/en/dxl/protocol2/)::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | [ERR] PARAM... | CRC_L CRC_H

``LEN`` counts INST, ERR (status only), the stuffed parameters and the two CRC bytes. Stuffing:
inside INST..PARAM every ``FF FF FD`` gets an extra ``FD`` (so the header never appears in the
body); LEN and CRC are computed over the stuffed bytes. CRC-16: polynomial 0x8005, initial value
0, no reflection, no final XOR (https://emanual.robotis.com/docs/en/dxl/crc/).
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["CRC_TABLE", "HEADER", "MAX_LENGTH", "crc16", "frame", "stuff", "unstuff"]

HEADER = b"\xff\xff\xfd\x00"
#: Largest LEN accepted; the SDK's buffers are 1024 bytes.
MAX_LENGTH = 1024
_PATTERN, _STUFFED = b"\xff\xff\xfd", b"\xff\xff\xfd\xfd"


def _crc_table() -> tuple[int, ...]:
    # MSB-first table for polynomial 0x8005; equals the e-Manual's / SDK's literal table.
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | Sequence[int], crc: int = 0) -> int:
    """CRC-16 (poly 0x8005, init ``crc``) of ``data``, as the e-Manual's ``update_crc``."""
    table = CRC_TABLE
    for byte in data:
        crc = ((crc << 8) ^ table[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` in ``body`` (instruction .. parameters).

    A plain replace is exact: ``FF FF FD`` cannot overlap itself (no suffix of it is a prefix),
    and a stuffed ``FD`` never starts a new match (it follows ``FD``, not ``FF FF``)."""
    return body.replace(_PATTERN, _STUFFED) if _PATTERN in body else body


def unstuff(body: bytes) -> bytes:
    """Remove the ``FD`` that :func:`stuff` inserted after each ``FF FF FD``."""
    return body.replace(_STUFFED, _PATTERN) if _STUFFED in body else body


def frame(packet_id: int, body: bytes, *, stuffed: bool = True) -> bytes:
    """Wrap ``body`` (INST [ERR] PARAMS) into a full packet with header, LEN and CRC."""
    if not 0 <= packet_id <= 0xFE or packet_id == 0xFD:
        raise ValueError(f"expected a packet id 0 ~ 252 or 254, got {packet_id}")
    payload = stuff(body) if stuffed else body
    length = len(payload) + 2
    if length > MAX_LENGTH:
        raise ValueError(f"expected LEN <= {MAX_LENGTH}, got {length}")
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    crc = crc16(head + payload)
    return head + payload + bytes((crc & 0xFF, crc >> 8))
