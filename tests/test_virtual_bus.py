"""The servos' instruction semantics on their own: raw packets into ``VirtualBus.handle``.

No pty, no thread, no sleep: each packet is built with ``protocol2.instruction_packet``, handed
to the bus at an explicit clock time, and the replies' bytes are compared with status packets
built independently (``status_packet`` / ``fast_read_status``) from what the e-Manual says the
servo answers.
"""

from __future__ import annotations

import pytest

from controller.dynamixel import control_table as ct
from sim.emulator.bus import Reply, VirtualBus
from sim.emulator.protocol2 import (
    ALERT,
    BROADCAST_ID,
    ErrorCode,
    Instruction,
    fast_read_status,
    instruction_packet,
    status_packet,
)
from sim.emulator.virtual_servo import ServoSpec

ADDR_OPERATING_MODE = 11
ADDR_TORQUE_ENABLE = 64
ADDR_STATUS_RETURN_LEVEL = 68
ADDR_BUS_WATCHDOG = 98
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_POSITION = 132
#: XL430-W250: Model Number(0) 1060, and the emulator's default Firmware Version(6).
PING_PARAMS = (1060).to_bytes(2, "little") + bytes((48,))
#: The factory Return Delay Time: 250 units of 2 µs [s].
RETURN_DELAY = 250 * ct.RETURN_DELAY_UNIT_S


def u16(value: int) -> bytes:
    return value.to_bytes(2, "little")


def le(value: int, size: int) -> bytes:
    return value.to_bytes(size, "little", signed=value < 0)


def read(servo_id: int, address: int, length: int) -> bytes:
    return instruction_packet(servo_id, Instruction.READ, u16(address) + u16(length))


def write(servo_id: int, address: int, value: int, size: int) -> bytes:
    return instruction_packet(servo_id, Instruction.WRITE, u16(address) + le(value, size))


def sync_read(inst: Instruction, address: int, length: int, ids: tuple[int, ...]) -> bytes:
    return instruction_packet(BROADCAST_ID, inst, u16(address) + u16(length) + bytes(ids))


def datas(replies: list[Reply]) -> list[bytes]:
    return [r.data for r in replies]


@pytest.fixture
def bus() -> VirtualBus:
    """Three XL430-W250 (ids 1, 2, 3) at 1 Mbps, powered on at clock time 0, at ticks 2048,
    1000 and 3000."""
    return VirtualBus([ServoSpec(1), ServoSpec(2, position=1000), ServoSpec(3, position=3000)])


# --- ping, read, write -------------------------------------------------------------------------


def test_ping_is_answered_with_model_and_firmware(bus):
    (reply,) = bus.handle(instruction_packet(2, Instruction.PING), now=0.0)
    assert reply.data == status_packet(2, 0, PING_PARAMS)
    assert (reply.servo, reply.rate, reply.blocks) == (2, 1_000_000, None)
    assert reply.return_delay == pytest.approx(RETURN_DELAY)
    assert bus.stats.packets == 1


def test_broadcast_ping_is_answered_by_every_servo_in_id_order(bus):
    replies = bus.handle(instruction_packet(BROADCAST_ID, Instruction.PING), now=0.0)
    assert datas(replies) == [status_packet(i, 0, PING_PARAMS) for i in (1, 2, 3)]


def test_a_packet_for_an_absent_id_gets_no_reply(bus):
    assert bus.handle(instruction_packet(9, Instruction.PING), now=0.0) == []
    assert bus.handle(read(9, ADDR_PRESENT_POSITION, 4), now=0.0) == []


def test_read_returns_the_table_bytes(bus):
    (reply,) = bus.handle(read(2, ADDR_PRESENT_POSITION, 4), now=0.0)
    assert reply.data == status_packet(2, 0, le(1000, 4))


def test_write_is_acknowledged_and_moves_the_servo_on_the_bus_clock(bus):
    (ack,) = bus.handle(write(1, ADDR_TORQUE_ENABLE, 1, 1), now=0.1)
    assert ack.data == status_packet(1, 0)
    (ack,) = bus.handle(write(1, ADDR_GOAL_POSITION, 3072, 4), now=0.2)
    assert ack.data == status_packet(1, 0)
    (before,) = bus.handle(read(1, ADDR_PRESENT_POSITION, 4), now=0.2)
    assert before.data == status_packet(1, 0, le(2048, 4))
    bus.update(now=2.0)  # the default profile: the model's no-load speed, well within 1.8 s
    (after,) = bus.handle(read(1, ADDR_PRESENT_POSITION, 4), now=2.0)
    assert after.data == status_packet(1, 0, le(3072, 4))


def test_broadcast_write_changes_every_servo_and_gets_no_reply(bus):
    assert bus.handle(write(BROADCAST_ID, ADDR_TORQUE_ENABLE, 1, 1), now=0.0) == []
    assert [s.values["Torque_Enable"] for s in bus.servos.values()] == [1, 1, 1]


# --- refused instructions ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("packet", "code"),
    [
        (write(1, ADDR_PRESENT_POSITION, 5, 4), ErrorCode.ACCESS),  # read-only
        (write(1, ADDR_GOAL_POSITION + 1, 5, 1), ErrorCode.DATA_LENGTH),  # inside a register
        (write(1, ADDR_GOAL_POSITION, 4096, 4), ErrorCode.DATA_LIMIT),  # past Max Position Limit
        (write(1, ADDR_OPERATING_MODE, 0, 1), ErrorCode.DATA_RANGE),  # XL430: no current mode
        (read(1, 250, 4), ErrorCode.ACCESS),  # past the end of the table
        (instruction_packet(1, Instruction.ACTION), ErrorCode.INSTRUCTION),  # no Reg Write
        (instruction_packet(1, 0x7F), ErrorCode.INSTRUCTION),  # no such instruction
    ],
)
def test_a_refused_instruction_is_answered_with_its_error_and_changes_nothing(bus, packet, code):
    bus.servo(1).refresh(0.0)
    before = dict(bus.servo(1).values)
    (reply,) = bus.handle(packet, now=0.0)
    assert reply.data == status_packet(1, code)
    bus.servo(1).refresh(0.0)
    assert bus.servo(1).values == before


def test_eeprom_write_is_refused_while_torque_is_on(bus):
    bus.handle(write(3, ADDR_TORQUE_ENABLE, 1, 1), now=0.0)
    (reply,) = bus.handle(write(3, ADDR_OPERATING_MODE, 4, 1), now=0.0)
    assert reply.data == status_packet(3, ErrorCode.ACCESS)
    assert bus.servo(3).values["Operating_Mode"] == ct.OperatingMode.POSITION


def test_a_latched_hardware_error_sets_the_alert_bit(bus):
    bus.raise_error(2, ct.HardwareError.OVERLOAD, now=0.0)
    (reply,) = bus.handle(instruction_packet(2, Instruction.PING), now=0.0)
    assert reply.data == status_packet(2, ALERT, PING_PARAMS)


# --- CRC errors --------------------------------------------------------------------------------


def test_a_crc_error_is_answered_with_a_crc_error_status(bus):
    packet = read(3, ADDR_PRESENT_POSITION, 4)
    bad = packet[:-1] + bytes((packet[-1] ^ 0xFF,))
    (reply,) = bus.handle(bad, now=0.0)
    assert reply.data == status_packet(3, ErrorCode.CRC)
    assert (bus.stats.corrupt_received, bus.stats.packets) == (1, 0)


def test_a_crc_error_gets_no_reply_when_broadcast_or_when_switched_off(bus):
    ping = instruction_packet(BROADCAST_ID, Instruction.PING)
    assert bus.handle(ping[:-1] + bytes((ping[-1] ^ 0xFF,)), now=0.0) == []
    bus.reply_to_bad_crc = False
    ping = instruction_packet(1, Instruction.PING)
    assert bus.handle(ping[:-1] + bytes((ping[-1] ^ 0xFF,)), now=0.0) == []
    assert bus.stats.corrupt_received == 2


@pytest.mark.parametrize(
    "raw",
    [
        b"",
        instruction_packet(1, Instruction.PING)[:-1],  # cut short
        instruction_packet(1, Instruction.PING) * 2,  # two packets
        b"\x00" + instruction_packet(1, Instruction.PING),  # noise before it
    ],
)
def test_handle_takes_exactly_one_packet(bus, raw):
    with pytest.raises(ValueError, match="expected the bytes of exactly one packet"):
        bus.handle(raw, now=0.0)


# --- sync and fast sync read -------------------------------------------------------------------


def test_sync_read_is_answered_by_each_servo_in_request_order(bus):
    replies = bus.handle(sync_read(Instruction.SYNC_READ, ADDR_PRESENT_POSITION, 4, (3, 1)), 0.0)
    assert datas(replies) == [status_packet(3, 0, le(3000, 4)), status_packet(1, 0, le(2048, 4))]


def test_fast_sync_read_is_one_packet_for_all_servos(bus):
    packet = sync_read(Instruction.FAST_SYNC_READ, ADDR_PRESENT_POSITION, 4, (1, 2, 3))
    (reply,) = bus.handle(packet, now=0.0)
    assert reply.data == fast_read_status(
        [(1, 0, le(2048, 4)), (2, 0, le(1000, 4)), (3, 0, le(3000, 4))]
    )
    assert reply.servo == 1  # the first block's servo starts the packet
    assert reply.blocks == ((1, 8), (2, 16), (3, 24))  # ERR ID DATA(4) CRC(2) each


def test_fast_sync_read_with_a_missing_servo_is_cut_at_its_block(bus):
    packet = sync_read(Instruction.FAST_SYNC_READ, ADDR_PRESENT_POSITION, 4, (1, 7, 3))
    (reply,) = bus.handle(packet, now=0.0)
    full = fast_read_status([(1, 0, le(2048, 4)), (7, 0, bytes(4)), (3, 0, le(3000, 4))])
    assert reply.data == full[:16]  # the master waits for the rest: a short packet
    assert reply.blocks == ((1, 8), (None, 16), (3, 24))


def test_fast_sync_read_without_its_first_servo_leaves_the_line_silent(bus):
    packet = sync_read(Instruction.FAST_SYNC_READ, ADDR_PRESENT_POSITION, 4, (7, 1))
    (reply,) = bus.handle(packet, now=0.0)
    assert (reply.data, reply.servo) == (b"", None)


def test_fast_sync_read_is_ignored_by_firmware_older_than_45():
    bus = VirtualBus([ServoSpec(1, firmware=44)])
    packet = sync_read(Instruction.FAST_SYNC_READ, ADDR_PRESENT_POSITION, 4, (1,))
    (reply,) = bus.handle(packet, now=0.0)
    assert reply.data == b""  # as a missing servo
    packet = sync_read(Instruction.SYNC_READ, ADDR_PRESENT_POSITION, 4, (1,))
    assert datas(bus.handle(packet, now=0.0)) == [status_packet(1, 0, le(2048, 4))]


def test_fast_sync_read_of_no_servo_gets_no_reply(bus):
    packet = sync_read(Instruction.FAST_SYNC_READ, ADDR_PRESENT_POSITION, 4, ())
    assert bus.handle(packet, now=0.0) == []


# --- what the bus decides: who hears, who answers ----------------------------------------------


def test_status_return_level_1_answers_only_reads_and_pings(bus):
    # The write takes effect before the status packet would go out: it is not acknowledged.
    assert bus.handle(write(1, ADDR_STATUS_RETURN_LEVEL, 1, 1), now=0.0) == []
    assert bus.handle(write(1, ADDR_GOAL_POSITION, 2100, 4), now=0.0) == []
    assert datas(bus.handle(read(1, ADDR_GOAL_POSITION, 4), now=0.0)) == [
        status_packet(1, 0, le(2100, 4))
    ]
    assert datas(bus.handle(instruction_packet(1, Instruction.PING), now=0.0)) == [
        status_packet(1, 0, PING_PARAMS)
    ]


def test_a_servo_at_another_baud_rate_does_not_hear_the_packet(bus):
    assert bus.handle(instruction_packet(1, Instruction.PING), now=0.0, line_rate=57_600) == []
    assert bus.stats.ignored_baud == 3
    assert len(bus.handle(instruction_packet(1, Instruction.PING), 0.0, line_rate=1_000_000)) == 1


def test_reboot_is_acknowledged_then_the_servo_is_silent_for_boot_silence():
    bus = VirtualBus([ServoSpec(1)], boot_silence=0.5)
    bus.handle(write(1, ADDR_TORQUE_ENABLE, 1, 1), now=0.0)
    (ack,) = bus.handle(instruction_packet(1, Instruction.REBOOT), now=1.0)
    assert ack.data == status_packet(1, 0)
    assert bus.servo(1).values["Torque_Enable"] == 0 and bus.stats.boots == 1
    assert bus.handle(instruction_packet(1, Instruction.PING), now=1.4) == []
    assert len(bus.handle(instruction_packet(1, Instruction.PING), now=1.5)) == 1


def test_bus_watchdog_trips_on_the_bus_clock_and_refuses_goals(bus):
    bus.handle(write(1, ADDR_BUS_WATCHDOG, 5, 1), now=0.0)  # 5 x 20 ms
    bus.handle(write(1, ADDR_TORQUE_ENABLE, 1, 1), now=0.0)
    bus.handle(instruction_packet(1, Instruction.PING), now=0.09)  # feeds it
    bus.update(now=0.18)
    assert datas(bus.handle(read(1, ADDR_BUS_WATCHDOG, 1), now=0.18)) == [
        status_packet(1, 0, le(5, 1))
    ]
    bus.update(now=0.30)  # nothing since 0.18 (the read fed it too): tripped at 0.28
    (refused,) = bus.handle(write(1, ADDR_GOAL_POSITION, 2100, 4), now=0.30)
    assert refused.data == status_packet(1, ErrorCode.DATA_RANGE)
    assert datas(bus.handle(read(1, ADDR_BUS_WATCHDOG, 1), now=0.30)) == [
        status_packet(1, 0, le(ct.WATCHDOG_TRIPPED, 1))
    ]


def test_scheduled_power_cycle_fires_on_the_clock(bus):
    bus.handle(write(2, ADDR_TORQUE_ENABLE, 1, 1), now=0.0)
    bus.schedule_boot(2, at=1.0)
    bus.update(now=0.99)
    assert bus.servo(2).values["Torque_Enable"] == 1
    bus.update(now=1.0)
    assert (bus.servo(2).values["Torque_Enable"], bus.servo(2).boots) == (0, 1)


def test_bus_rejects_duplicate_ids_and_unknown_baud():
    with pytest.raises(ValueError, match="expected distinct servo ids"):
        VirtualBus([ServoSpec(1), ServoSpec(1)])
    with pytest.raises(ValueError, match="expected a baud rate in"):
        VirtualBus(baudrate=12345)
    with pytest.raises(ValueError, match="expected boot_silence >= 0"):
        VirtualBus(boot_silence=-1.0)
    with pytest.raises(KeyError, match=r"expected a servo id in \[1, 2, 3\], got 9"):
        VirtualBus().servo(9)
