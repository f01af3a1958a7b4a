"""Tours to trajectories: geodesic (or smooth) paths on SO(3) with limit-respecting time laws.

Usage::

    from controller.planner import plan
    traj = plan(tour, limits, gimbal, start_joints=present)   # validates everything first
    s = traj.at(t)            # one control tick, plain floats: s.q, s.omega, s.joints, ...
    arr = traj.sample(ts)     # arrays for plots and tests

Each ``slerp`` move is q(u) = exp(u â/2) q_a for u in [0, L]: the geodesic from q_a to the
waypoint, about the fixed world axis â of the world delta (``quaternion.delta_world``), turning
by L [rad] — the shorter way unless the waypoint says ``shortest = false``. Its time law u(t) is
the fastest smooth one (C², at rest at both ends) under the payload's and every servo's velocity
and acceleration limits, with the joint rates taken from the IK along the path
(``controller.timing``): near gimbal lock it slows down. In ``smooth`` mode the waypoints between
two holds are joined by one C² spline (``controller.so3_spline``) traversed without stopping.

Each turn is the one the tour wrote (from the previous target, with the sign it was written
with, to this one: its axis, angle and, with ``shortest = false``, its direction), started where
the plan already is: the planned quaternion is continuous on S³ across waypoints, never jumping
from q to −q where the tour wrote the next target with the other sign.

Everything is planned (and so validated: reachability, limits, durations) before the
trajectory is returned; the control loop only samples it.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controller import quaternion as quat
from controller import scalar
from controller.errors import LimitError, UnreachableError
from controller.gimbal import Gimbal
from controller.timing import (
    MotionLimits,
    PathGrid,
    TimeLaw,
    Usage,
    sample_path,
    time_law,
    usage_of,
)
from controller.tour import Tour, TourLimits

Array = NDArray[np.float64]
Quat = tuple[float, float, float, float]
Joints = tuple[float, float, float]

__all__ = [
    "JointPath",
    "MotionLimits",
    "Sample",
    "Segment",
    "SlerpPath",
    "Tick",
    "Trajectory",
    "joint_grid",
    "plan",
]

# Moves shorter than this [rad] are no motion (a waypoint given as −q of the previous one, or
# the same pose written again with fewer digits): far below a servo tick (1.5e-3 rad).
_NO_MOTION = 1e-6


class SlerpPath:
    """The geodesic q(u) = exp(u â/2) q_a, u in [0, length]: constant rate â (world frame)."""

    def __init__(self, start: ArrayLike, axis: ArrayLike, length: float) -> None:
        self.start = quat.normalize(start)
        self.axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
        self.length = float(length)
        self._start_t: Quat = tuple(self.start.tolist())  # type: ignore[assignment]
        self._axis_t = tuple(self.axis.tolist())

    @classmethod
    def between(cls, q_a: ArrayLike, q_b: ArrayLike, shortest: bool = True) -> SlerpPath:
        """The slerp from q_a to q_b (``quaternion.slerp`` with the same ``shortest``)."""
        v = quat.delta_world(q_a, q_b, shortest=shortest)
        length = float(np.linalg.norm(v))
        axis = v / length if length > 0 else np.array([0.0, 0.0, 1.0])
        return cls(q_a, axis, length)

    def orientation(self, u: ArrayLike) -> Array:
        uu = np.asarray(u, dtype=np.float64)
        return quat.multiply(quat.exp(0.5 * uu[..., None] * self.axis), self.start)

    def orientation_one(self, u: float) -> Quat:
        s = math.sin(0.5 * u)
        ax, ay, az = self._axis_t
        return scalar.mul((math.cos(0.5 * u), ax * s, ay * s, az * s), self._start_t)

    def rate(self, u: ArrayLike) -> Array:
        uu = np.asarray(u, dtype=np.float64)
        return np.broadcast_to(self.axis, (*uu.shape, 3)).copy()

    def rate_one(self, u: float) -> tuple[float, float, float]:
        return self._axis_t  # type: ignore[return-value]

    def rate_derivative(self, u: ArrayLike) -> Array:
        return np.zeros((*np.shape(u), 3))


class JointPath:
    """A joint-space move θ(u) = θ_a + u d, u in [0, length], d the unit direction of θ_b − θ_a:
    every joint turns in proportion (the shortest line in joint space), and the orientation is
    whatever the gimbal makes of it, q(u) = FK(θ(u)). It passes gimbal lock and reaches poses
    whose SLERP geodesic leaves a joint's range; the joints never leave theirs (a line between
    two points of a box stays in it)."""

    def __init__(self, start: ArrayLike, end: ArrayLike, gimbal: Gimbal) -> None:
        self.start_joints = np.asarray(start, dtype=np.float64)
        self.end_joints = np.asarray(end, dtype=np.float64)
        delta = self.end_joints - self.start_joints
        self.length = float(np.linalg.norm(delta))
        self.direction = delta / self.length if self.length > 0 else np.zeros(3)
        self.gimbal = gimbal
        self._start_t = tuple(self.start_joints.tolist())
        self._direction_t = tuple(self.direction.tolist())

    def joints(self, u: ArrayLike) -> Array:
        uu = np.asarray(u, dtype=np.float64)
        return self.start_joints + uu[..., None] * self.direction

    def joints_one(self, u: float) -> Joints:
        (a, b, c), (da, db, dc) = self._start_t, self._direction_t
        return (a + u * da, b + u * db, c + u * dc)

    def orientation(self, u: ArrayLike) -> Array:
        return self.gimbal.forward(self.joints(u))

    def orientation_one(self, u: float) -> Quat:
        return self.gimbal.forward_one(self.joints_one(u))

    def rate(self, u: ArrayLike) -> Array:
        """World angular velocity per unit u: J(θ(u)) d."""
        return self.gimbal.jacobian(self.joints(u)) @ self.direction

    def rate_one(self, u: float) -> tuple[float, float, float]:
        x, y, z = (float(v) for v in self.rate(u))
        return (x, y, z)

    def rate_derivative(self, u: ArrayLike) -> Array:
        """d/du of :meth:`rate`, by a central difference (J is smooth in θ)."""
        h = 1e-6
        uu = np.asarray(u, dtype=np.float64)
        return (self.rate(uu + h) - self.rate(uu - h)) / (2 * h)


def joint_grid(path: JointPath, gimbal: Gimbal, resolution: float = 0.01) -> PathGrid:
    """:class:`PathGrid` of a joint-space move: its joints exactly (no IK), for the time law."""
    n = int(min(max(64, math.ceil(path.length / resolution) + 1), 20_000))
    u = np.linspace(0.0, path.length, n)
    theta = path.joints(u)
    dtheta = np.broadcast_to(path.direction, theta.shape).copy()
    measure = np.asarray(gimbal.singularity_measure(theta), dtype=np.float64)
    return PathGrid(
        u,
        gimbal.forward(theta),
        path.rate(u),
        path.rate_derivative(u),
        theta,
        dtheta,
        np.zeros_like(theta),
        measure,
    )


@dataclass(frozen=True)
class Segment:
    """One piece of a trajectory: a move along a path, or a hold at a waypoint.

    Times [s] from the trajectory's start; ``waypoints`` are the 1-based tour indices the move
    ends at (several for a smooth run) or the one held.
    """

    kind: str  # "move" | "hold"
    t0: float
    t1: float
    waypoints: tuple[int, ...]
    name: str | None
    q_end: Quat
    joints_end: Joints
    path: Any = None
    law: TimeLaw | None = None
    grid: PathGrid | None = None
    usage: Usage | None = None
    hold_singularity: float = 1.0  # the measure at a hold's pose (moves take it from the grid)

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    @property
    def min_singularity(self) -> float:
        """Closest approach to gimbal lock (1 far, 0 locked), from the planned joints."""
        if self.grid is None:
            return self.hold_singularity
        return self.grid.min_singularity

    @property
    def peak_joint_speed(self) -> Array:
        """Peak |θ̇| per joint [rad/s] along the move (0 for a hold)."""
        if self.law is None or self.grid is None:
            return np.zeros(3)
        d1 = np.stack(
            [np.interp(self.law.u, self.grid.u, self.grid.dtheta[:, j]) for j in range(3)]
        )
        return np.abs(d1 * self.law.ud).max(axis=1)


class Tick(NamedTuple):
    """The plan at one instant, on plain floats (the control loop's sample). A NamedTuple:
    immutable, and built in a fraction of a frozen dataclass's time on the hot path."""

    q: Quat
    omega: tuple[float, float, float]  # world frame [rad/s]
    joints: Joints  # [rad]
    joint_velocity: Joints  # [rad/s]
    segment: int


@dataclass(frozen=True)
class Sample:
    """The plan at many instants: q (N, 4), omega (N, 3), joints (N, 3), joint_velocity (N, 3)."""

    t: Array
    q: Array
    omega: Array
    joints: Array
    joint_velocity: Array


class Trajectory:
    """A planned tour: ``duration`` [s], ``segments``, and sampling by time.

    Before 0 and after ``duration`` the plan rests at its first and last pose.
    """

    def __init__(
        self,
        segments: Sequence[Segment],
        gimbal: Gimbal,
        limits: MotionLimits,
        start_q: Quat,
        start_joints: Joints,
    ) -> None:
        if not segments:
            segments = [Segment("hold", 0.0, 0.0, (), None, start_q, start_joints)]
        self.segments: tuple[Segment, ...] = tuple(segments)
        self.gimbal = gimbal
        self.limits = limits
        self.duration = self.segments[-1].t1
        self.start_q = start_q
        self.start_joints = start_joints
        self._starts = [s.t0 for s in self.segments]
        # Per move: grid as lists for the tick's interpolation of the reference joints.
        self._grids = [
            None
            if s.grid is None
            else (float(s.grid.u[1] - s.grid.u[0]), s.grid.theta.tolist(), s.grid.dtheta.tolist())
            for s in self.segments
        ]

    def _segment_index(self, t: float) -> int:
        return max(0, bisect.bisect_right(self._starts, t) - 1)

    def at(self, t: float) -> Tick:
        """The plan at time t [s]: orientation, angular velocity, joints, joint rates."""
        i = self._segment_index(t)
        seg = self.segments[i]
        if seg.kind == "hold" or seg.law is None:
            if t < seg.t0:  # before the first move
                return Tick(self.start_q, (0.0, 0.0, 0.0), self.start_joints, (0.0, 0.0, 0.0), i)
            return Tick(seg.q_end, (0.0, 0.0, 0.0), seg.joints_end, (0.0, 0.0, 0.0), i)
        u, ud, _ = seg.law.at(t - seg.t0)
        path = seg.path
        if isinstance(path, JointPath):  # the joints are the plan; the orientation follows
            joints = path.joints_one(u)
            q, w = path.orientation_one(u), path.rate_one(u)
            d = path._direction_t
            omega = (w[0] * ud, w[1] * ud, w[2] * ud)
            return Tick(q, omega, joints, (d[0] * ud, d[1] * ud, d[2] * ud), i)
        if hasattr(path, "orientation_one"):
            q = path.orientation_one(u)
            w = path.rate_one(u)
        else:
            q = tuple(path.orientation(u).tolist())
            w = tuple(path.rate(u).tolist())
        step, theta, dtheta = self._grids[i]  # type: ignore[misc]
        near, rate = _interp_row(theta, dtheta, u / step)
        joints = self.gimbal.inverse_one(q, near)
        omega = (w[0] * ud, w[1] * ud, w[2] * ud)
        return Tick(q, omega, joints, (rate[0] * ud, rate[1] * ud, rate[2] * ud), i)

    def sample(self, t: ArrayLike) -> Sample:
        """The plan at an array of times [s], vectorised per segment."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = tt.shape[0]
        q = np.empty((n, 4))
        omega = np.zeros((n, 3))
        joints = np.empty((n, 3))
        rates = np.zeros((n, 3))
        index = np.searchsorted(np.asarray(self._starts), tt, side="right") - 1
        before = index < 0
        q[before], joints[before] = self.start_q, self.start_joints
        for i, seg in enumerate(self.segments):
            mask = index == i
            if not mask.any():
                continue
            if seg.kind == "hold" or seg.law is None or seg.grid is None:
                q[mask], joints[mask] = seg.q_end, seg.joints_end
                continue
            u, ud, _ = seg.law.sample(tt[mask] - seg.t0)
            qs = seg.path.orientation(u)
            w = seg.path.rate(u)
            if isinstance(seg.path, JointPath):
                q[mask], omega[mask] = qs, w * ud[:, None]
                joints[mask] = seg.path.joints(u)
                rates[mask] = seg.path.direction * ud[:, None]
                continue
            near = np.stack([np.interp(u, seg.grid.u, seg.grid.theta[:, j]) for j in range(3)], 1)
            d1 = np.stack([np.interp(u, seg.grid.u, seg.grid.dtheta[:, j]) for j in range(3)], 1)
            q[mask] = qs
            omega[mask] = w * ud[:, None]
            joints[mask] = self.gimbal.inverse(qs, near=near)
            rates[mask] = d1 * ud[:, None]
        return Sample(tt, q, omega, joints, rates)


def _interp_row(theta: list, dtheta: list, x: float) -> tuple[Joints, Joints]:
    k = min(max(int(x), 0), len(theta) - 2)
    f = x - k
    a, b = theta[k], theta[k + 1]
    da, db = dtheta[k], dtheta[k + 1]
    g = 1.0 - f
    return (
        (g * a[0] + f * b[0], g * a[1] + f * b[1], g * a[2] + f * b[2]),
        (g * da[0] + f * db[0], g * da[1] + f * db[1], g * da[2] + f * db[2]),
    )


def _given(override: float | None, default: float) -> float:
    # Not `override or default`: an override of 0.0 (or a denormal) is a value, not "absent".
    return default if override is None else override


def effective_limits(limits: MotionLimits, tour_limits: TourLimits) -> MotionLimits:
    """The config's limits with a tour's overrides: payload limits replaced, joint limits capped
    (a tour may slow the servos down, never push them past their own limits)."""

    def cap(values: tuple[float, float, float], override: float | None) -> tuple[float, ...]:
        return values if override is None else tuple(min(v, override) for v in values)

    return replace(
        limits,
        max_angular_velocity=_given(tour_limits.max_angular_velocity, limits.max_angular_velocity),
        max_angular_acceleration=_given(
            tour_limits.max_angular_acceleration, limits.max_angular_acceleration
        ),
        joint_velocity=cap(limits.joint_velocity, tour_limits.max_joint_velocity),
        joint_acceleration=cap(limits.joint_acceleration, tour_limits.max_joint_acceleration),
    )


def plan(
    tour: Tour,
    limits: MotionLimits,
    gimbal: Gimbal,
    start_joints: ArrayLike | None = None,
) -> Trajectory:
    """Plan ``tour`` from the gimbal's present joints (default: the IK of ``tour.start``).

    Raises ``UnreachableError`` (a waypoint or a point of a move outside the joint limits) or
    ``LimitError`` (a ``duration`` too short, a path that cannot be followed), naming the tour
    file and waypoint, before anything moves.
    """
    limits = effective_limits(limits, tour.limits)
    if start_joints is None:
        theta = gimbal.inverse(tour.start)
    else:
        theta = np.asarray(start_joints, dtype=np.float64)
        if theta.shape != (3,) or not np.isfinite(theta).all():
            raise ValueError(f"start_joints: expected 3 finite angles [rad], got {theta.tolist()}")
    start_q: Quat = tuple(gimbal.forward(theta).tolist())  # type: ignore[assignment]
    start_joints_t: Joints = tuple(theta.tolist())  # type: ignore[assignment]
    if tour.interpolation == "smooth":
        segments = _plan_smooth(tour, limits, gimbal, start_q, theta)
    else:
        segments = _plan_slerp(tour, limits, gimbal, start_q, theta)
    return Trajectory(segments, gimbal, limits, start_q, start_joints_t)


def _where(tour: Tour, index: int, name: str | None) -> str:
    label = f" ({name})" if name else ""
    return f"{tour.source}: waypoint {index}{label}"


def _sampled(path: Any, gimbal: Gimbal, near: Array, where: str) -> PathGrid:
    try:
        return sample_path(path, gimbal, near)
    except (UnreachableError, LimitError) as err:
        raise type(err)(f"{where}: {err}") from None


def _timed(grid: PathGrid, limits: MotionLimits, where: str) -> TimeLaw:
    try:
        return time_law(grid, limits)
    except (UnreachableError, LimitError) as err:
        raise type(err)(f"{where}: {err}") from None


def _move(
    path: Any, gimbal: Gimbal, limits: MotionLimits, near: Array, where: str
) -> tuple[PathGrid, TimeLaw]:
    grid = _sampled(path, gimbal, near, where)
    return grid, _timed(grid, limits, where)


def _from(path: SlerpPath, q_at: Quat) -> SlerpPath:
    """``path``'s turn (its world axis and angle) started from ``q_at``, the same orientation
    as its start (±): the plan's quaternion then stays continuous on S³ from one waypoint to
    the next, whatever sign the tour wrote each target with."""
    return SlerpPath(q_at, path.axis, path.length)


def _choose_half_turn(
    path: SlerpPath, q_prev: Quat, wp: Any, gimbal: Gimbal, near: Array, where: str, q_at: Quat
) -> tuple[SlerpPath, PathGrid]:
    """A move of exactly 180° is as short either way round: take the one the joints can
    follow, and of two, the one that ends nearer the zero pose (so repeated half turns do not
    wind a joint up to its limit). Both turns are the written ones (from ``q_prev`` to ±q as
    the tour gave them) started from ``q_at``, where the plan is."""
    if not (wp.shortest and abs(path.length - math.pi) < 1e-9):
        return _from(path, q_at), _sampled(_from(path, q_at), gimbal, near, where)
    path = _from(path, q_at)
    other = _from(SlerpPath.between(q_prev, tuple(-c for c in wp.q), shortest=False), q_at)
    options = []
    error: Exception | None = None
    for candidate in (path, other):
        try:
            options.append((candidate, _sampled(candidate, gimbal, near, where)))
        except UnreachableError as err:
            error = err
    if not options:
        raise error  # type: ignore[misc]
    # Round so that an exact tie (from rest: ±180° end equally far from zero) is not decided by
    # rounding noise: then the path as written (towards q, not −q) wins.
    return min(options, key=lambda option: round(float(np.abs(option[1].theta[-1]).sum()), 9))


def _with_duration(
    law: TimeLaw, grid: PathGrid, limits: MotionLimits, duration: float | None, where: str
) -> TimeLaw:
    """Stretch the fastest law to a requested duration, or explain why it cannot be that short."""
    if duration is None:
        return law
    if duration >= law.duration * (1 - 1e-9):
        return law.dilated(duration / law.duration)
    usage = law.usage or usage_of(law, grid, limits)
    fraction, phrase = usage.slowed(duration / law.duration).worst(limits)
    raise LimitError(
        f"{where}: key 'duration': {duration:g} s is too short: the move would need "
        f"{fraction:.2f}x {phrase}; the shortest feasible duration is "
        f"{math.ceil(law.duration * 1000) / 1000:.3f} s"
    )


def _plan_slerp(
    tour: Tour, limits: MotionLimits, gimbal: Gimbal, start_q: Quat, theta: Array
) -> list[Segment]:
    segments: list[Segment] = []
    t = 0.0
    # Each turn is the one written, from the previous target as written (q_prev) to this one:
    # its axis and angle, and so its direction with shortest = false, are the tour's. It starts
    # where the plan is (q_at: the last move's end, ± the target written before it), so the
    # planned quaternion is continuous on S³ across waypoints.
    q_prev: Quat = start_q
    q_at: Quat = start_q
    for wp in tour.waypoints:
        where = _where(tour, wp.index, wp.name)
        if wp.joints is not None:
            q_prev, theta, t = _joint_move(segments, t, wp, limits, gimbal, theta, where)
            q_at = q_prev
            continue
        assert wp.q is not None  # an orientation waypoint
        # Where the plan is, as the sign the tour wrote the previous target with: the turn from
        # there to this target is the written one, and it ends exactly on the target's pose
        # (also after a "no motion" waypoint, which leaves the plan a hair from what it wrote).
        q_from = (
            q_at
            if sum(a * b for a, b in zip(q_at, q_prev, strict=True)) >= 0
            else (tuple(-c for c in q_at))
        )
        path = SlerpPath.between(q_from, wp.q, wp.shortest)
        if path.length > _NO_MOTION:
            try:
                path, grid = _choose_half_turn(path, q_from, wp, gimbal, theta, where, q_at)
            except UnreachableError as err:
                raise UnreachableError(f"{err}{_joint_space_hint(wp.q, gimbal, theta)}") from None
            law = _timed(grid, limits, where)
            law = _with_duration(law, grid, limits, wp.duration, where)
            theta = grid.theta[-1]
            q_end: Quat = tuple(grid.q[-1].tolist())  # type: ignore[assignment]
            q_at = q_end
            segments.append(_move_segment(t, wp, q_end, theta, path, law, grid, limits))
            t += law.duration
        elif wp.duration:
            # No motion, but the tour asked for time: wait it out at the pose.
            segments.append(_hold(t, wp.duration, wp.index, wp.name, q_at, theta, gimbal))
            t += wp.duration
        q_prev = wp.q
        if wp.hold > 0:
            segments.append(_hold(t, wp.hold, wp.index, wp.name, q_at, theta, gimbal))
            t += wp.hold
    return segments


def _move_segment(
    t: float,
    wp: Any,
    q_end: Quat,
    joints_end: Array,
    path: Any,
    law: TimeLaw,
    grid: PathGrid,
    limits: MotionLimits,
) -> Segment:
    """The move into waypoint ``wp`` starting at ``t``, along ``path`` timed by ``law``."""
    return Segment(
        "move",
        t,
        t + law.duration,
        (wp.index,),
        wp.name,
        q_end,
        tuple(joints_end.tolist()),  # type: ignore[arg-type]
        path,
        law,
        grid,
        law.usage or usage_of(law, grid, limits),
    )


def _joint_space_hint(q: Quat, gimbal: Gimbal, near: Array) -> str:
    """The joint-space move that reaches ``q`` when its SLERP cannot, as a tour line."""
    try:
        joints = gimbal.inverse(q, near=near)
    except (UnreachableError, ValueError):
        return ""
    deg = ", ".join(f"{math.degrees(a):.1f}".replace("-0.0", "0.0") for a in joints)
    return f"; or move there joint by joint: joints_deg = [{deg}]"


def _joint_move(
    segments: list[Segment],
    t: float,
    wp: Any,
    limits: MotionLimits,
    gimbal: Gimbal,
    theta: Array,
    where: str,
) -> tuple[Quat, Array, float]:
    """Append waypoint ``wp``'s joint-space move (and hold) to ``segments`` from ``theta`` at
    time ``t``; returns (orientation, joints, time) at its end."""
    target = np.asarray(wp.joints, dtype=np.float64)
    names = ("outer", "middle", "inner")
    for j, ((lo, hi), a) in enumerate(zip(gimbal.limits, target, strict=True)):
        if not lo <= a <= hi:
            raise UnreachableError(
                f"{where}: key 'joints_deg': joint {j + 1} ({names[j]}) at "
                f"{math.degrees(a):.1f}° is outside its range [{math.degrees(lo):.4g}°, "
                f"{math.degrees(hi):.4g}°]"
            )
    q_end: Quat = tuple(gimbal.forward(target).tolist())  # type: ignore[assignment]
    path = JointPath(theta, target, gimbal)
    if path.length > _NO_MOTION:
        grid = joint_grid(path, gimbal)
        law = _with_duration(_timed(grid, limits, where), grid, limits, wp.duration, where)
        segments.append(_move_segment(t, wp, q_end, target, path, law, grid, limits))
        t += law.duration
    elif wp.duration:
        segments.append(_hold(t, wp.duration, wp.index, wp.name, q_end, target, gimbal))
        t += wp.duration
    if wp.hold > 0:
        segments.append(_hold(t, wp.hold, wp.index, wp.name, q_end, target, gimbal))
        t += wp.hold
    return q_end, target, t


def _end_q(segments: list[Segment], fallback: Quat) -> Quat:
    return segments[-1].q_end if segments else fallback


def _hold(
    t: float, duration: float, index: int, name: str | None, q: Quat, theta: Array, gimbal: Gimbal
) -> Segment:
    measure = float(gimbal.singularity_measure(theta))
    return Segment(
        "hold",
        t,
        t + duration,
        (index,),
        name,
        q,
        tuple(theta.tolist()),  # type: ignore[arg-type]
        hold_singularity=measure,
    )


def _plan_smooth(
    tour: Tour, limits: MotionLimits, gimbal: Gimbal, start_q: Quat, theta: Array
) -> list[Segment]:
    from controller.so3_spline import SO3Spline

    for wp in tour.waypoints:
        if wp.duration is not None:
            raise LimitError(
                f"{_where(tour, wp.index, wp.name)}: key 'duration': not used with "
                'interpolation = "smooth", where one time law spans the waypoints between '
                'holds; lower the tour\'s [limits] to slow it down, or use "slerp"'
            )
    segments: list[Segment] = []
    t = 0.0
    run_q: list[Quat] = [start_q]
    run_wp: list[Any] = []
    for n, wp in enumerate(tour.waypoints):
        run_q.append(wp.q)
        run_wp.append(wp)
        last = n == len(tour.waypoints) - 1
        if wp.hold > 0 or last:
            where = _where(tour, run_wp[0].index, run_wp[0].name)
            if len(run_wp) > 1:
                where += f" to {run_wp[-1].index}"
            q_run, shortest = _drop_repeats(run_q, [w.shortest for w in run_wp])
            if len(q_run) >= 2:
                path: Any = (
                    SlerpPath.between(q_run[0], q_run[1], shortest[0])
                    if len(q_run) == 2
                    else SO3Spline(np.asarray(q_run), shortest=shortest)
                )
                grid, law = _move(path, gimbal, limits, theta, where)
                theta = grid.theta[-1]
                segments.append(
                    Segment(
                        "move",
                        t,
                        t + law.duration,
                        tuple(w.index for w in run_wp),
                        wp.name,
                        tuple(grid.q[-1].tolist()),
                        tuple(theta.tolist()),
                        path,
                        law,
                        grid,  # type: ignore[arg-type]
                        law.usage or usage_of(law, grid, limits),
                    )
                )
                t += law.duration
            if wp.hold > 0:
                segments.append(
                    _hold(t, wp.hold, wp.index, wp.name, _end_q(segments, wp.q), theta, gimbal)
                )
                t += wp.hold
            run_q, run_wp = [wp.q], []
    return segments


def _drop_repeats(qs: list[Quat], shortest: list[bool]) -> tuple[list[Quat], list[bool]]:
    """Remove waypoints equal (as rotations) to the one before: a spline cannot pass twice."""
    keep_q, keep_s = [qs[0]], []
    for q, s in zip(qs[1:], shortest, strict=True):
        if float(quat.angle(keep_q[-1], q)) > _NO_MOTION or not s:
            keep_q.append(q)
            keep_s.append(s)
    return keep_q, keep_s
