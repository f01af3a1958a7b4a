"""The lab bench every lesson uses: run a small tour (or a hand-built trajectory) on the backend
and read back what the payload measured.

Usage::

    lab = Lab(out="runs/lessons/algebra", quick=True)
    run = lab.run_tour("algebra", {"waypoint": [{"name": "q", "quat": [...], "hold": lab.hold}]})
    run.poses["q"].measured        # payload orientation (w, x, y, z) at the end of the hold

Every run starts a fresh backend, so it starts at the zero pose (identity) at rest. A *pose* is
read at the last control tick of a hold segment: the payload sensor's orientation in sim (on
hardware the log's "achieved" column is FK of the measured joints), and the planner's
orientation at the same tick, whose sign is the continuous one along S³ (so a 360° turn ends
at −q). Joint angles in the log are degrees; :class:`Pose` holds radians.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller import quaternion as quat
from controller.config import DEFAULT_CONFIG, GimbalConfig, load_config
from controller.loop import RunResult
from controller.planner import Trajectory
from controller.tour import Tour, parse_tour

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Pose:
    """The gimbal at the end of one hold: planned and measured, orientation and joints.

    ``planned``/``measured`` are (w, x, y, z); ``joints``/``planned_joints`` [rad], outer to inner.
    """

    name: str
    t: float
    planned: Array
    measured: Array
    joints: Array
    planned_joints: Array

    @property
    def error_deg(self) -> float:
        """Angle [°] between the measured and the planned orientation (q ≡ −q)."""
        return math.degrees(float(quat.angle(self.planned, self.measured)))

    def angle_to(self, q: Any) -> float:
        """Angle [°] between the measured orientation and ``q`` (q ≡ −q)."""
        return math.degrees(float(quat.angle(self.measured, q)))


@dataclass(frozen=True)
class LabRun:
    """One run on the backend: the plan, the loop's result, the log's columns, the poses."""

    trajectory: Trajectory
    result: RunResult
    log_path: Path
    log: dict[str, Array]
    poses: dict[str, Pose]

    def column_q(self, prefix: str) -> Array:
        """Quaternions (N, 4) of a log column group: ``"plan"``, ``"achieved"`` or ``"fk"``."""
        return np.stack([self.log[f"{prefix}_{c}"] for c in "wxyz"], axis=1)

    def column_joints(self, prefix: str) -> Array:
        """Joint angles (N, 3) [rad] of ``"meas"``, ``"plan"`` or ``"cmd"``."""
        return np.radians(np.stack([self.log[f"{prefix}_{j}"] for j in range(3)], axis=1))


class Lab:
    """Where lessons run: config, backend name, output directory, and quick mode.

    ``quick`` shortens holds (for tests and CI); the motions stay the same, since a lesson's
    point is the pose it ends in. ``pause`` (the step-through mode) is called before each move
    of every run, holding the pose (see ``loop.execute``).
    """

    def __init__(
        self,
        out: str | Path,
        backend: str = "sim",
        config: str | Path | GimbalConfig = DEFAULT_CONFIG,
        quick: bool = False,
        backend_options: Mapping[str, Any] | None = None,
        web: Mapping[str, Any] | None = None,
        pause: Callable[[Any], None] | None = None,
    ) -> None:
        self.out = Path(out)
        self.pause = pause
        self.backend = backend
        #: e.g. {"port": "/dev/ttyUSB0", "baudrate": 1000000} for the Dynamixel backend.
        self.backend_options = dict(backend_options or {})
        #: The classroom web view's options (``session.run_tour``'s ``web``), or None.
        self.web_options = None if web is None else dict(web)
        self._web: Any = None  # one view for all of the lesson's runs, opened on first use
        self._stack = ExitStack()
        self.config = config if isinstance(config, GimbalConfig) else load_config(config)
        self.quick = quick

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the classroom view, if one was opened."""
        self._web = None
        self._stack.close()

    @property
    def web(self) -> Any:
        """The lesson's web view (opened on first use, so its URL stays the same all lesson),
        or None without ``web`` options."""
        if self.web_options is None:
            return None
        if self._web is None:
            from sim.model import load_gimbal
            from sim.web_view import WebView

            model = load_gimbal(self.config.servo_models).model
            self._web = self._stack.enter_context(WebView(model, **self.web_options))
        return self._web

    @property
    def opened_web(self) -> Any:
        """The lesson's web view if a run has opened it, else None (never opens one)."""
        return self._web

    def label(self, text: str) -> None:
        """Show the lesson's current step in the classroom view (nothing without one)."""
        if self.web_options is not None:
            self.web.set_label(text)

    @property
    def hold(self) -> float:
        """Dwell at each pose [s]: long enough to settle inside the tracking tolerance."""
        return 0.4 if self.quick else 1.2

    def path(self, name: str) -> Path:
        """A file in the lesson's output directory (created)."""
        self.out.mkdir(parents=True, exist_ok=True)
        return self.out / name

    def tour(self, name: str, data: Mapping[str, Any]) -> Tour:
        """A tour from a dict in the tour-file layout, validated like a file."""
        return parse_tour({"name": name, **data}, source=f"lesson {name}")

    def run_tour(self, name: str, data: Mapping[str, Any] | Tour) -> LabRun:
        """Run a tour (a dict in the tour-file layout, or a Tour) from the zero pose."""
        from controller.session import run_tour

        tour = data if isinstance(data, Tour) else self.tour(name, data)
        self.label(tour.name or name)
        outcome = run_tour(
            tour,
            self.config,
            backend=self.backend,
            log=self.path(f"{name}.csv"),
            settle=0.2,
            web=self.web,
            pause=self.pause,
            **self.backend_options,
        )
        return _collect(outcome.trajectory, outcome.result, outcome.log)

    def run_trajectory(self, name: str, trajectory: Trajectory) -> LabRun:
        """Run a hand-built trajectory (it must start at the zero pose) through the control loop."""
        from controller.loop import TrackingGuard, execute
        from controller.registry import open_backend
        from controller.runlog import RunLog
        from controller.session import lead_for, watch

        cfg = self.config
        log_path = self.path(f"{name}.csv")
        meta = {"lesson": name, "config": dataclasses.asdict(cfg), "backend": self.backend}
        self.label(name)
        with (
            RunLog(log_path, meta, extra=cfg.extra_readings) as log,  # claimed before connecting
            open_backend(self.backend, cfg, 1.0 / cfg.rate_hz, **self.backend_options) as device,
            ExitStack() as hooks,
        ):
            on_tick = watch(hooks, device, cfg, web=self.web)
            result = execute(
                trajectory,
                device,
                cfg.gimbal(),
                log,
                lead_for(cfg, self.backend, device.supply_voltages),
                0.2,
                on_tick=on_tick,
                tracking=TrackingGuard.from_config(cfg),
                pause=self.pause,
            )
        return _collect(trajectory, result, log_path)


def _collect(trajectory: Trajectory, result: RunResult, log_path: Path) -> LabRun:
    from controller.plots import read_log

    log = read_log(log_path)
    poses: dict[str, Pose] = {}
    segment = log["segment"].astype(int)
    for i, seg in enumerate(trajectory.segments):
        rows = np.flatnonzero(segment == i)
        if seg.kind != "hold" or not seg.name or not len(rows):
            continue
        k = rows[-1]
        poses[seg.name] = Pose(
            name=seg.name,
            t=float(log["t"][k]),
            planned=np.array([log[f"plan_{c}"][k] for c in "wxyz"]),
            measured=np.array([log[f"achieved_{c}"][k] for c in "wxyz"]),
            joints=np.radians([log[f"meas_{j}"][k] for j in range(3)]),
            planned_joints=np.radians([log[f"plan_{j}"][k] for j in range(3)]),
        )
    return LabRun(trajectory, result, log_path, log, poses)


def fmt_q(q: Any, digits: int = 4) -> str:
    """(w, x, y, z) with signs, e.g. ``(+0.7071, +0.0000, +0.7071, +0.0000)``."""
    return "(" + ", ".join(f"{float(c):+.{digits}f}" for c in np.asarray(q)) + ")"


def fmt_v(v: Any, digits: int = 3, unit: str = "") -> str:
    """A 3-vector, e.g. ``(+1.000, +0.000, -0.000)``; ``unit`` appended to each component."""
    return "(" + ", ".join(f"{float(c):+.{digits}f}{unit}" for c in np.asarray(v)) + ")"
