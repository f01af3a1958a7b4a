"""The MJCF in models/ and the servo models applied to it (sim.model)."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller import quaternion as quat
from controller.errors import ConfigError
from sim.model import GIMBAL_XML, SERVOS_TOML, load_gimbal, load_servo_models, servo_model

TICK = 2 * math.pi / 4096
SERVOS = ("XL430-W250", "XM430-W350")


def _same_rotation(q1: np.ndarray, q2: np.ndarray, atol: float = 1e-9) -> bool:
    """Equal as rotations (q ≡ −q)."""
    return bool(min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) <= atol)


def test_model_loads_with_the_promised_options() -> None:
    g = load_gimbal()
    m = g.model
    assert (m.nq, m.nv, m.nu) == (3, 3, 3)
    assert m.opt.timestep == 0.0005
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT  # rings never touch
    for name in ("payload_quat", "joint1_pos", "joint3_vel"):
        m.sensor(name)
    for cam in ("oblique", "front"):
        m.camera(cam)
    assert all(m.actuator_gaintype == mujoco.mjtGain.mjGAIN_DCMOTOR)


def test_raw_mjcf_loads_on_its_own() -> None:
    m = mujoco.MjModel.from_xml_path(str(GIMBAL_XML))
    assert m.nu == 3


@pytest.mark.parametrize("seed", [0, 1])
def test_framequat_is_intrinsic_zyx_of_the_joint_angles(seed: int) -> None:
    g = load_gimbal()
    m, d = g.model, g.data
    rng = np.random.default_rng(seed)
    adr = m.sensor_adr[m.sensor("payload_quat").id]
    for angles in rng.uniform(-math.pi, math.pi, (50, 3)):
        d.qpos[:] = angles
        mujoco.mj_forward(m, d)
        sensed = d.sensordata[adr : adr + 4].copy()
        ours = quat.from_euler(angles, "ZYX")
        x, y, z, w = Rotation.from_euler("ZYX", angles).as_quat()  # scipy is (x, y, z, w)
        assert _same_rotation(sensed, ours)
        assert _same_rotation(sensed, np.array([w, x, y, z]))


def test_unknown_servo_model_lists_the_valid_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown servo model 'XL999'.*XL430-W250, XM430-W350"):
        load_gimbal(("XL430-W250", "XL999", "XL430-W250"))
    with pytest.raises(ConfigError, match="valid models"):
        servo_model("nope")


def test_servo_models_need_three_names() -> None:
    with pytest.raises(ConfigError, match="expected 3 names"):
        load_gimbal(("XL430-W250",))


def test_every_servo_value_has_a_source() -> None:
    models = load_servo_models()
    assert set(SERVOS) <= set(models)
    for s in models.values():
        assert s.sources and all(isinstance(v, str) and v for v in s.sources.values())


def test_a_value_without_a_source_is_rejected(tmp_path: Path) -> None:
    text = SERVOS_TOML.read_text().replace(
        'gear_ratio = "e-Manual XL430-W250 spec table: Gear Ratio 258.5 : 1"\n', ""
    )
    bad = tmp_path / "servos.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r"missing \['gear_ratio'\]"):
        load_servo_models(bad)


def test_datasheet_values_reach_the_compiled_model() -> None:
    g = load_gimbal(("XL430-W250", "XM430-W350", "XL430-W250"))
    m = g.model
    xl, xm = servo_model("XL430-W250"), servo_model("XM430-W350")
    # Servo 2's case (82 g) sits on the outer ring: the ring body carries its mass.
    spec_free = load_gimbal(("XL430-W250",) * 3).model
    extra = (
        m.body_mass[m.body("outer_ring").id] - spec_free.body_mass[spec_free.body("outer_ring").id]
    )
    assert math.isclose(extra, 0.082 - 0.0572, abs_tol=1e-9)
    assert math.isclose(m.dof_armature[1], xm.rotor_inertia_kgm2 * 353.5**2)
    assert math.isclose(m.dof_frictionloss[0], xl.coulomb_friction_nm)
    # The dcmotor's compiled R and K reproduce the datasheet line: stall = K V/R, ω₀ = V/K.
    R, K = m.actuator_gainprm[1, 0], m.actuator_gainprm[1, 1]
    assert math.isclose(K * 12 / R, 4.1, rel_tol=1e-6)
    assert math.isclose(12 / K, 46 * 2 * math.pi / 60, rel_tol=1e-6)


def test_gimbal_is_balanced_about_the_middle_and_inner_axes() -> None:
    """The counterweight balances servo 3, and the printed rings are nearly symmetric: in any pose
    gravity loads joints 2 and 3 by less than what would sag the servo by half an encoder tick
    (stiffness x tick / 2: the reading cannot see it), and joint 1 (vertical) not at all. The
    printed parts' centres of mass lie 0.41 mm (middle subtree) and 0.11 mm (inner) off their
    axes (tests/test_parts.py), so the load is not zero: up to ~1.6 mN m on joint 2."""
    g = load_gimbal()
    m, d = g.model, g.data
    bound = min(s.stiffness(g.supply_voltage) for s in g.servos) * TICK / 2
    rng = np.random.default_rng(3)
    worst = np.zeros(3)
    for angles in rng.uniform(-math.pi, math.pi, (200, 3)):
        d.qpos[:] = angles
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        worst = np.maximum(worst, np.abs(d.qfrc_bias))
    assert worst[0] < 1e-9
    # 4.2 mN m for the XL430 at 12 V: the middle subtree's centre of mass ~1.1 mm off its axis.
    assert worst[1:].max() <= bound, f"gravity torques {worst} N m, half a tick's sag {bound}"


def _step_response(servo: str, joint: int, step: float, seconds: float, friction: bool = True):
    g = load_gimbal((servo,) * 3, coulomb_friction=friction)
    m, d = g.model, g.data
    d.ctrl[:] = 0.0
    d.ctrl[joint] = step
    n = int(seconds / m.opt.timestep)
    q = np.empty(n)
    v = np.empty(n)
    for i in range(n):
        mujoco.mj_step(m, d)
        q[i], v[i] = d.qpos[joint], d.qvel[joint]
    return g, q, v


@pytest.mark.parametrize("servo", SERVOS)
@pytest.mark.parametrize("joint", [0, 2])
def test_step_response_is_speed_limited_and_settles(servo: str, joint: int) -> None:
    step = 2.0  # rad: long enough to reach the top speed
    g, q, v = _step_response(servo, joint, step, 2.5)
    s = g.servos[joint]
    top = s.top_speed(g.supply_voltage)
    assert v.max() <= top  # back-EMF: never faster than the no-load speed
    assert v.max() >= 0.8 * top  # ... but close to it under this light load
    assert q.max() - step <= math.radians(1.0)  # no large overshoot
    # P-only firmware + Coulomb friction: the loop stops anywhere in the dead band F_c / k.
    dead_band = s.coulomb_friction_nm / s.stiffness(g.supply_voltage)
    assert abs(q[-1] - step) <= dead_band + TICK
    # With an ideal (frictionless) gearbox it settles to within one tick.
    _, q0, _ = _step_response(servo, joint, step, 2.5, friction=False)
    assert abs(q0[-1] - step) <= TICK


def test_xm430_is_slower_but_stiffer_than_xl430() -> None:
    xl, xm = servo_model("XL430-W250"), servo_model("XM430-W350")
    _, _, v_xl = _step_response("XL430-W250", 2, 2.0, 1.0)
    _, _, v_xm = _step_response("XM430-W350", 2, 2.0, 1.0)
    assert v_xm.max() < v_xl.max()
    assert v_xm.max() <= 46 * 2 * math.pi / 60 < v_xl.max() <= 61 * 2 * math.pi / 60
    assert xm.stiffness(12) > 3 * xl.stiffness(12)


@pytest.mark.parametrize("servo", SERVOS)
def test_holds_a_gravity_load_and_is_torque_limited_at_stall(servo: str) -> None:
    g = load_gimbal((servo,) * 3)
    m, d = g.model, g.data
    s = g.servos[1]
    # Unbalance the middle ring: move its centre of mass 4 cm off the joint-2 axis, and hold it
    # horizontal: a gravity torque m g r on the middle servo.
    body = m.body("middle_ring").id
    mass = m.body_mass[body]
    m.body_ipos[body] = (0.04, 0.0, 0.0)
    load = mass * 9.81 * 0.04
    assert load < 0.2 * s.stall_torque_nm
    d.ctrl[:] = 0.0
    for _ in range(6000):  # 3 s
        mujoco.mj_step(m, d)
    sag = abs(d.qpos[1])
    assert abs(d.qvel[1]) < 1e-3  # holds still
    expected = load / s.stiffness(12)
    assert expected - s.coulomb_friction_nm / s.stiffness(12) - TICK <= sag
    assert sag <= expected + s.coulomb_friction_nm / s.stiffness(12) + TICK
    # More than stall torque: the servo cannot hold and is driven back.
    d.qfrc_applied[1] = 1.2 * s.stall_torque_nm
    start = d.qpos[1]
    for _ in range(2000):
        mujoco.mj_step(m, d)
    assert abs(d.qpos[1] - start) > 0.3


def test_torque_off_is_limp() -> None:
    g = load_gimbal()
    m, d = g.model, g.data
    m.opt.disableactuator |= 1 << 1  # the servo group
    d.qfrc_applied[0] = 0.1  # N m about the vertical axis, above the gearbox friction
    for _ in range(2000):  # 1 s
        mujoco.mj_step(m, d)
    assert d.qpos[0] > 0.5
    assert not d.actuator_force.any()


def test_long_random_goal_run_has_no_warnings() -> None:
    g = load_gimbal(("XL430-W250", "XM430-W350", "XL430-W250"))
    m, d = g.model, g.data
    rng = np.random.default_rng(7)
    for _ in range(60):  # 60 goals, 0.5 s each: 30 s simulated
        d.ctrl[:] = rng.uniform(-math.pi, math.pi, 3)
        mujoco.mj_step(m, d, nstep=1000)
        assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert not d.warning.number.any()
