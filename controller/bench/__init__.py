"""Benchmarks: medians and ratios against baselines run in the same process.

Usage::

    gimbal bench quaternion|planner|sim|bus|video [--quick]

These machines are shared and noisy, so no figure here is absolute: every suite runs its
baselines interleaved with our code in the same process and reports ratios. Tests never assert
on these numbers.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import TextIO

SUITES: dict[str, str] = {
    "quaternion": "controller.bench.quaternion_bench",
    "planner": "controller.bench.planner_bench",
    "sim": "controller.bench.sim_bench",
    "bus": "controller.bench.bus_bench",
    "video": "controller.bench.video_bench",
}


def run(suite: str, quick: bool = False, out: TextIO | None = None) -> int:
    """Run one suite by name; returns the process exit code."""
    import importlib
    import sys

    module = importlib.import_module(SUITES[suite])
    module.main(quick=quick, out=out or sys.stdout)
    return 0


def interleaved(
    contenders: dict[str, Callable[[], object]], number: int, repeat: int
) -> dict[str, float]:
    """Median time per call [s] of each contender, measured round-robin so that noise from the
    rest of the machine falls on all of them alike."""
    samples: dict[str, list[float]] = {name: [] for name in contenders}
    for fn in contenders.values():  # warm-up: imports, caches, first-call allocation
        fn()
    for _ in range(repeat):
        for name, fn in contenders.items():
            start = time.perf_counter()
            for _ in range(number):
                fn()
            samples[name].append((time.perf_counter() - start) / number)
    return {name: statistics.median(values) for name, values in samples.items()}


def format_time(seconds: float) -> str:
    if seconds < 1e-6:
        return f"{seconds * 1e9:7.0f} ns"
    if seconds < 1e-3:
        return f"{seconds * 1e6:7.2f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:7.2f} ms"
    return f"{seconds:7.2f} s "
