"""The convention self-test of ``gimbal check``: does each joint turn about the axis, and the way,
the controller believes? (Prompts in ``controller.commands.check``.)

Usage::

    from controller.dynamixel.convention_check import check_conventions
    from controller.dynamixel.backend import DynamixelBackend

    with DynamixelBackend(cfg, period=0.01, port="/dev/ttyUSB0") as backend:
        rows = check_conventions(backend, cfg, angle_deg=10, observer=None)
    [(r.name, r.ok, r.fix) for r in rows]

For each joint, from the present pose: a smooth move of that joint alone by ``angle_deg``
(a half-cosine in time, its peak speed and acceleration well below the joint's limits; −angle
where +angle would leave the joint's range), a settle, then the same move back. The orientation
change Δ = q₁ q₀⁻¹ (world frame, as a rotation vector) is compared with the expected
``angle · a_world``, where ``a_world`` is the joint's configured axis carried to the start pose by
the joints outside it (FK of the outer joints only).

Two measurements of Δ, and what each can catch:

- **FK of the servos' present positions** (always). It catches a joint that does not follow
  (blocked ring, slipping horn, goal clipped), or that drags another joint along. It cannot
  catch a wrong ``sign`` or ``offset_deg``: the same map converts the goal to ticks and the
  ticks back, so a servo turning the wrong way still reads as turning the right way.
- **An observer independent of the encoders** (:class:`Observer`): a person watching the ring
  (``direction``), or the MuJoCo physics behind the emulator (``rotvec`` and the absolute
  ``orientation``). This is what catches sign errors (Δ about −a_world), offset errors of an
  outer joint (the axes of the joints inside it are off by that angle), and, given the absolute
  orientation, the offset of every joint (IK of the seen orientation minus the measured joints).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from controller import quaternion as qmath
from controller.backend import Backend, Joints, JointState, Quat
from controller.config import GimbalConfig
from controller.dynamixel import control_table as ct
from controller.gimbal import Gimbal

__all__ = [
    "SETTLE_TICKS",
    "JointCheck",
    "Observer",
    "Seen",
    "Step",
    "Vec3",
    "axis_in_world",
    "check_conventions",
]

Vec3 = tuple[float, float, float]
#: A joint has settled when no reading moves by more than this for SETTLE_TICKS ticks [rad].
_STEADY = 1.5 * 2 * math.pi / ct.TICKS_PER_REV
SETTLE_TICKS = 5


@dataclass(frozen=True)
class Step:
    """One joint's test move: joint ``index`` (0 outer) by ``angle`` [rad] from ``start``."""

    index: int
    name: str
    id: int
    angle: float  # [rad], signed
    start: Joints  # measured joints at the start [rad]
    axis_world: Vec3  # the joint's axis in the world frame at ``start`` (unit)


@dataclass(frozen=True)
class Seen:
    """What an independent observer saw of one move. ``direction``: +1 the way it was told,
    −1 the other way, 0 no motion (a person); ``rotvec``: the payload's rotation Δ in the world
    frame [rad]; ``orientation``: the payload's absolute orientation (w, x, y, z) at the start."""

    direction: int | None = None
    rotvec: Vec3 | None = None
    orientation: Quat | None = None


class Observer(Protocol):
    """Watches the gimbal independently of the servos' encoders."""

    def watch(self, step: Step) -> None:
        """Called just before ``step``'s move (take a reference; tell a person what to watch)."""
        ...

    def saw(self, step: Step) -> Seen:
        """Called when the move has settled, before the move back."""
        ...


@dataclass(frozen=True)
class JointCheck:
    """The verdict on one joint; ``fix`` says what to change when not ``ok``."""

    step: Step
    measured: Vec3  # Δ from FK of the present positions, world [rad]
    moved_deg: float  # its component along the expected axis [deg]
    axis_error_deg: float  # its direction vs angle · axis_world [deg]
    seen: Seen | None
    seen_axis_error_deg: float | None  # the observer's Δ vs angle · axis_world [deg]
    zero_error_deg: float | None  # seen joint angle − measured at the start [deg]
    ok: bool
    problem: str
    fix: str

    @property
    def name(self) -> str:
        return self.step.name


def axis_in_world(cfg: GimbalConfig, joints: Sequence[float], index: int) -> Vec3:
    """Joint ``index``'s configured axis carried to the pose ``joints`` [rad] by the joints
    outside it: q_a1(θ1) ... q_a(i−1)(θ(i−1)) applied to a_i (FK with the inner joints at 0)."""
    outer = [float(joints[k]) if k < index else 0.0 for k in range(3)]
    q = cfg.gimbal().forward(outer)
    x, y, z = qmath.rotate(q, cfg.joints[index].axis).tolist()
    return (x, y, z)


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-12 or nb < 1e-12:
        return 180.0
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / (na * nb)))))


def _move(
    backend: Backend, start: Joints, target: Joints, speed: float, accel: float, settle_s: float
) -> JointState:
    """Half-cosine from ``start`` to ``target`` [rad]: peak speed π·d/(2T) <= ``speed``
    [rad/s], peak acceleration π²·d/(2T²) <= ``accel`` [rad/s²]; then hold ``target`` until the
    readings are steady (at most ``settle_s`` [s]). Never a jump: the first goal is one tick's
    step from ``start``, which is where the servos are."""
    d = max(abs(t - s) for s, t in zip(start, target, strict=True))
    duration = max(math.pi * d / (2 * speed), math.pi * math.sqrt(d / (2 * accel)))
    n = max(2, math.ceil(duration / backend.period))
    state = backend.read()
    for k in range(1, n + 1):
        s = 0.5 * (1.0 - math.cos(math.pi * k / n))
        goal = tuple(a + s * (b - a) for a, b in zip(start, target, strict=True))
        backend.write_goal(goal)  # type: ignore[arg-type]
        backend.tick()
        state = backend.read()
    steady, last = 0, state.position
    for _ in range(max(1, math.ceil(settle_s / backend.period))):
        backend.write_goal(target)
        backend.tick()
        state = backend.read()
        moving = max(abs(a - b) for a, b in zip(state.position, last, strict=True))
        last = state.position
        steady = steady + 1 if moving <= _STEADY else 0
        if steady >= SETTLE_TICKS:
            break
    return state


def check_conventions(
    backend: Backend,
    cfg: GimbalConfig,
    *,
    angle_deg: float = 10.0,
    speed_deg_s: float = 20.0,
    tolerance_deg: float = 3.0,
    settle_s: float = 1.0,
    observer: Observer | None = None,
    joints: Sequence[int] = (0, 1, 2),
) -> list[JointCheck]:
    """Move each joint in ``joints`` by ``angle_deg`` and back (the backend entered, torque as
    found: it is switched on here, holding the present pose) and judge it; see the module
    docstring. ``tolerance_deg`` bounds axis errors and the move's shortfall [deg]."""
    if not (math.isfinite(angle_deg) and 2.0 <= angle_deg <= 30.0):
        raise ValueError(f"angle: expected 2 to 30°, got {angle_deg!r}")
    if not (math.isfinite(speed_deg_s) and 0 < speed_deg_s <= 90.0):
        raise ValueError(f"speed: expected 0 to 90°/s, got {speed_deg_s!r}")
    gimbal = cfg.gimbal()
    backend.enable_torque()
    rows = []
    for index in joints:
        j = cfg.joints[index]
        start = backend.read().position
        hi = j.range[1]
        delta = math.radians(angle_deg)
        if start[index] + delta > hi - 0.01:  # +angle would leave the range: the other way
            delta = -delta
        step = Step(index, j.name, j.id, delta, start, axis_in_world(cfg, start, index))
        target = list(start)
        target[index] += delta
        speed = min(math.radians(speed_deg_s), 0.5 * j.max_velocity)
        accel = 0.5 * j.max_acceleration
        if observer is not None:
            with backend.keep_alive():  # a person reads the prompt: the watchdog stays fed
                observer.watch(step)
        moved = _move(backend, start, tuple(target), speed, accel, settle_s)  # type: ignore[arg-type]
        seen = None
        if observer is not None:
            with backend.keep_alive():
                seen = observer.saw(step)
        _move(backend, moved.position, start, speed, accel, settle_s)
        rows.append(_judge(cfg, gimbal, step, moved.position, seen, tolerance_deg))
    return rows


def _judge(
    cfg: GimbalConfig, g: Gimbal, step: Step, end: Joints, seen: Seen | None, tol: float
) -> JointCheck:
    """The verdict on one move: the encoders first (did it follow?), then the observer."""
    expected = np.asarray(step.axis_world) * step.angle
    measured = qmath.delta_world(g.forward(step.start), g.forward(end))
    moved = math.degrees(float(measured @ np.asarray(step.axis_world)))
    axis_err = _angle_between(measured, expected)
    want = math.degrees(step.angle)
    where = f"[[joint]] {step.index + 1} ({step.name}) of {cfg.source}"
    j = cfg.joints[step.index]
    problem = fix = ""
    seen_err = zero_err = None
    if abs(moved - want) > tol or axis_err > tol:
        problem = (
            f"the servos read {moved:+.1f}° about the expected axis (axis off by {axis_err:.1f}°), "
            f"commanded {want:+.1f}°"
        )
        fix = (
            f"servo {step.id} did not follow its goal alone: check the ring turns freely, the "
            "horn is tight and the supply holds; `gimbal doctor`"
        )
    elif seen is not None:
        if seen.orientation is not None:
            true = g.inverse_one(seen.orientation, step.start)
            zero_err = math.degrees(true[step.index] - step.start[step.index])
        if seen.rotvec is not None:
            seen_vec = np.asarray(seen.rotvec)
            seen_err = _angle_between(seen_vec, expected)
            if seen_err > 180.0 - tol:
                problem = f"it turned the other way ({-want:+.1f}° about {_vec(step.axis_world)})"
            elif seen_err > tol:
                problem = (
                    f"it turned about an axis {seen_err:.1f}° away from {_vec(step.axis_world)}"
                )
        elif seen.direction == -1:
            problem = f"it turned the other way ({-want:+.1f}° about {_vec(step.axis_world)})"
        elif seen.direction == 0:
            problem = "no motion was seen"
        if problem.startswith("it turned the other way"):
            fix = f"set sign = {-j.sign} in {where} (or run `gimbal calibrate`)"
        elif problem.startswith("it turned about an axis"):
            fix = (
                "an outer joint's offset_deg is off by about that much (or this joint's axis "
                f"in {where} is wrong): run `gimbal calibrate`"
            )
        elif problem:
            fix = f"servo {step.id} turned but the ring did not: is its horn attached and tight?"
        elif zero_err is not None and abs(zero_err) > tol:
            problem = f"its zero is off by {zero_err:+.1f}° (the payload's pose vs the servos')"
            offset = round(math.degrees(j.offset) - zero_err, 2) + 0.0  # + 0.0: no "-0"
            fix = f"set offset_deg = {offset:g} in {where} (or run `gimbal calibrate`)"
    vec = tuple(measured.tolist())
    return JointCheck(
        step,
        vec,
        moved,
        axis_err,
        seen,
        seen_err,
        zero_err,  # type: ignore[arg-type]
        not problem,
        problem,
        fix,
    )


def _vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(f"{c:+.2f}" for c in v) + "]"
