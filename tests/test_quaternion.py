"""Worked examples, edge cases and input errors of ``controller.quaternion``.

References are hand-computed values (the lecture's examples, closed forms) and the independent
helpers in ``tests/helpers.py``; scipy as an oracle lives in ``test_quaternion_scipy.py``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from controller import quaternion as quat
from controller.quaternion import Quaternion
from tests.helpers import (
    EULER_SEQUENCES,
    assert_quat_close,
    assert_same_rotation,
    axis_angle_quaternion,
    euler_singular_values,
    geodesic_angle,
    hamilton,
    random_quaternions,
    random_unit_vectors,
)

X, Y, Z = np.eye(3)
ONE = np.array([1.0, 0.0, 0.0, 0.0])
QI, QJ, QK = np.eye(4)[1:]  # the pure unit quaternions i, j, k
PI = np.pi


def Rz(theta: float) -> np.ndarray:
    return np.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)])


def pure(v) -> np.ndarray:
    return np.concatenate([[0.0], np.asarray(v, dtype=float)])


# --------------------------------------------------------------------------------------------
# The lecture's worked examples
# --------------------------------------------------------------------------------------------


def test_lecture_example_rotate_k_about_j_by_half_pi_gives_i():
    q = quat.from_axis_angle([0, 1, 0], PI / 2)
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, np.sqrt(0.5), 0], atol=1e-16)
    np.testing.assert_allclose(quat.rotate(q, [0, 0, 1]), [1, 0, 0], atol=1e-15)


def test_lecture_example_as_quaternion_products():
    # e^{(π/2) j} = j, and j k = i (the special case v ⊥ n: v' = e^{θn} v).
    e = quat.exp([0, PI / 2, 0])
    np.testing.assert_allclose(e, QJ, atol=1e-16)
    np.testing.assert_allclose(quat.multiply(e, QK), QI, atol=1e-16)
    # General case p' = q p q⁻¹ with the half angle, built with multiply only.
    q = quat.from_axis_angle(Y, PI / 2)
    p_rot = quat.multiply(quat.multiply(q, pure([0, 0, 1])), quat.inverse(q))
    np.testing.assert_allclose(p_rot, pure([1, 0, 0]), atol=1e-15)


def test_hamilton_units():
    # i j = k, j k = i, k i = j, i² = j² = k² = ijk = −1.
    np.testing.assert_array_equal(quat.multiply(QI, QJ), QK)
    np.testing.assert_array_equal(quat.multiply(QJ, QK), QI)
    np.testing.assert_array_equal(quat.multiply(QK, QI), QJ)
    np.testing.assert_array_equal(quat.multiply(QJ, QI), -QK)
    for u in (QI, QJ, QK):
        np.testing.assert_array_equal(quat.multiply(u, u), -ONE)
    np.testing.assert_array_equal(quat.multiply(quat.multiply(QI, QJ), QK), -ONE)


def test_multiply_matches_lecture_product_formula():
    rng = np.random.default_rng(1)
    p, q = rng.normal(size=(2, 500, 4)) * 3
    np.testing.assert_allclose(quat.multiply(p, q), hamilton(p, q), rtol=0, atol=1e-13)


def test_composition_order_later_rotation_on_the_left():
    q1 = quat.from_axis_angle(X, PI / 2)
    q2 = quat.from_axis_angle(Z, PI / 2)
    v = np.array([0.0, 1.0, 0.0])
    # By hand: R_x(90°) y = z, then R_z(90°) z = z.  The other order: R_z y = −x, R_x(−x) = −x.
    np.testing.assert_allclose(quat.rotate(q2, quat.rotate(q1, v)), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(quat.rotate(quat.multiply(q2, q1), v), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(quat.rotate(quat.multiply(q1, q2), v), [-1, 0, 0], atol=1e-15)


def test_composition_random_and_noncommutative():
    rng = np.random.default_rng(2)
    q1, q2 = random_quaternions(rng, 200), random_quaternions(rng, 200)
    v = rng.normal(size=(200, 3))
    np.testing.assert_allclose(
        quat.rotate(quat.multiply(q2, q1), v), quat.rotate(q2, quat.rotate(q1, v)), atol=1e-13
    )
    # q2 q1 and q1 q2 are different rotations for generic pairs: the order matters.
    diff = geodesic_angle(quat.multiply(q2, q1), quat.multiply(q1, q2))
    assert (diff > 1e-3).mean() > 0.95


def test_antipodal_quaternions_rotate_alike():
    rng = np.random.default_rng(3)
    q = random_quaternions(rng, 300)
    v = rng.normal(size=(300, 3))
    np.testing.assert_allclose(quat.rotate(-q, v), quat.rotate(q, v), atol=1e-14)
    np.testing.assert_allclose(quat.to_matrix(-q), quat.to_matrix(q), atol=1e-15)


def test_exp_log_inverse_on_examples():
    tau = np.array([[0.3, -0.2, 0.1], [0, 0, 0], [1e-9, 0, 0], [0, 0, PI - 1e-9], [1, 1, 1]])
    np.testing.assert_allclose(quat.log(quat.exp(tau)), tau, rtol=1e-14, atol=1e-15)
    q = quat.from_axis_angle([1, 2, 3], 2.5)
    np.testing.assert_allclose(quat.exp(quat.log(q)), q, atol=1e-15)
    np.testing.assert_allclose(quat.exp(quat.log(-q)), -q, atol=1e-15)


def test_exp_closed_form():
    tau = np.array([0.3, -0.4, 1.2])  # |tau| = 1.3
    expected = np.concatenate([[np.cos(1.3)], tau / 1.3 * np.sin(1.3)])
    np.testing.assert_allclose(quat.exp(tau), expected, rtol=1e-15, atol=1e-16)


# --------------------------------------------------------------------------------------------
# The lecture's ZYX matrix (entry (1, 3) corrected) and Rodrigues
# --------------------------------------------------------------------------------------------


def zyx_matrix_by_hand(a1: float, a2: float, a3: float) -> np.ndarray:
    """Z₁Y₂X₃ from the lecture, with entry (1,3) corrected from s₁s₃ + c₁c₃c₂ to s₁s₃ + c₁c₃s₂."""
    c1, c2, c3 = np.cos([a1, a2, a3])
    s1, s2, s3 = np.sin([a1, a2, a3])
    return np.array(
        [
            [c1 * c2, c1 * s2 * s3 - c3 * s1, s1 * s3 + c1 * c3 * s2],
            [c2 * s1, c1 * c3 + s1 * s2 * s3, c3 * s1 * s2 - c1 * s3],
            [-s2, c2 * s3, c2 * c3],
        ]
    )


def test_zyx_matrix_matches_lecture_matrix_corrected():
    rng = np.random.default_rng(4)
    for a1, a2, a3 in rng.uniform(-PI, PI, size=(200, 3)):
        R = quat.to_matrix(quat.from_euler([a1, a2, a3], "ZYX"))
        np.testing.assert_allclose(R, zyx_matrix_by_hand(a1, a2, a3), atol=1e-14)


def test_lecture_zyx_matrix_as_printed_is_wrong():
    # The slip matters: with c₂ in entry (1,3) the printed matrix is not the rotation.
    a1, a2, a3 = 0.4, 0.9, -0.7
    R = quat.to_matrix(quat.from_euler([a1, a2, a3], "ZYX"))
    c1, c2, c3 = np.cos([a1, a2, a3])
    s1, s3 = np.sin(a1), np.sin(a3)
    assert abs(R[0, 2] - (s1 * s3 + c1 * c3 * c2)) > 0.05


def test_rodrigues_matches_rotate():
    rng = np.random.default_rng(5)
    n = rng.normal(size=(400, 3))
    th = rng.uniform(-2 * PI, 2 * PI, size=400)
    v = rng.normal(size=(400, 3))
    r = quat.rodrigues(v, n, th)
    np.testing.assert_allclose(r, quat.rotate(quat.from_axis_angle(n, th), v), atol=1e-13)
    # And the lecture's example through Rodrigues: k about j by π/2 is i.
    np.testing.assert_allclose(quat.rodrigues([0, 0, 1], [0, 1, 0], PI / 2), [1, 0, 0], atol=1e-16)


def test_rotate_by_axis_angle_closed_forms():
    v = np.array([1.0, 2.0, 3.0])
    for th in (0.3, PI / 2, PI, -2.0):
        c, s = np.cos(th), np.sin(th)
        expected = np.array([c * 1 - s * 2, s * 1 + c * 2, 3.0])  # about z
        np.testing.assert_allclose(quat.rotate(Rz(th), v), expected, atol=1e-14)


# --------------------------------------------------------------------------------------------
# Cases that broke other libraries
# --------------------------------------------------------------------------------------------


def test_relative_rotation_respects_double_cover():
    q1, q2 = Rz(0.2), -Rz(0.8)  # same rotations as R_z(0.2), R_z(0.8); dot product < 0
    np.testing.assert_allclose(quat.delta_body(q1, q2), [0, 0, 0.6], atol=1e-15)
    np.testing.assert_allclose(quat.delta_world(q1, q2), [0, 0, 0.6], atol=1e-15)
    assert quat.angle(q1, q2) == pytest.approx(0.6, abs=1e-15)
    assert quat.angle(q2, q1) == pytest.approx(0.6, abs=1e-15)
    # Without `shortest`, the other point of S³ is kept: |v| = 2π − 0.6, about −z.
    np.testing.assert_allclose(quat.delta_body(q1, q2, shortest=False), [0, 0, 0.6 - 2 * PI])


@pytest.mark.parametrize("theta", [1e-9, 1e-12])
def test_log_tiny_angle_relative_precision(theta):
    n = np.array([2.0, -3.0, 6.0]) / 7.0  # exactly representable ratios: |n| = 1
    q = np.concatenate([[np.cos(theta / 2)], n * np.sin(theta / 2)])
    # sin(x) = x (1 − x²/6 + …) rounds to x in double for x <= 5e-10: the exact log is n θ/2.
    assert np.sin(theta / 2) == theta / 2
    expected = n * (theta / 2)
    got = quat.log(q)
    np.testing.assert_allclose(got, expected, rtol=1e-15, atol=0)
    np.testing.assert_allclose(quat.to_rotvec(q), n * theta, rtol=1e-15, atol=0)
    _, ang = quat.to_axis_angle(q)
    assert ang == pytest.approx(theta, rel=1e-15)


def test_log_at_pi_and_near_pi():
    n = np.array([2.0, -3.0, 6.0]) / 7.0
    q_pi = np.concatenate([[0.0], n])
    np.testing.assert_allclose(quat.log(q_pi), n * PI / 2, rtol=1e-15)
    np.testing.assert_allclose(quat.log(-q_pi), -n * PI / 2, rtol=1e-15)
    np.testing.assert_allclose(quat.to_rotvec(q_pi), n * PI, rtol=1e-15)
    th = PI - 1e-9
    q = np.concatenate([[np.cos(th / 2)], n * np.sin(th / 2)])
    np.testing.assert_allclose(quat.log(q), n * th / 2, rtol=1e-15)
    # The far representative: log(−q) has |tau| = π − θ/2, axis −n.
    np.testing.assert_allclose(quat.log(-q), -n * (PI - th / 2), rtol=1e-15)


def test_log_of_minus_one_is_pi_along_x():
    np.testing.assert_array_equal(quat.log(-ONE), [PI, 0, 0])
    np.testing.assert_array_equal(quat.log(ONE), [0, 0, 0])
    np.testing.assert_array_equal(quat.to_rotvec(-ONE), [0, 0, 0])


def test_angle_is_exact_for_tiny_angles():
    for theta in (1e-9, 1e-12, 1e-15):
        assert quat.angle(ONE, Rz(theta)) == pytest.approx(theta, rel=1e-12)
        assert quat.angle(ONE, -Rz(theta)) == pytest.approx(theta, rel=1e-12)


def test_angle_at_and_near_pi():
    assert quat.angle(ONE, QI) == pytest.approx(PI, abs=1e-15)
    assert quat.angle(ONE, Rz(PI - 1e-9)) == pytest.approx(PI - 1e-9, abs=1e-15)
    assert quat.angle(ONE, Rz(PI + 1e-9)) == pytest.approx(PI - 1e-9, abs=1e-15)


@pytest.mark.parametrize("t", [0.0, 0.25, 0.5, 1.0])
def test_slerp_between_equal_and_antipodal_endpoints(t):
    q = quat.from_axis_angle([1, -2, 0.5], 1.1)
    with np.errstate(all="raise"):
        same = quat.slerp(q, q, t)
        anti = quat.slerp(q, -q, t)
    np.testing.assert_allclose(same, q, atol=1e-15)
    np.testing.assert_allclose(anti, q, atol=1e-15)  # shortest: −q is q, the path stays put


def test_slerp_q_to_minus_q_long_way_is_a_full_turn_about_body_x():
    # Documented: log(−1) = π x, so slerp(q, −q, t, shortest=False) = q exp(t π x), a 2πt turn
    # about q's own x axis. q⁻¹(−q) is exactly −1 for axis-aligned q but carries ~1e-17 of
    # rounding noise for a general q; the axis must not come from that noise.
    rng = np.random.default_rng(14)
    special = np.array([ONE, QI, [0.5, 0.5, 0.5, 0.5], [0.6, 0.0, 0.8, 0.0]])
    qs = np.concatenate([special, random_quaternions(rng, 50)])
    ts = np.linspace(0, 1, 9)
    for q in qs:
        with np.errstate(all="raise"):
            path = quat.slerp(q, -q, ts, shortest=False)
        expected = np.array([hamilton(q, axis_angle_quaternion(X, 2 * PI * t)) for t in ts])
        np.testing.assert_allclose(path, expected, atol=1e-15)
        assert geodesic_angle(q, path[4]) == pytest.approx(PI, abs=1e-7)  # half-way: 180°
    # A batch gives the same path as one at a time.
    batch = quat.slerp(qs, -qs, 0.5, shortest=False)
    alone = np.array([quat.slerp(q, -q, 0.5, shortest=False) for q in qs])
    np.testing.assert_allclose(batch, alone, atol=1e-15)


@pytest.mark.parametrize("offset, atol", [(1e-9, 1e-6), (1e-6, 2.5e-10), (1e-3, 1e-12)])
def test_slerp_long_way_near_minus_q_keeps_a_real_axis(offset, atol):
    # Only rounding noise is snapped: a genuine offset from −q keeps its own axis (snapping
    # would turn about x instead, π away from the expected midpoint here).
    q = quat.from_axis_angle([1, -2, 0.5], 1.1)
    p = -hamilton(q, axis_angle_quaternion(Z, offset))
    mid = quat.slerp(q, p, 0.5, shortest=False)
    # q⁻¹ p = −R_z(offset), a turn by 2π − offset about −z: half-way is π − offset/2 about −z.
    # The axis is known only to ~1e-17 / offset (noise over signal): measured 1.6e-7, 4.2e-11,
    # 3.6e-13 rad for the three offsets.
    expected = hamilton(q, axis_angle_quaternion(-Z, PI - offset / 2))
    assert_same_rotation(mid, expected, atol=atol)


def test_slerp_identity_to_negated_rotation_takes_short_way():
    np.testing.assert_allclose(quat.slerp(ONE, -Rz(0.6), 0.5), Rz(0.3), atol=1e-16)
    np.testing.assert_allclose(quat.slerp(ONE, -Rz(0.6), 1.0), Rz(0.6), atol=1e-16)
    # shortest=False runs the long way: R_z(0.6 − 2π) halfway is R_z(0.3 − π).
    assert_same_rotation(quat.slerp(ONE, -Rz(0.6), 0.5, shortest=False), Rz(0.3 - PI), 1e-15)


def test_slerp_between_rotations_exactly_pi_apart_is_deterministic():
    # 180° about x and 180° about y: q1 · q2 = 0, the two arcs are equally long.
    q1, q2 = QI.copy(), QJ.copy()
    assert np.dot(q1, q2) == 0
    # Documented: q2 is flipped only when q1 · q2 < 0, so the path runs towards q2 as given.
    mid = quat.slerp(q1, q2, 0.5)
    np.testing.assert_allclose(mid, [0, np.sqrt(0.5), np.sqrt(0.5), 0], atol=1e-16)
    np.testing.assert_allclose(quat.slerp(q1, q2, 1.0), q2, atol=1e-16)
    # ... and towards −q2 when −q2 is given: the choice follows the input, not a hidden rule.
    mid_neg = quat.slerp(q1, -q2, 0.5)
    np.testing.assert_allclose(mid_neg, [0, np.sqrt(0.5), -np.sqrt(0.5), 0], atol=1e-16)
    np.testing.assert_allclose(quat.slerp(q1, -q2, 1.0), -q2, atol=1e-16)
    # Either way the midpoint is a 90° step from both ends.
    for m in (mid, mid_neg):
        assert geodesic_angle(q1, m) == pytest.approx(PI / 2, abs=1e-15)


def test_canonical_picks_positive_w_and_breaks_w_zero_ties():
    np.testing.assert_array_equal(quat.canonical([-0.5, 0.5, -0.5, 0.5]), [0.5, -0.5, 0.5, -0.5])
    np.testing.assert_array_equal(quat.canonical([0.5, -0.5, 0.5, -0.5]), [0.5, -0.5, 0.5, -0.5])
    np.testing.assert_array_equal(quat.canonical([0.0, -1.0, 0.0, 0.0]), [0.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(quat.canonical([0.0, 0.0, -0.6, 0.8]), [0.0, 0.0, 0.6, -0.8])
    np.testing.assert_array_equal(quat.canonical([0.0, 0.0, 0.0, -1.0]), [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(quat.canonical([-0.0, 0.0, 0.6, -0.8]), [0.0, 0.0, 0.6, -0.8])
    rng = np.random.default_rng(6)
    q = random_quaternions(rng, 100)
    q[:30, 0] = 0.0
    q[:10, 1] = 0.0
    np.testing.assert_array_equal(quat.canonical(q), quat.canonical(-q))
    assert_quat_close(quat.canonical(q), q, atol=0)


# --------------------------------------------------------------------------------------------
# Mixed batches: batch == one-at-a-time, no NaN from an untaken branch, no warnings
# --------------------------------------------------------------------------------------------


def mixed_batch() -> np.ndarray:
    rng = np.random.default_rng(7)
    q = quat.from_axis_angle([0.3, -0.4, 1.2], 2.2)
    rows = [
        ONE,
        -ONE,
        q,
        -q,
        axis_angle_quaternion([1, 2, 3], PI),  # θ = π: w == 0
        QI,
        -QJ,
        np.array([0.0, 0.0, -0.6, 0.8]),
        axis_angle_quaternion([0, 1, 1], 1e-12),
        -axis_angle_quaternion([3, 0, 1], 1e-12),
        axis_angle_quaternion([1, 0, 0], PI - 1e-9),
        axis_angle_quaternion([1, 1, 0], PI + 1e-9),  # w < 0 by 5e-10
        axis_angle_quaternion([0, 0, 1], 1e-200),
        *random_quaternions(rng, 5),
    ]
    return np.array(rows)


BATCH_FUNCTIONS = {
    "to_rotvec": quat.to_rotvec,
    "log": quat.log,
    "canonical": quat.canonical,
    "to_matrix": quat.to_matrix,
    "inverse": quat.inverse,
    "normalize": quat.normalize,
    "conjugate": quat.conjugate,
    "norm": quat.norm,
    "to_axis_angle": lambda q: np.concatenate(
        [quat.to_axis_angle(q)[0], quat.to_axis_angle(q)[1][..., None]], axis=-1
    ),
    "from_matrix(to_matrix)": lambda q: quat.from_matrix(quat.to_matrix(q)),
    "exp(log)": lambda q: quat.exp(quat.log(q)),
    "rotate": lambda q: quat.rotate(q, [0.3, -1.0, 2.0]),
    "to_euler ZYX": lambda q: quat.to_euler(q, "ZYX"),
    "to_euler xzx": lambda q: quat.to_euler(q, "xzx"),
    "angle to q": lambda q: quat.angle(q, mixed_batch()[3]),
    "angle from 1": lambda q: quat.angle(ONE, q),
    "delta_body": lambda q: quat.delta_body(mixed_batch()[2], q),
    "delta_world": lambda q: quat.delta_world(q, mixed_batch()[2]),
    "slerp from 1": lambda q: quat.slerp(ONE, q, 0.3),
    "slerp to q": lambda q: quat.slerp(q, mixed_batch()[2], 0.7),
    "slerp q to -q long": lambda q: quat.slerp(q, -q, 0.5, shortest=False),
    "slerp to self": lambda q: quat.slerp(q, q, 0.4),
    "multiply": lambda q: quat.multiply(q, mixed_batch()[2]),
}


@pytest.mark.parametrize("name", list(BATCH_FUNCTIONS))
def test_mixed_batch_equals_one_at_a_time_without_warnings(name):
    f = BATCH_FUNCTIONS[name]
    batch = mixed_batch()
    # Underflow is allowed: squaring the 1e-200 rad element is meant to reach subnormals.
    with warnings.catch_warnings(), np.errstate(all="raise", under="ignore"):
        warnings.simplefilter("error")
        together = np.asarray(f(batch))
        alone = np.array([np.asarray(f(q)) for q in batch])
    assert np.isfinite(together).all()
    # A few ulps, not bitwise: a BLAS kernel may sum in a different order for one row than for
    # many. A leaked NaN or a different branch shows up far above this.
    np.testing.assert_allclose(together, alone, rtol=0, atol=2e-15)


def test_mixed_batch_values_against_references():
    batch = mixed_batch()
    # Rotating by every element agrees with an independent Rodrigues/matrix route.
    v = np.array([0.3, -1.0, 2.0])
    expected = np.einsum("nij,j->ni", np.array([_matrix_by_hand(q) for q in batch]), v)
    np.testing.assert_allclose(quat.rotate(batch, v), expected, atol=1e-14)
    # Rotation vectors re-exponentiate to the same rotation, and have |r| <= π.
    r = quat.to_rotvec(batch)
    assert (np.linalg.norm(r, axis=-1) <= PI + 1e-15).all()
    assert_same_rotation(quat.from_rotvec(r), batch, atol=1e-15)


def _matrix_by_hand(q: np.ndarray) -> np.ndarray:
    """Rotation matrix by rotating the basis vectors with the reference product."""
    cols = [hamilton(hamilton(q, pure(e)), q * [1, -1, -1, -1])[1:] for e in np.eye(3)]
    return np.array(cols).T


# --------------------------------------------------------------------------------------------
# Inputs are never modified
# --------------------------------------------------------------------------------------------


def _public_calls():
    rng = np.random.default_rng(8)
    q = random_quaternions(rng, 5000)  # > one internal block
    p = random_quaternions(rng, 5000)
    v = rng.normal(size=(5000, 3))
    t = rng.uniform(size=5000)
    R = quat.to_matrix(random_quaternions(rng, 50))
    ang = rng.uniform(-1, 1, size=(5000, 3))
    # Slightly off unit so that the normalizing path runs too.
    q_off = q * (1 + 4e-7)
    return {
        "multiply": (quat.multiply, (q, p)),
        "conjugate": (quat.conjugate, (q,)),
        "norm": (quat.norm, (q,)),
        "normalize": (quat.normalize, (q_off,)),
        "inverse": (quat.inverse, (q_off,)),
        "canonical": (quat.canonical, (q,)),
        "rotate": (quat.rotate, (q_off, v)),
        "rodrigues": (quat.rodrigues, (v, v[::-1], t)),
        "from_axis_angle": (quat.from_axis_angle, (v, t)),
        "to_axis_angle": (quat.to_axis_angle, (q_off,)),
        "exp": (quat.exp, (v,)),
        "log": (quat.log, (q_off,)),
        "from_rotvec": (quat.from_rotvec, (v,)),
        "to_rotvec": (quat.to_rotvec, (q_off,)),
        "delta_body": (quat.delta_body, (q_off, p)),
        "delta_world": (quat.delta_world, (q, p)),
        "angle": (quat.angle, (q_off, p)),
        "as_rotation": (quat.as_rotation, (q_off,)),
        "slerp": (quat.slerp, (q_off, p, t)),
        "to_matrix": (quat.to_matrix, (q_off,)),
        "from_matrix": (quat.from_matrix, (R,)),
        "from_euler": (lambda a: quat.from_euler(a, "ZYX"), (ang,)),
        "to_euler": (lambda a: quat.to_euler(a, "zxz"), (q_off,)),
        "Quaternion.from_array": (Quaternion.from_array, (q[0],)),
    }


def test_every_public_function_is_covered_by_the_no_mutation_test():
    names = {n for n in quat.__all__ if callable(getattr(quat, n)) and n[0].islower()}
    names -= {"identity"}  # takes no input
    assert names <= set(_public_calls()), names - set(_public_calls())


@pytest.mark.parametrize("name", list(_public_calls()))
def test_inputs_are_never_modified(name):
    f, args = _public_calls()[name]
    copies = [a.copy() for a in args]
    result = f(*args)
    for a, c in zip(args, copies, strict=True):
        np.testing.assert_array_equal(a, c)
    # And the result does not alias an input (writing to it leaves the input alone).
    for r in result if isinstance(result, tuple) else (result,):
        r = np.asarray(r)
        if r.flags.writeable:
            r[...] = 12345.0
    for a, c in zip(args, copies, strict=True):
        np.testing.assert_array_equal(a, c)


def test_unit_input_result_does_not_alias_input():
    # An exactly-unit input takes the no-normalize path: results must still be fresh arrays.
    q = np.array([0.5, 0.5, 0.5, 0.5])
    for f in (quat.conjugate, quat.canonical, quat.normalize, quat.inverse):
        out = f(q)
        assert not np.shares_memory(out, q), f.__name__


# --------------------------------------------------------------------------------------------
# Input errors
# --------------------------------------------------------------------------------------------

ROTATION_FUNCTIONS = {
    "rotate": lambda q: quat.rotate(q, [1.0, 0.0, 0.0]),
    "log": quat.log,
    "to_rotvec": quat.to_rotvec,
    "to_axis_angle": quat.to_axis_angle,
    "to_matrix": quat.to_matrix,
    "to_euler": lambda q: quat.to_euler(q, "ZYX"),
    "angle": lambda q: quat.angle(q, ONE),
    "angle (2nd)": lambda q: quat.angle(ONE, q),
    "delta_body": lambda q: quat.delta_body(q, ONE),
    "delta_world": lambda q: quat.delta_world(ONE, q),
    "slerp": lambda q: quat.slerp(q, ONE, 0.5),
    "slerp (2nd)": lambda q: quat.slerp(ONE, q, 0.5),
}


@pytest.mark.parametrize("name", list(ROTATION_FUNCTIONS))
def test_rotation_functions_reject_zero_quaternion(name):
    with pytest.raises(ValueError, match="unit quaternion, got zero"):
        ROTATION_FUNCTIONS[name](np.zeros(4))


@pytest.mark.parametrize("name", list(ROTATION_FUNCTIONS))
def test_rotation_functions_reject_non_unit_quaternion(name):
    with pytest.raises(ValueError, match=r"unit quaternion .*\|q\| = 1\.00001 .*normalize\(\)"):
        ROTATION_FUNCTIONS[name](np.array([1.00001, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"\|q\| = 0\.5 "):
        ROTATION_FUNCTIONS[name](np.array([0.25, 0.25, 0.25, 0.25]))
    # A hand-typed (0.7071, 0.7071, 0, 0) is 5e-5 off: documented as rejected.
    with pytest.raises(ValueError, match="unit quaternion"):
        ROTATION_FUNCTIONS[name](np.array([0.7071, 0.7071, 0.0, 0.0]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("name", list(ROTATION_FUNCTIONS))
def test_rotation_functions_reject_non_finite(name, bad):
    q = np.array([[1.0, 0, 0, 0], [0.5, 0.5, 0.5, 0.5], [bad, 0, 0, 0]])
    with pytest.raises(ValueError, match=r"expected finite numbers, got .* at index \(2,\)"):
        ROTATION_FUNCTIONS[name](q)


def test_non_unit_error_names_the_index():
    q = np.tile(ONE, (3, 2, 1))
    q[2, 1] *= 2
    with pytest.raises(ValueError, match=r"\|q\| = 2 .* at index \(2, 1\)"):
        quat.log(q)


def test_near_unit_quaternion_is_accepted_and_normalized():
    rng = np.random.default_rng(9)
    q = random_quaternions(rng, 100)
    scale = 1 + rng.uniform(-0.9, 0.9, size=(100, 1)) * quat.UNIT_TOLERANCE
    q_off = q * scale
    v = rng.normal(size=(100, 3))
    np.testing.assert_allclose(quat.rotate(q_off, v), quat.rotate(q, v), atol=1e-14)
    np.testing.assert_allclose(quat.to_matrix(q_off), quat.to_matrix(q), atol=1e-15)
    np.testing.assert_allclose(quat.log(q_off), quat.log(q), atol=1e-15)
    np.testing.assert_allclose(quat.to_euler(q_off, "ZYX"), quat.to_euler(q, "ZYX"), atol=1e-14)
    # slerp's endpoints come out unit even from off-unit inputs.
    np.testing.assert_allclose(quat.norm(quat.slerp(q_off, q_off[::-1], 0.0)), 1.0, atol=1e-15)
    np.testing.assert_allclose(quat.angle(q_off, q), 0.0, atol=1e-7)


@pytest.mark.parametrize("scale", [1 + 3e-6, 1 - 3e-6, 2.0, 1e-3])
def test_beyond_unit_tolerance_is_rejected(scale):
    q = quat.from_axis_angle([1, 2, 3], 0.5) * scale
    with pytest.raises(ValueError, match="call normalize"):
        quat.rotate(q, [1, 0, 0])
    # The algebra takes it, and normalize() makes it a rotation.
    np.testing.assert_allclose(quat.norm(q), scale, rtol=1e-15)
    np.testing.assert_allclose(quat.norm(quat.normalize(q)), 1.0, rtol=1e-15)
    quat.rotate(quat.normalize(q), [1, 0, 0])


ALGEBRA_FUNCTIONS = {
    "multiply": lambda q: quat.multiply(q, ONE),
    "multiply (2nd)": lambda q: quat.multiply(ONE, q),
    "normalize": quat.normalize,
    "inverse": quat.inverse,
    "canonical": quat.canonical,
}


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # inf · 0 before the check
@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("name", list(ALGEBRA_FUNCTIONS))
def test_algebra_rejects_non_finite(name, bad):
    with pytest.raises(ValueError, match="expected finite numbers"):
        ALGEBRA_FUNCTIONS[name](np.array([1.0, bad, 0.0, 0.0]))


def test_zero_quaternion_in_algebra():
    with pytest.raises(ValueError, match="cannot normalize the zero quaternion at index \\(1,\\)"):
        quat.normalize([[1.0, 0, 0, 0], [0.0, 0, 0, 0]])
    with pytest.raises(ValueError, match="zero quaternion has no inverse"):
        quat.inverse(np.zeros(4))
    # The product of anything with zero is zero, legitimately.
    np.testing.assert_array_equal(quat.multiply(np.zeros(4), [1.0, 2, 3, 4]), np.zeros(4))
    assert quat.norm(np.zeros(4)) == 0


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_multiply_overflow_is_an_error():
    with pytest.raises(ValueError, match="overflowed"):
        quat.multiply([1e200, 0, 0, 0], [1e200, 0, 0, 0])


@pytest.mark.parametrize(
    "call, name, expected",
    [
        (lambda a: quat.multiply(a, ONE), "q1", 4),
        (lambda a: quat.multiply(ONE, a), "q2", 4),
        (quat.conjugate, "q", 4),
        (quat.norm, "q", 4),
        (quat.normalize, "q", 4),
        (quat.inverse, "q", 4),
        (quat.canonical, "q", 4),
        (quat.log, "q", 4),
        (quat.to_rotvec, "q", 4),
        (quat.to_matrix, "q", 4),
        (lambda a: quat.to_euler(a, "XYZ"), "q", 4),
        (lambda a: quat.slerp(a, ONE, 0.5), "q1", 4),
        (lambda a: quat.angle(ONE, a), "q2", 4),
        (lambda a: quat.rotate(a, [1, 0, 0]), "q", 4),
        (lambda a: quat.rotate(ONE, a), "v", 3),
        (quat.exp, "tau", 3),
        (quat.from_rotvec, "r", 3),
        (lambda a: quat.from_axis_angle(a, 0.1), "axis", 3),
        (lambda a: quat.from_euler(a, "ZYX"), "angles", 3),
        (lambda a: quat.rodrigues(a, X, 0.1), "v", 3),
    ],
)
@pytest.mark.parametrize("shape", [(3,), (5,), (2, 2), (), (4, 0)])
def test_wrong_shapes_name_the_shape(call, name, expected, shape):
    a = np.ones(shape)
    if shape and shape[-1] == expected:
        return  # (4,) for a quaternion is fine; every listed shape is wrong for one of the groups
    with pytest.raises(
        ValueError,
        match=rf"{name}: expected shape \(\.\.\., {expected}\), got "
        + rf"{__import__('re').escape(str(shape))}",
    ):
        call(a)


def test_from_matrix_wrong_shape():
    with pytest.raises(ValueError, match=r"R: expected shape \(\.\.\., 3, 3\), got \(4, 4\)"):
        quat.from_matrix(np.eye(4))
    with pytest.raises(ValueError, match=r"got \(9,\)"):
        quat.from_matrix(np.ones(9))


def test_zero_axis_is_rejected():
    with pytest.raises(ValueError, match="axis: expected a non-zero vector"):
        quat.from_axis_angle([0, 0, 0], 0.5)
    with pytest.raises(ValueError, match="axis: expected a non-zero vector"):
        quat.from_axis_angle([[1, 0, 0], [0, 0, 0]], 0.5)
    with pytest.raises(ValueError, match="axis: expected a non-zero vector"):
        quat.rodrigues([1, 0, 0], [0, 0, 0], 0.5)


def test_non_finite_angles_and_vectors_rejected():
    with pytest.raises(ValueError, match="angle: expected finite"):
        quat.from_axis_angle(X, np.nan)
    with pytest.raises(ValueError, match="axis: expected finite"):
        quat.from_axis_angle([np.inf, 0, 0], 1.0)
    with pytest.raises(ValueError, match="v: expected finite"):
        quat.rotate(ONE, [np.nan, 0, 0])
    with pytest.raises(ValueError, match="tau: expected finite"):
        quat.exp([np.inf, 0, 0])
    with pytest.raises(ValueError, match="t: expected finite"):
        quat.slerp(ONE, QI, np.nan)
    with pytest.raises(ValueError, match="angles: expected finite"):
        quat.from_euler([0, np.nan, 0], "ZYX")
    with pytest.raises(ValueError, match="R: expected finite"):
        quat.from_matrix(np.full((3, 3), np.nan))


@pytest.mark.parametrize(
    "seq", ["xxy", "XXY", "xyy", "xYz", "Zyx", "zy", "ZY", "xyzx", "", "abc", "ZYZ ", None, 3]
)
def test_bad_euler_sequence_is_rejected_listing_the_valid_form(seq):
    msg = r"seq: expected 3 axes, all from 'xyz' \(extrinsic\) or all from 'XYZ' \(intrinsic\)"
    with pytest.raises(ValueError, match=msg):
        quat.from_euler([0.1, 0.2, 0.3], seq)
    with pytest.raises(ValueError, match=msg):
        quat.to_euler(ONE, seq)


def test_all_24_sequences_are_accepted():
    for seq in EULER_SEQUENCES:
        q = quat.from_euler([0.1, 0.2, 0.3], seq)
        assert_same_rotation(quat.from_euler(quat.to_euler(q, seq), seq), q, atol=1e-12)


@pytest.mark.parametrize(
    "R, what",
    [
        (np.diag([1.0, 1.0, -1.0]), "det R = -1"),  # reflection
        (-np.eye(3), "det R = -1"),  # point reflection
        (2 * np.eye(3), r"max\|RᵀR − I\| = 3"),  # scaled
        (np.eye(3) * (1 + 1e-5), r"max\|RᵀR − I\| = 2e-05"),  # slightly scaled
        (np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]), r"max\|RᵀR − I\| = 0.1"),  # sheared
        (np.zeros((3, 3)), "det R = 0"),
    ],
)
def test_from_matrix_rejects_non_rotations(R, what):
    with pytest.raises(ValueError, match=r"expected a proper rotation matrix .*" + what):
        quat.from_matrix(R)
    batch = np.stack([np.eye(3), np.eye(3), R])
    with pytest.raises(ValueError, match=r"at index \(2,\)"):
        quat.from_matrix(batch)


def test_from_matrix_accepts_rounding_level_deviation():
    R = quat.to_matrix(quat.from_axis_angle([1, 2, 3], 1.0))
    R_noisy = R + 1e-9 * np.random.default_rng(10).normal(size=(3, 3))
    assert_same_rotation(quat.from_matrix(R_noisy), quat.from_axis_angle([1, 2, 3], 1.0), 1e-8)


def test_from_matrix_half_turns_exact():
    for axis in (X, Y, Z, [1, 1, 0], [1, -2, 3]):
        q = axis_angle_quaternion(axis, PI)
        got = quat.from_matrix(_matrix_by_hand(q))
        assert got[0] >= 0
        assert_quat_close(got, q, atol=1e-15)


# --------------------------------------------------------------------------------------------
# Broadcasting and the blocked code paths
# --------------------------------------------------------------------------------------------


def test_broadcast_n4_with_4():
    rng = np.random.default_rng(11)
    q = random_quaternions(rng, 7)
    p = random_quaternions(rng, 1)[0]
    out = quat.multiply(q, p)
    assert out.shape == (7, 4)
    np.testing.assert_allclose(out, hamilton(q, p), atol=1e-15)
    np.testing.assert_allclose(quat.multiply(p, q), hamilton(p, q), atol=1e-15)
    assert quat.angle(q, p).shape == (7,)
    np.testing.assert_allclose(quat.angle(q, p), geodesic_angle(q, p), atol=1e-14)


def test_broadcast_outer_n1_with_m():
    rng = np.random.default_rng(12)
    a = random_quaternions(rng, 5)[:, None, :]
    b = random_quaternions(rng, 6)
    v = rng.normal(size=(6, 3))
    out = quat.multiply(a, b)
    assert out.shape == (5, 6, 4)
    for i in range(5):
        for j in range(6):
            np.testing.assert_allclose(out[i, j], hamilton(a[i, 0], b[j]), atol=1e-15)
    assert quat.rotate(a, v).shape == (5, 6, 3)
    np.testing.assert_allclose(quat.rotate(a, v)[3, 2], quat.rotate(a[3, 0], v[2]), atol=1e-15)
    assert quat.slerp(a, b, 0.3).shape == (5, 6, 4)
    assert quat.angle(a, b).shape == (5, 6)
    assert quat.delta_body(a, b).shape == (5, 6, 3)


def test_broadcast_t():
    q1, q2 = Rz(0.2), Rz(1.0)
    ts = np.linspace(0, 1, 11)
    path = quat.slerp(q1, q2, ts)  # array t, single quaternions: a path
    assert path.shape == (11, 4)
    np.testing.assert_allclose(path, [Rz(0.2 + 0.8 * t) for t in ts], atol=1e-15)
    rng = np.random.default_rng(13)
    a, b = random_quaternions(rng, 9), random_quaternions(rng, 9)
    assert quat.slerp(a, b, 0.5).shape == (9, 4)  # scalar t, arrays
    grid = quat.slerp(a, b, ts[:, None])  # (11, 1) t against (9,) pairs
    assert grid.shape == (11, 9, 4)
    np.testing.assert_allclose(grid[4], quat.slerp(a, b, ts[4]), atol=1e-15)
    # from_axis_angle: one axis, many angles; many axes, one angle.
    assert quat.from_axis_angle(Z, ts).shape == (11, 4)
    np.testing.assert_allclose(quat.from_axis_angle(Z, ts)[3], Rz(ts[3]), atol=1e-16)
    assert quat.from_axis_angle(np.eye(3), 0.5).shape == (3, 4)


def test_identity():
    np.testing.assert_array_equal(quat.identity(), ONE)
    a = quat.identity()
    a[0] = 5
    np.testing.assert_array_equal(quat.identity(), ONE)  # a fresh array each call


@pytest.mark.parametrize("n", [4096, 4097, 3 * 4096 + 5])
def test_blocked_paths_beyond_block_size_and_non_contiguous(n):
    rng = np.random.default_rng(n)
    base = random_quaternions(rng, n)
    # Transposed storage: a (n, 4) view with column-major strides, and a strided row view.
    q = np.ascontiguousarray(base.T).T
    assert not q.flags.c_contiguous
    p_big = random_quaternions(rng, 2 * n)
    p = p_big[::2]
    assert not p.flags.c_contiguous
    v_big = rng.normal(size=(n, 6))
    v = v_big[:, ::2]
    np.testing.assert_allclose(quat.multiply(q, p), hamilton(base, p), atol=1e-15)
    r = quat.rotate(q, v)
    p_v = np.concatenate([np.zeros((n, 1)), v], axis=-1)
    r_ref = hamilton(hamilton(base, p_v), base * [1, -1, -1, -1])[:, 1:]
    np.testing.assert_allclose(r, r_ref, atol=1e-14)
    # to_euler on the blocked path equals its one-at-a-time values at the block seams.
    e = quat.to_euler(q, "ZYX")
    for i in (0, 4095, min(4096, n - 1), n - 1):
        np.testing.assert_allclose(e[i], quat.to_euler(base[i], "ZYX"), rtol=0, atol=2e-15)
        np.testing.assert_allclose(
            quat.multiply(q, p)[i], quat.multiply(base[i], p[i]), rtol=0, atol=1e-15
        )
        np.testing.assert_allclose(r[i], quat.rotate(base[i], v[i]), rtol=0, atol=2e-15)
    assert_same_rotation(quat.from_euler(e, "ZYX"), base, atol=1e-14)
    # Broadcast against a single quaternion on the blocked path (stride-0 rows).
    np.testing.assert_allclose(quat.multiply(q, Rz(0.3)), hamilton(base, Rz(0.3)), atol=1e-15)
    np.testing.assert_allclose(quat.rotate(Rz(0.3), v), quat.rotate(np.tile(Rz(0.3), (n, 1)), v))


def test_empty_batches():
    empty = np.zeros((0, 4))
    assert quat.multiply(empty, ONE).shape == (0, 4)
    assert quat.rotate(empty, X).shape == (0, 3)
    assert quat.to_euler(empty, "ZYX").shape == (0, 3)


# --------------------------------------------------------------------------------------------
# The Quaternion value class
# --------------------------------------------------------------------------------------------


def test_quaternion_product_inverse_rotate():
    q1 = Quaternion.from_axis_angle(X, PI / 2)
    q2 = Quaternion.from_axis_angle(Z, PI / 2)
    v = [0.0, 1.0, 0.0]
    np.testing.assert_allclose((q2 * q1).rotate(v), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose((q1 * q2).rotate(v), [-1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(q2.rotate(q1.rotate(v)), (q2 * q1).rotate(v), atol=1e-15)
    np.testing.assert_allclose(q1.inv().rotate(q1.rotate(v)), v, atol=1e-15)
    p = Quaternion(1.0, 2.0, -3.0, 0.5)  # not unit: inv() is the true inverse
    np.testing.assert_allclose((p.inv() * p).array, ONE, atol=1e-15)
    np.testing.assert_allclose((p * p.inv()).array, ONE, atol=1e-15)
    assert isinstance(q2 * q1, Quaternion)
    np.testing.assert_allclose((2 * p).array, [2, 4, -6, 1])
    np.testing.assert_allclose((p * 2.0).array, [2, 4, -6, 1])
    np.testing.assert_array_equal((-p).array, [-1, -2, 3, -0.5])


def test_quaternion_from_axis_angle_and_accessors():
    q = Quaternion.from_axis_angle([0, 1, 0], PI / 2)
    assert (q.w, q.x, q.y, q.z) == pytest.approx((np.sqrt(0.5), 0, np.sqrt(0.5), 0), abs=2e-16)
    assert isinstance(q.w, float)
    np.testing.assert_allclose(q.rotate([0, 0, 1]), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(q.vector, [0, np.sqrt(0.5), 0], atol=1e-16)
    assert list(q) == pytest.approx([np.sqrt(0.5), 0, np.sqrt(0.5), 0], abs=2e-16)
    np.testing.assert_allclose(np.asarray(q), q.array)
    assert Quaternion() == Quaternion.identity() == Quaternion(1, 0, 0, 0)
    axis, ang = q.to_axis_angle()
    np.testing.assert_allclose(axis, Y, atol=1e-15)
    assert ang == pytest.approx(PI / 2, abs=1e-15)
    np.testing.assert_allclose(q.to_rotvec(), [0, PI / 2, 0], atol=1e-15)
    np.testing.assert_allclose(q.to_euler("ZYX"), [0, PI / 2, 0], atol=1e-7)
    assert Quaternion.from_rotvec([0, PI / 2, 0]).equivalent(q)
    assert Quaternion.from_matrix(q.to_matrix()).equivalent(q)
    assert Quaternion.from_euler([0.3, 0.2, 0.1], "ZYX").equivalent(
        Quaternion.from_axis_angle(Z, 0.3)
        * Quaternion.from_axis_angle(Y, 0.2)
        * Quaternion.from_axis_angle(X, 0.1)
    )
    assert Quaternion.exp([0, PI / 4, 0]).equivalent(q)
    assert (
        Quaternion.identity()
        .slerp(Quaternion.from_axis_angle(Z, 1.0), 0.25)
        .equivalent(Quaternion.from_axis_angle(Z, 0.25))
    )
    assert Quaternion.identity().angle_to(q) == pytest.approx(PI / 2, abs=1e-15)


@pytest.mark.parametrize(
    "q",
    [
        Quaternion(0.5, 0.5, 0.5, 0.5),
        Quaternion(*quat.from_axis_angle([1, 2, 3], 0.7)),
        Quaternion(-0.0, 1e-300, -2.5, 1 / 3),
        Quaternion(),
    ],
)
def test_quaternion_repr_prints_wxyz_and_round_trips(q):
    text = repr(q)
    assert text.startswith("Quaternion(w=")
    assert ", x=" in text and ", y=" in text and ", z=" in text
    back = eval(text, {"Quaternion": Quaternion})
    assert back == q
    np.testing.assert_array_equal(np.signbit(back.array), np.signbit(q.array))


def test_quaternion_repr_order_is_w_first():
    assert repr(Quaternion(1.0, 2.0, 3.0, 4.0)) == "Quaternion(w=1.0, x=2.0, y=3.0, z=4.0)"
    assert str(Quaternion(1.0, -0.5, 0.0, 0.25)) == "(+1.000000, -0.500000, +0.000000, +0.250000)"


def test_quaternion_is_immutable():
    q = Quaternion(0.5, 0.5, 0.5, 0.5)
    for name in ("w", "x", "_q", "new_attribute", "array"):
        with pytest.raises(AttributeError):
            setattr(q, name, 1.0)
    with pytest.raises(ValueError, match="read-only"):
        q.array[0] = 2.0
    with pytest.raises(ValueError, match="read-only"):
        q.vector[0] = 2.0
    copy = np.asarray(q)  # __array__ hands out a copy: writing to it leaves q alone
    copy[0] = 9.0
    assert q.w == 0.5
    # The source array is copied, not shared.
    src = np.array([1.0, 0.0, 0.0, 0.0])
    p = Quaternion.from_array(src)
    src[0] = 7.0
    assert p.w == 1.0
    assert hash(q) == hash(Quaternion(0.5, 0.5, 0.5, 0.5))


def test_quaternion_equality_is_exact_equivalent_respects_double_cover():
    q = Quaternion.from_axis_angle([1, 2, 3], 0.7)
    assert q != -q
    assert q.equivalent(-q)
    assert (-q).equivalent(q)
    assert q.equivalent(q * Quaternion.from_axis_angle(X, 1e-13))
    assert not q.equivalent(q * Quaternion.from_axis_angle(X, 1e-9))
    assert q.equivalent(q * Quaternion.from_axis_angle(X, 1e-9), atol=2e-9)
    assert not q.equivalent(Quaternion.from_axis_angle([1, 2, 3], 0.8))
    assert q.canonical() == (-q).canonical()
    assert q != "not a quaternion"


def test_quaternion_input_errors():
    with pytest.raises(ValueError, match="Quaternion: expected finite"):
        Quaternion(np.nan, 0, 0, 0)
    with pytest.raises(ValueError, match=r"expected shape \(4,\) for one Quaternion, got \(2, 4\)"):
        Quaternion.from_array(np.ones((2, 4)))
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 4\), got \(3,\)"):
        Quaternion.from_array(np.ones(3))
    with pytest.raises(ValueError, match="unit quaternion"):
        Quaternion(2, 0, 0, 0).rotate([1, 0, 0])
    assert Quaternion(2, 0, 0, 0).normalized() == Quaternion()
    assert Quaternion(2, 0, 0, 0).norm() == 2.0
    assert Quaternion(1, 2, 3, 4).conj() == Quaternion(1, -2, -3, -4)
    with pytest.raises(TypeError):
        Quaternion() * "x"


def test_euler_lock_singular_values_helper_is_consistent():
    # Guards the helper the property tests rely on: at the singular value two axes align.
    for seq in EULER_SEQUENCES:
        for b in euler_singular_values(seq):
            q1 = quat.from_euler([0.3, b, 0.0], seq)
            q2 = quat.from_euler([0.0, b, 0.3], seq)
            q3 = quat.from_euler([0.0, b, -0.3], seq)
            # One of ±: the first and third rotations act about the same line.
            assert min(geodesic_angle(q1, q2), geodesic_angle(q1, q3)) < 1e-15, seq
    assert random_unit_vectors(np.random.default_rng(0), 3).shape == (3, 3)


def test_as_rotation_normalizes_within_tolerance_and_refuses_beyond():
    q = np.array([1.0 + 0.5 * quat.UNIT_TOLERANCE, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(quat.as_rotation(q), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    for bad in ([0.0, 0.0, 0.0, 0.0], [1.1, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0]):
        with pytest.raises(ValueError, match=r"^target: "):
            quat.as_rotation(bad, "target")
