"""Helpers for the Dynamixel backend tests: an emulator that records what reaches the servos.

The record is taken where the emulator dispatches each instruction packet (after the packet has
been parsed and the servos' motion integrated to the arrival time), so it is what the wire
carried, not what the backend believes it sent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from sim.emulator import Emulator, VirtualServo
from sim.emulator.protocol2 import BROADCAST_ID, Instruction, Packet

ROOT = Path(__file__).resolve().parent.parent
GIMBAL_TOML = ROOT / "config" / "gimbal.toml"
ADDR_GOAL_POSITION = 116
ADDR_TORQUE_ENABLE = 64
ADDR_HARDWARE_ERROR = 70
#: The tick's Sync Read of Indirect Data (Torque Enable, Hardware Error Status, ..., Present
#: Position mapped there by the backend) carries Hardware Error Status too.
ADDR_INDIRECT_DATA = 224

#: A short tour (about 2.7 s): a 60° yaw and back, so faults injected mid-run hit a moving gimbal.
SHORT_TOUR = """
name = "short"
[[waypoint]]
name = "yaw 60"
euler = { seq = "ZYX", deg = [60, 10, -15] }
hold = 0.2
[[waypoint]]
name = "home"
quat = [1, 0, 0, 0]
hold = 0.1
"""


@dataclass(frozen=True)
class Event:
    """One thing seen on the bus. ``kind``: "goal" (a Goal Position reaching a servo), "write"
        (any other unicast write), "hw_read" (a group read that carries Hardware Error Status: of it
    alone, or the tick's read of Indirect Data), "fault" (a
        reply dropped, corrupted or delayed by injection)."""

    kind: str
    t: float  # time.monotonic() [s]
    id: int
    address: int = 0
    value: int = 0
    present: int = 0  # Present Position when it arrived [ticks]
    torque: int = 0  # Torque Enable when it arrived
    hardware_error: int = 0


class RecordingEmulator(Emulator):
    """:class:`sim.emulator.Emulator` plus ``record``: a list of :class:`Event` in bus order.

    It hooks the emulator's packet dispatch and reply-fault decision (private methods of a test
    double in this repository, documented in sim/emulator/server.py); nothing else changes."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.record: list[Event] = []

    def _dispatch(self, pkt: Packet, wall: float) -> None:
        self._note(pkt)
        super()._dispatch(pkt, wall)

    def _faults_for(self, servo: VirtualServo) -> tuple[bool, bool, float]:
        drop, corrupt, delay = super()._faults_for(servo)
        if drop or corrupt or delay:
            self.record.append(Event("fault", time.monotonic(), servo.key))
        return drop, corrupt, delay

    def _servo(self, dxl_id: int) -> VirtualServo | None:
        for s in self.servos.values():
            if s.values["ID"] == dxl_id:
                return s
        return None

    def _event(self, kind: str, dxl_id: int, address: int = 0, value: int = 0) -> None:
        servo = self._servo(dxl_id)
        if servo is None:
            return
        servo.refresh(self.clock())
        v = servo.values
        self.record.append(
            Event(
                kind,
                time.monotonic(),
                dxl_id,
                address,
                value,
                v["Present_Position"],
                v["Torque_Enable"],
                servo.hardware_error,
            )
        )

    def _note(self, pkt: Packet) -> None:
        p = bytes(pkt.params)
        inst = pkt.instruction
        if inst == Instruction.WRITE and len(p) >= 3 and pkt.id != BROADCAST_ID:
            address = p[0] | p[1] << 8
            value = int.from_bytes(p[2:], "little", signed=True)
            self._event(
                "goal" if address == ADDR_GOAL_POSITION else "write", pkt.id, address, value
            )
        elif inst == Instruction.SYNC_WRITE and len(p) >= 4:
            address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
            if address != ADDR_GOAL_POSITION:
                return
            for i in range(4, len(p) - length, 1 + length):
                value = int.from_bytes(p[i + 1 : i + 1 + length], "little", signed=True)
                self._event("goal", p[i], address, value)
        elif (
            inst in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ)
            and len(p) >= 4
            and (p[0] | p[1] << 8) in (ADDR_HARDWARE_ERROR, ADDR_INDIRECT_DATA)
        ):
            for dxl_id in p[4:]:
                self._event("hw_read", dxl_id, ADDR_HARDWARE_ERROR)

    def events(self, kind: str, dxl_id: int | None = None) -> list[Event]:
        return [e for e in self.record if e.kind == kind and (dxl_id is None or e.id == dxl_id)]


def config_with(tmp: Path, changes: dict[str, str]) -> Path:
    """The shipped gimbal config with exact text ``changes`` (old -> new) applied."""
    text = GIMBAL_TOML.read_text()
    for old, new in changes.items():
        assert old in text, f"{old!r} not in {GIMBAL_TOML}"
        text = text.replace(old, new, 1)
    path = tmp / "gimbal.toml"
    path.write_text(text)
    return path


def run_on_bus(tour: Path, port: str, log: Path, *more: str) -> list[str]:
    """``gimbal run`` arguments for ``tour`` on the shipped config's servos at ``port``."""
    cmd = ["run", str(tour), "--config", str(GIMBAL_TOML), "--backend", "dynamixel"]
    return [*cmd, "--port", port, "--log", str(log), *more]


def short_tour(tmp: Path) -> Path:
    path = tmp / "short.toml"
    path.write_text(SHORT_TOUR)
    return path
