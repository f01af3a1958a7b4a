"""``gimbal turns``: the multi-turn joints' positions the host keeps across power cycles.

Usage::

    gimbal turns                           # what is saved, joint by joint
    gimbal turns --set outer=400           # take your word: the outer ring is at +400° now
    gimbal turns --forget                  # delete it all: the next connect trusts the servos

A servo in Extended Position Control Mode forgets its turns when it loses power, and reads
within one turn afterwards; the backend restores them from what was saved (see
:mod:`controller.dynamixel.turns`). When a ring was turned while unpowered the two disagree and
nothing moves: look at the ring, then say where it is with ``--set JOINT=DEG`` (its true angle
now, in the joint's convention, e.g. 400 or 40). Only what you say is written; the servos are
not touched.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from controller.config import DEFAULT_CONFIG

if TYPE_CHECKING:
    from controller.dynamixel.backend import ServoJoint


def register(sub: argparse._SubParsersAction) -> None:
    turns = sub.add_parser(
        "turns",
        help="show or set the saved turn counts of the multi-turn joints",
        description="Show, set or forget the multi-turn joints' positions that survive a power "
        "cycle (the servos forget their turns; the host does not).",
    )
    turns.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    what = turns.add_mutually_exclusive_group()
    what.add_argument(
        "--set",
        action="append",
        metavar="JOINT=DEG",
        default=None,
        help="the joint's true angle now [°] (repeatable), e.g. outer=400",
    )
    what.add_argument(
        "--forget",
        action="store_true",
        help="delete the saved positions: the next connect trusts the servos' readings",
    )
    turns.add_argument("--yes", action="store_true", help="do not ask before writing")
    turns.set_defaults(handler=handle)


def _parse_set(items: list[str], names: dict[str, int]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in names:
            raise ValueError(
                f"--set {item!r}: expected JOINT=DEG with JOINT one of {', '.join(names)}"
            )
        try:
            deg = float(value)
        except ValueError:
            deg = math.nan
        if not math.isfinite(deg):
            raise ValueError(f"--set {item!r}: expected a finite angle in degrees, got {value!r}")
        out[name] = deg
    return out


def handle(args: argparse.Namespace) -> int:
    from controller.config import load_config
    from controller.dynamixel import control_table as ct
    from controller.dynamixel.backend import ServoJoint
    from controller.dynamixel.turns import TurnStore

    cfg = load_config(args.config)
    store = TurnStore.for_config(cfg.source)
    joints = [ServoJoint.from_config(i, j) for i, j in enumerate(cfg.joints)]
    multi = {j.name: k for k, j in enumerate(joints) if j.multi_turn}
    saved = store.load()
    if args.forget:
        if not args.yes and input(f"delete {store.path}? [y/N] ").strip().lower() != "y":
            print("nothing deleted")
            return 1
        store.forget()
        print(f"deleted {store.path}: the next connect trusts the servos' readings")
        return 0
    if args.set:
        wanted = _parse_set(args.set, multi)
        new = dict(saved)
        for name, deg in wanted.items():
            j = joints[multi[name]]
            lo, hi = (math.degrees(a) for a in cfg.joints[j.index].range)
            if not lo <= deg <= hi:
                raise ValueError(
                    f"--set {name}={deg:g}: outside its range_deg [{lo:g}, {hi:g}] in "
                    f"{cfg.source}; turn the ring by hand into its range first"
                )
            new[j.id] = ct.rad_to_ticks(math.radians(deg), j.sign, j.offset)
            print(f"  {j.label}: {_shown(j, saved.get(j.id))} -> {deg:.1f}°")
        if not args.yes and input(f"write this to {store.path}? [y/N] ").strip().lower() != "y":
            print("nothing written")
            return 1
        store.save(new)
        print(f"written: {store.path}; the next connect checks it against the servos")
        return 0
    print(f"{store.path}:" if saved else f"{store.path}: nothing saved yet")
    for k in multi.values():
        j = joints[k]
        print(f"  {j.label}: {_shown(j, saved.get(j.id))}")
    return 0


def _shown(j: ServoJoint, ticks: int | None) -> str:
    if ticks is None:
        return "not saved"
    return f"{math.degrees(j.angle(ticks)):.1f}° ({ticks} ticks)"
