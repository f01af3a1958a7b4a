"""The bus frames its own instruction packets: byte for byte what dynamixel-sdk would send,
stuffed where the SDK forgets to, and written whole even by a port that takes a few bytes a call.

The bus writes through the real SDK port (pyserial) onto a pty; the test reads the other end.
"""

from __future__ import annotations

import os
import pty
import time
import tty
from collections.abc import Iterator

import pytest
from dynamixel_sdk import GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

from controller.dynamixel import control_table as ct
from controller.dynamixel.bus import REAL_SDK, Bus, Sdk
from controller.dynamixel.packet import frame
from controller.errors import CommunicationError
from sim.emulator.protocol2 import PacketParser

XL430 = ct.model("XL430-W250")


@pytest.fixture
def line() -> Iterator[tuple[str, int]]:
    """A raw pty: (the name a port opens, the fd of the other end that reads what it wrote)."""
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    try:
        yield os.ttyname(slave), master
    finally:
        os.close(slave)
        os.close(master)


def _taken(fd: int) -> bytes:
    """Everything written to the line so far."""
    out = b""
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            if out:
                break
            time.sleep(0.001)
            continue
        out += chunk
    return out


def _bus(name: str) -> Bus:
    bus = Bus(name, 1_000_000)
    bus.open()
    return bus


def test_instruction_packets_are_the_bytes_the_sdk_sends(line):
    name, fd = line
    goals = {1: 2048, 2: 4000, 3: 100}
    bus = _bus(name)
    try:
        bus.sync_write(116, 4, goals, "Goal Position")
        ours = [_taken(fd)]
        for fast in (True, False):
            bus.begin_sync_read((1, 2, 3), 224, 4, "the tick", fast=fast)
            ours.append(_taken(fd))
        bus.write_no_reply(2, XL430, "Torque_Enable", 1)
        ours.append(_taken(fd))
    finally:
        bus.close()

    port, ph = PortHandler(name), PacketHandler(2.0)
    assert port.openPort() and port.setBaudRate(1_000_000)
    try:
        write = GroupSyncWrite(port, ph, 116, 4)
        for i, v in goals.items():
            write.addParam(i, list(v.to_bytes(4, "little")))
        write.txPacket()
        sdks = [_taken(fd)]
        read = GroupSyncRead(port, ph, 224, 4)
        for i in (1, 2, 3):
            read.addParam(i)
        for fast in (True, False):
            ph.syncReadTx(port, 224, 4, [1, 2, 3], 3, fast)
            port.is_using = False  # a Tx alone: the SDK clears its mark only in rxPacket
            sdks.append(_taken(fd))
        ph.writeTxOnly(port, 2, 64, 1, [1])
        sdks.append(_taken(fd))
    finally:
        port.closePort()
    assert ours == sdks
    assert all(ours)


def test_a_value_with_a_header_inside_is_stuffed_on_the_wire(line):
    """-131073 is FF FF FD FF: the e-Manual wants an FD after FF FF FD; the SDK's txPacket
    computes that stuffed copy and then sends the original (a servo would cut the packet)."""
    name, fd = line
    bus = _bus(name)
    try:
        bus.write_no_reply(1, XL430, "Homing_Offset", -131073)
    finally:
        bus.close()
    wire = _taken(fd)
    assert b"\xff\xff\xfd\xfd\xff" in wire[7:]
    (packet,) = PacketParser().feed(wire)
    assert packet.id == 1
    assert packet.params == (20).to_bytes(2, "little") + (-131073).to_bytes(
        4, "little", signed=True
    )


class _TrickleLine:
    """A port that takes at most ``per_call`` bytes per write (a busy adapter's buffer)."""

    def __init__(self, per_call: int) -> None:
        self.per_call = per_call
        self.wire = bytearray()
        self.is_open = True

    def openPort(self) -> bool:
        return True

    def setBaudRate(self, baudrate: int) -> bool:
        return True

    def closePort(self) -> None:
        self.is_open = False

    def clearPort(self) -> None:
        pass

    def writePort(self, packet: bytes) -> int:
        taken = bytes(packet[: self.per_call])
        self.wire += taken
        return len(taken)


def _trickle_bus(per_call: int) -> tuple[Bus, _TrickleLine]:
    port = _TrickleLine(per_call)
    bus = Bus(
        "trickle", 1_000_000, sdk=Sdk(port=lambda _: port, packet_handler=REAL_SDK.packet_handler)
    )
    bus.open()
    return bus, port


def test_a_short_write_is_finished_not_cut():
    bus, port = _trickle_bus(5)
    goals = {1: 2048, 2: 2049, 3: 2050}
    params = bytes((116, 0, 4, 0)) + b"".join(
        bytes((i,)) + v.to_bytes(4, "little") for i, v in goals.items()
    )
    bus.sync_write(116, 4, goals, "Goal Position")
    bus.close()
    assert bytes(port.wire) == frame(0xFE, bytes((0x83,)) + params)


def test_a_port_that_takes_nothing_is_a_clear_error():
    bus, _ = _trickle_bus(0)
    with pytest.raises(
        CommunicationError, match=r"Sync Write of Goal Position on trickle .* failed"
    ):
        bus.sync_write(116, 4, {1: 2048}, "Goal Position")
    bus.close()
