"""Step-through tours (``--step``): a pause before each move, holding the pose; Enter goes on, q
stops, piped lines work; on the bus the watchdog stays fed and the pause is no late tick."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.commands import step_prompt
from controller.config import load_config
from controller.dynamixel.backend import DynamixelBackend
from controller.loop import TrackingGuard, execute
from controller.planner import plan
from controller.runlog import RunLog
from controller.session import run_tour
from controller.tour import load_tour
from tests.dxl_helpers import GIMBAL_TOML, short_tour
from tests.emulator_process import EmulatorProcess

ROOT = Path(__file__).resolve().parent.parent
BASIC = ROOT / "config" / "tours" / "basic.toml"


def _moves(tour: Path) -> int:
    cfg = load_config()
    traj = plan(load_tour(tour), cfg.motion_limits(), cfg.gimbal())
    return sum(s.kind == "move" for s in traj.segments)


def test_a_stepped_run_in_sim_is_the_run_without_steps(tmp_path):
    """Simulated time stands still while a person reads: the log is the same, row for row."""
    moves = _moves(BASIC)
    said = io.StringIO()
    pause = step_prompt(io.StringIO("\n" * moves), said)
    stepped = run_tour(BASIC, log=tmp_path / "stepped.csv", pause=pause)
    plain = run_tour(BASIC, log=tmp_path / "plain.csv")
    assert said.getvalue().count("next: move to waypoint") == moves
    assert "(no more input" not in said.getvalue()
    assert (tmp_path / "stepped.csv").read_text() == (tmp_path / "plain.csv").read_text()
    assert stepped.result.ticks == plain.result.ticks


def test_piped_steps_that_run_out_run_the_rest_straight_through(tmp_path):
    said = io.StringIO()
    outcome = run_tour(BASIC, log=tmp_path / "run.csv", pause=step_prompt(io.StringIO("\n"), said))
    assert said.getvalue().count("next: move") == 2  # one answered, then the input ended
    assert "(no more input: running on)" in said.getvalue()
    assert outcome.result.max_err_deg < 1.0


def test_q_at_a_step_stops_the_run_like_ctrl_c(tmp_path):
    log = tmp_path / "run.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "run", str(BASIC), "--step", "--log", str(log)],
        input="\n\nq\n",
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.count("next: move to waypoint") == 3
    assert proc.stderr.strip().endswith("gimbal run: interrupted")
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    assert meta["ended"]["status"] == "stopped"


@pytest.mark.watchdog  # the servos' real 100 ms Bus Watchdog
def test_a_long_pause_on_the_bus_holds_with_torque_and_trips_no_watchdog(tmp_path):
    cfg = load_config(GIMBAL_TOML)
    tour = load_tour(short_tour(tmp_path))
    seen: list[dict] = []
    with EmulatorProcess([]) as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as backend:

        def slow_person(segment: object) -> None:
            time.sleep(0.35)  # three and a half watchdog periods
            seen.append(emu.command("state")["servos"])

        traj = plan(tour, cfg.motion_limits(), cfg.gimbal(), start_joints=backend.read().position)
        with RunLog(tmp_path / "run.csv", {}) as log:
            result = execute(
                traj,
                backend,
                cfg.gimbal(),
                log,
                settle=0.1,
                tracking=TrackingGuard.from_config(cfg),
                pause=slow_person,
            )
    moves = sum(s.kind == "move" for s in traj.segments)
    assert len(seen) == moves >= 1
    for servos in seen:  # held with torque during every pause
        assert {k: s["torque"] for k, s in servos.items()} == {"1": 1, "2": 1, "3": 1}
    assert result.max_err_deg < 2.0


@pytest.mark.watchdog
def test_the_tick_after_a_pause_is_not_counted_late():
    """Late ticks count a host that fell behind; a person's pause is not that. (The count of a
    whole run also holds the late ticks of a loaded machine, so this checks the one tick.)"""
    cfg = load_config(GIMBAL_TOML)
    with EmulatorProcess([]) as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as backend:
        backend.read()
        backend.tick()
        backend.read()
        late = backend.late_ticks
        with backend.keep_alive():
            time.sleep(0.35)
        backend.tick()
        assert backend.late_ticks == late
        time.sleep(0.05)  # and a tick that really is late still counts
        backend.read()
        backend.tick()
        assert backend.late_ticks == late + 1
