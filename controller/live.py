"""Type a rotation, watch the gimbal turn: one command a line, each move planned and run at once.

Usage (``gimbal live`` is this in a prompt; a notebook uses it directly)::

    from controller.live import Live
    with Live(backend="sim") as live:
        print("\\n".join(live.go("z 45")))      # a turn about the world's z, composed
        print("\\n".join(live.go("body x 90"))) # about the payload's own x
        live.where()                           # measured orientation, joints

Commands (angles in degrees; the forms of a tour file, on one line):

- ``x 90``, ``-z 45``: an elementary turn composed with the present target in the current frame
  (``--frame``, or ``frame world|body``); ``world x 90`` / ``body z 30`` name the frame once;
- ``compose x 90, y 60``: several turns, one after another, as one move;
- ``quat 1 0 0 0``, ``axis 1 1 0 120``, ``rotvec 0 0 90``, ``euler ZYX 30 20 10``: an absolute
  target; ``joints 10 20 30``: a move in joint space; ``home``: the zero pose;
- ``undo``: back to the target before; ``where``: what the gimbal measures; ``help``; ``quit``.

After each command the product so far is printed as the composition it is (world turns multiply
on the left, body turns on the right: ``q = q_z(45°) · q_x(90°)``), then the planned target
``q = [w, x, y, z]`` and, once the move has ended, the measured orientation and its error. A
command that cannot be done is refused in one line saying why and what would (a target whose
SLERP leaves a joint's range gets the ``joints`` line that reaches it); nothing moves then.
On hardware the moves use the connect, watchdog and stop path of ``gimbal run``; between
commands the gimbal holds its pose with the servos' watchdog fed (``keep_alive``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import numpy as np

from controller import quaternion as quat
from controller.config import DEFAULT_CONFIG, GimbalConfig, load_config
from controller.errors import ConfigError, GimbalError
from controller.loop import TrackingGuard, execute
from controller.planner import plan
from controller.registry import open_backend
from controller.runlog import RunLog
from controller.session import lead_for, overlay_hook, watch
from controller.tour import FRAMES, parse_elementary, parse_tour

__all__ = ["HELP", "Live", "LiveError"]

Quat = tuple[float, float, float, float]

HELP = (
    "x 90 | -z 45           a turn about an axis, in the current frame (frame world|body)",
    "world x 90 | body z 30 a turn in the frame named",
    "compose x 90, y 60     turns one after another, as one move",
    "quat w x y z | axis x y z deg | rotvec x y z | euler ZYX a b c   an absolute target",
    "joints a b c           a move in joint space (outer, middle, inner) [deg]",
    "home | undo | where | frame world|body | help | quit",
)


class LiveError(GimbalError):
    """A command that was not understood or cannot be done; nothing moved."""


@dataclass(frozen=True)
class _Target:
    """Where the gimbal is told to be: the orientation, how it was composed, and the joints
    when the command named them (a joint-space move)."""

    q: Quat
    factors: tuple[str, ...]
    joints: tuple[float, float, float] | None = None


def _deg(x: float) -> str:
    return f"{x:g}°"


def _vector(q: Quat) -> str:
    """w, x, y, z to four decimals (no "-0.0000")."""
    return ", ".join(f"{c:.4f}".replace("-0.0000", "0.0000") for c in q)


class Live:
    """A gimbal that takes one command at a time; see the module docstring.

    ``backend`` and ``backend_options`` as for ``gimbal run`` (``port``, ``baudrate``);
    ``web``: the classroom view's options (``session.run_tour``'s), or None; ``frame``: the
    frame of bare turns (``"world"`` or ``"body"``); ``log_dir``: each move's run log as
    ``NNN.csv`` (+ sidecar, with the command) there, as ``gimbal run`` writes one, complete up
    to a fault; None writes none.
    """

    def __init__(
        self,
        backend: str = "sim",
        config: str | Path | GimbalConfig = DEFAULT_CONFIG,
        frame: str = "world",
        web: Any = None,
        settle: float = 0.3,
        log_dir: str | Path | None = None,
        **backend_options: Any,
    ) -> None:
        if frame not in FRAMES:
            raise ConfigError(f"--frame: expected world or body, got {frame!r}")
        #: Where each move's run log goes (``001.csv``, ``002.csv``, ...), or None for none.
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.moves = 0
        self.cfg = config if isinstance(config, GimbalConfig) else load_config(config)
        self.backend_name = backend
        self.frame = frame
        self.settle = settle
        self._web = web
        self._options = backend_options
        self._stack = ExitStack()
        self._device: Any = None
        self._on_tick: Callable[[Any], None] | None = None
        self._history: list[_Target] = []
        self.target = _Target((1.0, 0.0, 0.0, 0.0), ())

    # -- lifecycle -----------------------------------------------------------------------

    def __enter__(self) -> Self:
        if self.log_dir is not None:  # a folder that cannot take the logs: said before connecting
            from controller.outputs import check_writable

            check_writable(self.log_dir / "001.csv", "--log-dir", (".csv",))
        try:
            cfg = self.cfg
            device = open_backend(self.backend_name, cfg, 1.0 / cfg.rate_hz, **self._options)
            self._device = self._stack.enter_context(device)
            if isinstance(self._web, dict):
                # One view for the whole session, so that each move can fill its overlay.
                from sim.model import load_gimbal
                from sim.web_view import WebView

                shown = getattr(self._device, "model", None)
                if shown is None:
                    shown = load_gimbal(cfg.servo_models).model
                data = getattr(self._device, "data", None)
                self._web = self._stack.enter_context(WebView(shown, data, **self._web))
            self._on_tick = watch(self._stack, self._device, cfg, web=self._web)
            q = cfg.gimbal().forward(self._device.read().position)
            self.target = _Target(tuple(float(c) for c in q), ())  # type: ignore[arg-type]
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()  # the backend's exit: torque per [control] on_exit

    @contextmanager
    def waiting(self) -> Iterator[None]:
        """Around a wait for the next command: the pose held, the hardware's watchdog fed."""
        if self._device is None:
            yield
            return
        with self._device.keep_alive():
            yield

    # -- commands --------------------------------------------------------------------------

    def go(self, line: str) -> list[str]:
        """Do one command; returns the lines to show. ``LiveError`` (one line) if it cannot be
        done, ``GimbalError`` from the backend as in a run; ``quit`` raises ``EOFError``."""
        words = line.strip()
        if not words or words.startswith("#"):
            return []
        head, _, rest = words.partition(" ")
        head = head.lower()
        if head in ("quit", "exit", "q"):
            raise EOFError
        if head == "help":
            return list(HELP)
        if head == "where":
            return self.where()
        if head == "frame":
            if rest.strip() not in FRAMES:
                raise LiveError(f"frame: expected world or body, got {rest.strip()!r}")
            self.frame = rest.strip()
            return [f"turns are now about the {self.frame} axes"]
        if head == "undo":
            if not self._history:
                raise LiveError("undo: nothing to undo (this is the first target)")
            return self._move(self._history[-1], words, undo=True)
        return self._move(self._parse(words), words)

    def where(self) -> list[str]:
        """The measured orientation (payload sensor in sim, FK on hardware) and joints."""
        state = self._device.read()
        q = (
            state.payload
            if state.payload is not None
            else self.cfg.gimbal().forward_one(state.position)
        )
        zyx = np.degrees(quat.to_euler(q, "ZYX"))
        joints = ", ".join(f"{math.degrees(a):.1f}" for a in state.position)
        return [
            f"measured q = [{_vector(q)}]  ZYX (yaw, pitch, roll) = "
            f"({zyx[0]:.1f}°, {zyx[1]:.1f}°, {zyx[2]:.1f}°)  joints = [{joints}]°",
            f"target   q = [{_vector(self.target.q)}]  = {self._product(self.target)}",
        ]

    # -- parsing ---------------------------------------------------------------------------

    def _parse(self, words: str) -> _Target:
        head, _, rest = words.partition(" ")
        head = head.lower()
        if head in ("world", "body"):
            return self._turns([rest], head, words)
        if head == "compose":
            return self._turns([t for t in rest.split(",")], self.frame, words)
        if head == "home":
            return _Target((1.0, 0.0, 0.0, 0.0), ())
        if head in ("quat", "axis", "rotvec", "euler", "joints"):
            return self._absolute(head, rest.split(), words)
        if re.fullmatch(r"-?[xyz]", head):
            return self._turns([words], self.frame, words)
        raise LiveError(f"`{words}`: unknown command {head!r}; `help` lists the commands")

    def _turns(self, items: list[str], frame: str, words: str) -> _Target:
        q = np.asarray(self.target.q)
        factors = list(self.target.factors)
        for item in items:
            try:
                step = parse_elementary(item.strip(), f"`{words}`")
            except ConfigError as err:
                raise LiveError(f"{err}; `help` lists the commands") from None
            axis, angle = _elementary_label(item)
            q = quat.multiply(step, q) if frame == "world" else quat.multiply(q, step)
            label = f"q_{axis}({angle})"
            factors = [label, *factors] if frame == "world" else [*factors, label]
        w, x, y, z = (float(c) for c in q / np.linalg.norm(q))
        return _Target((w, x, y, z), tuple(factors))

    def _absolute(self, form: str, values: list[str], words: str) -> _Target:
        where = f"`{words}`"
        if form == "euler":
            if not values:
                raise LiveError(f"{where}: expected euler SEQ a b c (e.g. euler ZYX 30 20 10)")
            seq, values = values[0], values[1:]
        numbers = []
        for v in values:
            try:
                numbers.append(float(v))
            except ValueError:
                raise LiveError(f"{where}: expected numbers, got {v!r}") from None
        table: dict[str, Any]
        if form == "quat":
            table = {"quat": numbers}
        elif form == "axis":
            if len(numbers) != 4:
                raise LiveError(f"{where}: expected axis x y z deg (4 numbers), got {len(numbers)}")
            table = {"axis_angle": {"axis": numbers[:3], "deg": numbers[3]}}
        elif form == "rotvec":
            table = {"rotvec_deg": numbers}
        elif form == "euler":
            table = {"euler": {"seq": seq, "deg": numbers}}
        else:
            table = {"joints_deg": numbers}
        try:
            (wp,) = parse_tour({"waypoint": [table]}, source=where).waypoints
        except ConfigError as err:
            raise LiveError(str(err).replace(": waypoint 1", "")) from None
        if wp.joints is not None:
            q = self.cfg.gimbal().forward_one(wp.joints)
            label = "FK(" + ", ".join(_deg(float(v)) for v in numbers) + ")"
            return _Target(q, (label,), wp.joints)
        assert wp.q is not None
        label = (
            f"euler_{seq}" if form == "euler" else {"quat": "q", "axis": "q_axis"}.get(form, "exp")
        )
        return _Target(wp.q, (f"{label}({', '.join(f'{v:g}' for v in numbers)})",))

    # -- moving ----------------------------------------------------------------------------

    def _move(self, target: _Target, words: str, undo: bool = False) -> list[str]:
        cfg = self.cfg
        gimbal = cfg.gimbal()
        waypoint: dict[str, Any] = (
            {"joints_deg": [math.degrees(a) for a in target.joints]}
            if target.joints is not None
            else {"quat": list(target.q)}
        )
        tour = parse_tour({"waypoint": [waypoint]}, source=f"`{words}`")
        try:
            trajectory = plan(
                tour, cfg.motion_limits(), gimbal, start_joints=self._device.read().position
            )
        except GimbalError as err:
            raise LiveError(_live_words(str(err).replace(": waypoint 1", ""))) from None
        on_tick = self._on_tick
        if self._web is not None:
            self._web.set_label(f"live: {words}")
            show = overlay_hook(self._web, trajectory, cfg)
            watched = on_tick

            def on_tick(state: Any) -> None:
                if watched is not None:
                    watched(state)
                show(state)

        with self._log(words) as log:
            result = execute(
                trajectory,
                self._device,
                gimbal,
                log,
                lead_for(cfg, self.backend_name, self._device.supply_voltages),
                self.settle,
                on_tick=on_tick,
                tracking=TrackingGuard.from_config(cfg),
            )
        if undo:
            self._history.pop()
        else:
            self._history.append(self.target)
        self.target = target
        state = self._device.read()
        got = state.payload if state.payload is not None else gimbal.forward_one(state.position)
        error = math.degrees(quat.angle(target.q, got))
        what = "payload" if state.payload is not None else "FK of the servos"
        return [
            f"q = {self._product(target)}",
            f"q = [{_vector(target.q)}]",
            f"measured ({what}) q = [{_vector(got)}], {error:.2f}° from the target "
            f"({result.duration:.2f} s)",
        ]

    @contextmanager
    def _log(self, words: str) -> Iterator[RunLog | None]:
        """The next move's run log (claimed, then begun), or None without ``log_dir``."""
        if self.log_dir is None:
            yield None
            return
        self.moves += 1
        meta = {
            "live": {"command": words, "move": self.moves, "frame": self.frame},
            "config": dataclasses.asdict(self.cfg),
            "backend": self.backend_name,
            "rate_hz": self.cfg.rate_hz,
        }
        path = self.log_dir / f"{self.moves:03d}.csv"
        with RunLog(path, meta, extra=self.cfg.extra_readings) as log:
            log.begin()
            yield log

    def _product(self, target: _Target) -> str:
        return " · ".join(target.factors) if target.factors else "1 (home)"


def _elementary_label(item: str) -> tuple[str, str]:
    """("z", "45°") of a turn written "z 45" ("-z 45" is "z -45")."""
    sign, axis, deg = re.fullmatch(r"\s*(-?)([xyz])\s+(\S+)\s*", item).groups()  # type: ignore[union-attr]
    value = float(deg) * (-1.0 if sign else 1.0)
    return axis, _deg(value)


def _live_words(message: str) -> str:
    """A planner's refusal in this prompt's words: its ``joints_deg = [...]`` is a ``joints``
    command here."""
    return re.sub(
        r"joints_deg = \[([^\]]*)\]",
        lambda m: "`joints " + m.group(1).replace(",", "") + "`",
        message,
    )
