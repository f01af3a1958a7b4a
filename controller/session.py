"""One run of a tour, end to end: config, backend, plan, loop, log, plot, video.

Usage::

    outcome = run_tour("config/tours/basic.toml", backend="sim", log="runs/basic.csv",
                       plot="runs/basic.png")
    outcome.result.max_err_deg

The ``gimbal run`` command is this function plus printing; tests call it directly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.backend import JointState
from controller.config import DEFAULT_CONFIG, GimbalConfig, ImuConfig, load_config
from controller.loop import RunResult, TrackingGuard, execute, servo_lag
from controller.outputs import check_writable
from controller.planner import Trajectory, plan
from controller.plots import PLOT_FORMATS
from controller.registry import open_backend
from controller.runlog import RunLog
from controller.tour import Tour, load_tour

__all__ = [
    "OVERLAY_PERIOD_S",
    "Outcome",
    "lead_for",
    "overlay_hook",
    "run_tour",
    "watch",
]


@dataclass(frozen=True)
class Outcome:
    result: RunResult
    trajectory: Trajectory
    log: Path
    plot: Path | None
    video: Path | None


def lead_for(
    cfg: GimbalConfig,
    backend: str = "sim",
    voltages: tuple[float, float, float] | None = None,
) -> tuple[float, float, float]:
    """The goal lead per joint [s]: each servo's position-loop lag, which scales inversely with
    its supply. ``voltages``: each servo's supply [V] as the backend knows it
    (``Backend.supply_voltages``: read on the bus at connect); without them the sim's
    ``[sim] supply_voltage``, or on hardware each model's rated supply."""
    supplies: tuple[float | None, ...] = (
        voltages
        if voltages is not None
        else (cfg.sim.supply_voltage,) * 3
        if backend == "sim"
        else (None,) * 3
    )
    lag = [servo_lag(j.servo, v) for j, v in zip(cfg.joints, supplies, strict=True)]
    return (lag[0], lag[1], lag[2])


def run_tour(
    tour: str | Path | Tour,
    config: str | Path | GimbalConfig = DEFAULT_CONFIG,
    backend: str = "sim",
    rate_hz: float | None = None,
    log: str | Path | None = None,
    plot: str | Path | None = None,
    video: str | Path | None = None,
    progress: Callable[[float, float], None] | None = None,
    settle: float = 0.5,
    view: bool = False,
    web: Any = None,
    pause: Callable[[Any], None] | None = None,
    video_fps: float = 25.0,
    video_size: tuple[int, int] = (480, 360),
    imu: str | None = None,
    **backend_options: Any,
) -> Outcome:
    """Plan ``tour`` from the gimbal's present pose and run it; see the module docstring.
    ``video``: an .mp4 or .gif of the run (sim only) at ``video_fps`` and ``video_size``
    (width, height) [px], with the overlay of the classroom view. ``imu``: "SENSOR:PORT" of an
    IMU on the payload (``--imu``), else the config's ``[imu]`` on hardware (see
    :func:`imu_config`)."""
    if video is not None:
        from sim.video import check_fps, check_size

        check_fps(video_fps)
        check_size(video_size)
    cfg = config if isinstance(config, GimbalConfig) else load_config(config)
    the_tour = tour if isinstance(tour, Tour) else load_tour(tour)
    rate = rate_hz if rate_hz is not None else cfg.rate_hz
    if not (math.isfinite(rate) and 1 <= rate <= 1000):
        raise ValueError(f"--rate: expected 1 to 1000 Hz, got {rate:g}")
    gimbal = cfg.gimbal()
    imu_cfg = imu_config(cfg, backend, imu)
    stem = Path(the_tour.source).stem if the_tour.source != "<string>" else "tour"
    log_path = Path(log) if log is not None else Path("runs") / f"{stem}.csv"
    meta = {
        "tour": {"source": the_tour.source, "parsed": dataclasses.asdict(the_tour)},
        "config": dataclasses.asdict(cfg),
        "backend": backend,
        "rate_hz": rate,
    }
    if imu_cfg is not None:
        meta["imu"] = dataclasses.asdict(imu_cfg)
    # Every output is checked, and the log claimed, before anything connects or moves.
    if plot is not None:
        check_writable(plot, "--plot", PLOT_FORMATS)
    if video is not None:
        check_writable(video, "--video", (".gif", ".mp4"))
    extra = cfg.extra_readings + (("imu",) if imu_cfg is not None else ())
    with (
        RunLog(log_path, meta, extra=extra) as run_log,
        open_backend(backend, cfg, 1.0 / rate, **backend_options) as device,
        ExitStack() as hooks,
    ):
        sensor = sim_imu = None
        if imu_cfg is not None and imu_cfg.port == SIM_IMU_PORT:
            from sim.imu_emulator import ImuEffects
            from sim.imu_sim import SimImu

            effects = ImuEffects(
                mounting=imu_cfg.mounting,
                world_yaw_deg=math.degrees(imu_cfg.world_yaw),
                latency_s=imu_cfg.latency,
                noise_deg=SIM_IMU_NOISE_DEG,
            )
            sim_imu = hooks.enter_context(SimImu(device, imu_cfg.sensor, effects))
            sensor = sim_imu.sensor
        elif imu_cfg is not None:
            from controller.imu.process import ImuProcess

            # In a process of its own: its wake-ups never take the interpreter from the loop.
            sensor = hooks.enter_context(ImuProcess(imu_cfg.sensor, imu_cfg.port))
        trajectory = plan(
            the_tour, cfg.motion_limits(), gimbal, start_joints=device.read().position
        )
        on_tick = watch(
            hooks,
            device,
            cfg,
            video=video,
            view=view,
            web=web,
            trajectory=trajectory,
            title=the_tour.name,
            video_fps=video_fps,
            video_size=video_size,
        )
        if sim_imu is not None:  # first each tick: the IMU's frames of the new sim time
            on_tick = _both(sim_imu.tick, on_tick)
        lead = lead_for(cfg, backend, device.supply_voltages)
        run_log.meta["supply_voltages_v"] = device.supply_voltages
        run_log.meta["goal_lead_s"] = lead
        run_log.begin()  # planned: the old log gives way to this run's
        try:
            result = execute(
                trajectory,
                device,
                gimbal,
                run_log,
                lead,
                settle,
                progress,
                on_tick=on_tick,
                tracking=TrackingGuard.from_config(cfg),
                pause=pause,
                imu=(sensor, imu_cfg) if sensor is not None and imu_cfg is not None else None,
            )
        finally:
            # The bus' own account (retries, strays, drains, ...), also of a run that failed.
            link = getattr(device, "link_stats", None)
            if link is not None:
                run_log.meta["link"] = link
            if sensor is not None:
                run_log.meta["imu_seen"] = sensor.problems() or "no bad frames"
                if sensor.calibration is not None:  # a BNO055's own, as it ended
                    from controller.imu.bno055 import calibration_status

                    run_log.meta["imu_calibration"] = calibration_status(sensor.calibration)
    plot_path = None
    if plot is not None:
        from controller.plots import plot_run

        limits = [tuple(math.degrees(v) for v in j.range) for j in cfg.joints]
        speeds = [math.degrees(v) for v in cfg.motion_limits().joint_velocity]
        plot_path = plot_run(
            log_path,
            plot,
            limits,
            title=the_tour.name or stem,
            speed_limits_deg_s=speeds,  # type: ignore[arg-type]
            joint_names=[j.name for j in cfg.joints],
        )
    return Outcome(result, trajectory, log_path, plot_path, Path(video) if video else None)


#: ``[imu] port`` of the IMU emulated on the sim's payload, and its noise [° RMS] (a BNO08x's).
SIM_IMU_PORT = "sim"
SIM_IMU_NOISE_DEG = 0.3


def _both(
    first: Callable[[JointState], None], then: Callable[[JointState], None] | None
) -> Callable[[JointState], None]:
    if then is None:
        return first

    def hook(state: JointState) -> None:
        first(state)
        then(state)

    return hook


def imu_config(cfg: GimbalConfig, backend: str, spec: str | None) -> ImuConfig | None:
    """The IMU a run reads: ``spec`` (``--imu``: "SENSOR:PORT" on hardware; on the sim
    "SENSOR", emulated on the model's payload) with the config's ``[imu]`` calibration when the
    sensor is the same; without ``spec`` the config's ``[imu]`` on hardware, none on the sim
    (its payload sensor is exact). None without either, or for ``spec`` "none"."""
    from controller.config import IMU_SENSORS

    if spec is None:
        return cfg.imu if backend != "sim" else None
    if spec == "none":  # the config has one, but this run goes without it
        return None
    sensor, sep, port = spec.partition(":")
    if backend == "sim" and (not sep or port == SIM_IMU_PORT):
        port = SIM_IMU_PORT
    elif backend == "sim":
        raise ValueError(
            f"--imu {spec!r}: on the sim the IMU is emulated on the model's payload: give the "
            f"sensor alone, e.g. --imu {sensor or 'bno08x-rvc'}"
        )
    if sensor not in IMU_SENSORS or not port:
        raise ValueError(
            f"--imu {spec!r}: expected SENSOR:PORT with SENSOR one of {', '.join(IMU_SENSORS)}, "
            "e.g. bno08x-rvc:/dev/ttyUSB1 (on the sim: the sensor alone)"
        )
    base = cfg.imu
    if base is not None and base.sensor == sensor:
        return dataclasses.replace(base, port=port)
    return ImuConfig(sensor=sensor, port=port)


def watch(
    stack: ExitStack,
    device: Any,
    cfg: GimbalConfig,
    video: str | Path | None = None,
    view: bool = False,
    web: Any = None,
    trajectory: Trajectory | None = None,
    title: str | None = None,
    video_fps: float = 25.0,
    video_size: tuple[int, int] = (480, 360),
) -> Callable[[JointState], None] | None:
    """Enter what watches a run (a video recorder, MuJoCo's viewer, the classroom web view) on
    ``stack`` and return the per-tick hook for the loop, or None if nothing watches. ``web`` is
    the ``sim.web_view.WebView`` options, or an open ``WebView`` to reuse.

    The sim is shown from its own MuJoCo data. A hardware backend has no model: the web view
    then loads one and mirrors the measured joint angles (no physics); video and the desktop
    viewer need the sim.
    """
    calls: list[Callable[[JointState], None]] = []
    model = getattr(device, "model", None)
    if (video is not None or view) and model is None:
        raise ValueError("--video/--view: only the sim backend can be recorded or viewed")
    if video is not None:
        from sim.render import Recorder, choose_gl

        choose_gl()
        width, height = video_size
        recorder = Recorder(str(video), model, video_fps, "oblique", width, height)
        stack.enter_context(recorder)
        if trajectory is not None:  # before the frame, so that each frame has its own numbers
            calls.append(overlay_hook(recorder, trajectory, cfg, period=1.0 / video_fps))
        calls.append(lambda state: recorder.frame(device.data))
    if view:
        from sim.render import LiveView

        live = stack.enter_context(LiveView(model, device.data))
        calls.append(lambda state: live.frame())
    if web is not None:
        from sim.web_view import WebView

        if isinstance(web, WebView):
            page = web  # open already, owned by the caller (a lesson keeps one for all its runs)
        else:
            from sim.model import load_gimbal

            shown = model if model is not None else load_gimbal(cfg.servo_models).model
            page = stack.enter_context(WebView(shown, getattr(device, "data", None), **web))
        if model is not None:
            calls.append(lambda state: page.frame(device.data))
        else:
            calls.append(lambda state: page.mirror(state.position))
        if trajectory is not None:
            calls.append(_step_labeller(page, trajectory, title))
            calls.append(overlay_hook(page, trajectory, cfg))
        if page.wait:
            with device.keep_alive():  # on hardware: the bus stays alive while nobody watches
                page.wait_for_browser()
    if not calls:
        return None

    def on_tick(state: JointState) -> None:
        for call in calls:
            call(state)

    return on_tick


def _step_labeller(
    page: Any, trajectory: Trajectory, title: str | None
) -> Callable[[JointState], None]:
    """A hook that shows the current step (the waypoint being moved to or held) as the web
    view's label, after the tour's (or lesson's) title."""
    prefix = f"{title}: " if title else ""
    shown: list[int] = [-1]

    def label(state: JointState) -> None:
        i = trajectory.at(state.t).segment
        if i != shown[0]:
            shown[0] = i
            seg = trajectory.segments[i]
            verb = "->" if seg.kind == "move" else "hold"
            page.set_label(f"{prefix}{verb} {_step_name(seg, '')}".strip())

    return label


def _step_name(seg: Any, unnamed: str) -> str:
    """A segment's waypoint name, else its waypoint numbers, else ``unnamed``."""
    if seg.name:
        return str(seg.name)
    return f"waypoint {','.join(map(str, seg.waypoints))}" if seg.waypoints else unnamed


#: How often [s of run time] the overlay's numbers change: a person reads ~10 updates a second.
OVERLAY_PERIOD_S = 0.1


def overlay_hook(
    page: Any, trajectory: Trajectory, cfg: GimbalConfig, period: float = OVERLAY_PERIOD_S
) -> Callable[[JointState], None]:
    """A hook that fills an overlay (``page.set_overlay(lines)``: the web view, a video) every
    ``period`` [s of run time]: run time, the step, the planned q and its ZYX angles, the
    measured joint angles, and the orientation error (the payload's on the model, FK of the
    servos on hardware) against the plan."""
    from controller import quaternion as quat
    from controller import scalar

    forward = cfg.gimbal().forward_one
    names = [j.name for j in cfg.joints]
    n = len(trajectory.segments)
    due = [-math.inf]

    def show(state: JointState) -> None:
        if state.t + 1e-9 < due[0] and state.t >= due[0] - period:
            return  # (a new run's clock starts at 0 again: shown at once)
        due[0] = state.t + period
        tick = trajectory.at(state.t)
        seg = trajectory.segments[tick.segment]
        step = f"{'move to' if seg.kind == 'move' else 'hold at'} {_step_name(seg, 'the start')}"
        achieved = state.payload if state.payload is not None else forward(state.position)
        error = math.degrees(scalar.angle(tick.q, achieved))
        yaw, pitch, roll = (math.degrees(a) for a in quat.to_euler(tick.q, "ZYX"))
        joints = ", ".join(
            f"{name} {math.degrees(a):.1f}°" for name, a in zip(names, state.position, strict=True)
        )
        w, x, y, z = tick.q
        page.set_overlay(
            [
                f"t = {state.t:.2f} s    step {tick.segment + 1} of {n}: {step}",
                # A space for a plus: the line keeps its width as signs change (the panel fits it).
                f"q planned = [{w: .4f}, {x: .4f}, {y: .4f}, {z: .4f}]",
                f"ZYX: yaw {yaw:.1f}°, pitch {pitch:.1f}°, roll {roll:.1f}°",
                f"joints: {joints}",
                f"error: {error:.2f}° ({'payload' if state.payload is not None else 'FK'} vs plan)",
            ]
        )

    return show
