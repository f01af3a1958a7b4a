"""The MuJoCo gimbal as a :class:`controller.backend.Backend`: simulated servos in simulated time.

Usage::

    from sim.mujoco_backend import MujocoBackend
    with MujocoBackend(period=0.01, servo_models=("XL430-W250",) * 3) as sim:
        sim.enable_torque()                      # goal := present position, then torque on
        for _ in range(100):
            t = sim.tick()                       # physics advances one period (20 steps of 0.5 ms)
            sim.write_goal((0.3, 0.0, 0.0))
            state = sim.read()                   # quantised like a servo; payload = ground truth

What is simulated and where: each servo's motor and firmware position loop run *inside* MuJoCo
(the ``dcmotor`` actuator, see :mod:`sim.model`), so no Python runs per physics step. What this
module adds is what the servo does at its bus interface: Goal Position and Present Position are
whole encoder ticks (4096/rev), Present Velocity is whole units of 0.229 rev/min, and torque off
disables the actuators (the joints keep only gearbox friction and inertia).

The joint angles are the kinematic angles of the gimbal (zero offset and direction sign already
applied), so they are MuJoCo's ``qpos`` directly. Goals are not wrapped: the model behaves like
Extended Position Control Mode (multi-turn), with no position limits.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from types import TracebackType
from typing import Self

import mujoco
import numpy as np

from controller.backend import Joints, JointState
from controller.dynamixel import control_table
from controller.errors import ConfigError, SimulationError
from sim.model import ACTUATORS, JOINTS, SERVO_GROUP, GimbalModel, load_gimbal

__all__ = [
    "VELOCITY_UNIT",
    "MujocoBackend",
]

#: Present Velocity unit of the X series, 0.229 rev/min [rad/s] (e-Manual X control table).
VELOCITY_UNIT = control_table.VELOCITY_UNIT_RPM * 2 * math.pi / 60


def _as_slice(index: np.ndarray, what: str) -> slice:
    """``index`` as a slice; the backend keeps views of MjData, which need consecutive entries."""
    first = int(index[0])
    if not np.array_equal(index, np.arange(first, first + len(index))):
        raise ConfigError(
            f"models/gimbal.xml: the three {what} must be consecutive (outer, middle, inner), "
            f"got indices {index.tolist()}"
        )
    return slice(first, first + len(index))


def _floats(x: Sequence[float], name: str) -> list[float]:
    """Three finite joint values as floats (the per-tick check, without numpy's overhead)."""
    try:
        a, b, c = x
        a, b, c = float(a), float(b), float(c)
    except (TypeError, ValueError):
        count = len(x) if hasattr(x, "__len__") else "not"  # type: ignore[arg-type]
        raise ValueError(
            f"{name}: expected 3 joint values (outer, middle, inner), got {count}: {x!r}"
        ) from None
    # v − v is 0 for every finite float and NaN for NaN and ±inf: one cheap test per value.
    if a - a or b - b or c - c:
        raise ValueError(f"{name}: expected finite numbers, got {[a, b, c]}")
    return [a, b, c]


def _joints(x: Sequence[float], name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name}: expected 3 joint values (outer, middle, inner), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: expected finite numbers, got {a.tolist()}")
    return a


class MujocoBackend:
    """The simulated gimbal; implements :class:`controller.backend.Backend`.

    Parameters
    ----------
    period : float
        Control period [s], a whole number of 0.5 ms physics steps (default 0.01: 100 Hz).
    servo_models : 3 names from ``models/servos.toml``
        Servo model per joint, outer to inner.
    initial_position : 3 floats
        Joint angles [rad] on entering the context (the joints are at rest there).
    quantize : bool
        Quantise goals and readings to whole ticks (and velocity units) like the real servo.
    supply_voltage : float
        Bus voltage [V].
    coulomb_friction : bool
        Passed to :func:`sim.model.load_gimbal`.
    effort : bool
        Also read each servo's effort: motor torque over its stall torque (what the emulator's
        Present Load and Present Current report too).
    """

    name = "sim"

    def __init__(
        self,
        period: float = 0.01,
        servo_models: Sequence[str] = ("XL430-W250",) * 3,
        initial_position: Sequence[float] = (0.0, 0.0, 0.0),
        quantize: bool = True,
        *,
        supply_voltage: float = 12.0,
        coulomb_friction: bool = True,
        effort: bool = False,
    ) -> None:
        self._gimbal: GimbalModel = load_gimbal(
            servo_models, supply_voltage=supply_voltage, coulomb_friction=coulomb_friction
        )
        m = self._gimbal.model
        steps = round(period / m.opt.timestep) if period > 0 else 0
        if steps < 1 or abs(steps * m.opt.timestep - period) > 1e-9:
            raise ConfigError(
                f"period: expected a positive multiple of the {m.opt.timestep * 1e3:g} ms physics "
                f"step, got {period!r} s"
            )
        self.period = float(period)
        self._nstep = steps
        self._initial = _joints(initial_position, "initial_position")
        self.quantize = bool(quantize)
        self._tick = self._gimbal.servos[0].firmware.tick
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in JOINTS])
        self._dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in JOINTS])
        self._act = np.array([m.actuator(a).id for a in ACTUATORS])
        quat = m.sensor("payload_quat")
        self._quat_adr = int(m.sensor_adr[quat.id])
        # Views of MjData cached once (basic slices: the joints are consecutive in the model):
        # each attribute access of MjData builds a new numpy wrapper, which costs more than the
        # three numbers the control tick reads through it.
        d = self._gimbal.data
        self._qpos = d.qpos[_as_slice(self._qadr, "joints' qpos")]
        self._qvel = d.qvel[_as_slice(self._dadr, "joints' dofs")]
        self._quat = d.sensordata[self._quat_adr : self._quat_adr + 4]
        self._ctrl = d.ctrl[_as_slice(self._act, "servo actuators")]
        self._force = d.actuator_force[_as_slice(self._act, "servo actuators")] if effort else None
        self._stall = [s.stall_torque_nm for s in self._gimbal.servos]
        self._warning_view = d.warning.number
        # The firmware's D term acts on the error's rate, (goal rate − joint rate); MuJoCo's
        # controller damps the joint rate alone. Shifting the control by (kd/kp) · goal rate
        # restores the goal-rate half, so a servo following a moving goal is not dragged by D.
        self._d_over_p = np.array(
            [s.duty_per_rad_s() / s.duty_per_rad() for s in self._gimbal.servos]
        )
        self._top_list = [s.top_speed(supply_voltage) for s in self._gimbal.servos]
        self._d_over_p_list = self._d_over_p.tolist()
        self._open = False
        self._reset()

    # ---------------------------------------------------------------------------------- access

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model (for rendering and inspection)."""
        return self._gimbal.model

    @property
    def data(self) -> mujoco.MjData:
        """The live MuJoCo data (for rendering; write to it only through this class)."""
        return self._gimbal.data

    @property
    def gimbal(self) -> GimbalModel:
        """Model, data and the servo model of each joint."""
        return self._gimbal

    @property
    def late_ticks(self) -> int:
        """Always 0: simulated time never runs late."""
        return 0

    @property
    def supply_voltages(self) -> tuple[float, float, float]:
        """The modelled bus voltage at each servo [V]."""
        v = self._gimbal.supply_voltage
        return (v, v, v)

    @property
    def torque_enabled(self) -> bool:
        """Whether the servos hold their goals."""
        return not (self.model.opt.disableactuator >> SERVO_GROUP) & 1

    @contextlib.contextmanager
    def keep_alive(self) -> Iterator[None]:
        """Nothing to keep alive: simulated time stands still while a person answers."""
        yield

    # ------------------------------------------------------------------------------- lifecycle

    def __enter__(self) -> Self:
        """Connect. A new backend starts at ``initial_position`` at rest with torque off, t = 0
        (as servos power up); entering again later leaves the joints where they are, like
        reconnecting to powered servos."""
        self._open = True
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Torque off and close; the model and data stay readable for rendering afterwards."""
        self.disable_torque()
        self._open = False

    def _reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = self._initial
        self._goal = self._quantise(self._initial).tolist()
        self._ctrl[:] = self._goal
        m.opt.disableactuator |= 1 << SERVO_GROUP
        mujoco.mj_forward(m, d)
        self._warnings = self._warning_counts()
        self._warning_total = int(self._warnings.sum())

    # ---------------------------------------------------------------------------- the protocol

    def enable_torque(self) -> None:
        """Set the goal to the present (quantised) position, then enable: no jump."""
        self._goal = self._quantise(self.data.qpos[self._qadr]).tolist()
        self._ctrl[:] = self._goal
        self.model.opt.disableactuator &= ~(1 << SERVO_GROUP)

    def disable_torque(self) -> None:
        """Actuators off: the joints keep only reflected rotor inertia and gearbox friction."""
        self.model.opt.disableactuator |= 1 << SERVO_GROUP

    def read(self) -> JointState:
        """Present position (whole ticks), velocity (0.229 rpm units), payload (w, x, y, z)."""
        # Plain floats: numpy's per-call overhead on 3-vectors would dominate the control tick.
        p0, p1, p2 = self._qpos.tolist()
        v0, v1, v2 = self._qvel.tolist()
        if self.quantize:
            tick, unit = self._tick, VELOCITY_UNIT
            p0, p1, p2 = round(p0 / tick) * tick, round(p1 / tick) * tick, round(p2 / tick) * tick
            v0, v1, v2 = round(v0 / unit) * unit, round(v1 / unit) * unit, round(v2 / unit) * unit
        w, x, y, z = self._quat.tolist()
        effort = None
        if self._force is not None:
            # Actuator forces are from the last step's mj_step2, under the goal then held.
            f0, f1, f2 = self._force.tolist()
            s0, s1, s2 = self._stall
            effort = (f0 / s0, f1 / s1, f2 / s2)
        return JointState(self.data.time, (p0, p1, p2), (v0, v1, v2), (w, x, y, z), effort)

    def write_goal(self, position: Joints, velocity: Joints | None = None) -> None:
        """Goal Position in whole ticks. ``velocity`` is checked and ignored: with the factory
        Feedforward gains (0) the servo's position loop does not use a velocity. The goal's rate
        of change (since the last write, over one period) feeds the firmware's D term, which
        acts on the error's rate of change."""
        goal = _floats(position, "position")
        if velocity is not None:
            _floats(velocity, "velocity")
        if self.quantize:
            tick = self._tick
            goal = [round(v / tick) * tick for v in goal]
        previous = self._goal
        ctrl = []
        for j in range(3):
            # A goal that moves faster than the servo can is a step, not a path: cap the rate
            # the D term sees at the top speed (the firmware's spike saturates the PWM alike).
            top = self._top_list[j]
            rate = min(top, max(-top, (goal[j] - previous[j]) / self.period))
            ctrl.append(goal[j] + self._d_over_p_list[j] * rate)
        self._goal = goal
        self._ctrl[:] = ctrl

    def tick(self) -> float:
        """Advance physics by one period and return the time [s].

        ``mj_step`` leaves poses and sensors at the state *before* its last integration, so a
        tick splits its last step: the data always holds ``mj_step1`` of the present state
        (poses, cameras, the payload's framequat, joint sensors: what ``read()`` and rendering
        use) and the next tick begins with that step's ``mj_step2``, under the goal written in
        between. The same physics as ``nstep`` whole steps, without recomputing the poses.
        """
        m, d = self.model, self.data
        mujoco.mj_step2(m, d)
        if self._nstep > 1:
            mujoco.mj_step(m, d, nstep=self._nstep - 1)
        # The goal's rate applied over this period only: without a new write, it stands still.
        self._ctrl[:] = self._goal
        mujoco.mj_step1(m, d)
        self._check()
        return float(d.time)

    # ------------------------------------------------------------------------------ extras

    @property
    def goal(self) -> Joints:
        """The goal the servos hold [rad], as quantised."""
        g0, g1, g2 = self._goal
        return (g0, g1, g2)

    def set_joint_positions(self, position: Sequence[float]) -> None:
        """Place the joints kinematically (replay, mirroring a log): qpos set, velocity zeroed,
        ``mj_forward``; no physics step and no change of time, goal or torque."""
        d = self.data
        d.qpos[self._qadr] = _joints(position, "position")
        d.qvel[self._dadr] = 0.0
        mujoco.mj_forward(self.model, d)

    def _quantise(self, x: np.ndarray) -> np.ndarray:
        if not self.quantize:
            return np.array(x, dtype=np.float64)
        return np.round(np.asarray(x) / self._tick) * self._tick

    def _warning_counts(self) -> np.ndarray:
        return self._warning_view.copy()

    def _check(self) -> None:
        d = self.data
        counts = self._warning_view
        # Warning counters only grow, so an unchanged total means no new warning. NaN, inf or
        # huge values in the state are MuJoCo warnings too (BADQPOS/BADQVEL/BADQACC, raised
        # as it resets the state), so one cheap test a tick covers both.
        if sum(counts.tolist()) == self._warning_total:
            return
        finite = math.isfinite(float(d.qpos.sum() + d.qvel.sum()))
        new = np.flatnonzero(counts > self._warnings)
        self._warnings = counts.copy()
        self._warning_total = int(counts.sum())
        if len(new) or not finite:
            names = [mujoco.mjtWarning(int(i)).name for i in new]
            raise SimulationError(
                f"MuJoCo simulation failed at t = {d.time:.4f} s: warnings {names or 'none'}, "
                f"state {'finite' if finite else 'non-finite (NaN/inf)'}, qpos "
                f"{np.round(d.qpos, 4).tolist()}; check the servo parameters in models/servos.toml "
                "and the physics timestep"
            )
