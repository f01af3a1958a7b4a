"""``gimbal setup``, ``gimbal calibrate`` and ``gimbal check`` against the pty emulator, through
the real dynamixel-sdk (and ``controller.cli.main`` where a person would type them).

The test rigs (documented hooks of the emulator, a test double of this repository):

- :class:`Bench`: three factory-fresh servos (all id 1 at 57 600 bps) beside one adapter; only
  those in ``plugged`` are on the bus (``_listening`` skips the others), so "connect only this
  servo" is a set operation.
- :class:`HandPlant`: the emulator's ideal servos plus a hand that turns a limp ring.
- :class:`SimEye`: the MuJoCo payload orientation behind a physics-coupled emulator, read under
  the emulator's lock (the physics steps on its thread): an observer independent of the
  encoders, as a person or an IMU would be.
"""

from __future__ import annotations

import math
import re
import shutil
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from controller import quaternion as qmath
from controller.cli import main
from controller.config import load_config, parse_config
from controller.dynamixel import control_table as ct
from controller.dynamixel.backend import DynamixelBackend
from controller.dynamixel.calibration import calibrate_joint, edit_config_text
from controller.dynamixel.convention_check import Seen, Step, check_conventions
from controller.dynamixel.tools import find_lone_servo, scan
from controller.errors import BusTimeoutError, ConfigError
from sim.emulator import Emulator, ProfilePlant, ServoSpec, VirtualServo
from sim.emulator.plant import MujocoPlant, servo_specs
from tests.dxl_helpers import GIMBAL_TOML, config_with
from tests.emulator_helpers import ADDR_TORQUE_ENABLE, sdk_port

ADDR_ID = 7

CFG = load_config(GIMBAL_TOML)
MIDDLE_SIGN = 'name = "middle"\naxis = [0, 1, 0]\nrange_deg = [-120, 120]\nservo = "XL430-W250"\nid = 2\noffset_deg = 0\nsign = 1'  # noqa: E501


class Bench(Emulator):
    """Factory-fresh servos (id 1 @ 57 600) keyed 1..n; only ``plugged`` keys are on the bus."""

    def __init__(self, models: tuple[str, ...] = ("XL430-W250",) * 3) -> None:
        specs = [ServoSpec(k, m) for k, m in enumerate(models, 1)]
        super().__init__(specs, baudrate=57_600)
        for servo in self.servos.values():
            servo.values["ID"] = 1  # as shipped: every servo is id 1
        self.plugged: set[int] = set()

    def plug(self, *keys: int) -> None:
        with self._lock:
            self.plugged = set(keys)

    def _listening(self, rate: int | None) -> Iterator[VirtualServo]:
        for servo in super()._listening(rate):
            if servo.key in self.plugged:
                yield servo


class HandPlant(ProfilePlant):
    """Ideal servos, and a hand: ``turn(id, ticks)`` puts a (limp) joint at ``ticks``."""

    def turn(self, servo_id: int, ticks: float) -> None:
        self._axes[servo_id].pos = float(ticks)


class SimEye:
    """The true payload orientation of a MuJoCo-coupled emulator, as an Observer."""

    def __init__(self, emu: Emulator, plant: MujocoPlant) -> None:
        self.emu, self.plant = emu, plant
        m = plant.gimbal.model
        self._adr = int(m.sensor_adr[m.sensor("payload_quat").id])
        self._start: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def orientation(self) -> tuple[float, float, float, float]:
        with self.emu._lock:  # the physics steps on the emulator's thread
            self.emu.update()
            w, x, y, z = self.plant.gimbal.data.sensordata[self._adr : self._adr + 4].tolist()
        return (w, x, y, z)

    def watch(self, step: Step) -> None:
        self._start = self.orientation()

    def saw(self, step: Step) -> Seen:
        rotvec = qmath.delta_world(self._start, self.orientation()).tolist()
        return Seen(rotvec=tuple(rotvec), orientation=self._start)  # type: ignore[arg-type]


def _answers(monkeypatch: pytest.MonkeyPatch, respond: Callable[[str], str]) -> list[str]:
    """Replace input(): ``respond(prompt)`` answers; returns the prompts seen."""
    prompts: list[str] = []

    def fake_input(prompt: str = "") -> str:
        prompts.append(prompt)
        return respond(prompt)

    monkeypatch.setattr("builtins.input", fake_input)
    return prompts


# --- gimbal setup ------------------------------------------------------------------------------


def test_setup_renumbers_three_factory_servos_one_at_a_time(monkeypatch, capsys):
    with Bench() as bench:
        order = iter([1, 2, 3])

        def respond(prompt: str) -> str:
            if "connected" in prompt:
                bench.plug(next(order))  # unplug the last, connect the next
            return "y"

        prompts = _answers(monkeypatch, respond)
        assert main(["setup", "--port", bench.port]) == 0
        for key, want in zip((1, 2, 3), (1, 2, 3), strict=True):
            assert bench.value(key, "ID") == want
            assert ct.BAUD_RATES[bench.value(key, "Baud_Rate")] == 1_000_000
            assert bench.value(key, "Return_Delay_Time") == 0
        bench.plug(1, 2, 3)  # daisy-chained: the backend's bus
        assert [(s.id, s.model) for s in scan(bench.port, [1_000_000])] == [
            (1, "XL430-W250"),
            (2, "XL430-W250"),
            (3, "XL430-W250"),
        ]
    out = capsys.readouterr().out
    assert sum("connected" in p for p in prompts) == 3
    assert "Write id 2, 1000000 bps, Return Delay Time 0" in "".join(prompts)
    assert "ok: XL430-W250 answers as id 3 at 1000000 bps" in out
    assert "ID 1 -> 2; Return Delay Time 500 µs -> 0; Baud Rate 57600 -> 1000000 bps" in out
    assert "`gimbal doctor --port" in out and "then `gimbal calibrate`" in out


def test_setup_yes_switches_torque_off_before_the_eeprom(capsys):
    with Bench() as bench:
        bench.plug(1)
        with sdk_port(bench, 57_600) as (port, ph):
            ph.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1)  # someone left torque on
        assert main(["setup", "--port", bench.port, "--joint", "inner", "--yes"]) == 0
        assert bench.value(1, "ID") == 3 and bench.value(1, "Torque_Enable") == 0
    assert "Torque Enable 1 -> 0; ID 1 -> 3" in capsys.readouterr().out


def test_setup_refuses_when_two_servos_answer_and_writes_nothing(capsys):
    with Bench() as bench:
        bench.plug(2)
        with sdk_port(bench, 57_600) as (port, ph):
            ph.write1ByteTxRx(port, 1, ADDR_ID, 5)  # a servo used elsewhere before: id 5
        bench.plug(1, 2)  # connected together with a new one
        assert main(["setup", "--port", bench.port, "--joint", "middle", "--yes"]) == 2
        err = capsys.readouterr().err.strip()
        assert bench.value(1, "ID") == 1 and bench.value(2, "ID") == 5
        assert bench.value(1, "Baud_Rate") == bench.value(2, "Baud_Rate") == 1
    assert len(err.splitlines()) == 1
    assert "2 servos answer" in err and "(id 1 at 57600 bps, id 5 at 57600 bps)" in err
    assert "connect only the middle servo" in err


def test_setup_declined_writes_nothing(monkeypatch, capsys):
    with Bench() as bench:
        bench.plug(1)
        _answers(monkeypatch, lambda prompt: "" if "connected" in prompt else "n")
        assert main(["setup", "--port", bench.port, "--joint", "outer"]) == 1
        assert bench.value(1, "Baud_Rate") == 1 and bench.value(1, "Return_Delay_Time") == 250
    assert "nothing written" in capsys.readouterr().out


def test_find_lone_servo_errors_name_the_next_step():
    with Bench(("XM430-W350", "XL430-W250")) as bench:
        with pytest.raises(BusTimeoutError, match=r"no servo answered on .* at 57600 bps.*LED"):
            find_lone_servo(bench.port, CFG.joints[0], (57_600,))
        bench.plug(1)
        with pytest.raises(ConfigError, match=r"is XM430-W350, expected XL430-W250 for the outer"):
            find_lone_servo(bench.port, CFG.joints[0], (57_600,))
        assert bench.value(1, "ID") == 1


def test_setup_unknown_joint_is_one_line(capsys):
    assert main(["setup", "--port", "/dev/null", "--joint", "elbow", "--yes"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"gimbal setup: error: --joint: expected one of outer, middle, inner (config "
        f"{GIMBAL_TOML}), got elbow"
    )


# --- gimbal calibrate ---------------------------------------------------------------------------


def test_calibrate_joint_sign_and_offset():
    outer = CFG.joints[0]
    cal = calibrate_joint(0, outer, 2048 + 100, 2048 + 400)
    assert (cal.sign, cal.offset_deg) == (1, round(100 * 360 / 4096, 2))
    cal = calibrate_joint(0, outer, 2048 + 100, 2048 - 300)
    assert (cal.sign, cal.offset_deg) == (-1, -round(100 * 360 / 4096, 2))
    # θ = 0 at the zero pose with the computed values (to the 0.01° the config keeps).
    theta = cal.sign * (cal.zero_ticks - 2048) * 360 / 4096 - cal.offset_deg
    assert abs(theta) < 0.005
    # Across tick 0/4095 in Position Control Mode: the short way round.
    assert calibrate_joint(0, outer, 4090, 200).sign == 1
    # A multi-turn reading: the offset modulo one turn (it survives a power cycle).
    assert calibrate_joint(0, outer, 2048 + 4096 + 50, 2048 + 4096 + 500).offset_deg == round(
        50 * 360 / 4096, 2
    )
    with pytest.raises(ValueError, match=r"outer ring \(servo 1\) turned 1\.8°.*expected 5° to"):
        calibrate_joint(0, outer, 2048, 2068)


def test_edit_config_text_changes_only_the_offset_and_sign_lines():
    text = GIMBAL_TOML.read_text()
    cal = calibrate_joint(1, CFG.joints[1], 2048 + 300, 2048 + 100)  # middle: sign -1
    new = edit_config_text(text, [cal], "gimbal.toml")
    old_lines, new_lines = text.splitlines(), new.splitlines()
    changed = [(a, b) for a, b in zip(old_lines, new_lines, strict=True) if a != b]
    assert changed == [("offset_deg = 0", "offset_deg = -26.37"), ("sign = 1", "sign = -1")]
    cfg = parse_config(tomllib.loads(new))
    assert cfg.joints[1].sign == -1 and math.isclose(math.degrees(cfg.joints[1].offset), -26.37)
    # A joint without the keys gets them after its id line; a comment on a line stays.
    bare = text.replace(MIDDLE_SIGN, MIDDLE_SIGN.replace("\noffset_deg = 0\nsign = 1", ""))
    bare = bare.replace("id = 3\noffset_deg = 0", "id = 3\noffset_deg = 0   # inner zero")
    inner = calibrate_joint(2, CFG.joints[2], 2048 + 10, 2048 + 400)
    new = edit_config_text(bare, [cal, inner], "gimbal.toml")
    assert "id = 2\noffset_deg = -26.37\nsign = -1\nmax_velocity" in new
    assert "offset_deg = 0.88   # inner zero" in new
    with pytest.raises(ConfigError, match=r"expected three \[\[joint\]\] table headers"):
        edit_config_text("joint = []\n", [cal], "flat.toml")


def test_calibrate_writes_offsets_and_signs_keeping_comments(tmp_path, monkeypatch, capsys):
    config = tmp_path / "gimbal.toml"
    shutil.copy(GIMBAL_TOML, config)
    # Where the hand finds each ring's zero [ticks], and which way "positive" turns the servo.
    zero = {1: 2048 + 57, 2: 2048 - 120, 3: 1000}
    turn = {1: +340, 2: -340, 3: +340}
    plant = HandPlant({i: 2048.0 for i in (1, 2, 3)})
    with Emulator(plant=plant) as emu:

        def respond(prompt: str) -> str:
            joint = next(j for j in CFG.joints if f"the {j.name} ring" in prompt)
            if "zero pose" in prompt:
                plant.turn(joint.id, zero[joint.id])
            elif "Turn" in prompt:
                plant.turn(joint.id, zero[joint.id] + turn[joint.id])
            return ""

        _answers(monkeypatch, lambda p: "y" if p.startswith("Write") else respond(p))
        assert main(["calibrate", "--port", emu.port, "--config", str(config)]) == 0
        assert all(emu.value(i, "Torque_Enable") == 0 for i in (1, 2, 3))
    out = capsys.readouterr().out
    assert "-offset_deg = 0\n+offset_deg = 5.01" in out  # the diff shown before writing
    cfg = load_config(config)
    assert [j.sign for j in cfg.joints] == [1, -1, 1]
    want = [57 * 360 / 4096, 120 * 360 / 4096, (1000 - 2048) * 360 / 4096]
    assert [round(math.degrees(j.offset), 2) for j in cfg.joints] == [round(w, 2) for w in want]
    old, new = GIMBAL_TOML.read_text(), config.read_text()
    comments = [line for line in old.splitlines() if line.lstrip().startswith("#")]
    assert comments == [line for line in new.splitlines() if line.lstrip().startswith("#")]


def test_calibrate_dry_run_writes_nothing(tmp_path, monkeypatch, capsys):
    config = tmp_path / "gimbal.toml"
    shutil.copy(GIMBAL_TOML, config)
    plant = HandPlant({i: 2048.0 for i in (1, 2, 3)})
    with Emulator(plant=plant) as emu:
        _answers(monkeypatch, lambda p: plant.turn(3, 2048 - 400) or "" if "Turn" in p else "")
        args = ["calibrate", "--port", emu.port, "--config", str(config), "--joint", "inner"]
        assert main([*args, "--dry-run"]) == 0
    assert config.read_text() == GIMBAL_TOML.read_text()
    out = capsys.readouterr().out
    assert "+sign = -1" in out and "--dry-run: " in out


def test_calibrate_missing_servo_is_one_line(capsys):
    with Emulator([ServoSpec(1), ServoSpec(2)]) as emu:
        assert main(["calibrate", "--port", emu.port]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "servo 3 (inner) did not answer a ping" in err and "`gimbal setup`" in err


# --- gimbal check -------------------------------------------------------------------------------


def _physics_check(config: Path, joints: tuple[int, ...] = (0, 1, 2)) -> list:
    """check_conventions with ``config`` on a gimbal whose true conventions are the shipped
    config's (the physics behind the emulator), watched by the MuJoCo payload."""
    plant = MujocoPlant(CFG)
    with Emulator(servo_specs(CFG), plant=plant) as emu:
        cfg = load_config(config)
        with DynamixelBackend(cfg, period=0.01, port=emu.port) as backend:
            return check_conventions(
                backend, cfg, observer=SimEye(emu, plant), speed_deg_s=40, joints=joints
            )


def test_check_passes_when_sim_and_config_agree():
    rows = _physics_check(GIMBAL_TOML)
    assert [r.ok for r in rows] == [True, True, True], [r.problem for r in rows]
    for r in rows:
        assert r.seen_axis_error_deg is not None and r.seen_axis_error_deg < 3.0
        assert abs(r.moved_deg - 10.0) < 3.0


def test_check_reports_a_flipped_sign(tmp_path):
    flipped = config_with(tmp_path, {MIDDLE_SIGN: MIDDLE_SIGN.replace("sign = 1", "sign = -1")})
    rows = _physics_check(flipped)
    assert [r.ok for r in rows] == [True, False, True]
    middle = rows[1]
    assert middle.moved_deg > 7  # the encoders cannot tell: they read the commanded way
    assert middle.problem.startswith("it turned the other way")
    assert (
        middle.fix
        == f"set sign = 1 in [[joint]] 2 (middle) of {flipped} (or run `gimbal calibrate`)"
    )


def test_check_reports_an_offset(tmp_path):
    inner = "id = 3\noffset_deg = 0"
    config = config_with(tmp_path, {inner: "id = 3\noffset_deg = 20"})
    (row,) = _physics_check(config, joints=(2,))
    assert not row.ok and row.zero_error_deg == pytest.approx(20.0, abs=0.5)
    assert "its zero is off by +20" in row.problem
    assert row.fix.startswith("set offset_deg = 0 in [[joint]] 3 (inner) of "), row.fix


def test_check_cli_a_person_sees_the_flipped_sign(tmp_path, monkeypatch, capsys):
    """Through the CLI: the "person" answers from the MuJoCo payload, as an eye would."""
    flipped = config_with(tmp_path, {MIDDLE_SIGN: MIDDLE_SIGN.replace("sign = 1", "sign = -1")})
    plant = MujocoPlant(CFG)
    with Emulator(servo_specs(CFG), plant=plant) as emu:
        eye = SimEye(emu, plant)
        start = [eye.orientation()]

        def respond(prompt: str) -> str:
            if "watch it" in prompt:
                start[0] = eye.orientation()
                return ""
            sign, name = re.search(r"counter-clockwise seen from ([+-])([xyz])", prompt).groups()
            axis = [0.0, 0.0, 0.0]
            axis["xyz".index(name)] = 1.0 if sign == "+" else -1.0
            turned = qmath.delta_world(start[0], eye.orientation())
            return "y" if float(turned @ axis) > 0 else "n"

        _answers(monkeypatch, respond)
        args = ["check", "--port", emu.port, "--config", str(flipped), "--speed", "40"]
        assert main(args) == 1
    out = capsys.readouterr().out
    assert "  ok      outer" in out and "  ok      inner" in out
    assert "NOT OK  middle (servo 2)" in out and "seen: the other way" in out
    assert f"fix: set sign = 1 in [[joint]] 2 (middle) of {flipped}" in out


def test_check_cli_yes_trusts_the_encoders_and_says_so(capsys):
    with Emulator() as emu:
        assert main(["check", "--port", emu.port, "--yes", "--speed", "60", "--angle", "5"]) == 0
        assert all(emu.value(i, "Torque_Enable") == 0 for i in (1, 2, 3))  # on_exit release
    out = capsys.readouterr().out
    assert out.count("  ok      ") == 3 and "not watched (--yes)" in out
    assert "a wrong sign shows only to an observer" in out


def test_check_rejects_a_large_angle():
    with pytest.raises(ValueError, match=r"angle: expected 2 to 30°, got 45"):
        check_conventions(None, CFG, angle_deg=45)  # type: ignore[arg-type]
