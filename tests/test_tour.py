"""Tour files (``controller.tour``): every orientation form, composition order, relative chains,
the shipped tours, and one message per kind of bad input.

Oracles: scipy's ``Rotation`` for the forms (scalar-last, converted with ``tests.helpers``),
hand-computed rotated vectors for composition order, and the independent ``hamilton`` product.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller import quaternion as quat
from controller.errors import ConfigError
from controller.gimbal import Gimbal
from controller.tour import (
    Tour,
    TourLimits,
    Waypoint,
    compose_elementary,
    load_tour,
    loads_tour,
    orientation_from_table,
    parse_elementary,
    parse_tour,
)
from tests.helpers import (
    EULER_SEQUENCES,
    assert_quat_close,
    assert_same_rotation,
    axis_angle_quaternion,
    from_scipy,
    hamilton,
    to_scipy,
)

TOURS = Path(__file__).resolve().parent.parent / "config" / "tours"
X, Y, Z = np.eye(3)
SRC = "config/tours/x.toml"


def one(form: str, extra: str = "") -> Waypoint:
    """The single waypoint of a tour whose only waypoint is ``form`` (TOML lines)."""
    return loads_tour(f"[[waypoint]]\n{form}\n{extra}", SRC).waypoints[0]


def q_of(form: str) -> np.ndarray:
    return np.array(one(form).q)


def qd(axis: np.ndarray, deg: float) -> np.ndarray:
    return axis_angle_quaternion(axis, np.radians(deg))


def rot(q) -> Rotation:
    return Rotation.from_quat(to_scipy(q))


# --------------------------------------------------------------------------------------------
# The five forms against scipy
# --------------------------------------------------------------------------------------------


def test_quat_form_is_kept_with_its_sign() -> None:
    assert one("quat = [-1, 0, 0, 0]").q == (-1.0, 0.0, 0.0, 0.0)
    assert one("quat = [0, 0, 0, -1]").q == (0.0, 0.0, 0.0, -1.0)


def test_quat_form_within_tolerance_is_normalized() -> None:
    q = q_of("quat = [0.70710678, 0.70710678, 0, 0]")  # 8 digits: |q| 4e-9 off
    assert abs(np.linalg.norm(q) - 1) < 1e-15
    assert_quat_close(q, qd(X, 90), atol=1e-8)
    q = q_of("quat = [1.0000009, 0, 0, 0]")  # 9e-7 off, inside 1e-6
    assert q.tolist() == [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "axis, deg",
    [([0, 0, 1], 90), ([1, 1, 0], 180), ([1, 2, 3], -47.5), ([0, 3, 0], 270), ([-1, 0, 0], 720)],
)
def test_axis_angle_matches_scipy_including_sign(axis: list[int], deg: float) -> None:
    q = q_of(f"axis_angle = {{ axis = {axis}, deg = {deg} }}")
    rv = np.radians(deg) * np.array(axis) / np.linalg.norm(axis)
    # scipy's from_rotvec keeps w = cos(θ/2) as computed (negative beyond 180°), like the tour.
    expected = from_scipy(Rotation.from_rotvec(rv).as_quat(canonical=False))
    np.testing.assert_allclose(q, expected, atol=1e-15)


@pytest.mark.parametrize("rv", [[0, 0, 0], [90, 0, 0], [10, -20, 30], [0, 200, 0], [-300, 0, 100]])
def test_rotvec_deg_matches_scipy_including_sign(rv: list[int]) -> None:
    q = q_of(f"rotvec_deg = {rv}")
    expected = from_scipy(Rotation.from_rotvec(rv, degrees=True).as_quat(canonical=False))
    np.testing.assert_allclose(q, expected, atol=1e-15)


@pytest.mark.parametrize("seq", EULER_SEQUENCES)
def test_euler_matches_scipy_in_all_24_conventions(seq: str) -> None:
    rng = np.random.default_rng(sum(map(ord, seq)))
    for angles in rng.uniform(-170, 170, size=(5, 3)).round(3):
        q = q_of(f'euler = {{ seq = "{seq}", deg = {angles.tolist()} }}')
        assert_same_rotation(
            q, from_scipy(Rotation.from_euler(seq, angles, degrees=True).as_quat())
        )
        # "Sign as computed": exactly the product the quaternion module forms, not canonicalized.
        assert q.tolist() == quat.from_euler(np.radians(angles), seq).tolist()


def test_euler_zyx_is_yaw_pitch_roll() -> None:
    q = q_of('euler = { seq = "ZYX", deg = [30, 20, 10] }')
    expected = hamilton(hamilton(qd(Z, 30), qd(Y, 20)), qd(X, 10))
    assert_quat_close(q, expected, atol=1e-15)


@pytest.mark.parametrize(
    "text, axis, deg",
    [
        ("x 90", X, 90),
        ("y -45", Y, -45),
        ("z 12.5", Z, 12.5),
        ("-x 90", -X, 90),
        ("  -z   .5 ", -Z, 0.5),
        ("y +30", Y, 30),
        ("x 360", X, 360),
    ],
)
def test_parse_elementary_grammar(text: str, axis: np.ndarray, deg: float) -> None:
    q = parse_elementary(text)
    np.testing.assert_allclose(q, qd(axis, deg), atol=1e-15)  # sign too: "x 360" is −1


def test_parse_elementary_negative_axis_equals_negative_angle() -> None:
    np.testing.assert_allclose(parse_elementary("-y 30"), parse_elementary("y -30"), atol=0)


@pytest.mark.parametrize(
    "text", ["x90", "X 90", "w 90", "x 1e3", "x nan", "x inf", "x 90 y 90", "x", "90", "--x 9", ""]
)
def test_parse_elementary_rejects(text: str) -> None:
    with pytest.raises(ConfigError, match=r"^arg 1: expected \"<axis> <degrees>\".*got "):
        parse_elementary(text, "arg 1")


def test_parse_elementary_rejects_non_string() -> None:
    with pytest.raises(ConfigError, match=r"got 90$"):
        parse_elementary(90)


# --------------------------------------------------------------------------------------------
# Composition order: world vs body
# --------------------------------------------------------------------------------------------


def test_compose_world_is_later_turn_on_the_left() -> None:
    q = q_of('compose = ["x 90", "y 90"]')
    assert_quat_close(q, hamilton(qd(Y, 90), qd(X, 90)), atol=1e-15)
    # Hand-computed: x 90° takes y to z, then y 90° takes z to x; x goes to x, then to −z.
    np.testing.assert_allclose(rot(q).apply(Y), X, atol=1e-15)
    np.testing.assert_allclose(rot(q).apply(X), -Z, atol=1e-15)


def test_compose_body_is_later_turn_on_the_right() -> None:
    q = q_of('compose = ["x 90", "y 90"]\nframe = "body"')
    assert_quat_close(q, hamilton(qd(X, 90), qd(Y, 90)), atol=1e-15)
    # Hand-computed: R_x R_y y = R_x y = z; R_x R_y x = R_x (−z) = y.
    np.testing.assert_allclose(rot(q).apply(Y), Z, atol=1e-15)
    np.testing.assert_allclose(rot(q).apply(X), Y, atol=1e-15)


def test_compose_order_matters() -> None:
    assert quat.angle(q_of('compose = ["x 90", "y 90"]'), q_of('compose = ["y 90", "x 90"]')) > 1


@pytest.mark.parametrize("frame, seq", [("world", "xyz"), ("body", "XYZ")])
def test_compose_matches_scipy_extrinsic_and_intrinsic(frame: str, seq: str) -> None:
    # scipy: lower case = about fixed axes (world), upper case = about moving axes (body).
    rng = np.random.default_rng(7)
    for a, b, c in rng.uniform(-180, 180, size=(10, 3)).round(2):
        q = q_of(f'compose = ["x {a}", "y {b}", "z {c}"]\nframe = "{frame}"')
        expected = Rotation.from_euler(seq, [a, b, c], degrees=True)
        assert_same_rotation(q, from_scipy(expected.as_quat()), atol=1e-14)


def test_compose_elementary_world_and_body_reverse_each_other() -> None:
    items = ["z 30", "-y 20", "x 170"]
    assert_quat_close(
        compose_elementary(items, "world"), compose_elementary(items[::-1], "body"), atol=1e-15
    )


# --------------------------------------------------------------------------------------------
# Relative waypoints, start, signs along a chain
# --------------------------------------------------------------------------------------------

PREV = 'euler = { seq = "ZYX", deg = [40, 30, -20] }'


def two(second: str) -> tuple[np.ndarray, Waypoint]:
    tour = loads_tour(f"[[waypoint]]\n{PREV}\n[[waypoint]]\n{second}", SRC)
    return np.array(tour.waypoints[0].q), tour.waypoints[1]


def test_relative_world_is_r_times_previous() -> None:
    prev, wp = two("relative = true\naxis_angle = { axis = [0, 0, 1], deg = 90 }")
    r = qd(Z, 90)
    assert wp.rotation is not None
    np.testing.assert_allclose(wp.rotation, r, atol=1e-15)
    np.testing.assert_allclose(wp.q, hamilton(r, prev), atol=1e-15)
    # scipy: (r * prev) applies prev first, then r about the world axes.
    assert_same_rotation(wp.q, from_scipy((rot(r) * rot(prev)).as_quat()))


def test_relative_body_is_previous_times_r() -> None:
    prev, wp = two('relative = true\nframe = "body"\naxis_angle = { axis = [1, 0, 0], deg = 90 }')
    np.testing.assert_allclose(wp.q, hamilton(prev, qd(X, 90)), atol=1e-15)
    # A turn about the payload's own x axis leaves that axis where it was.
    np.testing.assert_allclose(rot(wp.q).apply(X), rot(prev).apply(X), atol=1e-15)


def test_relative_compose_body_turns_about_the_moving_axes_throughout() -> None:
    prev, wp = two('relative = true\nframe = "body"\ncompose = ["x 90", "y 30"]')
    expected = hamilton(hamilton(prev, qd(X, 90)), qd(Y, 30))
    np.testing.assert_allclose(wp.q, expected, atol=1e-15)


def test_relative_compose_world() -> None:
    prev, wp = two('relative = true\ncompose = ["x 90", "y 30"]')
    expected = hamilton(hamilton(qd(Y, 30), qd(X, 90)), prev)
    np.testing.assert_allclose(wp.q, expected, atol=1e-15)


def test_absolute_waypoint_has_no_rotation() -> None:
    assert one("quat = [1, 0, 0, 0]").rotation is None


def test_first_relative_waypoint_is_relative_to_start() -> None:
    text = 'start = { euler = { seq = "ZYX", deg = [90, 0, 0] } }\n[[waypoint]]\n'
    tour = loads_tour(text + "relative = true\nrotvec_deg = [0, 0, 90]", SRC)
    np.testing.assert_allclose(tour.start, qd(Z, 90), atol=1e-15)
    np.testing.assert_allclose(tour.waypoints[0].q, qd(Z, 180), atol=1e-15)


def test_start_defaults_to_identity() -> None:
    tour = loads_tour("[[waypoint]]\nrelative = true\nrotvec_deg = [0, 0, 90]", SRC)
    assert tour.start == (1.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(tour.waypoints[0].q, qd(Z, 90), atol=1e-15)


def test_start_as_body_compose() -> None:
    tour = loads_tour(
        'start = { compose = ["x 90", "y 90"], frame = "body" }\n'
        + ("[[waypoint]]\nquat = [1, 0, 0, 0]"),
        SRC,
    )
    np.testing.assert_allclose(tour.start, hamilton(qd(X, 90), qd(Y, 90)), atol=1e-15)


@pytest.mark.parametrize(
    "steps, w", [(1, np.cos(np.pi / 4)), (2, 0), (3, -np.cos(np.pi / 4)), (4, -1), (6, 0), (8, 1)]
)
def test_relative_chain_keeps_signs(steps: int, w: float) -> None:
    step = "[[waypoint]]\nrelative = true\naxis_angle = { axis = [1, 0, 0], deg = 90 }\n"
    last = loads_tour(step * steps, SRC).waypoints[-1]
    # 90° · steps about x is (cos(45°·steps), sin(45°·steps), 0, 0): 4 steps = −1, 8 steps = +1.
    theta = np.radians(90 * steps)
    np.testing.assert_allclose(last.q, [np.cos(theta / 2), np.sin(theta / 2), 0, 0], atol=1e-14)
    assert last.q[0] == pytest.approx(w, abs=1e-14)


def test_relative_270_with_shortest_false_keeps_the_long_arc() -> None:
    wp = one("relative = true\nshortest = false\naxis_angle = { axis = [0, 0, 1], deg = 270 }")
    assert wp.shortest is False
    assert wp.q[0] < 0  # cos 135°: canonicalizing would turn this into a 90° move
    arc = 2 * np.arctan2(np.linalg.norm(wp.q[1:]), wp.q[0])  # S³ arc from the identity start
    assert np.degrees(arc) == pytest.approx(270)


# --------------------------------------------------------------------------------------------
# Defaults, limits, immutability
# --------------------------------------------------------------------------------------------


def test_defaults() -> None:
    tour = loads_tour("[[waypoint]]\nquat = [1, 0, 0, 0]")
    assert tour.source == "<string>"
    assert (tour.name, tour.description, tour.interpolation) == (None, None, "slerp")
    assert tour.limits == TourLimits()
    wp = tour.waypoints[0]
    assert (wp.index, wp.hold, wp.duration, wp.shortest, wp.name) == (1, 0.0, None, True, None)


def test_fields_are_read() -> None:
    text = (
        'name = "n"\ndescription = "d"\ninterpolation = "smooth"\n'
        '[[waypoint]]\nname = "a"\nquat = [1, 0, 0, 0]\nhold = 1\nduration = 2.5\n'
        "shortest = false\n"
    )
    tour = loads_tour(text)
    assert (tour.name, tour.description, tour.interpolation) == ("n", "d", "smooth")
    wp = tour.waypoints[0]
    assert (wp.name, wp.hold, wp.duration, wp.shortest) == ("a", 1.0, 2.5, False)
    assert isinstance(wp.hold, float)


def test_limits_are_converted_to_radians() -> None:
    text = (
        "[limits]\nmax_angular_velocity_deg_s = 90\nmax_joint_acceleration_deg_s2 = 360.0\n"
        "[[waypoint]]\nquat = [1, 0, 0, 0]"
    )
    limits = loads_tour(text).limits
    assert limits.max_angular_velocity == pytest.approx(np.pi / 2)
    assert limits.max_joint_acceleration == pytest.approx(2 * np.pi)
    assert limits.max_angular_acceleration is None and limits.max_joint_velocity is None


def test_parse_tour_takes_a_dict() -> None:
    tour = parse_tour({"waypoint": [{"rotvec_deg": [0, 0, 90], "hold": 1}]}, "cli")
    assert tour.source == "cli"
    np.testing.assert_allclose(tour.waypoints[0].q, qd(Z, 90), atol=1e-15)


def test_orientation_from_table() -> None:
    q = orientation_from_table({"compose": ["z 90"]}, "arg")
    np.testing.assert_allclose(q, qd(Z, 90), atol=1e-15)
    with pytest.raises(ConfigError, match=r"^arg: key 'axis_angle.axis'"):
        orientation_from_table({"axis_angle": {"axis": [0, 0, 0], "deg": 1}}, "arg")


def test_tour_is_truly_immutable() -> None:
    tour = load_tour(TOURS / "gimbal_lock.toml")
    wp = tour.waypoints[0]
    assert isinstance(tour.waypoints, tuple)
    assert all(type(c) is float for w in tour.waypoints for c in w.q)
    assert isinstance(tour.start, tuple)
    hash(tour)  # only possible if nothing inside is a list or an array
    with pytest.raises(dataclasses.FrozenInstanceError):
        wp.hold = 3.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        tour.limits.max_joint_velocity = 1.0  # type: ignore[misc]
    with pytest.raises((dataclasses.FrozenInstanceError, AttributeError, TypeError)):
        tour.waypoints[0].q[0] = 2.0  # type: ignore[index]


# --------------------------------------------------------------------------------------------
# The shipped tours
# --------------------------------------------------------------------------------------------

SHIPPED = sorted(TOURS.glob("*.toml"))
REQUIRED = {"basic", "composition", "gimbal_lock", "antipodal", "belt_trick"}


def test_required_tours_are_shipped() -> None:
    assert {p.stem for p in SHIPPED} >= REQUIRED


def _lock_distance_deg(q: np.ndarray) -> np.ndarray:
    """Degrees between the z-y-x gimbal's middle joint and its ±90° lock, for (..., 4)."""
    pitch = quat.to_euler(q, "ZYX")[..., 1]
    return 90.0 - np.degrees(np.abs(pitch))


def _moves(tour: Tour) -> list[np.ndarray]:
    """Each move as a SLERP path of 401 samples; the first from ``start`` (the rest pose)."""
    prev = np.array(tour.start)
    paths = []
    for wp in tour.waypoints:
        q = np.array(wp.q)
        paths.append(quat.slerp(prev, q, np.linspace(0, 1, 401), shortest=wp.shortest))
        prev = q
    return paths


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_tour_loads_and_is_described(path: Path) -> None:
    tour = load_tour(path)
    assert tour.source == str(path)
    assert tour.name and tour.description and len(tour.description) > 40
    assert tour.waypoints and all(w.index == i for i, w in enumerate(tour.waypoints, start=1))
    for w in tour.waypoints:
        assert abs(np.linalg.norm(w.q) - 1) < 1e-12


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_tour_stays_clear_of_gimbal_lock(path: Path) -> None:
    # z-y-x gimbal, middle joint ±120°: every orientation has a solution with |pitch| <= 90°,
    # so reachability is about the lock. Only gimbal_lock.toml may come closer than 3°.
    tour = load_tour(path)
    closest = min(_lock_distance_deg(p).min() for p in _moves(tour))
    if path.stem == "gimbal_lock":
        assert 2.0 - 1e-9 <= closest <= 2.6  # it does approach, but never reaches the lock
    else:
        assert closest >= 3.0, f"{path.name} comes within {closest:.2f}° of gimbal lock"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_tour_is_reachable_by_the_zyx_gimbal(path: Path) -> None:
    # The demonstrator's gimbal: outer z and inner x multi-turn, middle y within ±120°. Follow
    # every move with the IK (each sample near the last) and check the joints and the FK.
    gimbal = Gimbal(
        limits=((-np.inf, np.inf), (-np.radians(120), np.radians(120)), (-np.inf, np.inf))
    )
    qs = np.concatenate(_moves(load_tour(path)))
    theta = gimbal.inverse_path(qs, near=np.zeros(3))
    assert gimbal.within_limits(theta).all()
    measure = gimbal.singularity_measure(theta).min()  # cos(pitch): sin of the lock distance
    floor = np.sin(np.radians(2.0 if path.stem == "gimbal_lock" else 3.0))
    assert measure >= floor - 1e-9
    assert_same_rotation(gimbal.forward(theta), qs, atol=1e-6)


def test_composition_tour_shows_order_matters() -> None:
    wps = load_tour(TOURS / "composition.toml").waypoints
    xy, yx, xy_body = (np.array(wps[i].q) for i in (0, 2, 4))
    assert quat.angle(xy, yx) > np.radians(30)
    assert_same_rotation(xy_body, yx, atol=1e-12)
    for home in wps[1::2]:
        assert home.q == (1.0, 0.0, 0.0, 0.0)


def test_antipodal_tour() -> None:
    wps = load_tour(TOURS / "antipodal.toml").waypoints
    # Waypoint 2 is −q of waypoint 1: the same rotation, the opposite point of S³.
    np.testing.assert_allclose(wps[1].q, -np.array(wps[0].q), atol=1e-15)
    assert any(w.shortest is False for w in wps)
    assert any(abs(w.q[0]) < 1e-15 for w in wps)  # at least one half turn
    long = next(w for w in wps if not w.shortest)
    prev = np.array(wps[long.index - 2].q)
    arc = quat.multiply(quat.conjugate(prev), long.q)
    assert np.degrees(2 * np.arctan2(np.linalg.norm(arc[1:]), arc[0])) > 180


def test_belt_trick_tour_passes_minus_one_and_returns_to_plus_one() -> None:
    wps = load_tour(TOURS / "belt_trick.toml").waypoints
    assert all(w.rotation is not None for w in wps)
    # Each relative step is under 180°, so the shorter-arc planner follows it as written.
    assert all(quat.angle(np.array([1.0, 0, 0, 0]), w.rotation) < np.pi - 1e-6 for w in wps)
    assert len(wps) == 8
    np.testing.assert_allclose(wps[3].q, [-1, 0, 0, 0], atol=1e-14)
    np.testing.assert_allclose(wps[7].q, [1, 0, 0, 0], atol=1e-14)


# --------------------------------------------------------------------------------------------
# Bad input: one line naming file, waypoint and key, saying expected and got
# --------------------------------------------------------------------------------------------

GOOD = "[[waypoint]]\nquat = [1, 0, 0, 0]\n[[waypoint]]\nrotvec_deg = [0, 0, 30]\n"
W3 = re.escape(f"{SRC}: waypoint 3: ")


def bad_waypoint(lines: str) -> None:
    """Load a tour whose third waypoint is ``lines`` (so the number in the message is tested)."""
    loads_tour(GOOD + "[[waypoint]]\n" + lines, SRC)


WAYPOINT_ERRORS = [
    # unknown key, with the valid ones and a hint
    (
        "quat = [1, 0, 0, 0]\nhodl = 1",
        r"unknown key 'hodl' \(did you mean 'hold'\?\); expected one"
        r" of: quat, axis_angle, rotvec_deg, euler, compose, joints_deg, relative, frame, hold, "
        r"duration, name",
    ),
    (
        "axis_angle = { axis = [1, 0, 0], deg = 9, rad = 1 }",
        r"unknown key 'axis_angle.rad'.*"
        r"axis_angle.axis, axis_angle.deg",
    ),
    ('euler = { seq = "ZYX", angles = [1, 2, 3] }', r"unknown key 'euler.angles'"),
    # forms: two, none, a missing sub-key
    (
        'quat = [1, 0, 0, 0]\neuler = { seq = "ZYX", deg = [0, 0, 0] }',
        r"keys 'quat', 'euler': expected exactly one orientation form, got 2",
    ),
    (
        "hold = 1",
        r"expected exactly one orientation key \(quat, axis_angle, rotvec_deg, euler, "
        r"compose\) or joints_deg \(a joint-space move\), got none \(keys given: hold\)",
    ),
    ("axis_angle = { axis = [1, 0, 0] }", r"key 'axis_angle.deg': expected keys 'axis' and 'deg'"),
    ('euler = { seq = "ZYX" }', r"key 'euler.deg': expected keys 'seq' and 'deg'"),
    # wrong types (bool is not a number)
    (
        'quat = "1, 0, 0, 0"',
        r"key 'quat': expected a quaternion \[w, x, y, z\], got \"1, 0, 0, 0\""
        r" \(a string\)",
    ),
    (
        "quat = [true, 0, 0, 0]",
        r"key 'quat': .*all finite numbers, got \[true, 0, 0, 0\] "
        r"\(element 1 is a boolean\)",
    ),
    (
        "quat = [1, 0, 0]",
        r"key 'quat': expected a quaternion \[w, x, y, z\], got \[1, 0, 0\] "
        r"\(3 elements\)",
    ),
    (
        "axis_angle = { axis = [0, 0, 1], deg = true }",
        r"key 'axis_angle.deg': expected an angle in degrees, within ±3600, got true \(a boolean\)",
    ),
    (
        'axis_angle = { axis = [0, "z", 1], deg = 3 }',
        r"key 'axis_angle.axis': .*element 2 is a "
        r"string",
    ),
    (
        "axis_angle = [0, 0, 1, 90]",
        r"key 'axis_angle': expected a table \{ axis = \[x, y, z\], "
        r"deg = angle \}, got \[0, 0, 1, 90\] \(an array\)",
    ),
    ('euler = "ZYX"', r"key 'euler': expected a table .*, got \"ZYX\" \(a string\)"),
    (
        'euler = { seq = "ZYX", deg = [1, 2] }',
        r"key 'euler.deg': expected 3 angles in degrees, "
        r"got \[1, 2\] \(2 elements\)",
    ),
    (
        'compose = "x 90"',
        r"key 'compose': expected a non-empty array of .*, got \"x 90\" "
        r"\(a string\)",
    ),
    ("compose = []", r"key 'compose': expected a non-empty array"),
    (
        "quat = [1, 0, 0, 0]\nhold = true",
        r"key 'hold': expected a time in seconds, 0 to 86400 \(a day\), got true "
        r"\(a boolean\)",
    ),
    (
        'quat = [1, 0, 0, 0]\nduration = "2"',
        r"key 'duration': expected a time in seconds, 0.001 to 86400 \(a day\), got"
        r" \"2\" \(a string\)",
    ),
    ("quat = [1, 0, 0, 0]\nname = 3", r"key 'name': expected a string, got 3 \(an integer\)"),
    ('quat = [1, 0, 0, 0]\nshortest = "no"', r"key 'shortest': expected true or false, got \"no\""),
    (
        "quat = [1, 0, 0, 0]\nrelative = 1",
        r"key 'relative': expected true or false, got 1 "
        r"\(an integer\)",
    ),
    # NaN and inf (TOML allows them)
    ("quat = [1, 0, 0, nan]", r"key 'quat': .*got \[1, 0, 0, nan\] \(element 4 is not finite\)"),
    (
        "rotvec_deg = [inf, 0, 0]",
        r"key 'rotvec_deg': .*got \[inf, 0, 0\] \(element 1 is not "
        r"finite\)",
    ),
    (
        "axis_angle = { axis = [0, 0, 1], deg = nan }",
        r"key 'axis_angle.deg': expected an angle in "
        r"degrees, within ±3600, got nan",
    ),
    ('euler = { seq = "xyz", deg = [0, -inf, 0] }', r"key 'euler.deg': .*element 2 is not finite"),
    (
        "quat = [1, 0, 0, 0]\nhold = inf",
        r"key 'hold': expected a time in seconds, 0 to 86400 \(a day\), got inf",
    ),
    (
        "quat = [1, 0, 0, 0]\nduration = nan",
        r"key 'duration': expected a time in seconds, 0.001 to 86400 \(a day\), got "
        r"nan",
    ),
    # values out of range
    (
        "quat = [0.7071, 0.7071, 0, 0]",
        r"key 'quat': expected a unit quaternion \(\|q\| within "
        r"1e-06 of 1\), got \|q\| = 0.99999041 for \[0.7071, 0.7071, 0, 0\]",
    ),
    ("quat = [1.000002, 0, 0, 0]", r"key 'quat': .*got \|q\| = 1.000002 "),
    (
        "quat = [0, 0, 0, 0]",
        r"key 'quat': expected a unit quaternion \[w, x, y, z\], got the zero "
        r"quaternion",
    ),
    (
        "axis_angle = { axis = [0, 0, 0], deg = 90 }",
        r"key 'axis_angle.axis': expected a non-zero 3-vector, got \[0, 0, 0\]$",
    ),
    (
        'euler = { seq = "XXY", deg = [0, 0, 0] }',
        r"key 'euler.seq': expected one of XYZ, XZY, YXZ,"
        r" YZX, ZXY, ZYX, XYX, XZX, YXY, YZY, ZXZ, ZYZ \(upper case = intrinsic, moving axes\) or "
        r"the same in lower case \(extrinsic, fixed axes\), got \"XXY\" \(a string\)",
    ),
    ('euler = { seq = "ZyX", deg = [0, 0, 0] }', r"key 'euler.seq': .*got \"ZyX\""),
    ("euler = { seq = 3, deg = [0, 0, 0] }", r"key 'euler.seq': .*got 3 \(an integer\)"),
    (
        'compose = ["x 90", "x9O"]',
        r"key 'compose', item 2: expected \"<axis> <degrees>\" with axis "
        r"x, y, z, -x, -y or -z \(e.g. \"x 90\", \"-z 45\"\), got \"x9O\"$",
    ),
    ('compose = ["x 90", 45]', r"key 'compose', item 2: expected \"<axis> <degrees>\".*got 45$"),
    (
        "quat = [1, 0, 0, 0]\nhold = -0.5",
        r"key 'hold': expected a time in seconds, 0 to 86400 \(a day\), got -0.5 \(a float\)$",
    ),
    (
        "quat = [1, 0, 0, 0]\nduration = 0",
        r"key 'duration': expected a time in seconds, 0.001 to 86400 \(a day\), "
        r"got 0 \(an integer\)$",
    ),
    (
        "quat = [1, 0, 0, 0]\nduration = -1.0",
        r"key 'duration': .* 0.001 to 86400 .*, got -1.0 \(a float\)$",
    ),
    # frame
    (
        'relative = true\nquat = [1, 0, 0, 0]\nframe = "bdy"',
        r"key 'frame': expected one of \"world\", \"body\", got \"bdy\" \(a string\)",
    ),
    ('compose = ["x 90"]\nframe = "Body"', r"key 'frame': expected one of \"world\", \"body\""),
    (
        'quat = [1, 0, 0, 0]\nframe = "body"',
        r"key 'frame': expected 'frame' only with relative = "
        r"true or compose .*, got frame = \"body\" with quat and no relative",
    ),
    (
        'relative = false\nrotvec_deg = [1, 0, 0]\nframe = "world"',
        r"key 'frame': expected 'frame' "
        r"only with relative = true or compose",
    ),
    # shortest = false: one move is one arc, under a full turn
    (
        "relative = true\nshortest = false\naxis_angle = { axis = [0, 0, 1], deg = 450 }",
        r"key 'axis_angle.deg': expected a turn under 360° with shortest = false .*, got 450°",
    ),
    (
        "relative = true\nshortest = false\nrotvec_deg = [0, -360, 0]",
        r"key 'rotvec_deg': expected a turn under 360° .*, got 360°",
    ),
    (
        'relative = true\nshortest = false\ncompose = ["z 180", "z 180"]',
        r"key 'shortest': expected"
        r" with shortest = false a move that is less than a full turn, got a full 360° turn",
    ),
    (  # −q of waypoint 2 (30° about z), given absolutely
        "quat = [-0.9659258262890683, 0, 0, -0.25881904510252074]\nshortest = false",
        r"key 'shortest': .*full 360° turn",
    ),
]


@pytest.mark.parametrize(
    "lines, message", WAYPOINT_ERRORS, ids=[m[:40] for _, m in WAYPOINT_ERRORS]
)
def test_bad_waypoint_message(lines: str, message: str) -> None:
    with pytest.raises(ConfigError, match="^" + W3 + message) as info:
        bad_waypoint(lines)
    assert "\n" not in str(info.value)


def test_minus_q_and_long_turns_are_fine_with_shortest_true() -> None:
    # −q of waypoint 2 is the same orientation: no motion, nothing to reject.
    tour = loads_tour(
        GOOD + "[[waypoint]]\nquat = [-0.9659258262890683, 0, 0, -0.25881904510252074]"
    )
    assert_same_rotation(tour.waypoints[2].q, tour.waypoints[1].q)
    wp = one("relative = true\naxis_angle = { axis = [0, 0, 1], deg = 450 }")
    assert_same_rotation(wp.q, qd(Z, 90))


TOUR_ERRORS = [
    ("", r"key 'waypoint': expected at least one \[\[waypoint\]\] table, got none$"),
    ('name = "empty"\nwaypoint = []', r"key 'waypoint': expected at least one"),
    (
        "waypoint = 3",
        r"key 'waypoint': expected an array of \[\[waypoint\]\] tables, got 3 "
        r"\(an integer\)",
    ),
    ("waypoint = [1]", r"waypoint 1: key 'waypoint': expected a \[\[waypoint\]\] table, got 1"),
    (
        "[[waypoints]]\nquat = [1, 0, 0, 0]",
        r"unknown key 'waypoints' \(did you mean 'waypoint'\?\)"
        r"; expected one of: name, description, interpolation, start, limits, waypoint$",
    ),
    (
        'interpolation = "cubic"\n' + GOOD,
        r"key 'interpolation': expected one of \"slerp\", "
        r"\"smooth\", got \"cubic\" \(a string\)$",
    ),
    ("name = 5\n" + GOOD, r"key 'name': expected a string, got 5 \(an integer\)"),
    ("description = ['a']\n" + GOOD, r"key 'description': expected a string, got \[\"a\"\]"),
    (
        "[limits]\nmax_speed_deg_s = 3\n" + GOOD,
        r"unknown key 'limits.max_speed_deg_s'; expected one"
        r" of: limits.max_angular_velocity_deg_s, limits.max_angular_acceleration_deg_s2, "
        r"limits.max_joint_velocity_deg_s, limits.max_joint_acceleration_deg_s2$",
    ),
    (
        "[limits]\nmax_joint_velocity_deg_s = 0\n" + GOOD,
        r"key 'limits.max_joint_velocity_deg_s': "
        r"expected a number 0.1 to 10000 \[°/s\], got 0 \(an integer\)$",
    ),
    (
        "[limits]\nmax_angular_acceleration_deg_s2 = -1\n" + GOOD,
        r"key 'limits.max_angular_"
        r"acceleration_deg_s2': expected a number 0.1 to 100000 \[°/s²\], got -1 \(an integer\)$",
    ),
    (
        "[limits]\nmax_angular_velocity_deg_s = true\n" + GOOD,
        r"key 'limits.max_angular_velocity_"
        r"deg_s': expected a number 0.1 to 10000 \[°/s\], got true \(a boolean\)$",
    ),
    (
        "[limits]\nmax_angular_velocity_deg_s = inf\n" + GOOD,
        r"key 'limits.max_angular_velocity_"
        r"deg_s': expected a number 0.1 to 10000 \[°/s\], got inf \(a float\)$",
    ),
    ("limits = 3\n" + GOOD, r"key 'limits': expected a \[limits\] table, got 3"),
    (
        'start = { euler = { seq = "XXY", deg = [0, 0, 0] } }\n' + GOOD,
        r"start: key 'euler.seq': expected one of",
    ),
    (
        "start = { quat = [1, 0, 0, 0], relative = true }\n" + GOOD,
        r"start: unknown key 'relative'; expected one of: quat, axis_angle, rotvec_deg, euler, "
        r"compose, frame$",
    ),
    (
        'start = { quat = [1, 0, 0, 0], frame = "body" }\n' + GOOD,
        r"start: key 'frame': expected"
        r" 'frame' only with relative = true or compose",
    ),
    (
        "start = [1, 0, 0, 0]\n" + GOOD,
        r"key 'start': expected a table with one orientation form, "
        r"got \[1, 0, 0, 0\] \(an array\)",
    ),
    ("start = {}\n" + GOOD, r"start: expected exactly one orientation key"),
]


@pytest.mark.parametrize("text, message", TOUR_ERRORS, ids=[m[:40] for _, m in TOUR_ERRORS])
def test_bad_tour_message(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match="^" + re.escape(SRC + ": ") + message) as info:
        loads_tour(text, SRC)
    assert "\n" not in str(info.value)


def test_toml_syntax_error_names_file_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "broken"\n[[waypoint]\nquat = [1, 0, 0, 0]\n')
    with pytest.raises(
        ConfigError,
        match="^"
        + re.escape(f"{path}: expected valid TOML, got a syntax error: ")
        + r".*line 2, column",
    ):
        load_tour(path)


def test_error_from_a_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(GOOD + "[[waypoint]]\naxis_angle = { axis = [0, 0, 0], deg = 90 }\n")
    expected = (
        f"{path}: waypoint 3: key 'axis_angle.axis': expected a non-zero 3-vector, got [0, 0, 0]"
    )
    with pytest.raises(ConfigError) as info:
        load_tour(path)
    assert str(info.value) == expected


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope.toml: expected a readable tour file, got No such"):
        load_tour(tmp_path / "nope.toml")


def test_file_that_is_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin1.toml: expected UTF-8 text, got byte 0xe9"):
        load_tour(path)


def test_config_error_is_a_value_error() -> None:
    # The CLI prints every ValueError as one line; ConfigError must be one.
    with pytest.raises(ValueError, match="waypoint 3"):
        bad_waypoint("hold = 1")
