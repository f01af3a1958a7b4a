"""The control loop: sample the plan, command the joints, measure, compare, log. Every backend.

Usage::

    traj = plan(tour, limits, gimbal, start_joints=backend.read().position)
    with RunLog(path, meta) as log:
        result = execute(traj, backend, gimbal, log, lead=session.lead_for(cfg),
                         tracking=TrackingGuard.from_config(cfg))

One tick at loop time t (the backend's clock, one ``period`` apart):

1. read the joints (and, in sim, the payload's true orientation) — the state at t;
2. command the plan one period ahead, at t + period, which is when the servo should be there.
   A servo's position loop trails a moving goal by its lag τ (speed ∝ error: the Dynamixel
   firmware's P term); the goal leads by τ · θ̇_plan to cancel it (host-side velocity
   feed-forward). At rest the goal is exactly the plan; the lead never exceeds τ · v_max;
3. compare the reading with the plan at t: ``err`` = geodesic angle between planned and
   achieved orientation (q ≡ −q respected), for the best measurement there is (payload sensor
   in sim, FK of the measured joints on hardware), and for FK of the joints alone; add it to
   the segment's statistics and write the log row; then the tracking guard: a joint whose
   measured angle is more than ``[control] max_tracking_error_deg`` from its planned angle at
   t (``meas_i`` vs ``plan_i`` in the log) stops the run with a ``TrackingError``.

Step 3 and the next plan sample run at the start of the next tick, before its reading: the
Dynamixel backend sends its Sync Read as a tick begins, so this work overlaps the servos'
replies on the bus, and nothing but the goal's write stands between a reading and the next
instruction. A run that stops still records its last reading. So the guard sees a reading one
period after it was taken, with one more goal sent: a joint stopped by hand trips it one
tick (10 ms at 100 Hz) after it strays past the limit.

The loop begins only where the plan begins: the present joints must equal the plan's start
(plan from ``backend.read()``), and torque is enabled with the goal at the present position.
Ctrl-C, and any fault a backend reports as a ``GimbalError`` (no reply, a hardware error, the
port gone), or the tracking guard's ``TrackingError``, stop it deliberately: the goal is set to
where the joints are (if the bus still answers), the log is completed with how the run ended
(the row of the tick that tripped the guard included, and the sidecar's ``reason``), and the
exception goes on to the caller, whose backend context handles the torque. The same code runs
for every backend: the guard needs nothing but the positions ``read()`` returns.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from controller import scalar
from controller.backend import Backend, Joints, JointState
from controller.config import DEFAULT_MAX_TRACKING_ERROR_DEG, GimbalConfig
from controller.dynamixel import control_table
from controller.errors import GimbalError, ImuError, TrackingError
from controller.gimbal import Gimbal
from controller.planner import Segment, Tick, Trajectory
from controller.runlog import IMU_TEXT, PREFORMATTED, RunLog

if TYPE_CHECKING:
    from controller.config import ImuConfig
    from controller.imu.reader import ImuReading, ImuSensor

__all__ = [
    "DEG",
    "START_TOLERANCE",
    "RunResult",
    "SegmentReport",
    "TrackingGuard",
    "execute",
    "servo_lag",
    "summary_note",
    "summary_rows",
]

DEG = 180.0 / math.pi
#: A reading a backend did not take, in the log (nan).
_MISSING = (math.nan, math.nan, math.nan)
#: The IMU's columns before its first frame.
_NO_IMU_TEXT = IMU_TEXT % ((math.nan,) * len(PREFORMATTED))
#: How far [rad] the present joints may be from the plan's start (two encoder ticks).
START_TOLERANCE = 2 * 2 * math.pi / control_table.TICKS_PER_REV


def servo_lag(model: str, supply_voltage: float | None = None, p_gain: int | None = None) -> float:
    """Lag τ [s] of an X-series position loop behind a goal moving at constant speed.

    The firmware's P term drives PWM duty ∝ error (Position P Gain / 128 PWM units per tick,
    885 units = 100 %), and unloaded speed ∝ duty (no-load speed at full duty), so
    error = speed · τ with τ = 885 · 128 / (P · 4096/2π · ω₀). ω₀ scales with the supply.
    """
    spec = control_table.model(model)
    gain = p_gain if p_gain is not None else spec.defaults["Position_P_Gain"]
    voltage = supply_voltage if supply_voltage is not None else spec.nominal_voltage_v
    omega0 = spec.no_load_speed_rad_s * voltage / spec.nominal_voltage_v
    ticks_per_rad = control_table.TICKS_PER_REV / (2 * math.pi)
    full_scale, divisor = control_table.PWM_FULL_SCALE, control_table.POSITION_P_GAIN_DIVISOR
    return full_scale * divisor / (gain * ticks_per_rad * omega0)


@dataclass(frozen=True, slots=True)
class TrackingGuard:
    """How far [rad] each joint may be from its planned angle before the loop stops the run.

    ``names`` and ``servos`` (outer to inner) and ``source`` (the config file) are for the
    message. Build it with :meth:`from_config`; the default is the config's default limit.
    """

    limit: float = math.radians(DEFAULT_MAX_TRACKING_ERROR_DEG)
    names: tuple[str, str, str] = ("outer", "middle", "inner")
    servos: tuple[int, int, int] | None = None
    source: str = "the gimbal config"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f"limit: expected an angle > 0 [rad], got {self.limit!r}")

    @classmethod
    def from_config(cls, cfg: GimbalConfig) -> TrackingGuard:
        """``[control] max_tracking_error_deg`` of ``cfg``, with its joints' names and ids."""
        a, b, c = cfg.joints
        return cls(cfg.max_tracking_error, (a.name, b.name, c.name), (a.id, b.id, c.id), cfg.source)

    def error(self, t: float, measured: Joints, planned: Joints) -> TrackingError:
        """The ``TrackingError`` for the reading ``measured`` at loop time ``t`` [s] against the
        plan's joints there: names the joint furthest out (all angles [rad])."""
        i = max(range(3), key=lambda j: _distance(measured[j] - planned[j]))
        meas, want = math.degrees(measured[i]), math.degrees(planned[i])
        limit = math.degrees(self.limit)
        servo = f" (servo {self.servos[i]})" if self.servos is not None else ""
        n = _decimals(limit)
        return TrackingError(
            f"tracking: joint {self.names[i]}{servo} at {meas:.{n}f}°, the plan has {want:.{n}f}° "
            f"({abs(meas - want):.{n}f}° apart, limit {limit:g}°) {t:.2f} s into the run; stopped "
            "and holding: check for a blocked ring, or a servo that lost torque or rebooted "
            "(gimbal check moves each joint alone); if the gimbal is just slow, raise [control] "
            f"max_tracking_error_deg in {self.source}",
            joint=self.names[i],
            t=t,
            measured_deg=meas,
            planned_deg=want,
            limit_deg=limit,
        )


def _decimals(limit_deg: float) -> int:
    """Decimals that show an angle to a tenth of ``limit_deg`` or better (1 for 10°)."""
    return max(1, 2 - math.floor(math.log10(limit_deg)))


def _distance(d: float) -> float:
    """|d|, with nan as the furthest (a reading that is no number is off the plan)."""
    return math.inf if math.isnan(d) else abs(d)


@dataclass(frozen=True)
class SegmentReport:
    """Tracking of one planned segment (errors in degrees, speeds in °/s)."""

    index: int
    kind: str
    waypoints: tuple[int, ...]
    name: str | None
    t0: float
    t1: float
    rms_err_deg: float
    max_err_deg: float
    final_err_deg: float
    peak_joint_speed_deg_s: tuple[float, float, float]
    joint_speed_limit_deg_s: tuple[float, float, float]
    closest_lock: float  # min singularity measure of the plan (1 far from gimbal lock, 0 at it)
    #: The IMU-measured payload against the plan where each frame was measured (nan: no IMU).
    imu_rms_err_deg: float = math.nan
    imu_max_err_deg: float = math.nan


@dataclass(frozen=True)
class RunResult:
    """A whole run: overall and per-segment tracking, ticks and late ticks, how it ended."""

    status: str  # "ok": a run that stops on Ctrl-C or a fault raises instead (its log says so)
    ticks: int
    duration: float
    rms_err_deg: float
    max_err_deg: float
    final_err_deg: float
    max_fk_err_deg: float
    late_ticks: int
    segments: tuple[SegmentReport, ...]
    max_imu_err_deg: float = math.nan  # nan: no IMU


class _Stats:
    __slots__ = ("count", "imu_count", "imu_max", "imu_sumsq", "last", "max", "speed", "sumsq")

    def __init__(self) -> None:
        self.count, self.sumsq, self.max, self.last = 0, 0.0, 0.0, 0.0
        self.speed = [0.0, 0.0, 0.0]
        self.imu_count, self.imu_sumsq, self.imu_max = 0, 0.0, 0.0

    def add_imu(self, err: float) -> None:
        """One IMU comparison [°]."""
        self.imu_count += 1
        self.imu_sumsq += err * err
        if err > self.imu_max:
            self.imu_max = err

    def add(self, err: float, s0: float, s1: float, s2: float) -> None:
        """One tick: its error [°] and joint speeds [rad/s] (plain floats: the control tick)."""
        self.count += 1
        self.sumsq += err * err
        if err > self.max:
            self.max = err
        self.last = err
        speed = self.speed
        s0, s1, s2 = abs(s0), abs(s1), abs(s2)
        if s0 > speed[0]:
            speed[0] = s0
        if s1 > speed[1]:
            speed[1] = s1
        if s2 > speed[2]:
            speed[2] = s2

    @property
    def rms(self) -> float:
        return math.sqrt(self.sumsq / self.count) if self.count else 0.0

    @property
    def imu_rms(self) -> float:
        return math.sqrt(self.imu_sumsq / self.imu_count) if self.imu_count else math.nan


class _Tracker:
    """Errors, per-segment statistics and the log row of each reading (plain floats)."""

    __slots__ = (
        "effort",
        "first",
        "fk_max",
        "forward",
        "guard",
        "imu",
        "imu_columns",
        "imu_err",
        "imu_frame",
        "imu_limit",
        "imu_tail",
        "imu_text",
        "imu_yaw",
        "latency",
        "limit",
        "log",
        "measure",
        "previous",
        "rate",
        "segments",
        "t0",
        "trajectory",
        "velocity",
    )

    def __init__(
        self,
        trajectory: Trajectory,
        gimbal: Gimbal,
        log: RunLog | None,
        period: float,
        start: JointState,
        guard: TrackingGuard,
        imu: ImuConfig | None = None,
    ) -> None:
        self.segments = [_Stats() for _ in trajectory.segments]
        self.trajectory = trajectory
        # The IMU's payload: q_z(−ψ) q_imu M⁻¹, both factors fixed for the run.
        self.imu = imu is not None
        if imu is not None:
            half = -0.5 * imu.world_yaw
            self.imu_yaw = (math.cos(half), 0.0, 0.0, math.sin(half))
            self.imu_tail = scalar.conj(imu.mounting)
            self.latency = imu.latency
            self.imu_limit = imu.max_error
        # The frame last judged, its payload and its error (see record).
        self.imu_frame: ImuReading | None = None
        self.imu_err = math.nan
        self.imu_text = _NO_IMU_TEXT
        self.guard = guard
        self.limit = guard.limit
        self.fk_max = 0.0
        self.first = True
        self.log = log
        self.rate = 1.0 / period
        self.previous = start.position
        self.t0 = start.t
        self.forward = gimbal.forward_one
        # The singularity measure: |cos θ₂| (Tait-Bryan gimbal), |sin θ₂| (proper Euler).
        self.measure = math.sin if gimbal.symmetric else math.cos
        extra = log.extra if log is not None else ()
        self.velocity = "velocity" in extra
        self.effort = "effort" in extra
        self.imu_columns = "imu" in extra

    def record(
        self,
        t: float,
        state: JointState,
        plan: Tick,
        goal: Joints,
        imu: tuple[ImuReading | None, float] | None = None,
    ) -> None:
        """One tick: the reading ``state`` at loop time ``t`` against the ``plan`` there, and the
        ``goal`` that was written after it; ``imu`` the IMU's latest reading then and the IMU
        clock's time then. Raises ``TrackingError`` after the row is written if a joint is
        further than the guard's limit from the plan (``ImuError`` for the IMU's guard)."""
        q_fk = self.forward(state.position)
        achieved = state.payload if state.payload is not None else q_fk
        err = math.degrees(scalar.angle(plan.q, achieved))
        fk_err = math.degrees(scalar.angle(plan.q, q_fk))
        p0, p1, p2 = state.position
        n0, n1, n2 = plan.joints
        if self.first:  # no speed yet, and the first reading is where the plan starts
            self.first = False
        else:
            previous, rate = self.previous, self.rate
            self.segments[plan.segment].add(
                err,
                (p0 - previous[0]) * rate,
                (p1 - previous[1]) * rate,
                (p2 - previous[2]) * rate,
            )
        self.previous = state.position
        if fk_err > self.fk_max:
            self.fk_max = fk_err
        if self.log is not None:
            row = (
                t,
                *plan.q,
                *achieved,
                err,
                *q_fk,
                fk_err,
                goal[0] * DEG,
                goal[1] * DEG,
                goal[2] * DEG,
                p0 * DEG,
                p1 * DEG,
                p2 * DEG,
                n0 * DEG,
                n1 * DEG,
                n2 * DEG,
                plan.segment,
                abs(self.measure(n1)),
                state.t - self.t0,
            )
            if self.velocity:
                v = state.velocity or _MISSING
                row += (v[0] * DEG, v[1] * DEG, v[2] * DEG)
            if self.effort:
                e = state.effort or _MISSING
                row += (e[0] * 100.0, e[1] * 100.0, e[2] * 100.0)
        imu_err = math.nan
        if self.imu:
            reading, now = imu if imu is not None else (None, math.nan)
            if reading is None:
                age, self.imu_frame, self.imu_text = math.nan, None, _NO_IMU_TEXT
            else:
                age = now - reading.t
                if reading is not self.imu_frame:
                    # A new frame: its payload, its error against the plan where it was
                    # measured (its age and the sensor's latency ago), its statistics and its
                    # log text, once. A frame stays the latest for several ticks (100 Hz against
                    # a loop of up to ~2 kHz): evaluating the plan each time cost a 4 Mbps loop
                    # ~0.5 % (3.8 us a tick), formatting its five columns ~1 us a tick.
                    seen = scalar.mul(scalar.mul(self.imu_yaw, reading.q), self.imu_tail)
                    then = self.trajectory.at(max(0.0, t - age - self.latency)).q
                    self.imu_frame = reading
                    self.imu_err = math.degrees(scalar.angle(then, seen))
                    self.imu_text = IMU_TEXT % (*seen, self.imu_err)
                    self.segments[plan.segment].add_imu(self.imu_err)
                imu_err = self.imu_err
            if self.imu_columns:
                row += (self.imu_text, age * 1000.0)
        if self.log is not None:
            self.log.row(row)
        # Written so that nan (no number read) trips it too.
        lim = self.limit
        if not (-lim <= p0 - n0 <= lim and -lim <= p1 - n1 <= lim and -lim <= p2 - n2 <= lim):
            raise self.guard.error(t, state.position, plan.joints)
        if self.imu and self.imu_limit is not None and imu_err > math.degrees(self.imu_limit):
            raise ImuError(
                f"IMU tracking: the payload is {imu_err:.2f}° from the plan by the IMU (limit "
                f"{math.degrees(self.imu_limit):g}°, [imu] max_error_deg) {t:.2f} s into the "
                "run, while the servos report the plan: a slipping horn, a flexing ring, or a "
                "wrong calibration (gimbal calibrate --imu); stopped and holding"
            )


def execute(
    trajectory: Trajectory,
    backend: Backend,
    gimbal: Gimbal,
    log: RunLog | None = None,
    lead: Joints = (0.0, 0.0, 0.0),
    settle: float = 0.5,
    progress: Callable[[float, float], None] | None = None,
    on_tick: Callable[[JointState], None] | None = None,
    tracking: TrackingGuard = TrackingGuard(),
    pause: Callable[[Segment], None] | None = None,
    imu: tuple[ImuSensor, ImuConfig] | None = None,
) -> RunResult:
    """Run ``trajectory`` on an entered ``backend``; see the module docstring.

    ``settle`` [s] keeps the loop running at the final pose after the plan ends; ``progress``
    is called now and then with (t, total) for a progress display; ``on_tick`` after every
    tick with that tick's reading (to record video, or mirror the joints in a viewer).
    ``tracking`` is the tracking guard, ``TrackingGuard.from_config(cfg)`` for the config's
    ``[control] max_tracking_error_deg``; without it, that key's default (10°). ``pause`` (the
    step-through mode) is called with each move's segment before the move begins, holding the
    pose inside ``backend.keep_alive()`` (the servos' watchdog is fed); the plan's clock stands
    still meanwhile. A KeyboardInterrupt from it stops the run like Ctrl-C. ``imu`` (an open
    sensor and its ``[imu]`` calibration): its latest reading is taken with each tick's, logged
    as the payload it measures (``imu_w..z``, ``imu_err_deg``, ``imu_age_ms``), and checked:
    a silent or vanished sensor stops the run (``ImuError``), as its guard does.
    """
    period = backend.period
    state = backend.read()
    offset = max(abs(a - b) for a, b in zip(state.position, trajectory.start_joints, strict=True))
    if offset > START_TOLERANCE:
        raise GimbalError(
            f"the gimbal is not where the plan starts: joints {_deg(state.position)}°, plan "
            f"{_deg(trajectory.start_joints)}°; plan from the present position "
            "(planner.plan(..., start_joints=backend.read().position))"
        )
    backend.enable_torque()
    total = trajectory.duration + settle
    ticks = math.ceil(total / period) + 1
    lead0, lead1, lead2 = lead
    sensor, imu_config = imu if imu is not None else (None, None)
    # A backend that can get a goal's command ready before the reading it follows (the bus).
    prepare: Callable[[Joints], None] | None = getattr(backend, "prepare_goal", None)
    tracker = _Tracker(trajectory, gimbal, log, period, state, tracking, imu_config)
    status = "ok"
    k = 0
    t = 0.0
    # The plan now (for this tick's errors) and one period ahead (this tick's goal). Between a
    # tick's reading and its goal's write there is nothing but the write: the errors, the
    # statistics and the log row of a reading are made at the next tick, together with the
    # plan's next sample, while a backend that can (the Dynamixel bus) has that tick's reading
    # on its way. ``taken`` is the reading not yet recorded.
    now, ahead = trajectory.at(0.0), trajectory.at(period)
    taken: tuple[float, JointState, Tick, Joints, tuple[ImuReading | None, float] | None] | None
    taken = None
    announced = -1  # the last move segment ``pause`` was called for
    # Collections during the run scan only what the run makes. Python's full collection
    # walks every object of the process: up to 230 ms in this project's test session, a
    # stall the servos' 100 ms watchdog does not survive (a notebook's heap is no smaller).
    # Frozen, the objects there before the run are left alone; the run's own garbage is young
    # and quick to free.
    frozen_before = gc.get_freeze_count() > 0  # a caller's freeze (before a fork) stays
    gc.freeze()
    try:
        for k in range(ticks):
            t = k * period
            if taken is not None:
                tracker.record(*taken)
                taken = None
            if pause is not None and ahead.segment > announced:
                segment = trajectory.segments[ahead.segment]
                announced = ahead.segment
                if segment.kind == "move":
                    with backend.keep_alive():  # holding: the last goal is the pose held
                        pause(segment)
            (j0, j1, j2), (v0, v1, v2) = ahead.joints, ahead.joint_velocity
            goal = (j0 + lead0 * v0, j1 + lead1 * v1, j2 + lead2 * v2)
            if prepare is not None:
                prepare(goal)  # while the reading is on its way
            state = backend.read()
            seen = (sensor.latest(), sensor.clock()) if sensor is not None else None
            taken = (t, state, now, goal, seen)  # before the write: a failed write logs it too
            backend.write_goal(goal, ahead.joint_velocity)  # type: ignore[arg-type]
            if sensor is not None:
                sensor.check()  # silent or gone: a fault like the bus's (after the write)
            if progress is not None and k % 50 == 0:
                progress(t, total)
            backend.tick()
            if on_tick is not None:
                on_tick(state)
            now, ahead = ahead, trajectory.at((k + 2) * period)
        if taken is not None:
            tracker.record(*taken)
    except KeyboardInterrupt:
        _hold_here(backend)
        if log is not None:
            if taken is not None:  # the last reading, taken before the stop
                with contextlib.suppress(TrackingError):  # the stop is the news, not this
                    tracker.record(*taken)
            log.finish("stopped", at=t, ticks=k, reason="interrupted (Ctrl-C or SIGTERM)")
        raise
    except GimbalError as error:
        # A fault (no reply, a hardware error, the port gone, the tracking guard): stop where the
        # joints are, if the bus still answers, and leave the rest (torque) to the backend's exit.
        _hold_here(backend)
        if log is not None:
            # A TrackingError comes from record(), which wrote the row of ``taken`` first.
            if taken is not None and not isinstance(error, TrackingError):
                with contextlib.suppress(TrackingError):  # the fault is the news, not this
                    tracker.record(*taken)
            log.finish("fault", at=t, ticks=k, error=str(error), **_why(error))
        raise
    finally:
        if not frozen_before:
            gc.unfreeze()
    result = _result(status, k + 1, t, trajectory, tracker.segments, tracker.fk_max, backend)
    if sensor is not None:
        result = dataclasses.replace(
            result, max_imu_err_deg=max((s.imu_max for s in tracker.segments), default=0.0)
        )
    if log is not None:
        log.finish(status, result=result)
    return result


def _why(error: GimbalError) -> dict[str, object]:
    """What the sidecar says about a fault beyond its message: the tracking guard's figures."""
    if not isinstance(error, TrackingError):
        return {}
    apart, n = abs(error.measured_deg - error.planned_deg), _decimals(error.limit_deg)
    return {
        "reason": f"tracking error: joint {error.joint} {apart:.{n}f}° from the plan "
        f"(limit {error.limit_deg:g}°) at t = {error.t:.2f} s",
        "tracking": {
            "joint": error.joint,
            "t": error.t,
            "measured_deg": error.measured_deg,
            "planned_deg": error.planned_deg,
            "limit_deg": error.limit_deg,
        },
    }


def _hold_here(backend: Backend) -> None:
    """Stop where the joints are: no jump, no further motion."""
    # If even this fails, the backend's own exit still makes it safe; the first error matters.
    with contextlib.suppress(GimbalError):
        backend.write_goal(backend.read().position)


def _deg(joints: Joints | tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.degrees(v) for v in joints)


def _result(
    status: str,
    ticks: int,
    t: float,
    trajectory: Trajectory,
    segments: list[_Stats],
    fk_max: float,
    backend: Backend,
) -> RunResult:
    limit = tuple(math.degrees(v) for v in trajectory.limits.joint_velocity)
    reports = []
    for i, (seg, stats) in enumerate(zip(trajectory.segments, segments, strict=True)):
        reports.append(
            SegmentReport(
                index=i,
                kind=seg.kind,
                waypoints=seg.waypoints,
                name=seg.name,
                t0=seg.t0,
                t1=seg.t1,
                rms_err_deg=stats.rms,
                max_err_deg=stats.max,
                final_err_deg=stats.last,
                peak_joint_speed_deg_s=tuple(math.degrees(v) for v in stats.speed),  # type: ignore[arg-type]
                joint_speed_limit_deg_s=limit,  # type: ignore[arg-type]
                closest_lock=seg.min_singularity,
                imu_rms_err_deg=stats.imu_rms,
                imu_max_err_deg=stats.imu_max if stats.imu_count else math.nan,
            )
        )
    count = sum(s.count for s in segments)
    sumsq = sum(s.sumsq for s in segments)
    last = next((s.last for s in reversed(segments) if s.count), 0.0)
    return RunResult(
        status=status,
        ticks=ticks,
        duration=t,
        rms_err_deg=math.sqrt(sumsq / count) if count else 0.0,
        max_err_deg=max((s.max for s in segments), default=0.0),
        final_err_deg=last,
        max_fk_err_deg=fk_max,
        late_ticks=backend.late_ticks,
        segments=tuple(reports),
    )


def summary_note(result: RunResult) -> str:
    """What the table's last columns mean, printed under it."""
    rate = (result.ticks - 1) / result.duration if result.duration > 0 else 100.0
    quantum = 360.0 / control_table.TICKS_PER_REV * rate
    return (
        "lock measure: |cos θ₂| at the segment's closest approach to gimbal lock (1 far, 0 "
        "locked); peak joint speed: measured tick to tick, so at rest one encoder tick "
        f"({360.0 / control_table.TICKS_PER_REV:.3f}°) reads as up to {quantum:.0f}°/s"
    )


def summary_rows(result: RunResult) -> list[list[str]]:
    """The per-segment table ``gimbal run`` prints (strings, header first)."""
    rows = [
        [
            "#",
            "segment",
            "time [s]",
            "RMS err [°]",
            "max err [°]",
            "final [°]",
            "peak joint speed [°/s] / limit",
            "lock measure",
        ]
    ]
    imu = any(not math.isnan(r.imu_rms_err_deg) for r in result.segments)
    if imu:
        rows[0].insert(6, "IMU RMS/max [°]")
    for r in result.segments:
        label = (
            f"{r.kind} → {','.join(map(str, r.waypoints))}"
            if r.kind == "move"
            else (f"hold @ {','.join(map(str, r.waypoints))}" if r.waypoints else "hold")
        )
        if r.name:
            label += f" ({r.name})"
        peak = "/".join(f"{v:.0f}" for v in r.peak_joint_speed_deg_s)
        rows.append(
            [
                str(r.index),
                label if len(label) <= 44 else label[:43] + "…",
                f"{r.t1 - r.t0:.2f}",
                f"{r.rms_err_deg:.3f}",
                f"{r.max_err_deg:.3f}",
                f"{r.final_err_deg:.3f}",
                f"{peak} / {max(r.joint_speed_limit_deg_s):.0f}",
                f"{r.closest_lock:.3f}",
            ]
        )
        if imu:
            rows[-1].insert(6, f"{r.imu_rms_err_deg:.3f}/{r.imu_max_err_deg:.3f}")
    return rows
