"""Tour files: target orientations written in TOML, read into frozen dataclasses for the planner.

Usage::

    from controller.tour import load_tour
    tour = load_tour("config/tours/basic.toml")
    for wp in tour.waypoints:
        wp.q, wp.hold, wp.duration          # unit quaternion (w, x, y, z); seconds

Format (see ``config/tours/*.toml`` for commented examples)::

    name = "basic"                          # optional label
    description = "..."                     # optional, for people
    interpolation = "slerp"                 # or "smooth"; default "slerp"
    start = { euler = { seq = "ZYX", deg = [0, 0, 0] } }   # optional, default identity

    [limits]                                # optional; each overrides the gimbal config's
    max_angular_velocity_deg_s = 90         # payload, world frame
    max_angular_acceleration_deg_s2 = 180
    max_joint_velocity_deg_s = 120          # every joint (min with each servo's own)
    max_joint_acceleration_deg_s2 = 360

    [[waypoint]]                            # one table per target, in order
    name = "look left"                      # optional label
    axis_angle = { axis = [0, 0, 1], deg = 90 }
    hold = 1.0                              # dwell after arriving [s], >= 0, default 0
    duration = 2.0                          # time for the move into it [s], > 0; omitted = as
                                            # fast as the limits allow
    shortest = true                         # false: follow the rotation as written

Each waypoint (and ``start``) gives its orientation in exactly one form:

- ``quat = [w, x, y, z]``: normalized if |q| is within 1e-6 of 1, otherwise rejected.
- ``axis_angle = { axis = [x, y, z], deg = 90 }``: right-hand rule; the axis is normalized.
- ``rotvec_deg = [x, y, z]``: rotation vector, its length is the angle in degrees.
- ``euler = { seq = "ZYX", deg = [a, b, c] }``: scipy's rule, upper case = intrinsic (moving
  axes), lower case = extrinsic (fixed axes); "ZYX" is yaw, pitch, roll.
- ``compose = ["x 90", "y 90"]``: elementary turns, applied one after another. Each item is
  ``[-]<axis> <degrees>``: axis ``x``, ``y`` or ``z``, optionally ``-`` for the negative axis,
  whitespace, then a signed decimal number, no exponent (``"z -45"``, ``"-z 45"``, ``"y 12.5"``).
  With ``frame = "world"`` (default) every turn is about the fixed world axes, so the list above
  is q_y(90°) q_x(90°); with ``frame = "body"`` about the payload's moving axes: q_x(90°) q_y(90°).

``relative = true`` applies the waypoint's rotation r after the previous waypoint's orientation:
about the world axes, q = r q_prev (``frame = "world"``, default), or about the payload's own axes,
q = q_prev r (``frame = "body"``). With ``compose`` the one ``frame`` key names the axes of both
steps: a relative body-frame compose turns about the payload's own axes throughout. The first
waypoint's "previous" is ``start``, never the gimbal's present pose, so a tour means the same
thing wherever the gimbal happens to be; the planner then plans the first move from the present
pose to waypoint 1.

Signs: q and −q are the same orientation, but the planner moves along S³, so every quaternion
is kept with its sign exactly as computed (never canonicalized). With ``shortest = true`` the
planner takes the shorter arc (a waypoint equal to −q of the previous means no motion); with
``shortest = false`` it follows the arc as written: a relative 270° turn turns 270°. One move is
one arc, so with ``shortest = false`` a relative ``axis_angle``/``rotvec_deg`` turn must be
under 360°, and no move may be a full turn (q = −q_prev), whose axis is undefined.

Ranges: ``hold`` 0 to 86 400 s (a day), ``duration`` 0.001 to 86 400 s; every angle within
±3600° (ten turns); ``[limits]`` velocities 0.1 to 10 000 °/s, accelerations 0.1 to 100 000 °/s²;
at most 1000 waypoints. Outside them a tour is refused, never clamped.

Every error is a :class:`~controller.errors.ConfigError` of one line naming the file, the waypoint
(1-based) and the key, e.g. ``x.toml: waypoint 3: key 'axis_angle.axis': expected a non-zero
3-vector, got [0, 0, 0]``. Angles are degrees in the file and radians in the dataclasses.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller import quaternion as quat
from controller import scalar
from controller import toml_fields as fields
from controller.errors import ConfigError
from controller.toml_fields import loads_toml, read_toml

__all__ = [
    "EULER_SEQUENCES",
    "FORMS",
    "FRAMES",
    "INTERPOLATIONS",
    "Tour",
    "TourLimits",
    "Waypoint",
    "compose_elementary",
    "load_tour",
    "loads_tour",
    "orientation_from_table",
    "parse_elementary",
    "parse_tour",
]

Quat = tuple[float, float, float, float]

#: The orientation forms; a waypoint or ``start`` gives exactly one.
FORMS = ("quat", "axis_angle", "rotvec_deg", "euler", "compose")
FRAMES = ("world", "body")
INTERPOLATIONS = ("slerp", "smooth")
#: The 12 axis sequences; upper case = intrinsic, lower case = extrinsic (24 strings in all).
EULER_SEQUENCES = (
    *("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"),  # Tait-Bryan: three different axes
    *("XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ"),  # proper Euler: first axis = last
)

_WAYPOINT_KEYS = (
    *FORMS,
    "joints_deg",
    "relative",
    "frame",
    "hold",
    "duration",
    "name",
    "shortest",
)
#: The keys a joint-space waypoint (``joints_deg``) may have.
_JOINT_WAYPOINT_KEYS = ("joints_deg", "hold", "duration", "name")
_START_KEYS = (*FORMS, "frame")
_TOP_KEYS = ("name", "description", "interpolation", "start", "limits", "waypoint")
# TOML key -> TourLimits field; all in degrees in the file, radians in the dataclass.
_LIMIT_KEYS = {
    "max_angular_velocity_deg_s": "max_angular_velocity",
    "max_angular_acceleration_deg_s2": "max_angular_acceleration",
    "max_joint_velocity_deg_s": "max_joint_velocity",
    "max_joint_acceleration_deg_s2": "max_joint_acceleration",
}
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}

# Physical ranges, checked where the file is read (a tour of nonsense is refused, never
# clamped or planned): times up to a day, limits from a crawl to far past any servo, angles up
# to ten turns either way (a demonstrator shows 720°; beyond that only float error grows).
#: Longest ``hold`` or ``duration`` [s].
MAX_TIME_S = 86_400.0
#: Shortest ``duration`` [s]: one tick of the fastest control loop.
MIN_DURATION_S = 0.001
#: Largest angle written anywhere in a tour [°].
MAX_ANGLE_DEG = 3600.0
#: Most waypoints in one tour: planning takes ~2.5 ms a waypoint, so this plans in seconds.
MAX_WAYPOINTS = 1000
#: [limits] ranges [°/s] and [°/s²].
VELOCITY_RANGE_DEG_S = (0.1, 10_000.0)
ACCELERATION_RANGE_DEG_S2 = (0.1, 100_000.0)
# "[-]<axis> <degrees>": a plain decimal, no exponent, no nan/inf (float() would accept those).
_ELEMENTARY = re.compile(r"\s*(-?)([xyz])\s+([+-]?(?:\d+(?:\.\d*)?|\.\d+))\s*")
_ELEMENTARY_FORM = '"<axis> <degrees>" with axis x, y, z, -x, -y or -z (e.g. "x 90", "-z 45")'
# A move whose S³ arc has a vector part this small and w < 0 is a full turn: no defined axis.
_FULL_TURN_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class TourLimits:
    """Limits a tour sets over the gimbal config's; None where the tour leaves them alone.

    Velocities in [rad/s], accelerations in [rad/s²]. ``max_angular_*`` bound the payload's
    angular motion in the world frame; ``max_joint_*`` bound every joint (the planner takes the
    smaller of this and each servo's own limit).
    """

    max_angular_velocity: float | None = None
    max_angular_acceleration: float | None = None
    max_joint_velocity: float | None = None
    max_joint_acceleration: float | None = None


@dataclass(frozen=True, slots=True)
class Waypoint:
    """One target of a tour.

    Attributes
    ----------
    index : int
        1-based position in the file, as in error messages.
    q : tuple of 4 floats
        Absolute target orientation (w, x, y, z), unit, sign exactly as computed.
    hold : float
        Dwell after arriving [s], >= 0.
    duration : float or None
        Time for the move into this waypoint [s]; None = as fast as the limits allow.
    shortest : bool
        True: the planner takes the shorter arc to ``q``; False: the S³ arc as written.
    name : str or None
        Optional label.
    rotation : tuple of 4 floats or None
        For ``relative`` waypoints the rotation r as written (q = r q_prev or q_prev r); else None.
    joints : tuple of 3 floats or None
        For a joint-space waypoint (``joints_deg``) the joint angles [rad], outer to inner; its
        ``q`` is then None: the orientation is the gimbal's FK of them, for the planner to know.
    """

    index: int
    q: Quat | None
    hold: float = 0.0
    duration: float | None = None
    shortest: bool = True
    name: str | None = None
    rotation: Quat | None = None
    joints: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class Tour:
    """A parsed, validated tour: what the planner follows, in order.

    ``source`` is the file (or ``"<string>"``) for messages; ``start`` (w, x, y, z) is the
    orientation the first relative waypoint is relative to (default identity).
    """

    name: str | None
    description: str | None
    source: str
    start: Quat
    waypoints: tuple[Waypoint, ...]
    interpolation: str = "slerp"
    limits: TourLimits = TourLimits()


# --------------------------------------------------------------------------------------------
# Messages and value readers
# --------------------------------------------------------------------------------------------


def _as_quat(q: NDArray[np.float64]) -> Quat:
    w, x, y, z = (float(c) for c in q)
    return (w, x, y, z)


# --------------------------------------------------------------------------------------------
# Orientation forms
# --------------------------------------------------------------------------------------------


def parse_elementary(text: Any, where: str = "elementary rotation") -> NDArray[np.float64]:
    """Quaternion (w, x, y, z), shape (4,), of one elementary turn such as ``"x 90"``.

    Grammar: ``[-]<axis> <degrees>``, axis ``x``, ``y`` or ``z`` (``-`` for the negative axis),
    whitespace, a decimal number of degrees (sign allowed, no exponent). The sign of the
    result is as computed, (cos θ/2, n̂ sin θ/2): ``"x 360"`` is −1. ``ConfigError`` otherwise,
    its message starting with ``where``.
    """
    match = _ELEMENTARY.fullmatch(text) if isinstance(text, str) else None
    if match is None:
        raise ConfigError(f"{where}: expected {_ELEMENTARY_FORM}, got {fields.show(text)}")
    sign, axis, deg = match.groups()
    angle = float(deg)
    if not abs(angle) <= MAX_ANGLE_DEG:
        raise ConfigError(
            f"{where}: expected an angle within ±{MAX_ANGLE_DEG:g}°, got {fields.show(text)}"
        )
    n = np.array(_AXES[axis]) * (-1.0 if sign else 1.0)  # "-x 90" is the turn "x -90"
    return quat.from_axis_angle(n, math.radians(angle))


def compose_elementary(
    items: Sequence[Any], frame: str = "world", where: str = "compose"
) -> NDArray[np.float64]:
    """Product of elementary turns (``"x 90"``, ...) applied one after another, shape (4,).

    ``frame="world"``: each turn about the fixed axes, so [a, b] is q_b q_a (later on the left);
    ``frame="body"``: about the moving axes, q_a q_b. An empty list is the identity.
    """
    if frame not in FRAMES:
        raise ConfigError(
            f"{where}: expected frame one of {', '.join(FRAMES)}, got {fields.show(frame)}"
        )
    q = quat.identity()
    for i, item in enumerate(items, start=1):
        step = parse_elementary(item, f"{where}, item {i}")
        q = quat.multiply(step, q) if frame == "world" else quat.multiply(q, step)
    return q


def _read_orientation(
    table: Mapping[str, Any], where: str, relative: bool
) -> tuple[NDArray[np.float64], str, float | None]:
    """(q, form, written angle in degrees or None) of the one orientation form in ``table``."""
    forms = [k for k in FORMS if k in table]
    if not forms:
        raise ConfigError(
            f"{where}: expected exactly one orientation key ({', '.join(FORMS)}), got none"
            + (f" (keys given: {', '.join(table)})" if table else "")
        )
    if len(forms) > 1:
        keys = ", ".join(f"'{k}'" for k in forms)
        raise ConfigError(
            f"{where}: keys {keys}: expected exactly one orientation form, got {len(forms)}"
        )
    form = forms[0]
    value = table[form]
    frame = table.get("frame", "world")
    if frame not in FRAMES:
        raise fields.wrong(where, "frame", "one of " + ", ".join(f'"{f}"' for f in FRAMES), frame)
    if "frame" in table and not relative and form != "compose":
        raise fields.error(
            where,
            "frame",
            "'frame' only with relative = true or compose (it names their axes)",
            f"frame = {fields.show(frame)} with {form} and no relative",
        )
    written: float | None = None

    angle = f"an angle in degrees, within ±{MAX_ANGLE_DEG:g}"
    if form == "quat":
        q = np.array(fields.vector(value, 4, where, "quat", "a quaternion [w, x, y, z]"))
        n = scalar.length(q)
        if n == 0:
            raise fields.error(
                where, "quat", "a unit quaternion [w, x, y, z]", "the zero quaternion"
            )
        if abs(n - 1.0) > quat.UNIT_TOLERANCE:
            raise fields.error(
                where,
                "quat",
                f"a unit quaternion (|q| within {quat.UNIT_TOLERANCE:g} of 1)",
                f"|q| = {n:.9g} for {fields.show(value)}; give more digits or divide by |q|",
            )
        q = q / n
    elif form == "axis_angle":
        aa = fields.table(value, where, "axis_angle", "a table { axis = [x, y, z], deg = angle }")
        fields.check_keys(aa, ("axis", "deg"), where, "axis_angle.")
        for k in ("axis", "deg"):
            if k not in aa:
                raise fields.error(
                    where, f"axis_angle.{k}", "keys 'axis' and 'deg'", f"{fields.show(aa)}"
                )
        axis = np.array(
            fields.vector(aa["axis"], 3, where, "axis_angle.axis", "a non-zero 3-vector")
        )
        length = scalar.length(axis)
        if not length:
            raise fields.error(
                where, "axis_angle.axis", "a non-zero 3-vector", fields.show(aa["axis"])
            )
        written = fields.number(
            aa["deg"], where, "axis_angle.deg", angle, lo=-MAX_ANGLE_DEG, hi=MAX_ANGLE_DEG
        )
        # Scaled first: [1e308, 1e308, 0] and [1e-200, 0, 0] are good axes, though their
        # squares overflow or vanish.
        q = quat.from_axis_angle(axis / length, math.radians(written))
    elif form == "rotvec_deg":
        r = np.array(
            fields.vector(value, 3, where, "rotvec_deg", "a rotation vector [x, y, z] in degrees")
        )
        written = scalar.length(r)
        if written > MAX_ANGLE_DEG:
            raise fields.error(
                where,
                "rotvec_deg",
                f"a rotation vector whose length (the angle) is within {MAX_ANGLE_DEG:g}°",
                f"{fields.show(value)} (length {written:.6g}°)",
            )
        q = quat.from_rotvec(np.radians(r))
    elif form == "euler":
        eu = fields.table(value, where, "euler", 'a table { seq = "ZYX", deg = [a, b, c] }')
        fields.check_keys(eu, ("seq", "deg"), where, "euler.")
        for k in ("seq", "deg"):
            if k not in eu:
                raise fields.error(
                    where, f"euler.{k}", "keys 'seq' and 'deg'", f"{fields.show(eu)}"
                )
        seq = eu["seq"]
        if not isinstance(seq, str) or seq not in EULER_SEQUENCES + tuple(
            s.lower() for s in EULER_SEQUENCES
        ):
            raise fields.wrong(
                where,
                "euler.seq",
                "one of " + ", ".join(EULER_SEQUENCES) + " (upper case = intrinsic, moving axes) "
                "or the same in lower case (extrinsic, fixed axes)",
                seq,
            )
        angles = fields.vector(eu["deg"], 3, where, "euler.deg", "3 angles in degrees")
        if max(abs(a) for a in angles) > MAX_ANGLE_DEG:
            raise fields.error(
                where,
                "euler.deg",
                f"3 angles in degrees, each within ±{MAX_ANGLE_DEG:g}",
                fields.show(eu["deg"]),
            )
        q = quat.from_euler(np.radians(angles), seq)
    else:  # compose
        if not isinstance(value, list) or not value:
            raise fields.wrong(where, "compose", f"a non-empty array of {_ELEMENTARY_FORM}", value)
        # One `frame` names the axes of both the composition and the relative step.
        q = compose_elementary(value, frame, f"{where}: key 'compose'")
    if not np.isfinite(q).all():  # the checks above should make this impossible; if not, say where
        raise fields.error(where, form, "an orientation", f"{fields.show(value)} (not finite)")
    return q, form, written


def orientation_from_table(table: Mapping[str, Any], where: str, relative: bool = False) -> Quat:
    """The rotation (w, x, y, z) given by the one orientation form in ``table``.

    ``where`` starts every error message (``"x.toml: waypoint 3"``). ``relative`` only decides
    whether a ``frame`` key means something; the caller applies the rotation. Other keys of
    ``table`` are the caller's to check.
    """
    return _as_quat(_read_orientation(table, where, relative)[0])


# --------------------------------------------------------------------------------------------
# Waypoints and tours
# --------------------------------------------------------------------------------------------


def _times(table: Mapping[str, Any], where: str) -> tuple[float, float | None]:
    """A waypoint's ``hold`` and ``duration`` [s] (None: as fast as the limits allow)."""
    hold = fields.number(
        table.get("hold", 0.0),
        where,
        "hold",
        f"a time in seconds, 0 to {MAX_TIME_S:g} (a day)",
        lo=0.0,
        hi=MAX_TIME_S,
    )
    duration = None
    if "duration" in table:
        duration = fields.number(
            table["duration"],
            where,
            "duration",
            f"a time in seconds, {MIN_DURATION_S:g} to {MAX_TIME_S:g} (a day)",
            lo=MIN_DURATION_S,
            hi=MAX_TIME_S,
        )
    return hold, duration


def _joint_waypoint(table: Mapping[str, Any], index: int, where: str) -> Waypoint:
    """``joints_deg = [outer, middle, inner]``: a move interpolated per joint, not a SLERP."""
    for key in table:
        if key not in _JOINT_WAYPOINT_KEYS:
            raise fields.error(
                where,
                key,
                "only " + ", ".join(_JOINT_WAYPOINT_KEYS[1:]) + " beside joints_deg (a "
                "joint-space waypoint names the joints, not an orientation)",
                f"{key} = {fields.show(table[key])}",
            )
    what = "3 joint angles [outer, middle, inner] in degrees"
    angles = fields.vector(table["joints_deg"], 3, where, "joints_deg", what)
    if max(abs(a) for a in angles) > MAX_ANGLE_DEG:
        raise fields.error(
            where,
            "joints_deg",
            f"{what}, each within ±{MAX_ANGLE_DEG:g}",
            fields.show(table["joints_deg"]),
        )
    hold, duration = _times(table, where)
    name = fields.string(table["name"], where, "name") if "name" in table else None
    a, b, c = (math.radians(x) for x in angles)
    return Waypoint(index, None, hold, duration, True, name, None, (a, b, c))


def _parse_waypoint(
    table: Any, index: int, source: str, q_prev: NDArray[np.float64] | None, prev_known: bool
) -> tuple[Waypoint, NDArray[np.float64] | None]:
    where = f"{source}: waypoint {index}"
    if not isinstance(table, Mapping):
        raise fields.wrong(where, "waypoint", "a [[waypoint]] table", table)
    fields.check_keys(table, _WAYPOINT_KEYS, where)
    if "joints_deg" in table:
        return _joint_waypoint(table, index, where), None
    if not any(k in table for k in FORMS):
        raise ConfigError(
            f"{where}: expected exactly one orientation key ({', '.join(FORMS)}) or joints_deg "
            "(a joint-space move), got none"
            + (
                f" (keys given: {', '.join(fields.escaped(str(k)) for k in table)})"
                if table
                else ""
            )
        )
    relative = fields.boolean(table.get("relative", False), where, "relative")
    if relative and q_prev is None:
        raise fields.error(
            where,
            "relative",
            "an absolute orientation after a joints_deg waypoint (its orientation is the "
            "gimbal's, known only to the planner)",
            "relative = true",
        )
    r, form, written = _read_orientation(table, where, relative)
    shortest = fields.boolean(table.get("shortest", True), where, "shortest")
    if relative:
        # Signs as computed: a chain of relative steps keeps its place on S³ (4 × 90° ends at −1).
        q = (
            quat.multiply(r, q_prev)
            if table.get("frame", "world") == "world"
            else quat.multiply(q_prev, r)
        )
        q = q / np.linalg.norm(q)  # keeps long chains unit; never changes the sign
    else:
        q = r
    if not shortest:
        if relative and written is not None and abs(written) >= 360.0:
            key = "axis_angle.deg" if form == "axis_angle" else "rotvec_deg"
            raise fields.error(
                where,
                key,
                "a turn under 360° with shortest = false (one move is one arc; "
                "split it over several waypoints)",
                f"{written:g}°",
            )
        if q_prev is not None and (relative or prev_known):
            arc = quat.multiply(quat.conjugate(q_prev), q)
            if arc[0] < 0 and np.linalg.norm(arc[1:]) < _FULL_TURN_EPS:
                raise fields.error(
                    where,
                    "shortest",
                    "with shortest = false a move that is less than a full turn",
                    "a full 360° turn (q = -q_prev) about an undefined axis; split it over "
                    "several waypoints or set shortest = true",
                )
    hold, duration = _times(table, where)
    name = fields.string(table["name"], where, "name") if "name" in table else None
    wp = Waypoint(
        index=index,
        q=_as_quat(q),
        hold=hold,
        duration=duration,
        shortest=shortest,
        name=name,
        rotation=_as_quat(r) if relative else None,
    )
    return wp, q


def _parse_limits(value: Any, source: str) -> TourLimits:
    table = fields.table(value, source, "limits", "a [limits] table")
    fields.check_keys(table, tuple(_LIMIT_KEYS), source, "limits.")
    limits: dict[str, float] = {}
    for key, field in _LIMIT_KEYS.items():
        if key in table:
            squared = key.endswith("s2")
            lo, hi = ACCELERATION_RANGE_DEG_S2 if squared else VELOCITY_RANGE_DEG_S
            unit = "°/s²" if squared else "°/s"
            what = f"a number {lo:g} to {hi:g} [{unit}]"
            x = fields.number(table[key], source, f"limits.{key}", what, lo=lo, hi=hi)
            limits[field] = math.radians(x)
    return TourLimits(**limits)


def parse_tour(data: Mapping[str, Any], source: str = "<string>") -> Tour:
    """A validated :class:`Tour` from parsed TOML (a dict); ``source`` names it in messages."""
    fields.check_keys(data, _TOP_KEYS, source)
    name = fields.string(data["name"], source, "name") if "name" in data else None
    description = (
        fields.string(data["description"], source, "description") if "description" in data else None
    )
    interpolation = data.get("interpolation", "slerp")
    if interpolation not in INTERPOLATIONS:
        raise fields.wrong(
            source,
            "interpolation",
            "one of " + ", ".join(f'"{v}"' for v in INTERPOLATIONS),
            interpolation,
        )
    start = quat.identity()
    if "start" in data:
        where = f"{source}: start"
        table = fields.table(data["start"], source, "start", "a table with one orientation form")
        fields.check_keys(table, _START_KEYS, where)
        start = _read_orientation(table, where, relative=False)[0]
    limits = _parse_limits(data["limits"], source) if "limits" in data else TourLimits()

    tables = data.get("waypoint", [])
    if not isinstance(tables, list):
        raise fields.wrong(source, "waypoint", "an array of [[waypoint]] tables", tables)
    if not tables:
        raise fields.error(source, "waypoint", "at least one [[waypoint]] table", "none")
    if len(tables) > MAX_WAYPOINTS:
        raise fields.error(
            source,
            "waypoint",
            f"at most {MAX_WAYPOINTS} [[waypoint]] tables (each takes a few ms to plan; split "
            "the tour)",
            f"{len(tables)}",
        )
    waypoints = []
    q_prev: NDArray[np.float64] | None = start
    for i, table in enumerate(tables, start=1):
        # Waypoint 1's absolute move starts at the gimbal's present pose, unknown here.
        wp, q_prev = _parse_waypoint(table, i, source, q_prev, prev_known=i > 1)
        if wp.joints is not None and interpolation == "smooth":
            raise fields.error(
                f"{source}: waypoint {i}",
                "joints_deg",
                'an orientation with interpolation = "smooth" (one spline through orientations; '
                'a joint-space move is "slerp" mode\'s)',
                fields.show(table["joints_deg"]),
            )
        waypoints.append(wp)
    return Tour(
        name=name,
        description=description,
        source=source,
        start=_as_quat(start),
        waypoints=tuple(waypoints),
        interpolation=interpolation,
        limits=limits,
    )


def loads_tour(text: str, source: str = "<string>") -> Tour:
    """A :class:`Tour` from TOML text (for command-line strings and tests)."""
    return parse_tour(loads_toml(text, source), source)


def load_tour(path: str | Path) -> Tour:
    """Read and validate the tour file at ``path`` (UTF-8 TOML)."""
    return parse_tour(read_toml(path, "tour file"), str(path))
