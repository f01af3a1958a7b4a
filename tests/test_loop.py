"""The control loop's bookkeeping when a run stops: every reading taken is in the log.

The loop records a tick's reading (errors, log row) at the start of the next tick, so these
tests stop a run at each place a backend can fail and count the rows.
"""

from __future__ import annotations

import csv

import pytest

from controller.config import load_config
from controller.errors import CommunicationError
from controller.loop import execute
from controller.planner import plan
from controller.runlog import RunLog
from controller.tour import loads_tour
from sim.mujoco_backend import MujocoBackend

TOUR = '[[waypoint]]\neuler = { seq = "ZYX", deg = [30, 10, 0] }\n'
STOP = 40  # the tick at which the run stops


class Failing(MujocoBackend):
    """The sim, failing (or interrupted) at tick STOP in ``where``."""

    def __init__(self, where: str, error: BaseException) -> None:
        super().__init__(period=0.01)
        self.where, self.error, self.reads, self.writes = where, error, 0, 0

    def read(self):
        # execute() reads once before the loop (is the gimbal where the plan starts?).
        if self.where == "read" and self.reads == STOP + 1:
            self.reads += 1
            raise self.error
        self.reads += 1
        return super().read()

    def write_goal(self, position, velocity=None):
        # Count the loop's goals only (the hold after the stop is a write too).
        if self.where == "write" and self.writes == STOP:
            self.writes += 1
            raise self.error
        self.writes += 1
        return super().write_goal(position, velocity)


def _rows(path) -> list[list[str]]:
    with path.open() as f:
        return list(csv.reader(f))[1:]


@pytest.mark.parametrize("where", ["read", "write"])
@pytest.mark.parametrize(
    "error", [CommunicationError("servo 2: no reply"), KeyboardInterrupt()], ids=["fault", "ctrl-c"]
)
def test_every_reading_taken_is_logged(tmp_path, where, error):
    cfg = load_config()
    gimbal = cfg.gimbal()
    tour = loads_tour(TOUR, "<test>")
    path = tmp_path / "run.csv"
    with Failing(where, error) as backend:
        trajectory = plan(tour, cfg.motion_limits(), gimbal, start_joints=backend.read().position)
        backend.reads = 0
        with RunLog(path, {}) as log, pytest.raises(type(error)):
            execute(trajectory, backend, gimbal, log)
    rows = _rows(path)
    # Readings 0 .. STOP-1 always; the reading of tick STOP too when the write after it failed.
    assert len(rows) == (STOP + 1 if where == "write" else STOP)
    assert [round(float(r[0]) / 0.01) for r in rows] == list(range(len(rows)))
    assert log.meta["ended"]["status"] == ("fault" if isinstance(error, Exception) else "stopped")


def test_the_run_table_cuts_long_names_visibly_and_explains_its_columns():
    from controller.loop import RunResult, SegmentReport, summary_note, summary_rows

    report = SegmentReport(
        index=0,
        kind="move",
        waypoints=(1,),
        name="a name far too long to fit in the table's segment column",
        t0=0.0,
        t1=1.0,
        rms_err_deg=0.1,
        max_err_deg=0.2,
        final_err_deg=0.1,
        peak_joint_speed_deg_s=(10.0, 0.0, 0.0),
        joint_speed_limit_deg_s=(120.0, 120.0, 120.0),
        closest_lock=1.0,
    )
    result = RunResult("ok", 101, 1.0, 0.1, 0.2, 0.1, 0.0, 0, (report,))
    label = summary_rows(result)[1][1]
    assert len(label) == 44 and label.endswith("…")
    note = summary_note(result)
    assert "|cos θ₂|" in note and "up to 9°/s" in note  # 0.088° a tick at 100 Hz


@pytest.mark.parametrize("frozen_by_caller", [False, True], ids=["plain", "caller-froze"])
def test_a_run_freezes_the_heap_it_meets_and_leaves_it_as_it_was(frozen_by_caller):
    """A full collection during the run walks only what the run made: what was there before
    is frozen for the run (a stall of a big heap's collection trips the servos' watchdog),
    then thawed, unless the caller had frozen it itself (gc.freeze before a fork)."""
    import gc

    cfg = load_config()
    gimbal = cfg.gimbal()
    seen: list[int] = []
    if frozen_by_caller:
        gc.freeze()
    try:
        frozen_at_start = gc.get_freeze_count()
        before = [[i] for i in range(1000)]  # objects the collector tracks, made since
        with MujocoBackend(period=0.01) as backend:
            trajectory = plan(
                loads_tour(TOUR, "<test>"),
                cfg.motion_limits(),
                gimbal,
                start_joints=backend.read().position,
            )
            execute(
                trajectory,
                backend,
                gimbal,
                settle=0.0,
                on_tick=lambda s: seen.append(gc.get_freeze_count()),
            )
        assert seen and min(seen) > frozen_at_start + len(before)  # and the trajectory's
        after = gc.get_freeze_count()
        assert after > 0 if frozen_by_caller else after == 0
    finally:
        gc.unfreeze()
