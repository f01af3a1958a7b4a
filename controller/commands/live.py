"""``gimbal live``: type a rotation and watch the gimbal turn (see :mod:`controller.live`).

Usage::

    gimbal live                                 # the MuJoCo model; `help` lists the commands
    gimbal live --web                           # ... shown in a browser
    printf 'z 45\\nbody x 90\\nwhere\\n' | gimbal live   # piped: one command a line, to the end
    gimbal live --backend dynamixel --port /dev/ttyUSB0
"""

from __future__ import annotations

import argparse
import sys
import time

from controller.commands import add_bus_arguments, add_web_arguments, bus_options, web_options
from controller.config import DEFAULT_CONFIG
from controller.registry import BACKENDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "live",
        help="type a rotation and watch the gimbal turn (a prompt; piped commands work too)",
        description="Read one command a line (x 90, body z 30, quat 1 0 0 0, euler ZYX 30 20 "
        "10, joints 10 20 30, home, undo, where, help, quit) and move the gimbal there at once, "
        "planned under the limits like any tour. Refusals are one line; nothing moves then.",
    )
    p.add_argument("--backend", default="sim", choices=sorted(BACKENDS), help="what to drive")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    p.add_argument(
        "--frame",
        default="world",
        choices=("world", "body"),
        help="the axes of a bare turn such as `x 90`: the world's (default) or the payload's",
    )
    p.add_argument(
        "--log-dir",
        default=None,
        metavar="DIR",
        help="each move's run log as DIR/001.csv, 002.csv, ... (default runs/live/<date-time>)",
    )
    p.add_argument("--no-log", action="store_true", help="write no run logs")
    add_bus_arguments(p, with_backend=True)
    add_web_arguments(p)
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller.live import Live, LiveError

    interactive = sys.stdin.isatty()
    if interactive:
        import readline  # noqa: F401 - line editing and history for input()
    if args.no_log and args.log_dir is not None:
        raise ValueError("--log-dir/--no-log: expected one of them")
    log_dir = None if args.no_log else args.log_dir or f"runs/live/{time.strftime('%Y%m%d-%H%M%S')}"
    with Live(
        args.backend,
        args.config,
        args.frame,
        web=web_options(args),
        log_dir=log_dir,
        **bus_options(args),
    ) as live:
        for line in live.where():
            print(line)
        if log_dir is not None:
            print(f"each move is logged as {log_dir}/001.csv, 002.csv, ... (--no-log: none)")
        print("type a command (help lists them), quit to end")
        while True:
            try:
                with live.waiting():
                    line = input("live> ") if interactive else sys.stdin.readline()
                if not interactive:
                    if not line:
                        break
                    print(f"live> {line.rstrip()}")  # the dialogue reads as typed
                for out in live.go(line):
                    print(out)
            except EOFError:
                break
            except LiveError as err:
                print(f"refused: {err}")
            sys.stdout.flush()
    return 0
