"""``gimbal lesson [NAME]``: list the lessons, or run one on the gimbal and print its numbers.

Usage::

    gimbal lesson                                  # the lessons, in the lecture's order
    gimbal lesson slerp --out runs/lessons/slerp   # run one on the MuJoCo model
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from controller.commands import (
    add_bus_arguments,
    add_web_arguments,
    bus_options,
    linger,
    step_prompt,
    web_options,
)
from controller.config import DEFAULT_CONFIG
from controller.registry import BACKENDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lesson",
        help="run a lesson of the unit-quaternion lecture on the gimbal (list them without NAME)",
        description="Each lesson moves the gimbal, prints the lecture's formula with the numbers "
        "the library computes and the orientation the backend measured, and writes labelled "
        "pictures to --out.",
    )
    p.add_argument("name", nargs="?", help="lesson to run; omit to list them")
    p.add_argument("--backend", default="sim", choices=sorted(BACKENDS), help="what to drive")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    p.add_argument(
        "--out",
        default=None,
        help="directory for pictures and the run log (default runs/lessons/NAME)",
    )
    p.add_argument("--quick", action="store_true", help="short holds (for tests and CI)")
    p.add_argument(
        "--step",
        action="store_true",
        help="wait for Enter before each move, holding the pose (q stops); lines from a pipe work",
    )
    add_bus_arguments(p, with_backend=True)
    add_web_arguments(p)
    p.set_defaults(handler=handle)


def print_result(result: object, out: TextIO) -> None:
    """A lesson's lines, its checks as a table, its files."""
    from controller.commands import print_table

    r = result  # LessonResult
    print(f"== {r.title} ==", file=out)  # type: ignore[attr-defined]
    for line in r.lines:  # type: ignore[attr-defined]
        print(line, file=out)
    rows = [["#", "check", "library", "measured", "|diff|", "tolerance", "from", "ok"]]
    for i, c in enumerate(r.checks, start=1):  # type: ignore[attr-defined]
        rows.append(
            [
                str(i),
                c.label,
                f"{c.expected:.4g}",
                f"{c.got:.4g}",
                f"{c.error:.3g}",
                f"{c.tolerance:.3g}{c.unit}",
                c.source,
                "yes" if c.ok else "NO",
            ]
        )
    print(file=out)
    print_table(rows, out)
    if r.log is not None:  # type: ignore[attr-defined]
        print(f"log: {r.log}", file=out)  # type: ignore[attr-defined]
    for p in r.pictures:  # type: ignore[attr-defined]
        print(f"picture: {p}", file=out)


def handle(args: argparse.Namespace) -> int:
    from controller.lessons import LESSONS, get_lesson

    if args.name is None:
        width = max(len(n) for n in LESSONS)
        for i, lesson in enumerate(LESSONS.values(), start=1):
            print(f"{i:2d}. {lesson.name:{width}s}  {lesson.title}  [{lesson.topic}]")
        print("run one: gimbal lesson NAME or NUMBER [--out DIR]")
        return 0
    lesson = get_lesson(args.name)
    from sim.render import choose_gl

    choose_gl()  # before anything imports mujoco: it picks its GL backend on import
    from controller.lessons.lab import Lab

    out = Path(args.out) if args.out else Path("runs") / "lessons" / lesson.name
    with Lab(
        out,
        backend=args.backend,
        config=args.config,
        quick=args.quick,
        backend_options=bus_options(args),
        web=web_options(args),
        pause=step_prompt() if args.step else None,
    ) as lab:
        result = lesson.run(lab)
        print_result(result, sys.stdout)
        linger(lab.opened_web, args)  # a lesson that showed something keeps it up
    return 0 if result.ok else 1
