"""Offscreen frames of the MuJoCo gimbal.

Usage::

    import os; os.environ.setdefault("MUJOCO_GL", "egl")   # before the first `import mujoco`
    from sim.render import render_frame
    img = render_frame(backend.model, backend.data, camera="oblique")   # (H, W, 3) uint8

MuJoCo picks its GL backend when it is first imported, from ``MUJOCO_GL`` ("egl" for headless
GPUs or Mesa's llvmpipe, "osmesa" for pure software, "glfw" with a display). ``choose_gl`` sets it
to the first one whose library loads, so call it before anything imports mujoco.
"""

from __future__ import annotations

import ctypes.util
import os
from collections.abc import Sequence

import numpy as np

__all__ = [
    "CAMERAS",
    "LiveView",
    "Recorder",
    "choose_gl",
    "render_frame",
    "shadow_size",
    "video_renderer",
]

#: Cameras defined in models/gimbal.xml.
CAMERAS = ("oblique", "front")

# The shared library each headless backend needs (Debian: libegl1 + libegl-mesa0, libosmesa6).
_GL_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}


def choose_gl() -> str | None:
    """Set ``MUJOCO_GL`` to the first headless backend whose library is installed; return it.

    Leaves an existing ``MUJOCO_GL`` alone. Returns None when neither EGL nor OSMesa is found.
    """
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend, lib in _GL_LIBRARIES.items():
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            return backend
    return None


def render_frame(
    model: object, data: object, camera: str = "oblique", width: int = 640, height: int = 480
) -> np.ndarray:
    """One RGB frame, shape (height, width, 3), uint8, from a camera of the model."""
    import mujoco  # imported here so that choose_gl() can run first

    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()


def shadow_size(size: tuple[int, int]) -> int:
    """The shadow map [px] a frame of ``size`` needs: the smallest power of two at least twice
    its larger side, 1024 to 4096 (the model's own, for the 1280 x 960 pictures). A software
    renderer spends most of a small frame on the shadow map: 4096 -> 1024 halves the time of a
    480 x 360 frame here, and changes its pixels by 0.2 levels of 255 on average."""
    need = 2 * max(size)
    return min(4096, max(1024, 1 << (need - 1).bit_length()))


def video_renderer(model: object, size: tuple[int, int]) -> object:
    """A ``mujoco.Renderer`` for video frames of ``size`` (width, height): the model's
    offscreen buffer grown to fit (models/gimbal.xml has 1280 x 960) and its shadow map sized to
    the frame (:func:`shadow_size`; the model's own is restored, for whatever renders next)."""
    import mujoco

    width, height = size
    g, quality = model.vis.global_, model.vis.quality  # type: ignore[attr-defined]
    g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
    saved = quality.shadowsize
    quality.shadowsize = shadow_size(size)
    try:
        return mujoco.Renderer(model, height=height, width=width)  # reads them now, once
    finally:
        quality.shadowsize = saved


class Recorder:
    """A run's frames into an MP4 or GIF (:class:`sim.video.VideoWriter`), with the run's
    overlay drawn on each (:func:`sim.video.draw_overlay`).

    Usage::

        with Recorder("run.mp4", backend.model, fps=25, width=480, height=360) as rec:
            ...; rec.set_overlay(["t = 1.20 s", ...])   # the lines now (session.overlay_hook)
            ...; rec.frame(backend.data)      # call every tick; keeps one frame per 1/fps s

    Rendering happens on the caller's thread (the GL context is made there); encoding on the
    writer's, so the two overlap.
    """

    def __init__(
        self,
        path: str,
        model: object,
        fps: float = 25.0,
        camera: str = "oblique",
        width: int = 480,
        height: int = 360,
    ) -> None:
        from sim.video import VideoWriter

        self.path, self.model, self.fps, self.camera = path, model, fps, camera
        self.width, self.height = width, height
        self.overlay: tuple[str, ...] = ()
        self._writer = VideoWriter(path, fps, (width, height))
        self._next = 0.0
        self._renderer: object = None

    def __enter__(self) -> Recorder:
        self._renderer = video_renderer(self.model, (self.width, self.height))
        try:
            self._writer.__enter__()
        except BaseException:
            self._renderer.close()  # type: ignore[attr-defined]
            raise
        return self

    def set_overlay(self, lines: Sequence[str]) -> None:
        """The lines drawn on the frames from now on (empty: none)."""
        self.overlay = tuple(lines)

    def frame(self, data: object) -> None:
        """Render ``data`` if a frame is due at its simulated time."""
        from sim.video import draw_overlay

        t = float(data.time)  # type: ignore[attr-defined]
        if t + 1e-9 < self._next:
            return
        self._next = t + 1.0 / self.fps
        self._renderer.update_scene(data, camera=self.camera)  # type: ignore[attr-defined]
        image = self._renderer.render()  # type: ignore[attr-defined]
        self._writer.write(draw_overlay(image, self.overlay))

    def __exit__(self, *exc: object) -> None:
        self._renderer.close()  # type: ignore[attr-defined]
        self._writer.__exit__(*exc)  # type: ignore[arg-type]


class LiveView:
    """MuJoCo's interactive viewer on a desktop, kept in step with a run at real-time pace.

    Usage::

        with LiveView(backend.model, backend.data) as view:
            ...; view.frame()     # every tick: draws, and waits so sim time follows wall time

    The simulated loop runs far faster than real time; for a person watching, each frame waits
    until the wall clock has caught up with the simulated time.
    """

    def __init__(self, model: object, data: object) -> None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            from controller.errors import ConfigError

            raise ConfigError(
                "--view: expected a desktop (DISPLAY or WAYLAND_DISPLAY), found none; "
                "use --video FILE.mp4 to record it headless instead"
            )
        self.model, self.data = model, data
        self._viewer: object = None
        self._start = 0.0

    def __enter__(self) -> LiveView:
        import time

        import mujoco.viewer

        self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self._start = time.monotonic() - float(self.data.time)  # type: ignore[attr-defined]
        return self

    def frame(self, data: object = None) -> None:
        """Draw the current state (``data`` is the one given at construction; accepted so a
        view and a :class:`Recorder` are called alike)."""
        import time

        ahead = float(self.data.time) - (time.monotonic() - self._start)  # type: ignore[attr-defined]
        if ahead > 0:
            time.sleep(ahead)
        self._viewer.sync()  # type: ignore[attr-defined]

    def __exit__(self, *exc: object) -> None:
        self._viewer.close()  # type: ignore[attr-defined]
