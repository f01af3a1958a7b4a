"""DYNAMIXEL Protocol 2.0 packets: CRC-16, byte stuffing, building and a streaming parser.

Usage::

    from sim.emulator.protocol2 import Instruction, PacketParser, instruction_packet

    wire = instruction_packet(1, Instruction.PING)      # FF FF FD 00 01 03 00 01 19 4E
    parser = PacketParser()
    for item in parser.feed(wire):                       # Packet, or CorruptPacket on a bad CRC
        ...

Frame (e-Manual, https://emanual.robotis.com/docs/en/dxl/protocol2/)::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | [ERR] PARAM... | CRC_L CRC_H

``LEN`` counts INST, ERR (status only), the stuffed parameters and the two CRC bytes. Stuffing:
inside INST..PARAM every ``FF FF FD`` gets an extra ``FD`` (so the header never appears in the
body); LEN and CRC are computed over the stuffed bytes. CRC-16: polynomial 0x8005, initial value
0, no reflection, no final XOR (https://emanual.robotis.com/docs/en/dxl/crc/).

Fast Sync Read / Fast Bulk Read replies (instructions 0x8A / 0x9A) are one status packet from
broadcast ID 0xFE holding ``ERR ID DATA CRC`` per servo, where the last CRC is the packet's; they
are not stuffed (dynamixel-sdk 4.1 reads them without unstuffing). See :func:`fast_read_status`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

from controller.dynamixel.packet import HEADER, MAX_LENGTH, crc16, frame, unstuff

BROADCAST_ID = 0xFE
MAX_ID = 0xFC
#: Bytes before the payload: header(4) + ID + LEN_L + LEN_H.
PREFIX_LEN = 7
#: The ERR byte's Alert flag: the device has a hardware error (read Hardware Error Status).
ALERT = 0x80


class Instruction(IntEnum):
    """Instruction byte values (e-Manual Protocol 2.0, "Instruction")."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class ErrorCode(IntEnum):
    """Error numbers in the low 7 bits of a status packet's ERR byte."""

    NONE = 0x00
    RESULT_FAIL = 0x01
    INSTRUCTION = 0x02
    CRC = 0x03
    DATA_RANGE = 0x04
    DATA_LENGTH = 0x05
    DATA_LIMIT = 0x06
    ACCESS = 0x07


def instruction_packet(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet, stuffed, with CRC."""
    return frame(packet_id, bytes((instruction,)) + bytes(params))


def status_packet(packet_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """A status packet (instruction 0x55) with error byte ``error``, stuffed, with CRC."""
    return frame(packet_id, bytes((Instruction.STATUS, error & 0xFF)) + bytes(params))


def fast_read_status(entries: Sequence[tuple[int, int, bytes]]) -> bytes:
    """The single status packet answering Fast Sync Read / Fast Bulk Read.

    ``entries`` are ``(servo_id, error, data)`` in request order. Layout::

        FF FF FD 00 FE LEN_L LEN_H 55 | ERR1 ID1 DATA1 CRC1 | ... | ERRn IDn DATAn CRC

    Each servo appends its block to the chain on the bus; every intermediate CRC here is the
    running CRC of all bytes before it (the last one is the packet CRC the master checks), so
    LEN = 1 + sum(len(DATA) + 4). Not stuffed.
    """
    if not entries:
        raise ValueError("expected at least one (id, error, data) entry, got none")
    length = 1 + sum(len(data) + 4 for _, _, data in entries)
    out = bytearray(HEADER + bytes((BROADCAST_ID, length & 0xFF, length >> 8, Instruction.STATUS)))
    for servo_id, error, data in entries:
        out += bytes((error & 0xFF, servo_id)) + bytes(data)
        crc = crc16(out)
        out += bytes((crc & 0xFF, crc >> 8))
    return bytes(out)


def parse_fast_read(packet: Packet, lengths: Sequence[int]) -> list[tuple[int, int, bytes]]:
    """Split a Fast Sync/Bulk Read status packet (parsed with ``unstuff=False``) into
    ``(servo_id, error, data)`` blocks; ``lengths`` gives each block's data length [bytes]."""
    if packet.error is None:
        raise ValueError("expected a status packet, got an instruction packet")
    blob = bytes((packet.error,)) + packet.params
    out = []
    i = 0
    for n in lengths:
        if i + 2 + n > len(blob):
            raise ValueError(f"expected {sum(x + 4 for x in lengths)} bytes, got {len(blob) + 2}")
        out.append((blob[i + 1], blob[i], blob[i + 2 : i + 2 + n]))
        i += n + 4
    return out


@dataclass(frozen=True, slots=True)
class Packet:
    """A parsed packet.

    Attributes
    ----------
    id : int
        Packet ID (0xFE broadcast).
    instruction : int
        Instruction byte; 0x55 for status packets.
    params : bytes
        Parameters after INST (instruction) or after ERR (status), unstuffed unless the parser
        was built with ``unstuff=False``.
    error : int or None
        ERR byte of a status packet; None for instruction packets.
    raw : bytes
        The packet exactly as received.
    """

    id: int
    instruction: int
    params: bytes
    error: int | None
    raw: bytes

    @property
    def is_status(self) -> bool:
        return self.instruction == Instruction.STATUS


@dataclass(frozen=True, slots=True)
class CorruptPacket:
    """A complete frame whose CRC did not match (``id`` as received, possibly itself corrupt)."""

    id: int
    raw: bytes


class PacketParser:
    """Finds packets in a byte stream fed in arbitrary pieces.

    Bytes before a header are discarded (counted in ``discarded``); a frame with a bad CRC is
    reported as :class:`CorruptPacket` and the search resumes just after its header, so a real
    packet hidden inside a corrupt frame's claimed length is still found.
    """

    def __init__(self, *, unstuff: bool = True) -> None:
        self._buf = bytearray()
        self._unstuff = unstuff
        self.discarded = 0
        self.crc_errors = 0

    @property
    def pending(self) -> int:
        """Bytes buffered waiting for the rest of a packet."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop a partial packet (e.g. after an inter-byte timeout)."""
        self.discarded += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes | Iterable[int]) -> list[Packet | CorruptPacket]:
        """Add bytes; return every packet (or corrupt frame) completed by them, in order."""
        self._buf += bytes(data)
        out: list[Packet | CorruptPacket] = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # Keep a possible header prefix (FF, FF FF, FF FF FD) at the end.
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) >= k and buf[-k:] == HEADER[:k]:
                        keep = k
                        break
                self.discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.discarded += start
                del buf[:start]
            if len(buf) < PREFIX_LEN:
                break
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > MAX_LENGTH:
                # Not a plausible frame: skip this header and search on.
                self.discarded += 1
                del buf[:1]
                continue
            total = PREFIX_LEN + length
            if len(buf) < total:
                break
            raw = bytes(buf[:total])
            crc = raw[-2] | (raw[-1] << 8)
            if crc16(raw[:-2]) != crc:
                self.crc_errors += 1
                out.append(CorruptPacket(raw[4], raw))
                del buf[:3]
                continue
            del buf[:total]
            body = raw[PREFIX_LEN:-2]
            if self._unstuff:
                body = unstuff(body)
            instruction = body[0]
            if instruction == Instruction.STATUS:
                if len(body) < 2:
                    out.append(CorruptPacket(raw[4], raw))
                    continue
                out.append(Packet(raw[4], instruction, bytes(body[2:]), body[1], raw))
            else:
                out.append(Packet(raw[4], instruction, bytes(body[1:]), None, raw))
        return out
