"""The planner (``controller.planner``): tours -> trajectories, checked from the outside.

Oracles, none of them the planner's own numbers:

- scipy's ``Rotation``/``Slerp`` (scalar-last, converted with ``tests.helpers.to_scipy``) and the
  independent ``hamilton`` product for the geodesic, the waypoints and integrated turn angles;
- finite differences of the sampled joints and orientations for every rate and limit: joint
  velocity and acceleration per joint, payload ω = rotvec(q(t+h) q(t)⁻¹)/h (world frame, the
  finite form of ω = 2 vec(q̇ q⁻¹)) and α from differences of that ω;
- hand-computed values (270° = 3π/2, 720° = 4π, the limits of config/gimbal.toml).

Finite differences: samples every h = 1 ms. A central difference is the average of the true
derivative over its window, so it can under- but never over-estimate a peak; rounding noise is
~1e-15 rad / h² = 1e-9 rad/s², nothing. The 2 % tolerance on every limit covers the planner's own
verification being done at its 1 ms table points only (between them the quintic overshoots by
~1e-4 of the limit) and the linear interpolation of the planned joint rates.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from controller import quaternion as quat
from controller.config import load_config
from controller.errors import GimbalError, LimitError, UnreachableError
from controller.gimbal import Gimbal
from controller.planner import SlerpPath, Trajectory, plan
from controller.timing import MotionLimits
from controller.tour import load_tour, loads_tour, parse_tour
from tests.helpers import geodesic_angle, hamilton, to_scipy

TOURS = Path(__file__).resolve().parent.parent / "config" / "tours"
TOUR_FILES = sorted(TOURS.glob("*.toml"))
H = 1e-3  # finite-difference step [s]
TOL = 0.02  # on every limit; see the module docstring
CONJ = np.array([1.0, -1.0, -1.0, -1.0])

CFG = load_config()
GIMBAL = CFG.gimbal()
LIMITS = CFG.motion_limits()


def tour_of(text: str, source: str = "t.toml"):
    return loads_tour(text, source)


def plan_text(text: str, source: str = "t.toml", gimbal: Gimbal = GIMBAL, limits=LIMITS):
    return plan(loads_tour(text, source), limits, gimbal)


def waypoint(form: str, extra: str = "") -> str:
    return f"[[waypoint]]\n{form}\n{extra}\n"


def dense(traj: Trajectory, t0: float | None = None, t1: float | None = None, h: float = H):
    """Sample every ``h`` over [t0, t1] (default: the whole trajectory and 20 ms either side)."""
    a = -0.02 if t0 is None else t0
    b = traj.duration + 0.02 if t1 is None else t1
    t = a + h * np.arange(round((b - a) / h) + 1)
    return t, traj.sample(t)


def fd_omega(q: np.ndarray, h: float = H) -> np.ndarray:
    """World angular velocity between consecutive samples, (N-1, 3): rotvec(q₊ q⁻¹)/h (scipy)."""
    r = Rotation.from_quat(to_scipy(q))
    return (r[1:] * r[:-1].inv()).as_rotvec() / h


def turned_angle(q: np.ndarray) -> float:
    """Total angle turned along sampled orientations [rad]: Σ |rotvec(q₊ q⁻¹)| (scipy)."""
    r = Rotation.from_quat(to_scipy(q))
    return float(np.linalg.norm((r[1:] * r[:-1].inv()).as_rotvec(), axis=1).sum())


def moves(traj: Trajectory):
    return [s for s in traj.segments if s.kind == "move"]


def assert_limits_hold(traj: Trajectory, limits: MotionLimits) -> None:
    """Every limit at 1 ms samples, from finite differences of the sampled joints and q."""
    _, s = dense(traj)
    v = np.abs(np.diff(s.joints, axis=0)) / H
    a = np.abs(np.diff(s.joints, 2, axis=0)) / H**2
    w = fd_omega(s.q)
    alpha = np.diff(w, axis=0) / H
    jv = v.max(axis=0) / np.asarray(limits.joint_velocity)
    ja = a.max(axis=0) / np.asarray(limits.joint_acceleration)
    assert (jv <= 1 + TOL).all(), f"joint velocity usage {jv}"
    assert (ja <= 1 + TOL).all(), f"joint acceleration usage {ja}"
    wv = np.linalg.norm(w, axis=1).max() / limits.max_angular_velocity
    wa = np.linalg.norm(alpha, axis=1).max() / limits.max_angular_acceleration
    assert wv <= 1 + TOL, f"payload angular velocity usage {wv}"
    assert wa <= 1 + TOL, f"payload angular acceleration usage {wa}"


def tightened(path: Path) -> object:
    """A shipped tour with much tighter [limits] (and no durations, which they could break)."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    data["limits"] = {
        "max_angular_velocity_deg_s": 25,
        "max_angular_acceleration_deg_s2": 40,
        "max_joint_velocity_deg_s": 35,
        "max_joint_acceleration_deg_s2": 70,
    }
    for wp in data["waypoint"]:
        wp.pop("duration", None)
    return parse_tour(data, str(path))


@pytest.fixture(scope="module", params=TOUR_FILES, ids=lambda p: p.stem)
def shipped(request):
    tour = load_tour(request.param)
    return tour, plan(tour, LIMITS, GIMBAL)


# --------------------------------------------------------------------------------------------
# Geometry: geodesics, waypoints, holds
# --------------------------------------------------------------------------------------------


def test_shipped_tours_exist() -> None:
    assert {p.stem for p in TOUR_FILES} >= {
        "antipodal",
        "basic",
        "belt_trick",
        "composition",
        "gimbal_lock",
    }


def test_moves_lie_on_the_geodesic_with_a_constant_axis(shipped) -> None:
    # q(t) q_a⁻¹ = (cos φ/2, n̂ sin φ/2) with one n̂ for the whole move and φ rising from 0 to
    # the move's angle: the reference product is the helpers' own, not the module's.
    _, traj = shipped
    for seg in moves(traj):
        t = np.linspace(seg.t0, seg.t1, 401)
        q = traj.sample(t).q
        rel = hamilton(q, q[0] * CONJ)
        vec = rel[1:, 1:]
        sin_half = np.linalg.norm(vec, axis=1)
        axis = vec / sin_half[:, None]
        np.testing.assert_allclose(axis, np.broadcast_to(axis[-1], axis.shape), atol=1e-7)
        phi = 2 * np.arctan2(sin_half, rel[1:, 0])
        assert (np.diff(phi) >= -1e-12).all(), "the angle along the move must not go back"


def test_moves_match_slerp_at_the_same_path_fraction(shipped) -> None:
    # Path fraction f = φ(t)/φ(t1), φ the S³ arc angle from the move's start (sign-aware, so a
    # 270° move counts 270°); the reference at f is scipy's Slerp for moves under 180° and
    # quaternion.slerp(shortest=False) along the sampled S³ arc for the longer ones.
    _, traj = shipped
    for seg in moves(traj):
        t = np.linspace(seg.t0, seg.t1, 201)
        q = traj.sample(t).q
        rel = hamilton(q, q[0] * CONJ)
        phi = 2 * np.arctan2(np.linalg.norm(rel[:, 1:], axis=1), rel[:, 0])
        fraction = phi / phi[-1]
        if phi[-1] < math.pi - 1e-6:
            r = Rotation.from_quat(to_scipy(q))
            ref = Slerp([0.0, 1.0], r[[0, -1]])(fraction)
            err = (ref.inv() * r).magnitude()
        else:
            err = geodesic_angle(quat.slerp(q[0], q[-1], fraction, shortest=False), q)
        assert err.max() < 1e-9, f"move into {seg.waypoints}: off the geodesic by {err.max()}"


def test_every_waypoint_is_hit_at_its_segment_end(shipped) -> None:
    tour, traj = shipped
    by_index = {wp.index: wp for wp in tour.waypoints}
    moved = {seg.waypoints[-1] for seg in traj.segments if seg.kind == "move"}
    for seg in traj.segments:
        wp = by_index[seg.waypoints[-1]]
        # A waypoint less than the planner's "no motion" (1e-6 rad) from the pose before it (the
        # same pose written with fewer digits) is held where the plan already is, not snapped.
        tolerance = 1e-9 if wp.index in moved else 1e-6
        for q in (traj.sample([seg.t1]).q[0], traj.at(seg.t1).q):
            assert geodesic_angle(q, wp.q) < tolerance, f"waypoint {wp.index} at t = {seg.t1}"
    # Every waypoint has a segment (a move or, for no motion, its hold).
    assert {i for seg in traj.segments for i in seg.waypoints} == set(by_index)


def test_the_planned_quaternion_is_continuous_on_s3_across_waypoints(shipped) -> None:
    """Each target's sign comes from where the plan is, not from how the tour wrote it: the
    planned q never jumps to −q between segments (the double-cover lesson plots it)."""
    _, traj = shipped
    for before, after in zip(traj.segments, traj.segments[1:], strict=False):
        end = traj.sample([before.t1 - 1e-9]).q[0]
        start = traj.sample([after.t0 + 1e-9]).q[0]
        assert np.abs(end - start).max() < 1e-6, f"a jump at t = {after.t0}"


def test_holds_are_still(shipped) -> None:
    _, traj = shipped
    holds = [s for s in traj.segments if s.kind == "hold"]
    assert holds
    for seg in holds:
        t = np.linspace(seg.t0, seg.t1 - 1e-9, 50)
        s = traj.sample(t)
        assert np.ptp(s.q, axis=0).max() == 0.0
        assert np.ptp(s.joints, axis=0).max() == 0.0
        assert np.abs(s.omega).max() == 0.0
        assert np.abs(s.joint_velocity).max() == 0.0


def test_angular_velocity_is_continuous_and_matches_finite_differences(shipped) -> None:
    _, traj = shipped
    _, s = dense(traj)
    w_fd = fd_omega(s.q)
    # The FD over [t, t+h] is ω at the midpoint to O(h² ω''): compare with the mean of the ends.
    w_mid = 0.5 * (s.omega[1:] + s.omega[:-1])
    assert np.abs(w_fd - w_mid).max() < 1e-3  # rad/s; the planned ω peaks at ~1.6 rad/s
    # Continuity across every segment boundary: no step larger than α_max h (+ tolerance).
    alpha = traj.limits.max_angular_acceleration
    assert np.linalg.norm(np.diff(s.omega, axis=0), axis=1).max() <= alpha * H * (1 + TOL)
    assert np.linalg.norm(np.diff(w_fd, axis=0), axis=1).max() <= alpha * H * (1 + TOL)


def test_moves_start_and_end_at_rest_with_zero_acceleration(shipped) -> None:
    # From the orientation alone: ω at t0 and t1 is zero, and α over the first and last 2 ms is
    # far below α_max (a bang-bang start would show the full α_max there).
    _, traj = shipped
    alpha_max = traj.limits.max_angular_acceleration
    for seg in moves(traj):
        for edge in (seg.t0, seg.t1):
            t = edge + H * np.arange(-3, 4)
            s = traj.sample(t)
            np.testing.assert_array_equal(traj.sample([edge]).omega, 0.0)
            w = fd_omega(s.q)
            a = np.linalg.norm(np.diff(w, axis=0), axis=1) / H
            assert a.max() < 0.1 * alpha_max, f"move into {seg.waypoints} at t = {edge}: {a}"


def test_time_law_of_every_move_is_c2_at_rest() -> None:
    traj = plan(load_tour(TOURS / "basic.toml"), LIMITS, GIMBAL)
    for seg in moves(traj):
        law = seg.law
        d = 1e-5
        t = np.arange(-5 * d, law.duration + 5 * d, d)
        _, ud, udd = law.sample(t)
        peak_udd = np.abs(udd).max()
        assert np.abs(np.diff(ud)).max() <= peak_udd * d * 1.01
        assert np.abs(np.diff(udd)).max() <= 0.01 * peak_udd
        for edge in (1e-6, law.duration - 1e-6):
            _, v, a = law.at(edge)
            assert abs(v) < 1e-6 and abs(a) < 1e-3 * peak_udd


# --------------------------------------------------------------------------------------------
# Limits
# --------------------------------------------------------------------------------------------


def test_default_config_limits_are_the_documented_ones() -> None:
    # config/gimbal.toml: payload 90°/s, 360°/s²; every joint 120°/s, 600°/s².
    assert LIMITS.max_angular_velocity == pytest.approx(math.radians(90))
    assert LIMITS.max_angular_acceleration == pytest.approx(math.radians(360))
    np.testing.assert_allclose(LIMITS.joint_velocity, math.radians(120))
    np.testing.assert_allclose(LIMITS.joint_acceleration, math.radians(600))


def test_shipped_tours_respect_every_limit(shipped) -> None:
    tour, traj = shipped
    assert_limits_hold(traj, traj.limits)
    # The tour's own [limits] are in force (gimbal_lock.toml: 45°/s payload).
    if tour.limits.max_angular_velocity is not None:
        assert traj.limits.max_angular_velocity == tour.limits.max_angular_velocity


@pytest.mark.parametrize("path", TOUR_FILES, ids=lambda p: p.stem)
def test_shipped_tours_respect_tighter_tour_limits(path: Path) -> None:
    tour = tightened(path)
    traj = plan(tour, LIMITS, GIMBAL)
    lim = traj.limits
    assert lim.max_angular_velocity == pytest.approx(math.radians(25))
    np.testing.assert_allclose(lim.joint_velocity, math.radians(35))
    assert_limits_hold(traj, lim)
    # And the tighter limits are really used, not just met by a lazy plan.
    _, s = dense(traj)
    peak = np.abs(np.diff(s.joints, axis=0)).max() / H
    wpeak = np.linalg.norm(fd_omega(s.q), axis=1).max()
    assert max(peak / math.radians(35), wpeak / math.radians(25)) > 0.95


def test_tour_joint_limits_never_raise_the_servos_own() -> None:
    text = "[limits]\nmax_joint_velocity_deg_s = 1000\nmax_joint_acceleration_deg_s2 = 9000\n"
    traj = plan_text(text + waypoint('euler = { seq = "ZYX", deg = [60, -25, 20] }'))
    np.testing.assert_allclose(traj.limits.joint_velocity, LIMITS.joint_velocity)
    np.testing.assert_allclose(traj.limits.joint_acceleration, LIMITS.joint_acceleration)
    assert_limits_hold(traj, LIMITS)


def test_near_gimbal_lock_the_joint_limit_binds_not_the_payload() -> None:
    # gimbal_lock.toml, waypoint 6: "over the top, 2.5° from the lock". The payload turns 10°;
    # the outer and inner joints swing ~127°. Along that move the payload stays far below its
    # 45°/s while some joint is at its limit (velocity or acceleration, from FDs).
    traj = plan(load_tour(TOURS / "gimbal_lock.toml"), LIMITS, GIMBAL)
    lim = traj.limits
    (seg,) = [s for s in moves(traj) if s.waypoints == (6,)]
    _, s = dense(traj, seg.t0, seg.t1)
    middle = np.abs(np.cos(s.joints[:, 1]))
    assert middle.min() < 0.05  # it really passes next to the lock
    w = np.linalg.norm(fd_omega(s.q), axis=1)
    v = np.abs(np.diff(s.joints, axis=0)) / H
    a = np.abs(np.diff(s.joints, 2, axis=0)) / H**2
    v_use = (v / np.asarray(lim.joint_velocity)).max(axis=1)
    a_use = (a / np.asarray(lim.joint_acceleration)).max(axis=1)
    assert w.max() < 0.5 * lim.max_angular_velocity
    k = int(np.argmax(v_use))
    assert v_use[k] > 0.9, "a joint runs at (nearly) its velocity limit"
    assert w[k] < 0.2 * lim.max_angular_velocity, "... while the payload crawls"
    assert max(v_use.max(), a_use.max()) <= 1 + TOL
    # The crossing is much slower than the payload limit alone would allow.
    assert seg.duration > 3 * math.radians(10) / lim.max_angular_velocity


# --------------------------------------------------------------------------------------------
# Double cover: half turns, -q, the long way, the belt trick
# --------------------------------------------------------------------------------------------


def test_antipodal_tour_takes_the_short_way_unless_asked_otherwise() -> None:
    tour = load_tour(TOURS / "antipodal.toml")
    traj = plan(tour, LIMITS, GIMBAL)
    turned = {}
    for seg in moves(traj):
        _, s = dense(traj, seg.t0, seg.t1)
        turned[seg.waypoints] = turned_angle(s.q)
        # Integrating the planned |ω| agrees with the FD angle.
        speed = np.linalg.norm(s.omega, axis=1)
        assert np.sum(0.5 * (speed[1:] + speed[:-1])) * H == pytest.approx(
            turned[seg.waypoints], rel=1e-4
        )
    # Waypoint 2 is -q of waypoint 1: no move at all.
    assert (2,) not in turned
    for wp in (1, 3, 4, 5, 6, 7):
        assert turned[(wp,)] == pytest.approx(math.pi, abs=1e-6), wp
    assert turned[(8,)] == pytest.approx(1.5 * math.pi, abs=1e-6)  # shortest = false: 270°
    assert turned[(9,)] == pytest.approx(0.5 * math.pi, abs=1e-6)  # home the short way: 90°


def test_antipodal_waypoint_3_turns_back_the_way_its_comment_says() -> None:
    """Its comment once said the payload "keeps turning counter-clockwise" to complete the full
    turn; the tie-break (joints nearer zero) turns it back about -z, as its comment now says."""
    tour = load_tour(TOURS / "antipodal.toml")
    text = (TOURS / "antipodal.toml").read_text()
    comment = text.split('name = "home"', 1)[1].split("quat =", 1)[0]
    assert "turns back" in comment and "clockwise" in comment
    traj = plan(tour, LIMITS, GIMBAL)
    (seg,) = [s for s in moves(traj) if s.waypoints == (3,)]
    mid = traj.at(0.5 * (seg.t0 + seg.t1))
    assert mid.omega[2] < 0  # about -z: clockwise seen from above
    assert seg.joints_end[0] == pytest.approx(0.0, abs=1e-9)  # the outer ring back at 0°, not 360°


def test_minus_q_of_the_previous_waypoint_gives_no_motion() -> None:
    text = waypoint("axis_angle = { axis = [1, 2, 3], deg = 70 }", "hold = 0.5")
    q = np.array(tour_of(text).waypoints[0].q)
    text += waypoint(f"quat = [{', '.join(repr(float(-c)) for c in q)}]", "hold = 0.5")
    traj = plan_text(text)
    assert [s.waypoints for s in moves(traj)] == [(1,)]
    seg = moves(traj)[0]
    _, s = dense(traj, seg.t1, traj.duration)
    assert np.ptp(s.joints, axis=0).max() == 0.0
    assert geodesic_angle(s.q[-1], q) < 1e-12


@pytest.mark.parametrize("axis", [[0, 0, 1], [1, 0, 0]])
def test_shortest_false_turns_270_degrees_about_the_written_axis(axis: list[int]) -> None:
    text = waypoint(
        f"relative = true\naxis_angle = {{ axis = {axis}, deg = 270 }}", "shortest = false"
    )
    traj = plan_text(text)
    _, s = dense(traj)
    assert turned_angle(s.q) == pytest.approx(1.5 * math.pi, abs=1e-6)
    # About the written axis all the way (right-hand rule), never back.
    w = fd_omega(s.q)
    moving = np.linalg.norm(w, axis=1) > 1e-6
    np.testing.assert_allclose(
        w[moving] / np.linalg.norm(w[moving], axis=1)[:, None],
        np.tile(axis, (moving.sum(), 1)),
        atol=1e-6,
    )
    # The same target with shortest = true: 90° the other way.
    traj = plan_text(text.replace("shortest = false", ""))
    _, s = dense(traj)
    assert turned_angle(s.q) == pytest.approx(0.5 * math.pi, abs=1e-6)
    assert fd_omega(s.q)[len(s.q) // 2] @ axis < 0


def test_belt_trick_turns_twice_and_the_inner_joint_ends_720_degrees_on() -> None:
    traj = plan(load_tour(TOURS / "belt_trick.toml"), LIMITS, GIMBAL)
    _, s = dense(traj)
    assert turned_angle(s.q) == pytest.approx(4 * math.pi, abs=1e-6)
    speed = np.linalg.norm(s.omega, axis=1)
    assert np.sum(0.5 * (speed[1:] + speed[:-1])) * H == pytest.approx(4 * math.pi, rel=1e-4)
    np.testing.assert_allclose(s.joints[-1] - s.joints[0], [0.0, 0.0, 4 * math.pi], atol=1e-9)
    # Only the inner joint moves, and the payload ends at +1 (not -1) on S³.
    np.testing.assert_allclose(np.ptp(s.joints[:, :2], axis=0), 0.0, atol=1e-9)
    end = traj.segments[-1].q_end
    np.testing.assert_allclose(end, [1, 0, 0, 0], atol=1e-9)


def test_half_turn_tie_turns_the_way_the_written_sign_points() -> None:
    # Regression (fixed in 433e25e): the tie used to be broken by rounding noise in the joint
    # sums of ±π, turning about -x/-z.
    # antipodal.toml: "A 180° turn is the tie ... The planner then turns the way the target's
    # sign, as written, points (towards q, not -q)". From the identity, (0, 0, 0, 1) as written
    # is +180° about +z (counter-clockwise) and (0, 1, 0, 0) +180° about +x.
    for axis in ([0, 0, 1], [1, 0, 0]):
        traj = plan_text(waypoint(f"axis_angle = {{ axis = {axis}, deg = 180 }}"))
        _, s = dense(traj)
        w = fd_omega(s.q)
        assert w[len(w) // 2] @ axis > 0, f"turned the other way about {axis}"


@pytest.mark.parametrize("deg", [-90, 270])
def test_half_turn_ends_with_the_joints_nearer_the_zero_pose(deg: int) -> None:
    # From yaw +90°, a half turn to yaw -90° (written either as -90° or as 270°, the two signs
    # of q): of +180° (ending at yaw 270°) and -180° (ending at -90°) the planner takes the one
    # that leaves the outer joint nearer zero, whatever the written sign.
    tour = tour_of(waypoint(f"axis_angle = {{ axis = [0, 0, 1], deg = {deg} }}"))
    traj = plan(tour, LIMITS, GIMBAL, start_joints=[math.pi / 2, 0.0, 0.0])
    _, s = dense(traj)
    assert turned_angle(s.q) == pytest.approx(math.pi, abs=1e-6)
    np.testing.assert_allclose(s.joints[-1], [-math.pi / 2, 0.0, 0.0], atol=1e-9)


# --------------------------------------------------------------------------------------------
# Durations
# --------------------------------------------------------------------------------------------


YAW_90 = waypoint("name = 'quarter'\naxis_angle = { axis = [0, 0, 1], deg = 90 }")


@pytest.mark.parametrize("duration", [2.0, 3.25, 10.0])
def test_a_feasible_duration_is_honoured_exactly(duration: float) -> None:
    traj = plan_text(YAW_90 + f"duration = {duration}\n")
    (seg,) = moves(traj)
    assert seg.duration == pytest.approx(duration, abs=1e-12)
    assert traj.duration == pytest.approx(duration, abs=1e-12)
    assert_limits_hold(traj, LIMITS)
    _, s = dense(traj)
    assert turned_angle(s.q) == pytest.approx(math.pi / 2, abs=1e-6)


def test_basic_tour_duration_is_honoured() -> None:
    tour = load_tour(TOURS / "basic.toml")
    traj = plan(tour, LIMITS, GIMBAL)
    (seg,) = [s for s in moves(traj) if s.waypoints == (5,)]
    assert seg.duration == pytest.approx(3.0, abs=1e-12)


def shortest_from(err: LimitError) -> float:
    m = re.search(r"shortest feasible duration is ([0-9.]+) s", str(err))
    assert m, str(err)
    return float(m.group(1))


def test_a_too_short_duration_names_file_waypoint_key_limit_and_the_shortest() -> None:
    with pytest.raises(LimitError) as info:
        plan_text(YAW_90 + "duration = 0.4\n", source="tours/short.toml")
    msg = str(info.value)
    assert msg.startswith("tours/short.toml: waypoint 1 (quarter): key 'duration'")
    assert "0.4 s is too short" in msg
    # A pure yaw at the default limits: the payload's limits bind (90°/s, 360°/s²).
    assert "payload" in msg
    fastest = plan_text(YAW_90).duration
    assert shortest_from(info.value) == pytest.approx(fastest, abs=1e-3)


def test_a_too_short_duration_names_the_joint_and_servo_when_a_joint_binds() -> None:
    # Near the lock the joints bind: the message names the servo.
    text = waypoint('euler = { seq = "ZYX", deg = [0, 88, 0] }', "hold = 1") + waypoint(
        'name = "sideways"\nrelative = true\ncompose = ["x 10"]', "duration = 0.3"
    )
    with pytest.raises(LimitError, match=r"waypoint 2 \(sideways\): key 'duration'") as info:
        plan_text(text)
    assert re.search(r"joint (outer|inner) \(servo [13]\)", str(info.value)), str(info.value)


@pytest.mark.parametrize("deg", [10, 90, 170])
def test_the_named_shortest_duration_is_feasible(deg: int) -> None:
    # Regression (fixed in 433e25e): the message rounded to the nearest ms, always below the
    # real minimum, so the duration it named was refused.
    text = waypoint(f"axis_angle = {{ axis = [0, 0, 1], deg = {deg} }}")
    with pytest.raises(LimitError) as info:
        plan_text(text + "duration = 0.2\n")
    shortest = shortest_from(info.value)
    traj = plan_text(text + f"duration = {shortest!r}\n")
    assert traj.duration == pytest.approx(shortest, abs=1e-12)


def test_the_true_shortest_duration_is_feasible() -> None:
    # Without the message's rounding: the fastest plan's own duration can be asked for.
    text = waypoint("axis_angle = { axis = [0, 0, 1], deg = 90 }")
    fastest = plan_text(text).duration
    traj = plan_text(text + f"duration = {fastest!r}\n")
    assert traj.duration == pytest.approx(fastest, abs=1e-12)
    with pytest.raises(LimitError, match="duration"):
        plan_text(text + f"duration = {fastest * 0.99!r}\n")


def test_duration_on_a_no_motion_waypoint_waits() -> None:
    text = waypoint("quat = [1, 0, 0, 0]", "duration = 1.5")
    traj = plan_text(text)
    assert traj.duration == pytest.approx(1.5)
    assert not moves(traj)


# --------------------------------------------------------------------------------------------
# Unreachable targets, winding, gimbal lock
# --------------------------------------------------------------------------------------------


def test_a_target_outside_the_middle_joints_range_is_unreachable() -> None:
    g = Gimbal(
        limits=[
            (-3 * math.pi, 3 * math.pi),
            (-math.radians(30), math.radians(30)),
            (-3 * math.pi, 3 * math.pi),
        ]
    )
    text = waypoint('name = "steep"\neuler = { seq = "ZYX", deg = [0, 60, 0] }')
    with pytest.raises(UnreachableError, match=r"u\.toml: waypoint 1 \(steep\)") as info:
        plan_text(text, source="u.toml", gimbal=g)
    assert "joint 2 (middle)" in str(info.value)


def test_unreachable_start_is_reported() -> None:
    g = Gimbal(limits=[(-1.0, 1.0), (-0.5, 0.5), (-1.0, 1.0)])
    tour = tour_of('start = { euler = { seq = "ZYX", deg = [0, 60, 0] } }\n' + YAW_90)
    with pytest.raises(UnreachableError, match="joint 2"):
        plan(tour, LIMITS, g)


def test_winding_a_joint_past_its_range_raises() -> None:
    g = Gimbal(limits=[(-math.radians(200), math.radians(200)), (-2.0, 2.0), (-10.0, 10.0)])
    step = waypoint("relative = true\naxis_angle = { axis = [0, 0, 1], deg = 90 }")
    assert plan_text(step * 2, gimbal=g).segments[-1].joints_end[0] == pytest.approx(math.pi)
    with pytest.raises(UnreachableError, match="waypoint 3") as info:
        plan_text(step * 3, source="w.toml", gimbal=g)
    msg = str(info.value)
    assert "joint 1 (outer) past the +200° end of its range [-200°, 200°]" in msg
    assert msg.startswith("w.toml: ")


def test_crossing_gimbal_lock_along_the_middle_axis_is_fine() -> None:
    # Nose down to 80°, then on to 100° about y: exactly through the lock, along the middle
    # joint's own axis. Only the middle joint moves.
    text = waypoint('euler = { seq = "ZYX", deg = [0, 80, 0] }', "hold = 0.5")
    text += waypoint('relative = true\ncompose = ["y 20"]')
    traj = plan_text(text)
    assert_limits_hold(traj, LIMITS)
    seg = moves(traj)[-1]
    _, s = dense(traj, seg.t0, seg.t1)
    np.testing.assert_allclose(np.ptp(s.joints[:, [0, 2]], axis=0), 0.0, atol=1e-6)
    assert math.degrees(s.joints[-1, 1]) == pytest.approx(100.0)


def test_a_long_pitch_is_refused_by_the_middle_joints_range() -> None:
    # 270° about y from home: the middle joint (range ±120°) cannot follow past 120°.
    text = waypoint(
        "relative = true\naxis_angle = { axis = [0, 1, 0], deg = 270 }", "shortest = false"
    )
    with pytest.raises(UnreachableError, match=r"past the \+120° end of its range \[-120°, 120°\]"):
        plan_text(text)


def test_a_long_pitch_error_names_the_middle_joint() -> None:
    # Regression (fixed in 433e25e): blamed joint 1 (outer), "at 0.0°" of its ±540°.
    text = waypoint(
        "relative = true\naxis_angle = { axis = [0, 1, 0], deg = 270 }", "shortest = false"
    )
    with pytest.raises(UnreachableError, match=r"joint 2 \(middle\)"):
        plan_text(text)


LOST = waypoint('euler = { seq = "ZYX", deg = [0, 90, 0] }', "hold = 0.5") + waypoint(
    'name = "lost"\nrelative = true\ncompose = ["x 10"]'
)


def test_leaving_gimbal_lock_in_the_lost_direction_is_refused() -> None:
    # At θ₂ = 90° with θ₁ = 0 the joint axes z, y (and the inner one, along z) cannot turn the
    # payload about world x: the outer and inner joints would have to jump by 90°.
    with pytest.raises(GimbalError, match=r"lock\.toml: waypoint 2 \(lost\)"):
        plan_text(LOST, source="lock.toml")


def test_leaving_gimbal_lock_in_the_lost_direction_names_the_lock() -> None:
    # Regression (fixed in 433e25e): reported as winding joint 1 past its range at 0.0°.
    with pytest.raises(LimitError, match=r"waypoint 2 \(lost\): the path crosses gimbal lock"):
        plan_text(LOST, source="lock.toml")


# --------------------------------------------------------------------------------------------
# The control tick: at() against sample(), FK, joint rates
# --------------------------------------------------------------------------------------------


def test_at_equals_sample_and_both_satisfy_forward_kinematics(shipped) -> None:
    _, traj = shipped
    rng = np.random.default_rng(3)
    edges = [x for seg in traj.segments for x in (seg.t0, seg.t1)]
    t = np.concatenate([rng.uniform(-0.5, traj.duration + 0.5, 600), edges])
    s = traj.sample(t)
    for k, tk in enumerate(t.tolist()):
        tick = traj.at(tk)
        for value in (*tick.q, *tick.omega, *tick.joints, *tick.joint_velocity):
            assert type(value) is float
        np.testing.assert_allclose(tick.q, s.q[k], atol=1e-12)
        np.testing.assert_allclose(tick.omega, s.omega[k], atol=1e-12)
        np.testing.assert_allclose(tick.joints, s.joints[k], atol=1e-9)
        np.testing.assert_allclose(tick.joint_velocity, s.joint_velocity[k], atol=1e-9)
    # FK of the planned joints is the planned orientation (FK written here from scipy: the
    # default gimbal is intrinsic ZYX Euler angles).
    fk = Rotation.from_euler("ZYX", s.joints)
    assert (fk.inv() * Rotation.from_quat(to_scipy(s.q))).magnitude().max() < 1e-9
    ticks = np.array([traj.at(tk).joints for tk in t.tolist()])
    assert geodesic_angle(GIMBAL.forward(ticks), s.q).max() < 1e-9


def test_planned_joint_velocity_agrees_with_finite_differences(shipped) -> None:
    _, traj = shipped
    _, s = dense(traj)
    fd = np.diff(s.joints, axis=0) / H
    mid = 0.5 * (s.joint_velocity[1:] + s.joint_velocity[:-1])
    # The planned rates interpolate the planner's grid linearly: within 1 % of the joint limit.
    assert np.abs(fd - mid).max() < 0.01 * max(LIMITS.joint_velocity)


def test_trajectory_rests_before_the_start_and_after_the_end() -> None:
    start = [0.1, -0.2, 0.3]
    traj = plan(tour_of(YAW_90), LIMITS, GIMBAL, start_joints=start)
    before, after = traj.at(-1.0), traj.at(traj.duration + 1.0)
    np.testing.assert_allclose(before.joints, start)
    assert geodesic_angle(before.q, GIMBAL.forward(start)) < 1e-12
    assert before.omega == after.omega == (0.0, 0.0, 0.0)
    assert geodesic_angle(after.q, quat.from_axis_angle([0, 0, 1], math.pi / 2)) < 1e-9


def test_start_joints_are_validated() -> None:
    with pytest.raises(ValueError, match="start_joints"):
        plan(tour_of(YAW_90), LIMITS, GIMBAL, start_joints=[0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match="start_joints"):
        plan(tour_of(YAW_90), LIMITS, GIMBAL, start_joints=[0.0, 0.0])


def test_slerp_path_matches_scipy_slerp() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        qa, qb = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
        path = SlerpPath.between(qa, qb)
        u = np.linspace(0.0, path.length, 33)
        ref = Slerp([0.0, 1.0], Rotation.from_quat(to_scipy([qa, qb])))(u / path.length)
        got = Rotation.from_quat(to_scipy(path.orientation(u)))
        assert (ref.inv() * got).magnitude().max() < 1e-12
        np.testing.assert_allclose(
            [path.orientation_one(x) for x in u.tolist()], path.orientation(u), atol=1e-15
        )


# --------------------------------------------------------------------------------------------
# smooth mode (controller/so3_spline.py)
# --------------------------------------------------------------------------------------------

SMOOTH = """interpolation = "smooth"
[[waypoint]]
euler = { seq = "ZYX", deg = [40, 0, 0] }
[[waypoint]]
euler = { seq = "ZYX", deg = [40, 30, 0] }
[[waypoint]]
name = "rest here"
euler = { seq = "ZYX", deg = [0, 30, 20] }
hold = 1.0
[[waypoint]]
euler = { seq = "ZYX", deg = [-30, 0, 20] }
[[waypoint]]
quat = [1, 0, 0, 0]
"""


def time_at_knot(seg, u_knot: float) -> float:
    """The time at which a move's law reaches path parameter ``u_knot`` (bisection on u(t))."""
    lo, hi = 0.0, seg.law.duration
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if seg.law.at(mid)[0] < u_knot:
            lo = mid
        else:
            hi = mid
    return seg.t0 + 0.5 * (lo + hi)


def test_smooth_mode_passes_through_waypoints_without_stopping() -> None:
    pytest.importorskip("controller.so3_spline")
    tour = tour_of(SMOOTH, "s.toml")
    traj = plan(tour, LIMITS, GIMBAL)
    # The hold after waypoint 3 splits the tour into two runs.
    assert [(s.kind, s.waypoints) for s in traj.segments] == [
        ("move", (1, 2, 3)),
        ("hold", (3,)),
        ("move", (4, 5)),
    ]
    first = traj.segments[0]
    knots = np.asarray(first.path.knots)
    assert len(knots) == 4  # start + waypoints 1..3
    for wp, u_knot in zip(tour.waypoints[:2], knots[1:3], strict=True):
        t = time_at_knot(first, float(u_knot))
        tick = traj.at(t)
        assert geodesic_angle(tick.q, wp.q) < 1e-9
        assert np.linalg.norm(tick.omega) > 0.2 * LIMITS.max_angular_velocity, wp.index
    # Ends of runs are hit exactly, at rest.
    for seg, wp in ((first, tour.waypoints[2]), (traj.segments[2], tour.waypoints[4])):
        assert geodesic_angle(traj.at(seg.t1).q, wp.q) < 1e-9
        assert traj.at(seg.t1).omega == (0.0, 0.0, 0.0)


def test_smooth_mode_omega_is_continuous_and_limits_hold() -> None:
    pytest.importorskip("controller.so3_spline")
    traj = plan(tour_of(SMOOTH, "s.toml"), LIMITS, GIMBAL)
    assert_limits_hold(traj, traj.limits)
    _, s = dense(traj)
    w_fd = fd_omega(s.q)
    assert np.abs(w_fd - 0.5 * (s.omega[1:] + s.omega[:-1])).max() < 1e-3
    alpha = traj.limits.max_angular_acceleration
    assert np.linalg.norm(np.diff(w_fd, axis=0), axis=1).max() <= alpha * H * (1 + TOL)
    ticks = np.array([traj.at(t).joints for t in np.linspace(0, traj.duration, 300).tolist()])
    qs = traj.sample(np.linspace(0, traj.duration, 300)).q
    assert geodesic_angle(GIMBAL.forward(ticks), qs).max() < 1e-9


def test_smooth_mode_rejects_duration() -> None:
    pytest.importorskip("controller.so3_spline")
    text = SMOOTH.replace("hold = 1.0", "duration = 3.0")
    with pytest.raises(LimitError, match=r"s\.toml: waypoint 3 \(rest here\): key 'duration'"):
        plan(tour_of(text, "s.toml"), LIMITS, GIMBAL)


def test_closest_approach_to_lock_uses_the_gimbals_own_measure() -> None:
    # A proper-Euler z-y-z gimbal locks at θ₂ = 0 (|sin θ₂|), not at ±90° like the default.
    zyz = Gimbal(axes=((0, 0, 1), (0, 1, 0), (0, 0, 1)))
    tour = loads_tour(
        '[[waypoint]]\neuler = { seq = "ZYZ", deg = [10, 40, 20] }\nhold = 0.2\n'
        '[[waypoint]]\neuler = { seq = "ZYZ", deg = [30, 70, 10] }\n',
        "zyz.toml",
    )
    start = zyz.inverse(quat.from_euler(np.radians([10, 40, 20]), "ZYZ"))
    traj = plan(tour, LIMITS, zyz, start_joints=start)
    for seg in traj.segments:
        if seg.grid is not None:
            expected = np.abs(np.sin(seg.grid.theta[:, 1])).min()
        else:
            expected = abs(math.sin(seg.joints_end[1]))
        assert seg.min_singularity == pytest.approx(expected, abs=1e-12)


# --- bounded planning ---------------------------------------------------------------------------


def test_the_slowest_limits_plan_a_long_move_in_a_bounded_table():
    """0.1°/s and 0.1°/s² (the smallest a tour may set) over 100°: a move of ~17 minutes. Its
    table grows coarser, not longer, and the motion still ends where it should, at rest."""
    from controller.timing import MAX_TABLE

    cfg = load_config()
    tour = loads_tour(
        "[limits]\nmax_angular_velocity_deg_s = 0.1\nmax_angular_acceleration_deg_s2 = 0.1\n"
        "max_joint_velocity_deg_s = 0.1\nmax_joint_acceleration_deg_s2 = 0.1\n"
        "[[waypoint]]\naxis_angle = { axis = [0, 0, 1], deg = 100 }\n"
    )
    traj = plan(tour, cfg.motion_limits(), cfg.gimbal())
    (move,) = [s for s in traj.segments if s.kind == "move"]
    assert 1000.0 < traj.duration < 1100.0  # 100° at 0.1°/s, plus the ramps of 1 s each
    assert len(move.law.u) < 1.01 * MAX_TABLE  # (the smoothing boxes add their width)
    end = traj.at(traj.duration)
    assert geodesic_angle(end.q, tour.waypoints[0].q) < 1e-9
    assert max(abs(v) for v in end.joint_velocity) < 1e-9
    peak = max(abs(traj.at(t).joint_velocity[0]) for t in np.linspace(0, traj.duration, 2001))
    assert peak <= math.radians(0.1) * (1 + 1e-6)


def test_a_tiny_tour_limit_is_a_limit_not_an_absent_one():
    """A limit of 5e-324°/s is 0.0 rad/s (the conversion underflows), and ``x or default`` took
    that for "not set": the config's limit, silently. Now a zero limit is refused, and any other
    is kept whatever its size (the tour reader bounds what a file may say)."""
    from controller.planner import effective_limits
    from controller.tour import TourLimits

    limits = load_config().motion_limits()
    assert math.radians(5e-324) == 0.0
    with pytest.raises(ValueError, match="max_angular_velocity: expected a finite number > 0"):
        effective_limits(limits, TourLimits(max_angular_velocity=math.radians(5e-324)))
    tiny = effective_limits(limits, TourLimits(max_angular_velocity=1e-300))
    assert tiny.max_angular_velocity == 1e-300
    assert (
        effective_limits(limits, TourLimits()).max_angular_velocity == limits.max_angular_velocity
    )
