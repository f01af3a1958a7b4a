"""One virtual X-series servo: its control table memory and the instruction semantics.

Usage::

    servo = VirtualServo(1, control_table.model("XL430-W250"), plant, baud_index=3, now=0.0)
    servo.write(116, (3072).to_bytes(4, "little"), now=0.1)  # Goal Position: limits, EEPROM lock
    servo.read(224, 6, now=0.2)                              # Indirect Data 1 ~ 6, resolved

Frames: the plant's position [ticks] is the shaft's, continuous since the emulator started. The
servo reads it as ``plant - turn_offset + Homing Offset``, ``turn_offset`` a multiple of 4096
that a boot (outside Position Control Mode) or the Clear instruction sets so that the encoder
part comes back within one turn, 0 ~ 4095: the servo forgot its turn count, the shaft did not
move. Goal Position is mapped back the same way.

Which servos hear a packet, and what each instruction does on the bus, are
:mod:`sim.emulator.bus`'s; the pty, wire timing and fault injection :mod:`sim.emulator.server`'s.

Choices where the e-Manual is silent, made here (documented so tests can rely on them):

- A non-zero write to Bus Watchdog while it reads -1 (tripped) is refused with Data Range Error,
  as is any Goal item; writing 0 clears it.
- Torque Enable = 1 while a Shutdown error is latched is refused with Result Fail.
- Firmware below 38: any read or write that touches Bus Watchdog(98) is an Access Error.
- Turn count: the servo reports the plant's position less a multiple of 4096 (``turn_offset``)
  plus Homing Offset. A boot outside Position Control Mode, and the Clear instruction, choose
  the multiple that puts the encoder part within 0 ~ 4095; Homing Offset is not touched, Goal
  Position is mapped through the same offset (a Clear shifts the Goal Position register with it,
  so nothing moves). Position Control Mode keeps the plant's count over a boot (the e-Manual's
  single-turn reset there is not emulated).
- A boot (reboot or power cycle alike: the servo cannot tell them apart) puts RAM to its
  defaults, Indirect Address included, torque off, errors cleared, turns forgotten as above;
  Status Return Level returns to the ServoSpec's value, the servo's default.
- Indirect Data n reads the byte at Indirect Address n, all bytes of one read from one snapshot
  of the table; a target inside Indirect Data reads that item's own stored byte (the initial
  map makes each Indirect Data a plain byte), a target past 251 reads 0. Writes go through to
  the target register with its access, range and limits; a multi-byte register must be written
  whole in one packet (any Indirect Data order), else Data Length Error; a target no register
  holds is an Access Error. Indirect Address accepts 64 ~ 661 with torque on (the X-series
  e-Manual locks only the EEPROM area).
- External Ports, Indirect Address/Data 29 ~ 56 and Present Load physics are not emulated
  (Access Error or zero).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from controller.dynamixel import control_table as ct
from controller.dynamixel.control_table import HardwareError, ModelSpec, MovingStatus, OperatingMode
from sim.emulator.protocol2 import ALERT, ErrorCode, Instruction
from sim.emulator.servo_motion import Limits, Plant

#: Bytes of the emulated address space (up to Indirect Data 28 at 251); reads beyond it are
#: Access Errors. Unused addresses inside it (e.g. 148 ~ 167) read 0 and refuse writes.
TABLE_SIZE = ct.INDIRECT_DATA_BASE + ct.INDIRECT_COUNT
#: Firmware Version(6) unless a ServoSpec says otherwise.
FIRMWARE_VERSION = 48
#: Oldest firmware with Bus Watchdog(98) (e-Manual, Bus Watchdog: "available from firmware v38";
#: the XL330 page has no such note, so the X330 models always have it).
WATCHDOG_MIN_FIRMWARE = 38
#: Oldest firmware that knows Fast Sync Read / Fast Bulk Read (e-Manual Protocol 2.0, Fast Sync
#: Read: "X430/540 Series (Fw v45 or above)", "X330 (Fw v46 or above)").
FAST_READ_MIN_FIRMWARE = 45
FAST_READ_MIN_FIRMWARE_X330 = 46
_X330 = ("XL330", "XC330")
_WATCHDOG_ADDRESS = 98
_INDIRECT_DATA = range(ct.INDIRECT_DATA_BASE, ct.INDIRECT_DATA_BASE + ct.INDIRECT_COUNT)
#: Discard a partial packet after this much silence [s] (a real servo's inter-byte timeout).
INTER_BYTE_TIMEOUT = 0.05
_POSITION_MODES = frozenset(
    {OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION, OperatingMode.CURRENT_BASED_POSITION}
)
_MULTI_TURN_MODES = frozenset(
    {OperatingMode.EXTENDED_POSITION, OperatingMode.CURRENT_BASED_POSITION}
)
_GOALS = frozenset({"Goal_PWM", "Goal_Current", "Goal_Velocity", "Goal_Position"})
READ_INSTRUCTIONS = frozenset(
    {
        Instruction.READ,
        Instruction.SYNC_READ,
        Instruction.FAST_SYNC_READ,
        Instruction.BULK_READ,
        Instruction.FAST_BULK_READ,
    }
)


# --- one servo ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ServoSpec:
    """A servo to emulate: ``id``, ``model`` name, initial ``position`` [ticks], ``voltage``:
    its supply [V] (Present Input Voltage; default the model's nominal supply), ``firmware``:
    Firmware Version(6) (below 45 no Fast Sync/Bulk Read, below 38 no Bus Watchdog),
    ``status_return_level``: the servo's Status Return Level(68) at power-on and after a boot."""

    id: int
    model: str = "XL430-W250"
    position: float = ct.CENTER_TICK
    voltage: float | None = None
    firmware: int = FIRMWARE_VERSION
    status_return_level: int = 2


class RefusedError(Exception):
    def __init__(self, code: ErrorCode) -> None:
        self.code = code


def to_raw(value: int, size: int) -> bytes:
    return (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")


def from_raw(data: bytes, signed: bool) -> int:
    return int.from_bytes(data, "little", signed=signed)


class VirtualServo:
    """The control table and state of one emulated servo (no lock of its own: the emulator's
    server holds its lock around every call)."""

    def __init__(
        self,
        key: int,
        spec: ModelSpec,
        plant: Plant,
        baud_index: int,
        now: float,
        voltage: float | None = None,
        *,
        firmware: int = FIRMWARE_VERSION,
        status_return_level: int = 2,
    ) -> None:
        if not 0 <= firmware <= 255:
            raise ValueError(f"expected a firmware version 0 ~ 255, got {firmware}")
        if status_return_level not in (0, 1, 2):
            raise ValueError(f"expected a Status Return Level 0, 1 or 2, got {status_return_level}")
        self.key = key  # the plant's id for this servo (the ID register may change)
        self.spec = spec
        self.plant = plant
        self.firmware = firmware
        x330 = spec.name.startswith(_X330)
        self.has_watchdog = x330 or firmware >= WATCHDOG_MIN_FIRMWARE
        self.has_fast_read = firmware >= (
            FAST_READ_MIN_FIRMWARE_X330 if x330 else FAST_READ_MIN_FIRMWARE
        )
        self._ram_defaults = {**spec.defaults, "Status_Return_Level": status_return_level}
        self.values: dict[str, int] = {}
        #: Ticks subtracted from the plant's position (a multiple of 4096; see the module docs).
        self.turn_offset = 0
        #: Clock time before which the servo ignores the bus (still booting), see the bus.
        self.silent_until = -math.inf
        self._owner: list[str | None] = [None] * TABLE_SIZE
        for name, reg in spec.registers.items():
            for a in range(reg.address, reg.address + reg.size):
                self._owner[a] = name
        self._factory_eeprom(keep=())
        self.values["ID"] = key
        self.values["Baud_Rate"] = baud_index
        self.hardware_error = 0
        self.input_voltage = spec.nominal_voltage_v if voltage is None else voltage  # [V]
        #: Boots since the emulator started (the power-on below not counted).
        self.boots = -1
        self.boot(now)

    # -- state changes ---------------------------------------------------------------------------

    def _factory_eeprom(self, keep: Sequence[str]) -> None:
        kept = {k: self.values[k] for k in keep if k in self.values}
        for name, reg in self.spec.registers.items():
            if reg.eeprom:
                self.values[name] = self.spec.defaults.get(name, 0)
        self.values["Model_Number"] = self.spec.model_number
        self.values["Firmware_Version"] = self.firmware
        self.values.update(kept)

    def boot(self, now: float) -> None:
        """Power-on / reboot: RAM to defaults (Indirect Addresses too), errors cleared, the turn
        count forgotten outside Position Control Mode, goal = present position."""
        for name, reg in self.spec.registers.items():
            if not reg.eeprom:
                self.values[name] = self._ram_defaults.get(name, 0)
        self.hardware_error = 0
        self.temperature = 32  # [°C]
        self.watchdog_tripped = False
        self.registered: tuple[int, bytes] | None = None
        self.boot_time = now
        self.last_rx = now
        self.plant.set_torque(self.key, False)
        if self.values["Operating_Mode"] != OperatingMode.POSITION:
            # e-Manual, Present Position: reset "to an absolute position value within one full
            # rotation" at power-on or Reboot. Position Control Mode keeps the plant's count as
            # before (the single-turn reading is not emulated there).
            self._forget_turns()
        self.refresh()
        self.values["Goal_Position"] = self.values["Present_Position"]
        self.boots += 1
        if self.values["Startup_Configuration"] & 0x01:
            self._torque(True)

    def _forget_turns(self) -> None:
        """Choose ``turn_offset`` so that the plant's position minus it is within 0 ~ 4095."""
        pos, _ = self.plant.present(self.key)
        self.turn_offset = math.floor(round(pos) / ct.TICKS_PER_REV) * ct.TICKS_PER_REV

    def raise_error(self, mask: int) -> None:
        """Latch Hardware Error Status bits; a Shutdown bit switches torque off."""
        self.hardware_error |= mask & 0xFF
        if mask & HardwareError.OVERHEATING:
            self.temperature = self.values["Temperature_Limit"] + 1
        if mask & self.values["Shutdown"] and self.values["Torque_Enable"]:
            self._torque(False)

    def trip_watchdog(self) -> None:
        """Bus Watchdog expired: stop now (profile 0 = step), Goal items become read-only."""
        self.watchdog_tripped = True
        pos, _ = self.plant.present(self.key)
        if self.values["Operating_Mode"] == OperatingMode.VELOCITY:
            self.plant.set_velocity(self.key, 0.0, math.inf)
        else:
            self.plant.set_goal(self.key, pos, Limits(math.inf))

    def watchdog_deadline(self) -> float | None:
        """Clock time at which the watchdog trips if nothing arrives, or None if disarmed."""
        wd = self.values["Bus_Watchdog"]
        if not self.has_watchdog or wd <= 0 or self.watchdog_tripped:
            return None
        if not self.values["Torque_Enable"]:
            return None  # the watchdog runs only while torque is on
        return self.last_rx + wd * ct.WATCHDOG_UNIT_S

    def _torque(self, on: bool) -> None:
        self.values["Torque_Enable"] = int(on)
        self.plant.set_torque(self.key, on)
        if on:
            if self.values["Operating_Mode"] == OperatingMode.VELOCITY:
                self._command_velocity()
            elif self.values["Operating_Mode"] in _POSITION_MODES:
                self._command_position()

    def _max_speed(self) -> float:
        """The fastest the profile may go [ticks/s]: no-load speed capped by Velocity Limit."""
        no_load = self.spec.no_load_speed_rpm / 60.0 * ct.TICKS_PER_REV
        limit = self.values["Velocity_Limit"]
        return min(no_load, ct.velocity_to_ticks_s(limit)) if limit > 0 else no_load

    def _command_position(self) -> None:
        goal = self.values["Goal_Position"] - self.values["Homing_Offset"] + self.turn_offset
        pos, _ = self.plant.present(self.key)
        cap = self._max_speed()
        pv, pa = self.values["Profile_Velocity"], self.values["Profile_Acceleration"]
        if self.values["Drive_Mode"] & 0x04:  # time-based profile: both in ms
            t3 = pv / 1000.0
            t1 = min(pa, pv / 2) / 1000.0
            dist = abs(goal - pos)
            if t3 <= 0:
                limits = Limits(cap)
            elif t1 <= 0:
                limits = Limits(min(cap, dist / t3))
            else:
                v = min(cap, dist / (t3 - t1))
                limits = Limits(v, v / t1 if v > 0 else math.inf)
        else:
            v = min(cap, ct.velocity_to_ticks_s(pv)) if pv else cap
            limits = Limits(v, ct.acceleration_to_ticks_s2(pa) if pa else math.inf)
        self.plant.set_goal(self.key, goal, limits)

    def _command_velocity(self) -> None:
        pa = self.values["Profile_Acceleration"]
        v = ct.velocity_to_ticks_s(self.values["Goal_Velocity"])
        v = max(-self._max_speed(), min(self._max_speed(), v))
        self.plant.set_velocity(self.key, v, ct.acceleration_to_ticks_s2(pa) if pa else math.inf)

    # -- registers -------------------------------------------------------------------------------

    def refresh(self, now: float | None = None) -> None:
        """Recompute the read-only RAM items from the plant (``advance`` already called)."""
        v = self.values
        pos, vel = self.plant.present(self.key)
        present = round(pos) - self.turn_offset + v["Homing_Offset"]
        vel_units = round(vel / ct.velocity_to_ticks_s(1))
        v["Present_Position"] = present
        v["Present_Velocity"] = vel_units
        v["Position_Trajectory"] = present
        v["Velocity_Trajectory"] = vel_units
        effort = max(-1.0, min(1.0, self.plant.effort(self.key)))
        v["Present_PWM"] = round(effort * v["PWM_Limit"])
        if "Present_Load" in v:
            v["Present_Load"] = round(effort * 1000)
        if "Present_Current" in v:
            v["Present_Current"] = round(effort * v["Current_Limit"])
        v["Present_Input_Voltage"] = round(self.input_voltage / ct.VOLTAGE_UNIT_V)
        v["Present_Temperature"] = self.temperature
        v["Hardware_Error_Status"] = self.hardware_error
        v["Bus_Watchdog"] = ct.WATCHDOG_TRIPPED if self.watchdog_tripped else v["Bus_Watchdog"]
        v["Registered_Instruction"] = int(self.registered is not None)
        v["Moving"] = int(abs(vel_units) > v["Moving_Threshold"])
        status = 0
        if v["Operating_Mode"] in _POSITION_MODES:
            if abs(v["Goal_Position"] - present) <= 1:
                status |= MovingStatus.IN_POSITION
            if vel != 0.0 or not status & MovingStatus.IN_POSITION:
                status |= MovingStatus.PROFILE_ONGOING
        if v["Profile_Velocity"]:
            status |= (
                MovingStatus.PROFILE_TRAPEZOIDAL
                if v["Profile_Acceleration"]
                else MovingStatus.PROFILE_RECTANGULAR
            )
        v["Moving_Status"] = status if v["Torque_Enable"] else 0
        if now is not None:
            v["Realtime_Tick"] = int((now - self.boot_time) * 1000) % 32768

    def image(self) -> bytes:
        """The whole address space as the servo would send it (unused bytes read 0): Indirect
        Data n is the byte at Indirect Address n, all taken from one snapshot of the table."""
        raw = bytearray(TABLE_SIZE)
        for name, reg in self.spec.registers.items():
            raw[reg.address : reg.address + reg.size] = to_raw(self.values[name], reg.size)
        out = bytearray(raw)
        for n, a in enumerate(_INDIRECT_DATA, start=1):
            target = self.values[f"Indirect_Address_{n}"]
            # A target inside Indirect Data reads that item's own byte (the initial map makes
            # each Indirect Data a plain byte); targets this table does not hold read 0.
            out[a] = raw[target] if target < TABLE_SIZE else 0
        return bytes(out)

    def read(self, address: int, length: int, now: float) -> bytes:
        """Raw bytes at ``address`` (``length`` of them); Access Error past the table, or over
        Bus Watchdog(98) on firmware without it."""
        if length <= 0 or address + length > TABLE_SIZE:
            raise RefusedError(ErrorCode.ACCESS)
        if not self.has_watchdog and address <= _WATCHDOG_ADDRESS < address + length:
            raise RefusedError(ErrorCode.ACCESS)
        self.refresh(now)
        return self.image()[address : address + length]

    def _decode(self, address: int, data: bytes) -> list[tuple[str, int]]:
        """Split a write into whole registers; refuses partial or undefined items."""
        out = []
        end = address + len(data)
        if not data or end > TABLE_SIZE:
            raise RefusedError(ErrorCode.ACCESS)
        a = address
        while a < end:
            name = self._owner[a]
            if name is None:
                raise RefusedError(ErrorCode.ACCESS)
            reg = self.spec.registers[name]
            if reg.address != a:
                raise RefusedError(ErrorCode.DATA_LENGTH)
            if a + reg.size > end:
                raise RefusedError(ErrorCode.DATA_LENGTH)
            out.append((name, from_raw(data[a - address : a - address + reg.size], reg.signed)))
            a += reg.size
        return out

    def _through_indirect(self, items: Sequence[tuple[str, int]]) -> list[tuple[str, int]]:
        """Replace Indirect Data items by the registers their Indirect Addresses name.

        A target byte inside Indirect Data stays a plain byte there. Bytes of a multi-byte
        register must all arrive in the same write (in any Indirect Data order), else Data
        Length Error, as a direct partial write; a target no register holds is an Access Error.
        """
        out: list[tuple[str, int] | str] = []
        parts: dict[str, dict[int, int]] = {}
        for name, value in items:
            if not name.startswith("Indirect_Data_"):
                out.append((name, value))
                continue
            target = self.values[f"Indirect_Address_{name.removeprefix('Indirect_Data_')}"]
            if target in _INDIRECT_DATA:
                out.append((f"Indirect_Data_{target - ct.INDIRECT_DATA_BASE + 1}", value))
                continue
            owner = self._owner[target] if target < TABLE_SIZE else None
            if owner is None:
                raise RefusedError(ErrorCode.ACCESS)
            if owner not in parts:
                parts[owner] = {}
                out.append(owner)  # placeholder: the register, in the packet's order
            parts[owner][target] = value
        result = []
        for item in out:
            if isinstance(item, tuple):
                result.append(item)
                continue
            reg = self.spec.registers[item]
            got = parts[item]
            if sorted(got) != list(range(reg.address, reg.address + reg.size)):
                raise RefusedError(ErrorCode.DATA_LENGTH)
            raw = bytes(got[a] for a in range(reg.address, reg.address + reg.size))
            result.append((item, from_raw(raw, reg.signed)))
        return result

    def check_write(self, address: int, data: bytes) -> list[tuple[str, int]]:
        """Validate a write; returns the (name, value) pairs or raises RefusedError."""
        items = self._through_indirect(self._decode(address, data))
        v = self.values
        staged = dict(v)
        for name, value in items:
            reg = self.spec.registers[name]
            if name == "Bus_Watchdog" and not self.has_watchdog:
                raise RefusedError(ErrorCode.ACCESS)
            if reg.access != "RW":
                raise RefusedError(ErrorCode.ACCESS)
            if reg.eeprom and v["Torque_Enable"]:
                raise RefusedError(ErrorCode.ACCESS)  # the EEPROM lock
            if self.watchdog_tripped and (name in _GOALS or (name == "Bus_Watchdog" and value)):
                raise RefusedError(ErrorCode.DATA_RANGE)
            lo_hi = self.spec.ranges.get(name)
            if lo_hi is not None and not lo_hi[0] <= value <= lo_hi[1]:
                raise RefusedError(ErrorCode.DATA_RANGE)
            if name == "Operating_Mode" and value not in self.spec.operating_modes:
                raise RefusedError(ErrorCode.DATA_RANGE)
            if name == "Torque_Enable" and value and self.hardware_error & v["Shutdown"]:
                raise RefusedError(ErrorCode.RESULT_FAIL)
            staged[name] = value
        for name, value in items:
            self._check_limit(name, value, staged)
        return items

    @staticmethod
    def _check_limit(name: str, value: int, v: Mapping[str, int]) -> None:
        if name == "Goal_Position":
            if v["Operating_Mode"] in _MULTI_TURN_MODES:
                lo, hi = -ct.EXTENDED_POSITION_LIMIT, ct.EXTENDED_POSITION_LIMIT
            else:
                lo, hi = v["Min_Position_Limit"], v["Max_Position_Limit"]
        elif name == "Goal_Velocity":
            lo, hi = -v["Velocity_Limit"], v["Velocity_Limit"]
        elif name == "Goal_PWM":
            lo, hi = -v["PWM_Limit"], v["PWM_Limit"]
        elif name == "Goal_Current":
            lo, hi = -v["Current_Limit"], v["Current_Limit"]
        else:
            return
        if not lo <= value <= hi:
            raise RefusedError(ErrorCode.DATA_LIMIT)

    def apply_write(self, items: Sequence[tuple[str, int]], now: float) -> None:
        """Store validated items and run their side effects."""
        for name, value in items:
            if name == "Torque_Enable":
                self._torque(bool(value))
                continue
            self.values[name] = value
            mode = self.values["Operating_Mode"]
            if name == "Goal_Position" and self.values["Torque_Enable"] and mode in _POSITION_MODES:
                self._command_position()
            elif (
                name == "Goal_Velocity"
                and self.values["Torque_Enable"]
                and mode == OperatingMode.VELOCITY
            ):
                self._command_velocity()
            elif name == "Bus_Watchdog":
                self.watchdog_tripped = False
                self.last_rx = now

    def write(self, address: int, data: bytes, now: float) -> None:
        """Validate and apply a write; raises RefusedError with the status error code."""
        self.apply_write(self.check_write(address, data), now)

    def factory_reset(self, option: int, now: float) -> None:
        keep = {0xFF: (), 0x01: ("ID",), 0x02: ("ID", "Baud_Rate")}[option]
        self._factory_eeprom(keep)
        if "ID" not in keep:
            self.values["ID"] = self.spec.defaults["ID"]
        self.boot(now)

    def clear_multi_turn(self) -> None:
        """The Clear instruction: forget the turn count as a boot does (Present Position back
        within one turn plus Homing Offset); Goal Position moves with it, so nothing moves."""
        _, vel = self.plant.present(self.key)
        if vel != 0.0:
            raise RefusedError(ErrorCode.RESULT_FAIL)  # "only when DYNAMIXEL is stopped"
        before = self.turn_offset
        self._forget_turns()
        self.values["Goal_Position"] -= self.turn_offset - before
        self.refresh()

    def status_error(self, code: int = 0) -> int:
        return code | (ALERT if self.hardware_error else 0)
