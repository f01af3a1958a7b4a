"""The run log: one CSV row per control tick, written as the run goes, and a sidecar JSON.

Usage::

    with RunLog("runs/basic.csv", meta={"tour": ..., "config": ...}) as log:
        log.row((t, *q_plan, *q_achieved, err_deg, ...))    # one tuple, in COLUMNS order
        log.finish("ok", result=result)                     # into the JSON sidecar

Rows are flushed every ``block`` ticks (and on close), so a crash loses at most the last block;
the JSON sidecar (``runs/basic.csv.json``) is written at the start (tour, config, versions) and
again at the end with the summary and how the run ended, also when it ends on an error.

Columns (angles of joints in degrees, time in seconds):
``t, plan_w..z, achieved_w..z, err_deg`` (achieved = the best measurement the backend has: the
payload sensor in sim, FK of the servos on hardware), ``fk_w..z, fk_err_deg`` (FK of the
measured joints, what hardware can know), ``cmd_0..2`` (goal sent), ``meas_0..2`` (measured),
``plan_0..2`` (planned joints), ``segment`` (index into the plan), ``lock`` (|cos θ₂|: 1 far
from gimbal lock, 0 at it). Then, when the config's ``[control] read`` asks for them,
``vel_0..2`` (measured joint speed [°/s]) and ``effort_0..2`` (measured effort [%] of the servo's
maximum: Present Load, or Present Current over Current Limit; in sim the motor torque over the
stall torque), in that order (:data:`EXTRA_COLUMNS`).
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

__all__ = [
    "COLUMNS",
    "EXTRA_COLUMNS",
    "RunLog",
    "versions",
]

COLUMNS = (
    "t",
    "plan_w",
    "plan_x",
    "plan_y",
    "plan_z",
    "achieved_w",
    "achieved_x",
    "achieved_y",
    "achieved_z",
    "err_deg",
    "fk_w",
    "fk_x",
    "fk_y",
    "fk_z",
    "fk_err_deg",
    "cmd_0",
    "cmd_1",
    "cmd_2",
    "meas_0",
    "meas_1",
    "meas_2",
    "plan_0",
    "plan_1",
    "plan_2",
    "segment",
    "lock",
)


#: Optional columns after COLUMNS, by the reading that fills them.
EXTRA_COLUMNS = {
    "velocity": ("vel_0", "vel_1", "vel_2"),
    "effort": ("effort_0", "effort_1", "effort_2"),
}


def _row_format(columns: tuple[str, ...]) -> str:
    return ",".join("%d" if c == "segment" else "%.12g" for c in columns) + "\n"


def versions() -> dict[str, str]:
    """Versions of everything that shapes a run, for the sidecar."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("numpy", "mujoco", "dynamixel_sdk", "serial"):
        try:
            module = __import__(name)
            out[name] = str(getattr(module, "__version__", getattr(module, "VERSION", "?")))
        except ImportError:
            out[name] = "not installed"
    from controller import __version__

    out["gimbal-demonstrator"] = __version__
    return out


def _jsonable(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return _jsonable(asdict(value))
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


class RunLog:
    """CSV rows plus a JSON sidecar; see the module docstring."""

    def __init__(
        self,
        path: str | Path,
        meta: dict[str, Any] | None = None,
        block: int = 50,
        extra: tuple[str, ...] = (),
    ):
        self.path = Path(path)
        self.sidecar = self.path.with_suffix(self.path.suffix + ".json")
        self.meta: dict[str, Any] = {
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "versions": versions(),
            **(meta or {}),
        }
        self.block = block
        unknown = [e for e in extra if e not in EXTRA_COLUMNS]
        if unknown:
            raise ValueError(f"extra: expected some of {sorted(EXTRA_COLUMNS)}, got {unknown}")
        #: The readings with columns of their own, in EXTRA_COLUMNS order.
        self.extra = tuple(e for e in EXTRA_COLUMNS if e in extra)
        self.columns = COLUMNS + tuple(c for e in self.extra for c in EXTRA_COLUMNS[e])
        self._format = _row_format(self.columns)
        self.rows = 0
        self._pending = 0
        self._file: Any = None

    def __enter__(self) -> Self:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("w", newline="")
        self._file.write(",".join(self.columns) + "\n")
        self._file.flush()
        self._write_sidecar()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None
        if exc is not None and "ended" not in self.meta:
            self.meta["ended"] = {"status": "error", "error": f"{type(exc).__name__}: {exc}"}
        self.meta["rows"] = self.rows
        self._write_sidecar()

    def row(self, values: tuple[float, ...]) -> None:
        """One tick, in the order of ``columns``."""
        # One %-format per row: 4x cheaper than csv.writer on the control tick, and 12
        # significant digits keep quaternions to 1e-12 (angles to ~1e-10°).
        self._file.write(self._format % values)
        self.rows += 1
        self._pending += 1
        if self._pending >= self.block:
            self._file.flush()
            self._pending = 0

    def finish(self, status: str, **info: Any) -> None:
        """Record how the run ended (``"ok"``, ``"stopped"``, ``"fault"``) and its summary."""
        self.meta["ended"] = {"status": status, **_jsonable(info)}

    def _write_sidecar(self) -> None:
        self.sidecar.write_text(json.dumps(_jsonable(self.meta), indent=2) + "\n")
