"""The benchmarks run (quick mode) and report what they claim to measure.

No figure is checked against a speed or another figure's speed: these machines are shared. What
holds on any machine is checked: the rows are there, and no loop on the emulator's timed line
beats the wire's limit (a busy machine only makes a loop slower).
"""

from __future__ import annotations

import io

import pytest

from controller.bench import bus_bench, sim_bench, video_bench


def test_bench_sim_reports_the_run_against_bare_physics():
    out = io.StringIO()
    figures = sim_bench.main(quick=True, out=out)
    text = out.getvalue()
    assert "whole run" in text and "bare physics" in text
    # Ratios of wall times are not compared here (a noisy moment may hit either run); both
    # figures exist and are real rates.
    assert figures["realtime"] > 0 and figures["bare"] > 0


def test_bench_bus_never_beats_the_wire():
    out = io.StringIO()
    figures = bus_bench.main(quick=True, out=out)
    assert set(figures) == {f"{b}/{r}" for b in (1_000_000, 4_000_000) for r in ("plain", "fast")}
    for name, f in figures.items():
        # The emulator holds every byte for its time on the line: a cycle takes at least the
        # bytes of one Sync Write and one Sync Read with its replies.
        assert 0 < f["full"] <= f["limit"], name
        assert 0 < f["bare"] <= f["limit"], name
    # With an IMU read too (its reader in a process, the sensor emulated in another), and the
    # bare loop it is judged against, beside that emulator: quick, at 4 Mbps fast alone.
    fastest = figures["4000000/fast"]
    for sensor in ("bno08x-rvc", "bno055"):
        assert 0 < fastest[f"full+{sensor}"] <= fastest["limit"]
        assert 0 < fastest[f"bare beside {sensor}"] <= fastest["limit"]
        # Its cost inside one run: the rate of the phases with the reader running over those
        # with it stopped (a noisy moment may tip it either way: a share, not a bound).
        assert 0.2 < fastest[f"in-run share {sensor}"] < 5.0
    assert not any(
        "+" in key or "beside" in key or "share" in key for key in figures["1000000/plain"]
    )
    text = out.getvalue()
    assert "full/bare" in text and "+ BNO055" in text and "inside one full-loop run" in text


def test_bench_video_reports_both_formats_against_bare_rendering(tmp_path):
    """Ratios are not compared with the goal here (a noisy moment may hit either side); the
    figures exist and are real. In a subprocess: rendering needs MUJOCO_GL chosen before
    mujoco is first imported, and this process has imported it."""
    import os
    import re
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    done = subprocess.run(
        [sys.executable, "-m", "controller.cli", "bench", "video", "--quick"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    text = done.stdout
    frames = int(re.search(r": (\d+) frames", text).group(1))
    bare = float(re.search(r"bare rendering, one core +([\d.]+) s", text).group(1))
    assert frames > 10 and bare > 0
    for kind in ("mp4", "gif"):
        pattern = rf"whole --video \.{kind} +([\d.]+) s += ([\d.]+)x bare +\(([\d.]+) MB\)"
        row = re.search(pattern, text)
        assert row, text
        wall, ratio, megabytes = (float(g) for g in row.groups())
        assert wall > 0 and megabytes > 0
        assert abs(ratio - wall / bare) < 0.02  # the ratio is of the two printed times


def test_one_core_pins_every_thread_and_restores_them():
    import os
    import threading

    before = os.sched_getaffinity(0)
    if len(before) < 2:
        pytest.skip("one core only: nothing to pin")
    seen: list[set[int]] = []
    with video_bench.one_core() as core:
        worker = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
        worker.start()
        worker.join()
        assert os.sched_getaffinity(0) == {core}
    assert seen == [{core}]  # a thread started inside runs there too
    assert os.sched_getaffinity(0) == before
