"""The IMU on the sim: emulated on the model's payload, read through a real pty and pyserial in
lockstep with simulated time (``sim.imu_sim``), in ``gimbal run --imu SENSOR``.

The payload sensor is the truth here, so the IMU is judged against it exactly: its reading is
the payload through its noise, and its error against the plan differs from the payload's by at
most that noise (the triangle inequality of the geodesic distance).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller.session import run_tour
from tests.dxl_helpers import GIMBAL_TOML, SHORT_TOUR
from tests.helpers import from_scipy, geodesic_angle


def _log(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def _run(tmp_path: Path, sensor: str, imu_section: str = "", name: str = "run") -> dict:
    tour = tmp_path / "tour.toml"
    tour.write_text(SHORT_TOUR)
    cfg = tmp_path / "gimbal.toml"
    cfg.write_text(GIMBAL_TOML.read_text() + imu_section)
    outcome = run_tour(tour, cfg, imu=sensor, log=tmp_path / f"{name}.csv", settle=0.2)
    assert outcome.result.status == "ok"
    return _log(tmp_path / f"{name}.csv")


def _check_against_the_payload(log: dict) -> None:
    imu = np.column_stack([log[f"imu_{c}"] for c in "wxyz"])
    achieved = np.column_stack([log[f"achieved_{c}"] for c in "wxyz"])
    noise = np.degrees(geodesic_angle(imu, achieved))
    # The emulator's noise: 0.3° RMS (lockstep: each frame of the tick's own sim time).
    assert np.sqrt(np.mean(noise**2)) == pytest.approx(0.3, rel=0.15)
    assert np.all(log["imu_age_ms"] == 0.0)
    assert np.all(np.abs(log["imu_err_deg"] - log["err_deg"]) <= noise + 1e-9)


@pytest.mark.parametrize("sensor", ["bno08x-rvc", "bno055"])
def test_the_imu_sees_the_payload_through_its_noise(tmp_path, sensor):
    _check_against_the_payload(_run(tmp_path, sensor))
    meta = json.loads((tmp_path / "run.csv.json").read_text())
    assert meta["imu_seen"] == "no bad frames"
    # A BNO055 says how far its own calibration has come (the emulator's: all of it).
    expected = {"sys": 3, "gyro": 3, "accel": 3, "mag": 3} if sensor == "bno055" else None
    assert meta.get("imu_calibration") == expected


def test_a_calibrated_mounting_and_heading_are_taken_out(tmp_path):
    # The emulated sensor sits as the config says; the loop must undo exactly that.
    m = from_scipy(Rotation.from_euler("ZYX", [120, -35, 160], degrees=True).as_quat())
    section = (
        f'\n[imu]\nsensor = "bno08x-rvc"\nport = "/dev/ttyUSB1"\nworld_yaw_deg = 75\n'
        f"mounting = [{', '.join(f'{v:.12f}' for v in m)}]\n"
    )
    log = _run(tmp_path, "bno08x-rvc", section)
    _check_against_the_payload(log)
    assert np.sqrt(np.mean(log["imu_err_deg"] ** 2)) < 1.0  # not 100°: undone, not doubled


def test_lockstep_makes_the_run_repeatable(tmp_path):
    a = _run(tmp_path, "bno08x-rvc", name="a")
    b = _run(tmp_path, "bno08x-rvc", name="b")
    for c in ("imu_w", "imu_x", "imu_y", "imu_z", "imu_err_deg", "imu_age_ms"):
        assert np.array_equal(a[c], b[c]), c
    assert math.isfinite(a["imu_err_deg"].max())


def test_the_plot_shows_the_imus_error_beside_the_others(tmp_path):
    from PIL import Image

    from controller.plots import IMU_COLOUR

    tour = tmp_path / "tour.toml"
    tour.write_text(SHORT_TOUR)
    from matplotlib.colors import to_rgb

    brown = np.array(to_rgb(IMU_COLOUR)) * 255

    def pixels(imu: str | None) -> int:
        png = tmp_path / f"{imu}.png"
        run_tour(tour, GIMBAL_TOML, imu=imu, log=tmp_path / f"{imu}.csv", plot=png, settle=0.2)
        rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
        return int((np.abs(rgb - brown).sum(axis=2) < 30).sum())

    without, with_imu = pixels(None), pixels("bno08x-rvc")
    assert without < 20 and with_imu > 200  # (a stray pixel of anti-aliasing comes close)


def test_an_imu_that_falls_silent_mid_run_stops_it_and_the_log_says_so(tmp_path):

    from controller.config import ImuConfig, load_config
    from controller.errors import ImuError
    from controller.loop import execute
    from controller.planner import plan
    from controller.runlog import RunLog
    from controller.tour import loads_tour
    from sim.imu_sim import SimImu
    from sim.mujoco_backend import MujocoBackend

    cfg = load_config(GIMBAL_TOML)
    gimbal = cfg.gimbal()
    with MujocoBackend(0.01) as device, SimImu(device, "bno08x-rvc") as imu:
        traj = plan(loads_tour(SHORT_TOUR), cfg.motion_limits(), gimbal, start_joints=(0, 0, 0))

        def silence(t: float, total: float) -> None:  # every 50 ticks
            if t >= 1.0:
                imu.emulator.go_silent()

        log_path = tmp_path / "run.csv"
        with (
            RunLog(log_path, {}, extra=("imu",)) as log,
            pytest.raises(ImuError, match=r"bno08x-rvc on /dev/pts/\d+: silent for 1\d\d ms"),
        ):
            execute(
                traj,
                device,
                gimbal,
                log,
                progress=silence,
                on_tick=imu.tick,
                imu=(imu.sensor, ImuConfig("bno08x-rvc", "sim")),
            )
    rows = _log(log_path)
    assert 1.1 <= rows["t"][-1] <= 1.15  # 100 ms of silence after the last frame, then stopped
    assert rows["imu_age_ms"][-1] > 90
    sidecar = json.loads((tmp_path / "run.csv.json").read_text())
    assert sidecar["ended"]["status"] == "fault" and "silent" in sidecar["ended"]["error"]
