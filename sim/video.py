"""Video files of rendered frames: MP4 (H.264 through PyAV, whose wheel ships FFmpeg and x264)
or animated GIF (Pillow), encoded on a thread of its own while the caller renders the next frame.

Usage::

    with VideoWriter("run.mp4", fps=25, size=(480, 360)) as video:
        for frame in frames:                       # (360, 480, 3) uint8 RGB
            video.write(draw_overlay(frame, ["t = 1.20 s", "error: 0.12°"]))

Frames stream to the encoder through a short queue (an MP4 holds a few frames in memory
whatever the length of the run; a GIF, written at the end, one byte a pixel of each), and a run
that stops on a fault leaves a playable file up to that frame (the writer always finishes the
file on exit). A GIF gets a palette per frame, made on the
encoder's thread; it is several times the size of the MP4 (the basic tour: ~10 MB against
~0.4 MB), so MP4 is the format to share.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from controller.errors import ConfigError

__all__ = [
    "DEFAULT_FPS",
    "DEFAULT_SIZE",
    "FORMATS",
    "MAX_SIZE",
    "VideoWriter",
    "draw_overlay",
    "draw_text",
    "parse_size",
]

#: Frames per second when none is given.
DEFAULT_FPS = 25.0
#: (width, height) [px] when none is given.
DEFAULT_SIZE = (480, 360)
#: The largest frame [px]: 1080p.
MAX_SIZE = (1920, 1080)
#: File suffixes written.
FORMATS = (".mp4", ".gif")
#: H.264 quality (x264's constant rate factor: 0 lossless, 23 its default, 51 worst). 26 keeps
#: the overlay's text sharp and the basic tour's default video well under 1 MB.
CRF = 26
# Frames waiting for the encoder: enough to smooth out a slow frame, few enough to bound memory.
_QUEUE = 8


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` as (640, 480): even numbers (H.264's 4:2:0), 32 × 32 to 1920 × 1080."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    check_size((width, height))
    return width, height


def check_size(size: tuple[int, int]) -> None:
    """Refuse a frame size the encoders or the renderer cannot take, naming the limit."""
    width, height = size
    if not (32 <= width <= MAX_SIZE[0] and 32 <= height <= MAX_SIZE[1]):
        raise ConfigError(
            f"--size: expected 32x32 to {MAX_SIZE[0]}x{MAX_SIZE[1]} pixels, got {width}x{height}"
        )
    if width % 2 or height % 2:
        raise ConfigError(
            f"--size: expected even numbers (H.264 stores colour per 2 x 2 pixels), "
            f"got {width}x{height}"
        )


def check_fps(fps: float) -> None:
    if not (1.0 <= fps <= 60.0):  # also refuses nan
        raise ConfigError(f"--fps: expected 1 to 60 frames per second, got {fps:g}")


class VideoWriter:
    """An MP4 or GIF file written frame by frame, encoded on a background thread.

    Parameters
    ----------
    path : str or Path
        ``.mp4`` (H.264, yuv420p, constant rate factor :data:`CRF`) or ``.gif`` (loops).
    fps : float
        Frames per second, 1 to 60.
    size : (int, int)
        (width, height) [px] of every frame written; even, at most :data:`MAX_SIZE`.
    """

    def __init__(
        self, path: str | Path, fps: float = DEFAULT_FPS, size: tuple[int, int] = DEFAULT_SIZE
    ) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in FORMATS:
            raise ConfigError(f"--video {path}: expected a .mp4 or .gif file name")
        check_fps(fps)
        check_size(size)
        self.fps, self.size, self.kind = float(fps), size, suffix[1:]
        self.frames = 0
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(_QUEUE)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def __enter__(self) -> Self:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        encode = self._encode_mp4 if self.kind == "mp4" else self._encode_gif
        self._thread = threading.Thread(target=self._run, args=(encode,), name="video encoder")
        self._thread.daemon = True
        self._thread.start()
        return self

    def write(self, frame: np.ndarray) -> None:
        """Queue one RGB frame (height, width, 3) uint8 of the writer's size (copied)."""
        height, width = self.size[1], self.size[0]
        if frame.shape != (height, width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"expected a ({height}, {width}, 3) uint8 frame, got {frame.shape} {frame.dtype}"
            )
        self._raise_error()
        self._queue.put(np.array(frame, copy=True))
        self.frames += 1

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Finish the file (also after an error: the video up to that frame is kept)."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if exc is None:
            self._raise_error()

    # ------------------------------------------------------------------------------ encoders

    def _raise_error(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise ConfigError(f"--video {self.path}: writing the video failed: {error}") from error

    def _frames(self) -> Any:
        while (frame := self._queue.get()) is not None:
            yield frame

    def _run(self, encode: Any) -> None:
        try:
            encode()
        except BaseException as exc:  # reported to the caller's thread by write/__exit__
            self._error = exc
            with contextlib.suppress(queue.Empty):  # unblock a producer waiting on put()
                while True:
                    self._queue.get_nowait()
            for _ in self._frames():  # take the rest until the end marker, unencoded
                pass

    def _encode_mp4(self) -> None:
        import av

        # faststart: the index at the front, so a browser plays it while it downloads.
        faststart = {"movflags": "+faststart"}
        with av.open(str(self.path), mode="w", container_options=faststart) as container:
            stream = container.add_stream("libx264", rate=round(self.fps))
            stream.width, stream.height = self.size
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": str(CRF), "preset": "veryfast"}
            for frame in self._frames():
                picture = av.VideoFrame.from_ndarray(frame, format="rgb24")
                container.mux(stream.encode(picture))
            container.mux(stream.encode(None))  # flush the encoder's delayed frames

    def _encode_gif(self) -> None:
        from PIL import Image

        frames: list[Any] = []
        for frame in self._frames():
            # A palette per frame (fast octree, ~5 ms here): one palette made from the first
            # frame lacked the colours that came into view later (the payload's faces turned
            # black). No dithering: it would change pixels that did not, and grow the file.
            image = Image.fromarray(frame)
            method = Image.Quantize.FASTOCTREE
            frames.append(image.quantize(colors=255, method=method, dither=Image.Dither.NONE))
        if not frames:
            return
        frames[0].save(
            self.path,
            save_all=True,
            append_images=frames[1:],
            duration=round(1000 / self.fps),
            loop=0,
            optimize=False,
        )


# ---------------------------------------------------------------------------------- overlay


@cache
def _font(size: int) -> Any:
    """DejaVu Sans (shipped with matplotlib) at ``size`` px; Pillow's own font without it."""
    from PIL import ImageFont

    try:
        from matplotlib import font_manager

        return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)
    except (ImportError, OSError):
        return ImageFont.load_default(size)


def draw_overlay(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``lines`` in a dimmed panel at its bottom-left corner
    (the floor: the gimbal stands in the middle), in white type sized to the frame (1/27 of its
    height, at least 9 px): drawn in place, and returned."""
    if not lines:
        return frame
    from PIL import Image, ImageDraw

    height = frame.shape[0]
    size = max(9, round(height / 27))
    font = _font(size)
    pad, step = size // 2, round(size * 1.25)
    widths = [font.getlength(line) for line in lines]
    box_w = min(frame.shape[1], round(max(widths)) + 2 * pad)
    box_h = min(height, step * len(lines) + 2 * pad - (step - size))
    panel = frame[height - box_h :, :box_w]
    panel[:] = (panel.astype(np.uint16) * 2 // 5).astype(np.uint8)  # 40 % of the scene
    image = Image.fromarray(panel)
    draw = ImageDraw.Draw(image)
    for k, line in enumerate(lines):
        draw.text((pad, pad + k * step), line, font=font, fill=(255, 255, 255))
    panel[:] = np.asarray(image)
    return frame


def draw_text(frame: np.ndarray, xy: tuple[int, int], text: str) -> np.ndarray:
    """``text`` in black at ``xy`` (left, top) [px] of ``frame``, in the overlay's type size:
    a caption on the scene's light background; drawn in place, and returned."""
    from PIL import Image, ImageDraw

    size = max(9, round(frame.shape[0] / 27))
    band = frame[xy[1] : xy[1] + round(size * 1.4)]
    image = Image.fromarray(band)
    ImageDraw.Draw(image).text((xy[0], 0), text, font=_font(size), fill=(0, 0, 0))
    band[:] = np.asarray(image)
    return frame
