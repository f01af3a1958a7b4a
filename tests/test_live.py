"""``gimbal live``: one command a line, each move planned and run at once, the product printed as
the composition it is, refusals in one line with nothing moved; piped and on the bus."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller.config import load_config
from controller.live import Live, LiveError
from tests.dxl_helpers import GIMBAL_TOML
from tests.emulator_process import EmulatorProcess
from tests.helpers import geodesic_angle

ROOT = Path(__file__).resolve().parent.parent


def _q(line: str) -> np.ndarray:
    """The quaternion of a line ``q = [w, x, y, z]`` (or ``measured ... q = [...]``)."""
    match = re.search(r"q = \[([^\]]+)\]", line)
    assert match, line
    return np.array([float(v) for v in match.group(1).split(",")])


def _scipy_q(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


@pytest.fixture(scope="module")
def live():
    with Live(backend="sim") as gimbal:
        yield gimbal


def test_world_turns_multiply_on_the_left_body_turns_on_the_right(live):
    live.go("home")
    lines = live.go("z 45")
    assert lines[0] == "q = q_z(45°)"
    world = live.go("x 90")
    assert world[0] == "q = q_x(90°) · q_z(45°)"
    expected = Rotation.from_euler("x", 90, degrees=True) * Rotation.from_euler(
        "z", 45, degrees=True
    )
    assert geodesic_angle(_q(world[1]), _scipy_q(expected)) < 1e-3  # four decimals printed
    live.go("home")
    live.go("z 45")
    body = live.go("body x 90")
    assert body[0] == "q = q_z(45°) · q_x(90°)"
    expected = Rotation.from_euler("z", 45, degrees=True) * Rotation.from_euler(
        "x", 90, degrees=True
    )
    assert geodesic_angle(_q(body[1]), _scipy_q(expected)) < 1e-3
    measured = body[2]
    assert measured.startswith("measured (payload) q = [")
    error = float(re.search(r"], ([\d.]+)° from the target", measured).group(1))
    assert error < 1.0
    assert geodesic_angle(_q(measured), _scipy_q(expected)) < np.radians(1.0)


def test_absolute_forms_match_the_reference(live):
    cases = {
        "euler ZYX 30 20 10": Rotation.from_euler("ZYX", [30, 20, 10], degrees=True),
        "axis 1 1 0 120": Rotation.from_rotvec(np.radians(120) * np.array([1, 1, 0]) / np.sqrt(2)),
        "rotvec 0 0 90": Rotation.from_rotvec([0, 0, np.pi / 2]),
        "quat 1 0 0 0": Rotation.identity(),
    }
    for command, reference in cases.items():
        lines = live.go(command)
        assert geodesic_angle(_q(lines[1]), _scipy_q(reference)) < 1e-3, command
        assert geodesic_angle(_q(lines[2]), _scipy_q(reference)) < np.radians(1.0), command


def test_a_refusal_moves_nothing_and_offers_the_joint_move_that_works(live):
    live.go("joints 500 0 0")  # the outer ring wound up near the end of its ±540°
    before = live.where()[0]
    with pytest.raises(LiveError) as info:
        live.go("z 90")  # the SLERP would wind it on to 590°
    message = str(info.value)
    assert "\n" not in message
    assert "joint 1 (outer) past the +540° end of its range [-540°, 540°]" in message
    hint = re.search(r"`(joints [-\d. ]+)`", message)
    assert hint, message
    assert live.where()[0] == before  # nothing moved
    lines = live.go(hint.group(1))
    target = _scipy_q(Rotation.from_euler("z", 590, degrees=True))
    assert geodesic_angle(_q(lines[2]), target) < np.radians(1.0)
    live.go("joints 0 0 0")


@pytest.mark.parametrize(
    "command, pattern",
    [
        ("foo", r"unknown command 'foo'"),
        ("x 1e999", r"expected \"<axis> <degrees>\""),
        ("quat 1 1 0 0", r"key 'quat': expected a unit quaternion"),
        ("joints 0 200 0", r"joint 2 \(middle\) at 200\.0° is outside its range"),
        ("axis 1 0 0", r"expected axis x y z deg \(4 numbers\), got 3"),
        ("euler ZYQ 1 2 3", r"key 'euler.seq'"),
        ("frame sideways", r"frame: expected world or body"),
    ],
)
def test_bad_commands_are_refused_in_one_line(live, command, pattern):
    with pytest.raises(LiveError, match=pattern) as info:
        live.go(command)
    assert "\n" not in str(info.value)


def test_undo_goes_back_to_the_target_before(live):
    live.go("home")
    live.go("z 30")
    live.go("y 20")
    lines = live.go("undo")
    assert lines[0] == "q = q_z(30°)"
    assert live.go("undo")[0] == "q = 1 (home)"


def test_a_piped_session_runs_to_the_end_of_its_input(tmp_path):
    logs = tmp_path / "live"
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "live", "--log-dir", str(logs)],
        input="z 45\nbody x 90\nnonsense\nwhere\nhome\n",
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "live> z 45\nq = q_z(45°)\n" in out
    assert "q = q_z(45°) · q_x(90°)" in out
    assert "refused: `nonsense`: unknown command 'nonsense'" in out
    assert out.rstrip().splitlines()[-1].startswith("measured (payload) q = [1.0000")
    assert proc.stderr == ""
    # Each move is a run log of its own, as `gimbal run` writes one, naming its command.
    import json

    from controller.lessons.replay import read_run_log

    assert f"each move is logged as {logs}/001.csv" in out
    assert sorted(p.name for p in logs.glob("*.csv")) == ["001.csv", "002.csv", "003.csv"]
    commands = [
        json.loads((logs / f"00{k}.csv.json").read_text())["live"]["command"] for k in (1, 2, 3)
    ]
    assert commands == ["z 45", "body x 90", "home"]
    second = read_run_log(logs / "002.csv")
    end = np.array([second[f"plan_{c}"][-1] for c in "wxyz"])
    expected = _scipy_q(
        Rotation.from_euler("z", 45, degrees=True) * Rotation.from_euler("x", 90, degrees=True)
    )
    assert geodesic_angle(end, expected) < 1e-4  # the log's plan ends at the command's target
    assert second["err_deg"][-1] < 0.5


@pytest.mark.watchdog  # the servos' real 100 ms Bus Watchdog
def test_live_on_the_bus_holds_between_commands_without_tripping_the_watchdog():
    cfg = load_config(GIMBAL_TOML)
    with EmulatorProcess([]) as emu:
        with Live(backend="dynamixel", config=cfg, port=emu.port) as live:
            first = live.go("z 30")
            with live.waiting():  # a person thinking: longer than the watchdog
                time.sleep(0.35)
                held = emu.command("state")["servos"]
            second = live.go("x 20")
        released = emu.command("state")["servos"]
    assert {k: s["torque"] for k, s in held.items()} == {"1": 1, "2": 1, "3": 1}
    assert "FK of the servos" in first[2] and "FK of the servos" in second[2]
    expected = Rotation.from_euler("x", 20, degrees=True) * Rotation.from_euler(
        "z", 30, degrees=True
    )
    assert geodesic_angle(_q(second[2]), _scipy_q(expected)) < np.radians(1.0)
    assert {k: s["torque"] for k, s in released.items()} == {"1": 0, "2": 0, "3": 0}  # on_exit


def test_live_in_the_classroom_view_shows_each_move_and_its_numbers(monkeypatch):
    """With ``web``, one view for the session: each command is its label, and the overlay
    follows the move (planned q ending at the command's target, the joints, the error)."""
    from sim.web_view import WebView

    labels: list[str | None] = []
    overlays: list[tuple[str, ...]] = []
    set_label, set_overlay = WebView.set_label, WebView.set_overlay

    def record_label(self, text):  # type: ignore[no-untyped-def]
        set_label(self, text)
        labels.append(self.label)

    def record_overlay(self, lines):  # type: ignore[no-untyped-def]
        set_overlay(self, lines)
        overlays.append(self.overlay)

    monkeypatch.setattr(WebView, "set_label", record_label)
    monkeypatch.setattr(WebView, "set_overlay", record_overlay)
    with Live(backend="sim", web={"realtime": False}) as live:
        first = live.go("z 40")
        view = live._web
        live.go("x 30")
        assert live._web is view  # the same server for the session
    assert labels == ["live: z 40", "live: x 30"]
    assert len(overlays) > 10 and all(o[0].startswith("t = ") for o in overlays)
    expected = _scipy_q(Rotation.from_euler("z", 40, degrees=True))
    last_of_first = [o for o in overlays if "yaw 40.0°" in o[2]]
    assert last_of_first, overlays
    assert geodesic_angle(_q(last_of_first[-1][1].replace(" planned", "")), expected) < 2e-4
    assert geodesic_angle(_q(first[1]), expected) < 2e-4
