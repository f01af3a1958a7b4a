"""``gimbal bench video``: the whole ``--video`` path against bare rendering of the same frames.

The whole path is ``gimbal run config/tours/basic.toml --video F`` at the default rate and size
(planning, the control loop on the model, the log, rendering, the overlay, encoding on a thread
of its own), for an MP4 and for a GIF. The baseline, in the same process: the same frames (the
poses the run logged at each frame time) rendered bare, ``update_scene`` + ``render`` and nothing
else, on one core (every thread of this process pinned to it, so a software renderer's own
threads share it too). The whole path may use every core. Goal: ≤ 1.3x the baseline, and the
default MP4 ≤ 3 MB. Each figure is timed once per round; the best round is reported (noise on a
shared machine only adds time).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from controller.config import DEFAULT_CONFIG, load_config
from controller.tour import load_tour

#: The tour of the figure: the README's demo tour.
TOUR = Path(__file__).resolve().parents[2] / "config" / "tours" / "basic.toml"


def _threads() -> list[int]:
    """This process's thread ids (Linux); [0], the calling thread, elsewhere."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _pin(cpus: set[int]) -> None:
    for tid in _threads():
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(tid, cpus)


@contextlib.contextmanager
def one_core() -> Iterator[int | None]:
    """Every thread of this process on one core (the last) while the block runs, and threads
    started in it too; None where affinity cannot be set."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    cpus = set(os.sched_getaffinity(0))
    _pin({max(cpus)})
    try:
        yield max(cpus)
    finally:
        _pin(cpus)


def bare_rendering(poses: np.ndarray, size: tuple[int, int]) -> float:
    """Seconds to render one frame per row of ``poses`` (joint angles [rad]) and nothing else,
    every thread on one core, with the renderer the recorder uses (the same shadow map and
    buffer), made inside (its threads start pinned too)."""
    from sim.mujoco_backend import MujocoBackend
    from sim.render import video_renderer

    sim = MujocoBackend(quantize=False)
    with one_core():
        renderer = video_renderer(sim.model, size)  # as the recorder makes it
        with renderer:  # type: ignore[attr-defined]
            sim.set_joint_positions(poses[0])
            renderer.update_scene(sim.data, camera="oblique")  # type: ignore[attr-defined]
            renderer.render()  # type: ignore[attr-defined]  # the first compiles shaders
            start = time.perf_counter()
            for theta in poses:
                sim.set_joint_positions(theta)
                renderer.update_scene(sim.data, camera="oblique")  # type: ignore[attr-defined]
                renderer.render()  # type: ignore[attr-defined]
            return time.perf_counter() - start


def frame_poses(log_path: Path, fps: float) -> np.ndarray:
    """The measured joints [rad] of the log's row at each frame time (the recorder's schedule:
    the first tick at or after each k / fps)."""
    from controller.lessons.replay import frame_ticks, read_run_log

    log = read_run_log(log_path)
    keep = frame_ticks(log["t"], fps)
    return np.radians(np.stack([log[f"meas_{j}"][keep] for j in range(3)], axis=1))


def main(quick: bool = False, out: TextIO | None = None) -> dict[str, Any]:
    from controller.session import run_tour
    from sim.render import choose_gl
    from sim.video import DEFAULT_FPS, DEFAULT_SIZE

    out = out or sys.stdout
    choose_gl()
    tour = load_tour(TOUR)
    if quick:  # the tour's first two waypoints, small frames: seconds, for the tests
        tour = replace(tour, waypoints=tour.waypoints[:2])
    cfg = load_config(DEFAULT_CONFIG)
    size, fps = ((160, 120), 10.0) if quick else (DEFAULT_SIZE, DEFAULT_FPS)
    rounds = 1 if quick else 2
    figures: dict[str, Any] = {}
    walls: dict[str, list[float]] = {"mp4": [], "gif": [], "bare": []}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "basic.csv"
        frames = 0
        for _ in range(rounds):
            for kind in ("mp4", "gif"):
                video = Path(tmp) / f"basic.{kind}"
                start = time.perf_counter()
                outcome = run_tour(tour, cfg, log=log, video=video, video_fps=fps, video_size=size)
                walls[kind].append(time.perf_counter() - start)
                figures[f"{kind}_bytes"] = video.stat().st_size
            poses = frame_poses(outcome.log, fps)
            frames = len(poses)
            walls["bare"].append(bare_rendering(poses, size))
    bare = min(walls["bare"])
    print(
        f"The basic tour{' (first 2 waypoints)' if quick else ''} "
        f"({outcome.result.duration:.1f} s) at {fps:g} fps, {size[0]}x{size[1]}: "
        f"{frames} frames (best of {rounds}).",
        file=out,
    )
    print(
        f"  bare rendering, one core   {bare:7.2f} s  ({bare / frames * 1e3:.1f} ms a frame)",
        file=out,
    )
    for kind in ("mp4", "gif"):
        wall = min(walls[kind])
        figures[kind] = wall / bare
        print(
            f"  whole --video .{kind}       {wall:7.2f} s  = {wall / bare:.2f}x bare  "
            f"({figures[f'{kind}_bytes'] / 1e6:.2f} MB)",
            file=out,
        )
    print(
        "  (whole: plan, loop on the model, log, render, overlay, encode; goal <= 1.3x, "
        "the default MP4 <= 3 MB)",
        file=out,
    )
    figures["frames"] = frames
    figures["bare_s"] = bare
    return figures
