"""An emulator in its own process, driven through its ``--control`` channel.

Usage::

    with EmulatorProcess(["--ids", "1", "2"]) as proc:
        port = PortHandler(proc.port)            # the real SDK, from this process
        proc.command("power-cycle 1")            # {"ok": True}
        proc.command("state")["servos"]["1"]["boots"]

Its own process (and process group) means the emulator's timing does not share this
interpreter's pauses, and the host under test sees a pty served by someone else, as with a real
adapter. Every wait is bounded; a failure raises with the emulator's stderr.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from sim.emulator.priority import as_hardware

ROOT = Path(__file__).resolve().parent.parent


class EmulatorProcessError(RuntimeError):
    """The emulator process failed, answered nonsense or did not answer in time."""


class EmulatorProcess:
    """``python -m sim.emulator --control *args`` as a context manager.

    Parameters
    ----------
    args : list of str
        More ``gimbal emulate`` flags (``--ids 1 2``, ``--firmware 44`` ...).
    cwd : path, optional
        Working directory (default the repository root, so ``sim`` imports).
    timeout : float
        Bound [s] for start-up and for each command's reply.
    """

    def __init__(
        self, args: list[str], cwd: str | os.PathLike[str] | None = None, timeout: float = 10.0
    ) -> None:
        self.args = [sys.executable, "-m", "sim.emulator", "--control", *args]
        self.cwd = Path(cwd) if cwd is not None else ROOT
        self.timeout = timeout
        self.port = ""
        self.banner = ""
        self._proc: subprocess.Popen[str] | None = None
        # stderr goes to a file (a full pipe could block the emulator); closed by close().
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115
        self._lines: queue.Queue[str | None] = queue.Queue()

    # -- lifecycle --------------------------------------------------------------------------------

    def __enter__(self) -> Self:
        self._proc = subprocess.Popen(
            as_hardware(self.args),
            cwd=self.cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
            start_new_session=True,  # its own process group: killed as one, never ours
        )
        threading.Thread(target=self._pump, name="emulator stdout", daemon=True).start()
        try:
            self.port = self._line("the pty path")
            self.banner = self._line("the 'emulating ...' line")
            if not self.port.startswith("/dev/"):
                raise self._error(f"expected a pty path on the first line, got {self.port!r}")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> int | None:
        """Send ``quit``, wait, then terminate/kill the group if needed; returns the exit code."""
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                proc.stdin.write("quit\n")  # type: ignore[union-attr]
                proc.stdin.flush()  # type: ignore[union-attr]
            with contextlib.suppress(OSError, ValueError):
                proc.stdin.close()  # type: ignore[union-attr]
            try:
                proc.wait(timeout=self.timeout)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    self._signal(signal.SIGKILL)
                    proc.wait(timeout=2.0)
        for stream in (proc.stdin, proc.stdout):
            with contextlib.suppress(OSError, ValueError):
                if stream is not None:
                    stream.close()
        self._stderr.close()
        return proc.returncode

    def end_input(self) -> int:
        """Close the emulator's stdin (EOF: it should exit cleanly); returns its exit code."""
        proc = self._proc
        if proc is None or proc.stdin is None:
            raise EmulatorProcessError("emulator process not started: use `with EmulatorProcess`")
        with contextlib.suppress(OSError, ValueError):
            proc.stdin.close()
        try:
            return proc.wait(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            raise self._error(f"did not exit within {self.timeout} s after EOF on stdin") from None

    def _signal(self, sig: signal.Signals) -> None:
        if self._proc is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self._proc.pid, sig)  # the group start_new_session made, by its id

    # -- talking ----------------------------------------------------------------------------------

    @property
    def returncode(self) -> int | None:
        return None if self._proc is None else self._proc.poll()

    def command(self, line: str, timeout: float | None = None) -> dict[str, Any]:
        """Send one control line; return its JSON reply (``{"ok": false, ...}`` included)."""
        proc = self._proc
        if proc is None or proc.stdin is None:
            raise EmulatorProcessError("emulator process not started: use `with EmulatorProcess`")
        try:
            proc.stdin.write(line.rstrip("\n") + "\n")
            proc.stdin.flush()
        except (OSError, ValueError) as error:
            raise self._error(f"could not send {line!r}: {error}") from None
        text = self._line(f"the reply to {line!r}", timeout)
        try:
            reply = json.loads(text)
        except json.JSONDecodeError:
            raise self._error(f"expected one JSON line for {line!r}, got {text!r}") from None
        if not isinstance(reply, dict) or "ok" not in reply:
            raise self._error(f"expected a JSON object with 'ok' for {line!r}, got {text!r}")
        return reply

    def stderr(self) -> str:
        """What the emulator wrote to stderr so far."""
        with contextlib.suppress(OSError, ValueError):
            self._stderr.flush()
            self._stderr.seek(0)
            return self._stderr.read()
        return ""

    def _pump(self) -> None:
        stdout = self._proc.stdout if self._proc is not None else None
        try:
            for line in stdout or ():
                self._lines.put(line.rstrip("\n"))
        except (OSError, ValueError):
            pass
        finally:
            self._lines.put(None)

    def _line(self, what: str, timeout: float | None = None) -> str:
        wait = self.timeout if timeout is None else timeout
        try:
            line = self._lines.get(timeout=wait)
        except queue.Empty:
            raise self._error(f"no {what} within {wait} s") from None
        if line is None:
            self._lines.put(None)  # stays at the end for later calls
            raise self._error(f"emulator closed stdout before {what}")
        return line

    def _error(self, message: str) -> EmulatorProcessError:
        code = self.returncode
        status = "running" if code is None else f"exit code {code}"
        return EmulatorProcessError(
            f"{' '.join(self.args[1:])} ({status}): {message}; stderr:\n{self.stderr()}"
        )
