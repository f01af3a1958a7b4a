"""Tracking on the real MuJoCo model: every shipped tour, default config, judged from the run log.

Each tour runs once (module fixture) through ``controller.session.run_tour`` with a CSV log in a
temporary folder; the tests read that CSV back with the ``csv`` module and recompute every figure
from its columns: the geodesic error between the plan (``plan_*``) and the payload's true
orientation (``achieved_*``, MuJoCo's framequat sensor) with ``controller.quaternion.angle``, and
the FK of the measured joints with this file's own quaternion product (``tests.helpers``), so
neither the loop's own statistics nor ``controller.gimbal`` judge themselves.

Bounds (degrees):

- while moving: RMS <= 0.5°, max <= 1.5° (the project's tracking target);
- at rest after the settle time: the P-only friction dead band, derived from the servo model in
  ``dead_band_deg`` below;
- FK of the measured joints vs the payload sensor: the joint reading's quantisation only.

Two tests show these bounds can fail: limits beyond what the servo model can do, and the loop
without its lead compensation.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from controller import quaternion as quat
from controller.config import DEFAULT_CONFIG, GimbalConfig, load_config
from controller.loop import execute
from controller.planner import Trajectory, plan
from controller.registry import open_backend
from controller.runlog import COLUMNS
from controller.session import Outcome, lead_for, run_tour
from controller.tour import Tour, load_tour
from sim.model import servo_model
from tests.helpers import axis_angle_quaternion, hamilton

ROOT = Path(__file__).resolve().parent.parent
TOURS = ("basic", "composition", "gimbal_lock", "antipodal", "belt_trick")
SETTLE = 0.5  # run_tour's default settle time [s]
TICK_DEG = 360 / 4096  # one encoder tick, 0.088° [°]

RMS_MOVING_DEG = 0.5
MAX_MOVING_DEG = 1.5


def dead_band_deg(cfg: GimbalConfig) -> float:
    """Where the gimbal may come to rest [°], from the servo model (``sim.model.ServoModel``).

    The factory firmware's position loop is P-only (Position I Gain 0): below saturation the
    servo is a torsion spring of stiffness k = (K/R) · V_supply · (P duty per rad) [N m/rad].
    Near the goal nothing but that spring fights the gearbox's Coulomb friction F, so the joint
    stops anywhere the spring torque k·|e| no longer exceeds F: |e| <= F / k. There is no
    integral term to pull it the rest of the way. Add one encoder tick (0.088°) for quantisation:
    the goal is rounded to a whole tick and the reading is too (half a tick each).
    For the XL430-W250 at 12 V: F = 0.0225 N m, k = 5.52 N m/rad, F/k = 0.233°, bound 0.321°.

    The bound is per joint, and the checks below apply it per joint (meas vs plan). The payload's
    error combines the three joints' errors vectorially, up to √3 times one joint's worst case at
    orthogonal axes; the checks apply the per-joint number to the payload too, as the project's
    stated tolerance. The logs show about half of it (table in the test report).
    """
    worst = 0.0
    for joint in cfg.joints:
        model = servo_model(joint.servo)
        worst = max(worst, model.coulomb_friction_nm / model.stiffness(cfg.sim.supply_voltage))
    return math.degrees(worst) + TICK_DEG


# FK of the measured joints vs the payload sensor: they differ only by the reading's rounding,
# at most half a tick per joint, and three joint errors add at most linearly (unit axes).
FK_QUANTISATION_DEG = 3 * TICK_DEG / 2


# --------------------------------------------------------------------------------------------
# One run per tour, read back from its files
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    name: str
    tour: Tour
    cfg: GimbalConfig
    outcome: Outcome
    header: list[str]
    log: dict[str, np.ndarray]
    sidecar: dict

    @property
    def trajectory(self) -> Trajectory:
        return self.outcome.trajectory

    def quats(self, prefix: str) -> np.ndarray:
        return np.stack([self.log[f"{prefix}_{c}"] for c in "wxyz"], axis=1)

    def joints_deg(self, prefix: str) -> np.ndarray:
        return np.stack([self.log[f"{prefix}_{j}"] for j in range(3)], axis=1)

    def error_deg(self) -> np.ndarray:
        """Geodesic angle plan vs payload sensor, per row, recomputed from the columns."""
        return np.degrees(quat.angle(self.quats("plan"), quat.normalize(self.quats("achieved"))))


def read_csv_log(path: Path) -> tuple[list[str], dict[str, np.ndarray]]:
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader]
    data = np.asarray(rows, dtype=np.float64)
    assert data.ndim == 2 and data.shape[1] == len(header), f"ragged log {path}"
    return header, {name: data[:, i] for i, name in enumerate(header)}


def run_and_read(
    tour_path: Path, log_path: Path, config: Path | str = DEFAULT_CONFIG, name: str = ""
) -> Run:
    outcome = run_tour(tour_path, config=config, log=log_path, settle=SETTLE)
    header, log = read_csv_log(log_path)
    sidecar = json.loads(log_path.with_suffix(".csv.json").read_text())
    return Run(
        name or tour_path.stem,
        load_tour(tour_path),
        load_config(config),
        outcome,
        header,
        log,
        sidecar,
    )


@pytest.fixture(scope="module", params=TOURS)
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Run:
    name = request.param
    folder = tmp_path_factory.mktemp(f"tour_{name}")
    return run_and_read(ROOT / "config" / "tours" / f"{name}.toml", folder / f"{name}.csv")


def _moving(run: Run) -> np.ndarray:
    """Rows inside a planned move (the plan's own segment index per row, from the log)."""
    kinds = np.array([s.kind for s in run.trajectory.segments])
    segment = run.log["segment"].astype(int)
    return kinds[segment] == "move"


# --------------------------------------------------------------------------------------------
# The log itself
# --------------------------------------------------------------------------------------------


def test_tracking_log_is_complete_and_finite(run: Run) -> None:
    assert run.header == list(COLUMNS)
    t = run.log["t"]
    n = len(t)
    period = 1.0 / run.cfg.rate_hz
    # One row per tick from t = 0, through the plan and the settle time.
    assert n == run.outcome.result.ticks == run.sidecar["rows"]
    assert n == math.ceil((run.trajectory.duration + SETTLE) / period) + 1
    np.testing.assert_allclose(t, np.arange(n) * period, rtol=0, atol=1e-6)
    assert np.all(np.diff(t) > 0)
    # Stability: the run completed (MujocoBackend raises SimulationError on any MuJoCo warning
    # or non-finite state) and nothing in the log is NaN or infinite.
    for name, column in run.log.items():
        assert np.isfinite(column).all(), f"{run.name}: non-finite values in column {name}"
    # Quaternion columns are unit quaternions.
    for prefix in ("plan", "achieved", "fk"):
        np.testing.assert_allclose(np.linalg.norm(run.quats(prefix), axis=1), 1.0, atol=1e-7)


def test_tracking_sidecar_has_tour_config_versions_and_ok(run: Run) -> None:
    side = run.sidecar
    assert Path(side["tour"]["source"]).name == f"{run.name}.toml"
    assert len(side["tour"]["parsed"]["waypoints"]) == len(run.tour.waypoints)
    assert side["config"]["rate_hz"] == run.cfg.rate_hz
    assert [j["servo"] for j in side["config"]["joints"]] == list(run.cfg.servo_models)
    assert side["versions"]["mujoco"] not in ("", "?", "not installed")
    assert side["versions"]["numpy"] == np.__version__
    assert side["backend"] == "sim"
    assert side["ended"]["status"] == "ok"
    # The reported summary is the one the log shows.
    reported = side["ended"]["result"]
    err = run.error_deg()
    assert math.isclose(reported["max_err_deg"], err[1:].max(), abs_tol=1e-5)
    assert reported["ticks"] == len(err)


# --------------------------------------------------------------------------------------------
# Tracking
# --------------------------------------------------------------------------------------------


def test_tracking_error_while_moving(run: Run) -> None:
    err = run.error_deg()
    # The logged err_deg column is the same angle (to the 9 digits the CSV keeps).
    np.testing.assert_allclose(run.log["err_deg"], err, rtol=0, atol=1e-5)
    moving = _moving(run)
    assert moving.sum() > 50, "no moves in the tour?"
    rms = float(np.sqrt(np.mean(err[moving] ** 2)))
    worst = float(err[moving].max())
    at = float(run.log["t"][moving][np.argmax(err[moving])])
    assert rms <= RMS_MOVING_DEG, f"{run.name}: RMS error while moving {rms:.3f}°"
    assert worst <= MAX_MOVING_DEG, f"{run.name}: max error while moving {worst:.3f}° at t={at}"
    # Holds and settling are not worse than moves.
    assert err.max() <= MAX_MOVING_DEG


def test_tracking_result_agrees_with_the_log(run: Run) -> None:
    """The loop's RunResult (printed by the CLI) is what the log shows; tick 0 is not counted."""
    err = run.error_deg()[1:]
    segment = run.log["segment"].astype(int)[1:]
    r = run.outcome.result
    assert r.status == "ok"
    assert math.isclose(r.rms_err_deg, float(np.sqrt(np.mean(err**2))), abs_tol=1e-5)
    assert math.isclose(r.max_err_deg, float(err.max()), abs_tol=1e-5)
    assert math.isclose(r.final_err_deg, float(err[-1]), abs_tol=1e-5)
    assert len(r.segments) == len(run.trajectory.segments)
    for report in r.segments:
        rows = err[segment == report.index]
        assert rows.size, f"segment {report.index} has no rows"
        assert math.isclose(report.max_err_deg, float(rows.max()), abs_tol=1e-5)
        assert math.isclose(report.final_err_deg, float(rows[-1]), abs_tol=1e-5)


def test_tracking_settles_within_the_friction_dead_band(run: Run) -> None:
    bound = dead_band_deg(run.cfg)
    t = run.log["t"]
    settled = t >= run.trajectory.duration + SETTLE - 0.2
    assert settled.sum() >= 19
    err = run.error_deg()[settled]
    assert err.max() <= bound, f"{run.name}: settled error {err.max():.3f}° > {bound:.3f}°"
    joint_err = np.abs(run.joints_deg("meas") - run.joints_deg("plan"))[settled]
    assert joint_err.max() <= bound, f"{run.name}: settled joint error {joint_err.max(0)}°"


def test_tracking_final_orientation_is_the_last_waypoint(run: Run) -> None:
    bound = dead_band_deg(run.cfg)
    target = np.asarray(run.tour.waypoints[-1].q)
    final = quat.normalize(run.quats("achieved")[-1])
    off = math.degrees(float(quat.angle(target, final)))
    assert off <= bound, f"{run.name}: ends {off:.3f}° from its last waypoint (> {bound:.3f}°)"
    # The plan itself ends exactly there.
    assert math.degrees(float(quat.angle(target, run.quats("plan")[-1]))) < 1e-5


def test_tracking_measured_joints_stay_in_range(run: Run) -> None:
    meas = run.joints_deg("meas")
    for j, joint in enumerate(run.cfg.joints):
        lo, hi = (math.degrees(v) for v in joint.range)
        assert meas[:, j].min() >= lo and meas[:, j].max() <= hi, (
            f"{run.name}: joint {j + 1} ({joint.name}) spans [{meas[:, j].min():.2f}, "
            f"{meas[:, j].max():.2f}]°, outside its range [{lo:g}, {hi:g}]°"
        )


def _fk_zyx(joints_deg: np.ndarray, cfg: GimbalConfig) -> np.ndarray:
    """q = q_1(θ1) q_2(θ2) q_3(θ3) about the configured axes, with the helpers' own product."""
    out = np.tile([1.0, 0.0, 0.0, 0.0], (len(joints_deg), 1))
    for j, joint in enumerate(cfg.joints):
        step = np.array(
            [axis_angle_quaternion(joint.axis, a) for a in np.radians(joints_deg[:, j])]
        )
        out = hamilton(out, step)
    return out


def test_tracking_payload_sensor_is_fk_of_the_joints(run: Run) -> None:
    """MuJoCo's framequat and FK of the measured joints agree up to the reading's rounding."""
    fk_mine = _fk_zyx(run.joints_deg("meas"), run.cfg)
    # The loop's FK column is the same FK (an independent product; meas is logged in degrees).
    assert np.degrees(quat.angle(fk_mine, run.quats("fk"))).max() < 1e-5
    gap = np.degrees(quat.angle(fk_mine, quat.normalize(run.quats("achieved"))))
    assert gap.max() <= FK_QUANTISATION_DEG, f"{run.name}: FK vs sensor up to {gap.max():.3f}°"
    # And it is not identically zero: the sensor is a separate measurement, not a copy of FK.
    assert gap.max() > 1e-4
    np.testing.assert_allclose(
        run.log["fk_err_deg"],
        np.degrees(quat.angle(run.quats("plan"), run.quats("fk"))),
        rtol=0,
        atol=1e-5,
    )


# --------------------------------------------------------------------------------------------
# The bounds can fail
# --------------------------------------------------------------------------------------------


def _edited_config(tmp_path: Path, edits: dict[str, str]) -> Path:
    """The default config with text substitutions (each must apply), written to tmp_path."""
    text = DEFAULT_CONFIG.read_text()
    for pattern, replacement in edits.items():
        text, n = re.subn(pattern, replacement, text)
        assert n, f"config edit {pattern!r} did not apply"
    path = tmp_path / "gimbal.toml"
    path.write_text(text)
    return path


def test_tracking_bound_is_violated_beyond_the_servo_model(tmp_path: Path) -> None:
    """Joint limits near the XL430's no-load speed (61 rpm = 366°/s at 12 V) and accelerations
    of 20000°/s²: the planner obeys them, the servo's P loop cannot, and the error shows it (3.9°
    on the printed gimbal's model; 5.9° on the heavier plain rings it replaced)."""
    config = _edited_config(
        tmp_path,
        {
            r"max_velocity_deg_s = 120": "max_velocity_deg_s = 335",
            r"max_acceleration_deg_s2 = 600": "max_acceleration_deg_s2 = 20000",
            r"max_angular_velocity_deg_s = 90": "max_angular_velocity_deg_s = 1000",
            r"max_angular_acceleration_deg_s2 = 360": "max_angular_acceleration_deg_s2 = 20000",
        },
    )
    fast = run_and_read(ROOT / "config" / "tours" / "basic.toml", tmp_path / "fast.csv", config)
    assert max(max(s.peak_joint_speed) for s in fast.trajectory.segments) > math.radians(300)
    err = fast.error_deg()
    worst = float(err[_moving(fast)].max())
    assert worst > 2 * MAX_MOVING_DEG, f"max error {worst:.3f}° did not break the bound"
    # ... and it is reported: by the loop's result and in the sidecar.
    assert fast.outcome.result.max_err_deg > 2 * MAX_MOVING_DEG
    assert fast.sidecar["ended"]["result"]["max_err_deg"] > 2 * MAX_MOVING_DEG


def _run_basic_with_lead(lead: tuple[float, float, float]) -> np.ndarray:
    """The basic tour through execute() directly; the per-row error, recomputed from rows."""
    cfg = load_config()
    gimbal = cfg.gimbal()
    tour = load_tour(ROOT / "config" / "tours" / "basic.toml")
    rows: list[tuple] = []

    class Rows:  # the loop's log interface, kept in memory
        extra = ()  # no readings beyond position

        def row(self, values: tuple) -> None:
            rows.append(values)

        def finish(self, status: str, **info: object) -> None:
            pass

    with open_backend("sim", cfg, 1.0 / cfg.rate_hz) as device:
        trajectory = plan(tour, cfg.motion_limits(), gimbal, start_joints=device.read().position)
        execute(trajectory, device, gimbal, Rows(), lead=lead)  # type: ignore[arg-type]
    data = np.asarray(rows, dtype=np.float64)
    plan_q = data[:, COLUMNS.index("plan_w") : COLUMNS.index("plan_z") + 1]
    got_q = data[:, COLUMNS.index("achieved_w") : COLUMNS.index("achieved_z") + 1]
    return np.degrees(quat.angle(plan_q, got_q))


def test_tracking_lead_compensation_matters() -> None:
    """The P loop trails a moving goal by τ·θ̇ (τ = 42 ms for the XL430 at 12 V): without the
    lead the error while moving is several times larger and breaks the bound."""
    cfg = load_config()
    lead = lead_for(cfg)
    assert all(0.02 < tau < 0.08 for tau in lead)
    with_lead = _run_basic_with_lead(lead).max()
    without = _run_basic_with_lead((0.0, 0.0, 0.0)).max()
    assert with_lead <= MAX_MOVING_DEG
    assert without > MAX_MOVING_DEG
    assert without > 3 * with_lead, f"lead: {with_lead:.3f}°, none: {without:.3f}°"
