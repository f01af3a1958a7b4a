"""``gimbal bench SUITE``: benchmarks with ratios against baselines run in the same process."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    from controller.bench import SUITES

    bench = sub.add_parser(
        "bench",
        help="measure speed against baselines run in the same process",
        description="Benchmarks print medians and ratios against baselines measured in the same "
        "process, so a noisy machine shifts both alike.",
    )
    bench.add_argument("suite", choices=sorted(SUITES), help="what to measure")
    bench.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches")
    bench.add_argument(
        "--repeats",
        type=_count,
        metavar="N",
        help="bus: runs of each loop, alternating, the best counting (default 5; on a noisy "
        "machine more find a quiet moment more surely)",
    )
    bench.set_defaults(handler=handle)


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of runs >= 1, got {text!r}")
    return value


def handle(args: argparse.Namespace) -> int:
    from controller import bench
    from controller.errors import ConfigError

    if args.repeats is not None and args.suite != "bus":
        raise ConfigError(f"--repeats: only the bus suite takes it, not {args.suite}")
    options = {"repeats": args.repeats} if args.repeats is not None else {}
    return bench.run(args.suite, quick=args.quick, out=sys.stdout, **options)
