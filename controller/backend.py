"""The one interface every gimbal backend implements: the MuJoCo model, the Dynamixel bus.

Usage::

    with backend:                        # connect ... close, also on errors and Ctrl-C
        state = backend.read()           # present joint angles [rad]
        backend.enable_torque()          # only after the goal equals the present position
        while ...:
            t = backend.tick()           # the clock: one control period later [s]
            backend.write_goal(theta, theta_dot)
            state = backend.read()

Joint angles are the *kinematic* angles of :class:`controller.gimbal.Gimbal` (outer, middle,
inner), in radians; each backend converts to its own units (servo ticks, MuJoCo qpos) and applies
the servo's zero offset and direction sign itself, so every backend speaks the same angles.

Time is the backend's: the MuJoCo backend advances simulated time by one control period per
``tick()`` (as fast as the CPU allows); a hardware backend sleeps on a monotonic clock to the next
deadline and counts late ticks instead of catching up in a burst.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

__all__ = [
    "Backend",
    "JointState",
    "Joints",
    "Quat",
]

Joints = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class JointState:
    """One reading of the three joints.

    Attributes
    ----------
    t : float
        Backend time of the reading [s], from the start of the connection.
    position : tuple of 3 floats
        Measured joint angles [rad], outer to inner, as quantised by the servo (4096 ticks/rev).
    velocity : tuple of 3 floats or None
        Measured joint speeds [rad/s] where the backend reads them.
    payload : tuple of 4 floats or None
        The payload's true orientation (w, x, y, z) where the backend can know it (the MuJoCo
        model's framequat sensor); None on hardware, where FK of ``position`` is all there is.
    effort : tuple of 3 floats or None
        Signed fraction of each servo's maximum effort, when asked for (``[control] read``):
        Present Load (XL430) or Present Current / Current Limit on hardware, motor torque /
        stall torque in sim. Positive drives the joint in its positive direction.
    """

    t: float
    position: Joints
    velocity: Joints | None = None
    payload: Quat | None = None
    effort: Joints | None = None


@runtime_checkable
class Backend(Protocol):
    """A three-joint gimbal the control loop can drive. Implementations: ``sim.mujoco_backend``
    (MuJoCo model) and ``controller.dynamixel.backend`` (Dynamixel bus).

    One method is optional, looked up by the loop: ``prepare_goal(position)``, called with the
    tick's goal before ``read()``, so that a backend whose reading takes a while (the bus's
    replies on the wire) can ready the goal's command meanwhile; ``write_goal`` of that same
    tuple follows the reading."""

    #: Short name for logs and messages ("sim", "dynamixel").
    name: str
    #: Control period [s]: the time one ``tick()`` advances.
    period: float

    def __enter__(self) -> Self:
        """Connect; leaves torque as found (off on hardware) and the joints where they are."""
        ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Stop deliberately and disconnect, also when leaving on an exception."""
        ...

    def enable_torque(self) -> None:
        """Hold the joints at their present positions (the goal is set to them first)."""
        ...

    def disable_torque(self) -> None:
        """Let the joints go limp."""
        ...

    def read(self) -> JointState:
        """Measure the joints now."""
        ...

    def write_goal(self, position: Joints, velocity: Joints | None = None) -> None:
        """Command joint angles [rad]; ``velocity`` [rad/s] is the planned joint rate, used as
        feed-forward or profile velocity where the backend supports it."""
        ...

    def tick(self) -> float:
        """Advance to the next control tick and return the backend time [s]."""
        ...

    @property
    def late_ticks(self) -> int:
        """Ticks that started after their deadline (always 0 in simulated time)."""
        ...

    def keep_alive(self) -> AbstractContextManager[None]:
        """A context for a pause in which a command waits for a person with torque on: the
        hardware keeps its Bus Watchdog fed (and still checks torque and errors)."""
        ...

    @property
    def supply_voltages(self) -> tuple[float, float, float] | None:
        """Each servo's supply [V], outer to inner, where the backend knows it (measured on the
        bus at connect; the modelled supply in sim): a servo's speed, hence its lag behind a
        moving goal, scales with it."""
        ...
