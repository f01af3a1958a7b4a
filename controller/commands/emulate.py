"""``gimbal emulate``: virtual Dynamixel X servos on a pseudo-terminal, for ``--backend dynamixel``.

Usage::

    gimbal emulate                          # ids 1 2 3, XL430-W250, 1 Mbps; prints the pty path
    gimbal emulate --physics                # the config's servos, moved by the MuJoCo gimbal
    gimbal run config/tours/basic.toml --backend dynamixel --port /dev/pts/N

    gimbal emulate --late-replies 60 --duplicate-replies 5   # a misbehaving USB adapter
    gimbal emulate --firmware 44 --status-return-level 1     # older, quieter servos
    gimbal emulate --control                # then type: state / power-cycle 1 / quit

It runs until Ctrl-C. ``--wire-timing`` times the half-duplex bus: an instruction arrives once its
bytes have crossed the line at the baud rate, and each reply waits for Return Delay Time plus its
own bytes, so loop rates measured against it are those of a real bus (minus USB latency).

The flags are defined once, in :mod:`sim.emulator.cli`, which ``python -m sim.emulator`` also
runs; this module mounts them under ``gimbal`` and prints the two lines. The fault flags are
:class:`sim.emulator.Emulator`'s methods; ``--control`` reads the commands of
:func:`sim.emulator.control_command` from stdin after the two lines and answers each with one
JSON line (a test drives an emulator in its own process this way).
"""

from __future__ import annotations

import argparse

from sim.emulator.cli import DESCRIPTION, add_arguments, run


def register(sub: argparse._SubParsersAction) -> None:
    emulate = sub.add_parser(
        "emulate",
        help="serve virtual Dynamixel servos on a pty (for --backend dynamixel without hardware)",
        description=DESCRIPTION,
    )
    add_arguments(emulate)
    emulate.set_defaults(handler=handle)


def _announce(line: str) -> None:
    print(line, flush=True)


def handle(args: argparse.Namespace) -> int:
    return run(args, announce=_announce)
