"""``gimbal compose``: a sequence and its reverse on the MuJoCo model; bad turns in one line."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller import quaternion as quat
from controller.cli import main
from controller.lessons.compose import compose_lab
from controller.lessons.lab import Lab
from tests.helpers import geodesic_angle
from tests.test_lessons import assert_picture

ROOT = Path(__file__).resolve().parent.parent


def test_compose_cli_renders_both_poses_and_prints_the_angle(tmp_path: Path) -> None:
    """In a subprocess: rendering needs MUJOCO_GL chosen before mujoco is first imported."""
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "compose",
            "x 90",
            "y 90",
            "--quick",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env=env,
    )
    if "rendering the model failed" in done.stderr:
        pytest.skip("no headless GL here")
    assert done.returncode == 0, done.stderr
    m = re.search(r"angle between q_A and q_B: library ([\d.]+)°, measured ([\d.]+)°", done.stdout)
    assert m, done.stdout
    library, measured = float(m[1]), float(m[2])
    assert library == pytest.approx(120.0, abs=1e-3)
    assert abs(measured - library) < 0.5  # the tracking tolerance
    assert "q_A = q_y(90°) q_x(90°)" in done.stdout and "q_B = q_x(90°) q_y(90°)" in done.stdout
    assert "Euler ZYX" in done.stdout and "rotation vector" in done.stdout
    assert_picture(tmp_path / "compose.png")
    assert_picture(tmp_path / "compose-axes.png")


@pytest.mark.parametrize(
    ("turns", "frame"), [(["z 90", "x 45", "y 30"], "body"), (["x 90", "-z 45"], "world")]
)
def test_compose_lab_measures_the_predicted_angle(
    tmp_path: Path, turns: list[str], frame: str
) -> None:
    r = compose_lab(Lab(tmp_path, quick=True), turns, frame, render=False)
    assert r.ok, [c for c in r.checks if not c.ok]
    from controller.tour import compose_elementary

    qa, qb = compose_elementary(turns, frame), compose_elementary(turns[::-1], frame)
    predicted = math.degrees(float(geodesic_angle(qa, qb)))
    assert r.values["angle_deg"] == pytest.approx(predicted, abs=1e-9)
    assert abs(r.values["measured_angle_deg"] - predicted) < 0.5


def test_compose_commuting_turns_end_in_the_same_pose(tmp_path: Path) -> None:
    r = compose_lab(Lab(tmp_path, quick=True), ["z 30", "z 60"], render=False)
    assert r.values["angle_deg"] == pytest.approx(0.0, abs=1e-9)
    assert r.values["measured_angle_deg"] < 0.5
    assert any("the same product both ways round" in line for line in r.lines)


def test_compose_world_vs_body_products(tmp_path: Path) -> None:
    """World: later turn on the left; body: on the right (independent check of the lab's q_A)."""
    r = compose_lab(Lab(tmp_path, quick=True), ["x 90", "z 90"], "body", render=False)
    qx = quat.from_axis_angle([1, 0, 0], np.pi / 2)
    qz = quat.from_axis_angle([0, 0, 1], np.pi / 2)
    text = "\n".join(r.lines)
    assert "q_A = q_x(90°) q_z(90°)" in text
    want = quat.multiply(qx, qz)
    assert f"{want[0]:+.4f}, {want[1]:+.4f}, {want[2]:+.4f}, {want[3]:+.4f}" in text


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["compose", "x ninety"], 'got "x ninety"'),
        (["compose", "w 90"], 'got "w 90"'),
        (["compose", "x 90", "q 5"], "turn 2"),
        (["compose", "x 90", "--frame", "up"], "--frame: expected one of world, body"),
    ],
)
def test_compose_bad_arguments_are_one_line(
    capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("gimbal compose: error: ") and needle in err[0], err[0]
