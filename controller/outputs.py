"""Output files: checked before a run connects, written whole or not at all.

Usage::

    check_writable("runs/basic.png", "--plot", suffixes=(".png", ".svg", ".pdf"))
    replace_atomically("runs/basic.csv.json", text.encode())

Every failure is an :class:`~controller.errors.OutputError` of one line naming the path and the
system's reason ("No space left on device"), never a traceback.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import tempfile
from collections.abc import Sequence
from pathlib import Path

from controller.errors import OutputError

__all__ = ["check_writable", "reason", "replace_atomically", "write_all"]


def reason(err: OSError) -> str:
    """The system's words for ``err`` ("Permission denied"), without the path again."""
    return err.strerror or type(err).__name__


def check_writable(path: str | Path, what: str, suffixes: Sequence[str] = ()) -> Path:
    """Make ``path``'s folder and prove a file can be written in it (a probe file, removed), or
    raise OutputError naming ``what`` (``"--log"``) and the path. ``suffixes``: the endings the
    writer understands (matplotlib picks the format from it)."""
    out = Path(path)
    if suffixes and out.suffix.lower() not in suffixes:
        raise OutputError(
            f"{what} {out}: expected a file name ending {', '.join(suffixes[:-1])} or "
            f"{suffixes[-1]}, got {out.suffix or 'no suffix'}"
        )
    if out.is_dir():
        raise OutputError(f"{what} {out}: expected a file, got a folder")
    for folder in out.parents:  # mkdir says only "File exists" of a file in the way
        if folder.exists():
            if not folder.is_dir():
                raise OutputError(f"{what} {out}: cannot write there: {folder} is not a folder")
            break
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".probe", dir=out.parent)
        try:
            write_all(fd, b"probe\n")
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as err:
        raise OutputError(f"{what} {out}: cannot write there: {reason(err)}") from None
    return out


def write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to ``fd`` (a short write is continued); OSError if not."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:
            raise OSError(0, "the file took no more bytes")
        view = view[n:]


def replace_atomically(path: str | Path, data: bytes) -> None:
    """``path`` holds ``data`` whole, or keeps what it held: written to a temporary file in the
    same folder, synced, then renamed over it. OSError if that fails (the temporary is removed)."""
    out = Path(path)
    # Not mkstemp: its files are 0600, and the rename would keep that; created so, the file
    # gets the mode any new file of this user gets (the umask's), as a plain open() gives it.
    tmp = out.parent / f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        try:
            write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
