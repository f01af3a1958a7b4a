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

import numpy as np

__all__ = [
    "CAMERAS",
    "LiveView",
    "Recorder",
    "choose_gl",
    "render_frame",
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


class Recorder:
    """Frames of a run into an animated GIF (Pillow) or MP4 (imageio with ffmpeg, if installed).

    Usage::

        with Recorder("run.gif", backend.model, fps=25) as rec:
            ...; rec.frame(backend.data)      # call every tick; keeps one frame per 1/fps s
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
        self.path, self.model, self.fps, self.camera = path, model, fps, camera
        self.width, self.height = width, height
        self.frames: list[np.ndarray] = []
        self._next = 0.0
        self._renderer: object = None

    def __enter__(self) -> Recorder:
        import mujoco

        self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        return self

    def frame(self, data: object) -> None:
        """Render ``data`` if a frame is due at its simulated time."""
        t = float(data.time)  # type: ignore[attr-defined]
        if t + 1e-9 < self._next:
            return
        self._next = t + 1.0 / self.fps
        self._renderer.update_scene(data, camera=self.camera)  # type: ignore[attr-defined]
        self.frames.append(self._renderer.render().copy())  # type: ignore[attr-defined]

    def __exit__(self, *exc: object) -> None:
        self._renderer.close()  # type: ignore[attr-defined]
        if self.frames:
            self.save()

    def save(self) -> None:
        if self.path.lower().endswith(".gif"):
            from PIL import Image

            images = [Image.fromarray(f) for f in self.frames]
            images[0].save(
                self.path,
                save_all=True,
                append_images=images[1:],
                duration=round(1000 / self.fps),
                loop=0,
            )
            return
        try:
            import imageio.v3 as iio
        except ImportError:
            from controller.errors import ConfigError

            raise ConfigError(
                f"--video {self.path}: MP4 needs imageio with ffmpeg "
                "(pip install imageio imageio-ffmpeg); a .gif works without"
            ) from None
        iio.imwrite(self.path, np.stack(self.frames), fps=self.fps)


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
                "use --video FILE.gif to record the run headless instead"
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
