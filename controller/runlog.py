"""The run log: one CSV row per control tick, written as the run goes, and a sidecar JSON.

Usage::

    with RunLog("runs/basic.csv", meta={"tour": ..., "config": ...}) as log:
        log.row((t, *q_plan, *q_achieved, err_deg, ...))    # one tuple, in COLUMNS order
        log.finish("ok", result=result)                     # into the JSON sidecar

Rows are written every ``block`` ticks (and on close), whole, so a crash loses at most the last
block and the file never ends in a cut row; the JSON sidecar (``runs/basic.csv.json``) is written
at the start (tour, config, versions, the writer's pid) and again at the end with the summary and
how the run ended, also when it ends on an error; each time whole (a temporary file renamed). A
log is written by one run at a time (see :class:`RunLog`).

Columns (angles of joints in degrees, time in seconds):
``t, plan_w..z, achieved_w..z, err_deg`` (achieved = the best measurement the backend has: the
payload sensor in sim, FK of the servos on hardware), ``fk_w..z, fk_err_deg`` (FK of the
measured joints, what hardware can know), ``cmd_0..2`` (goal sent), ``meas_0..2`` (measured),
``plan_0..2`` (planned joints), ``segment`` (index into the plan), ``lock`` (|cos θ₂|: 1 far
from gimbal lock, 0 at it), ``t_read`` (when the reading was taken, on the backend's clock,
from the run's first reading: equal to ``t`` in sim; on hardware the moment the tick's Sync
Read went out, so a late tick shows as ``t_read`` running ahead of ``t`` — the loop does not
catch up in a burst, and the plan's clock is the tick count). Then, when the config's
``[control] read`` asks for them, ``vel_0..2`` (measured joint speed [°/s]) and
``effort_0..2`` (measured effort [%] of the servo's maximum: Present Load, or Present Current
over Current Limit; in sim the motor torque over the stall torque); with an IMU on the payload
``imu_w..z`` (the payload it measures, after its ``[imu]`` calibration), ``imu_err_deg`` (that
against the plan where the frame was measured: its age and the sensor's latency before ``t``)
and ``imu_age_ms`` (since the frame's last byte arrived); in that order (:data:`EXTRA_COLUMNS`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import stat
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from controller.errors import OutputError

try:
    import fcntl  # POSIX: the lock that keeps a second run off a log
except ImportError:  # Windows: logs are written unguarded
    fcntl = None  # type: ignore[assignment]
from controller.outputs import check_writable, reason, replace_atomically, write_all

__all__ = [
    "COLUMNS",
    "EXTRA_COLUMNS",
    "IMU_TEXT",
    "PREFORMATTED",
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
    "t_read",
)


#: Optional columns after COLUMNS, by the reading that fills them.
EXTRA_COLUMNS = {
    "velocity": ("vel_0", "vel_1", "vel_2"),
    "effort": ("effort_0", "effort_1", "effort_2"),
    "imu": ("imu_w", "imu_x", "imu_y", "imu_z", "imu_err_deg", "imu_age_ms"),
}


#: Columns that ``row()`` takes as one text, made by ``IMU_TEXT % (w, x, y, z, err_deg)``: the
#: IMU's payload and error change once a frame (100 Hz) while rows come every tick (up to
#: ~2 kHz at 4 Mbps), so the loop formats them once a frame (~1 us a tick saved).
PREFORMATTED = ("imu_w", "imu_x", "imu_y", "imu_z", "imu_err_deg")
IMU_TEXT = ",".join(["%.12g"] * len(PREFORMATTED))


def _row_format(columns: tuple[str, ...]) -> str:
    fields = []
    for c in columns:
        if c in PREFORMATTED:
            if c == PREFORMATTED[0]:
                fields.append("%s")
        else:
            fields.append("%d" if c == "segment" else "%.12g")
    return ",".join(fields) + "\n"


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
    """CSV rows plus a JSON sidecar; see the module docstring.

    Entering it claims the log (before a run connects): the folder is made and proved writable,
    the CSV opened and locked (``flock``: a second run on the same log is refused, naming the
    first; a crashed run's lock goes with its process), so a log that cannot be written is an
    :class:`~controller.errors.OutputError` before anything moves. What the file held is kept
    until the run begins (:meth:`begin`, or the first row): a run refused before it (an
    unreachable tour) leaves the last run's log as it was, and no empty new one. Rows are written
    in whole blocks; a block that fails (a full disk) is cut back off the file, so the CSV always
    ends on a whole row, the failure is raised once as OutputError (the loop stops the run as on
    any fault) and later rows are counted as lost. The sidecar is replaced atomically.
    """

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
            "pid": os.getpid(),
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
        #: Rows on disk (whole blocks written), and rows that could not be written.
        self.rows = 0
        self.lost = 0
        #: The write failure that stopped the log, if one did.
        self.write_error: OutputError | None = None
        self._rows: list[str] = []
        self._fd: int | None = None
        self._regular = True
        self._size = 0  # bytes of whole rows on disk
        self._begun = False
        self._created = False  # the claim made the file: a run that never begins removes it

    def __enter__(self) -> Self:
        self._claim()
        return self

    def begin(self) -> None:
        """Start the log proper: empty the file, write the header and the first sidecar (also
        done by the first :meth:`row` or :meth:`finish`). OutputError if it cannot be written."""
        if self._begun or self._fd is None:
            return
        header = (",".join(self.columns) + "\n").encode()
        try:
            if self._regular:
                os.ftruncate(self._fd, 0)
                write_all(self._fd, header)
        except OSError as err:
            raise OutputError(f"run log {self.path}: cannot write it: {reason(err)}") from None
        self._size = len(header)
        self._begun = True
        self._write_sidecar()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._begun:  # refused before it began: the file stays as it was
            if self._created:
                with contextlib.suppress(OSError):
                    self.path.unlink()
            self._close()
            return
        failure: OutputError | None = None
        if self._fd is not None:
            try:
                self._flush()
            except OutputError as err:
                failure = err
                self.meta["ended"] = {"status": "fault", "error": str(err)}
            self._close()
        if exc is not None and "ended" not in self.meta:
            self.meta["ended"] = {"status": "error", "error": f"{type(exc).__name__}: {exc}"}
        self.meta["rows"] = self.rows
        if self.lost:
            self.meta["lost_rows"] = self.lost
        try:
            self._write_sidecar()
        except OutputError as err:
            failure = failure or err
        if failure is not None and exc is None:
            raise failure  # the run itself went well; its record did not

    def _claim(self) -> None:
        where = f"run log {self.path}"
        if self.path.is_dir():
            raise OutputError(f"{where}: expected a file, got a folder")
        if not self.path.exists() or self.path.is_file():
            # The folder: made, and a probe file written. (A device such as /dev/null is
            # written itself, in a folder this user need not be able to write.)
            check_writable(self.path, "run log")
        try:
            self._created = not self.path.exists()
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o644)
        except OSError as err:
            raise OutputError(f"{where}: cannot write it: {reason(err)}") from None
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(
                f"{where}: another run is writing it ({self._other_run()}); let it end, or give "
                "this one another --log"
            ) from None
        except OSError:
            pass  # a file system without locks: write unguarded, as any tool would
        try:
            self._regular = stat.S_ISREG(os.fstat(fd).st_mode)
            if not self._regular:  # a device or a pipe (/dev/null, /dev/full): try it now
                write_all(fd, (",".join(self.columns) + "\n").encode())
        except OSError as err:
            os.close(fd)
            raise OutputError(f"{where}: cannot write it: {reason(err)}") from None
        self._fd = fd

    def _other_run(self) -> str:
        """Who holds the log, from its sidecar: "pid 1234, started 2026-12-17T01:02:03"."""
        try:
            meta = json.loads(self.sidecar.read_text())
            return f"pid {int(meta['pid'])}, started {meta['started']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "another process"

    def _close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def row(self, values: tuple[float | str, ...]) -> None:
        """One tick, in the order of ``columns`` (the ``PREFORMATTED`` ones as one text)."""
        if self.write_error is not None:
            self.lost += 1
            return
        if not self._begun:
            self.begin()
        # One %-format per row: 4x cheaper than csv.writer on the control tick, and 12
        # significant digits keep quaternions to 1e-12 (angles to ~1e-10°).
        self._rows.append(self._format % values)
        self.rows += 1
        if len(self._rows) >= self.block:
            self._flush()

    def _flush(self) -> None:
        """Write the rows held, whole; on failure cut the file back to its last whole row."""
        if not self._rows or self._fd is None or self.write_error is not None:
            return
        data = "".join(self._rows).encode()
        held = len(self._rows)
        self._rows.clear()
        try:
            write_all(self._fd, data)
        except OSError as err:
            if self._regular:
                with contextlib.suppress(OSError):
                    os.ftruncate(self._fd, self._size)
            self.rows -= held
            self.lost += held
            self.write_error = OutputError(
                f"run log {self.path}: writing failed after {self.rows} rows: {reason(err)}; "
                "the run was stopped there"
            )
            raise self.write_error from None
        self._size += len(data)

    def finish(self, status: str, **info: Any) -> None:
        """Record how the run ended (``"ok"``, ``"stopped"``, ``"fault"``) and its summary."""
        self.meta["ended"] = {"status": status, **_jsonable(info)}
        if not self._begun:
            with contextlib.suppress(OutputError):  # the end is what matters; __exit__ says
                self.begin()

    def _write_sidecar(self) -> None:
        if not self._regular:  # a device or a pipe (/dev/null): nothing beside it is the run's
            return
        text = json.dumps(_jsonable(self.meta), indent=2) + "\n"
        try:
            replace_atomically(self.sidecar, text.encode())
        except OSError as err:
            raise OutputError(
                f"run log {self.path}: cannot write its sidecar {self.sidecar.name}: {reason(err)}"
            ) from None
