"""Helpers for talking to ``sim.emulator`` through the real dynamixel-sdk (and raw packets)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

from dynamixel_sdk import PacketHandler, PortHandler

from sim.emulator import Emulator
from sim.emulator.protocol2 import CorruptPacket, Packet, PacketParser

# Control-table addresses used by the tests (X-series, e-Manual).
ADDR_TORQUE_ENABLE = 64
ADDR_LED = 65
ADDR_STATUS_RETURN_LEVEL = 68
ADDR_REGISTERED_INSTRUCTION = 69
ADDR_HARDWARE_ERROR = 70
ADDR_VELOCITY_P_GAIN = 78
ADDR_BUS_WATCHDOG = 98
ADDR_GOAL_VELOCITY = 104
ADDR_PROFILE_ACCELERATION = 108
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL_POSITION = 116
ADDR_MOVING = 122
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
ADDR_PRESENT_VOLTAGE = 144
ADDR_PRESENT_TEMPERATURE = 146
ADDR_BAUD_RATE = 8
ADDR_OPERATING_MODE = 11
ADDR_HOMING_OFFSET = 20
ADDR_MAX_POSITION_LIMIT = 48
ADDR_MODEL_NUMBER = 0


@contextmanager
def sdk_port(
    emu: Emulator, baudrate: int = 1_000_000
) -> Iterator[tuple[PortHandler, PacketHandler]]:
    """An opened SDK PortHandler on the emulator's pty and a Protocol 2.0 PacketHandler."""
    port = PortHandler(emu.port)
    if not port.openPort() or not port.setBaudRate(baudrate):
        raise RuntimeError(f"could not open {emu.port} at {baudrate} bps")
    try:
        yield port, PacketHandler(2.0)
    finally:
        if port.is_open:
            port.closePort()


def raw_exchange(
    port: PortHandler, wire: bytes, *, expect: int = 1, timeout: float = 0.5, unstuff: bool = True
) -> list[Packet | CorruptPacket]:
    """Write ``wire`` through the SDK's serial port; collect up to ``expect`` replies, waiting at
    most ``timeout`` [s] (a bound for the wait, not a measurement)."""
    port.ser.reset_input_buffer()
    port.writePort(wire)
    parser = PacketParser(unstuff=unstuff)
    got: list[Packet | CorruptPacket] = []
    deadline = time.monotonic() + timeout
    while len(got) < expect and time.monotonic() < deadline:
        got += parser.feed(port.readPort(4096))
        time.sleep(0.001)
    return got


def s32(value: int) -> int:
    """The SDK returns 4-byte reads unsigned; reinterpret as int32."""
    return value - (1 << 32) if value & 0x8000_0000 else value
