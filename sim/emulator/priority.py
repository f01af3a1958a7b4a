"""An emulator process at the CPU priority of hardware.

Usage::

    subprocess.Popen(as_hardware([sys.executable, "-m", "sim.emulator", "--control"]))

Servos are hardware of their own and never wait for a core. An emulator starved by a loaded
machine applies goals late and answers late, its servos fall behind the plan, and the host's
guards rightly stop the run (seen: 5 of 9 SIGTERM runs with both cores kept busy; a benchmark's
Sync Read unanswered 3 times), which says nothing of the host under test. So where this user
may raise a priority (root; CI runs as root) the command runs through ``nice``, which gives every
thread of the emulator the boost; elsewhere it runs as it is.
"""

from __future__ import annotations

import os
import shutil

__all__ = ["PRIORITY_BOOST", "as_hardware"]

#: How much more CPU the emulator gets than a process of default priority (``nice`` steps).
PRIORITY_BOOST = 10


def as_hardware(command: list[str]) -> list[str]:
    """``command`` at a higher CPU priority where this user may raise one, else as it is."""
    nice = shutil.which("nice")
    if nice is None or not hasattr(os, "geteuid") or os.geteuid() != 0:
        return command
    return [nice, "-n", str(-PRIORITY_BOOST), *command]
