"""``gimbal reboot ID``: reboot one servo, which clears a latched hardware error.

Usage::

    gimbal reboot 2                            # on the config's [dynamixel] port and baud rate
    gimbal reboot 2 --port /dev/ttyUSB0 --baud 1000000

After a hardware error (overload, overheating, input voltage, ...) the servo keeps Hardware Error
Status set and refuses torque until it is rebooted or power-cycled. Reboot only after removing
the cause; the servo comes back with torque off, and a multi-turn one within one turn: its true
position is saved first (``controller.dynamixel.turns``), so the next connect restores it.
"""

from __future__ import annotations

import argparse

from controller.commands import add_bus_arguments
from controller.config import DEFAULT_CONFIG


def register(sub: argparse._SubParsersAction) -> None:
    reboot = sub.add_parser(
        "reboot",
        help="reboot a servo (clears a latched hardware error)",
        description="Reboot one Dynamixel servo (Protocol 2.0 Reboot); it clears a latched "
        "hardware error and comes back with torque off.",
    )
    reboot.add_argument("id", type=int, help="servo id, 0 to 252")
    add_bus_arguments(reboot)
    reboot.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    reboot.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller.config import load_config
    from controller.dynamixel.tools import reboot
    from controller.dynamixel.turns import TurnStore

    if not 0 <= args.id <= 252:
        raise ValueError(f"ID: expected a servo id 0 to 252, got {args.id}")
    cfg = load_config(args.config)
    port = args.port or cfg.dynamixel.port
    baud = args.baud or cfg.dynamixel.baudrate
    # A multi-turn servo forgets its turns in a reboot: its true position is saved first, so
    # the next connect restores it.
    info = reboot(port, baud, args.id, turns=TurnStore.for_config(cfg.source))
    errors = ", ".join(info.hardware_error_names) or "none"
    print(
        f"servo {info.id} ({info.model or f'model {info.model_number}'}) rebooted on {port} at "
        f"{baud} bps; hardware error status now: {errors}; torque is off; its turn count (if "
        "multi-turn) is restored at the next connect"
    )
    return 0
