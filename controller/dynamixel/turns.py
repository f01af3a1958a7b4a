"""The turn counts of multi-turn joints, kept by the host across power cycles.

Usage::

    from controller.dynamixel.turns import TurnStore, reconcile

    store = TurnStore.for_config("config/gimbal.toml")   # ~/.local/state/gimbal/turns-....json
    saved = store.load()                                 # {servo id: ticks} or {} the first time
    offset = reconcile(saved.get(1), reading=1502)       # ticks to add to what the servo reads
    store.save({1: 1502 + offset})

Why: in Extended Position Control Mode an X-series servo counts turns, but only while powered.
After a power cycle or a reboot its Present Position comes back within one turn (e-Manual,
"Present Position(132)"): an outer ring left at +400° reads +40°, and a plan from +40° that adds
+500° takes the ring to 900°, past its range, where the cables through the rings break. So the
host keeps each joint's last trusted position (in ticks, the servo's own units) in a small
JSON file in the user's state folder (``$XDG_STATE_HOME/gimbal``, else ``~/.local/state/gimbal``),
one file per gimbal config, written atomically.

At connect, :func:`reconcile` compares the servo's reading with the saved ticks:

- equal within :data:`TOLERANCE_TICKS`: the servo kept its turns (no power cycle): offset 0;
- equal modulo one turn: it forgot them; the offset (whole turns) restores them;
- otherwise the ring was turned while unpowered, and nobody knows by how many turns:
  :class:`TurnsUnknownError`, and nothing moves until a person says where the ring is
  (``gimbal turns --set JOINT=DEG``) or turns it back by hand.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from controller.dynamixel import control_table as ct
from controller.errors import ConfigError

__all__ = ["TOLERANCE_TICKS", "TurnStore", "TurnsUnknownError", "reconcile", "state_folder"]

#: How far a within-turn reading may be from the saved position and still agree [ticks] (0.9°:
#: a ring settles a little when torque goes off).
TOLERANCE_TICKS = 10
_VERSION = 1


class TurnsUnknownError(Exception):
    """The reading and the saved position disagree within the turn (internal to the backend,
    which turns it into a one-line HardwareFaultError naming the joint)."""

    def __init__(self, saved: int, reading: int) -> None:
        self.saved = saved
        self.reading = reading


def reconcile(saved: int | None, reading: int, tolerance: int = TOLERANCE_TICKS) -> int:
    """Ticks to add to the servo's ``reading`` to get the joint's true position: 0 when there is
    no saved position or the servo kept its turns, whole turns when it forgot them; raises
    :class:`TurnsUnknownError` when the two disagree within the turn."""
    if saved is None:
        return 0
    turns = round((saved - reading) / ct.TICKS_PER_REV)
    offset = turns * ct.TICKS_PER_REV
    if abs(reading + offset - saved) > tolerance:
        raise TurnsUnknownError(saved, reading)
    return offset


def state_folder() -> Path:
    """``$XDG_STATE_HOME/gimbal``, else ``~/.local/state/gimbal``."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "gimbal"


@dataclass(frozen=True)
class TurnStore:
    """One gimbal's saved positions: ``path`` holds ``{"servos": {"1": ticks, ...}}``."""

    path: Path

    @classmethod
    def for_config(cls, source: str | Path) -> TurnStore:
        """The store of the gimbal described by config file ``source`` (named after the file's
        resolved path, so two configs never share turn counts)."""
        resolved = str(Path(source).resolve()) if str(source) != "<string>" else "<string>"
        digest = hashlib.sha256(resolved.encode()).hexdigest()[:10]
        return cls(state_folder() / f"turns-{Path(source).stem}-{digest}.json")

    def load(self) -> dict[int, int]:
        """Saved ticks by servo id; {} when nothing was saved yet. ConfigError naming the file
        when it is not what this module writes."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return {}
        except OSError as err:
            raise ConfigError(f"{self.path}: cannot read the saved turn counts: {err}") from None
        try:
            doc = json.loads(text)
            servos = doc["servos"]
            return {int(k): int(v) for k, v in servos.items()}
        except (ValueError, KeyError, TypeError, AttributeError):
            raise ConfigError(
                f'{self.path}: expected saved turn counts ({{"servos": {{id: ticks}}}}), got '
                f"something else; delete the file only if every multi-turn ring is within "
                "one turn of its zero"
            ) from None

    def save(self, ticks: Mapping[int, int], durable: bool = True) -> None:
        """Write ``ticks`` (servo id -> true position [ticks]) atomically: a crash leaves the
        old file or the new one, never half of one. ``durable``: also wait until the disk has
        it (fsync; milliseconds on an SD card, so a run's once-a-second save skips it)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "version": _VERSION,
            "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "servos": {str(k): int(v) for k, v in sorted(ticks.items())},
        }
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w") as f:
            json.dump(doc, f)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def forget(self) -> None:
        """Delete the saved positions (the next connect trusts the servos' readings)."""
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
