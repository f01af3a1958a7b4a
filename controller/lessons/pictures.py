"""Labelled pictures for the lessons: payload axes in 3-D, rendered frames of the model.

Usage::

    fig, axes = figure(1, 2, "title")
    draw_axes(axes[0], q_library, q_measured, "q₂ q₁")
    save(fig, lab.path("composition.png"))

matplotlib runs with the Agg backend (no display needed). Colours are fixed across lessons so a
reader learns them once: the payload's x axis (its nose) red, y green, z blue; the library's
prediction drawn solid, the backend's measurement dashed on top of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller import quaternion as quat
from controller.errors import GimbalError

AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
AXIS_NAMES = ("x (nose)", "y", "z")


def figure(
    nrows: int = 1,
    ncols: int = 1,
    title: str = "",
    size: tuple[float, float] = (10, 5),
    projection: str | None = None,
) -> tuple[Any, list[Any]]:
    """A figure and its axes as a flat list; ``projection="3d"`` for 3-D axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=size, constrained_layout=True)
    axes = [
        fig.add_subplot(nrows, ncols, i + 1, projection=projection) for i in range(nrows * ncols)
    ]
    if title:
        fig.suptitle(title, fontsize=12)
    return fig, axes


def save(fig: Any, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` and close it."""
    import matplotlib.pyplot as plt

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def draw_axes(ax: Any, library: Any, measured: Any | None = None, title: str = "") -> None:
    """The payload's body axes in world coordinates on a 3-D axes: the library's orientation
    solid, the measured one dashed; unit cube, world axes labelled."""
    for q, style, width, tag in ((library, "-", 3.0, "library"), (measured, "--", 1.5, "measured")):
        if q is None:
            continue
        R = quat.to_matrix(q)
        for i in range(3):
            ax.plot(
                [0, R[0, i]],
                [0, R[1, i]],
                [0, R[2, i]],
                style,
                color=AXIS_COLOURS[i],
                lw=width,
                alpha=0.45 if tag == "library" else 1.0,
                label=f"{AXIS_NAMES[i]} {tag}",
            )
    ax.set_xlim(-1, 1), ax.set_ylim(-1, 1), ax.set_zlim(-1, 1)
    ax.set_xlabel("world x"), ax.set_ylabel("world y"), ax.set_zlabel("world z")
    ax.set_box_aspect((1, 1, 1))
    if title:
        ax.set_title(title, fontsize=10)


def equal_scales(ax: Any, points: Any) -> None:
    """One scale on all three axes of a 3-D panel, a cube around ``points`` (N, 3): a straight
    line then looks straight and an angle looks like itself."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-9) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def axes_legend(ax: Any) -> None:
    """One legend for a :func:`draw_axes` panel (six entries: three axes × library/measured)."""
    ax.legend(fontsize=7, loc="upper left", ncol=2)


def poses_figure(path: str | Path, title: str, panels: Sequence[tuple[str, Any, Any]]) -> Path:
    """One 3-D panel per (title, library q, measured q): the payload's axes, legend on the first."""
    n = len(panels)
    fig, axes = figure(1, n, title, size=(4.2 * n, 4.6), projection="3d")
    for ax, (label, lib, meas) in zip(axes, panels, strict=True):
        draw_axes(ax, lib, meas, label)
    axes_legend(axes[0])
    return save(fig, path)


def unit_sphere(ax: Any) -> None:
    """A light wireframe of the unit sphere with labelled world axes."""
    u, v = np.mgrid[0 : 2 * np.pi : 25j, 0 : np.pi : 13j]
    ax.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.85", lw=0.5)
    ax.set_xlabel("world x"), ax.set_ylabel("world y"), ax.set_zlabel("world z")
    ax.set_box_aspect((1, 1, 1))


def render_poses(
    joints: Sequence[Any], camera: str = "oblique", width: int = 480, height: int = 360
) -> list[np.ndarray]:
    """Rendered RGB frames (H, W, 3) of the MuJoCo model placed kinematically at each joint
    vector [rad] (no physics). Needs a headless GL chosen before mujoco was imported
    (``sim.render.choose_gl``); otherwise a ``GimbalError`` says so."""
    import mujoco

    from sim.mujoco_backend import MujocoBackend

    sim = MujocoBackend(quantize=False)
    try:
        renderer = mujoco.Renderer(sim.model, height=height, width=width)
    except Exception as err:  # mujoco raises FatalError/RuntimeError without a GL context
        raise GimbalError(
            f"rendering the model failed ({err}); set MUJOCO_GL=egl (or osmesa) before mujoco "
            "is imported, as the gimbal command does (sim.render.choose_gl)"
        ) from None
    frames = []
    with renderer:
        for theta in joints:
            sim.set_joint_positions(np.asarray(theta, dtype=np.float64))
            renderer.update_scene(sim.data, camera=camera)
            frames.append(renderer.render().copy())
    return frames


def frames_figure(
    path: str | Path, title: str, frames: Sequence[np.ndarray], captions: Sequence[str]
) -> Path:
    """Rendered frames side by side, each with its caption (which product it shows)."""
    n = len(frames)
    fig, axes = figure(1, n, title, size=(5.2 * n, 4.6))
    for ax, img, caption in zip(axes, frames, captions, strict=True):
        ax.imshow(img)
        ax.set_title(caption, fontsize=9)
        ax.set_xticks([]), ax.set_yticks([])
    return save(fig, path)
