"""Joint-space waypoints (``joints_deg``): a move interpolated per joint, C² in time, under the
joint and payload limits, to poses whose SLERP geodesic leaves a joint's range, and through
gimbal lock."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from controller.config import load_config
from controller.errors import ConfigError, UnreachableError
from controller.planner import JointPath, plan
from controller.session import run_tour
from controller.tour import loads_tour
from tests.helpers import geodesic_angle

CFG = load_config()
W = "[[waypoint]]\n"


def _plan(text: str, start: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    return plan(loads_tour(text), CFG.motion_limits(), CFG.gimbal(), start_joints=start)


def test_a_joint_space_move_is_a_straight_line_in_the_joints_with_fk_orientations():
    traj = _plan(W + "joints_deg = [-180, 30, -180]\n", start=(0.0, 0.0, 0.5))
    (move,) = traj.segments
    assert isinstance(move.path, JointPath)
    ts = np.linspace(0.0, traj.duration, 501)
    s = traj.sample(ts)
    start, end = np.array([0.0, 0.0, 0.5]), np.radians([-180, 30, -180])
    fraction = (s.joints - start) @ (end - start) / np.dot(end - start, end - start)
    np.testing.assert_allclose(s.joints, start + fraction[:, None] * (end - start), atol=1e-12)
    assert np.all(np.diff(fraction) >= -1e-12)  # forward only
    for q, joints in zip(s.q, s.joints, strict=True):
        assert geodesic_angle(q, CFG.gimbal().forward(joints)) < 1e-9
    np.testing.assert_allclose(traj.at(traj.duration).joints, end, atol=1e-9)
    # The tick's sample agrees with the vectorised one.
    for t in ts[::50]:
        tick = traj.at(float(t))
        k = int(np.searchsorted(ts, t))
        np.testing.assert_allclose(tick.joints, s.joints[k], atol=1e-9)
        np.testing.assert_allclose(tick.omega, s.omega[k], atol=1e-9)


def test_a_joint_space_move_is_c2_in_time_and_within_every_limit():
    traj = _plan(W + "joints_deg = [-180, 0, -180]\n" + W + "joints_deg = [-90, 90, 0]\n")
    limits = CFG.motion_limits()
    dt = 1e-3
    ts = np.arange(0.0, traj.duration + dt, dt)
    s = traj.sample(ts)
    rates = s.joint_velocity
    assert np.abs(rates[0]).max() == 0.0 and np.abs(rates[-1]).max() < 1e-9  # rest to rest
    assert np.all(np.abs(rates) <= np.asarray(limits.joint_velocity) * (1 + 1e-3))
    omega = np.linalg.norm(s.omega, axis=1)
    assert omega.max() <= limits.max_angular_velocity * (1 + 1e-3)
    acc = np.diff(rates, axis=0) / dt
    assert np.all(np.abs(acc) <= np.asarray(limits.joint_acceleration) * 1.02)
    jerk = np.abs(np.diff(acc, axis=0)) / dt
    assert jerk.max() < 1e5  # no step in acceleration (a step of 10 rad/s² would be 1e4/dt)
    # The second move ends exactly in gimbal lock, with finite rates all the way.
    assert traj.segments[-1].min_singularity < 1e-12
    assert np.isfinite(rates).all()


def test_a_pose_the_slerp_cannot_reach_is_offered_as_a_joint_space_move():
    with pytest.raises(UnreachableError) as info:
        _plan(W + 'euler = { seq = "ZYX", deg = [180, 0, 180] }\n')
    message = str(info.value)
    assert "past the -120° end of its range [-120°, 120°]" in message
    hint = re.search(r"joints_deg = \[([-\d., ]+)\]", message)
    assert hint is not None, message
    traj = _plan(W + f"joints_deg = [{hint.group(1)}]\n")
    target = loads_tour(W + 'euler = { seq = "ZYX", deg = [180, 0, 180] }\n').waypoints[0].q
    assert geodesic_angle(traj.at(traj.duration).q, target) < 1e-3  # to the 0.1° printed


@pytest.mark.parametrize(
    "lines, pattern",
    [
        ("joints_deg = [0, 0, 9000]", r"key 'joints_deg': expected 3 joint angles .* ±3600"),
        ("joints_deg = [0, 0]", r"key 'joints_deg': expected 3 joint angles"),
        (
            "joints_deg = [0, 0, 0]\nquat = [1, 0, 0, 0]",
            r"key 'quat': expected only hold, duration, name beside joints_deg",
        ),
        (
            "joints_deg = [0, 0, 0]\nrelative = true",
            r"key 'relative': expected only hold, duration, name beside joints_deg",
        ),
        (
            "joints_deg = [0, 0, 0]\nshortest = false",
            r"key 'shortest': expected only hold, duration, name beside joints_deg",
        ),
    ],
)
def test_joint_waypoint_mistakes_name_the_key(lines, pattern):
    with pytest.raises(ConfigError, match=r"^<string>: waypoint 1: " + pattern):
        loads_tour(W + lines + "\n")


def test_a_relative_waypoint_after_a_joint_space_one_is_refused():
    with pytest.raises(ConfigError, match=r"waypoint 2: key 'relative': expected an absolute"):
        loads_tour(W + "joints_deg = [10, 0, 0]\n" + W + "relative = true\nquat = [1, 0, 0, 0]\n")


def test_joint_waypoints_need_slerp_mode():
    with pytest.raises(ConfigError, match=r"waypoint 1: key 'joints_deg': expected an orientation"):
        loads_tour('interpolation = "smooth"\n' + W + "joints_deg = [10, 0, 0]\n")


def test_a_joint_target_outside_its_range_is_refused_naming_the_joint():
    with pytest.raises(UnreachableError, match=r"key 'joints_deg': joint 2 \(middle\) at 130\.0°"):
        _plan(W + "joints_deg = [0, 130, 0]\n")


def test_a_joint_space_tour_on_the_model_reaches_what_was_planned(tmp_path: Path):
    tour = tmp_path / "joints.toml"
    tour.write_text(
        W + "joints_deg = [-180, 0, -180]\nhold = 0.3\n" + W + "joints_deg = [-90, 85, 0]\n"
        "hold = 0.3\n" + W + "joints_deg = [0, 0, 0]\n"
    )
    outcome = run_tour(tour, CFG, log=tmp_path / "joints.csv", settle=0.3)
    assert outcome.result.max_err_deg < 1.0
    assert outcome.result.final_err_deg < 0.5
    assert math.isclose(outcome.trajectory.at(0.0).joints[0], 0.0, abs_tol=1e-12)
