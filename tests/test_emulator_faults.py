"""The emulator's hardware faults: late, duplicated replies, volatile turn counts, old firmware,
Indirect Address/Data, and the control channel of an emulator in its own process.

Through the unmodified dynamixel-sdk over a pty and as raw packets. Motion runs on a FakeClock;
real time appears only as the SDK's own timeouts and as bounds on waits, never in an assertion.
Where the order of events on the wire matters, it is checked on the emulator's queue with the
arrival times given explicitly (no thread, no pty), as in test_emulator's wire-timing test.
"""

from __future__ import annotations

import io
import json
import time

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

from controller.cli import main as gimbal
from controller.dynamixel import control_table as ct
from sim.emulator import Emulator, FakeClock, ServoSpec
from sim.emulator.cli import _late
from sim.emulator.cli import main as emulator_main
from sim.emulator.protocol2 import (
    ALERT,
    ErrorCode,
    Instruction,
    Packet,
    PacketParser,
    instruction_packet,
)
from tests.emulator_helpers import (
    ADDR_BUS_WATCHDOG,
    ADDR_GOAL_POSITION,
    ADDR_HARDWARE_ERROR,
    ADDR_HOMING_OFFSET,
    ADDR_LED,
    ADDR_OPERATING_MODE,
    ADDR_PRESENT_POSITION,
    ADDR_TORQUE_ENABLE,
    raw_exchange,
    s32,
    sdk_port,
)
from tests.emulator_process import EmulatorProcess

IDS = (1, 2, 3)
ADDR_FIRMWARE = 6
ADDR_INDIRECT_ADDRESS = ct.INDIRECT_ADDRESS_BASE  # 168
ADDR_INDIRECT_DATA = ct.INDIRECT_DATA_BASE  # 224
#: ServoSpec position +400° from the centre [ticks] (6599.1: more than one turn).
PLUS_400 = ct.CENTER_TICK + 400 / 360 * ct.TICKS_PER_REV
CLEAR_PARAMS = b"\x01\x44\x58\x4c\x22"  # e-Manual Clear: "Reset Multi-turn" key
EXTENDED_POSITION = int(ct.OperatingMode.EXTENDED_POSITION)


@pytest.fixture
def clock():
    return FakeClock()


def ok(result_error):
    """Assert an SDK (result, error) pair is a clean success; return the value if any."""
    result, error = result_error[-2:]
    assert (result, error) == (COMM_SUCCESS, 0)
    return result_error[0] if len(result_error) == 3 else None


def read_packets(port: PortHandler, n: int, timeout: float = 2.0) -> list[Packet]:
    """Up to ``n`` packets from the port as they come (nothing discarded first), waiting at most
    ``timeout`` [s]: a bound, not a measurement."""
    parser = PacketParser()
    got: list[Packet] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += [p for p in parser.feed(port.readPort(4096)) if isinstance(p, Packet)]
        time.sleep(0.001)
    return got


def position_params(ticks: int) -> bytes:
    return ticks.to_bytes(4, "little", signed=True)


def ping_params(model: int = 1060, firmware: int = 48) -> bytes:
    return model.to_bytes(2, "little") + bytes((firmware,))


def read_packet(servo_id: int, address: int, length: int) -> bytes:
    params = address.to_bytes(2, "little") + length.to_bytes(2, "little")
    return instruction_packet(servo_id, Instruction.READ, params)


def queued_packets(chunks: list[bytes]) -> list[Packet]:
    parser = PacketParser()
    return [p for chunk in chunks for p in parser.feed(chunk) if isinstance(p, Packet)]


# --- late but delivered replies --------------------------------------------------------------


def test_late_delivered_reply_answers_the_next_request_first(clock):
    with Emulator(clock=clock) as emu, sdk_port(emu) as (port, ph):
        emu.delay_replies(0.2, servo_id=1, deliver=True)
        assert ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)[1] == COMM_RX_TIMEOUT
        # The host moves on and pings; the first status on the line is the stale read reply.
        port.writePort(instruction_packet(1, Instruction.PING))
        stale, answer = read_packets(port, 2)
    assert (stale.id, stale.error, stale.params) == (1, 0, position_params(2048))
    assert (answer.id, answer.error, answer.params) == (1, 0, ping_params())


@pytest.mark.parametrize("deliver", [True, False])
def test_next_instruction_keeps_only_delivered_replies(clock, deliver):
    emu = Emulator(clock=clock)  # not entered: the queue is driven with explicit arrival times
    emu.delay_replies(0.06, servo_id=1, deliver=deliver)
    emu._on_bytes(read_packet(1, ADDR_PRESENT_POSITION, 4), 1000.0)
    emu._on_bytes(instruction_packet(1, Instruction.PING), 1000.04)  # the SDK gave up at ~34 ms
    replies = queued_packets(emu._take_due(1001.0))
    if deliver:
        assert [r.params for r in replies] == [position_params(2048), ping_params()]
        assert emu.stats.late == 1
    else:
        assert [r.params for r in replies] == [ping_params()]
        assert emu.stats.late == 0


def test_adapter_latency_delays_every_reply_and_keeps_their_order(clock):
    emu = Emulator(clock=clock, adapter_latency=0.1)
    emu.delay_replies(0.3, servo_id=1, deliver=True)
    emu._on_bytes(read_packet(1, ADDR_PRESENT_POSITION, 4), 1000.0)
    emu._on_bytes(instruction_packet(2, Instruction.PING), 1000.05)
    (t1, _), (t2, _) = emu._out
    assert t1 == pytest.approx(1000.4)  # the held 0.3 s plus the adapter's 0.1 s
    assert t2 >= t1  # servo 2's prompt reply cannot overtake servo 1's in the adapter
    assert emu._take_due(1000.39) == []
    replies = queued_packets(emu._take_due(1000.41))
    assert [(r.id, r.params) for r in replies] == [(1, position_params(2048)), (2, ping_params())]


def test_adapter_latency_and_delay_reject_negative_times():
    with pytest.raises(ValueError, match="expected adapter_latency >= 0"):
        Emulator(adapter_latency=-0.01)
    emu = Emulator()
    with pytest.raises(ValueError, match="expected delay >= 0"):
        emu.delay_replies(-1.0)
    with pytest.raises(ValueError, match="expected adapter latency >= 0"):
        emu.set_adapter_latency(float("nan"))


# --- duplicated replies ----------------------------------------------------------------------


def test_duplicated_reply_appears_twice_on_the_wire(clock):
    with Emulator(clock=clock) as emu, sdk_port(emu) as (port, _ph):
        emu.duplicate_replies(2)
        first, second = raw_exchange(port, instruction_packet(2, Instruction.PING), expect=2)
    assert isinstance(first, Packet) and first.raw == second.raw
    assert first.params == ping_params()
    assert emu.stats.duplicated == 1


def test_sdk_reads_the_first_copy_and_the_second_waits_in_the_buffer(clock):
    with Emulator(clock=clock) as emu, sdk_port(emu) as (port, ph):
        emu.duplicate_replies(1)
        assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 2048
        assert port.getBytesAvailable() == 11 + 4  # the copy: header..CRC around 4 bytes
        assert ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)) == 2048  # clearPort first


def test_duplicate_every_n_th_reply(clock):
    emu = Emulator(clock=clock)
    emu.duplicate_replies(3, every=2)
    chunks = []
    for k in range(4):
        emu._on_bytes(instruction_packet(3, Instruction.PING), 1000.0 + k)
        chunks += emu._take_due(1000.0 + k)
    assert [len(queued_packets([c])) for c in chunks] == [1, 2, 1, 2]
    with pytest.raises(ValueError, match="expected every >= 1"):
        emu.duplicate_replies(every=0)


# --- the turn count is volatile ----------------------------------------------------------------


@pytest.fixture
def multi_turn(clock):
    """Servo 1 at +400° in Extended Position Control Mode; servo 2 at +400° in Position mode."""
    servos = [ServoSpec(1, position=PLUS_400), ServoSpec(2, position=PLUS_400)]
    with Emulator(servos, clock=clock) as emu, sdk_port(emu) as (port, ph):
        ok(ph.write1ByteTxRx(port, 1, ADDR_OPERATING_MODE, EXTENDED_POSITION))
        assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION))) == round(PLUS_400)
        yield emu, port, ph


def assert_within_one_turn_at_the_same_angle(present: int) -> None:
    assert 0 <= present <= ct.POSITION_MAX_TICK
    assert present % ct.TICKS_PER_REV == round(PLUS_400) % ct.TICKS_PER_REV  # 2503


def test_power_cycle_forgets_the_turn_count(multi_turn):
    emu, port, ph = multi_turn
    ok(ph.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1))
    emu.power_cycle(1)
    present = s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)))
    assert_within_one_turn_at_the_same_angle(present)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE)) == 0
    assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_GOAL_POSITION))) == present
    assert emu.servo(1).turn_offset == ct.TICKS_PER_REV
    assert (emu.servo(1).boots, emu.stats.boots) == (1, 1)


def test_goal_after_power_cycle_is_in_the_new_frame(multi_turn):
    emu, port, ph = multi_turn
    emu.power_cycle(1)
    present = s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION)))
    ok(ph.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1))
    ok(ph.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, present + 100))
    emu.advance(2.0)
    assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_PRESENT_POSITION))) == present + 100
    shaft, _ = emu.plant.present(1)
    assert round(shaft) == round(PLUS_400) + 100  # it moved 100 ticks, not a turn back


def test_reboot_instruction_forgets_the_turn_count(multi_turn):
    emu, port, ph = multi_turn
    ok(ph.reboot(port, 1))
    assert_within_one_turn_at_the_same_angle(s32(ok(ph.read4ByteTxRx(port, 1, 132))))
    assert emu.stats.boots == 1


def test_position_mode_keeps_its_reading_over_a_reboot(multi_turn):
    emu, port, ph = multi_turn
    emu.reboot(2)
    assert s32(ok(ph.read4ByteTxRx(port, 2, ADDR_PRESENT_POSITION))) == round(PLUS_400)


def test_clear_instruction_forgets_turns_without_touching_homing_offset(multi_turn):
    _emu, port, ph = multi_turn
    goal = s32(ok(ph.read4ByteTxRx(port, 1, ADDR_GOAL_POSITION)))
    (reply,) = raw_exchange(port, instruction_packet(1, Instruction.CLEAR, CLEAR_PARAMS))
    assert isinstance(reply, Packet) and reply.error == 0
    assert_within_one_turn_at_the_same_angle(s32(ok(ph.read4ByteTxRx(port, 1, 132))))
    assert ok(ph.read4ByteTxRx(port, 1, ADDR_HOMING_OFFSET)) == 0
    assert s32(ok(ph.read4ByteTxRx(port, 1, ADDR_GOAL_POSITION))) == goal - ct.TICKS_PER_REV


def test_scheduled_power_cycle_fires_on_the_clock(multi_turn):
    emu, port, ph = multi_turn
    ok(ph.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1))
    emu.power_cycle(1, after=0.5)
    emu.advance(0.4)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE)) == 1
    emu.advance(0.2)
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE)) == 0
    assert emu.servo(1).boots == 1


def test_clear_faults_cancels_a_scheduled_power_cycle(multi_turn):
    emu, _port, _ph = multi_turn
    emu.power_cycle(1, after=0.5)
    emu.clear_faults()
    emu.advance(1.0)
    assert emu.servo(1).boots == 0
    with pytest.raises(ValueError, match="expected after >= 0"):
        emu.power_cycle(1, after=-1.0)
    with pytest.raises(KeyError, match="expected a servo id"):
        emu.power_cycle(9)


def test_servo_is_silent_for_boot_silence_after_a_reboot(clock):
    with Emulator(clock=clock, boot_silence=0.5) as emu, sdk_port(emu) as (port, ph):
        assert ok(ph.ping(port, 1)) == 1060  # the power-on at start is not silenced
        emu.reboot(1)
        assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
        assert ok(ph.ping(port, 2)) == 1060
        emu.advance(0.6)
        assert ok(ph.ping(port, 1)) == 1060


# --- firmware and Status Return Level per servo ---------------------------------------------------


def test_firmware_below_45_ignores_fast_sync_read(clock):
    servos = [ServoSpec(1, firmware=44), ServoSpec(2)]
    with Emulator(servos, clock=clock) as emu, sdk_port(emu) as (port, ph):
        assert ok(ph.read1ByteTxRx(port, 1, ADDR_FIRMWARE)) == 44
        (pong,) = raw_exchange(port, instruction_packet(1, Instruction.PING))
        assert isinstance(pong, Packet) and pong.params == ping_params(firmware=44)
        old = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
        new = GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 4)
        old.addParam(1)
        new.addParam(2)
        assert old.fastSyncRead() == COMM_RX_TIMEOUT
        assert new.fastSyncRead() == COMM_SUCCESS
        assert old.txRxPacket() == COMM_SUCCESS  # plain Sync Read is older than firmware 38
        assert old.getData(1, ADDR_PRESENT_POSITION, 4) == 2048
        assert emu.stats.replies >= 3


def test_firmware_below_38_has_no_bus_watchdog(clock):
    servos = [ServoSpec(1, firmware=37), ServoSpec(2, firmware=38)]
    with Emulator(servos, clock=clock) as emu, sdk_port(emu) as (port, ph):
        assert ph.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 5) == (COMM_SUCCESS, ErrorCode.ACCESS)
        assert ph.read1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG)[1:] == (COMM_SUCCESS, ErrorCode.ACCESS)
        assert ph.readTxRx(port, 1, 96, 4)[1:] == (COMM_SUCCESS, ErrorCode.ACCESS)
        assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 0  # the rest is there
        ok(ph.write1ByteTxRx(port, 2, ADDR_BUS_WATCHDOG, 5))
        assert emu.value(2, "Bus_Watchdog") == 5


def test_status_return_level_from_the_spec_survives_a_reboot(clock):
    quiet = [ServoSpec(1, status_return_level=1)]
    with Emulator(quiet, clock=clock) as emu, sdk_port(emu) as (port, ph):
        assert ph.write1ByteTxRx(port, 1, ADDR_LED, 1)[0] == COMM_RX_TIMEOUT  # no write status
        assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 1
        emu.reboot(1)
        assert emu.value(1, "Status_Return_Level") == 1
        assert ok(ph.ping(port, 1)) == 1060


def test_servo_spec_values_are_checked():
    with pytest.raises(ValueError, match="expected a firmware version 0 ~ 255"):
        Emulator([ServoSpec(1, firmware=300)])
    with pytest.raises(ValueError, match="expected a Status Return Level 0, 1 or 2"):
        Emulator([ServoSpec(1, status_return_level=3)])


# --- Indirect Address / Indirect Data ------------------------------------------------------------

#: Indirect Address 1 ~ 6 -> Present Position (4 bytes), Torque Enable, Hardware Error Status.
BLOCK = (132, 133, 134, 135, ADDR_TORQUE_ENABLE, ADDR_HARDWARE_ERROR)


def map_block(port, ph, servo_id: int) -> None:
    data = b"".join(a.to_bytes(2, "little") for a in BLOCK)
    ok(ph.writeTxRx(port, servo_id, ADDR_INDIRECT_ADDRESS, len(data), list(data)))


@pytest.fixture
def indirect(clock):
    servos = [ServoSpec(1, position=1000), ServoSpec(2, position=3000), ServoSpec(3, position=-500)]
    with Emulator(servos, clock=clock) as emu, sdk_port(emu) as (port, ph):
        for i in IDS:
            map_block(port, ph, i)
        ok(ph.write1ByteTxRx(port, 2, ADDR_TORQUE_ENABLE, 1))
        emu.inject_hardware_error(3, "overheating")
        yield emu, port, ph


def direct(port, ph, servo_id: int) -> tuple[int, int, int]:
    position = s32(ph.read4ByteTxRx(port, servo_id, ADDR_PRESENT_POSITION)[0])
    torque = ph.read1ByteTxRx(port, servo_id, ADDR_TORQUE_ENABLE)[0]
    error = ph.read1ByteTxRx(port, servo_id, ADDR_HARDWARE_ERROR)[0]
    return position, torque, error


@pytest.mark.parametrize("fast", [False, True], ids=["sync", "fast-sync"])
def test_indirect_block_sync_read_matches_direct_reads(indirect, fast):
    _emu, port, ph = indirect
    read = GroupSyncRead(port, ph, ADDR_INDIRECT_DATA, len(BLOCK))
    for i in IDS:
        assert read.addParam(i)
    assert (read.fastSyncRead() if fast else read.txRxPacket()) == COMM_SUCCESS
    got = {
        i: (
            s32(read.getData(i, ADDR_INDIRECT_DATA, 4)),
            read.getData(i, ADDR_INDIRECT_DATA + 4, 1),
            read.getData(i, ADDR_INDIRECT_DATA + 5, 1),
        )
        for i in IDS
    }
    assert got == {i: direct(port, ph, i) for i in IDS}
    assert got == {1: (1000, 0, 0), 2: (3000, 1, 0), 3: (-500, 0, ct.HardwareError.OVERHEATING)}


def test_indirect_read_carries_the_alert_of_the_servo(indirect):
    _emu, port, ph = indirect
    data, result, error = ph.readTxRx(port, 3, ADDR_INDIRECT_DATA, len(BLOCK))
    assert (result, error) == (COMM_SUCCESS, ALERT)
    assert bytes(data) == position_params(-500) + bytes((0, ct.HardwareError.OVERHEATING))


def test_indirect_map_returns_to_defaults_after_a_reboot(indirect):
    emu, port, ph = indirect
    ok(ph.write1ByteTxRx(port, 1, ADDR_INDIRECT_DATA + 6, 77))  # Indirect Data 7: a plain byte
    emu.reboot(1)
    for n in range(1, ct.INDIRECT_COUNT + 1):
        address = ADDR_INDIRECT_ADDRESS + 2 * (n - 1)
        assert ok(ph.read2ByteTxRx(port, 1, address)) == ADDR_INDIRECT_DATA + (n - 1)
    assert ok(ph.readTxRx(port, 1, ADDR_INDIRECT_DATA, ct.INDIRECT_COUNT)) == [0] * 28
    assert ok(ph.read2ByteTxRx(port, 2, ADDR_INDIRECT_ADDRESS)) == 132  # servo 2 kept its map


def test_indirect_data_writes_through_to_whole_registers(indirect):
    emu, port, ph = indirect
    ok(ph.write2ByteTxRx(port, 1, ADDR_INDIRECT_ADDRESS + 2 * 6, ADDR_LED))  # Indirect 7 -> LED
    ok(ph.write1ByteTxRx(port, 1, ADDR_INDIRECT_DATA + 6, 1))
    assert ok(ph.read1ByteTxRx(port, 1, ADDR_LED)) == 1
    # e-Manual example 2: four Indirect Addresses on Goal Position, one 4-byte write.
    for k in range(4):
        address = ADDR_INDIRECT_ADDRESS + 2 * (7 + k)  # Indirect Address 8 ~ 11
        ok(ph.write2ByteTxRx(port, 1, address, ADDR_GOAL_POSITION + k))
    ok(ph.write4ByteTxRx(port, 1, ADDR_INDIRECT_DATA + 7, 1024))
    assert emu.value(1, "Goal_Position") == 1024


def test_indirect_data_refuses_partial_and_read_only_targets(indirect):
    _emu, port, ph = indirect
    # Indirect Data 1 ~ 4 hold Present Position (read-only): Access Error, as the item itself.
    assert ph.write4ByteTxRx(port, 1, ADDR_INDIRECT_DATA, 5) == (COMM_SUCCESS, ErrorCode.ACCESS)
    ok(ph.write2ByteTxRx(port, 1, ADDR_INDIRECT_ADDRESS + 2 * 6, ADDR_GOAL_POSITION))
    result = ph.write1ByteTxRx(port, 1, ADDR_INDIRECT_DATA + 6, 5)  # one byte of four
    assert result == (COMM_SUCCESS, ErrorCode.DATA_LENGTH)
    ok(ph.write2ByteTxRx(port, 1, ADDR_INDIRECT_ADDRESS + 2 * 6, 150))  # unused address
    assert ph.write1ByteTxRx(port, 1, ADDR_INDIRECT_DATA + 6, 5) == (COMM_SUCCESS, ErrorCode.ACCESS)


@pytest.mark.parametrize("target", [63, 662])
def test_indirect_address_outside_ram_is_data_range_error(indirect, target):
    _emu, port, ph = indirect
    result = ph.write2ByteTxRx(port, 2, ADDR_INDIRECT_ADDRESS, target)  # torque is on: allowed
    assert result == (COMM_SUCCESS, ErrorCode.DATA_RANGE)


def test_unused_addresses_read_zero_and_the_table_ends_at_251(clock):
    with Emulator(clock=clock) as emu, sdk_port(emu) as (port, ph):
        assert ok(ph.readTxRx(port, 1, 148, 20)) == [0] * 20
        assert ok(ph.read1ByteTxRx(port, 1, 251)) == 0
        assert ph.read1ByteTxRx(port, 1, 252)[1:] == (COMM_SUCCESS, ErrorCode.ACCESS)
        assert ph.write1ByteTxRx(port, 1, 150, 1) == (COMM_SUCCESS, ErrorCode.ACCESS)
        assert emu.stats.replies == 4


# --- the control channel ------------------------------------------------------------------------


def test_control_channel_reports_state_and_power_cycles():
    with EmulatorProcess(["--ids", "1", "2"]) as proc:
        state = proc.command("state")
        assert state["ok"] is True and set(state["servos"]) == {"1", "2"}
        assert state["servos"]["1"]["boots"] == 0
        port = PortHandler(proc.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        try:
            ok(PacketHandler(2.0).write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1))
        finally:
            port.closePort()
        assert proc.command("state")["servos"]["1"]["torque"] == 1
        assert proc.command("power-cycle 1") == {"ok": True}
        after = proc.command("state")
        assert after["servos"]["1"]["torque"] == 0
        assert after["servos"]["1"]["boots"] == 1
        assert after["servos"]["2"]["boots"] == 0
        assert after["stats"]["boots"] == 1 and after["stats"]["packets"] >= 1
        assert proc.command("quit") == {"ok": True}
        assert proc.end_input() == 0


def test_control_channel_answers_bad_commands_and_keeps_serving():
    with EmulatorProcess(["--ids", "1", "--firmware", "37", "--status-return-level", "1"]) as proc:
        bad = proc.command("bogus 1")
        assert bad["ok"] is False and "unknown command 'bogus'" in bad["error"]
        assert proc.command("reboot 9")["error"] == "reboot: expected a servo id in [1], got 9"
        assert "expected SECONDS in seconds" in proc.command("delay soon")["error"]
        assert "expected `drop ID [AFTER]`" in proc.command("drop")["error"]
        servo = proc.command("state")["servos"]["1"]
        assert (servo["firmware"], servo["status_return_level"]) == (37, 1)
        assert proc.command("delay 0.1 1 deliver") == {"ok": True}
        assert proc.command("hardware-error 1 overload") == {"ok": True}
        assert proc.command("state")["servos"]["1"]["hardware_error"] == 0x20
        assert proc.end_input() == 0  # EOF on stdin ends it cleanly


def test_control_channel_works_with_the_physics_plant():
    with EmulatorProcess(["--physics", "--late-replies", "50:2"]) as proc:
        assert "MuJoCo" in proc.banner
        assert proc.command("power-cycle 2") == {"ok": True}
        servos = proc.command("state")["servos"]
        assert [servos[k]["boots"] for k in ("1", "2", "3")] == [0, 1, 0]


def test_control_loop_in_process_answers_one_json_line_each(clock):
    out = io.StringIO()
    script = io.StringIO("state\nduplicate all 2\nadapter-latency 0.01\nclear\n\nquit\nstate\n")
    assert emulator_main(["--control"], inp=script, out=out) == 0
    port, banner, *replies = out.getvalue().splitlines()
    assert port.startswith("/dev/") and "quit to stop" in banner
    parsed = [json.loads(r) for r in replies]
    assert [r["ok"] for r in parsed] == [True, True, True, True, False, True]  # stops at quit
    assert parsed[0]["servos"]["3"]["present"] == 2048


# --- the command line ----------------------------------------------------------------------------


def test_late_replies_flag_parses_ms_and_id():
    assert _late("60") == (0.06, None)
    assert _late("250:2") == (0.25, 2)


@pytest.mark.parametrize("flag", [["--late-replies", "x"], ["--duplicate-replies", "0"]])
def test_bad_fault_flags_are_usage_errors(flag, capsys):
    with pytest.raises(SystemExit) as exit_info:
        gimbal(["emulate", *flag])
    assert exit_info.value.code == 2
    assert "expected" in capsys.readouterr().err


def test_late_replies_for_an_absent_servo_is_one_line_error(capsys):
    assert gimbal(["emulate", "--late-replies", "60:9"]) == 2
    err = capsys.readouterr().err
    assert "--late-replies: expected a servo id in [1, 2, 3], got 9" in err
