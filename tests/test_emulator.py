"""The emulator through the unmodified dynamixel-sdk 4.1 over a real pty.

Motion, the watchdog and scheduled faults run on a FakeClock, so no assertion depends on how fast
this machine is; only the SDK's own (real-time) timeouts are used, to observe missing replies.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import subprocess
import sys
import termios
import threading
from pathlib import Path

import pytest
import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
)

from controller.dynamixel import control_table as ct
from sim.emulator import Emulator, FakeClock, ServoSpec, serve
from sim.emulator.cli import build_parser as emulator_parser
from sim.emulator.cli import main as emulator_main
from sim.emulator.protocol2 import (
    ALERT,
    BROADCAST_ID,
    ErrorCode,
    Instruction,
    Packet,
    instruction_packet,
    parse_fast_read,
)
from tests.emulator_helpers import (
    ADDR_BAUD_RATE,
    ADDR_BUS_WATCHDOG,
    ADDR_GOAL_POSITION,
    ADDR_GOAL_VELOCITY,
    ADDR_HARDWARE_ERROR,
    ADDR_HOMING_OFFSET,
    ADDR_LED,
    ADDR_MAX_POSITION_LIMIT,
    ADDR_MODEL_NUMBER,
    ADDR_MOVING,
    ADDR_OPERATING_MODE,
    ADDR_PRESENT_POSITION,
    ADDR_PRESENT_TEMPERATURE,
    ADDR_PRESENT_VELOCITY,
    ADDR_PRESENT_VOLTAGE,
    ADDR_PROFILE_ACCELERATION,
    ADDR_PROFILE_VELOCITY,
    ADDR_REGISTERED_INSTRUCTION,
    ADDR_STATUS_RETURN_LEVEL,
    ADDR_TORQUE_ENABLE,
    ADDR_VELOCITY_P_GAIN,
    raw_exchange,
    s32,
    sdk_port,
)

IDS = (1, 2, 3)


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def emu(clock):
    with Emulator(clock=clock) as emulator:
        yield emulator


@pytest.fixture
def bus(emu):
    with sdk_port(emu) as (port, ph):
        yield port, ph


def ok(result_error):
    """Assert an SDK (result, error) pair is a clean success."""
    result, error = result_error[-2:]
    assert (result, error) == (COMM_SUCCESS, 0)
    return result_error[0] if len(result_error) == 3 else None


def torque_on(port, ph, ids=IDS):
    for i in ids:
        ok(ph.write1ByteTxRx(port, i, ADDR_TORQUE_ENABLE, 1))


# --- ping, read, write -------------------------------------------------------------------------


def test_ping_returns_model_number_of_each_servo(bus):
    port, ph = bus
    for i in IDS:
        assert ok(ph.ping(port, i)) == ct.XL430_W250.model_number


def test_ping_of_absent_id_times_out(bus):
    port, ph = bus
    _, result, _ = ph.ping(port, 7)
    assert result == COMM_RX_TIMEOUT


def test_broadcast_ping_lists_every_servo(bus):
    port, ph = bus
    found, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS
    assert sorted(found) == list(IDS)
    assert all(model == 1060 for model, _fw in found.values())


def test_read_write_one_two_four_bytes(bus):
    port, ph = bus
    ok(ph.write1ByteTxRx(port, 2, ADDR_LED, 1))
    assert ok(ph.read1ByteTxRx(port, 2, ADDR_LED)) == 1
    ok(ph.write2ByteTxRx(port, 2, ADDR_VELOCITY_P_GAIN, 1234))
    assert ok(ph.read2ByteTxRx(port, 2, ADDR_VELOCITY_P_GAIN)) == 1234
    ok(ph.write4ByteTxRx(port, 2, ADDR_PROFILE_VELOCITY, 30000))
    assert ok(ph.read4ByteTxRx(port, 2, ADDR_PROFILE_VELOCITY)) == 30000
    assert ok(ph.read2ByteTxRx(port, 2, ADDR_MODEL_NUMBER)) == 1060
    assert ok(ph.read4ByteTxRx(port, 3, ADDR_PRESENT_POSITION)) == 2048
    # Untouched servos keep their defaults.
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 0


def test_present_voltage_and_temperature_are_plausible(bus):
    port, ph = bus
    assert ok(ph.read2ByteTxRx(port, 1, ADDR_PRESENT_VOLTAGE)) == 111  # 11.1 V nominal
    assert 15 <= ok(ph.read1ByteTxRx(port, 1, ADDR_PRESENT_TEMPERATURE)) <= 60


def test_write_and_read_of_value_needing_byte_stuffing(bus, emu):
    # -131073 is FF FF FD FF on the wire: the SDK stuffs the write and unstuffs the reply.
    port, ph = bus
    ok(ph.write4ByteTxRx(port, 1, ADDR_HOMING_OFFSET, -131073 & 0xFFFF_FFFF))
    assert emu.value(1, "Homing_Offset") == -131073
    assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_HOMING_OFFSET))) == -131073
    assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION))) == 2048 - 131073


def test_initial_positions_are_configurable(clock):
    servos = [ServoSpec(1, "XM430-W350", 1000), ServoSpec(5, "XC330-M288", 3000)]
    with Emulator(servos, clock=clock) as emu, sdk_port(emu) as (port, ph):
        assert ok(ph.ping(port, 1)) == 1020
        assert ok(ph.ping(port, 5)) == 1240
        assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 1000
        assert ok(ph.read4ByteTxRx(port, 5, ADDR_PRESENT_POSITION)) == 3000


# --- group instructions ------------------------------------------------------------------------


def test_sync_write_goal_and_sync_read_present_position(bus, emu):
    port, ph = bus
    torque_on(port, ph)
    goals = {1: 1024, 2: 2048 + 512, 3: 3072}
    write = GroupSyncWrite(port, ph, ADDR_GOAL_POSITION, 4)
    for i, g in goals.items():
        assert write.addParam(i, list(g.to_bytes(4, "little")))
    assert write.txPacket() == COMM_SUCCESS  # no reply: settle before moving the fake clock
    emu.advance(5.0)
    read = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
    for i in IDS:
        read.addParam(i)
    assert read.txRxPacket() == COMM_SUCCESS
    assert {i: read.getData(i, ADDR_PRESENT_POSITION, 4) for i in IDS} == goals


def test_fast_sync_read_through_sdk_group_sync_read(bus, clock):
    # dynamixel-sdk 4.1 has no GroupFastSyncRead class: GroupSyncRead.fastSyncRead() sends 0x8A.
    port, ph = bus
    torque_on(port, ph)
    for i, g in zip(IDS, (100, 2000, 4000), strict=True):
        ok(ph.write4ByteTxRx(port, i, ADDR_GOAL_POSITION, g))
    clock.advance(10.0)
    read = GroupSyncRead(port, ph, ADDR_PRESENT_VELOCITY, 8)  # velocity + position
    for i in IDS:
        read.addParam(i)
    assert read.fastSyncRead() == COMM_SUCCESS
    assert [read.getData(i, ADDR_PRESENT_POSITION, 4) for i in IDS] == [100, 2000, 4000]
    assert [read.getData(i, ADDR_PRESENT_VELOCITY, 4) for i in IDS] == [0, 0, 0]


def test_fast_sync_read_raw_reply_carries_per_servo_error(bus, emu):
    port, _ph = bus
    emu.inject_hardware_error(2, "overheating")
    params = bytes((ADDR_PRESENT_POSITION, 0, 4, 0, 1, 2, 3))
    (reply,) = raw_exchange(port, instruction_packet(BROADCAST_ID, 0x8A, params), unstuff=False)
    assert isinstance(reply, Packet) and reply.id == BROADCAST_ID
    blocks = parse_fast_read(reply, [4, 4, 4])
    assert [(sid, err) for sid, err, _ in blocks] == [(1, 0), (2, ALERT), (3, 0)]
    assert all(int.from_bytes(d, "little") == 2048 for _, _, d in blocks)


def test_bulk_read_different_items(bus):
    port, ph = bus
    read = GroupBulkRead(port, ph)
    assert read.addParam(1, ADDR_PRESENT_POSITION, 4)
    assert read.addParam(3, ADDR_PRESENT_VOLTAGE, 2)
    assert read.txRxPacket() == COMM_SUCCESS
    assert read.getData(1, ADDR_PRESENT_POSITION, 4) == 2048
    assert read.getData(3, ADDR_PRESENT_VOLTAGE, 2) == 111


def test_reg_write_waits_for_action(bus, emu):
    port, ph = bus
    torque_on(port, ph, [1])
    assert ph.regWriteTxRx(port, 1, ADDR_GOAL_POSITION, 4, list((3000).to_bytes(4, "little"))) == (
        COMM_SUCCESS,
        0,
    )
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_REGISTERED_INSTRUCTION)) == 1
    assert emu.value(1, "Goal_Position") == 2048
    assert ph.action(port, BROADCAST_ID) == COMM_SUCCESS
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_GOAL_POSITION)) == 3000
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_REGISTERED_INSTRUCTION)) == 0


def test_action_without_reg_write_is_instruction_error(bus):
    port, _ph = bus
    (reply,) = raw_exchange(port, instruction_packet(1, Instruction.ACTION))
    assert reply.error == ErrorCode.INSTRUCTION


# --- status errors -----------------------------------------------------------------------------


def test_eeprom_write_refused_while_torque_on(bus, emu):
    port, ph = bus
    torque_on(port, ph, [1])
    result, error = ph.write4ByteTxRx(port, 1, ADDR_MAX_POSITION_LIMIT, 3000)
    assert result == COMM_SUCCESS and error == ErrorCode.ACCESS
    assert emu.value(1, "Max_Position_Limit") == 4095
    ok(ph.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 0))
    ok(ph.write4ByteTxRx(port, 1, ADDR_MAX_POSITION_LIMIT, 3000))
    assert emu.value(1, "Max_Position_Limit") == 3000


def test_goal_outside_position_limits_is_data_limit_error(bus, emu):
    port, ph = bus
    ok(ph.write4ByteTxRx(port, 1, ADDR_MAX_POSITION_LIMIT, 3000))
    result, error = ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 3001)
    assert (result, error) == (COMM_SUCCESS, ErrorCode.DATA_LIMIT)
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 3000))
    # Extended position mode ignores the single-turn limits.
    ok(ph.write1ByteTxRx(port, 1, ADDR_OPERATING_MODE, ct.OperatingMode.EXTENDED_POSITION))
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 10_000))
    assert emu.value(1, "Goal_Position") == 10_000


def test_read_only_item_write_is_access_error(bus):
    port, ph = bus
    assert ph.write4ByteTxRx(port, 1, ADDR_PRESENT_POSITION, 5) == (COMM_SUCCESS, ErrorCode.ACCESS)


def test_out_of_range_value_is_data_range_error(bus):
    port, ph = bus
    # XL430-W250 has no current-based modes: Operating Mode 0 is not in its range.
    assert ph.write1ByteTxRx(port, 1, ADDR_OPERATING_MODE, 0) == (
        COMM_SUCCESS,
        ErrorCode.DATA_RANGE,
    )
    assert ph.write1ByteTxRx(port, 1, ADDR_OPERATING_MODE, 2) == (
        COMM_SUCCESS,
        ErrorCode.DATA_RANGE,
    )


def test_partial_item_write_is_data_length_error(bus):
    port, ph = bus
    assert ph.write2ByteTxRx(port, 1, ADDR_GOAL_POSITION, 5) == (
        COMM_SUCCESS,
        ErrorCode.DATA_LENGTH,
    )


def test_bad_crc_instruction_gets_crc_error_status(bus):
    port, _ph = bus
    wire = bytearray(instruction_packet(1, Instruction.PING))
    wire[-1] ^= 0x55
    (reply,) = raw_exchange(port, bytes(wire))
    assert reply.id == 1 and reply.error == ErrorCode.CRC


def test_status_return_level_one_answers_reads_only(bus):
    port, ph = bus
    # The write that sets the level is already answered (or not) under the new level.
    assert ph.write1ByteTxRx(port, 1, ADDR_STATUS_RETURN_LEVEL, 1)[0] == COMM_RX_TIMEOUT
    result, _ = ph.write1ByteTxRx(port, 1, ADDR_LED, 1)
    assert result == COMM_RX_TIMEOUT
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 1


# --- hardware errors, reboot, watchdog ---------------------------------------------------------


def test_injected_overload_sets_alert_and_shuts_down_until_reboot(bus, emu, clock):
    port, ph = bus
    torque_on(port, ph, [2])
    emu.inject_hardware_error(2, "overload", after=0.5)  # scheduled on the clock
    clock.advance(0.4)
    assert ph.read1ByteTxRx(port, 2, ADDR_HARDWARE_ERROR) == (0, COMM_SUCCESS, 0)
    clock.advance(0.2)
    status, result, error = ph.read1ByteTxRx(port, 2, ADDR_HARDWARE_ERROR)
    assert result == COMM_SUCCESS and error & ALERT
    assert ct.decode_hardware_error(status) == ("overload",)
    # Overload is in the default Shutdown mask: torque went off and cannot come back.
    assert ph.read1ByteTxRx(port, 2, ADDR_TORQUE_ENABLE) == (0, COMM_SUCCESS, ALERT)
    result, error = ph.write1ByteTxRx(port, 2, ADDR_TORQUE_ENABLE, 1)
    assert error == ALERT | ErrorCode.RESULT_FAIL
    # Other servos are unaffected.
    assert ph.read1ByteTxRx(port, 1, ADDR_HARDWARE_ERROR) == (0, COMM_SUCCESS, 0)
    # Only a reboot clears it; the reboot's own reply is sent before rebooting.
    result, error = ph.reboot(port, 2)
    assert result == COMM_SUCCESS and error & ALERT
    assert ph.read1ByteTxRx(port, 2, ADDR_HARDWARE_ERROR) == (0, COMM_SUCCESS, 0)
    ok(ph.write1ByteTxRx(port, 2, ADDR_TORQUE_ENABLE, 1))


def test_non_shutdown_error_keeps_torque(bus, emu):
    port, ph = bus
    torque_on(port, ph, [1])
    emu.inject_hardware_error(1, ct.HardwareError.INPUT_VOLTAGE)  # not in XL430's default 52
    value, result, error = ph.read1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE)
    assert (value, result, error) == (1, COMM_SUCCESS, ALERT)


def test_simulated_reboot_drops_torque_and_ram(bus, emu):
    port, ph = bus
    torque_on(port, ph, [3])
    ok(ph.write4ByteTxRx(port, 3, ADDR_PROFILE_VELOCITY, 77))
    emu.reboot(3)
    assert ok(ph.read1ByteTxRx(port, 3, ADDR_TORQUE_ENABLE)) == 0
    assert ok(ph.read4ByteTxRx(port, 3, ADDR_PROFILE_VELOCITY)) == 0


def test_bus_watchdog_trips_stops_and_locks_goals_until_cleared(bus, clock):
    port, ph = bus
    torque_on(port, ph, [1])
    ok(ph.write4ByteTxRx(port, 1, ADDR_PROFILE_VELOCITY, 100))  # 1563 ticks/s
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 4000))
    ok(ph.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 5))  # 5 x 20 ms = 100 ms
    clock.advance(0.08)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG)) == 5  # fed in time
    clock.advance(0.5)  # silence: trips 100 ms after the last packet, at t = 0.18 s
    stopped = s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)))
    assert stopped == pytest.approx(2048 + 0.18 * ct.velocity_to_ticks_s(100), abs=3)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG)) == 0xFF  # -1: Bus Watchdog Error
    clock.advance(1.0)
    assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION))) == stopped
    assert ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 3000) == (
        COMM_SUCCESS,
        ErrorCode.DATA_RANGE,
    )
    assert ph.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 5) == (COMM_SUCCESS, ErrorCode.DATA_RANGE)
    ok(ph.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 0))
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 3000))
    clock.advance(2.0)
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 3000


def test_bus_watchdog_is_inactive_with_torque_off(bus, clock):
    port, ph = bus
    ok(ph.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 1))
    clock.advance(5.0)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG)) == 1


# --- motion ------------------------------------------------------------------------------------


def test_profile_motion_reaches_goal_in_the_profile_time(bus, clock):
    port, ph = bus
    pv, pa, distance = 100, 50, 1024
    v = ct.velocity_to_ticks_s(pv)  # ~1563 ticks/s
    a = ct.acceleration_to_ticks_s2(pa)  # ~12207 ticks/s²
    expected = distance / v + v / a  # trapezoid: cruise time plus one ramp
    torque_on(port, ph, [1])
    ok(ph.write4ByteTxRx(port, 1, ADDR_PROFILE_ACCELERATION, pa))
    ok(ph.write4ByteTxRx(port, 1, ADDR_PROFILE_VELOCITY, pv))
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 2048 + distance))
    clock.advance(expected / 2)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_MOVING)) == 1
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_VELOCITY)) == pytest.approx(pv, abs=1)
    clock.advance(expected * 0.45)  # 95 % of the profile time
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) < 2048 + distance
    clock.advance(expected * 0.10)
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 2048 + distance
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_MOVING)) == 0


def test_profile_velocity_zero_moves_at_no_load_speed_or_velocity_limit(bus, clock):
    port, ph = bus
    torque_on(port, ph, [2])
    ok(ph.write4ByteTxRx(port, 2, ADDR_GOAL_POSITION, 0))
    # XL430: Velocity Limit 265 x 0.229 = 60.7 rev/min exceeds the 57 rev/min no-load speed.
    spec = ct.XL430_W250
    limit = ct.velocity_to_ticks_s(spec.defaults["Velocity_Limit"])
    cap = min(limit, spec.no_load_speed_rpm / 60 * ct.TICKS_PER_REV)
    assert cap < limit
    clock.advance(0.5)
    moved = 2048 - ok(ph.read4ByteTxRx(port, 2, ADDR_PRESENT_POSITION))
    assert moved == pytest.approx(0.5 * cap, abs=2)


def test_lower_velocity_limit_caps_profile_speed(bus, clock):
    port, ph = bus
    ok(ph.write4ByteTxRx(port, 2, 44, 100))  # Velocity Limit(44): 22.9 rev/min
    torque_on(port, ph, [2])
    ok(ph.write4ByteTxRx(port, 2, ADDR_PROFILE_VELOCITY, 1000))  # asks for more than the limit
    ok(ph.write4ByteTxRx(port, 2, ADDR_GOAL_POSITION, 4095))
    clock.advance(0.5)
    moved = ok(ph.read4ByteTxRx(port, 2, ADDR_PRESENT_POSITION)) - 2048
    assert moved == pytest.approx(0.5 * ct.velocity_to_ticks_s(100), abs=2)


def test_velocity_mode_turns_at_goal_velocity(bus, clock):
    port, ph = bus
    ok(ph.write1ByteTxRx(port, 3, ADDR_OPERATING_MODE, ct.OperatingMode.VELOCITY))
    torque_on(port, ph, [3])
    ok(ph.write4ByteTxRx(port, 3, ADDR_GOAL_VELOCITY, -50 & 0xFFFF_FFFF))
    clock.advance(2.0)
    assert s32(ok(ph.read4ByteTxRx(port, 3, ADDR_PRESENT_VELOCITY))) == -50
    position = s32(ok(ph.read4ByteTxRx(port, 3, ADDR_PRESENT_POSITION)))
    assert position == pytest.approx(2048 - 2.0 * ct.velocity_to_ticks_s(50), abs=2)


def test_torque_off_servo_does_not_follow_goal(bus, clock):
    port, ph = bus
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 3000))
    clock.advance(3.0)
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 2048


# --- fault injection as the SDK sees it --------------------------------------------------------


def test_dropped_replies_time_out_after_n(bus, emu):
    port, ph = bus
    emu.drop_replies(2, after=1)
    assert ok(ph.read1ByteTxRx(port, 2, ADDR_LED)) == 0
    assert ph.read1ByteTxRx(port, 2, ADDR_LED)[1] == COMM_RX_TIMEOUT
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 0
    emu.clear_faults()
    assert ok(ph.read1ByteTxRx(port, 2, ADDR_LED)) == 0


def test_corrupt_crc_is_rx_corrupt(bus, emu):
    port, ph = bus
    emu.corrupt_replies(1, every=2)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 0
    assert ph.read1ByteTxRx(port, 1, ADDR_LED)[1] == COMM_RX_CORRUPT
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 0
    assert emu.stats.corrupted == 1


def test_delayed_reply_times_out_and_never_answers_the_next_request(bus, emu):
    port, ph = bus
    ok(ph.write1ByteTxRx(port, 3, ADDR_LED, 1))
    emu.delay_replies(0.3, servo_id=3)
    assert ph.read1ByteTxRx(port, 3, ADDR_LED)[1] == COMM_RX_TIMEOUT
    emu.clear_faults()
    # A 4-byte read right after: a stale 1-byte LED reply would be misread as position.
    assert ok(ph.read4ByteTxRx(port, 3, ADDR_PRESENT_POSITION)) == 2048


def test_line_noise_before_reply_is_skipped_by_sdk(bus, emu):
    port, ph = bus
    emu.inject_noise(b"\x00\xff\x13\xff\xff\x42")
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 2048


def test_sync_read_with_silent_servo_times_out(bus, emu):
    port, ph = bus
    emu.drop_replies(2)
    read = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
    for i in IDS:
        read.addParam(i)
    assert read.txRxPacket() == COMM_RX_TIMEOUT


def test_fast_sync_read_with_silent_servo_is_corrupt(bus, emu):
    port, ph = bus
    emu.drop_replies(3)
    read = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
    for i in IDS:
        read.addParam(i)
    assert read.fastSyncRead() == COMM_RX_CORRUPT


def test_vanished_port_raises_from_sdk(bus, emu):
    port, ph = bus
    ok(ph.ping(port, 1))
    emu.vanish()
    with pytest.raises((termios.error, serial.SerialException, OSError)):
        ph.ping(port, 1)


def test_baud_change_needs_matching_port_speed(bus):
    port, ph = bus
    ok(ph.write1ByteTxRx(port, 1, ADDR_BAUD_RATE, 4))  # acknowledged at the old 1 Mbps
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert ok(ph.ping(port, 2)) == 1060  # still at 1 Mbps
    assert port.setBaudRate(2_000_000)
    assert ok(ph.ping(port, 1)) == 1060
    assert ph.ping(port, 2)[1] == COMM_RX_TIMEOUT


def test_wire_timing_still_answers(clock):
    with Emulator(clock=clock, wire_timing=True) as emu, sdk_port(emu) as (port, ph):
        assert ok(ph.ping(port, 3)) == 1060
        assert ok(ph.read4ByteTxRx(port, 3, ADDR_PRESENT_POSITION)) == 2048


def test_wire_timing_models_the_half_duplex_line(clock):
    """An instruction reaches the servos once its bytes have crossed the line, after what was
    already on it; a reply goes out after Return Delay Time and takes its own bytes. Checked on
    the release times the emulator schedules (no wall clock involved): a Sync Write followed at
    once by a Sync Read is answered only after both and the reply have had their time."""
    baud = 57_600  # slow enough that the figures are far from rounding
    emu = Emulator(clock=clock, baudrate=baud, wire_timing=True)  # not entered: no thread, no pty
    goals = b"".join(bytes((i,)) + (2048).to_bytes(4, "little") for i in IDS)
    sync_write = instruction_packet(
        BROADCAST_ID,
        Instruction.SYNC_WRITE,
        ADDR_GOAL_POSITION.to_bytes(2, "little") + (4).to_bytes(2, "little") + goals,
    )
    sync_read = instruction_packet(
        BROADCAST_ID,
        Instruction.FAST_SYNC_READ,
        ADDR_PRESENT_POSITION.to_bytes(2, "little") + (4).to_bytes(2, "little") + bytes(IDS),
    )
    delay = 250 * 2e-6  # the factory Return Delay Time: 250 units of 2 µs
    wall = 1000.0
    emu._on_bytes(sync_write + sync_read, wall)
    assert len(emu._out) == 1
    release, reply = emu._out[0]
    on_line = (len(sync_write) + len(sync_read) + len(reply)) * 10 / baud
    assert release == pytest.approx(wall + on_line + delay, abs=1e-9)
    # The same Sync Read alone, arriving once the line is free again, waits only for itself.
    emu._out.clear()
    later = release + 1.0
    emu._on_bytes(sync_read, later)
    release2, reply2 = emu._out[0]
    assert release2 == pytest.approx(
        later + (len(sync_read) + len(reply2)) * 10 / baud + delay, abs=1e-9
    )
    # Without wire timing the reply is due at once.
    plain = Emulator(clock=clock, baudrate=baud)
    plain._on_bytes(sync_read, wall)
    assert plain._out[0][0] == wall


# --- lifecycle ---------------------------------------------------------------------------------


def test_context_exit_joins_thread_and_closes_fds(clock):
    emu = Emulator(clock=clock)
    with emu:
        master, slave = emu._master, emu._slave
        path = emu.port
        assert os.path.exists(path)
    assert not any(t.name.startswith("dxl-emulator") for t in threading.enumerate())
    for fd in (master, slave):
        with pytest.raises(OSError):
            os.fstat(fd)


def test_serve_runs_setup_on_the_open_pty_and_stops(clock):
    stop = threading.Event()
    ports: list[str] = []
    thread = threading.Thread(
        target=serve, kwargs={"setup": lambda emu: ports.append(emu.port), "stop": stop}
    )
    thread.start()
    try:
        for _ in range(200):
            if ports:
                break
            stop.wait(0.01)
        (path,) = ports
        assert path.startswith("/dev/")
        assert os.path.exists(path)
    finally:
        stop.set()
        thread.join(timeout=5)
    assert not thread.is_alive()


def test_command_line_prints_port_and_stops():
    out = io.StringIO()
    stop = threading.Event()
    thread = threading.Thread(target=emulator_main, args=([],), kwargs={"out": out, "stop": stop})
    thread.start()
    try:
        for _ in range(200):
            if len(out.getvalue().splitlines()) >= 2:
                break
            stop.wait(0.01)
        path, banner = out.getvalue().splitlines()
        assert path.startswith("/dev/")
        assert os.path.exists(path)
        assert banner == (
            f"emulating 1: XL430-W250, 2: XL430-W250, 3: XL430-W250 at 1000000 bps on {path}; "
            "Ctrl-C to stop"
        )
    finally:
        stop.set()
        thread.join(timeout=5)
    assert not thread.is_alive()


def test_gimbal_emulate_and_python_m_sim_emulator_have_the_same_flags():
    from controller.cli import build_parser as gimbal_parser

    sub = next(a for a in gimbal_parser()._actions if isinstance(a, argparse._SubParsersAction))

    def flags(parser: argparse.ArgumentParser) -> list[tuple[str, object]]:
        return sorted((s, a.default) for a in parser._actions for s in a.option_strings)

    assert flags(sub.choices["emulate"]) == flags(emulator_parser())


def test_python_m_sim_emulator_does_not_import_the_gimbal_command_line():
    code = (
        "import runpy, sys\n"
        "sys.argv = ['sim.emulator', '--help']\n"
        "try:\n"
        "    runpy.run_module('sim.emulator', run_name='__main__', alter_sys=True)\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in sys.modules if m.startswith(('controller.cli', "
        "'controller.commands'))))\n"
    )
    root = Path(__file__).resolve().parent.parent
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert "--late-replies" in done.stdout
    assert done.stdout.splitlines()[-1] == "[]"


def test_emulator_rejects_unknown_baud_and_duplicate_ids():
    with pytest.raises(ValueError, match="expected a baud rate"):
        Emulator(baudrate=12345)
    with pytest.raises(ValueError, match="distinct servo ids"):
        Emulator([ServoSpec(1), ServoSpec(1)])


def test_fake_clock_rejects_going_back():
    with pytest.raises(ValueError, match="dt >= 0"):
        FakeClock().advance(-1.0)


def test_radian_helpers_round_trip():
    assert ct.ticks_to_rad(3072) == pytest.approx(math.pi / 2)
    assert ct.rad_to_ticks(-math.pi / 2) == 1024


def test_time_based_profile_arrives_at_profile_velocity_ms(bus, clock):
    port, ph = bus
    ok(ph.write1ByteTxRx(port, 1, 10, 0x04))  # Drive Mode(10) bit 2: time-based profile
    torque_on(port, ph, [1])
    ok(ph.write4ByteTxRx(port, 1, ADDR_PROFILE_ACCELERATION, 200))  # t1 = 200 ms
    ok(ph.write4ByteTxRx(port, 1, ADDR_PROFILE_VELOCITY, 1000))  # t3 = 1000 ms in total
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 2048 + 800))
    clock.advance(0.95)
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) < 2048 + 800
    clock.advance(0.07)
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 2048 + 800
