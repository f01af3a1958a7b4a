"""The ``gimbal`` command: in-process through ``controller.cli.main`` and as the installed script.

Bad input of every kind (tour, config, reachability, timing) must end with exit code 2 and one
line on stderr that names the file and the waypoint or key, never a traceback, and before
anything moves (no run log is started).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller import quaternion as quat
from controller.cli import main
from controller.config import DEFAULT_CONFIG
from controller.runlog import COLUMNS

ROOT = Path(__file__).resolve().parent.parent
BASIC = ROOT / "config" / "tours" / "basic.toml"
GIMBAL = ROOT / ".venv" / "bin" / "gimbal"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ERROR_PREFIX = "gimbal run: error: "


def _script() -> list[str]:
    """The console script users type; fall back to the interpreter running the tests."""
    if GIMBAL.exists():
        return [str(GIMBAL)]
    return [sys.executable, "-m", "controller.cli"]


def _read_log(path: Path) -> tuple[list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.loadtxt(lines[1:], delimiter=",", ndmin=2)


# --------------------------------------------------------------------------------------------
# Help
# --------------------------------------------------------------------------------------------


def test_cli_help_lists_the_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "usage: gimbal" in out
    assert re.search(r"^\s+run\s", out, re.M), out
    assert re.search(r"^\s+bench\s", out, re.M), out


def test_cli_without_a_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "run" in out and "bench" in out


def test_cli_run_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for option in ("--config", "--backend", "--rate", "--log", "--plot", "--video"):
        assert option in out


def test_cli_console_script_help() -> None:
    """The installed entry point, as users type it."""
    done = subprocess.run(
        [*_script(), "--help"], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    assert "run" in done.stdout and "bench" in done.stdout
    assert done.stderr == ""


# --------------------------------------------------------------------------------------------
# A run
# --------------------------------------------------------------------------------------------


def test_cli_run_basic_prints_table_and_writes_log_and_plot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log, png = tmp_path / "x.csv", tmp_path / "x.png"
    code = main(["run", str(BASIC), "--log", str(log), "--plot", str(png)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    out = captured.out
    # The per-segment table: header row, then one row per segment.
    header = next(line for line in out.splitlines() if "RMS err [°]" in line)
    for title in ("segment", "time [s]", "max err [°]", "final [°]", "lock measure"):
        assert title in header
    assert re.search(r"^\s+0\s+move → 1 \(yaw 45° left\)", out, re.M), out
    figures = re.search(r"RMS (\d+\.\d+)°, max (\d+\.\d+)°, final (\d+\.\d+)°", out)
    assert figures, out
    rms, worst, final = (float(v) for v in figures.groups())
    assert 0 < rms <= 0.5 and rms <= worst <= 1.5 and final <= worst
    assert f"log: {log}" in out and f"plot: {png}" in out
    # The printed figures are the log's (tick 0 is not counted).
    columns, data = _read_log(log)
    assert tuple(columns) == COLUMNS
    i = columns.index
    err = np.degrees(
        quat.angle(
            data[:, i("plan_w") : i("plan_z") + 1],
            quat.normalize(data[:, i("achieved_w") : i("achieved_z") + 1]),
        )
    )[1:]
    assert math.isclose(worst, err.max(), abs_tol=1e-3)
    assert math.isclose(rms, math.sqrt(np.mean(err**2)), abs_tol=1e-3)
    assert log.with_suffix(".csv.json").exists()
    # A real PNG, not an empty figure.
    blob = png.read_bytes()
    assert blob[:8] == PNG_SIGNATURE
    assert len(blob) > 10_000


# --------------------------------------------------------------------------------------------
# Bad input: exit code 2, one line naming file and waypoint/key
# --------------------------------------------------------------------------------------------


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _config_with(tmp_path: Path, pattern: str, replacement: str) -> Path:
    text, n = re.subn(pattern, replacement, DEFAULT_CONFIG.read_text(), count=1)
    assert n == 1, f"config edit {pattern!r} did not apply"
    return _write(tmp_path / "gimbal.toml", text)


def _bad_tour_key(tmp_path: Path) -> tuple[list[str], list[str]]:
    tour = _write(
        tmp_path / "typo.toml", '[[waypoint]]\nname = "left"\nquat = [1, 0, 0, 0]\nhodl = 1.0\n'
    )
    return [str(tour)], [str(tour), "waypoint 1", "'hodl'"]


def _missing_tour(tmp_path: Path) -> tuple[list[str], list[str]]:
    tour = tmp_path / "no_such_tour.toml"
    return [str(tour)], [str(tour)]


def _bad_tour_syntax(tmp_path: Path) -> tuple[list[str], list[str]]:
    tour = _write(tmp_path / "syntax.toml", "[[waypoint]\nquat = [1, 0, 0, 0]\n")
    return [str(tour)], [str(tour), "line 1"]


def _bad_config_key(tmp_path: Path) -> tuple[list[str], list[str]]:
    config = _config_with(tmp_path, r"rate_hz = 100", "rate_hz = 100\nrate = 50")
    return [str(BASIC), "--config", str(config)], [str(config), "[control]", "'rate'"]


def _missing_config(tmp_path: Path) -> tuple[list[str], list[str]]:
    config = tmp_path / "no_such_config.toml"
    return [str(BASIC), "--config", str(config)], [str(config)]


def _unreachable(tmp_path: Path) -> tuple[list[str], list[str]]:
    config = _config_with(tmp_path, r"range_deg = \[-120, 120\]", "range_deg = [-30, 30]")
    tour = _write(
        tmp_path / "pitch.toml",
        '[[waypoint]]\nname = "pitch 60"\naxis_angle = { axis = [0, 1, 0], deg = 60 }\n',
    )
    return [str(tour), "--config", str(config)], [str(tour), "waypoint 1", "pitch 60", "joint 2"]


def _too_short(tmp_path: Path) -> tuple[list[str], list[str]]:
    tour = _write(
        tmp_path / "hasty.toml",
        '[[waypoint]]\nname = "quick"\naxis_angle = { axis = [0, 0, 1], deg = 90 }\n'
        "duration = 0.1\n",
    )
    return [str(tour)], [str(tour), "waypoint 1", "quick", "'duration'"]


def _bad_rate(tmp_path: Path) -> tuple[list[str], list[str]]:
    return [str(BASIC), "--rate", "0"], ["--rate"]


BAD_INPUT = {
    "tour-bad-key": _bad_tour_key,
    "tour-missing": _missing_tour,
    "tour-syntax": _bad_tour_syntax,
    "config-bad-key": _bad_config_key,
    "config-missing": _missing_config,
    "unreachable": _unreachable,
    "duration-too-short": _too_short,
    "rate-zero": _bad_rate,
}


@pytest.mark.parametrize("case", list(BAD_INPUT), ids=list(BAD_INPUT))
def test_cli_run_bad_input_exits_2_with_one_error_line(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args, names = BAD_INPUT[case](tmp_path)
    log = tmp_path / "runs" / "x.csv"
    code = main(["run", *args, "--log", str(log)])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    lines = captured.err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {lines}"
    assert lines[0].startswith(ERROR_PREFIX), lines[0]
    for name in names:
        assert name in lines[0], f"{name!r} not in {lines[0]!r}"
    assert captured.out == ""
    # Validated before anything moves: no run log was begun.
    assert not log.exists()


# --------------------------------------------------------------------------------------------
# Video
# --------------------------------------------------------------------------------------------


def _gl_available(monkeypatch: pytest.MonkeyPatch) -> str | None:
    """sim.render.choose_gl() with MUJOCO_GL unset, without leaving it set in this process."""
    from sim.render import choose_gl

    monkeypatch.setenv("MUJOCO_GL", "probe")  # record the original value for undo ...
    monkeypatch.delenv("MUJOCO_GL")  # ... then unset it for the probe
    return choose_gl()


def test_cli_run_video_writes_a_gif_of_the_motion(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if _gl_available(monkeypatch) is None:
        pytest.skip("no headless GL: neither libEGL nor libOSMesa found (sim.render.choose_gl)")
    from PIL import Image, ImageSequence

    tour = _write(
        tmp_path / "one_move.toml",
        '[[waypoint]]\nname = "yaw 30"\naxis_angle = { axis = [0, 0, 1], deg = 30 }\n',
    )
    gif, log = tmp_path / "x.gif", tmp_path / "x.csv"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    done = subprocess.run(
        [*_script(), "run", str(tour), "--log", str(log), "--video", str(gif)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert f"video: {gif}" in done.stdout
    with Image.open(gif) as image:
        assert image.format == "GIF"
        frames = [
            np.asarray(f.convert("RGB"), dtype=np.float64) for f in ImageSequence.Iterator(image)
        ]
    assert len(frames) > 10
    assert frames[0].shape == (360, 480, 3)
    for k, frame in enumerate(frames):
        assert frame.std() > 10, f"frame {k} is blank (pixel std {frame.std():.1f})"
    # The gimbal turned 30°: the first and last frames differ somewhere.
    assert np.abs(frames[-1] - frames[0]).mean(axis=2).max() > 50


def test_cli_run_rate_the_sim_cannot_step_names_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["run", str(BASIC), "--rate", "30", "--log", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert code == 2
    assert "--rate" in err or "rate_hz" in err, err
