"""A run's outputs: checked before it connects, one run per log, written whole, and a write that
fails mid-run (a full disk) is a deliberate stop with a complete record up to it.

A full disk is made real with RLIMIT_FSIZE in a child process: past the limit every write of a
file fails with EFBIG ("File too large"), as writes to a full disk fail with ENOSPC.
"""

from __future__ import annotations

import csv
import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.outputs import replace_atomically
from controller.runlog import COLUMNS, RunLog
from tests.dxl_helpers import run_on_bus, short_tour
from tests.emulator_process import EmulatorProcess

ROOT = Path(__file__).resolve().parent.parent
BASIC = str(ROOT / "config" / "tours" / "basic.toml")
SHORT = "[[waypoint]]\naxis_angle = { axis = [0, 0, 1], deg = 20 }\n"


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["run", *args])
    out, err = capsys.readouterr()
    return code, out, err


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gimbal run: error: "), lines[0]
    return lines[0]


@pytest.fixture
def tour(tmp_path: Path) -> str:
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return str(path)


@pytest.mark.parametrize(
    "where, expected",
    [
        ("a-file/x.csv", "cannot write there: {tmp}/a-file is not a folder"),
        ("a-folder", "expected a file, got a folder"),
        ("/dev/full", "cannot write it: No space left on device"),
    ],
)
def test_a_log_that_cannot_be_written_is_refused_before_the_run(
    tmp_path, capsys, tour, where, expected
):
    (tmp_path / "a-file").write_text("not a folder")
    (tmp_path / "a-folder").mkdir()
    log = where if where.startswith("/") else str(tmp_path / where)
    code, out, err = _run(capsys, tour, "--log", log)
    assert code == 2
    assert out == ""  # no table: nothing ran
    line = _one_error_line(err)
    assert f"run log {log}: {expected.format(tmp=tmp_path)}" in line


@pytest.mark.parametrize(
    "plot, expected",
    [
        ("/dev/full", "expected a file name ending .png, .svg or .pdf, got no suffix"),
        ("run.jpeg", "expected a file name ending .png, .svg or .pdf, got .jpeg"),
        ("a-file/run.png", "cannot write there: {tmp}/a-file is not a folder"),
    ],
)
def test_a_plot_that_cannot_be_written_is_refused_before_the_run(
    tmp_path, capsys, tour, plot, expected
):
    (tmp_path / "a-file").write_text("not a folder")
    path = plot if plot.startswith("/") else str(tmp_path / plot)
    log = tmp_path / "run.csv"
    code, out, err = _run(capsys, tour, "--log", str(log), "--plot", path)
    assert code == 2
    assert out == ""
    assert f"--plot {path}: {expected.format(tmp=tmp_path)}" in _one_error_line(err)
    assert not log.exists()  # refused before the log was begun
    assert not Path("/dev/full.png").exists()


def test_a_second_run_on_the_same_log_is_refused_naming_the_first(tmp_path, capsys, tour):
    log = tmp_path / "run.csv"
    with RunLog(log, {"tour": "the first"}) as first:
        first.begin()
        first.row(tuple(float(i) for i in range(len(COLUMNS))))
        code, _, err = _run(capsys, tour, "--log", str(log))
        assert code == 2
        line = _one_error_line(err)
        assert f"run log {log}: another run is writing it (pid {os.getpid()}, started " in line
        assert json.loads(log.with_suffix(".csv.json").read_text())["tour"] == "the first"
    rows = list(csv.reader(log.open()))
    assert rows[0] == list(COLUMNS) and len(rows) == 2  # the first run's log, whole
    code, _, _ = _run(capsys, tour, "--log", str(log))  # and once it ended, the log is free
    assert code == 0


def _limited(limit_bytes: int) -> None:
    """In the child: files may grow to ``limit_bytes``; a write past it fails (EFBIG)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # else the kernel kills the writer
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))


def test_a_disk_that_fills_mid_run_stops_it_with_a_whole_log(tmp_path):
    log = tmp_path / "basic.csv"
    limit = 60_000  # ~170 rows of the 1700 the tour writes; the sidecar stays below it
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "run", BASIC, "--log", str(log)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        preexec_fn=lambda: _limited(limit),
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert f"run log {log}: writing failed after " in lines[0]
    assert "File too large; the run was stopped there" in lines[0]
    rows = list(csv.reader(log.open()))
    assert rows[0] == list(COLUMNS)
    assert all(len(r) == len(COLUMNS) for r in rows[1:])  # no row cut short
    assert log.stat().st_size <= limit
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    assert meta["rows"] == len(rows) - 1 > 0
    assert meta["lost_rows"] > 0
    assert meta["ended"]["status"] == "fault"
    assert "writing failed" in meta["ended"]["error"]
    times = [float(r[0]) for r in rows[1:]]
    assert times == sorted(times) and times[-1] < 17.0  # it stopped, early and in order


def test_a_plot_that_meets_a_full_disk_is_a_clear_error_and_no_half_file(tmp_path, capsys):
    log = tmp_path / "run.csv"
    code, _, _ = _run(capsys, BASIC, "--log", str(log))
    assert code == 0
    out = tmp_path / "run.png"
    script = (
        "import sys\n"
        "from controller.errors import OutputError\n"
        "from controller.plots import plot_run\n"
        "try:\n"
        f"    plot_run({str(log)!r}, {str(out)!r})\n"
        "except OutputError as err:\n"
        "    print(err)\n"
        "    sys.exit(2)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        cwd=ROOT,
        preexec_fn=lambda: _limited(20_000),  # a PNG of the run is ~150 KB
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout.strip() == f"plot {out}: cannot write it: File too large"
    assert not out.exists()
    assert not list(tmp_path.glob(".run.png.*"))  # no temporary left behind


def test_a_sidecar_replaced_atomically_keeps_the_old_one_when_writing_fails(tmp_path, monkeypatch):
    path = tmp_path / "run.csv.json"
    path.write_text('{"ended": "the old, whole"}\n')
    real_write = os.write
    calls = []

    def failing(fd: int, data: bytes) -> int:
        calls.append(len(data))
        if len(calls) > 1:
            raise OSError(28, "No space left on device")
        return real_write(fd, bytes(data)[:5])  # a short write first, then the disk is full

    monkeypatch.setattr(os, "write", failing)
    with pytest.raises(OSError, match="No space"):
        replace_atomically(path, b'{"ended": "new"}\n')
    monkeypatch.undo()
    assert path.read_text() == '{"ended": "the old, whole"}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["run.csv.json"]


def test_a_full_disk_on_the_bus_stops_the_run_with_every_servo_released(tmp_path):
    """The same fault on the Dynamixel backend (the emulator in its own process, out of the
    limit's reach): the stop holds and releases torque per on_exit, as for any fault."""
    log = tmp_path / "run.csv"
    with EmulatorProcess([]) as emu:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "controller.cli",
                *run_on_bus(short_tour(tmp_path), emu.port, log),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env={**os.environ, "XDG_STATE_HOME": str(tmp_path)},
            preexec_fn=lambda: _limited(30_000),  # ~90 of the tour's ~270 rows
            timeout=120,
        )
        servos = emu.command("state")["servos"]
    assert proc.returncode == 2, proc.stderr
    assert f"run log {log}: writing failed after " in _one_error_line(proc.stderr)
    assert {k: s["torque"] for k, s in servos.items()} == {"1": 0, "2": 0, "3": 0}
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    assert meta["ended"]["status"] == "fault"
    assert meta["rows"] == sum(1 for _ in log.open()) - 1


def test_files_replaced_atomically_get_the_mode_of_any_new_file(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    path = tmp_path / "run.csv.json"
    replace_atomically(path, b"{}\n")
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_a_log_to_dev_null_runs_and_leaves_nothing_beside_it(capsys, tour):
    code, out, _ = _run(capsys, tour, "--log", os.devnull)
    assert code == 0
    assert out.rstrip().splitlines()[-1] == f"log: {os.devnull}"
    assert not Path(os.devnull + ".json").exists()


def test_the_run_picture_names_the_joints_marks_the_segments_and_keeps_joints_apart(
    tmp_path, capsys
):
    from controller.plots import run_figure

    log = tmp_path / "run.csv"
    code, _, _ = _run(capsys, BASIC, "--log", str(log))
    assert code == 0
    fig = run_figure(log)
    joints = fig.axes[2]
    labels = [text.get_text() for text in joints.get_legend().get_texts()]
    assert labels == ["outer (1)", "middle (2)", "inner (3)"]
    measured = [line for line in joints.get_lines() if line.get_label() in labels]
    assert len({line.get_linestyle() for line in measured}) == 3  # apart where they coincide
    segments = np.loadtxt(log, delimiter=",", skiprows=1, usecols=COLUMNS.index("segment"))
    starts = int(np.count_nonzero(np.diff(segments)))
    assert starts == 12  # 13 segments in the basic tour
    marks = [line for line in fig.axes[0].get_lines() if line.get_gid() == "segment-start"]
    assert len(marks) == starts
    assert len(fig.axes[0].texts) == starts  # numbered as in the run table
