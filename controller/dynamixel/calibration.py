"""Zero offsets and direction signs for ``gimbal calibrate`` (prompts in its command module).

Usage::

    from controller.dynamixel.calibration import ServoReader, calibrate_joint, edit_config_text

    with ServoReader(cfg, port="/dev/ttyUSB0") as reader:  # pings, torque off: rings turn freely
        zero = reader.ticks(cfg.joints[0])             # the outer ring held at its zero pose
        turned = reader.ticks(cfg.joints[0])           # ... then turned by hand, positive way
    cal = calibrate_joint(0, cfg.joints[0], zero, turned)  # JointCalibration(sign, offset_deg)
    new_text = edit_config_text(old_text, [cal])       # only the offset_deg / sign lines change

The map (``controller.dynamixel.backend``): θ = sign · (ticks − 2048) · 2π/4096 − offset.

- **sign** is +1 when turning the ring by hand in its positive direction (right-hand rule about
  the joint's configured axis: counter-clockwise seen from the axis' tip) raises the servo's
  ticks, −1 when it lowers them. The turn is taken modulo one revolution, so crossing tick
  0/4095 in Position Control Mode reads right; it must be 5° to 170°.
- **offset** makes θ = 0 at the zero pose: offset = sign · (ticks₀ − 2048) · 360°/4096, with
  ticks₀ taken modulo 4096 first, so the result is in [−180°, 180°) and still holds after a
  power cycle (which resets an Extended Position Mode servo's turn count to one turn).

The config is edited as text: TOML writers drop comments, and this file is mostly comments.
Each ``[[joint]]`` table's ``offset_deg`` and ``sign`` lines get new values (a trailing comment
stays); a missing key is added after the table's ``id`` line. The result is parsed again and
checked before it is offered.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from controller.config import GimbalConfig, JointConfig, parse_config
from controller.dynamixel import control_table as ct
from controller.dynamixel.bus import COMM_SUCCESS, REAL_SDK, Bus, Sdk
from controller.errors import CommunicationError, ConfigError

__all__ = [
    "MAX_TURN_DEG",
    "MIN_TURN_DEG",
    "JointCalibration",
    "ServoReader",
    "axis_words",
    "calibrate_joint",
    "diff",
    "edit_config_text",
]

#: A hand turn smaller than this is not trusted to tell the direction [deg].
MIN_TURN_DEG = 5.0
#: A turn larger than this could be the other way round modulo one revolution [deg].
MAX_TURN_DEG = 170.0
_DEG_PER_TICK = 360.0 / ct.TICKS_PER_REV


@dataclass(frozen=True)
class JointCalibration:
    """The measured zero and direction of one joint (``index`` 0 outer .. 2 inner)."""

    index: int
    name: str
    id: int
    zero_ticks: int  # Present Position at the zero pose [ticks]
    turned_ticks: int  # after the hand turn in the positive direction [ticks]
    sign: int  # +1 or -1
    offset_deg: float  # [deg], in [-180, 180)
    old_sign: int
    old_offset_deg: float  # [deg]

    @property
    def turn_deg(self) -> float:
        """The hand turn as the servo saw it [deg] (positive: ticks went up)."""
        return _wrap_ticks(self.turned_ticks - self.zero_ticks) * _DEG_PER_TICK

    @property
    def changed(self) -> bool:
        return self.sign != self.old_sign or abs(self.offset_deg - self.old_offset_deg) >= 0.005


def _wrap_ticks(d: int) -> int:
    """A tick difference into [−2048, 2048): the shorter way round."""
    return (d + ct.CENTER_TICK) % ct.TICKS_PER_REV - ct.CENTER_TICK


def calibrate_joint(
    index: int, joint: JointConfig, zero_ticks: int, turned_ticks: int
) -> JointCalibration:
    """Sign and offset of ``joint`` from its ticks at the zero pose and after a hand turn in
    its positive direction. ValueError (one line: what to redo) if the turn is too small or too
    large to tell the direction."""
    turn = _wrap_ticks(turned_ticks - zero_ticks) * _DEG_PER_TICK
    if not MIN_TURN_DEG <= abs(turn) <= MAX_TURN_DEG:
        raise ValueError(
            f"the {joint.name} ring (servo {joint.id}) turned {abs(turn):.1f}° (ticks "
            f"{zero_ticks} -> {turned_ticks}); expected {MIN_TURN_DEG:g}° to {MAX_TURN_DEG:g}° "
            "to tell the direction: run `gimbal calibrate` again and turn it by about 30°"
        )
    sign = 1 if turn > 0 else -1
    centred = zero_ticks % ct.TICKS_PER_REV - ct.CENTER_TICK  # [-2048, 2048)
    offset = round(sign * centred * _DEG_PER_TICK, 2) + 0.0  # + 0.0: no "-0"
    if offset >= 180.0:  # sign -1 at tick 0: -(-180) -> the same angle as -180
        offset -= 360.0
    return JointCalibration(
        index,
        joint.name,
        joint.id,
        zero_ticks,
        turned_ticks,
        sign,
        offset,
        joint.sign,
        round(math.degrees(joint.offset), 6),
    )


# --- the config as text ---------------------------------------------------------------------

_TABLE = re.compile(r"^\s*\[")
_JOINT = re.compile(r"^\s*\[\[\s*joint\s*\]\]\s*(#.*)?$")


def _key_line(key: str) -> re.Pattern[str]:
    # key = value, then optional spaces and a comment; values here never contain '#'.
    return re.compile(rf"^([ \t]*{key}[ \t]*=[ \t]*)([^#\n]*?)([ \t]*(#.*)?)$")


def _fmt(value: float) -> str:
    return f"{value:.2f}".rstrip("0").rstrip(".") if value != int(value) else str(int(value))


def edit_config_text(text: str, cals: Sequence[JointCalibration], source: str = "<config>") -> str:
    """``text`` with the ``offset_deg`` and ``sign`` of each calibrated ``[[joint]]`` replaced,
    everything else byte for byte. ConfigError if the joints are not three ``[[joint]]``
    tables or the edit does not parse back to the calibrated values."""
    lines = text.splitlines(keepends=True)
    starts = [i for i, line in enumerate(lines) if _JOINT.match(line)]
    if len(starts) != 3:
        raise ConfigError(
            f"{source}: expected three [[joint]] table headers to edit, found {len(starts)}; "
            "set offset_deg and sign by hand: "
            + "; ".join(
                f"{c.name}: offset_deg = {_fmt(c.offset_deg)}, sign = {c.sign}" for c in cals
            )
        )
    for cal in sorted(cals, key=lambda c: -c.index):  # bottom up: indices above stay valid
        first = starts[cal.index] + 1
        end = next((i for i in range(first, len(lines)) if _TABLE.match(lines[i])), len(lines))
        for key, value in (("sign", str(cal.sign)), ("offset_deg", _fmt(cal.offset_deg))):
            pattern = _key_line(key)
            hit = next((i for i in range(first, end) if pattern.match(lines[i])), None)
            if hit is not None:
                body = lines[hit].rstrip("\r\n")
                m = pattern.match(body)
                assert m is not None  # it matched just above
                newline = lines[hit][len(body) :]
                lines[hit] = f"{m.group(1)}{value}{m.group(3)}{newline}"
            else:
                after = next(
                    (i for i in range(first, end) if _key_line("id").match(lines[i])), first - 1
                )
                lines.insert(after + 1, f"{key} = {value}\n")
                end += 1
    new = "".join(lines)
    try:
        cfg = parse_config(tomllib.loads(new), source)
    except (tomllib.TOMLDecodeError, ConfigError) as err:
        raise ConfigError(
            f"{source}: the edited config does not parse ({err}); not written"
        ) from None
    for cal in cals:
        j = cfg.joints[cal.index]
        if j.sign != cal.sign or abs(math.degrees(j.offset) - cal.offset_deg) > 1e-6:
            raise ConfigError(
                f"{source}: [[joint]] {cal.index + 1} reads sign {j.sign}, offset_deg "
                f"{math.degrees(j.offset):g} after the edit, expected {cal.sign}, "
                f"{_fmt(cal.offset_deg)}; not written: set them by hand"
            )
    return new


def diff(old: str, new: str, source: str) -> str:
    """A unified diff of the config edit (empty if nothing changes)."""
    return "".join(
        difflib.unified_diff(
            old.splitlines(keepends=True), new.splitlines(keepends=True), source, source + " (new)"
        )
    )


# --- reading the servos ---------------------------------------------------------------------


class ServoReader:
    """The config's servos with torque off, for reading Present Position while hands turn them.

    Entering pings every configured id (a missing one names id, port, baud and the next command)
    and switches torque off, so the rings turn freely; leaving closes the port and leaves torque
    off. Nothing else is written."""

    def __init__(
        self,
        cfg: GimbalConfig,
        port: str | None = None,
        baudrate: int | None = None,
        *,
        sdk: Sdk = REAL_SDK,
    ) -> None:
        self.cfg = cfg
        self.bus = Bus(port or cfg.dynamixel.port, baudrate or cfg.dynamixel.baudrate, sdk=sdk)

    def __enter__(self) -> Self:
        self.bus.open()
        try:
            for j in self.cfg.joints:
                spec = ct.model(j.servo)
                model, result, _ = self.bus.ping(j.id)
                if result != COMM_SUCCESS:
                    raise CommunicationError(
                        f"servo {j.id} ({j.name}) did not answer a ping on {self.bus.where}; "
                        f"expected a {j.servo} with id {j.id} (config {self.cfg.source}): "
                        f"`gimbal doctor --port {self.bus.port_name}` scans for servos, "
                        "`gimbal setup` renumbers new ones"
                    )
                if model != spec.model_number:
                    raise ConfigError(
                        f"servo {j.id} ({j.name}) on {self.bus.where}: expected a {j.servo} "
                        f"(model number {spec.model_number}), got model number {model}; fix "
                        f"the servo key of [[joint]] {j.name} in {self.cfg.source}"
                    )
                self.bus.write(j.id, spec, "Torque_Enable", 0, f"servo {j.id} ({j.name})")
        except BaseException:
            self.bus.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.bus.close()

    def ticks(self, joint: JointConfig) -> int:
        """Present Position of ``joint``'s servo [ticks] (multi-turn in Extended Position)."""
        return self.bus.read(
            joint.id, ct.model(joint.servo), "Present_Position", f"servo {joint.id} ({joint.name})"
        )[0]


def axis_words(axis: Sequence[float]) -> str:
    """How to turn positively about ``axis``, for a person: "counter-clockwise seen from +z"."""
    names = "xyz"
    for k in range(3):
        if abs(axis[k]) > 0.996:  # within 5°: a person sights along the nearest base axis
            return f"counter-clockwise seen from {'+' if axis[k] > 0 else '-'}{names[k]}"
    v = ", ".join(f"{c:.2f}" for c in axis)
    return f"counter-clockwise seen from the tip of the axis [{v}]"
