"""The Dynamixel backend through the real dynamixel-sdk over a pty, against ``sim.emulator``.

The emulator runs on the real monotonic clock here (the backend ticks on it), so the tours are
short. What reached the servos is read from :class:`tests.dxl_helpers.RecordingEmulator`'s record.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import pytest

from controller.config import load_config
from controller.dynamixel import control_table as ct
from controller.dynamixel.backend import DynamixelBackend, ServoJoint
from controller.dynamixel.tools import reboot, scan
from controller.errors import CommunicationError, ConfigError, HardwareFaultError
from controller.gimbal import Gimbal
from controller.scalar import angle
from controller.session import run_tour
from controller.tour import load_tour
from sim.emulator import ServoSpec
from tests.dxl_helpers import (
    ADDR_TORQUE_ENABLE,
    GIMBAL_TOML,
    RecordingEmulator,
    config_with,
    short_tour,
)
from tests.emulator_helpers import ADDR_GOAL_POSITION, sdk_port

IDS = (1, 2, 3)
#: Start away from tick 2048 so "goal = present" is not trivially the boot value.
START_TICKS = (2300, 1900, 2100)


def _fk_of_servos(emu, gimbal: Gimbal, cfg_path: Path) -> tuple[float, ...]:
    cfg = load_config(cfg_path)
    joints = [ServoJoint.from_config(i, j) for i, j in enumerate(cfg.joints)]
    theta = [j.angle(emu.value(j.id, "Present_Position")) for j in joints]
    return gimbal.forward_one(tuple(theta))  # type: ignore[arg-type]


@pytest.fixture
def emu():
    with RecordingEmulator(
        [ServoSpec(i, position=p) for i, p in zip(IDS, START_TICKS, strict=True)]
    ) as e:
        # A stale goal far from where the servos are: the classic slam when torque comes on.
        with sdk_port(e) as (port, ph):
            for i in IDS:
                ph.write4ByteTxRx(port, i, ADDR_GOAL_POSITION, 3500)
        e.record.clear()
        yield e


@pytest.mark.watchdog
def test_tour_runs_end_to_end_and_ends_at_the_last_waypoint(emu, tmp_path):
    tour = short_tour(tmp_path)
    watchdog: list[int] = []

    def probe(t: float, total: float) -> None:  # called by the loop every 50 ticks
        watchdog.extend(emu.value(i, "Bus_Watchdog") for i in IDS)

    outcome = run_tour(
        tour,
        GIMBAL_TOML,
        backend="dynamixel",
        port=emu.port,
        rate_hz=100,
        log=tmp_path / "run.csv",
        progress=probe,
        settle=0.3,
    )
    r = outcome.result
    assert r.status == "ok"
    # FK of what the servos report now vs the tour's last waypoint.
    q = _fk_of_servos(emu, load_config(GIMBAL_TOML).gimbal(), GIMBAL_TOML)
    last = load_tour(tour).waypoints[-1].q
    assert math.degrees(angle(last, q)) < 0.2
    # The first goal each servo received is where it stood: no jump to the stale 3500.
    for i, start in zip(IDS, START_TICKS, strict=True):
        first = emu.events("goal", i)[0]
        assert first.value == first.present == start
        assert first.torque == 0  # written before torque came on
    # The watchdog was armed (100 ms = 5 × 20 ms) all through the run, and disarmed after.
    assert watchdog and set(watchdog) == {5}
    assert [emu.value(i, "Bus_Watchdog") for i in IDS] == [0, 0, 0]
    # on_exit = "release" (the default): torque off at the end.
    assert [emu.value(i, "Torque_Enable") for i in IDS] == [0, 0, 0]
    # Ticks on the monotonic clock: late ones are counted. How many depends on the machine's
    # load, so no wall-clock bound here (`gimbal bench bus` measures rates).
    assert isinstance(r.late_ticks, int) and 0 <= r.late_ticks < r.ticks


def test_a_normal_end_lets_the_last_goal_be_reached(tmp_path):
    """No settle time, on the MuJoCo servos (which trail a moving goal): the loop ends while they
    are still short of the plan's end. A clean exit keeps the planned final goal (a hold at the
    present position would freeze them short of it), waits until they stop, then releases."""
    from sim.emulator.plant import MujocoPlant, servo_specs

    cfg = load_config(GIMBAL_TOML)
    tour = tmp_path / "quick.toml"
    tour.write_text('[[waypoint]]\neuler = { seq = "ZYX", deg = [40, -20, 30] }\n')
    with RecordingEmulator(servo_specs(cfg), plant=MujocoPlant(cfg)) as emu:
        outcome = run_tour(
            tour,
            cfg,
            backend="dynamixel",
            port=emu.port,
            rate_hz=100,
            log=tmp_path / "run.csv",
            settle=0.0,
        )
        end = outcome.trajectory.segments[-1].joints_end
        planned = [
            ServoJoint.from_config(i, j).ticks(a)
            for i, (j, a) in enumerate(zip(cfg.joints, end, strict=True))
        ]
        last_goal = [emu.events("goal", i)[-1].value for i in IDS]
        present = [emu.value(i, "Present_Position") for i in IDS]
        torque = [emu.value(i, "Torque_Enable") for i in IDS]
    assert outcome.result.status == "ok"
    assert last_goal == planned
    # Within the P-only loop's friction dead band of the goal (a few ticks, see
    # tests/test_backend_contract.py), not a trailing lag's worth short of it.
    assert max(abs(p - g) for p, g in zip(present, planned, strict=True)) <= 4
    assert torque == [0, 0, 0]


@pytest.mark.watchdog
def test_on_exit_hold_keeps_torque_and_disarms_the_watchdog(emu, tmp_path):
    cfg = config_with(tmp_path, {'on_exit = "release"': 'on_exit = "hold"'})
    outcome = run_tour(
        short_tour(tmp_path),
        cfg,
        backend="dynamixel",
        port=emu.port,
        rate_hz=100,
        log=tmp_path / "run.csv",
        settle=0.1,
    )
    assert outcome.result.status == "ok"
    assert [emu.value(i, "Torque_Enable") for i in IDS] == [1, 1, 1]
    # Disarmed: without it the servos would trip 100 ms after the host went quiet.
    assert [emu.value(i, "Bus_Watchdog") for i in IDS] == [0, 0, 0]
    # Holding where the run ended: goal = present position.
    for i in IDS:
        assert abs(emu.value(i, "Goal_Position") - emu.value(i, "Present_Position")) <= 1


def test_eeprom_written_only_when_different_and_only_with_torque_off(emu, tmp_path):
    cfg = load_config(config_with(tmp_path, {'on_exit = "release"': 'on_exit = "hold"'}))
    with DynamixelBackend(cfg, 0.01, port=emu.port) as b:  # first connect: factory settings
        assert b.eeprom_writes  # modes and limits differ from the factory's
        b.enable_torque()
    eeprom = [e for e in emu.events("write") if e.address < 64]
    assert {(e.id, e.address) for e in eeprom} == {(1, 11), (3, 11), (2, 48), (2, 52)}
    assert all(e.torque == 0 for e in eeprom)
    assert [emu.value(i, "Torque_Enable") for i in IDS] == [1, 1, 1]  # held
    assert emu.value(2, "Min_Position_Limit") == 2048 - 1365
    assert emu.value(1, "Operating_Mode") == ct.OperatingMode.EXTENDED_POSITION
    emu.record.clear()
    # Second connect with the same config: nothing to write, torque left on as found.
    with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        assert b.eeprom_writes == []
        assert b.torque_enabled
    assert [e for e in emu.events("write") if e.address < 64] == []
    assert not [e for e in emu.events("write") if e.address == ADDR_TORQUE_ENABLE]
    # A narrower middle range: torque off first (it was on), then only servo 2's limits.
    emu.record.clear()
    narrow = load_config(
        config_with(tmp_path, {"range_deg = [-120, 120]": "range_deg = [-90, 90]"})
    )
    with DynamixelBackend(narrow, 0.01, port=emu.port, on_exit="release"):
        pass
    writes = emu.events("write")
    eeprom = [e for e in writes if e.address < 64]
    assert {(e.id, e.address) for e in eeprom} == {(2, 48), (2, 52)}
    assert all(e.torque == 0 for e in eeprom)
    off = [k for k, e in enumerate(writes) if e.id == 2 and e.address == ADDR_TORQUE_ENABLE]
    assert off and off[0] < writes.index(eeprom[0])
    assert emu.value(2, "Max_Position_Limit") == 2048 + 1024


def test_missing_servo_names_id_port_baud_and_doctor(tmp_path):
    with RecordingEmulator([ServoSpec(1), ServoSpec(2)]) as emu:
        b = DynamixelBackend(load_config(GIMBAL_TOML), 0.01, port=emu.port)
        with pytest.raises(
            CommunicationError, match=r"servo 3 \(inner\) did not answer a ping"
        ) as e:
            b.__enter__()
    msg = str(e.value)
    assert emu.port in msg and "1000000 bps" in msg and "gimbal doctor" in msg
    assert "\n" not in msg


def test_wrong_model_number_names_servo_expected_and_found():
    servos = [ServoSpec(1), ServoSpec(2, "XM430-W350"), ServoSpec(3)]
    with RecordingEmulator(servos) as emu:
        b = DynamixelBackend(load_config(GIMBAL_TOML), 0.01, port=emu.port)
        with pytest.raises(
            ConfigError,
            match=r"servo 2 \(middle\).*expected a XL430-W250 \(model "
            r"number 1060\).*got XM430-W350 \(model number 1020\)",
        ):
            b.__enter__()
        assert not emu.events("write")  # refused before anything was written


def test_latched_hardware_error_refuses_to_connect_until_reboot(emu):
    emu.inject_hardware_error(3, "overheating")
    cfg = load_config(GIMBAL_TOML)
    with pytest.raises(
        HardwareFaultError, match=r"servo 3 \(inner\).*overheating.*gimbal reboot 3"
    ):
        DynamixelBackend(cfg, 0.01, port=emu.port).__enter__()
    info = reboot(emu.port, 1_000_000, 3)
    assert info.hardware_error == 0 and info.model == "XL430-W250"
    with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        assert b.read().position


def test_scan_finds_every_servo_with_model_voltage_temperature():
    servos = [ServoSpec(1), ServoSpec(4, "XM430-W350")]
    with RecordingEmulator(servos) as emu:
        emu.inject_hardware_error(4, "input voltage")
        found = scan(emu.port, [1_000_000])
    assert [(s.id, s.model, s.baudrate) for s in found] == [
        (1, "XL430-W250", 1_000_000),
        (4, "XM430-W350", 1_000_000),
    ]
    assert found[0].voltage == pytest.approx(11.1) and found[1].voltage == pytest.approx(12.0)
    assert found[1].hardware_error_names == ("input voltage",)
    assert all(s.temperature is not None and s.firmware > 0 for s in found)


def test_enable_torque_sets_goal_to_present_first_then_holds(emu):
    cfg = load_config(GIMBAL_TOML)
    with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        before = b.read().position
        b.enable_torque()
        for _ in range(10):
            b.tick()
        assert b.read().position == before
    goal_then_torque = [
        e
        for e in emu.record
        if e.kind == "goal" or (e.kind == "write" and e.address == ADDR_TORQUE_ENABLE)
    ]
    for i in IDS:
        mine = [e for e in goal_then_torque if e.id == i]
        assert mine[0].kind == "goal" and mine[0].value == mine[0].present
        assert mine[1].kind == "write" and mine[1].value == 1


# --- ticks <-> angles --------------------------------------------------------------------------


def _joint(range_deg=(-120, 120), sign=1, offset_deg=0.0) -> ServoJoint:
    j = load_config(GIMBAL_TOML).joints[1]
    rng = (math.radians(range_deg[0]), math.radians(range_deg[1]))
    j = replace(j, range=rng, sign=sign, offset=math.radians(offset_deg))
    return ServoJoint.from_config(1, j)


def test_tick_2048_is_zero_and_quarter_turns():
    j = _joint()
    assert j.angle(2048) == 0.0
    assert j.angle(3072) == pytest.approx(math.pi / 2)
    assert j.ticks(-math.pi / 2) == 1024


def test_sign_and_offset_follow_the_documented_formula():
    j = _joint(sign=-1, offset_deg=10.0, range_deg=(-90, 90))
    for ticks in (1200, 2048, 2900):
        expected = -1 * (ticks - 2048) * 2 * math.pi / 4096 - math.radians(10)
        assert j.angle(ticks) == pytest.approx(expected)
        assert j.ticks(j.angle(ticks)) == ticks


def test_range_within_one_turn_is_position_mode_with_limits():
    j = _joint(range_deg=(-120, 120))
    assert j.mode == ct.OperatingMode.POSITION
    assert (j.lo_tick, j.hi_tick) == (2048 - 1365, 2048 + 1365)
    assert j.ticks(math.radians(170)) == j.hi_tick  # goals stay inside the servo's limits


def test_range_beyond_one_turn_is_extended_mode_and_negative_ticks_read_right():
    j = _joint(range_deg=(-540, 540))
    assert j.mode == ct.OperatingMode.EXTENDED_POSITION
    assert j.ticks(math.radians(-400)) == 2048 - round(400 / 360 * 4096)
    assert j.ticks(math.radians(-400)) < 0
    assert j.angle(j.ticks(math.radians(-400))) == pytest.approx(math.radians(-400), abs=1e-3)


def test_extended_mode_multi_turn_goal_reaches_the_servo(emu):
    cfg = load_config(GIMBAL_TOML)  # outer joint: [-540, 540] -> extended
    with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        b.enable_torque()
        start = b.read().position
        target = (math.radians(-300), start[1], start[2])
        steps = 400  # 4 s at 100 Hz: a ramp at ~80°/s, below the joint's 120°/s
        for k in range(1, steps + 41):
            s = min(1.0, k / steps)
            b.tick()
            b.read()
            b.write_goal((start[0] + s * (target[0] - start[0]), start[1], start[2]))
        assert b.read().position[0] == pytest.approx(target[0], abs=2 * math.pi / 4096)
    assert emu.value(1, "Present_Position") < 0


def test_a_goal_far_from_the_trusted_position_is_refused_and_not_sent(tmp_path):
    from controller.errors import UnsafeGoalError
    from tests.dxl_helpers import RecordingEmulator

    cfg = load_config(GIMBAL_TOML)
    with RecordingEmulator() as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        b.enable_torque()
        start = b.read().position
        sent = len(emu.events("goal", 1))
        with pytest.raises(
            UnsafeGoalError,
            match=r"servo 1 \(outer\): goal -300.0° is .* "
            r"nothing was sent",
        ):
            b.write_goal((math.radians(-300), start[1], start[2]))
        emu.settle()
        assert len(emu.events("goal", 1)) == sent
        # A planned step (one period at the joint's speed limit) passes.
        b.write_goal((start[0] + 0.01 * cfg.joints[0].max_velocity, start[1], start[2]))
        emu.settle()
        assert len(emu.events("goal", 1)) == sent + 1
        # After a host hiccup (80 ms without a goal or a reading) the plan has moved on 80 ms
        # more: that goal is planned too, and passes; twice that jump right after a goal and a
        # fresh reading does not.
        v = cfg.joints[0].max_velocity
        b.read()
        time.sleep(0.08)
        hiccup = start[0] + 0.01 * v + 0.09 * v
        b.write_goal((hiccup, start[1], start[2]))
        emu.settle()
        assert len(emu.events("goal", 1)) == sent + 2
        b.read()
        with pytest.raises(UnsafeGoalError):
            b.write_goal((hiccup + 0.2 * v, start[1], start[2]))


def test_a_prepared_goal_is_checked_against_the_reading_that_follows_it(tmp_path):
    """The loop readies its goal before the tick's reading arrives (``prepare_goal``): the
    reading that follows still decides. A far goal prepared is refused and not sent; a
    different goal written after a prepared one is the one sent; a bad one is refused by the
    write, as without preparing."""
    from controller.errors import UnsafeGoalError
    from tests.dxl_helpers import RecordingEmulator

    cfg = load_config(GIMBAL_TOML)
    with RecordingEmulator() as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        b.enable_torque()
        start = b.read().position
        sent = len(emu.events("goal", 1))
        far = (math.radians(-300), start[1], start[2])
        b.prepare_goal(far)
        b.read()
        with pytest.raises(UnsafeGoalError, match="nothing was sent"):
            b.write_goal(far)
        emu.settle()
        assert len(emu.events("goal", 1)) == sent
        step = 0.005 * cfg.joints[0].max_velocity
        prepared, written = (start[0] + step, *start[1:]), (start[0] - step, *start[1:])
        b.prepare_goal(prepared)
        b.read()
        b.write_goal(written)
        emu.settle()
        goals = emu.events("goal", 1)
        assert len(goals) == sent + 1
        b.write_goal(prepared)  # the same as prepared, but no longer prepared: framed anew
        emu.settle()
        assert len(emu.events("goal", 1)) == sent + 2
        assert goals[-1].value < emu.events("goal", 1)[-1].value  # -step, then +step
        b.prepare_goal((math.nan, 0.0, 0.0))  # left for the write to refuse
        with pytest.raises(ValueError, match="finite"):
            b.write_goal((math.nan, 0.0, 0.0))


# --- a real gimbal -----------------------------------------------------------------------------


@pytest.mark.hardware
def test_real_gimbal_connects_and_holds(request):
    port = request.config.getoption("--port")
    with DynamixelBackend(load_config(GIMBAL_TOML), 0.01, port=port) as b:
        before = b.read().position
        b.enable_torque()
        for _ in range(50):
            b.tick()
        after = b.read().position
    assert max(abs(a - c) for a, c in zip(before, after, strict=True)) < math.radians(1)


# --- the emulator on the MuJoCo gimbal ---------------------------------------------------------


def test_tour_through_the_bus_drives_the_mujoco_gimbal(tmp_path):
    """The whole hardware path on the simulated gimbal: SDK -> pty -> emulator -> MuJoCo."""
    from sim.emulator import Emulator
    from sim.emulator.plant import MujocoPlant, servo_specs

    cfg = load_config(GIMBAL_TOML)
    tour = short_tour(tmp_path)
    plant = MujocoPlant(cfg)
    with Emulator(servo_specs(cfg), plant=plant) as emu:
        outcome = run_tour(
            tour,
            cfg,
            backend="dynamixel",
            port=emu.port,
            rate_hz=100,
            log=tmp_path / "run.csv",
            settle=0.3,
        )
        q = _fk_of_servos(emu, cfg.gimbal(), GIMBAL_TOML)
    assert outcome.result.status == "ok"
    # The factory P-only loop stops inside the gearbox friction dead band (a few ticks per
    # joint, see tests/test_backend_contract.py), so the bound is looser than the ideal 0.2°.
    assert math.degrees(angle(load_tour(tour).waypoints[-1].q, q)) < 0.6
    assert outcome.result.rms_err_deg < 1.5


# --- a Sync Read in flight ------------------------------------------------------------------


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "plain"])
def test_read_in_flight_is_taken_by_the_next_sync_read(emu, fast):
    """tick() sends the next Sync Read at once and read() takes its replies: one instruction
    on the bus, not two, and the values are the servos' present positions."""
    from controller.dynamixel.bus import Bus

    bus = Bus(emu.port, 1_000_000)
    bus.open()
    try:
        ids, labels = IDS, {i: f"servo {i}" for i in IDS}
        sent = emu.stats.packets
        bus.begin_sync_read(ids, 132, 4, "Present Position", fast=fast)
        values, _ = bus.sync_read(ids, labels, 132, 4, "Present Position", fast=fast)
        emu.settle()
        assert emu.stats.packets - sent == 1
        assert values == {i: emu.value(i, "Present_Position") for i in IDS}
        assert bus.stats.retries == bus.stats.fast_fallbacks == 0
    finally:
        bus.close()


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "plain"])
def test_read_in_flight_is_dropped_before_any_other_transaction(emu, fast):
    """Another transaction first takes and drops the replies of a read in flight: its own
    answer is its own (not a stale status packet), and the SDK's port is not left busy."""
    from controller.dynamixel import control_table as ct
    from controller.dynamixel.bus import Bus

    bus = Bus(emu.port, 1_000_000)
    bus.open()
    spec = ct.model("XL430-W250")
    try:
        bus.begin_sync_read(IDS, 132, 4, "Present Position", fast=fast)
        model, _ = bus.read(2, spec, "Model_Number")
        assert model == spec.model_number
        bus.begin_sync_read(IDS, 132, 4, "Present Position", fast=fast)
        # A read of other items (Hardware Error Status) does not take the positions for its own.
        status, _ = bus.sync_read(IDS, {}, 70, 1, "Hardware Error Status", fast=fast)
        assert status == {1: 0, 2: 0, 3: 0}
        bus.begin_sync_read(IDS, 132, 4, "Present Position", fast=fast)
        bus.sync_write(116, 4, dict(zip(IDS, START_TICKS, strict=True)), "Goal Position")
        emu.settle()
        assert [emu.value(i, "Goal_Position") for i in IDS] == list(START_TICKS)
        assert bus.stats.timeouts == bus.stats.corrupt == 0
    finally:
        bus.close()


def test_supply_voltage_is_read_at_connect_and_sets_the_goal_lead(tmp_path):
    """Present Input Voltage at connect, per servo; the goal lead (the position loop's lag,
    inversely proportional to the supply) follows it, and the run's sidecar records both."""
    import json

    from controller.loop import servo_lag
    from controller.session import lead_for
    from sim.emulator import Emulator

    volts = (11.1, 12.0, 9.6)
    specs = [ServoSpec(i, position=2048, voltage=v) for i, v in zip(IDS, volts, strict=True)]
    cfg = load_config(GIMBAL_TOML)
    with Emulator(specs) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port) as backend:
            assert backend.supply_voltages == pytest.approx(volts, abs=0.05)
            lead = lead_for(cfg, "dynamixel", backend.supply_voltages)
        outcome = run_tour(
            short_tour(tmp_path),
            cfg,
            backend="dynamixel",
            port=emu.port,
            rate_hz=100,
            log=tmp_path / "run.csv",
            settle=0.1,
        )
    rated = lead_for(cfg, "dynamixel")
    assert lead == pytest.approx([servo_lag("XL430-W250", v) for v in volts])
    assert lead[2] > rated[2] > lead[1]  # 9.6 V: slower than rated, so a longer lag; 12 V shorter
    meta = json.loads((tmp_path / "run.csv.json").read_text())
    assert meta["supply_voltages_v"] == pytest.approx(volts, abs=0.05)
    assert meta["goal_lead_s"] == pytest.approx(lead)
    assert outcome.result.status == "ok"


def test_a_stray_status_packet_in_a_fast_sync_read_is_dropped(emu):
    """A servo's late status packet on the line where the Fast Sync Read's reply should come
    (dynamixel-sdk 4.1's fastSyncRead raises IndexError on it). The bus matches replies itself:
    the stray is dropped and counted, the real reply taken, no retry."""
    from controller.dynamixel.bus import Bus
    from sim.emulator.protocol2 import status_packet

    bus = Bus(emu.port, 1_000_000)
    bus.open()
    try:
        emu.inject_noise(status_packet(2, 0, (2048).to_bytes(4, "little")))
        values, _ = bus.sync_read(IDS, {i: f"servo {i}" for i in IDS}, 132, 4, "Present Position")
        assert values == {i: emu.value(i, "Present_Position") for i in IDS}
        assert bus.stats.strays == 1 and bus.stats.retries == bus.stats.fast_fallbacks == 0
    finally:
        bus.close()
