"""Checks of the serial port itself for ``gimbal doctor`` (no servo traffic; no SDK here).

Usage::

    from controller.dynamixel.serial_port import serial_ports, port_access, latency_timer

    serial_ports()                         # [SerialPort(device='/dev/ttyUSB0', ...), ...]
    port_access("/dev/ttyUSB0")            # PortAccess(exists=True, readable=..., group='dialout')
    latency_timer("/dev/ttyUSB0")          # 16 [ms] on a fresh FTDI adapter; None if not FTDI

Why the latency timer matters: an FTDI USB adapter (the U2D2 is one) holds received bytes up to
``latency_timer`` ms before passing them to the host. At the Linux default of 16 ms every status
packet waits that long, which caps a read-write loop at about 50 Hz; 1 ms lifts the cap to the
bus itself (about 1 kHz at 1 Mbps).
"""

from __future__ import annotations

import grp
import os
import stat
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "LATENCY_WARN_MS",
    "LATE_REPLY_MS",
    "SYSFS_USB_SERIAL",
    "PortAccess",
    "SerialPort",
    "latency_file",
    "latency_fix",
    "latency_timer",
    "port_access",
    "serial_ports",
]

#: Where the kernel's usb-serial driver exposes the FTDI latency timer [ms].
SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")
#: Above this the doctor warns [ms].
LATENCY_WARN_MS = 1
#: Above this replies come later than the SDK's assumption (its LATENCY_TIMER, Linux's default)
#: [ms]; the bus sizes its packet timeout from the real value, at a cost in rate.
LATE_REPLY_MS = 16


@dataclass(frozen=True)
class SerialPort:
    device: str
    description: str
    hwid: str


@dataclass(frozen=True)
class PortAccess:
    """Whether this user can open ``path``; ``group`` owns the device (join it if not)."""

    path: str
    exists: bool
    readable: bool
    writable: bool
    group: str | None
    in_group: bool


def serial_ports() -> list[SerialPort]:
    """Serial ports pyserial finds (USB adapters, built-in UARTs), sorted by device."""
    from serial.tools import list_ports

    return sorted(
        (SerialPort(p.device, p.description or "", p.hwid or "") for p in list_ports.comports()),
        key=lambda p: p.device,
    )


def port_access(path: str) -> PortAccess:
    """Existence and read/write permission of ``path`` for this process."""
    try:
        st = os.stat(path)
    except OSError:
        return PortAccess(path, False, False, False, None, False)
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    in_group = st.st_gid in os.getgroups() or st.st_gid == os.getgid()
    return PortAccess(
        path,
        exists=stat.S_ISCHR(st.st_mode) or os.path.exists(path),
        readable=os.access(path, os.R_OK),
        writable=os.access(path, os.W_OK),
        group=group,
        in_group=in_group,
    )


def latency_file(path: str, sysfs: Path = SYSFS_USB_SERIAL) -> Path:
    """The sysfs file of ``path``'s latency timer (``/dev/ttyUSB0`` ->
    ``.../ttyUSB0/latency_timer``); symlinks such as ``/dev/serial/by-id/...`` are resolved."""
    return sysfs / Path(os.path.realpath(path)).name / "latency_timer"


def latency_timer(path: str, sysfs: Path = SYSFS_USB_SERIAL) -> int | None:
    """The FTDI latency timer of ``path`` [ms], or None where there is none (not FTDI, a pty)."""
    try:
        return int(latency_file(path, sysfs).read_text().strip())
    except (OSError, ValueError):
        return None


def latency_fix(path: str, sysfs: Path = SYSFS_USB_SERIAL) -> str:
    """The command that sets ``path``'s latency timer to 1 ms (until the adapter is replugged)."""
    return f"echo 1 | sudo tee {latency_file(path, sysfs)}"
