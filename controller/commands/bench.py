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
    bench.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller import bench

    return bench.run(args.suite, quick=args.quick, out=sys.stdout)
