"""What a lesson hands back: text lines, checks of library against backend, picture paths.

A lesson computes; the ``gimbal lesson`` command prints. Every number a lesson prints beside a
formula comes from ``controller.quaternion`` (the library) or from the backend's measurement (the
payload's orientation in the run log), and each pair that must agree is a :class:`Check`.

Units: angles in degrees in checks and text (the user's edge), radians everywhere inside.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.lessons.lab import Lab

#: Tracking tolerance [°] of one measured pose at rest against the library (the sim holds a pose
#: within ~0.3°: a dead band of ~2 encoder ticks per joint plus the servo's P-only settling).
POSE_TOLERANCE_DEG = 0.5


@dataclass(frozen=True)
class Check:
    """One number computed two ways: by the library (``expected``) and measured (``got``).

    ``source`` names where ``got`` comes from: ``"backend"`` (the payload sensor or the measured
    joints of the run), ``"plan"`` (the planner's trajectory), or ``"library"`` (an independent
    route through the math, e.g. Rodrigues against q p q⁻¹).
    """

    label: str
    expected: float
    got: float
    tolerance: float
    unit: str = "°"
    source: str = "backend"

    @property
    def error(self) -> float:
        return abs(self.got - self.expected)

    @property
    def ok(self) -> bool:
        return self.error <= self.tolerance


@dataclass
class LessonResult:
    """The outcome of one lesson run: what to print and what was written."""

    name: str
    title: str
    lines: list[str] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    pictures: list[Path] = field(default_factory=list)
    log: Path | None = None
    #: Named values for tests and scripts (e.g. ``"w_after_360"``), radians or plain numbers.
    values: dict[str, float] = field(default_factory=dict)

    def say(self, *text: str) -> None:
        """Append lines of text (formulas with their numbers)."""
        self.lines.extend(text)

    def check(
        self,
        label: str,
        expected: float,
        got: float,
        tolerance: float = POSE_TOLERANCE_DEG,
        unit: str = "°",
        source: str = "backend",
    ) -> Check:
        c = Check(label, float(expected), float(got), float(tolerance), unit, source)
        self.checks.append(c)
        return c

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)


@dataclass(frozen=True)
class Lesson:
    """An entry of the lesson registry: ``run(lab)`` performs it on ``lab``'s backend."""

    name: str
    title: str
    topic: str  # the lecture's slide title it follows
    run: Callable[[Lab], LessonResult]
