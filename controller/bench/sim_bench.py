"""``gimbal bench sim``: simulated seconds per wall second of a whole run on the MuJoCo model.

A 60 s tour at 100 Hz control with 2 kHz physics, including planning, IK, the control loop and
the CSV log. Baseline in the same process: bare physics (``mj_step`` for the same number of
steps, no control, no Python per tick), the ceiling any loop on this model can reach. Each is
timed three times and the best is reported (noise on a shared machine only adds time).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

from controller.bench.planner_bench import random_tour
from controller.session import run_tour


def main(quick: bool = False, out: TextIO | None = None) -> dict[str, Any]:
    import statistics
    import sys

    import mujoco

    from sim.model import load_gimbal

    out = out or sys.stdout
    tour = random_tour(n=12 if quick else 40)
    # Stretch the holds so the tour lasts about 60 s (20 s when quick).
    target = 20.0 if quick else 60.0
    repeats = 1 if quick else 3
    with tempfile.TemporaryDirectory() as tmp:
        outcome = run_tour(tour, log=Path(tmp) / "bench.csv", settle=0.0)  # also warms caches
        base = outcome.trajectory.duration
        if base < target:
            hold = (target - base) / len(tour.waypoints) + 0.2
            tour = replace(tour, waypoints=tuple(replace(w, hold=hold) for w in tour.waypoints))
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            outcome = run_tour(tour, log=Path(tmp) / "bench.csv", settle=0.0)
            walls.append(time.perf_counter() - start)
    simulated = outcome.result.duration
    gm = load_gimbal(("XL430-W250",) * 3)
    steps = round(simulated / gm.model.opt.timestep)
    bares = []
    for _ in range(repeats):
        mujoco.mj_resetData(gm.model, gm.data)
        start = time.perf_counter()
        mujoco.mj_step(gm.model, gm.data, nstep=steps)
        bares.append(time.perf_counter() - start)
    # Best of the repeats (as timeit): noise on a shared machine only ever adds time.
    wall, bare = min(walls), min(bares)
    print(
        f"A {simulated:.1f} s tour ({len(tour.waypoints)} waypoints) at 100 Hz control, "
        f"{1 / gm.model.opt.timestep:.0f} Hz physics, with planning, IK, loop and log "
        f"(best of {repeats}, median in brackets):",
        file=out,
    )
    print(
        f"  whole run      {wall:6.2f} s wall = {simulated / wall:6.1f}x real time "
        f"({simulated / statistics.median(walls):.1f}x)",
        file=out,
    )
    print(
        f"  bare physics   {bare:6.2f} s wall = {simulated / bare:6.1f}x real time "
        f"({simulated / statistics.median(bares):.1f}x; the ceiling, the run reaches "
        f"{bare / wall:.0%} of it)",
        file=out,
    )
    return {"realtime": simulated / wall, "bare": simulated / bare}
