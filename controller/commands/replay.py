"""``gimbal replay LOG``: show a recorded run again on the model (planned and achieved poses).

Usage::

    gimbal replay runs/basic.csv                         # check it and print a summary
    gimbal replay runs/basic.csv --video runs/basic-replay.mp4 [--fps 20] [--size 960x360]
"""

from __future__ import annotations

import argparse
import sys

from controller.commands import (
    add_video_arguments,
    add_web_arguments,
    classroom_view,
    linger,
    progress_bar,
    video_options,
    web_options,
)
from controller.config import DEFAULT_CONFIG
from controller.lessons.replay import ReplaySummary


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="replay a run log's planned and achieved poses on the model (a video, a viewer)",
        description="Places the MuJoCo model kinematically at the log's planned and measured "
        "joints, tick by tick (no physics): a run on the physical gimbal shown again, or "
        "compared with the sim.",
    )
    p.add_argument("log", help="run log CSV written by `gimbal run` or a lesson")
    add_video_arguments(p, "planned | achieved side by side", size="960x360", fps=20.0)
    p.add_argument(
        "--view", action="store_true", help="watch in MuJoCo's viewer, as recorded [desktop]"
    )
    add_web_arguments(p)
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller.lessons.replay import read_run_log

    read_run_log(args.log)  # a bad file is one line, before the model loads
    video = video_options(args)
    from sim.render import choose_gl

    choose_gl()  # before anything imports mujoco: it picks its GL backend on import
    from controller.lessons.replay import replay

    web_options(args)  # a stray --web-host etc. is refused before the model loads
    with classroom_view(args, DEFAULT_CONFIG) as page:
        s = replay(
            args.log,
            args.video,
            fps=video["video_fps"],
            size=video["video_size"],
            web=page,
            view=args.view,
            progress=progress_bar(sys.stderr),
        )
        if args.video and sys.stderr.isatty():
            sys.stderr.write("\n")  # end the progress line
        _report(s)
        linger(page, args)
    return 0


def _report(s: ReplaySummary) -> None:
    print(f"replayed {s.log}: {s.ticks} ticks, {s.duration:.2f} s")
    print(
        f"  logged orientation error (plan vs achieved): max {s.max_err_deg:.3f}°, "
        f"final {s.final_err_deg:.3f}°"
    )
    print(f"  model at the measured joints vs the log's FK: max {s.max_replay_err_deg:.2e}°")
    if s.video is not None:
        print(f"video: {s.video} ({s.frames} frames: planned | achieved)")
