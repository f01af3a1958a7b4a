"""The composition-order lab: a sequence of elementary turns and its reverse, played one after
the other on the gimbal, their products, and how far apart they end.

Usage::

    result = compose_lab(Lab("runs/compose"), ["x 90", "y 90"], frame="world")

Conventions (``controller.tour.compose_elementary``): with ``frame="world"`` every turn is about
the fixed world axes, so [a, b] is q_b q_a (the later turn stands on the left); with
``frame="body"`` about the payload's moving axes, q_a q_b. Degrees at the edge, radians inside.

Each sequence is played step by step (one relative waypoint per turn). A step that would cross
gimbal lock (e.g. "y 90" then "x 90" about the world axes: at pitch 90° the joints cannot turn
about world x) is refused by the planner before anything moves; the lab then plays that
sequence as one geodesic move to its product, and says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from controller import quaternion as quat
from controller.errors import ConfigError, LimitError, UnreachableError
from controller.lessons.lab import Lab, fmt_q, fmt_v
from controller.lessons.result import POSE_TOLERANCE_DEG, LessonResult
from controller.planner import plan
from controller.tour import FRAMES, compose_elementary, parse_elementary


def _product_name(steps: Sequence[str], frame: str) -> str:
    """``q_y(90°) q_x(90°)`` for world frame [x 90, y 90]; the factors in multiplication order."""
    factors = []
    for s in steps:
        axis, deg = s.split()
        factors.append(f"q_{axis}({float(deg):g}°)")
    return " ".join(reversed(factors) if frame == "world" else factors)


def _waypoints(steps: Sequence[str], frame: str, label: str, hold: float) -> list[dict[str, Any]]:
    wps: list[dict[str, Any]] = [
        {"relative": True, "frame": frame, "compose": [s], "name": f"{label} step {i}"}
        for i, s in enumerate(steps, start=1)
    ]
    wps[-1].update(name=label, hold=hold)
    return wps


def _direct(steps: Sequence[str], frame: str, label: str, hold: float) -> list[dict[str, Any]]:
    """One absolute waypoint at the product of ``steps``."""
    return [{"quat": compose_elementary(steps, frame).tolist(), "name": label, "hold": hold}]


def _playable(lab: Lab, name: str, waypoints: list[dict[str, Any]]) -> str | None:
    """None if the planner accepts the steps from the zero pose, else its reason (one line)."""
    try:
        plan(
            lab.tour(name, {"waypoint": waypoints}), lab.config.motion_limits(), lab.config.gimbal()
        )
    except (LimitError, UnreachableError) as err:
        return str(err).split(": ", 2)[-1]
    return None


def check_turns(steps: Sequence[str], frame: str) -> None:
    """``ConfigError`` (one line) for a malformed turn, an unknown axis or frame."""
    if frame not in FRAMES:
        raise ConfigError(f"--frame: expected one of {', '.join(FRAMES)}, got {frame!r}")
    if not steps:
        raise ConfigError('compose: expected at least one turn such as "x 90", got none')
    for i, s in enumerate(steps, start=1):
        parse_elementary(s, f"compose: turn {i}")


def compose_lab(
    lab: Lab,
    steps: Sequence[str],
    frame: str = "world",
    render: bool = True,
    name: str = "compose",
) -> LessonResult:
    """Play ``steps`` and then their reverse on ``lab``'s backend; see the module docstring.

    Raises ``ConfigError`` (one line) for a malformed step, an unknown axis or frame.
    """
    check_turns(steps, frame)
    steps = [" ".join(s.split()) for s in steps]
    reverse = list(reversed(steps))
    q_a = compose_elementary(steps, frame)
    q_b = compose_elementary(reverse, frame)
    res = LessonResult(name, f"Composition order: {', '.join(steps)} ({frame} axes) and reverse")
    axes_word = "fixed world axes" if frame == "world" else "payload's own (body) axes"
    rule = "the later turn on the left" if frame == "world" else "the later turn on the right"
    res.say(f"Turns about the {axes_word}: {rule}.")

    # Build the tour piece by piece, each time checking that the planner accepts all of it
    # from the zero pose: a step-by-step piece that would cross gimbal lock is played as one
    # geodesic move instead (and the lesson says so).
    tour: list[dict[str, Any]] = []
    home = {"quat": [1.0, 0.0, 0.0, 0.0], "name": "home", "hold": lab.hold}
    undo = [f"{s.split()[0]} {-float(s.split()[1]):g}" for s in reversed(steps)]
    pieces = (
        ("A", _waypoints(steps, frame, "A", lab.hold), _direct(steps, frame, "A", lab.hold)),
        ("back home", _waypoints(undo, frame, "home", lab.hold), [home]),
        ("B", _waypoints(reverse, frame, "B", lab.hold), _direct(reverse, frame, "B", lab.hold)),
    )
    for label, stepwise, direct in pieces:
        why = _playable(lab, name, [*tour, *stepwise])
        if why is None:
            tour += stepwise
            continue
        res.say(
            f"  {label}: step by step the planner refuses: {why}",
            f"  {label}: played as one geodesic move instead (see `gimbal lesson gimbal-lock`).",
        )
        tour += direct
    run = lab.run_tour(name, {"waypoint": tour})
    res.log = run.log_path
    meas = {k: run.poses[k].measured for k in ("A", "B")}

    for label, seq, q in (("A", steps, q_a), ("B", reverse, q_b)):
        euler = np.degrees(quat.to_euler(q, "ZYX"))
        rv = np.degrees(quat.to_rotvec(q))
        m = meas[label]
        res.say(
            f"{label}: {' then '.join(seq)}:  q_{label} = {_product_name(seq, frame)} = {fmt_q(q)}",
            f"    Euler ZYX (yaw, pitch, roll) = {fmt_v(euler, 2, '°')}",
            f"    rotation vector 2 log q = {fmt_v(rv, 2, '°')}  (|r| = {np.linalg.norm(rv):.2f}°)",
            f"    measured payload q = {fmt_q(m)}  "
            f"({run.poses[label].angle_to(q):.3f}° from q_{label})",
        )
        res.check(f"q_{label} measured vs library (angle)", 0.0, run.poses[label].angle_to(q))
    lib_angle = math.degrees(float(quat.angle(q_a, q_b)))
    got_angle = math.degrees(float(quat.angle(meas["A"], meas["B"])))
    delta = quat.delta_world(q_b, q_a)
    res.say(
        f"angle between q_A and q_B: library {lib_angle:.3f}°, measured {got_angle:.3f}°",
        f"    q_A = exp(v/2) q_B with v = {fmt_v(np.degrees(delta), 2, '°')} (world delta)",
        "    the same product both ways round"
        if lib_angle < 1e-9
        else "    order matters: q_A ≠ q_B (these turns do not commute)",
    )
    res.check("angle(q_A, q_B) measured vs library", lib_angle, got_angle, 2 * POSE_TOLERANCE_DEG)
    res.values.update(angle_deg=lib_angle, measured_angle_deg=got_angle)

    from controller.lessons import pictures

    title = (
        f"{', '.join(steps)} vs {', '.join(reverse)} about the {axes_word}: "
        f"{lib_angle:.1f}° apart (measured {got_angle:.1f}°)"
    )
    captions = [
        f"A: {' → '.join(steps)}\nq_A = {_product_name(steps, frame)} = {fmt_q(q_a, 3)}",
        f"B: {' → '.join(reverse)}\nq_B = {_product_name(reverse, frame)} = {fmt_q(q_b, 3)}",
    ]
    if render:
        frames = pictures.render_poses([run.poses["A"].joints, run.poses["B"].joints])
        res.pictures.append(
            pictures.frames_figure(lab.path(f"{name}.png"), title, frames, captions)
        )
    res.pictures.append(
        pictures.poses_figure(
            lab.path(f"{name}-axes.png"),
            title + "\nsolid: library, dashed: measured payload",
            [(c, q, meas[k]) for c, q, k in zip(captions, (q_a, q_b), "AB", strict=True)],
        )
    )
    return res
