"""How a virtual servo moves: the Plant interface and the default trapezoidal-profile plant.

Usage::

    from sim.emulator.servo_motion import FakeClock, ProfilePlant
    plant = ProfilePlant({1: 2048.0, 2: 2048.0})   # servo id -> start [ticks]: the default plant
    clock = FakeClock(); clock.advance(0.5)         # time for tests that must not wait

A :class:`Plant` is what the virtual servos (:mod:`sim.emulator.virtual_servo`) ask for present
positions and tell about goals and torque; :mod:`sim.emulator.plant` is the one whose motion is the
MuJoCo gimbal's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

Clock = Callable[[], float]


class FakeClock:
    """A clock that moves only when told: ``clock()`` -> time [s]; ``advance(dt)``."""

    def __init__(self, start: float = 0.0) -> None:
        self.t = float(start)

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        """Move time forward by ``dt`` [s] (>= 0) and return the new time."""
        if dt < 0:
            raise ValueError(f"expected dt >= 0 [s], got {dt}")
        self.t += dt
        return self.t


# --- motion ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Limits:
    """Profile bounds for one move: ``velocity`` [ticks/s], ``acceleration`` [ticks/s²];
    ``math.inf`` acceleration is a step change of velocity."""

    velocity: float
    acceleration: float = math.inf


class Plant(Protocol):
    """Where servo motion comes from. The emulator calls it under its lock, keyed by each
    servo's id at construction; ``advance`` is always called before ``present`` is read.

    A MuJoCo-coupled plant implements the same five methods (torque -> actuator gains, goal ->
    position target, ``advance`` -> ``mj_step`` up to ``now``)."""

    def set_goal(self, servo_id: int, ticks: float, limits: Limits) -> None:
        """Move toward ``ticks`` [ticks] under ``limits`` (position modes)."""
        ...

    def set_velocity(self, servo_id: int, ticks_per_s: float, acceleration: float) -> None:
        """Turn at ``ticks_per_s`` [ticks/s], reached at ``acceleration`` [ticks/s²] (velocity
        mode)."""
        ...

    def set_torque(self, servo_id: int, on: bool) -> None:
        """Drive (True) or go limp (False)."""
        ...

    def present(self, servo_id: int) -> tuple[float, float]:
        """Position [ticks] and velocity [ticks/s] now."""
        ...

    def effort(self, servo_id: int) -> float:
        """Signed load as a fraction of stall torque (for Present Load/Current/PWM)."""
        ...

    def advance(self, now: float) -> None:
        """Integrate up to clock time ``now`` [s]; times never go backwards."""
        ...


@dataclass(slots=True)
class _Axis:
    pos: float
    vel: float = 0.0
    torque: bool = False
    target: float | None = None  # position goal, or None in velocity mode
    target_vel: float = 0.0
    limits: Limits = field(default_factory=lambda: Limits(math.inf))


class ProfilePlant:
    """Ideal servos: each follows its trapezoidal profile exactly (no load, no inertia beyond the
    profile). Torque off stops the axis where it is.

    Parameters
    ----------
    positions : Mapping[int, float]
        Initial position per servo id [ticks].
    start : float
        Clock time of those positions [s].
    max_step : float
        Integration step [s]; a long ``advance`` uses at most 4000 steps.
    """

    def __init__(
        self, positions: Mapping[int, float], start: float = 0.0, max_step: float = 0.001
    ) -> None:
        self._axes = {sid: _Axis(float(p)) for sid, p in positions.items()}
        self._t = start
        self._max_step = max_step

    def set_goal(self, servo_id: int, ticks: float, limits: Limits) -> None:
        axis = self._axes[servo_id]
        axis.target, axis.limits = float(ticks), limits

    def set_velocity(self, servo_id: int, ticks_per_s: float, acceleration: float) -> None:
        axis = self._axes[servo_id]
        axis.target, axis.target_vel = None, float(ticks_per_s)
        axis.limits = Limits(math.inf, acceleration)

    def set_torque(self, servo_id: int, on: bool) -> None:
        axis = self._axes[servo_id]
        axis.torque = on
        if not on:
            axis.vel, axis.target = 0.0, None

    def present(self, servo_id: int) -> tuple[float, float]:
        axis = self._axes[servo_id]
        return axis.pos, axis.vel

    def effort(self, servo_id: int) -> float:
        return 0.0

    def advance(self, now: float) -> None:
        dt = now - self._t
        if dt <= 0:
            return
        self._t = now
        n = min(max(1, math.ceil(dt / self._max_step)), 4000)
        h = dt / n
        for axis in self._axes.values():
            if axis.torque:
                for _ in range(n):
                    if not self._step(axis, h):
                        break

    @staticmethod
    def _step(axis: _Axis, h: float) -> bool:
        """One step of ``h`` [s]; False once the axis rests at its goal (nothing left to do)."""
        lim = axis.limits
        if axis.target is None:  # velocity mode
            dv = axis.target_vel - axis.vel
            if math.isinf(lim.acceleration):
                axis.vel = axis.target_vel
            else:
                axis.vel += max(-lim.acceleration * h, min(lim.acceleration * h, dv))
            axis.pos += axis.vel * h
            return True
        err = axis.target - axis.pos
        if err == 0.0 and axis.vel == 0.0:
            return False
        if math.isinf(lim.acceleration):
            vel = max(-lim.velocity, min(lim.velocity, err / h))
        else:
            # The fastest speed from which the axis can still stop at the goal.
            v_stop = math.copysign(math.sqrt(2.0 * lim.acceleration * abs(err)), err)
            v_des = max(-lim.velocity, min(lim.velocity, v_stop))
            dv = lim.acceleration * h
            vel = axis.vel + max(-dv, min(dv, v_des - axis.vel))
        toward = vel == 0.0 or math.copysign(1.0, vel) == math.copysign(1.0, err)
        if abs(vel * h) >= abs(err) and toward:
            axis.pos, axis.vel = axis.target, 0.0
            return False
        axis.pos += vel * h
        axis.vel = vel
        return True
