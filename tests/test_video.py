"""Videos: the writer (MP4 through PyAV, GIF through Pillow, on a thread of its own), the overlay,
and ``gimbal run/replay --video`` with ``--fps``/``--size``, read back frame by frame.

The encoders are checked against decoding: what is read back must be what was written (within
H.264's loss), at the rate and size asked for. Rendering runs in subprocesses where it needs a
GL backend chosen before mujoco is first imported.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pytest
from PIL import Image, ImageSequence

from controller.errors import ConfigError
from sim.render import shadow_size
from sim.video import VideoWriter, check_fps, draw_overlay, parse_size

ROOT = Path(__file__).resolve().parent.parent


def frames_of(path: Path) -> list[np.ndarray]:
    """Every frame of an MP4 or GIF as (H, W, 3) uint8 RGB."""
    if path.suffix == ".gif":
        with Image.open(path) as image:
            return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(image)]
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def synthetic(k: int, size: tuple[int, int] = (160, 120)) -> np.ndarray:
    """A frame that differs from the next: a gradient and a square moving right."""
    width, height = size
    frame = np.zeros((height, width, 3), np.uint8)
    frame[..., 0] = np.linspace(0, 255, width, dtype=np.uint8)[None, :]
    frame[..., 2] = 90
    x = (k * 7) % (width - 30)
    frame[40:70, x : x + 30] = (250, 250, 40)
    return frame


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


# ------------------------------------------------------------------------------- the writer


@pytest.mark.parametrize("kind", ["mp4", "gif"])
def test_video_writer_reads_back_what_was_written(tmp_path: Path, kind: str) -> None:
    path = tmp_path / f"v.{kind}"
    written = [synthetic(k) for k in range(30)]
    with VideoWriter(path, fps=12.5 if kind == "gif" else 25, size=(160, 120)) as video:
        for frame in written:
            video.write(frame)
    assert video.frames == 30
    read = frames_of(path)
    assert len(read) == 30
    for a, b in zip(written, read, strict=True):
        assert b.shape == (120, 160, 3)
        assert psnr(a, b) > (30 if kind == "mp4" else 28), psnr(a, b)
    if kind == "mp4":
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            assert stream.codec_context.name == "h264" and float(stream.average_rate) == 25
    else:
        with Image.open(path) as image:
            assert image.info["duration"] == 80 and image.info["loop"] == 0


def test_gif_keeps_colours_that_come_into_view_later(tmp_path: Path) -> None:
    """The payload's faces turn into view mid-run: a palette made once, from the first frame,
    drew them black. Each frame's colours come back."""
    grey = np.full((120, 160, 3), 128, np.uint8)
    later = grey.copy()
    later[30:90, 40:120] = (230, 20, 20)  # a red face
    with VideoWriter(tmp_path / "v.gif", size=(160, 120)) as video:
        for frame in (grey, grey, later, later):
            video.write(frame)
    read = frames_of(tmp_path / "v.gif")  # (Pillow stores a repeated frame once, held longer)
    assert np.abs(read[-1][60, 80].astype(int) - (230, 20, 20)).max() <= 8, read[-1][60, 80]
    assert np.abs(read[0][60, 80].astype(int) - 128).max() <= 8


def test_video_writer_keeps_the_frames_before_a_fault(tmp_path: Path) -> None:
    """A run that stops on a fault: the video up to it is a playable file, not lost."""
    path = tmp_path / "cut.mp4"
    with pytest.raises(RuntimeError, match="the run stopped"), VideoWriter(path) as video:
        for k in range(12):
            video.write(synthetic(k, (480, 360)))
        raise RuntimeError("the run stopped")
    assert len(frames_of(path)) == 12


def test_video_writer_reports_an_encoder_failure_in_one_line(tmp_path: Path, monkeypatch) -> None:
    def broken(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError("No space left on device")

    monkeypatch.setattr(av, "open", broken)
    failed = r"--video .*v.mp4: writing the video failed: No space"
    writer = VideoWriter(tmp_path / "v.mp4", size=(160, 120))
    with pytest.raises(ConfigError, match=failed), writer as video:
        for k in range(40):  # more than the queue holds: the producer is never stuck
            video.write(synthetic(k))


def test_video_writer_refuses_a_frame_of_another_size(tmp_path: Path) -> None:
    with VideoWriter(tmp_path / "v.mp4", size=(160, 120)) as video:
        with pytest.raises(ValueError, match=r"expected a \(120, 160, 3\) uint8 frame"):
            video.write(synthetic(0, (320, 240)))
        video.write(synthetic(0))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("640", "expected WIDTHxHEIGHT"),
        ("axb", "expected WIDTHxHEIGHT"),
        ("641x480", "even numbers"),
        ("3840x2160", "32x32 to 1920x1080"),
        ("16x16", "32x32 to 1920x1080"),
    ],
)
def test_sizes_are_checked(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_size(text)


def test_good_sizes_and_rates() -> None:
    assert parse_size("640x480") == (640, 480) and parse_size("1920X1080") == (1920, 1080)
    for fps in (0.5, 61.0, float("nan")):
        with pytest.raises(ConfigError, match="--fps: expected 1 to 60"):
            check_fps(fps)
    with pytest.raises(ConfigError, match=r"expected a \.mp4 or \.gif"):
        VideoWriter("run.avi")


def test_shadow_map_follows_the_frame() -> None:
    assert shadow_size((480, 360)) == 1024
    assert shadow_size((640, 480)) == 2048
    assert shadow_size((1280, 720)) == 4096 and shadow_size((1920, 1080)) == 4096
    assert shadow_size((160, 120)) == 1024


# ------------------------------------------------------------------------------- the overlay


def test_overlay_is_a_dimmed_panel_of_white_text_at_the_bottom_left() -> None:
    scene = np.full((360, 480, 3), 200, np.uint8)
    lines = ["t = 1.20 s", "q planned = [1.0000, 0.0000, 0.0000, 0.0000]"]
    frame = draw_overlay(scene.copy(), lines)
    changed = np.abs(frame.astype(int) - scene).max(axis=2) > 0
    rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
    assert rows.min() > 360 * 0.75 and rows.max() == 359  # the bottom, nothing above
    assert cols.min() == 0 and cols.max() < 480
    panel = frame[rows.min() :, : cols.max() + 1]
    assert (panel == 255).all(axis=2).sum() > 100  # white strokes
    assert (panel == 80).all(axis=2).mean() > 0.5  # the scene at 40 % behind them
    assert (draw_overlay(scene.copy(), []) == scene).all()


def test_overlay_text_changes_with_its_numbers() -> None:
    scene = np.full((360, 480, 3), 200, np.uint8)
    a = draw_overlay(scene.copy(), ["t = 1.20 s"])
    b = draw_overlay(scene.copy(), ["t = 1.24 s"])
    assert (a != b).any()


# ------------------------------------------------------------------------- the commands, rendered

TOUR = """
name = "video"
[[waypoint]]
name = "yaw"
euler = { seq = "ZYX", deg = [35, 0, 0] }
duration = 1.0
hold = 0.2
"""


def _gimbal(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    return subprocess.run(
        [sys.executable, "-m", "controller.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
        env={**env, "PYTHONPATH": str(ROOT)},
    )


@pytest.fixture(scope="module")
def mp4_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """``gimbal run TOUR --video run.mp4 --fps 10 --size 320x240`` once for the module."""
    tmp = tmp_path_factory.mktemp("video")
    (tmp / "t.toml").write_text(TOUR)
    video, log = tmp / "run.mp4", tmp / "run.csv"
    done = _gimbal(
        "run", "t.toml", "--log", str(log), "--video", str(video), "--fps", "10", "--size",
        "320x240", cwd=tmp,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return video, log, done.stdout


def test_run_video_has_the_asked_rate_size_and_length(mp4_run) -> None:
    from controller.lessons.replay import read_run_log

    video, log, stdout = mp4_run
    assert f"video: {video}" in stdout
    frames = frames_of(video)
    duration = float(read_run_log(log)["t"][-1])
    assert abs(len(frames) - (duration * 10 + 1)) <= 1, (len(frames), duration)
    assert frames[0].shape == (240, 320, 3)
    with av.open(str(video)) as container:
        assert float(container.streams.video[0].average_rate) == 10
    for k, frame in enumerate(frames):
        assert frame.std() > 10, f"frame {k} is blank"
    # The gimbal turned: the first and last frames differ in the middle (the payload).
    middle = (slice(60, 180), slice(100, 220))
    assert np.abs(frames[-1][middle].astype(int) - frames[0][middle]).max() > 60


def test_run_video_carries_the_overlay_and_its_numbers_move(mp4_run) -> None:
    """The bottom-left panel: darker than the floor it covers, and its text changes from frame
    to frame while the floor beside it (no motion there) stays as it was."""
    video, _, _ = mp4_run
    frames = [f.astype(int) for f in frames_of(video)]
    panel = (slice(240 - 40, 240), slice(0, 100))
    floor = (slice(240 - 40, 240), slice(230, 320))
    assert frames[0][panel].mean() < frames[0][floor].mean() - 40
    text_moved = np.abs(frames[-1][panel] - frames[1][panel]).max(axis=2) > 80
    floor_moved = np.abs(frames[-1][floor] - frames[1][floor]).max(axis=2) > 80
    assert text_moved.mean() > 0.01 and floor_moved.mean() < 0.002


def test_replay_video_mp4_side_by_side(mp4_run, tmp_path: Path) -> None:
    _, log, _ = mp4_run
    out = tmp_path / "replay.mp4"
    done = _gimbal(
        "replay", str(log), "--video", str(out), "--fps", "5", "--size", "480x180", cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    frames = frames_of(out)
    assert frames[0].shape == (180, 480, 3)
    assert "frames: planned | achieved" in done.stdout and len(frames) >= 6


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--video", "x.mp4", "--size", "641x480"], "--size: expected even numbers"),
        (["--video", "x.mp4", "--fps", "0"], "--fps: expected 1 to 60"),
        (["--fps", "10"], "--fps/--size: expected --video as well"),
        (["--video", "x.avi"], "--video"),
    ],
)
def test_bad_video_options_are_one_line_before_anything_runs(
    tmp_path: Path, args: list[str], message: str
) -> None:
    (tmp_path / "t.toml").write_text(TOUR)
    done = _gimbal("run", "t.toml", "--log", "r.csv", *args, cwd=tmp_path)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "r.csv").exists()


def test_replay_view_without_a_desktop_is_one_line(mp4_run, tmp_path: Path) -> None:
    _, log, _ = mp4_run
    env_display = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run(
        [sys.executable, "-m", "controller.cli", "replay", str(log), "--view"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**env_display, "PYTHONPATH": str(ROOT)},
    )
    assert done.returncode == 2
    assert "--view: expected a desktop" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
