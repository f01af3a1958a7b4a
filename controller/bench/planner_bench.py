"""``gimbal bench planner``: planning a 20-waypoint tour, and one control tick's sample + IK.

Baseline in the same process: scipy, the way one would do it without this project —
``Slerp`` over the waypoints for the orientation and ``as_euler("ZYX")`` for the joints of the
default gimbal (planning = building the Slerp and sizing each segment's uniform duration from
the peak joint rate on 200 samples, with no acceleration limits and no smoothness).
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, TextIO

import numpy as np

from controller import quaternion as quat
from controller.bench import format_time, interleaved
from controller.config import load_config
from controller.planner import plan
from controller.tour import Tour, Waypoint


def random_tour(n: int = 20, seed: int = 7) -> Tour:
    """``n`` reachable waypoints of the default gimbal (|pitch| <= 60°), moves of 20–90°."""
    rng = np.random.default_rng(seed)
    waypoints = []
    angles = np.zeros(3)
    for i in range(n):
        step = rng.uniform(-1, 1, 3) * np.radians([60, 30, 60])
        angles = np.clip(angles + step, np.radians([-150, -60, -150]), np.radians([150, 60, 150]))
        q = quat.from_euler(angles, "ZYX")
        waypoints.append(Waypoint(index=i + 1, q=tuple(q.tolist()), hold=0.2))  # type: ignore[arg-type]
    return Tour(
        name="random",
        description=None,
        source="<bench>",
        start=(1.0, 0.0, 0.0, 0.0),
        waypoints=tuple(waypoints),
    )


def _scipy_baseline(tour: Tour, joint_speed: float) -> Any:
    from scipy.spatial.transform import Rotation, Slerp

    qs = np.array([tour.start] + [w.q for w in tour.waypoints])
    rots = Rotation.from_quat(np.roll(qs, -1, axis=1))
    durations = []
    for i in range(len(qs) - 1):
        seg = Slerp([0.0, 1.0], rots[i : i + 2])
        joints = np.unwrap(seg(np.linspace(0, 1, 200)).as_euler("ZYX"), axis=0)
        durations.append(max(np.abs(np.diff(joints, axis=0)).sum(axis=0).max() / joint_speed, 0.1))
    times = np.concatenate([[0.0], np.cumsum(durations)])
    return Slerp(times, rots), float(times[-1])


def main(quick: bool = False, out: TextIO | None = None) -> dict[str, Any]:
    import sys

    out = out or sys.stdout
    cfg = load_config()
    gimbal, limits = cfg.gimbal(), cfg.motion_limits()
    tour = random_tour()
    repeat = 3 if quick else 7
    traj = plan(tour, limits, gimbal)
    slerp, scipy_duration = _scipy_baseline(tour, limits.joint_velocity[0])
    plans = interleaved(
        {
            "ours": lambda: plan(tour, limits, gimbal),
            "scipy baseline": lambda: _scipy_baseline(tour, limits.joint_velocity[0]),
        },
        number=1,
        repeat=repeat,
    )
    rng = np.random.default_rng(3)
    ts = rng.uniform(0, traj.duration, 2000 if quick else 20000).tolist()
    ts_scipy = rng.uniform(0, scipy_duration, len(ts)).tolist()
    it, its = iter(ts * 1000), iter(ts_scipy * 1000)

    def ours_tick() -> object:
        return traj.at(next(it))

    def scipy_tick() -> object:
        return slerp(next(its)).as_euler("ZYX")

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ticks = interleaved(
            {"ours": ours_tick, "scipy baseline": scipy_tick},
            number=200 if quick else 2000,
            repeat=repeat,
        )
    print(
        f"Planning a {len(tour.waypoints)}-waypoint tour ({traj.duration:.1f} s of motion, "
        f"{len(traj.segments)} segments):",
        file=out,
    )
    for name, sec in plans.items():
        print(f"  {name:16s} {format_time(sec)}", file=out)
    print("One control tick (orientation + joint angles at t):", file=out)
    for name, sec in ticks.items():
        print(f"  {name:16s} {format_time(sec)}  ({sec / ticks['ours']:.1f}x ours)", file=out)
    start = time.perf_counter()
    traj.sample(np.linspace(0, traj.duration, 10_000))
    print(f"Sampling 10,000 times vectorised: {format_time(time.perf_counter() - start)}", file=out)
    return {"plan": plans, "tick": ticks, "duration": traj.duration, "rate": math.nan}
