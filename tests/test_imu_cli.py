"""``gimbal imu`` and ``gimbal emulate --physics --imu``: through pyserial on real ptys."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller.cli import main
from sim.imu_emulator import ImuEffects, ImuEmulator
from tests.helpers import from_scipy
from tests.interruptible import command

ROOT = Path(__file__).resolve().parent.parent
LINE = re.compile(
    r"q = \[(-?\d\.\d{4}), (-?\d\.\d{4}), (-?\d\.\d{4}), (-?\d\.\d{4})\]  "
    r"ZYX yaw +(-?\d+\.\d\d)°  pitch +(-?\d+\.\d\d)°  roll +(-?\d+\.\d\d)°  \(age \d+ ms\)"
    r"(?:  calib sys (\d) gyro (\d) accel (\d) mag (\d))?"
)
ANGLES = [30.0, 10.0, -20.0]  # yaw, pitch, roll [°]
STILL = tuple(from_scipy(Rotation.from_euler("ZYX", ANGLES, degrees=True).as_quat()))


def _kill(proc: subprocess.Popen) -> None:
    """No child outlives its test, whatever went wrong (a leftover loads every later test)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("sensor", ["bno08x-rvc", "bno055"])
def test_once_prints_one_line_of_the_sensors_orientation(sensor, capsys):
    # A BNO055 part-way through its own calibration: sys 3, gyro 3, accel 1, mag 0.
    effects = ImuEffects(calibration=0b11_11_01_00)
    with ImuEmulator(sensor, lambda t: STILL, effects) as emu:
        assert main(["imu", "--port", emu.port, "--sensor", sensor, "--once"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1
    m = LINE.fullmatch(out[0])
    assert m, out[0]
    q = np.array([float(v) for v in m.groups()[:4]])
    assert np.abs(np.abs(q @ np.array(STILL)) - 1) < 1e-3 and abs(q[0] - STILL[0]) < 2e-4
    assert np.allclose([float(v) for v in m.groups()[4:7]], ANGLES, atol=0.02)
    # Its calibration status as the sensor reports it (a BNO08x in RVC mode has none to say).
    calib = m.groups()[7:]
    assert calib == (("3", "3", "1", "0") if sensor == "bno055" else (None,) * 4)


def test_a_silent_port_is_one_line_naming_it(capsys):
    emu = ImuEmulator("bno08x-rvc", lambda t: STILL)
    emu.go_silent()  # before it starts: not one frame
    with emu:
        assert main(["imu", "--port", emu.port, "--once"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"gimbal imu: error: IMU bno08x-rvc on {emu.port}: no bytes at all")


def test_continuous_until_ctrl_c_with_what_was_skipped(tmp_path):
    effects = ImuEffects(corrupt=0.2, seed=1)
    with ImuEmulator("bno08x-rvc", lambda t: STILL, effects) as emu:
        proc = subprocess.Popen(
            command("controller.cli", "imu", "--port", emu.port),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        assert proc.stdout is not None
        try:
            lines = [proc.stdout.readline() for _ in range(5)]  # ten a second: half a second
            time.sleep(0.2)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
        finally:
            _kill(proc)
    assert proc.returncode == 130
    assert all(LINE.fullmatch(x.strip()) for x in lines + out.splitlines()), lines
    assert re.search(r"seen \d+ bad checksums", err), err
    assert err.strip().endswith("gimbal imu: interrupted")


def test_emulate_physics_imu_serves_the_payload_through_its_mounting(tmp_path):
    proc = subprocess.Popen(
        [
            *command("controller.cli"),
            "emulate",
            "--physics",
            "--imu",
            "bno08x-rvc",
            "--imu-mount",
            "90,0,0",
            "--imu-yaw",
            "-30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        proc.stdout.readline()
        banner = proc.stdout.readline()
        port = re.search(r"IMU bno08x-rvc on (\S+);", banner)
        assert port, banner
        done = subprocess.run(
            [sys.executable, "-m", "controller.cli", "imu", "--port", port.group(1), "--once"],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        finally:
            _kill(proc)
    m = LINE.fullmatch(done.stdout.strip())
    assert m, (done.stdout, done.stderr)
    # The gimbal at rest at zero: q_z(−30°) · 1 · q_z(90°), a 60° heading.
    assert np.allclose([float(v) for v in m.groups()[4:7]], [60.0, 0.0, 0.0], atol=0.5)


def test_emulate_imu_needs_physics(capsys):
    assert main(["emulate", "--imu", "bno055"]) == 2
    assert "--imu: the IMU measures the MuJoCo gimbal's payload: add --physics" in (
        capsys.readouterr().err
    )


def test_emulate_imu_flags_are_checked(capsys):
    with pytest.raises(SystemExit):
        main(["emulate", "--physics", "--imu", "bno055", "--imu-drop", "1.5"])
    assert "expected a probability from 0 to 1" in capsys.readouterr().err


def test_the_standalone_emulator_serves_a_still_imu_until_ctrl_c():
    proc = subprocess.Popen(
        command("sim.imu_emulator", "bno055"),
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        assert main(["imu", "--port", port, "--sensor", "bno055", "--once"]) == 0
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            assert proc.wait(timeout=10) == 0
        finally:
            _kill(proc)
    bad = subprocess.run(
        [sys.executable, "-m", "sim.imu_emulator", "mpu6050"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "usage: python -m sim.imu_emulator" in bad.stderr
