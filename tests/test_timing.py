"""The time-law engine (``controller.timing``): the analytic rest-to-rest bound, C² smoothness,
rest at both ends, time dilation, ``at`` against ``sample``, and ``MotionLimits`` validation.

Oracles: the hand-derived time-optimal bang-bang profile for a straight (constant-axis) path under
a velocity limit v and an acceleration limit a (a trapezoid, or a triangle for short moves), and
finite differences of the sampled law. Nothing is compared with the module's own numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.errors import LimitError
from controller.gimbal import Gimbal
from controller.planner import SlerpPath
from controller.timing import (
    SMOOTHING_WINDOW,
    MotionLimits,
    PathGrid,
    TimeLaw,
    sample_path,
    time_law,
)

# Joint limits so high that only the payload limits bind (a pure yaw: only joint 1 moves, at the
# payload's own rate).
_HUGE = 1e6


def payload_only(v: float, a: float) -> MotionLimits:
    return MotionLimits(v, a, (_HUGE,) * 3, (_HUGE,) * 3)


def yaw_law(length: float, v: float, a: float) -> TimeLaw:
    """The law of a pure yaw by ``length`` rad from the zero pose under payload limits only."""
    path = SlerpPath([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0], length)
    return time_law(sample_path(path, Gimbal(), [0.0, 0.0, 0.0]), payload_only(v, a))


def bang_bang_duration(length: float, v: float, a: float) -> float:
    """Time-optimal rest-to-rest time over ``length`` under |u̇| <= v, |ü| <= a (by hand):
    a trapezoid (accelerate to v in v/a, cruise, brake) when length >= v²/a, else a triangle."""
    if length >= v * v / a:
        return length / v + v / a
    return 2.0 * math.sqrt(length / a)


# (length [rad], v [rad/s], a [rad/s²]): triangles, trapezoids, long cruises, quick ramps.
CASES = [
    (0.1, 1.5, 6.0),  # triangle: never reaches v
    (0.5, 1.5, 6.0),  # trapezoid with a short cruise
    (2.0, 1.5, 6.0),
    (3.0, 1.0, 2.0),  # long ramps
    (3.0, 2.0, 50.0),  # quick ramps
    (1.0, 0.5, 100.0),  # ramps much shorter than the smoothing window
    (math.pi, 1.5707963267948966, 6.283185307179586),  # the default config's payload limits
]


# --------------------------------------------------------------------------------------------
# The analytic bound
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("length", "v", "a"), CASES)
def test_time_law_duration_is_at_least_the_bang_bang_bound(length, v, a) -> None:
    law = yaw_law(length, v, a)
    assert law.duration >= bang_bang_duration(length, v, a) * (1 - 1e-9)


@pytest.mark.parametrize(("length", "v", "a"), CASES)
def test_time_law_duration_is_within_the_smoothing_window_of_the_bound(length, v, a) -> None:
    # Smoothing with two boxes of W/2 lengthens a bang-bang profile by W; the phase-plane grid
    # (0.01 rad steps) costs a little more where the ramps are shorter than one grid step.
    # "A few %" on top of W: 3 %.
    law = yaw_law(length, v, a)
    bound = bang_bang_duration(length, v, a)
    assert law.duration <= (bound + SMOOTHING_WINDOW) * 1.03, (law.duration, bound)


@pytest.mark.parametrize(("length", "v", "a"), CASES)
def test_time_law_ends_exactly_at_the_path_length_and_rests(length, v, a) -> None:
    law = yaw_law(length, v, a)
    assert law.length == length
    assert law.at(law.duration) == (length, 0.0, 0.0)
    assert law.at(law.duration + 5.0) == (length, 0.0, 0.0)
    assert law.at(0.0) == (0.0, 0.0, 0.0)
    assert law.at(-1.0) == (0.0, 0.0, 0.0)
    u, ud, udd = law.sample([-1.0, 0.0, law.duration, law.duration + 1.0])
    np.testing.assert_array_equal(u, [0.0, 0.0, length, length])
    np.testing.assert_array_equal(ud, 0.0)
    np.testing.assert_array_equal(udd, 0.0)


@pytest.mark.parametrize(("length", "v", "a"), CASES)
def test_time_law_respects_the_limits_by_finite_differences(length, v, a) -> None:
    # u sampled every 0.1 ms; central differences average the true derivative over the window,
    # so they can only under-estimate a peak: 0.5 % covers the law's own verification being done
    # at its 1 ms table points only (the quintic between them overshoots by ~2e-4).
    law = yaw_law(length, v, a)
    h = 1e-4
    t = np.arange(0.0, law.duration + h, h)
    u = law.sample(t)[0]
    ud = np.diff(u) / h
    udd = np.diff(u, 2) / h**2
    assert ud.max() <= v * 1.005
    assert np.abs(udd).max() <= a * 1.005
    # Never noticeably backwards (the first and last table steps dip by ~1e-7 v, ~1e-11 rad).
    assert ud.min() >= -1e-6 * v
    # ... and it is not lazy: the velocity limit is reached when the move is long enough.
    if length >= v * v / a + v * SMOOTHING_WINDOW:
        assert ud.max() >= 0.99 * v


# --------------------------------------------------------------------------------------------
# C² and rest
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("length", "v", "a"), CASES)
def test_time_law_is_c2_by_finite_differences(length, v, a) -> None:
    law = yaw_law(length, v, a)
    h = 1e-5
    t = np.arange(-10 * h, law.duration + 10 * h, h)
    u, ud, udd = law.sample(t)
    # The reported rates are the derivatives of u (central differences, O(h²) error).
    np.testing.assert_allclose((u[2:] - u[:-2]) / (2 * h), ud[1:-1], atol=1e-6 * v)
    np.testing.assert_allclose((ud[2:] - ud[:-2]) / (2 * h), udd[1:-1], atol=1e-3 * a)
    # Continuity, including the switch from and to rest: over 10 µs no jump in u̇ or ü. A jump in
    # ü would be of the order of a (bang-bang); a bounded jerk J moves it by J·h only (measured
    # J ≈ 6 · 2a/W = 200 a s⁻¹, so J·h ≈ 0.2 % of a): a jump shows up as > 1 % of a.
    assert np.abs(np.diff(ud)).max() <= a * h * 1.01
    assert np.abs(np.diff(udd)).max() <= 0.01 * a


@pytest.mark.parametrize(("length", "v", "a"), CASES)
def test_time_law_starts_and_ends_with_zero_velocity_and_acceleration(length, v, a) -> None:
    law = yaw_law(length, v, a)
    for t in (1e-6, law.duration - 1e-6):
        _, ud, udd = law.at(t)
        assert abs(ud) <= 1e-6 * v
        assert abs(udd) <= 1e-3 * a
    # The table itself starts and ends at rest.
    assert law.ud[0] == law.ud[-1] == 0.0
    assert law.udd[0] == law.udd[-1] == 0.0


@pytest.mark.parametrize(("length", "v", "a"), CASES[1:4])
def test_sampled_jerk_is_bounded_by_about_2a_over_w(length, v, a) -> None:
    law = yaw_law(length, v, a)
    h = 1e-6
    udd = law.sample(np.arange(0.0, law.duration, h))[2]
    jerk = np.abs(np.diff(udd)).max() / h
    assert jerk <= 2 * (2 * a / SMOOTHING_WINDOW), jerk  # "about": a factor 2 allowed


# --------------------------------------------------------------------------------------------
# Dilation, at vs sample
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("factor", [1.0, 1.5, 2.0, 3.7])
def test_dilated_scales_duration_velocity_and_acceleration(factor: float) -> None:
    law = yaw_law(1.2, 1.5, 6.0)
    slow = law.dilated(factor)
    assert slow.duration == pytest.approx(law.duration * factor, rel=1e-12)
    assert slow.length == law.length
    t = np.linspace(0.0, law.duration, 777)
    u0, ud0, udd0 = law.sample(t)
    u1, ud1, udd1 = slow.sample(t * factor)
    np.testing.assert_allclose(u1, u0, atol=1e-12)
    np.testing.assert_allclose(ud1, ud0 / factor, atol=1e-12)
    np.testing.assert_allclose(udd1, udd0 / factor**2, atol=1e-10)
    # The original is untouched (frozen, read-only tables).
    assert law.sample(t)[1] is not ud1
    with pytest.raises(ValueError):
        law.ud[1] = 0.0


def test_at_equals_sample() -> None:
    law = yaw_law(2.0, 1.5, 6.0)
    rng = np.random.default_rng(7)
    t = np.concatenate(
        [
            rng.uniform(-0.2, law.duration + 0.2, 500),
            np.arange(0.0, law.duration, law.step)[:200],  # exactly on table points
            [0.0, law.duration, law.duration - 1e-12, 1e-12],
        ]
    )
    u, ud, udd = law.sample(t)
    for k, tk in enumerate(t.tolist()):
        got = law.at(tk)
        assert all(isinstance(x, float) for x in got)
        np.testing.assert_allclose(got, (u[k], ud[k], udd[k]), rtol=1e-12, atol=1e-12)


def test_dilated_at_equals_sample() -> None:
    law = yaw_law(0.7, 1.0, 3.0).dilated(2.5)
    t = np.linspace(-0.1, law.duration + 0.1, 301)
    u, ud, udd = law.sample(t)
    for k, tk in enumerate(t.tolist()):
        np.testing.assert_allclose(law.at(tk), (u[k], ud[k], udd[k]), rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Joint limits in the time law, lock slow-down, unbounded rates
# --------------------------------------------------------------------------------------------


def test_joint_velocity_limit_binds_when_lower_than_payload() -> None:
    # A pure yaw: joint 1 turns at exactly the payload's rate, so the joint limit is the bound.
    path = SlerpPath([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 2.0)
    lim = MotionLimits(3.0, 6.0, (1.0, _HUGE, _HUGE), (_HUGE,) * 3)
    law = time_law(sample_path(path, Gimbal(), [0.0, 0.0, 0.0]), lim)
    bound = bang_bang_duration(2.0, 1.0, 6.0)
    assert bound <= law.duration <= (bound + SMOOTHING_WINDOW) * 1.03


def test_time_law_raises_limit_error_for_unbounded_joint_rates() -> None:
    # A hand-made grid whose middle sample needs an infinite joint rate (the lost direction at
    # gimbal lock): no speed can follow it.
    n = 64
    u = np.linspace(0.0, 0.5, n)
    w = np.tile([1.0, 0.0, 0.0], (n, 1))
    theta = np.zeros((n, 3))
    dtheta = np.tile([0.0, 1.0, 0.0], (n, 1))
    dtheta[n // 2] = [np.inf, 0.0, np.inf]
    grid = PathGrid(
        u,
        np.tile([1.0, 0, 0, 0], (n, 1)),
        w,
        np.zeros((n, 3)),
        theta,
        dtheta,
        np.zeros((n, 3)),
        np.abs(np.cos(theta[:, 1])),
    )
    with pytest.raises(LimitError, match="gimbal lock"):
        time_law(grid, payload_only(1.0, 1.0))


# --------------------------------------------------------------------------------------------
# MotionLimits
# --------------------------------------------------------------------------------------------

GOOD = {
    "max_angular_velocity": 1.0,
    "max_angular_acceleration": 2.0,
    "joint_velocity": (1.0, 1.0, 1.0),
    "joint_acceleration": (3.0, 3.0, 3.0),
}


def test_motion_limits_accepts_positive_values() -> None:
    lim = MotionLimits(**GOOD)
    assert lim.joint_names == ("outer", "middle", "inner")


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf, "1", None])
@pytest.mark.parametrize("field", ["max_angular_velocity", "max_angular_acceleration"])
def test_motion_limits_rejects_bad_payload_limits(field: str, bad) -> None:
    with pytest.raises(ValueError, match=f"limits: {field}: expected a finite number > 0"):
        MotionLimits(**{**GOOD, field: bad})


@pytest.mark.parametrize("bad", [0.0, -2.0, math.nan, math.inf])
@pytest.mark.parametrize("field", ["joint_velocity", "joint_acceleration"])
@pytest.mark.parametrize("index", [0, 1, 2])
def test_motion_limits_rejects_bad_joint_limits(field: str, index: int, bad) -> None:
    values = [1.0, 1.0, 1.0]
    values[index] = bad
    with pytest.raises(ValueError, match=rf"limits: {field}\[{index}\]: expected a finite"):
        MotionLimits(**{**GOOD, field: tuple(values)})


@pytest.mark.parametrize("field", ["joint_velocity", "joint_acceleration"])
def test_motion_limits_rejects_wrong_joint_count(field: str) -> None:
    with pytest.raises(ValueError, match="three joint"):
        MotionLimits(**{**GOOD, field: (1.0, 1.0)})


def test_usage_of_a_motion_slowed_by_a_tiny_factor_overflows_to_inf_not_zero_division():
    from controller.timing import Usage

    usage = Usage(0.5, 0.5, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)).slowed(1e-300)
    assert math.isclose(usage.angular_velocity, 5e299)
    assert usage.angular_acceleration == math.inf
    assert usage.joint_acceleration == (math.inf,) * 3
    with pytest.raises(ValueError, match="factor: expected > 0"):
        usage.slowed(0.0)
