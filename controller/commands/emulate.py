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

The fault flags are :class:`sim.emulator.Emulator`'s methods; ``--control`` reads the commands of
:func:`sim.emulator.control_command` from stdin after the two usual lines and answers each with
one JSON line (a test drives an emulator in its own process this way).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from controller.config import DEFAULT_CONFIG
from controller.dynamixel import control_table as ct

if TYPE_CHECKING:  # sim is imported only when the command runs
    from sim.emulator import Emulator, ServoSpec

_CONTROL_HELP = (
    "after the two lines, read commands from stdin, one a line, each answered by one JSON line: "
    "state, reboot ID, power-cycle ID [AFTER_S], delay SECONDS [ID] [deliver], "
    "adapter-latency SECONDS, duplicate [ID] [EVERY], corrupt [ID] [EVERY], drop ID [AFTER], "
    "hardware-error ID NAME_OR_MASK, clear, quit (end of stdin also stops)"
)


def _milliseconds(text: str) -> float:
    """``MS`` >= 0 -> seconds."""
    try:
        ms = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected milliseconds, got {text!r}") from None
    if not ms >= 0:
        raise argparse.ArgumentTypeError(f"expected milliseconds >= 0, got {text!r}")
    return ms / 1000.0


def _late(text: str) -> tuple[float, int | None]:
    """``MS`` or ``MS:ID`` -> (seconds, id or None for every servo)."""
    ms, sep, sid = text.partition(":")
    if not sep:
        return _milliseconds(ms), None
    try:
        return _milliseconds(ms), int(sid)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MS or MS:ID, got {text!r}") from None


def _at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if n < low or (high is not None and n > high):
            span = f"{low} ~ {high}" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"expected {span}, got {n}")
        return n

    return parse


def register(sub: argparse._SubParsersAction) -> None:
    emulate = sub.add_parser(
        "emulate",
        help="serve virtual Dynamixel servos on a pty (for --backend dynamixel without hardware)",
        description="Serve virtual DYNAMIXEL X-series servos (Protocol 2.0) on a pseudo-terminal; "
        "prints its path, then serves until Ctrl-C. With --physics the config's servos are "
        "moved by the MuJoCo gimbal. The fault flags make the bus behave like real hardware "
        "behind a USB adapter: late, duplicated or missing replies, reboots that forget the "
        "multi-turn count, older firmware.",
    )
    emulate.add_argument(
        "--ids",
        type=int,
        nargs="+",
        default=None,
        help="servo ids (default 1 2 3; with --physics the config's)",
    )
    emulate.add_argument(
        "--model",
        default="XL430-W250",
        choices=sorted(ct.MODELS),
        help="servo model without --physics",
    )
    emulate.add_argument(
        "--baud",
        type=int,
        default=1_000_000,
        choices=sorted(ct.BAUD_RATES.values()),
        help="baud rate [bit/s]",
    )
    emulate.add_argument(
        "--positions",
        type=float,
        nargs="+",
        default=None,
        help="initial positions [ticks], one per id (default 2048) [without --physics]",
    )
    emulate.add_argument(
        "--physics", action="store_true", help="present positions from the MuJoCo gimbal model"
    )
    emulate.add_argument(
        "--config",
        default=str(DEFAULT_CONFIG),
        help="gimbal config (servos, offsets, signs) for --physics",
    )
    emulate.add_argument(
        "--wire-timing",
        action="store_true",
        help="time the bus: instructions and replies take their bytes' time on the line, "
        "replies also Return Delay Time",
    )
    faults = emulate.add_argument_group("hardware faults")
    faults.add_argument(
        "--late-replies",
        type=_late,
        action="append",
        default=[],
        metavar="MS[:ID]",
        help="replies (of servo ID; default all) reach the host MS ms late, and are not "
        "discarded by the next instruction: past the SDK's ~34 ms timeout they answer a later "
        "request (repeatable)",
    )
    faults.add_argument(
        "--adapter-latency",
        type=_milliseconds,
        default=0.0,
        metavar="MS",
        help="every reply reaches the host MS ms after the servo sent it (an FTDI latency timer "
        "is up to 255 ms)",
    )
    faults.add_argument(
        "--duplicate-replies",
        type=_at_least(1),
        nargs="?",
        const=1,
        default=None,
        metavar="N",
        help="send every N-th reply twice, back to back (default N: 1, every reply)",
    )
    faults.add_argument(
        "--firmware",
        type=_at_least(0, 255),
        default=None,
        metavar="N",
        help="Firmware Version of every servo (default 48; below 45 no Fast Sync/Bulk Read, "
        "below 38 no Bus Watchdog)",
    )
    faults.add_argument(
        "--status-return-level",
        type=int,
        choices=(0, 1, 2),
        default=None,
        help="Status Return Level of every servo at start and after each boot (default 2)",
    )
    faults.add_argument(
        "--boot-silence",
        type=_milliseconds,
        default=0.0,
        metavar="MS",
        help="after a reboot or power cycle a servo ignores the bus for MS ms",
    )
    emulate.add_argument("--control", action="store_true", help=_CONTROL_HELP)
    emulate.set_defaults(handler=handle)


def _with_flags(specs: Sequence[ServoSpec], args: argparse.Namespace) -> list[ServoSpec]:
    """The ServoSpecs with --firmware / --status-return-level applied."""
    changes: dict[str, int] = {}
    if args.firmware is not None:
        changes["firmware"] = args.firmware
    if args.status_return_level is not None:
        changes["status_return_level"] = args.status_return_level
    return [dataclasses.replace(s, **changes) for s in specs]


def _setup(args: argparse.Namespace) -> Callable[[Emulator], None]:
    """What the fault flags do to the emulator before it serves."""

    def setup(emu: Emulator) -> None:
        for delay, servo_id in args.late_replies:
            try:
                emu.delay_replies(delay, servo_id, deliver=True)
            except KeyError as error:
                raise ValueError(f"--late-replies: {error.args[0]}") from None
        if args.duplicate_replies is not None:
            emu.duplicate_replies(None, args.duplicate_replies)

    return setup


def handle(args: argparse.Namespace) -> int:
    from sim.emulator import ServoSpec, serve

    options: dict[str, Any] = {
        "baudrate": args.baud,
        "wire_timing": args.wire_timing,
        "adapter_latency": args.adapter_latency,
        "boot_silence": args.boot_silence,
        "setup": _setup(args),
        "control": args.control,
    }
    if args.physics:
        if args.positions is not None:
            raise ValueError("--positions: with --physics the joints start at zero; drop it")
        from controller.config import load_config
        from sim.mujoco_plant import MujocoPlant, servo_specs

        cfg = load_config(args.config)
        ids = [j.id for j in cfg.joints]
        if args.ids is not None and sorted(args.ids) != sorted(ids):
            raise ValueError(
                f"--ids: with --physics the servos are the config's ({args.config}: {ids}), "
                f"got {args.ids}; drop --ids or change the config"
            )
        # As sim.mujoco_plant.serve_physics, which takes none of the options above.
        return serve(
            _with_flags(servo_specs(cfg), args),
            plant=MujocoPlant(cfg),
            note=f", moved by the MuJoCo gimbal ({cfg.source})",
            **options,
        )

    ids = args.ids or [1, 2, 3]
    positions = args.positions or [float(ct.CENTER_TICK)] * len(ids)
    if len(positions) != len(ids):
        raise ValueError(
            f"--positions: expected {len(ids)} values (one per id), got {len(positions)}"
        )
    specs = [ServoSpec(i, args.model, p) for i, p in zip(ids, positions, strict=True)]
    return serve(_with_flags(specs, args), **options)
