"""MujocoBackend against the Backend Protocol, plus its servo-like behaviour."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller import quaternion as quat
from controller.backend import Backend, JointState
from controller.errors import ConfigError, SimulationError
from sim.mujoco_backend import VELOCITY_UNIT, MujocoBackend

TICK = 2 * math.pi / 4096
ROOT = Path(__file__).resolve().parent.parent


def _on_grid(x: float, unit: float) -> bool:
    return abs(x / unit - round(x / unit)) < 1e-6


def test_backend_implements_the_protocol() -> None:
    b = MujocoBackend()
    assert isinstance(b, Backend)
    assert b.name == "sim" and b.period == 0.01 and b.late_ticks == 0


def test_period_must_be_whole_physics_steps() -> None:
    with pytest.raises(ConfigError, match=r"multiple of the 0.5 ms physics step, got 0.0123"):
        MujocoBackend(period=0.0123)
    with pytest.raises(ConfigError, match="period"):
        MujocoBackend(period=0.0)


def test_tick_advances_time_by_the_period() -> None:
    with MujocoBackend(period=0.02) as b:
        assert b.read().t == 0.0
        times = [b.tick() for _ in range(50)]
    assert np.allclose(np.diff([0.0, *times]), 0.02, atol=1e-12)
    assert math.isclose(times[-1], 1.0, abs_tol=1e-9)


def test_read_is_quantised_like_the_servo() -> None:
    with MujocoBackend(initial_position=(0.1234567, -0.7654321, 2.2)) as b:
        b.enable_torque()
        b.write_goal((0.9, 0.1, -0.4))
        for _ in range(20):
            b.tick()
            s = b.read()
            assert isinstance(s, JointState)
            assert all(_on_grid(x, TICK) for x in s.position)
            assert s.velocity is not None and all(_on_grid(v, VELOCITY_UNIT) for v in s.velocity)
            assert s.payload is not None and math.isclose(np.linalg.norm(s.payload), 1.0)


def test_unquantised_mode_reads_exact_angles() -> None:
    with MujocoBackend(initial_position=(0.1234567, 0.0, 0.0), quantize=False) as b:
        assert b.read().position[0] == 0.1234567


def test_write_goal_is_quantised_and_checked() -> None:
    with MujocoBackend() as b:
        b.write_goal((0.1, 0.2, 0.3), (1.0, 0.0, 0.0))
        assert all(_on_grid(g, TICK) for g in b.goal)
        assert abs(b.goal[0] - 0.1) <= TICK / 2
        with pytest.raises(ValueError, match="expected 3 joint values"):
            b.write_goal((0.1, 0.2))  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="finite"):
            b.write_goal((0.1, math.nan, 0.0))


def test_enable_torque_does_not_jump() -> None:
    start = (0.31, -0.52, 1.04)
    with MujocoBackend(initial_position=start) as b:
        b.write_goal((2.0, 2.0, 2.0))  # a stale goal written while limp must not be followed
        assert not b.torque_enabled
        b.enable_torque()
        assert b.torque_enabled
        for _ in range(100):  # 1 s
            b.tick()
        assert np.abs(np.subtract(b.read().position, start)).max() <= 1.5 * TICK


def test_disable_torque_goes_limp() -> None:
    with MujocoBackend() as b:
        b.enable_torque()
        b.data.qfrc_applied[0] = 0.1  # N m about the vertical axis: held when torque is on
        for _ in range(50):
            b.tick()
        assert abs(b.read().position[0]) < 0.05
        b.disable_torque()
        for _ in range(100):
            b.tick()
        assert b.read().position[0] > 0.5


def test_exit_turns_torque_off() -> None:
    b = MujocoBackend()
    with b:
        b.enable_torque()
    assert not b.torque_enabled


def test_step_on_the_bus_reaches_the_goal() -> None:
    with MujocoBackend(coulomb_friction=False) as b:
        b.enable_torque()
        b.write_goal((1.0, -0.5, 0.25))
        for _ in range(200):
            b.tick()
        s = b.read()
    assert np.abs(np.subtract(s.position, b.goal)).max() <= TICK


def test_payload_is_ground_truth_of_the_joint_angles() -> None:
    rng = np.random.default_rng(11)
    with MujocoBackend(quantize=False) as b:
        b.enable_torque()
        for _ in range(30):
            b.write_goal(tuple(rng.uniform(-2, 2, 3)))
            for _ in range(10):
                b.tick()
            s = b.read()
            expected = quat.from_euler(s.position, "ZYX")
            assert quat.angle(np.array(s.payload), expected) < 1e-9


def test_set_joint_positions_is_kinematic() -> None:
    with MujocoBackend() as b:
        b.tick()
        t = b.read().t
        b.set_joint_positions((0.5, -0.25, 1.0))
        s = b.read()
        assert s.t == t
        assert quat.angle(np.array(s.payload), quat.from_euler([0.5, -0.25, 1.0], "ZYX")) < 1e-9


def test_long_random_goal_run_is_stable() -> None:
    rng = np.random.default_rng(5)
    with MujocoBackend(servo_models=("XM430-W350", "XL430-W250", "XL430-W250")) as b:
        b.enable_torque()
        for i in range(6000):  # 60 s at 100 Hz
            if i % 50 == 0:
                b.write_goal(tuple(rng.uniform(-math.pi, math.pi, 3)))
            b.tick()
        s = b.read()
    assert s.t == pytest.approx(60.0)
    assert np.isfinite(s.position).all()


def test_nan_state_raises_simulation_error() -> None:
    with MujocoBackend() as b:
        b.enable_torque()
        b.data.qvel[1] = math.nan
        with pytest.raises(SimulationError, match="MuJoCo simulation failed at t = "):
            b.tick()


@pytest.mark.parametrize(("servo", "rpm"), [("XL430-W250", 61.0), ("XM430-W350", 46.0)])
def test_servo_model_sets_top_speed(servo: str, rpm: float) -> None:
    with MujocoBackend(servo_models=(servo,) * 3, quantize=False) as b:
        b.enable_torque()
        b.write_goal((3.0, 0.0, 0.0))
        top = max(b.read().velocity[0] for _ in range(60) if b.tick() is not None)
    no_load = rpm * 2 * math.pi / 60
    assert 0.8 * no_load <= top <= no_load


_RENDER = """
import os, sys
os.environ["MUJOCO_GL"] = sys.argv[1]
from sim.mujoco_backend import MujocoBackend
from sim.render import render_frame
b = MujocoBackend(initial_position=(0.6, -0.5, 0.7))
with b:
    for cam in ("oblique", "front"):
        img = render_frame(b.model, b.data, cam, 320, 240)
        assert img.shape == (240, 320, 3), img.shape
        print(cam, float(img.std()), int((abs(img[..., 0].astype(int) - img[..., 1]) > 80).sum()))
"""


def test_render_one_frame_offscreen() -> None:
    # A fresh interpreter: MuJoCo binds its GL backend at first import, which this test process
    # has long done. EGL first (headless, Debian libegl1 + libegl-mesa0), then OSMesa (libosmesa6).
    errors = []
    for gl in ("egl", "osmesa"):
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        r = subprocess.run(
            [sys.executable, "-c", _RENDER, gl],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
            env=env,
        )
        if r.returncode == 0:
            for line in r.stdout.split("\n"):
                if line:
                    cam, std, red = line.split()
                    assert float(std) > 10, f"{cam} frame is blank (std {std})"
                    assert int(red) > 20, f"{cam} frame shows no red payload face"
            return
        errors.append(
            f"{gl}: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}"
        )
    pytest.skip("no offscreen GL backend works here: " + "; ".join(errors))


def test_model_timestep_is_the_physics_step_the_rate_check_uses() -> None:
    from sim.model import PHYSICS_STEP, load_gimbal

    assert load_gimbal(("XL430-W250",) * 3).model.opt.timestep == PHYSICS_STEP


def test_sim_refuses_a_config_it_cannot_stand_in_for(tmp_path) -> None:
    # The model is the z-y-x gimbal; a config with other axes (valid for hardware) or a servo
    # without sim parameters must be refused before anything runs, naming file, joint and key.
    import pytest

    from controller.config import DEFAULT_CONFIG, load_config
    from controller.registry import open_backend

    text = DEFAULT_CONFIG.read_text()
    flipped = tmp_path / "flipped.toml"
    flipped.write_text(text.replace("axis = [1, 0, 0]", "axis = [-1, 0, 0]"))
    with pytest.raises(ConfigError, match=r"flipped\.toml: \[\[joint\]\] 3: key 'axis'"):
        open_backend("sim", load_config(flipped), 0.01)
    other = tmp_path / "xm540.toml"
    other.write_text(text.replace('servo = "XL430-W250"', 'servo = "XM540-W270"', 1))
    with pytest.raises(ConfigError, match=r"xm540\.toml: \[\[joint\]\] 1: key 'servo'.*XM540"):
        open_backend("sim", load_config(other), 0.01)
