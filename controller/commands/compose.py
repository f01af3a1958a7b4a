"""``gimbal compose "x 90" "y 90"``: a sequence of turns and its reverse, played on the gimbal.

Usage::

    gimbal compose "x 90" "y 90"                   # about the fixed world axes
    gimbal compose "z 90" "x 45" --frame body      # about the payload's own axes
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controller.commands import add_bus_arguments, add_web_arguments, bus_options, web_options
from controller.config import DEFAULT_CONFIG
from controller.registry import BACKENDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compose",
        help="play a sequence of turns and its reverse: q₂q₁ ≠ q₁q₂ on the gimbal",
        description="Plays the turns in order and then in reverse order, prints both products, "
        "their ZYX Euler angles and rotation vectors, the angle between them (library and "
        "measured), and renders both final poses side by side.",
    )
    p.add_argument(
        "turns",
        nargs="+",
        metavar="TURN",
        help='elementary turn "[-]<axis> <degrees>", e.g. "x 90", "-z 45"',
    )
    p.add_argument("--frame", default="world", help="world (fixed axes, default) or body")
    p.add_argument("--backend", default="sim", choices=sorted(BACKENDS), help="what to drive")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    p.add_argument(
        "--out",
        default=str(Path("runs") / "compose"),
        help="directory for the picture and run log (default runs/compose)",
    )
    p.add_argument("--quick", action="store_true", help="short holds (for tests and CI)")
    add_bus_arguments(p, with_backend=True)
    add_web_arguments(p)
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller.lessons.compose import check_turns

    check_turns(args.turns, args.frame)  # one clear line before anything starts
    from sim.render import choose_gl

    choose_gl()  # before anything imports mujoco: it picks its GL backend on import
    from controller.commands.lesson import print_result
    from controller.lessons.compose import compose_lab
    from controller.lessons.lab import Lab

    with Lab(
        args.out,
        backend=args.backend,
        config=args.config,
        quick=args.quick,
        backend_options=bus_options(args),
        web=web_options(args),
    ) as lab:
        result = compose_lab(lab, args.turns, args.frame)
    print_result(result, sys.stdout)
    return 0 if result.ok else 1
