"""``gimbal setup``: give new servos the config's ids and baud rate, one servo at a time.

Usage::

    gimbal setup                                # all three joints, prompting before each
    gimbal setup --joint middle --yes           # one servo, no prompts (it must be connected)
    gimbal setup --port /dev/ttyUSB0 --scan-all # also find servos set to other baud rates

Every X-series servo leaves the factory as id 1 at 57 600 bps, so the three of a gimbal cannot
share a bus until renumbered. For each ``[[joint]]`` (outer, middle, inner) the command asks
for that servo alone on the bus, finds it by a broadcast ping at 57 600 bps and the config's
rate (every rate with ``--scan-all``), refuses if more than one answers, then writes its id,
Return Delay Time 0 and the config's baud rate (EEPROM, torque off) and confirms by a ping at
the new id and rate. Exit code 0 when every selected servo is set up.
"""

from __future__ import annotations

import argparse

from controller.commands import wanted_joints
from controller.config import DEFAULT_CONFIG


def register(sub: argparse._SubParsersAction) -> None:
    setup = sub.add_parser(
        "setup",
        help="renumber new servos (factory id 1 @ 57600) to the config's ids and baud rate",
        description="Connect one servo at a time; each gets its joint's id from the config, "
        "the config's baud rate and Return Delay Time 0, confirmed by a ping.",
    )
    setup.add_argument("--port", default=None, help="serial port (config's [dynamixel] port)")
    setup.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    setup.add_argument(
        "--joint",
        action="append",
        default=None,
        help="set up only this joint (outer, middle, inner; repeatable; default all three)",
    )
    setup.add_argument(
        "--baud",
        type=int,
        action="append",
        default=None,
        help="also scan this baud rate (repeatable; 57600 and the config's are always scanned)",
    )
    setup.add_argument(
        "--scan-all", action="store_true", help="scan every X-series baud rate (about 8 s)"
    )
    setup.add_argument(
        "--yes",
        action="store_true",
        help="no prompts: the servo is already connected alone, write without asking",
    )
    setup.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller.config import load_config
    from controller.dynamixel.tools import ALL_BAUDS, find_lone_servo, scan_bauds, setup_servo

    cfg = load_config(args.config)
    port = args.port or cfg.dynamixel.port
    target = cfg.dynamixel.baudrate
    wanted = wanted_joints(cfg, args.joint)
    joints = [j for j in cfg.joints if j.name in wanted]
    bauds = scan_bauds(target, ALL_BAUDS if args.scan_all else (args.baud or ()))
    print(
        f"setting up {len(joints)} servo(s) on {port}: each gets its joint's id, {target} bps "
        f"and Return Delay Time 0 (config {cfg.source})"
    )
    done = []
    for n, joint in enumerate(joints, 1):
        print(
            f"\n[{n}/{len(joints)}] the {joint.name} joint: {joint.servo}, to become id "
            f"{joint.id}.\n  Connect ONLY this servo to the adapter on {port} (unplug the "
            "others: new servos all answer as id 1) and power it."
        )
        if not args.yes:
            input("  Press Enter when it is connected (Ctrl-C to stop) ")
        print(f"  scanning {port} at {', '.join(str(b) for b in bauds)} bps ...")
        found = find_lone_servo(port, joint, bauds)
        print(
            f"  found {found.model} id {found.id} at {found.baudrate} bps (firmware "
            f"{found.firmware})"
        )
        if not args.yes:
            answer = input(
                f"  Write id {joint.id}, {target} bps, Return Delay Time 0 to it? [y/N] "
            )
            if answer.strip().lower() not in ("y", "yes"):
                print(
                    "  nothing written; run `gimbal setup` again when ready "
                    f"({len(done)} of {len(joints)} servos set up)"
                )
                return 1
        result = setup_servo(port, joint, found, target)
        wrote = "; ".join(result.changes) if result.changes else "nothing to change"
        print(
            f"  ok: {result.model} answers as id {result.id} at {result.baudrate} bps, return "
            f"delay {result.return_delay_us} µs ({wrote}).\n  Mark it '{joint.name}, id "
            f"{joint.id}'" + ("; unplug it." if n < len(joints) else ".")
        )
        done.append(result)
    ids = ", ".join(str(r.id) for r in done)
    print(
        f"\ndone: servo(s) {ids} set up at {target} bps. Next: mount them (outer, middle, "
        "inner), daisy-chain them on the adapter, power, then "
        f"`gimbal doctor --port {port}` should list ids "
        f"{', '.join(str(j.id) for j in cfg.joints)} at {target} bps; then `gimbal calibrate`."
    )
    return 0
