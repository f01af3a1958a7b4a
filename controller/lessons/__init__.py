"""Lessons that follow the unit-quaternion lecture, one per topic, in its order, on the gimbal.

Usage::

    from controller.lessons import LESSONS, get_lesson
    from controller.lessons.lab import Lab
    result = get_lesson("slerp").run(Lab("runs/lessons/slerp", quick=True))
    result.lines, result.checks, result.pictures

A small registry (name -> :class:`~controller.lessons.result.Lesson`), not string dispatch:
each lesson is a plain function of a :class:`~controller.lessons.lab.Lab` returning a
:class:`~controller.lessons.result.LessonResult`; the ``gimbal lesson`` command prints it.
"""

from __future__ import annotations

import difflib

from controller.errors import ConfigError
from controller.lessons import basics, groups, interpolation, lock
from controller.lessons.result import Check, Lesson, LessonResult

__all__ = ["LESSONS", "Check", "Lesson", "LessonResult", "get_lesson"]

#: The lessons in the lecture's order.
LESSONS: dict[str, Lesson] = {
    lesson.name: lesson
    for lesson in (
        Lesson(
            "algebra",
            "identity, product, inverse: q⁻¹ q = 1",
            "Unit Quaternion Algebra",
            basics.algebra,
        ),
        Lesson(
            "euler-parameters",
            "q = (cos θ/2, v̂ sin θ/2)",
            "Euler parameters",
            basics.euler_parameters,
        ),
        Lesson(
            "complex-plane",
            "the 2-D analogy e^{i(θ+φ)} = e^{iθ} e^{iφ}",
            "Orientation 2D",
            basics.complex_plane,
        ),
        Lesson(
            "half-angle",
            "why θ/2: Rodrigues vs q p q⁻¹, e^{(π/2)j} k = i",
            "Quaternion and Rodrigues",
            basics.half_angle,
        ),
        Lesson(
            "rotate-vector", "p₂ = q p₁ q⁻¹", "Rotation using Unit quaternion", basics.rotate_vector
        ),
        Lesson(
            "composition",
            "q = q₂ q₁: q₁ first; q₂ q₁ ≠ q₁ q₂",
            "Rotating p by q1 and q2",
            groups.composition,
        ),
        Lesson(
            "tangent-space",
            "tangent vectors q̇ ⊥ q; at the identity w = 0 (Lie algebra)",
            "Tangent space of S^3",
            groups.tangent_space,
        ),
        Lesson(
            "double-cover",
            "q and −q are one pose; 360° gives −q, 720° gives +q",
            "Antipodal Equivalence",
            groups.double_cover,
        ),
        Lesson(
            "exp-log",
            "exp(n̂ θ/2) = q, log q = n̂ θ/2",
            "Exponential & Logarithmic Map",
            groups.exp_log,
        ),
        Lesson(
            "deltas",
            "body and world deltas; exp(log(q₁⁻¹q₂)) q₁ needs commuting q's",
            "How to go from q1 to q2",
            groups.deltas,
        ),
        Lesson(
            "euler-angles",
            "ZYX angles to q, the matrix with its corrected (1,3) entry",
            "Euler angles to Unit quaternion",
            groups.euler_angles,
        ),
        Lesson(
            "slerp",
            "SLERP vs Euler-angle, per-joint and normalised linear interpolation",
            "Spherical linear interpolation (SLERP)",
            interpolation.slerp,
        ),
        Lesson(
            "gimbal-lock",
            "the middle ring toward ±90°: joint speeds and the planner",
            "Euler angles (gimbal lock)",
            lock.gimbal_lock,
        ),
    )
}


def get_lesson(name: str) -> Lesson:
    """The lesson called ``name``, or numbered so in the list (``"8"``, 1-based, as ``gimbal
    lesson`` shows it); ``ConfigError`` with the closest name and the valid ones otherwise."""
    if name.strip().isdigit():
        number = int(name)
        if 1 <= number <= len(LESSONS):
            return list(LESSONS.values())[number - 1]
        raise ConfigError(
            f"lesson: expected a number 1 to {len(LESSONS)} or a name, got {number} "
            "(`gimbal lesson` lists them)"
        )
    try:
        return LESSONS[name]
    except KeyError:
        close = difflib.get_close_matches(name, list(LESSONS), n=1, cutoff=0.5)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ConfigError(
            f"lesson: {hint}expected one of {', '.join(LESSONS)} (or its number), got "
            f"{name!r} (`gimbal lesson` lists them)"
        ) from None
