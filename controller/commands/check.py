"""``gimbal check``: move each joint a little and confirm it turns about the expected axis, the
expected way (the convention self-test; see :mod:`controller.dynamixel.convention_check`).

Usage::

    gimbal check                               # asks you to watch each ring and say which way
    gimbal check --port /dev/ttyUSB0 --angle 10 --speed 20
    gimbal check --yes                         # no questions: the servos' own readings only

Each joint in turn goes +10° (−10° at the end of its range) at 20°/s and back, from wherever the
gimbal is; torque follows ``[control] on_exit`` afterwards. Without ``--yes`` you are told, before
each move, which way the ring should turn (right-hand rule about its axis in the world frame)
and asked afterwards whether it did: that is what catches a wrong ``sign``, which the servos'
own readings cannot show. Exit code 0 when every joint is ok, 1 otherwise (each failing joint
names what to fix).
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from controller.commands import add_bus_arguments
from controller.config import DEFAULT_CONFIG

if TYPE_CHECKING:
    from controller.dynamixel.convention_check import JointCheck, Seen, Step


def register(sub: argparse._SubParsersAction) -> None:
    check = sub.add_parser(
        "check",
        help="move each joint by a small angle and confirm its axis and direction",
        description="Convention self-test: each joint moves by a small angle and back; the "
        "orientation change must have the configured axis and sign.",
    )
    add_bus_arguments(check)
    check.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    check.add_argument("--angle", type=float, default=10.0, help="test move [deg], 2 to 30")
    check.add_argument("--speed", type=float, default=20.0, help="peak joint speed [°/s]")
    check.add_argument(
        "--yes",
        action="store_true",
        help="ask nothing: judge from the servos' readings alone (cannot see a wrong sign)",
    )
    check.set_defaults(handler=handle)


class PersonObserver:
    """A person at the gimbal: told what to watch before each move, asked what they saw."""

    def watch(self, step: Step) -> None:
        input(
            f"  the {step.name} ring (servo {step.id}) will turn "
            f"{math.degrees(abs(step.angle)):.0f}° {_words(step)} and back: watch it, "
            "press Enter "
        )

    def saw(self, step: Step) -> Seen:
        from controller.dynamixel.convention_check import Seen

        while True:
            answer = input(
                f"  Did it turn {_words(step)}? [y = yes, n = the other way, 0 = not at all] "
            )
            choice = {"y": 1, "yes": 1, "n": -1, "no": -1, "0": 0}.get(answer.strip().lower())
            if choice is not None:
                return Seen(direction=choice)
            print(f"  expected y, n or 0, got {answer!r}")


def _words(step: Step) -> str:
    """Which way the move turns, in words (the axis flipped for a negative move)."""
    from controller.dynamixel.calibration import axis_words

    return axis_words([c if step.angle > 0 else -c for c in step.axis_world])


def _seen(r: JointCheck) -> str:
    if r.seen is None:
        return "not watched (--yes)"
    if r.seen.direction is not None:
        return {1: "as expected", -1: "the other way", 0: "no motion"}[r.seen.direction]
    if r.seen_axis_error_deg is not None:
        return f"axis error {r.seen_axis_error_deg:.1f}°"
    return "nothing"


def handle(args: argparse.Namespace) -> int:
    from controller.config import load_config
    from controller.dynamixel.backend import DynamixelBackend
    from controller.dynamixel.convention_check import check_conventions

    cfg = load_config(args.config)
    observer = None if args.yes else PersonObserver()
    print(
        f"checking {', '.join(j.name for j in cfg.joints)}: each turns {args.angle:g}° at "
        f"{args.speed:g}°/s and back, from the present pose"
    )
    with DynamixelBackend(cfg, period=1.0 / cfg.rate_hz, port=args.port, baudrate=args.baud) as bus:
        rows = check_conventions(
            bus, cfg, angle_deg=args.angle, speed_deg_s=args.speed, observer=observer
        )
    bad = 0
    for r in rows:
        head = (
            f"{r.name} (servo {r.step.id}): commanded {math.degrees(r.step.angle):+.1f}°, servos "
            f"read {r.moved_deg:+.1f}° (axis error {r.axis_error_deg:.1f}°), seen: {_seen(r)}"
        )
        if r.ok:
            print(f"  ok      {head}")
        else:
            bad += 1
            print(f"  NOT OK  {head}\n          {r.problem}; fix: {r.fix}")
    if args.yes:
        print(
            "note: with --yes only the servos' own readings were checked; a wrong sign shows "
            "only to an observer: run `gimbal check` without --yes and watch"
        )
    if bad:
        print(f"{bad} joint(s) not ok; fix the config ({cfg.source}) and run `gimbal check` again")
        return 1
    print(
        "all joints ok: sim and gimbal agree on axes and directions; next: `gimbal run TOUR "
        "--backend dynamixel`"
    )
    return 0
