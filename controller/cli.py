"""The ``gimbal`` command: subcommands (one module each in :mod:`controller.commands`), argument
parsing, and the one place errors become one line on stderr.

Usage::

    gimbal --help
    gimbal run config/tours/basic.toml --plot runs/basic.png     # on the MuJoCo model
    gimbal bench quaternion

Every ``GimbalError`` (and any ``ValueError`` from bad input) is printed as one line on stderr
with exit code 2; tracebacks are for bugs only. Ctrl-C ends with exit code 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from controller import __version__
from controller.commands import COMMANDS
from controller.errors import GimbalError
from controller.toml_fields import escaped

__all__ = [
    "Handler",
    "build_parser",
    "main",
]

Handler = Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gimbal",
        description="Orientation demonstrator: unit quaternions to smooth motion of a "
        "three-servo gimbal, on a MuJoCo model or a Dynamixel bus.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"controller.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        return handler(args)
    except (GimbalError, ValueError) as error:
        # One line whatever the message holds (a path or a value with a newline in it).
        print(f"gimbal {args.command}: error: {escaped(str(error))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gimbal {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Output piped into e.g. `head`, which closed early: not an error of ours.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
