"""The tracking guard: a joint far from its plan stops the run (``max_tracking_error_deg``).

Oracles: the config key converted by hand (degrees -> radians) and each bad value's one-line
``ConfigError``; on the real MuJoCo model, runs through ``controller.loop.execute`` where one
joint is held back by the physics (a ring blocked by huge gearbox friction) or by a servo that
stops taking goals (a backend whose ``write_goal`` keeps one joint's goal), and on the Dynamixel
backend, through ``gimbal run`` against the emulator on the same physics, a ring turned by hand.
Each is judged from the run log read back with ``csv``: every row up to the tick that tripped,
that row past the limit and every earlier one within it, and the sidecar's reason.
"""

from __future__ import annotations

import csv
import json
import math
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from controller.cli import main
from controller.config import DEFAULT_CONFIG, GimbalConfig, load_config
from controller.errors import ConfigError, GimbalError, TrackingError
from controller.loop import RunResult, TrackingGuard, execute
from controller.planner import plan
from controller.runlog import RunLog
from controller.session import lead_for, run_tour
from controller.tour import load_tour
from sim.emulator.plant import MujocoPlant, servo_specs
from sim.model import JOINTS
from sim.mujoco_backend import MujocoBackend
from tests.dxl_helpers import GIMBAL_TOML, RecordingEmulator, run_on_bus

ROOT = Path(__file__).resolve().parent.parent
TOURS = ("basic", "composition", "gimbal_lock", "antipodal", "belt_trick")
SHIPPED_LINE = "max_tracking_error_deg = 10"
PERIOD = 0.01


def config_with(tmp_path: Path, line: str | None) -> Path:
    """The shipped config with its ``max_tracking_error_deg`` line replaced by ``line`` (None:
    removed)."""
    text = DEFAULT_CONFIG.read_text(encoding="utf-8")
    old = next(x for x in text.splitlines() if x.startswith(SHIPPED_LINE))
    path = tmp_path / "gimbal.toml"
    path.write_text(text.replace(old + "\n", "" if line is None else line + "\n"), "utf-8")
    return path


def rows_of(path: Path) -> list[dict[str, float]]:
    with path.open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def joint_errors(row: dict[str, float]) -> list[float]:
    """|measured − planned| of each joint [°], from the log's columns."""
    return [abs(row[f"meas_{j}"] - row[f"plan_{j}"]) for j in range(3)]


def run(
    backend: MujocoBackend, cfg: GimbalConfig, tour: str, log: Path
) -> tuple[RunResult | None, TrackingError | None, RunLog]:
    """``tour`` through the loop on ``backend`` with the config's guard: the result, or the
    TrackingError it stopped with."""
    with backend:
        trajectory = plan(
            load_tour(ROOT / "config" / "tours" / f"{tour}.toml"),
            cfg.motion_limits(),
            cfg.gimbal(),
            start_joints=backend.read().position,
        )
        with RunLog(log, {}) as run_log:
            try:
                result = execute(
                    trajectory,
                    backend,
                    cfg.gimbal(),
                    run_log,
                    lead_for(cfg),
                    tracking=TrackingGuard.from_config(cfg),
                )
            except TrackingError as error:
                return None, error, run_log
    return result, None, run_log


class BlockedRing(MujocoBackend):
    """The model with one ring blocked from ``at`` [s] on: its gearbox friction raised to ten
    times the servo's stall torque, as if held by hand. Nothing else differs."""

    def __init__(self, joint: int, at: float) -> None:
        super().__init__(period=PERIOD)
        self.joint, self.at, self.blocked = joint, at, False

    def tick(self) -> float:
        t = super().tick()
        if not self.blocked and t >= self.at:
            dof = self.model.joint(JOINTS[self.joint]).dofadr[0]
            self.model.dof_frictionloss[dof] = 10 * self.gimbal.servos[self.joint].stall_torque_nm
            self.blocked = True
        return t


class DeafServo(MujocoBackend):
    """One servo stops taking goals from ``at`` [s] on (as after a brown-out reboot that the
    bus did not notice): ``write_goal`` keeps that joint's last goal."""

    def __init__(self, joint: int, at: float) -> None:
        super().__init__(period=PERIOD)
        self.joint, self.at, self.kept = joint, at, None

    def write_goal(self, position, velocity=None):
        if self.data.time >= self.at:
            goal = list(position)
            if self.kept is None:
                self.kept = self.goal[self.joint]
            goal[self.joint] = self.kept
            position = tuple(goal)
        return super().write_goal(position, velocity)


# --------------------------------------------------------------------------------------------
# The config key
# --------------------------------------------------------------------------------------------


def test_shipped_config_has_the_default_limit() -> None:
    assert f"\n{SHIPPED_LINE} " in DEFAULT_CONFIG.read_text(encoding="utf-8")
    assert load_config().max_tracking_error == pytest.approx(math.radians(10))


def test_key_is_read_in_degrees(tmp_path: Path) -> None:
    cfg = load_config(config_with(tmp_path, "max_tracking_error_deg = 2.5"))
    assert cfg.max_tracking_error == pytest.approx(math.radians(2.5))
    guard = TrackingGuard.from_config(cfg)
    assert guard.limit == cfg.max_tracking_error
    assert guard.names == ("outer", "middle", "inner")
    assert guard.servos == (1, 2, 3)
    assert guard.source == str(tmp_path / "gimbal.toml")


def test_key_defaults_to_10_degrees(tmp_path: Path) -> None:
    cfg = load_config(config_with(tmp_path, None))
    assert cfg.max_tracking_error == pytest.approx(math.radians(10))
    assert TrackingGuard().limit == pytest.approx(math.radians(10))


@pytest.mark.parametrize(
    ("value", "got"),
    [
        ("0", r"0 \(an integer\)"),
        ("-1.5", r"-1\.5 \(a float\)"),
        ("nan", r"nan \(a float\)"),
        ("inf", r"inf \(a float\)"),
        ('"10"', r'"10" \(a string\)'),
        ("true", r"true \(a boolean\)"),
    ],
)
def test_bad_limits_are_one_line_config_errors(tmp_path: Path, value: str, got: str) -> None:
    path = config_with(tmp_path, f"max_tracking_error_deg = {value}")
    expected = (
        rf"^{re.escape(str(path))}: \[control\]: key 'max_tracking_error_deg': expected an angle, "
        rf"0.01 to 360 \[°\], got {got}$"
    )
    with pytest.raises(ConfigError, match=expected) as info:
        load_config(path)
    assert "\n" not in str(info.value)


def test_unknown_control_key_lists_the_limit(tmp_path: Path) -> None:
    path = config_with(tmp_path, "max_tracking_error = 10")
    with pytest.raises(
        ConfigError,
        match=(
            r"\[control\]: unknown key 'max_tracking_error' \(did you mean "
            r"'max_tracking_error_deg'\?\); expected one of: rate_hz, on_exit, read, "
            r"max_tracking_error_deg$"
        ),
    ):
        load_config(path)


@pytest.mark.parametrize("limit", [0.0, -0.1, math.nan, math.inf])
def test_guard_rejects_a_bad_limit(limit: float) -> None:
    with pytest.raises(ValueError, match=r"limit: expected an angle > 0 \[rad\], got"):
        TrackingGuard(limit)


def test_tracking_error_is_a_gimbal_error() -> None:
    assert issubclass(TrackingError, GimbalError)


# --------------------------------------------------------------------------------------------
# Runs on the model
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tour", TOURS)
def test_shipped_tours_pass_the_default_guard(tmp_path: Path, tour: str) -> None:
    """Normal per-joint errors stay below 1° (the goal leads by τ·θ̇): a margin of 10x."""
    cfg = load_config()
    log = tmp_path / f"{tour}.csv"
    result, error, _ = run(MujocoBackend(period=PERIOD), cfg, tour, log)
    assert error is None, str(error)
    assert result is not None and result.status == "ok"
    worst = max(max(joint_errors(r)) for r in rows_of(log))
    assert 0 < worst < 0.1 * math.degrees(cfg.max_tracking_error), f"{worst:.3f}°"
    assert json.loads(log.with_suffix(".csv.json").read_text())["ended"]["status"] == "ok"


def test_gimbal_run_path_passes_the_default_guard(tmp_path: Path) -> None:
    outcome = run_tour(ROOT / "config" / "tours" / "basic.toml", log=tmp_path / "basic.csv")
    assert outcome.result.status == "ok"


def _check_tripped(error: TrackingError, log: Path, joint: int, limit_deg: float) -> None:
    """The log holds every reading up to the one that tripped; that row is past the limit on
    ``joint``, every earlier row within it on all joints; the sidecar says why."""
    rows = rows_of(log)
    assert [round(r["t"] / PERIOD) for r in rows] == list(range(len(rows)))
    last = rows[-1]
    assert last["t"] == pytest.approx(error.t, abs=1e-9)
    assert joint_errors(last)[joint] > limit_deg
    assert all(max(joint_errors(r)) <= limit_deg for r in rows[:-1])
    assert error.measured_deg == pytest.approx(last[f"meas_{joint}"], abs=1e-9)
    assert error.planned_deg == pytest.approx(last[f"plan_{joint}"], abs=1e-9)
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    ended = meta["ended"]
    assert meta["rows"] == len(rows)
    assert ended["status"] == "fault"
    assert ended["error"] == str(error)
    name = ("outer", "middle", "inner")[joint]
    assert re.fullmatch(
        rf"tracking error: joint {name} \d+\.\d+° from the plan \(limit {limit_deg:g}°\) at "
        rf"t = {error.t:.2f} s",
        ended["reason"],
    ), ended["reason"]
    assert ended["tracking"]["joint"] == name
    assert ended["tracking"]["limit_deg"] == pytest.approx(limit_deg)
    assert ended["tracking"]["t"] == pytest.approx(error.t)


def test_blocked_ring_stops_the_run(tmp_path: Path) -> None:
    """The outer ring blocked 0.3 s into the first yaw: the run stops with that joint named."""
    cfg = load_config()
    log = tmp_path / "blocked.csv"
    backend = BlockedRing(joint=0, at=0.3)
    result, error, _ = run(backend, cfg, "basic", log)
    assert result is None and error is not None
    source = re.escape(str(DEFAULT_CONFIG))
    assert re.fullmatch(
        r"tracking: joint outer \(servo 1\) at -?\d+\.\d°, the plan has -?\d+\.\d° "
        r"\(\d+\.\d° apart, limit 10°\) \d+\.\d\d s into the run; stopped and holding: check for "
        r"a blocked ring, or a servo that lost torque or rebooted \(gimbal check moves each joint "
        r"alone\); if the gimbal is just slow, raise \[control\] max_tracking_error_deg in "
        + source,
        str(error),
    ), str(error)
    assert (error.joint, error.limit_deg) == ("outer", 10.0)
    assert abs(error.measured_deg - error.planned_deg) > 10
    assert 0.3 < error.t < 0.81  # blocked at 0.3 s, before the first move ends (0.81 s)
    _check_tripped(error, log, joint=0, limit_deg=10.0)
    # Stopped where the joints are: the goal is the present position.
    assert backend.goal == backend.read().position


def test_servo_that_stops_taking_goals_stops_the_run(tmp_path: Path) -> None:
    """The middle servo deaf from 3.5 s (before the pitch at 4.2 s): named, the log complete."""
    cfg = load_config()
    log = tmp_path / "deaf.csv"
    result, error, _ = run(DeafServo(joint=1, at=3.5), cfg, "basic", log)
    assert result is None and error is not None
    assert str(error).startswith("tracking: joint middle (servo 2) at ")
    assert error.joint == "middle"
    assert 3.5 < error.t < 5.0
    _check_tripped(error, log, joint=1, limit_deg=10.0)


def test_tight_limit_trips_at_once(tmp_path: Path) -> None:
    path = config_with(tmp_path, "max_tracking_error_deg = 0.01")
    cfg = load_config(path)
    log = tmp_path / "tight.csv"
    result, error, _ = run(MujocoBackend(period=PERIOD), cfg, "basic", log)
    assert result is None and error is not None
    assert error.t <= 0.1, error.t
    assert str(error).endswith(f"raise [control] max_tracking_error_deg in {path}")
    # Angles to a tenth of the limit or better: 0.0154°, not 0.0°.
    assert re.search(r"the plan has -?\d+\.\d{4}° \(\d\.\d{4}° apart, limit 0\.01°\)", str(error))
    _check_tripped(error, log, joint=0, limit_deg=0.01)


def test_same_run_passes_a_limit_just_above_its_error(tmp_path: Path) -> None:
    """The guard's threshold is the limit: the basic tour's own worst joint error, plus a
    little, lets it through; minus a little stops it."""
    reference = tmp_path / "reference.csv"
    run(MujocoBackend(period=PERIOD), load_config(), "basic", reference)
    worst = max(max(joint_errors(r)) for r in rows_of(reference))
    above = load_config(config_with(tmp_path, f"max_tracking_error_deg = {worst * 1.01}"))
    result, error, _ = run(MujocoBackend(period=PERIOD), above, "basic", tmp_path / "a.csv")
    assert error is None and result is not None
    below = load_config(config_with(tmp_path, f"max_tracking_error_deg = {worst * 0.99}"))
    result, error, _ = run(MujocoBackend(period=PERIOD), below, "basic", tmp_path / "b.csv")
    assert result is None and error is not None


class NanOnce(MujocoBackend):
    """The sim, with one reading of the inner joint that is no number (at loop tick ``at``)."""

    def __init__(self, at: int) -> None:
        super().__init__(period=PERIOD)
        self.at, self.reads = at, 0

    def read(self):
        state = super().read()
        self.reads += 1
        if self.reads == self.at + 2:  # execute() reads once before its loop
            p0, p1, _ = state.position
            return type(state)(state.t, (p0, p1, math.nan), state.velocity, state.payload)
        return state


def test_a_reading_that_is_not_a_number_trips_the_guard(tmp_path: Path) -> None:
    cfg = load_config()
    backend = NanOnce(at=30)
    with backend:
        trajectory = plan(
            load_tour(ROOT / "config" / "tours" / "basic.toml"),
            cfg.motion_limits(),
            cfg.gimbal(),
            start_joints=backend.read().position,
        )
        backend.reads = 0
        with pytest.raises(TrackingError, match=r"^tracking: joint inner \(servo 3\) at nan°"):
            execute(trajectory, backend, cfg.gimbal(), tracking=TrackingGuard.from_config(cfg))


def test_gimbal_run_path_uses_the_configs_limit(tmp_path: Path) -> None:
    path = config_with(tmp_path, "max_tracking_error_deg = 0.01")
    with pytest.raises(TrackingError, match=re.escape(str(path))):
        run_tour(ROOT / "config" / "tours" / "basic.toml", path, log=tmp_path / "basic.csv")


class PushedPlant(MujocoPlant):
    """The emulator's MuJoCo physics; once ``push`` is set (from another thread), a hand turns
    the outer ring with ``push`` times its servo's stall torque, applied in the emulator's own
    thread. The servo stays healthy, torque on: no register tells."""

    push = 0.0

    def advance(self, now: float) -> None:
        if self.push:
            dof = self.gimbal.model.joint(JOINTS[0]).dofadr[0]
            self.gimbal.data.qfrc_applied[dof] = self.push * self.gimbal.servos[0].stall_torque_nm
        super().advance(now)


def _when_rows(log: Path, rows: int, action: Callable[[], object]) -> None:
    """Call ``action`` once the run log holds ``rows`` rows: by the run's own progress, not the
    wall clock, which a loaded machine stretches."""
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        if log.exists() and log.read_text().count("\n") > rows:  # the header is a line too
            action()
            return
        time.sleep(0.005)


def test_ring_turned_by_hand_stops_a_dynamixel_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same guard on the Dynamixel backend, through ``gimbal run`` against the emulator on
    the MuJoCo physics: 1 s into a 3 s hold (the log flushes every 50 rows) a hand turns the
    outer ring harder than its servo can hold; the run stops with one line naming the joint
    instead of ending "ok"."""
    cfg = load_config(GIMBAL_TOML)
    log = tmp_path / "run.csv"
    tour = tmp_path / "hold.toml"
    tour.write_text('[[waypoint]]\neuler = { seq = "ZYX", deg = [30, 0, 0] }\nhold = 3.0\n')
    plant = PushedPlant(cfg)
    with RecordingEmulator(servo_specs(cfg), plant=plant) as emu:
        pusher = threading.Thread(
            target=_when_rows, args=(log, 200, lambda: setattr(plant, "push", 1.2)), daemon=True
        )
        pusher.start()
        code = main(run_on_bus(tour, emu.port, log, "--rate", "100"))
        pusher.join(timeout=5.0)
    errors = [x for x in capsys.readouterr().err.splitlines() if x.startswith("gimbal run: error")]
    assert plant.push
    assert code != 0
    assert len(errors) == 1, errors  # one line (notes before it are not errors)
    assert re.search(
        r"tracking: joint outer( \(servo 1\))? at .*limit 10°.*blocked ring", errors[0]
    ), errors[0]
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    ended = meta["ended"]
    assert ended["status"] == "fault"
    assert ended["reason"].startswith("tracking error: joint outer ")
    rows = rows_of(log)
    assert meta["rows"] == len(rows) > 200
    assert [round(r["t"] / PERIOD) for r in rows] == list(range(len(rows)))
    assert joint_errors(rows[-1])[0] > 10
    assert all(max(joint_errors(r)) <= 10 for r in rows[:-1])
    # Held where they stood: the last goal each servo got is a position it passed through
    # between the hold's read (its request's arrival) and the goal's arrival: the hold reads,
    # then writes what it read. The outer ring, still pushed, moves on meanwhile, by however
    # long a loaded host takes (2.5° seen with both cores busy), so no fixed bound will do.
    for i in (1, 2, 3):
        last = emu.events("goal", i)[-1]
        read = [e for e in emu.events("hw_read", i) if e.t <= last.t][-1]
        lo, hi = sorted((read.present, last.present))
        assert lo - 2 <= last.value <= hi + 2, (last, read)
