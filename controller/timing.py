"""Time laws along geometric paths on SO(3), under payload and servo limits.

Usage::

    grid = sample_path(path, gimbal, near=theta0)    # the path and the IK along it
    law = time_law(grid, limits)                      # rest to rest, as fast as allowed
    u, ud, udd = law.at(t)                            # path parameter and its rates
    slower = law.dilated(2.0)                            # the same motion, twice as long

A *path* is geometry only: ``orientation(u)`` for u in [0, length] with its rate ``rate(u)``
(the payload's angular velocity per unit u, world frame [rad per unit u]) and
``rate_derivative(u)``. A *time law* u(t) turns it into motion. The law is chosen so that along
the whole path, with θ(u) the gimbal's joint angles (its IK along the path):

- payload |ω| = |w(u)| u̇ <= ω_max, |α| <= |w'| u̇² + |w| |ü| <= α_max;
- every joint |θ̇ⱼ| = |θ'ⱼ| u̇ <= vⱼ, |θ̈ⱼ| = |θ''ⱼ u̇² + θ'ⱼ ü| <= aⱼ.

Joint rates θ' = J⁻¹ w grow like 1/|cos θ₂| near gimbal lock; the law slows down exactly there.

Method (numerical time-optimal path parameterisation, then smoothing):

1. On a grid in u, the velocity limit curve V(u) and, since every constraint is linear in ü for
   a given x = u̇², the acceleration bounds as min/max of lines in x; the largest x for which the
   bounds still admit some ü caps V too.
2. A forward pass (accelerate as hard as allowed) and a backward pass (decelerate into the end)
   in the phase plane give the time-optimal x(u), which starts and ends at rest.
3. Its velocity profile u̇(t) is continuous but its acceleration jumps (bang-bang). Two box
   filters of width W/2 make the acceleration continuous with bounded jerk (u is C³, C² at
   least): a moving average of accelerations within the bounds stays within them. So that the
   average cannot exceed a *position*-dependent velocity limit, V is first eroded (a running
   minimum over the distance the filter reaches).
4. Verification on the final law; any residual excess (accelerations depend on u̇, so the
   filter can overshoot by a little) is removed by dilating time uniformly, which scales every
   velocity by 1/f and acceleration by 1/f².
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controller.errors import LimitError, UnreachableError

__all__ = [
    "SMOOTHING_WINDOW",
    "TABLE_STEP",
    "Array",
    "Kinematics",
    "MotionLimits",
    "Path",
    "PathGrid",
    "TimeLaw",
    "Usage",
    "sample_path",
    "time_law",
    "usage_of",
]

Array = NDArray[np.float64]

#: Width of the smoothing window [s]: jerk is bounded by about 2 a / W.
SMOOTHING_WINDOW = 0.06
#: Time step of the tabulated law [s]; sampling between table points is a quintic Hermite.
TABLE_STEP = 1e-3
#: Most steps in one move's table (h grows for longer moves; 200 000 steps is 1.6 MB an array).
MAX_TABLE = 200_000


class Path(Protocol):
    """Geometry of a motion: q(u) for u in [0, length]; see the module docstring."""

    @property
    def length(self) -> float: ...

    def orientation(self, u: ArrayLike) -> Array: ...

    def rate(self, u: ArrayLike) -> Array: ...

    def rate_derivative(self, u: ArrayLike) -> Array: ...


class Kinematics(Protocol):
    """What the time law needs of the gimbal (``controller.gimbal.Gimbal`` provides it)."""

    def inverse_path(self, qs: ArrayLike, near: ArrayLike | None = None) -> Array: ...

    def joint_rates(self, joints: ArrayLike, omega_world: ArrayLike) -> Array: ...

    def singularity_measure(self, joints: ArrayLike) -> Array: ...


@dataclass(frozen=True)
class MotionLimits:
    """Limits the planner respects; SI units.

    Attributes
    ----------
    max_angular_velocity : float
        Payload |ω| [rad/s], world frame.
    max_angular_acceleration : float
        Payload |α| [rad/s²].
    joint_velocity, joint_acceleration : tuple of 3 floats
        Per joint, outer to inner [rad/s], [rad/s²].
    joint_names : tuple of 3 str
        For messages, e.g. ``"middle (servo 2)"``.
    """

    max_angular_velocity: float
    max_angular_acceleration: float
    joint_velocity: tuple[float, float, float]
    joint_acceleration: tuple[float, float, float]
    joint_names: tuple[str, str, str] = ("outer", "middle", "inner")

    def __post_init__(self) -> None:
        values = [
            ("max_angular_velocity", self.max_angular_velocity),
            ("max_angular_acceleration", self.max_angular_acceleration),
            *((f"joint_velocity[{i}]", v) for i, v in enumerate(self.joint_velocity)),
            *((f"joint_acceleration[{i}]", v) for i, v in enumerate(self.joint_acceleration)),
        ]
        for name, value in values:
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"limits: {name}: expected a finite number > 0, got {value!r}")
        if len(self.joint_velocity) != 3 or len(self.joint_acceleration) != 3:
            raise ValueError("limits: expected three joint velocity and acceleration limits")


@dataclass(frozen=True)
class Usage:
    """Peak fractions of each limit a law uses (1.0 = at the limit), for reports and errors."""

    angular_velocity: float
    angular_acceleration: float
    joint_velocity: tuple[float, float, float]
    joint_acceleration: tuple[float, float, float]

    def slowed(self, factor: float) -> Usage:
        """The usage of the same motion taking ``factor`` times as long: velocities / factor,
        accelerations / factor²."""
        if not factor > 0:
            raise ValueError(f"factor: expected > 0, got {factor!r}")
        f = factor
        # a / f / f, not a / f²: f² of a tiny factor is 0; this overflows to inf, as it should.
        return Usage(
            self.angular_velocity / f,
            self.angular_acceleration / f / f,
            tuple(v / f for v in self.joint_velocity),  # type: ignore[arg-type]
            tuple(a / f / f for a in self.joint_acceleration),  # type: ignore[arg-type]
        )

    def worst(self, limits: MotionLimits) -> tuple[float, str]:
        """The largest fraction and a phrase naming its limit."""
        items = [
            (
                self.angular_velocity,
                f"the payload's angular velocity limit "
                f"{math.degrees(limits.max_angular_velocity):.4g}°/s",
            ),
            (
                self.angular_acceleration,
                f"the payload's angular acceleration limit "
                f"{math.degrees(limits.max_angular_acceleration):.4g}°/s²",
            ),
        ]
        for j in range(3):
            name = limits.joint_names[j]
            items.append(
                (
                    self.joint_velocity[j],
                    f"joint {name}'s velocity limit "
                    f"{math.degrees(limits.joint_velocity[j]):.4g}°/s",
                )
            )
            items.append(
                (
                    self.joint_acceleration[j],
                    f"joint {name}'s acceleration limit "
                    f"{math.degrees(limits.joint_acceleration[j]):.4g}°/s²",
                )
            )
        return max(items, key=lambda item: item[0])


@dataclass(frozen=True)
class TimeLaw:
    """u(t) on [0, duration], tabulated at a uniform step with u, u̇, ü (read-only arrays).

    Between table points the law is the quintic Hermite of (u, u̇, ü) at both ends, so it is C²
    everywhere. Before 0 it rests at u = 0, after ``duration`` at u = length.
    """

    duration: float
    step: float
    u: Array
    ud: Array
    udd: Array
    length: float
    #: Peak fraction of every limit along this law, where the planner measured it (else None).
    usage: Usage | None = field(repr=False, compare=False, default=None)
    _rows: tuple[tuple[float, ...], ...] = field(repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        for a in (self.u, self.ud, self.udd):
            a.flags.writeable = False

    def at(self, t: float) -> tuple[float, float, float]:
        """(u, u̇, ü) at time t [s] on plain floats: the control tick's path."""
        if t <= 0.0:
            return (0.0, 0.0, 0.0)
        if t >= self.duration - 1e-12:  # the end, also when t0 + duration rounds below it
            return (self.length, 0.0, 0.0)
        rows = self._rows
        if not rows:  # built on first use: planning makes many laws that are never sampled
            rows = tuple(zip(self.u.tolist(), self.ud.tolist(), self.udd.tolist(), strict=True))
            object.__setattr__(self, "_rows", rows)
        h = self.step
        k = min(int(t / h), len(rows) - 2)
        s = t / h - k
        u0, v0, a0 = rows[k]
        u1, v1, a1 = rows[k + 1]
        return _quintic(s, h, u0, v0, a0, u1, v1, a1)

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """(u, u̇, ü) for an array of times [s], vectorised."""
        tt = np.asarray(t, dtype=np.float64)
        h = self.step
        n = len(self.u)
        tc = np.clip(tt, 0.0, self.duration)
        k = np.minimum((tc / h).astype(np.int64), n - 2)
        s = tc / h - k
        u, ud, udd = _quintic(
            s, h, self.u[k], self.ud[k], self.udd[k], self.u[k + 1], self.ud[k + 1], self.udd[k + 1]
        )
        end = tt >= self.duration - 1e-12
        rest = (tt <= 0.0) | end
        if rest.any():
            u = np.where(tt <= 0.0, 0.0, np.where(end, self.length, u))
            ud = np.where(rest, 0.0, ud)
            udd = np.where(rest, 0.0, udd)
        return u, ud, udd

    def dilated(self, factor: float) -> TimeLaw:
        """The same path traversal taking ``factor`` times as long (factor >= 1 to slow down)."""
        return TimeLaw(
            duration=self.duration * factor,
            step=self.step * factor,
            u=self.u.copy(),
            ud=self.ud / factor,
            udd=self.udd / factor**2,
            length=self.length,
            usage=None if self.usage is None else self.usage.slowed(factor),
        )


def _quintic(s, h, u0, v0, a0, u1, v1, a1):  # type: ignore[no-untyped-def]
    """Quintic Hermite on one table step of length h at fraction s in [0, 1]: floats or arrays."""
    # Coefficients of u(s) = Σ c_i s^i matching value, first and second derivative (in t = s h).
    d0, d1 = v0 * h, v1 * h
    e0, e1 = a0 * h * h, a1 * h * h
    c3 = 10 * (u1 - u0) - 6 * d0 - 4 * d1 - 1.5 * e0 + 0.5 * e1
    c4 = -15 * (u1 - u0) + 8 * d0 + 7 * d1 + 1.5 * e0 - e1
    c5 = 6 * (u1 - u0) - 3 * d0 - 3 * d1 - 0.5 * e0 + 0.5 * e1
    c2 = 0.5 * e0
    u = u0 + s * (d0 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    du = d0 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
    ddu = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
    return u, du / h, ddu / (h * h)


@dataclass(frozen=True)
class PathGrid:
    """The path sampled on a uniform grid in u, with the gimbal's joints and their u-rates."""

    u: Array
    q: Array  # (N, 4)
    w: Array  # (N, 3) payload rate per unit u, world
    dw: Array  # (N, 3)
    theta: Array  # (N, 3) joints [rad], continuous along the path
    dtheta: Array  # (N, 3) dθ/du
    ddtheta: Array  # (N, 3) d²θ/du²
    measure: Array  # (N,) the gimbal's singularity measure (1 = far from lock, 0 = locked)

    @property
    def min_singularity(self) -> float:
        """Closest approach to gimbal lock along the path (1 = far, 0 = locked)."""
        return float(self.measure.min())


def sample_path(
    path: Path, gimbal: Kinematics, near: ArrayLike | None, resolution: float = 0.01
) -> PathGrid:
    """Sample ``path`` finely enough for its joint rates: ``resolution`` rad of rotation per
    step, refined near gimbal lock to a quarter of the closest approach (joint rates vary on
    the scale of the lock distance there)."""
    length = path.length
    n = _samples(length, resolution)
    u = np.linspace(0.0, length, n)
    q = path.orientation(u)
    theta = gimbal.inverse_path(q, near)
    measure = np.asarray(gimbal.singularity_measure(theta), dtype=np.float64)
    # Most paths stay far from lock: one pass. One that comes close is sampled again, at a
    # quarter of its closest approach.
    finer = _samples(length, min(resolution, max(float(measure.min()), 1e-4) / 4))
    if finer > n:
        n = finer
        u = np.linspace(0.0, length, n)
        q = path.orientation(u)
        theta = gimbal.inverse_path(q, near)
        measure = np.asarray(gimbal.singularity_measure(theta), dtype=np.float64)
    w = path.rate(u)
    _check_continuous(theta, u, q, near, gimbal)
    dtheta = gimbal.joint_rates(theta, w)
    ddtheta = np.gradient(dtheta, u, axis=0) if n > 2 else np.zeros_like(dtheta)
    return PathGrid(u, q, w, path.rate_derivative(u), theta, dtheta, ddtheta, measure)


def _samples(length: float, step: float) -> int:
    """Grid points for ``length`` at ``step`` [rad]: at least 64, at most 20 000."""
    return int(min(max(64, math.ceil(length / step) + 1), 20_000))


def _check_continuous(
    theta: Array, u: Array, q: Array, near: ArrayLike | None, gimbal: Kinematics
) -> None:
    """The joints must follow the path continuously from ``near``. The IK keeps them inside
    their limits by whole turns or by the other branch, so a jump means the path needs a joint
    beyond its range, or crosses gimbal lock in the one direction the joints cannot turn."""
    steps = np.abs(np.diff(theta, axis=0))
    start = None if near is None else np.abs(theta[0] - np.asarray(near, dtype=np.float64))
    if (start is None or start.max() < 1e-6) and not (steps > 0.5).any():
        return
    names = ("outer", "middle", "inner")
    limits = getattr(gimbal, "limits", None)
    if start is not None and start.max() >= 1e-6:
        j, k, where = int(np.argmax(start)), 0, "at its start"
        previous, target = np.asarray(near, dtype=np.float64), q[0]
    else:
        k = int(np.argwhere((steps > 0.5).any(axis=1))[0][0])
        where = f"{math.degrees(u[k + 1]):.1f}° along it"
        previous, target = theta[k], q[k + 1]
        if float(np.asarray(gimbal.singularity_measure(previous[None]))[0]) < 1e-3:
            raise LimitError(
                f"the path crosses gimbal lock {where} (joints "
                f"{np.degrees(previous).round(1).tolist()}°) turning about the one axis the "
                "joints cannot turn about there; add a waypoint that goes around the lock"
            )
        j = int(np.argmax(steps[k]))
    # Which joint runs out: follow the path one more step with the limits lifted.
    needed = float(previous[j])
    axes = getattr(gimbal, "axes", None)
    if limits is not None and axes is not None:
        free = type(gimbal)(axes=axes).inverse(target, near=previous)  # type: ignore[call-arg]
        over = [max(lo - free[i], free[i] - hi) for i, (lo, hi) in enumerate(limits)]
        if max(over) > 0:
            j = int(np.argmax(over))
            needed = float(free[j])
    if limits is not None:
        lo, hi = limits[j]
        # The end it runs into is the one it was nearest to before the jump (the IK's other
        # branch, or a whole turn, lands elsewhere in the range: no use naming that angle).
        end = hi if abs(float(previous[j]) - hi) <= abs(float(previous[j]) - lo) else lo
        past = f"past the {math.degrees(end):+.4g}° end of its range"
        span = f" [{math.degrees(lo):.4g}°, {math.degrees(hi):.4g}°]"
    else:
        past, span = f"to {math.degrees(needed):.1f}°", ""
    raise UnreachableError(
        f"the move (a SLERP, the shortest turn) would take joint {j + 1} ({names[j]}) {past}"
        f"{span} {where}; choose a target the other way round, go through a via-pose, or widen "
        "the joint's range in the config"
    )


def time_law(grid: PathGrid, limits: MotionLimits) -> TimeLaw:
    """The fastest smooth law along a sampled path under ``limits``, from rest to rest.

    Raises ``LimitError`` if the path cannot be followed at any speed (it crosses gimbal lock
    in the one direction the joints cannot turn there).
    """
    u = grid.u
    du = u[1] - u[0]
    wn = np.linalg.norm(grid.w, axis=1)
    dwn = np.linalg.norm(grid.dw, axis=1)
    v_joint = np.asarray(limits.joint_velocity)
    a_joint = np.asarray(limits.joint_acceleration)
    # A joint that barely moves (dθ/du of 1e-310) divides to inf, or past it: no limit there.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vlim = np.minimum(
            limits.max_angular_velocity / wn,
            np.min(v_joint / np.abs(grid.dtheta), axis=1),
        )
    vlim = np.where(np.isnan(vlim), np.inf, vlim)
    hi_a, hi_b, lo_a, lo_b, xcap = _acceleration_lines(grid, wn, dwn, limits, a_joint)
    vlim = np.minimum(vlim, np.sqrt(xcap))
    interior = vlim[1:-1]
    if interior.size and (not np.isfinite(interior).any() or (interior <= 0).any()):
        k = int(np.argmin(interior)) + 1
        raise LimitError(
            f"the path cannot be followed: at {math.degrees(u[k]):.1f}° along it the joints "
            f"would need unbounded rates (it crosses gimbal lock at joints "
            f"{np.degrees(grid.theta[k]).round(1).tolist()}°); add a waypoint to go around it"
        )
    # A path along which nothing limits the speed does not exist: the payload limit applies.
    vlim = _erode(vlim, du, float(np.max(vlim[np.isfinite(vlim)])) * SMOOTHING_WINDOW / 2)
    x = _phase_plane(vlim**2, hi_a, hi_b, lo_a, lo_b, du)
    raw = _tabulate(u, x)
    law = _smooth(raw, float(u[-1]))
    usage = usage_of(law, grid, limits)
    factor = max(
        1.0,
        usage.angular_velocity,
        math.sqrt(usage.angular_acceleration),
        *usage.joint_velocity,
        *(math.sqrt(a) for a in usage.joint_acceleration),
    )
    law = replace(law, usage=usage)
    return law.dilated(factor * (1 + 1e-6)) if factor > 1.0 else law


def _acceleration_lines(
    grid: PathGrid, wn: Array, dwn: Array, limits: MotionLimits, a_joint: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """Every acceleration constraint as ü <= a + b x (upper) or ü >= a + b x (lower), x = u̇².

    Returns (hi_a, hi_b, lo_a, lo_b) of shape (N, 4) — payload, then three joints — and the
    largest x (N,) at which the upper and lower bounds still admit an ü.
    """
    n = len(grid.u)
    hi_a = np.full((n, 4), np.inf)
    hi_b = np.zeros((n, 4))
    lo_a = np.full((n, 4), -np.inf)
    lo_b = np.zeros((n, 4))
    xcap = np.full(n, np.inf)
    # Payload, conservatively by the triangle inequality: |w'| x + |w| |ü| <= α.
    alpha = limits.max_angular_acceleration
    ok = wn > 0
    hi_a[ok, 0] = alpha / wn[ok]
    hi_b[ok, 0] = -dwn[ok] / wn[ok]
    lo_a[ok, 0] = -hi_a[ok, 0]
    lo_b[ok, 0] = -hi_b[ok, 0]
    with np.errstate(divide="ignore"):
        xcap = np.minimum(xcap, np.where(dwn > 0, alpha / dwn, np.inf))
    # Joints: −a <= θ'' x + θ' ü <= a.
    d1, d2 = grid.dtheta, grid.ddtheta
    for j in range(3):
        a = a_joint[j]
        moving = np.abs(d1[:, j]) > 1e-12
        s = np.where(moving, d1[:, j], 1.0)
        upper_a = np.where(d1[:, j] > 0, a, -a) / s
        lower_a = -upper_a
        slope = -d2[:, j] / s
        hi_a[:, 1 + j] = np.where(moving, upper_a, np.inf)
        hi_b[:, 1 + j] = np.where(moving, slope, 0.0)
        lo_a[:, 1 + j] = np.where(moving, lower_a, -np.inf)
        lo_b[:, 1 + j] = np.where(moving, slope, 0.0)
        with np.errstate(divide="ignore", over="ignore"):
            still = np.where(~moving & (np.abs(d2[:, j]) > 0), a / np.abs(d2[:, j]), np.inf)
        xcap = np.minimum(xcap, still)
    # Feasibility: for every pair, lo_i(x) <= hi_k(x)  <=>  (lo_b_i − hi_b_k) x <= hi_a_k − lo_a_i.
    slope = lo_b[:, :, None] - hi_b[:, None, :]
    room = hi_a[:, None, :] - lo_a[:, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        pair = np.where(slope > 0, room / slope, np.inf)
    xcap = np.minimum(xcap, np.nan_to_num(pair, nan=np.inf).min(axis=(1, 2)))
    return hi_a, hi_b, lo_a, lo_b, np.maximum(xcap, 0.0)


def _erode(v: Array, du: float, reach: float) -> Array:
    """Running minimum of v over ±reach (in u): a speed allowed here is allowed all around."""
    k = math.ceil(reach / du) if du > 0 else 0
    if k <= 0:
        return v
    out = v.copy()
    for shift in range(1, min(k, len(v)) + 1):
        np.minimum(out[shift:], v[:-shift], out=out[shift:])
        np.minimum(out[:-shift], v[shift:], out=out[:-shift])
    return out


def _phase_plane(
    xmax: Array, hi_a: Array, hi_b: Array, lo_a: Array, lo_b: Array, du: float
) -> Array:
    """Time-optimal x = u̇² under x <= xmax and the acceleration lines, rest to rest."""
    n = len(xmax)
    cap = xmax.tolist()
    ha, hb, la, lb = hi_a.tolist(), hi_b.tolist(), lo_a.tolist(), lo_b.tolist()
    fwd = [0.0] * n
    x = 0.0
    two_du = 2.0 * du
    for k in range(n - 1):
        a, b = ha[k], hb[k]
        acc = min(a[0] + b[0] * x, a[1] + b[1] * x, a[2] + b[2] * x, a[3] + b[3] * x)
        x = min(cap[k + 1], max(0.0, x + two_du * acc))
        fwd[k + 1] = x
    fwd[-1] = 0.0
    x = 0.0
    for k in range(n - 1, 0, -1):
        a, b = la[k], lb[k]
        dec = max(a[0] + b[0] * x, a[1] + b[1] * x, a[2] + b[2] * x, a[3] + b[3] * x)
        x = min(fwd[k - 1], max(0.0, x - two_du * dec))
        fwd[k - 1] = x
    out = np.asarray(fwd)
    out[0] = 0.0
    return out


def _tabulate(u: Array, x: Array) -> tuple[Array, Array]:
    """(t, u̇) at the grid points of the phase-plane profile."""
    speed = np.sqrt(np.maximum(x, 0.0))
    du = np.diff(u)
    dt = 2.0 * du / np.maximum(speed[:-1] + speed[1:], 1e-300)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t, speed


def _smooth(raw: tuple[Array, Array], length: float) -> TimeLaw:
    """Resample u̇(t) on a uniform step, apply two box filters of W/2, integrate, tabulate."""
    t_raw, speed_raw = raw
    total = float(t_raw[-1])
    # The smoothing window stretches every move to at least its width, so even a tiny move
    # gets a table of a few hundred steps (and a box of a bounded number of them).
    # A slow move's table grows coarser instead of longer: never more than MAX_TABLE steps,
    # whatever the limits (a crawl at 0.1°/s over 180° is half an hour: 1.8 million 1 ms steps).
    h = max(min(TABLE_STEP, (total + SMOOTHING_WINDOW) / 200), total / MAX_TABLE)
    width = max(1, round(SMOOTHING_WINDOW / 2 / h))
    t = np.arange(0.0, total + h, h)
    speed = np.interp(t, t_raw, speed_raw, right=0.0)
    box = np.full(width, 1.0 / width)
    speed[0] = speed[-1] = 0.0  # at rest at both ends (the last sample may fall short of it)
    # Each full convolution starts and ends on the zero end samples: the law rises from rest
    # as t² and lands the same way, with no repeated zero sample that would put a kink in it.
    speed = np.convolve(np.convolve(speed, box), box)
    acc = np.gradient(speed, h)
    acc[0] = acc[-1] = 0.0
    # Integrate with the end-corrected trapezoid rule, h (v₀ + v₁)/2 + h² (a₀ − a₁)/12, exact for
    # cubics: then each step's quintic Hermite (u, u̇, ü at both ends) is consistent with its
    # neighbours and adds no wiggle (jerk stays near the table's 2a/W).
    steps = 0.5 * h * (speed[1:] + speed[:-1]) + h * h * (acc[:-1] - acc[1:]) / 12.0
    u = np.concatenate([[0.0], np.cumsum(steps)])
    # Scale so that the law ends exactly at the path's end (a change of ~1e-6 in speed).
    scale = length / u[-1]
    u *= scale
    speed *= scale
    acc *= scale
    return TimeLaw(duration=h * (len(u) - 1), step=h, u=u, ud=speed, udd=acc, length=length)


def usage_of(law: TimeLaw, grid: PathGrid, limits: MotionLimits) -> Usage:
    """Peak fraction of every limit along the law, from the grid's joint rates (interpolated)."""
    u, ud, udd = law.u, law.ud, law.udd
    columns = _interp_rows(u, grid.u, np.hstack([grid.w, grid.dw, grid.dtheta, grid.ddtheta]))
    w, dw, d1, d2 = columns[:, 0:3], columns[:, 3:6], columns[:, 6:9], columns[:, 9:12]
    omega = np.linalg.norm(w, axis=1) * ud
    alpha = np.linalg.norm(dw * (ud**2)[:, None] + w * udd[:, None], axis=1)
    jv = np.abs(d1 * ud[:, None]).max(axis=0) / np.asarray(limits.joint_velocity)
    ja = np.abs(d2 * (ud**2)[:, None] + d1 * udd[:, None]).max(axis=0) / np.asarray(
        limits.joint_acceleration
    )
    return Usage(
        angular_velocity=float(omega.max() / limits.max_angular_velocity),
        angular_acceleration=float(alpha.max() / limits.max_angular_acceleration),
        joint_velocity=tuple(jv.tolist()),  # type: ignore[arg-type]
        joint_acceleration=tuple(ja.tolist()),  # type: ignore[arg-type]
    )


def _interp_rows(x: Array, xp: Array, fp: Array) -> Array:
    """Linear interpolation of every column of ``fp`` (N, k) at ``x``, xp increasing; clamped
    at the ends like np.interp, in one pass for all columns."""
    k = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, len(xp) - 2)
    f = np.clip((x - xp[k]) / (xp[k + 1] - xp[k]), 0.0, 1.0)[:, None]
    return fp[k] * (1.0 - f) + fp[k + 1] * f
