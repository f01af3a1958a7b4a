"""Nothing from the wire is trusted: the bus matches every reply, the backend checks every
reading and every goal, and what a servo forgets at power-up is restored or refused.

All through the real dynamixel-sdk over a pty to ``sim.emulator``; the faults are the ones real
adapters and supplies produce (late, duplicated and stray replies, reboots, old firmware).
"""

from __future__ import annotations

import math
import re
import threading
import time
from pathlib import Path

import pytest

from controller.cli import main
from controller.config import load_config
from controller.dynamixel import control_table as ct
from controller.dynamixel.backend import DynamixelBackend
from controller.dynamixel.bus import Bus
from controller.dynamixel.turns import TurnStore
from controller.errors import BusTimeoutError, HardwareFaultError
from sim.emulator import Emulator, ServoSpec
from sim.emulator.protocol2 import fast_read_status, status_packet
from tests.dxl_helpers import GIMBAL_TOML, RecordingEmulator, run_on_bus, short_tour

IDS = (1, 2, 3)
XL430 = ct.model("XL430-W250")
LABELS = {i: f"servo {i}" for i in IDS}


def _bus(emu: Emulator, **kw: object) -> Bus:
    bus = Bus(emu.port, 1_000_000, **kw)  # type: ignore[arg-type]
    bus.open()
    return bus


# --- strays: packets that are not the reply ---------------------------------------------------

#: Whole, valid status packets that are not the reply to the request under test: a late
#: Hardware Error Status (1 byte), a late write acknowledgement (no data), another servo's
#: position, a late Fast Sync Read reply.
STRAYS = {
    "hw-error": status_packet(1, 0, b"\x24"),
    "write-ack": status_packet(1, 0, b""),
    "other-id": status_packet(3, 0, (99_999).to_bytes(4, "little")),
    "fast-reply": fast_read_status([(1, 0, b"\x00\x10\x00\x00"), (2, 0, b"\x00\x10\x00\x00")]),
}


@pytest.mark.parametrize("stray", sorted(STRAYS))
def test_a_stray_before_a_read_reply_is_dropped_not_read(stray):
    """dynamixel-sdk's readTxRx takes the first status packet from the right id whatever its
    length: the 0x24 of a late Hardware Error Status read as Present Position gives garbage."""
    with Emulator() as emu:
        bus = _bus(emu)
        try:
            emu.inject_noise(STRAYS[stray])
            value, _ = bus.read(1, XL430, "Present_Position")
            assert value == emu.value(1, "Present_Position")
            # A 0xFE packet never even looks like a servo's reply: the SDK's rxPacket skips its
            # bytes while it looks for a header with an id up to 252.
            assert bus.stats.strays == (0 if stray == "fast-reply" else 1)
            assert bus.stats.retries == 0
        finally:
            bus.close()


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "plain"])
@pytest.mark.parametrize("stray", sorted(STRAYS))
def test_a_stray_before_a_sync_read_reply_is_dropped(stray, fast):
    with Emulator() as emu:
        bus = _bus(emu)
        try:
            emu.inject_noise(STRAYS[stray])
            values, _ = bus.sync_read(IDS, LABELS, 132, 4, "Present Position", fast=fast)
            assert values == {i: emu.value(i, "Present_Position") for i in IDS}
            if stray == "fast-reply" and not fast:
                # Skipped unseen: the SDK's rxPacket drops the bytes of an id above 252 while
                # a plain read waits for a servo's reply.
                assert bus.stats.strays == 0
            else:
                assert bus.stats.strays >= 1
            assert bus.stats.retries == 0
        finally:
            bus.close()


def test_a_position_shaped_stray_is_no_hardware_error():
    """A late position (tick 2052 = 04 08 00 00) before a Hardware Error Status reply: the SDK
    reads 0x04, "overheating", and tells the person to reboot a healthy servo."""
    with Emulator() as emu:
        bus = _bus(emu)
        try:
            emu.inject_noise(status_packet(1, 0, (2052).to_bytes(4, "little")))
            assert bus.read(1, XL430, "Hardware_Error_Status")[0] == 0
        finally:
            bus.close()


@pytest.mark.parametrize(
    ("late", "then"),
    [
        ("Hardware_Error_Status", "Present_Position"),
        ("Present_Position", "Hardware_Error_Status"),
        ("Present_Position", "Moving"),
    ],
)
def test_a_late_reply_is_never_taken_for_the_next_request(late, then):
    """A reply the adapter delivers after the timeout (here 150 ms; the bus waits ~34 ms) is
    drained or dropped as a stray, whenever it comes: the next read gets its own reply."""
    with Emulator() as emu:
        bus = _bus(emu, retries=0)
        try:
            emu.delay_replies(0.15, 1, deliver=True)
            with pytest.raises(BusTimeoutError, match=r"servo 1 .*no reply to a read of"):
                bus.read(1, XL430, late)
            assert bus.stats.drains == 1
            emu.clear_faults()
            value, _ = bus.read(1, XL430, then)
            assert value == emu.value(1, then)
        finally:
            bus.close()


def test_duplicated_replies_are_counted_and_never_read_twice():
    """Every reply twice, back to back: in a plain Sync Read servo 1's copy comes while the bus
    waits for servo 2, and servo 2's while it waits for servo 3: both strays, dropped."""
    with Emulator() as emu:
        bus = _bus(emu)
        try:
            emu.duplicate_replies()
            for item in ("Present_Position", "Hardware_Error_Status", "Present_Input_Voltage"):
                value, _ = bus.read(1, XL430, item)
                assert value == emu.value(1, item)
            before = bus.stats.strays
            values, _ = bus.sync_read(IDS, LABELS, 132, 4, "Present Position", fast=False)
            assert values == {i: emu.value(i, "Present_Position") for i in IDS}
            assert bus.stats.strays - before == 2 and bus.stats.retries == 0
            assert emu.stats.duplicated >= 6
        finally:
            bus.close()


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "plain"])
def test_a_refused_sync_read_names_the_servo_and_its_error(fast):
    """Reading past the control table: every servo answers Access Error (a Fast Sync Read
    still fills the refused slots, with padding that must never be read as data)."""
    from controller.errors import CommunicationError

    with Emulator() as emu:
        bus = _bus(emu)
        try:
            with pytest.raises(CommunicationError, match=r"servo 1 .*refused with Access Error"):
                bus.sync_read(IDS, LABELS, 250, 4, "past the table", fast=fast)
        finally:
            bus.close()


def test_a_reply_lost_among_strays_names_the_late_replies_not_the_cable():
    """Servo 1 is silent while servos 2 and 3 answer a plain Sync Read: the bus, waiting for
    servo 1's reply, sees only theirs, and says so (with the latency timer it assumed)."""
    with Emulator() as emu:
        bus = _bus(emu, retries=1)
        try:
            emu.drop_replies(1)
            with pytest.raises(
                BusTimeoutError,
                match=r"servo 1 .*other packets came in its "
                r"place.*latency timer: 16 ms, assumed",
            ):
                bus.sync_read(IDS, LABELS, 132, 4, "Present Position", fast=False)
        finally:
            bus.close()


# --- the backend's checks -----------------------------------------------------------------


def test_an_implausible_reading_is_read_again_not_used():
    """A stray that has the reply's id and length (so the bus must take it) but says the outer
    ring is 24 turns away: the backend refuses the reading and reads again."""
    cfg = load_config(GIMBAL_TOML)
    with Emulator() as emu, DynamixelBackend(cfg, 0.01, port=emu.port, fast_read=False) as b:
        b.enable_torque()
        before = b.read().position
        # The tick's block with [control] read = ["position"]: Present Position (Indirect Data).
        block = (100_000).to_bytes(4, "little", signed=True)
        emu.inject_noise(status_packet(1, 0, block))
        after = b.read().position
        assert after == pytest.approx(before, abs=2 * 2 * math.pi / 4096)
        assert b.bus.stats.implausible == 1


def test_old_firmware_without_fast_sync_read_uses_plain_reads_and_says_so():
    said: list[str] = []
    cfg = load_config(GIMBAL_TOML)
    specs = [ServoSpec(i, firmware=44) for i in IDS]
    with (
        Emulator(specs) as emu,
        DynamixelBackend(cfg, 0.01, port=emu.port, notify=said.append) as b,
    ):
        assert b.fast_read is False
        b.enable_torque()
        b.tick()
        assert b.read().position == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    assert any("no Fast Sync Read" in s for s in said)


def test_firmware_without_a_bus_watchdog_is_refused():
    cfg = load_config(GIMBAL_TOML)
    specs = [ServoSpec(i, firmware=37 if i == 2 else 48) for i in IDS]
    with (
        Emulator(specs) as emu,
        pytest.raises(
            HardwareFaultError,
            match=r"servo 2 \(middle\).*firmware v37 has no "
            r"Bus Watchdog.*v38",
        ),
    ):
        DynamixelBackend(cfg, 0.01, port=emu.port).__enter__()


def test_connect_sets_status_return_level_homing_offset_and_drive_mode():
    """Another tool left Status Return Level 1 (writes unanswered), a Homing Offset (every
    angle shifted) and Drive Mode reverse: connect puts each right and reports it."""
    cfg = load_config(GIMBAL_TOML)
    specs = [ServoSpec(i, status_return_level=1 if i == 1 else 2) for i in IDS]
    with Emulator(specs) as emu:
        emu.servo(2).values["Homing_Offset"] = 1024
        emu.servo(3).values["Drive_Mode"] = 0x01
        with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
            written = {(i, item) for i, item, _ in b.eeprom_writes}
            assert b.read().position == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
        assert {(1, "Status_Return_Level"), (2, "Homing_Offset"), (3, "Drive_Mode")} <= written
        assert emu.value(1, "Status_Return_Level") == 2
        assert emu.value(2, "Homing_Offset") == 0 and emu.value(3, "Drive_Mode") == 0


def test_a_servo_that_reboots_mid_run_stops_it_at_the_next_reading(tmp_path, capsys):
    """A power glitch on the middle servo: torque off, the ring limp. The run stops at the first
    tick whose reading follows the reboot, naming the servo (no extra transaction: Torque Enable
    is in the tick's own Sync Read)."""
    with RecordingEmulator() as emu:
        # 0.5 s after torque came on: mid-run, whatever connecting and planning took.
        def glitch() -> None:
            deadline = time.monotonic() + 30
            while emu.value(2, "Torque_Enable") == 0 and time.monotonic() < deadline:
                time.sleep(0.005)
            emu.power_cycle(2, after=0.5)

        threading.Thread(target=glitch, daemon=True).start()
        code = main(run_on_bus(short_tour(tmp_path), emu.port, tmp_path / "run.csv"))
        err = capsys.readouterr().err
        boot = emu.servo(2).boot_time
        goals_after = [e for e in emu.events("goal", 2) if e.t > boot]
        reads_after = [e for e in emu.events("hw_read", 2) if e.t > boot]
    assert code != 0
    assert re.search(r"servo 2 \(middle\).*torque went off by itself", err), err
    # Stopped at the first reading after the reboot: at most the goal of the tick whose reading
    # came just before it reached the servo, and no hold from its zeros.
    assert reads_after and len(goals_after) <= 1, goals_after


# --- turns ------------------------------------------------------------------------------------

_AT_400 = 2048 + round(400 / 360 * 4096)  # the outer ring at +400° [ticks]

THREE_MORE_TURNS = """
name = "three more turns"
[[waypoint]]
relative = true
rotvec_deg = [0, 0, 100]
[[waypoint]]
relative = true
rotvec_deg = [0, 0, 100]
[[waypoint]]
relative = true
rotvec_deg = [0, 0, 100]
"""


def _outer_at_400() -> list[ServoSpec]:
    return [ServoSpec(1, position=_AT_400), ServoSpec(2), ServoSpec(3)]


def test_a_power_cycle_forgets_turns_and_the_tour_past_the_range_is_refused(tmp_path, capsys):
    """The outer ring left at +400°; after a power cycle it reads +40°. The turns come back from
    the saved state, so three more +100° turns (to 700°, past its 540°) are refused, and not a
    single goal reaches the servos."""
    tour = tmp_path / "turns.toml"
    tour.write_text(THREE_MORE_TURNS)
    cfg = load_config(GIMBAL_TOML)
    with RecordingEmulator(_outer_at_400()) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port) as b:  # first connect: trusted, saved
            assert math.degrees(b.read().position[0]) == pytest.approx(400, abs=0.1)
        emu.power_cycle(1)
        assert emu.value(1, "Present_Position") == _AT_400 % 4096
        code = main(run_on_bus(tour, emu.port, tmp_path / "run.csv"))
        err = capsys.readouterr().err
        goals = emu.events("goal")
    assert code != 0
    assert re.search(r"unreachable|range|limit", err, re.IGNORECASE), err
    assert goals == [] or all(abs(e.value - e.present) <= 1 for e in goals)


def test_restored_turns_read_where_the_ring_really_is(tmp_path):
    cfg = load_config(GIMBAL_TOML)
    said: list[str] = []
    with Emulator(_outer_at_400()) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port, notify=said.append):
            pass
        assert any("no saved turn counts" in s for s in said)
        emu.power_cycle(1)
        said.clear()
        with DynamixelBackend(cfg, 0.01, port=emu.port, notify=said.append) as b:
            assert math.degrees(b.read().position[0]) == pytest.approx(400, abs=0.1)
            assert b.turn_offsets[1] == 4096
        assert any("forgot +1 turn(s)" in s for s in said)


def test_a_ring_turned_while_unpowered_refuses_to_move(tmp_path):
    cfg = load_config(GIMBAL_TOML)
    with Emulator(_outer_at_400()) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port):
            pass
        emu.power_cycle(1)
        emu.plant.set_torque(1, False)
        # Turned by hand by 30° while off: the within-turn reading no longer agrees.
        store = TurnStore.for_config(cfg.source)
        saved = store.load()
        store.save({**saved, 1: saved[1] + round(30 / 360 * 4096)})
        with pytest.raises(
            HardwareFaultError,
            match=r"servo 1 \(outer\): reads 40.0° but was "
            r"left at 430.0°.*gimbal turns --set outer=DEG",
        ):
            DynamixelBackend(cfg, 0.01, port=emu.port).__enter__()
        assert emu.value(1, "Torque_Enable") == 0
        # The person looks: the ring is at 400° (its reading's 40° plus one turn). Said so, the
        # next connect agrees and restores the turn.
        assert main(["turns", "--config", str(GIMBAL_TOML), "--set", "outer=400", "--yes"]) == 0
        with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
            assert math.degrees(b.read().position[0]) == pytest.approx(400, abs=0.1)


def test_gimbal_turns_shows_refuses_and_forgets(tmp_path, capsys):
    store = TurnStore.for_config(load_config(GIMBAL_TOML).source)
    assert main(["turns", "--config", str(GIMBAL_TOML)]) == 0
    assert "nothing saved yet" in capsys.readouterr().out
    assert main(["turns", "--config", str(GIMBAL_TOML), "--set", "middle=10", "--yes"]) == 2
    assert "JOINT one of outer, inner" in capsys.readouterr().err
    assert main(["turns", "--config", str(GIMBAL_TOML), "--set", "outer=600", "--yes"]) == 2
    assert "outside its range_deg [-540, 540]" in capsys.readouterr().err
    assert main(["turns", "--config", str(GIMBAL_TOML), "--set", "outer=-90", "--yes"]) == 0
    assert store.load() == {1: 2048 - 1024}
    assert main(["turns", "--config", str(GIMBAL_TOML), "--forget", "--yes"]) == 0
    assert store.load() == {}


def test_reboot_saves_the_turns_first_so_the_next_connect_restores_them(tmp_path):
    from controller.dynamixel.tools import reboot

    cfg = load_config(GIMBAL_TOML)
    store = TurnStore.for_config(cfg.source)
    with Emulator(_outer_at_400()) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port):
            pass
        store.forget()  # no state: only the reboot's own save can restore the turns
        store.save({})
        reboot(emu.port, 1_000_000, 1, turns=store)
        assert emu.value(1, "Present_Position") == _AT_400 % 4096
        with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
            assert math.degrees(b.read().position[0]) == pytest.approx(400, abs=0.1)


def test_gimbal_reboot_keeps_the_turns_for_the_next_connect(capsys):
    cfg = load_config(GIMBAL_TOML)
    store = TurnStore.for_config(cfg.source)
    with Emulator(_outer_at_400()) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port):
            pass
        store.forget()  # only the command's own save can bring the turn back
        assert main(["reboot", "1", "--port", emu.port, "--config", str(GIMBAL_TOML)]) == 0
        assert "restored at the next connect" in capsys.readouterr().out
        assert emu.value(1, "Present_Position") == _AT_400 % 4096
        with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
            assert math.degrees(b.read().position[0]) == pytest.approx(400, abs=0.1)


def test_the_turn_store_survives_only_whole_writes(tmp_path):
    store = TurnStore(Path(tmp_path) / "t.json")
    assert store.load() == {}
    store.save({1: 6599, 3: -12})
    assert store.load() == {1: 6599, 3: -12}
    store.path.write_text("{not json")
    from controller.errors import ConfigError

    with pytest.raises(ConfigError, match=r"t.json: expected saved turn counts"):
        store.load()


def test_the_packet_timeout_comes_from_the_adapters_latency_timer(monkeypatch, tmp_path):
    """An adapter whose latency timer is 100 ms (sysfs says so; the maximum is 255) delivers
    replies that late: sized from it, the bus waits for a 60 ms late reply instead of timing
    out at the SDK's ~34 ms."""
    import os

    from controller.dynamixel import bus as bus_module
    from controller.dynamixel import serial_port

    with Emulator() as emu:
        tty = tmp_path / os.path.basename(os.path.realpath(emu.port))
        tty.mkdir()
        (tty / "latency_timer").write_text("100\n")
        monkeypatch.setattr(
            bus_module, "latency_timer", lambda port: serial_port.latency_timer(port, tmp_path)
        )
        bus = _bus(emu, retries=0)
        try:
            assert (bus.latency_ms, bus.latency_source) == (100.0, "sysfs")
            emu.delay_replies(0.06, 1, deliver=True)
            value, _ = bus.read(1, XL430, "Present_Position")
            assert value == emu.value(1, "Present_Position")
            assert bus.stats.timeouts == 0
        finally:
            bus.close()


def test_a_baud_rate_the_sdk_cannot_set_is_refused_before_the_port_opens(capsys):
    """4.5 Mbps is a servo baud rate the SDK's PortHandler refuses: the config check and the
    --baud check agree, one line, nothing opened."""
    code = main(
        [
            "run",
            str(GIMBAL_TOML.parent / "tours" / "basic.toml"),
            "--backend",
            "dynamixel",
            "--port",
            "/dev/null",
            "--baud",
            "4500000",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert re.search(r"--baud: expected one of .*4000000, got 4500000", err), err


def test_a_servo_that_reboots_while_limp_is_not_trusted_nor_its_turns_overwritten():
    """Between connect and torque-on the outer servo browns out: its block reads all zeros
    (the indirect map is back to its defaults). Trusting that would write goal 0 with torque on
    and save 0 as its turn count."""
    cfg = load_config(GIMBAL_TOML)
    store = TurnStore.for_config(cfg.source)
    with Emulator(_outer_at_400()) as emu:
        b = DynamixelBackend(cfg, 0.01, port=emu.port)
        with (
            pytest.raises(
                HardwareFaultError,
                match=r"servo 1 \(outer\).*rebooted since "
                r"connect.*nothing was trusted",
            ),
            b,
        ):
            emu.power_cycle(1)
            time.sleep(1.5)  # long enough for a jump to tick 0 to look plausible
            b.enable_torque()
        assert emu.value(1, "Torque_Enable") == 0
        assert store.load()[1] == _AT_400


def test_a_lost_torque_acknowledgement_still_ends_with_every_servo_released():
    """Servo 3's acknowledgement of torque on is lost (the write itself arrived): the stop
    path must release all three, and none was on without its watchdog."""
    from controller.errors import CommunicationError

    cfg = load_config(GIMBAL_TOML)
    with RecordingEmulator() as emu:
        b = DynamixelBackend(cfg, 0.01, port=emu.port)
        with pytest.raises(CommunicationError, match=r"servo 3 \(inner\).*Torque_Enable"), b:
            # Its replies to the state read, the goal and the watchdog; not to torque on.
            emu.drop_replies(3, after=3)
            b.enable_torque()
        torque = [e for e in emu.events("write", 3) if e.address == 64]
        assert torque and torque[0].value == 1  # it did go on ...
        watchdog = [e for e in emu.events("write", 3) if e.address == 98 and e.value > 0]
        assert watchdog and watchdog[0].t < torque[0].t  # ... armed before
    assert [emu.value(i, "Torque_Enable") for i in IDS] == [0, 0, 0]
