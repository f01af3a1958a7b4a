"""The ``--control`` channel: an emulator driven by text commands, one a line, each answered by
one JSON line (how a test steers an emulator running in a process of its own).

Usage::

    python -m sim.emulator --control        # after the pty path and the "emulating" line:
    state                                   # {"ok": true, "t": ..., "servos": {...}, "stats": ...}
    power-cycle 1 0.5                       # {"ok": true}
    bogus                                   # {"ok": false, "error": "unknown command 'bogus'; ..."}
    quit                                    # {"ok": true}, then the emulator exits

    reply, done = control_command(emu, "delay 0.06 1 deliver")   # the same, in this process

The commands are :class:`sim.emulator.server.Emulator`'s fault methods (see ``_COMMANDS`` for the
usage of each); times are in seconds, ids the servos' ids at start (or ``all``).
``tests/emulator_process.py`` drives it from a test.
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:  # the server imports this module to serve it
    from sim.emulator.server import Emulator

__all__ = ["control_command", "control_loop"]


def control_loop(
    emu: Emulator, inp: IO[str], out: IO[str], stop: threading.Event | None = None
) -> int:
    """Serve :func:`control_command` lines from ``inp`` until ``quit``, the end of ``inp`` or
    ``stop``; each reply is one JSON line on ``out``, flushed. Returns the exit code (0)."""
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:  # a thread, so that ``stop`` is seen while no line arrives
        try:
            for line in inp:
                lines.put(line)
        finally:
            lines.put(None)

    threading.Thread(target=pump, name="dxl-emulator control", daemon=True).start()
    while stop is None or not stop.is_set():
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            continue
        if line is None:
            break
        reply, done = control_command(emu, line)
        print(json.dumps(reply), file=out, flush=True)
        if done:
            break
    return 0


def _int(word: str, what: str) -> int:
    try:
        return int(word, 0)
    except ValueError:
        raise ValueError(f"expected {what} as an integer, got {word!r}") from None


def _float(word: str, what: str) -> float:
    try:
        return float(word)
    except ValueError:
        raise ValueError(f"expected {what} in seconds, got {word!r}") from None


def _servo_or_all(word: str) -> int | None:
    return None if word == "all" else _int(word, "a servo id (or all)")


def _cmd_state(emu: Emulator, args: list[str]) -> dict[str, Any]:
    return emu.snapshot()


def _cmd_reboot(emu: Emulator, args: list[str]) -> None:
    emu.reboot(_int(args[0], "ID"))


def _cmd_power_cycle(emu: Emulator, args: list[str]) -> None:
    after = _float(args[1], "AFTER_S") if len(args) > 1 else None
    emu.power_cycle(_int(args[0], "ID"), after)


def _cmd_delay(emu: Emulator, args: list[str]) -> None:
    rest = args[1:]
    deliver = "deliver" in rest
    rest = [w for w in rest if w != "deliver"]
    if len(rest) > 1:
        raise ValueError(f"expected `delay SECONDS [ID] [deliver]`, got {' '.join(args)!r}")
    servo_id = _servo_or_all(rest[0]) if rest else None
    emu.delay_replies(_float(args[0], "SECONDS"), servo_id, deliver=deliver)


def _cmd_adapter_latency(emu: Emulator, args: list[str]) -> None:
    emu.set_adapter_latency(_float(args[0], "SECONDS"))


def _cmd_duplicate(emu: Emulator, args: list[str]) -> None:
    servo_id = _servo_or_all(args[0]) if args else None
    emu.duplicate_replies(servo_id, _int(args[1], "EVERY") if len(args) > 1 else 1)


def _cmd_corrupt(emu: Emulator, args: list[str]) -> None:
    servo_id = _servo_or_all(args[0]) if args else None
    emu.corrupt_replies(servo_id, _int(args[1], "EVERY") if len(args) > 1 else 1)


def _cmd_drop(emu: Emulator, args: list[str]) -> None:
    emu.drop_replies(_int(args[0], "ID"), _int(args[1], "AFTER") if len(args) > 1 else 0)


def _cmd_hardware_error(emu: Emulator, args: list[str]) -> None:
    what = args[1]
    mask: int | str = what if what[:1].isalpha() else _int(what, "NAME_OR_MASK")
    emu.inject_hardware_error(_int(args[0], "ID"), mask)


def _cmd_clear(emu: Emulator, args: list[str]) -> None:
    emu.clear_faults()


#: Control commands: name -> (usage, least and most arguments, handler).
_COMMANDS: dict[str, tuple[str, int, int, Callable[[Emulator, list[str]], Any]]] = {
    "state": ("state", 0, 0, _cmd_state),
    "reboot": ("reboot ID", 1, 1, _cmd_reboot),
    "power-cycle": ("power-cycle ID [AFTER_S]", 1, 2, _cmd_power_cycle),
    "delay": ("delay SECONDS [ID|all] [deliver]", 1, 3, _cmd_delay),
    "adapter-latency": ("adapter-latency SECONDS", 1, 1, _cmd_adapter_latency),
    "duplicate": ("duplicate [ID|all] [EVERY]", 0, 2, _cmd_duplicate),
    "corrupt": ("corrupt [ID|all] [EVERY]", 0, 2, _cmd_corrupt),
    "drop": ("drop ID [AFTER]", 1, 2, _cmd_drop),
    "hardware-error": ("hardware-error ID NAME_OR_MASK", 2, 2, _cmd_hardware_error),
    "clear": ("clear", 0, 0, _cmd_clear),
    "quit": ("quit", 0, 0, lambda emu, args: None),
}


def control_command(emu: Emulator, line: str) -> tuple[dict[str, Any], bool]:
    """Run one control line; returns (the JSON reply, whether to stop).

    Replies: ``{"ok": true}``; for ``state`` also ``"t"`` (clock [s]), ``"servos"`` (by id at
    start: ``id``, ``torque``, ``present``, ``goal``, ``hardware_error``, ``bus_watchdog``,
    ``turn_offset``, ``status_return_level``, ``boots``, ``firmware``) and ``"stats"``
    (:class:`Stats`); on a bad line ``{"ok": false, "error": "..."}``.
    """
    words = line.split()
    if not words:
        return {"ok": False, "error": f"empty line; expected one of: {', '.join(_COMMANDS)}"}, False
    name, args = words[0], words[1:]
    entry = _COMMANDS.get(name)
    if entry is None:
        valid = ", ".join(_COMMANDS)
        return {"ok": False, "error": f"unknown command {name!r}; expected one of: {valid}"}, False
    usage, least, most, handler = entry
    if not least <= len(args) <= most:
        return {"ok": False, "error": f"expected `{usage}`, got {line.strip()!r}"}, False
    try:
        result = handler(emu, args)
    except (ValueError, KeyError) as error:
        message = error.args[0] if error.args else repr(error)
        return {"ok": False, "error": f"{name}: {message}"}, False
    return {"ok": True, **(result or {})}, name == "quit"
