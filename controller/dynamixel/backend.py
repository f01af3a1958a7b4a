"""Three X-series servos on one Protocol 2.0 bus as a :class:`controller.backend.Backend`.

Usage::

    from controller.config import load_config
    from controller.dynamixel.backend import DynamixelBackend

    cfg = load_config("config/gimbal.toml")
    with DynamixelBackend(cfg, period=0.01, port="/dev/ttyUSB0") as bus:   # ping, check, set up
        start = bus.read().position          # [rad], outer to inner; torque still as found
        bus.enable_torque()                  # goal := present position, torque on, watchdog armed
        while ...:
            bus.tick()                       # sleep to the next deadline; the read goes out
            state = bus.read()               # its replies, checked (errors, reboots, plausibility)
            bus.write_goal(theta)            # one Sync Write of Goal Position
    # exit: hold (on a fault: where the joints are), then torque per [control] on_exit

    gimbal run config/tours/basic.toml --backend dynamixel --port /dev/ttyUSB0

Ticks and angles: θ = sign · (ticks + turns − 2048) · 2π/4096 − offset [rad] (``offset_deg`` and
``sign`` of each ``[[joint]]``; ``turns``: whole turns a servo forgot at power-up, restored from
:mod:`controller.dynamixel.turns`). A joint whose ``range_deg`` fits inside one turn of ticks runs
in Position Control Mode with Min/Max Position Limit set to that range, so the servo itself
refuses to leave it; a wider range runs in Extended Position Control Mode (multi-turn).

What the backend does that bare SDK loops usually do not:

- Connect: ping every id, check each Model Number, the firmware (the Bus Watchdog needs v38; Fast
  Sync Read is used from v45), refuse a latched hardware error (``gimbal reboot ID``); read and
  set, only where they differ (EEPROM: torque off first): Operating Mode, position limits, Homing
  Offset 0 (another tool's offset would shift every angle), Drive Mode 0 (bit 0 reverses the
  direction, bit 3 turns torque on at a goal write), Shutdown with at least the factory bits,
  Status Return Level 2 (below it reads go unanswered), Return Delay Time; zero the profile (the
  host plans the motion); map the tick's items into Indirect Data; restore forgotten turns.
- One Sync Read a tick, of Indirect Data mapped to (Present Load or Current, Present Velocity)
  Present Position: no byte more than a plain read. A servo that rebooted (a power glitch:
  torque off, the indirect map back to its defaults) reads all zeros there, which stops the
  run at the next tick, named, at no extra transaction (the map is read to be sure only then);
  a latched hardware error shows in every status packet's Alert bit, and is then read by name.
  Before a tick sends anything, a host silence longer than the watchdog time asks whether the
  watchdog tripped.
- Nothing from the wire is trusted: :mod:`controller.dynamixel.bus` matches every reply; here a
  reading that implies a joint moved faster than its servo can (no-load speed at the supply,
  × 1.5) since the last trusted reading is refused and read again; no goal is written farther
  from the last trusted position than the plan can move in its lead, a period and the time
  since that reading or the last goal (at the joint's speed limit, × 1.5, + 2°).
- No jump at start: torque only after Goal Position = Present Position.
- The Bus Watchdog is armed with torque, so the servos stop on their own when this host hangs or
  dies; while a command waits for a person (:meth:`DynamixelBackend.keep_alive`) a heartbeat
  feeds it; on a clean exit it is disarmed.
- Exit: on a fault or Ctrl-C the goal becomes where the joints are (a trusted reading), then
  torque per ``on_exit``; the turn counts are saved (and every second during a run).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import NamedTuple, Self

from controller.backend import Joints, JointState
from controller.config import HOST_BAUD_RATES, ON_EXIT, GimbalConfig, JointConfig
from controller.dynamixel import control_table as ct
from controller.dynamixel.bus import COMM_SUCCESS, REAL_SDK, Bus, Sdk
from controller.dynamixel.control_table import ModelSpec, OperatingMode
from controller.dynamixel.turns import TurnStore, TurnsUnknownError, reconcile
from controller.errors import (
    CommunicationError,
    ConfigError,
    GimbalError,
    HardwareFaultError,
    UnsafeGoalError,
)

__all__ = ["DEFAULT_WATCHDOG_S", "DynamixelBackend", "ServoJoint"]

#: Bus Watchdog time [s] when none is given: the servos stop 100 ms after the host goes quiet.
DEFAULT_WATCHDOG_S = 0.1
#: Firmware versions (Firmware Version(6)) from which the Bus Watchdog and Fast Sync Read exist.
WATCHDOG_FIRMWARE = 38
FAST_SYNC_READ_FIRMWARE = 45
#: The factory Shutdown(63) bits: overload, electrical shock, overheating.
SHUTDOWN_BITS = 0x34
#: A reading may imply at most this many times the servo's no-load speed, plus a few ticks.
SPEED_MARGIN = 1.5
SLACK_TICKS = 16
#: A goal may be this much farther [rad] than the lead and a period of motion allow (2°).
GOAL_SLACK = math.radians(2.0)
#: How often [s] a run saves the multi-turn joints' positions.
SAVE_TURNS_S = 1.0

_REG = ct.COMMON  # the X series' shared items (the same address on every model)
_GOAL_POSITION = (_REG["Goal_Position"].address, _REG["Goal_Position"].size)
_PRESENT_POSITION = (_REG["Present_Position"].address, _REG["Present_Position"].size)
_HARDWARE_ERROR = (_REG["Hardware_Error_Status"].address, 1)


@dataclass(frozen=True, slots=True)
class ServoJoint:
    """One joint's servo: id, model, and the map θ = sign · (ticks − 2048) · 2π/4096 − offset.

    ``lo_tick``/``hi_tick`` bound the goals [ticks]: the configured range in Position Control
    Mode (also written to Min/Max Position Limit), ±256 rev in Extended Position Control Mode.
    """

    index: int  # 0 outer, 1 middle, 2 inner
    name: str
    id: int
    spec: ModelSpec
    sign: int
    offset: float  # [rad]
    mode: OperatingMode
    lo_tick: int
    hi_tick: int
    max_velocity: float  # the config's joint limit [rad/s]

    @classmethod
    def from_config(cls, index: int, joint: JointConfig) -> ServoJoint:
        spec = ct.model(joint.servo)
        ends = sorted(ct.rad_to_ticks(a, joint.sign, joint.offset) for a in joint.range)
        if ends[0] >= ct.POSITION_MIN_TICK and ends[1] <= ct.POSITION_MAX_TICK:
            mode, lo, hi = OperatingMode.POSITION, ends[0], ends[1]
        else:  # more than the single-turn ticks: multi-turn
            mode = OperatingMode.EXTENDED_POSITION
            lo, hi = -ct.EXTENDED_POSITION_LIMIT, ct.EXTENDED_POSITION_LIMIT
        if mode not in spec.operating_modes:
            raise ConfigError(
                f"[[joint]] {index + 1} ({joint.name}): expected a servo with Operating Mode "
                f"{mode.name}, got {spec.name}; choose another servo or range_deg"
            )
        return cls(
            index,
            joint.name,
            joint.id,
            spec,
            joint.sign,
            joint.offset,
            mode,
            lo,
            hi,
            joint.max_velocity,
        )

    def angle(self, ticks: int) -> float:
        """Present Position [ticks] -> joint angle [rad]."""
        return ct.ticks_to_rad(ticks, self.sign, self.offset)

    def ticks(self, angle: float) -> int:
        """Joint angle [rad] -> Goal Position [ticks], within the goal bounds (a goal outside
        them would be refused by the servo with a Data Limit Error, and a Sync Write has no
        reply to tell: the servo would silently keep its old goal)."""
        return min(self.hi_tick, max(self.lo_tick, ct.rad_to_ticks(angle, self.sign, self.offset)))

    @property
    def multi_turn(self) -> bool:
        return self.mode == OperatingMode.EXTENDED_POSITION

    @property
    def label(self) -> str:
        return f"servo {self.id} ({self.name})"


def _joint_values(values: Joints, name: str) -> Joints:
    """Three finite floats, or a ValueError naming ``name`` (the write's one check)."""
    try:
        a, b, c = values
        finite = math.isfinite(a) and math.isfinite(b) and math.isfinite(c)
    except (TypeError, ValueError):
        count = len(values) if hasattr(values, "__len__") else "not"  # type: ignore[arg-type]
        raise ValueError(
            f"{name}: expected 3 joint values (outer, middle, inner), got {count}: {values!r}"
        ) from None
    if not finite:
        raise ValueError(f"{name}: expected finite numbers, got {values!r}")
    return a, b, c


_TICKS_PER_RAD = ct.TICKS_PER_REV / (2.0 * math.pi)
#: A silence this share of the watchdog time or longer and the servos are asked whether it
#: tripped (short of the time itself: the host's clock and the servo's need not agree).
_WATCHDOG_LOOK = 0.8


class _Reading(NamedTuple):
    """One servo's part of the tick's Sync Read (raw units)."""

    position: int  # [ticks], the servo's own count
    velocity: int = 0  # [0.229 rev/min]
    effort: int = 0  # Present Load [0.1 %] or Present Current [its unit]


class DynamixelBackend:
    """Three X-series servos on one bus; implements :class:`controller.backend.Backend`.

    Parameters
    ----------
    cfg : GimbalConfig
        Joints (id, servo, offset, sign, range), ``[dynamixel]`` port and baud rate, on_exit.
    period : float
        Control period [s]; ``tick()`` sleeps to deadlines ``period`` apart on a monotonic clock.
    port, baudrate : optional
        Override ``[dynamixel]`` (the ``--port`` / ``--baud`` options).
    retries : int
        Extra attempts per bus transaction before a fault.
    watchdog_s : float, optional
        Bus Watchdog time [s], in 20 ms units (0.1 s -> 5); 0 leaves it off. Default
        :data:`DEFAULT_WATCHDOG_S`, and never less than 2.5 control periods.
    on_exit : "release" | "hold", optional
        Torque after the run (default: the config's ``[control] on_exit``).
    return_delay_zero : bool
        Set Return Delay Time(9) to 0 (EEPROM; the factory 500 µs costs ~1.5 ms per read).
    fast_read : bool
        Use Fast Sync Read (0x8A) where the firmware has it.
    settle_timeout : float
        How long [s] the exit waits for the joints to stop before releasing torque.
    turns : TurnStore, optional
        Where the multi-turn joints' positions are kept (default: the config's store).
    latency_ms : float, optional
        The USB adapter's latency timer [ms] (default: from sysfs, else 16).
    notify : callable, optional
        Receives one-line notices for the person (e.g. a first connection trusting the turns).
    """

    name = "dynamixel"

    def __init__(
        self,
        cfg: GimbalConfig,
        period: float = 0.01,
        port: str | None = None,
        baudrate: int | None = None,
        *,
        sdk: Sdk = REAL_SDK,
        retries: int = 2,
        watchdog_s: float | None = None,
        on_exit: str | None = None,
        return_delay_zero: bool = False,
        fast_read: bool = True,
        settle_timeout: float = 0.5,
        turns: TurnStore | None = None,
        latency_ms: float | None = None,
        notify: Callable[[str], None] | None = None,
    ) -> None:
        if not (math.isfinite(period) and 0 < period <= 1):
            raise ValueError(f"period: expected 0 < period <= 1 s, got {period!r}")
        exit_mode = on_exit if on_exit is not None else cfg.on_exit
        if exit_mode not in ON_EXIT:
            raise ValueError(f"on_exit: expected one of {', '.join(ON_EXIT)}, got {exit_mode!r}")
        if baudrate is not None and baudrate not in HOST_BAUD_RATES:
            valid = ", ".join(str(b) for b in HOST_BAUD_RATES)
            raise ConfigError(f"--baud: expected one of {valid}, got {baudrate}")
        if watchdog_s is None:
            watchdog_s = DEFAULT_WATCHDOG_S
        units = round(watchdog_s / ct.WATCHDOG_UNIT_S)
        if not 0 <= units <= 127:
            raise ValueError(f"watchdog_s: expected 0 to 2.54 s (20 ms units), got {watchdog_s}")
        if units:
            # The servos hear from the host once a tick: a watchdog shorter than a few periods
            # would trip while the loop sleeps (at 100 Hz the 100 ms default is 10 periods).
            units = min(127, max(units, math.ceil(2.5 * period / ct.WATCHDOG_UNIT_S)))
        self.cfg = cfg
        self.period = float(period)
        self.on_exit = exit_mode
        self.joints = tuple(ServoJoint.from_config(i, j) for i, j in enumerate(cfg.joints))
        self.ids = tuple(j.id for j in self.joints)
        self._labels = {j.id: j.label for j in self.joints}
        self.reads_velocity = "velocity" in cfg.read
        self.reads_effort = "effort" in cfg.read
        self._block = self._block_layout()
        self._block_size = len(self._block)
        self._effort_scale: dict[int, float] = {}  # id -> 1 / full scale, set at connect
        self.bus = Bus(
            port if port is not None else cfg.dynamixel.port,
            baudrate if baudrate is not None else cfg.dynamixel.baudrate,
            sdk=sdk,
            retries=retries,
            latency_ms=latency_ms,
        )
        self.watchdog_units = units
        self._watchdog_s = units * ct.WATCHDOG_UNIT_S
        self.return_delay_zero = return_delay_zero
        self.fast_read = fast_read
        self.settle_timeout = settle_timeout
        self.turn_store = turns if turns is not None else TurnStore.for_config(cfg.source)
        self._notify = notify or (lambda text: None)
        self.firmware: dict[int, int] = {}
        self.eeprom_writes: list[tuple[int, str, int]] = []  # (id, item, value), for reports
        self.notices: list[str] = []
        self._torque = False
        self._holding: set[int] = set()  # servos whose torque is on, as this backend knows
        self._armed = False
        self._voltage: dict[int, float] = {}  # Present Input Voltage at connect [V]
        self._turns: dict[int, int] = {j.id: 0 for j in self.joints}  # ticks added to readings
        self._trusted: dict[int, tuple[int, float]] = {}  # id -> (true ticks, time.monotonic())
        self._max_speed: dict[int, float] = {}  # id -> the fastest plausible speed [ticks/s]
        # id -> (ticks/s, ticks): how far a goal may be from the trusted position, by its age
        self._goal_bound: dict[int, tuple[float, float]] = {}
        self._saved_at = -math.inf
        self._late = 0
        self._t0 = time.monotonic()
        self._now = 0.0
        self._deadline: float | None = None
        self._goal: dict[int, int] = {}
        # prepare_goal's (position, id -> ticks, framed Sync Write), until write_goal takes it
        self._prepared: tuple[Joints, dict[int, int], bytes] | None = None
        self._goal_t = time.monotonic()  # when the last goal was written (or torque came on)
        self._tick_map: tuple[tuple[int, int, float, float, int, int, int], ...] = ()
        self._remap()

    # -- layout ----------------------------------------------------------------------------

    def _block_layout(self) -> tuple[int, ...]:
        """The tick's items, byte by byte, as Indirect Address values: (Present Load/Current),
        (Present Velocity), Present Position. Its last four bytes are the position, so the
        order never changes the parse. No byte more than a plain read of them: a latched
        hardware error shows in every status packet's Alert bit (then it is read by name), and
        a reboot (which is also how torque goes off by itself) puts the map back to its
        defaults, so the block reads all zeros."""
        items = []
        if self.reads_effort:
            items.append(ct.PRESENT_EFFORT)
        if self.reads_velocity or self.reads_effort:
            items.append(_REG["Present_Velocity"])
        items.append(_REG["Present_Position"])
        return tuple(a for reg in items for a in range(reg.address, reg.address + reg.size))

    def _remap(self) -> None:
        """The tick path's per-joint constants (turn offsets folded into the centre tick):
        (id, sign, sign · 2π/4096, offset, centre, lowest goal, highest goal)."""
        self._tick_map = tuple(
            (
                j.id,
                j.sign,
                j.sign * 2.0 * math.pi / ct.TICKS_PER_REV,
                j.offset,
                ct.CENTER_TICK - self._turns[j.id],
                j.lo_tick,
                j.hi_tick,
            )
            for j in self.joints
        )

    # -- lifecycle -------------------------------------------------------------------------

    def __enter__(self) -> Self:
        """Open, ping, check, set up; restore turns; torque stays as found."""
        self.bus.open()
        try:
            self._connect()
        except BaseException:
            self.bus.close()
            raise
        self._t0 = time.monotonic()
        self._now = 0.0
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Stop deliberately; raises only on a clean exit that could not stop cleanly. Signals
        wait while it stops (a second Ctrl-C must not leave torque on); one that came during a
        clean exit is raised after it."""
        held: list[int] = []
        try:
            with self.bus.shielded() as held:
                self._stop(clean=exc is None)
        except GimbalError:
            if exc is None:
                raise
            # Leaving on an error already: that error is the one to report.
        finally:
            self.bus.close()
        if held and exc is None:
            raise KeyboardInterrupt(f"signal {held[0]}")

    def _connect(self) -> None:
        bus = self.bus
        for j in self.joints:
            model, result, _ = bus.ping(j.id)
            if result != COMM_SUCCESS:
                raise CommunicationError(
                    f"{j.label} did not answer a ping on {bus.where} "
                    f"({bus._result_text(result)}); expected a {j.spec.name} with id {j.id} "
                    f"(config {self.cfg.source}); check its power and cable, its id and baud "
                    f"rate: `gimbal doctor --port {bus.port_name}` scans for servos"
                )
            if model != j.spec.model_number:
                found = ct.MODELS_BY_NUMBER.get(model)
                name = found.name if found is not None else "an unknown model"
                raise ConfigError(
                    f"{j.label} on {bus.where}: expected a {j.spec.name} (model number "
                    f"{j.spec.model_number}) as configured in {self.cfg.source} [[joint]] "
                    f"{j.index + 1} servo, got {name} (model number {model}); fix the config's "
                    "servo key or connect the right servo"
                )
            self._status_return_level(j)
            self.firmware[j.id] = bus.read(j.id, j.spec, "Firmware_Version", j.label)[0]
            if self.watchdog_units and self.firmware[j.id] < WATCHDOG_FIRMWARE:
                raise HardwareFaultError(
                    f"{j.label} on {bus.where}: firmware v{self.firmware[j.id]} has no Bus "
                    f"Watchdog (v{WATCHDOG_FIRMWARE} or newer), so it would not stop if this "
                    "host hung; update its firmware with DYNAMIXEL Wizard 2.0"
                )
            units, _ = bus.read(j.id, j.spec, "Present_Input_Voltage", j.label)
            self._voltage[j.id] = units * ct.VOLTAGE_UNIT_V
            if self.reads_effort:
                # Present Load is in 0.1 % of the maximum; Present Current in the units of
                # Current Limit, the servo's own maximum.
                if "Present_Current" in j.spec.registers:
                    limit, _ = bus.read(j.id, j.spec, "Current_Limit", j.label)
                    self._effort_scale[j.id] = 1.0 / max(limit, 1)
                else:
                    self._effort_scale[j.id] = 1e-3
        self.check_hardware_errors()
        for j in self.joints:
            self._setup(j)
        old = [j for j in self.joints if self.firmware[j.id] < FAST_SYNC_READ_FIRMWARE]
        if self.fast_read and old:
            self.fast_read = False
            self._say(
                f"{', '.join(j.label for j in old)}: firmware v{self.firmware[old[0].id]} has no "
                "Fast Sync Read: plain Sync Reads (one reply per servo) instead"
            )
        self._limits()
        self._restore_turns()

    def _say(self, text: str) -> None:
        self.notices.append(text)
        self._notify(text)

    def _status_return_level(self, j: ServoJoint) -> None:
        """Status Return Level(68) must be 2 (a reply to every instruction): below it writes go
        unanswered and at 0 reads too. It is RAM; set it without waiting for a reply."""
        try:
            level = self.bus.read(j.id, j.spec, "Status_Return_Level", j.label, retries=0)[0]
        except CommunicationError:
            if self.bus.dead:
                raise
            level = 0  # pinged, but a read went unanswered
        if level == 2:
            return
        self.bus.write_no_reply(j.id, j.spec, "Status_Return_Level", 2)
        if self.bus.read(j.id, j.spec, "Status_Return_Level", j.label)[0] != 2:
            raise CommunicationError(
                f"{j.label} on {self.bus.where}: Status Return Level is {level} and would not "
                "become 2, so its replies cannot be checked; set it with DYNAMIXEL Wizard 2.0"
            )
        self.eeprom_writes.append((j.id, "Status_Return_Level", 2))

    def _setup(self, j: ServoJoint) -> None:
        """Items that must hold for the map and the checks to be right, written only where they
        differ (EEPROM and the indirect map: torque off first); a tripped watchdog cleared, the
        profile switched off."""
        bus, spec, label = self.bus, j.spec, j.label
        wanted: dict[str, int] = {
            "Operating_Mode": int(j.mode),
            "Homing_Offset": 0,
            "Drive_Mode": 0,
        }
        if j.mode == OperatingMode.POSITION:
            wanted["Min_Position_Limit"] = j.lo_tick
            wanted["Max_Position_Limit"] = j.hi_tick
        if self.return_delay_zero:
            wanted["Return_Delay_Time"] = 0
        changes = {
            item: value
            for item, value in wanted.items()
            if bus.read(j.id, spec, item, label)[0] != value
        }
        shutdown = bus.read(j.id, spec, "Shutdown", label)[0]
        if shutdown & SHUTDOWN_BITS != SHUTDOWN_BITS:
            changes["Shutdown"] = shutdown | SHUTDOWN_BITS
        count = len(self._block)
        base = ct.INDIRECT_ADDRESS_BASE
        mapped, _ = bus.read_bytes(j.id, base, 2 * count, "Indirect Address", label)
        remap = [int.from_bytes(mapped[2 * k : 2 * k + 2], "little") for k in range(count)]
        remap_needed = tuple(remap) != self._block
        torque = bus.read(j.id, spec, "Torque_Enable", label)[0]
        if (changes or remap_needed) and torque:
            bus.write(j.id, spec, "Torque_Enable", 0, label)
            torque = 0
        for item, value in changes.items():
            bus.write(j.id, spec, item, value, label)
            self.eeprom_writes.append((j.id, item, value))
        if remap_needed:
            data = b"".join(a.to_bytes(2, "little") for a in self._block)
            bus.write_bytes(j.id, base, data, "Indirect Address", label)
        self._torque = self._torque or bool(torque)
        if torque:
            self._holding.add(j.id)
        # A tripped watchdog reads -1 and refuses goals until 0 is written.
        if (
            self.firmware[j.id] >= WATCHDOG_FIRMWARE
            and bus.read(j.id, spec, "Bus_Watchdog", label)[0] != 0
        ):
            bus.write(j.id, spec, "Bus_Watchdog", 0, label)
        for item in ("Profile_Velocity", "Profile_Acceleration"):
            # The host plans the motion; a profile left on would smooth (and delay) every goal.
            if bus.read(j.id, spec, item, label)[0] != 0:
                bus.write(j.id, spec, item, 0, label)

    def _limits(self) -> None:
        """The plausibility bounds from each servo's supply: the fastest it can turn, and how
        far a planned goal can be from where it was last seen."""
        from controller.loop import servo_lag  # the loop owns the lag model

        per_rad = ct.TICKS_PER_REV / (2 * math.pi)
        for j in self.joints:
            volts = self._voltage.get(j.id) or j.spec.nominal_voltage_v
            no_load = j.spec.no_load_speed_rad_s * max(volts, 1.0) / j.spec.nominal_voltage_v
            self._max_speed[j.id] = SPEED_MARGIN * no_load * per_rad
            lead = servo_lag(j.spec.name, volts)
            rate = SPEED_MARGIN * j.max_velocity * per_rad  # [ticks/s]
            # (ticks/s, ticks): a goal may be rate · (age of the reading) + reach away.
            self._goal_bound[j.id] = (rate, rate * (self.period + lead) + GOAL_SLACK * per_rad)

    def _restore_turns(self) -> None:
        """Reconcile each multi-turn servo's reading with the saved position (see
        :mod:`controller.dynamixel.turns`); refuse when they disagree."""
        state = self._read_state()
        saved = self.turn_store.load()
        multi = [j for j in self.joints if j.multi_turn]
        for j in multi:
            reading = state[j.id].position
            try:
                self._turns[j.id] = reconcile(saved.get(j.id), reading)
            except TurnsUnknownError as unknown:
                was = math.degrees(j.angle(unknown.saved))
                seen = math.degrees(j.angle(reading))
                raise HardwareFaultError(
                    f"{j.label}: reads {seen:.1f}° but was left at {was:.1f}° (saved in "
                    f"{self.turn_store.path}): it was turned while unpowered, and its turn count "
                    f"is unknown, so nothing moves; turn the ring by hand back to {was:.1f}°, or "
                    f"say where it is: `gimbal turns --set {j.name}=DEG` (its true angle now)"
                ) from None
            if self._turns[j.id]:
                self._say(
                    f"{j.label}: forgot {self._turns[j.id] // ct.TICKS_PER_REV:+d} turn(s) at "
                    f"power-up; restored from {self.turn_store.path}: at "
                    f"{math.degrees(j.angle(reading + self._turns[j.id])):.1f}°"
                )
        if multi and not all(j.id in saved for j in multi):
            where = ", ".join(
                f"{j.name} at {math.degrees(j.angle(state[j.id].position)):.1f}°"
                for j in multi
                if j.id not in saved
            )
            self._say(
                f"no saved turn counts for {where}: trusting the servos' readings; from now on "
                f"they are kept in {self.turn_store.path}"
            )
        self._remap()
        for j in self.joints:
            self._trusted[j.id] = (state[j.id].position + self._turns[j.id], self.bus.requested_at)
        self._save_turns()

    def _save_turns(self, durable: bool = True) -> None:
        """Write the multi-turn joints' last trusted positions (never raises: a full disk must
        not stop a run; the next connect then sees the older file)."""
        ticks = {
            j.id: self._trusted[j.id][0]
            for j in self.joints
            if j.multi_turn and j.id in self._trusted
        }
        self._saved_at = time.monotonic()
        if ticks:
            with contextlib.suppress(OSError):
                self.turn_store.save(ticks, durable)

    # -- the Backend protocol --------------------------------------------------------------

    @property
    def late_ticks(self) -> int:
        """Ticks that began after their deadline."""
        return self._late

    @property
    def supply_voltages(self) -> tuple[float, float, float] | None:
        """Present Input Voltage of each servo as read at connect [V], outer to inner."""
        if len(self._voltage) != len(self.joints):
            return None
        v0, v1, v2 = (self._voltage[j.id] for j in self.joints)
        return (v0, v1, v2)

    @property
    def torque_enabled(self) -> bool:
        """Whether this backend switched (or found) torque on."""
        return self._torque

    @property
    def link_stats(self) -> dict[str, object]:
        """The bus' counters (transactions, retries, timeouts, corrupt, strays, drains, ...),
        the latency timer it sized its timeouts from, and the read mode, for the run's log."""
        return {
            **self.bus.stats.as_dict(),
            "latency_timer_ms": self.bus.latency_ms,
            "latency_timer_from": self.bus.latency_source,
            "fast_sync_read": self.fast_read,
            "turn_offsets_ticks": {str(k): v for k, v in self._turns.items() if v},
        }

    @property
    def turn_offsets(self) -> Mapping[int, int]:
        """Ticks added to each servo's reading: the turns it forgot, restored."""
        return dict(self._turns)

    def enable_torque(self) -> None:
        """Goal Position := Present Position (each write checked), then torque on and the Bus
        Watchdog armed: the servos hold exactly where they are, no jump to a stale goal."""
        state = self._read_state()
        for j in self.joints:
            present = state[j.id].position
            goal = min(j.hi_tick, max(j.lo_tick, present))
            if goal != present:
                raise HardwareFaultError(
                    f"{j.label}: at {math.degrees(self._angle(j, present)):.1f}°, outside its "
                    f"range_deg in {self.cfg.source}; torque stays off: turn the joint by hand "
                    "into its range and run again"
                )
            try:
                self.bus.write(j.id, j.spec, "Goal_Position", goal, j.label)
            except CommunicationError:
                self._check_watchdog(force=True)  # a tripped watchdog refuses goals: say so
                raise
            self._goal[j.id] = goal
        # Armed first, and each servo counted as holding before its torque write: a write that
        # fails half-way (a lost acknowledgement) must still leave the stop path releasing
        # every servo, and none on without its watchdog.
        if self.watchdog_units:
            self._armed = True
            for j in self.joints:
                self.bus.write(j.id, j.spec, "Bus_Watchdog", self.watchdog_units, j.label)
        self._torque = True
        for j in self.joints:
            self._holding.add(j.id)
            self.bus.write(j.id, j.spec, "Torque_Enable", 1, j.label)
        self._deadline = self._goal_t = time.monotonic()
        self.bus.longest_silence = 0.0  # the watchdog runs from here: gaps before do not count

    def disable_torque(self) -> None:
        """Torque off on every servo (each write checked)."""
        for j in self.joints:
            self.bus.write(j.id, j.spec, "Torque_Enable", 0, j.label)
            self._holding.discard(j.id)
        self._torque = False

    def read(self) -> JointState:
        """The tick's Sync Read: positions (and velocity, effort) of the three servos, after
        checking hardware errors, reboots and plausibility."""
        if self._block_size == 4:
            fast = self._read_positions()
            if fast is not None:
                return fast
        state = self._read_state()
        position, velocity, effort = [], [], []
        for (i, sign, k, offset, centre, _, _), j in zip(self._tick_map, self.joints, strict=True):
            r = state[i]
            position.append(k * (r.position - centre) - offset)
            if self.reads_velocity or self.reads_effort:
                velocity.append(sign * ct.velocity_to_rad_s(r.velocity))
            if self.reads_effort:
                effort.append(sign * r.effort * self._effort_scale[j.id])
        if time.monotonic() - self._saved_at >= SAVE_TURNS_S:
            self._save_turns(durable=False)  # on the tick: no fsync (the stop's save has one)
        p = (position[0], position[1], position[2])
        if not velocity:
            # The loop owns time: a reading belongs to the tick it is taken in (as in the sim).
            return JointState(self._now, p)
        e = (effort[0], effort[1], effort[2]) if effort else None
        return JointState(self._now, p, (velocity[0], velocity[1], velocity[2]), effort=e)

    def _read_positions(self) -> JointState | None:
        """:meth:`read` for positions alone, the checks inline (the control tick): the reading
        if every servo's is plausible, not all zeros and no Alert bit is set; else None, and
        :meth:`_read_state` takes over (reads again, names the fault)."""
        positions, alert = self.bus.sync_read(
            self.ids, self._labels, ct.INDIRECT_DATA_BASE, 4, "the tick", fast=self.fast_read
        )
        if alert:
            return None
        now = time.monotonic()
        trusted, turns, speed = self._trusted, self._turns, self._max_speed
        seen = []
        for i, _, k, offset, centre, _, _ in self._tick_map:
            ticks = positions[i]
            last_ticks, last_t = trusted[i]
            true = ticks + turns[i]
            if not ticks:
                return None  # a zero (a reboot?): the careful path decides
            if abs(true - last_ticks) > speed[i] * (now - last_t) + SLACK_TICKS:
                self.bus.stats.implausible += 1
                return None  # refused; the careful path reads again
            seen.append((i, true, k * (ticks - centre) - offset))
        stamp = self.bus.requested_at  # see _read_state
        for i, true, _ in seen:
            trusted[i] = (true, stamp)
        if now - self._saved_at >= SAVE_TURNS_S:
            self._save_turns(durable=False)  # on the tick: no fsync (the stop's save has one)
        # The loop owns time: a reading belongs to the tick it is taken in (as in the sim).
        return JointState(self._now, (seen[0][2], seen[1][2], seen[2][2]))

    def prepare_goal(self, position: Joints) -> None:
        """Get ``position``'s Sync Write ready for :meth:`write_goal` (the loop calls this with
        the goal it will write while the tick's replies are on the wire): the goal's ticks and
        its framed packet depend on nothing a reading brings, so a ``write_goal`` of the same
        tuple then only checks it against the new reading and sends it (~15 us less between
        a reading and its goal, 3 % of a 4 Mbps tick). A goal that is not three finite
        numbers is left for :meth:`write_goal` to refuse."""
        try:
            goal = self._goal_ticks(position)
        except ValueError:
            self._prepared = None
            return
        self._prepared = (position, goal, self.bus.sync_write_packet(*_GOAL_POSITION, goal))

    def _goal_ticks(self, position: Joints) -> dict[int, int]:
        """id -> Goal Position [servo ticks] of ``position`` [rad], within the position limits."""
        a0, a1, a2 = _joint_values(position, "position")
        goal = {}
        for (i, sign, _, offset, centre, lo, hi), a in zip(
            self._tick_map, (a0, a1, a2), strict=True
        ):
            tick = round(centre + sign * (a + offset) * _TICKS_PER_RAD)
            goal[i] = lo if tick < lo else hi if tick > hi else tick
        return goal

    def write_goal(self, position: Joints, velocity: Joints | None = None) -> None:
        """Goal Position of the three servos in one Sync Write. ``velocity`` is not sent: with
        Profile Velocity 0 and the factory feed-forward gains 0 the servo uses none. A goal
        farther from the last trusted position than a planned one can be is refused
        (:class:`UnsafeGoalError`) and nothing is sent. The same ``position`` object as the
        last :meth:`prepare_goal`'s is sent as prepared then."""
        prepared, self._prepared = self._prepared, None
        if prepared is not None and prepared[0] is position:
            _, goal, packet = prepared
        else:
            goal, packet = self._goal_ticks(position), None
        if velocity is not None:
            _joint_values(velocity, "velocity")
        trusted, bound, holding, turns = self._trusted, self._goal_bound, self._holding, self._turns
        now = time.monotonic()
        since_goal = now - self._goal_t
        for i, tick in goal.items():
            if i in holding and i in trusted:  # limp, a goal moves nothing
                # The plan moves on in real time: a late tick (a host hiccup) puts its goal
                # farther ahead, by the time since the last goal or reading, not by more.
                near, seen = trusted[i]
                rate, reach = bound[i]
                allowed = reach + rate * (now - seen if now - seen > since_goal else since_goal)
                true = tick + turns[i]
                if not -allowed <= true - near <= allowed:
                    self._refuse_goal(i, true, near, allowed)
        # The host stalled since the tick's read went out (the loop's work overlaps its
        # replies): tripped servos would refuse this goal without a word (a Sync Write has no
        # reply), and the run would go on against servos that stopped.
        if now - self.bus.last_traffic >= _WATCHDOG_LOOK * self._watchdog_s:
            self._check_watchdog()
        self.bus.sync_write(*_GOAL_POSITION, goal, "Goal Position", packet)
        self._goal = goal
        self._goal_t = now

    def _refuse_goal(self, dxl_id: int, tick: int, near: int, allowed: float) -> None:
        j = next(j for j in self.joints if j.id == dxl_id)
        per_tick = 360.0 / ct.TICKS_PER_REV
        raise UnsafeGoalError(
            f"{j.label}: goal {self._deg(j, tick)}° is {abs(tick - near) * per_tick:.1f}° from "
            f"where it was last read ({self._deg(j, near)}°), more than a planned goal can be "
            f"({allowed * per_tick:.1f}°: the lead and the time since that reading at "
            f"{math.degrees(j.max_velocity):.0f}°/s); nothing was sent. A ring held back (blocked, "
            "or its servo without torque), a stalled host or a plan from a wrong start does "
            "this: free the ring, then run again"
        )

    def _deg(self, j: ServoJoint, true_ticks: int) -> str:
        return f"{math.degrees(j.angle(true_ticks)):.1f}"

    def _angle(self, j: ServoJoint, servo_ticks: int) -> float:
        return j.angle(servo_ticks + self._turns[j.id])

    def tick(self) -> float:
        """Sleep to the next deadline (``period`` after the last); a tick already late is
        counted and starts now, so missed ticks are never caught up in a burst. Then the tick's
        Sync Read goes out: :meth:`read` takes its replies, while the loop does what needs no
        reading (the plan's next sample, the last log row)."""
        now = time.monotonic()
        if self._deadline is None:
            self._deadline = now
        self._deadline += self.period
        if now < self._deadline:
            time.sleep(self._deadline - now)
        else:
            self._late += 1
            self._deadline = now
        # Before this tick sends anything: was the host silent long enough (stalled) for the
        # servos' watchdog to trip? Then they refuse goals, and a Sync Write has no reply to
        # say so. (The read sent next counts as traffic, so this is the moment to ask.)
        self._check_watchdog()
        self._now = time.monotonic() - self._t0
        self.bus.begin_sync_read(
            self.ids, ct.INDIRECT_DATA_BASE, len(self._block), "the tick", fast=self.fast_read
        )
        return self._now

    @contextlib.contextmanager
    def keep_alive(self) -> Iterator[None]:
        """While a command waits for a person with torque on: a heartbeat thread reads the
        servos' state every third of the watchdog time (feeding the watchdog, and checking
        torque and errors); the first fault it saw is raised on exit. A host that stalls even
        so (the heartbeat thread starved) trips the watchdog, and that is named on exit. The
        control clock restarts after the pause: the next tick is not counted late for it."""
        try:
            with self._heartbeat():
                yield
        finally:
            self._deadline = None

    @contextlib.contextmanager
    def _heartbeat(self) -> Iterator[None]:
        if not (self._armed and self._torque):
            yield
            return
        stop = threading.Event()
        seen: list[GimbalError] = []

        def beat() -> None:
            # At once first: the last traffic may be a while ago (the end of a move, a print).
            while True:
                try:
                    self._read_state()
                except GimbalError as err:
                    seen.append(err)
                    return
                if stop.wait(self._watchdog_s / 3):
                    return

        thread = threading.Thread(target=beat, name="dxl-heartbeat", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
        if seen:
            raise seen[0]
        # The heartbeat thread may have been starved of the CPU at any moment of the pause:
        # ask the servos (three reads after a person's pause cost nothing).
        self._check_watchdog(force=True)

    # -- readings and checks ---------------------------------------------------------------

    def _read_state(self, retries: int | None = None) -> dict[int, _Reading]:
        """The tick's block of every servo, checked (hardware errors, torque, plausibility); an
        implausible reading is read again, up to the bus' retries."""
        attempts = 1 + (self.bus.retries if retries is None else retries)
        for attempt in range(attempts):
            blocks, alert = self.bus.sync_read(
                self.ids,
                self._labels,
                ct.INDIRECT_DATA_BASE,
                len(self._block),
                "the tick",
                fast=self.fast_read,
                retries=retries,
                raw=True,
            )
            if alert:
                self.check_hardware_errors()  # raises, naming the servo and the error
            state = {i: self._parse(b) for i, b in blocks.items()}
            self._check(state)
            wrong = self._implausible(state)
            if wrong is None:
                # Stamped with the request's time: the servos sampled after it, however late
                # the reply was taken (a stalled host), so the goal guard never counts a stale
                # reading as fresh.
                stamp = self.bus.requested_at
                for i, r in state.items():
                    self._trusted[i] = (r.position + self._turns[i], stamp)
                return state
            self.bus.stats.implausible += 1
            if attempt == attempts - 1:
                j, speed = wrong
                fastest = self._max_speed[j.id] / SPEED_MARGIN * 360.0 / ct.TICKS_PER_REV
                raise CommunicationError(
                    f"{j.label} on {self.bus.where}: its reading implies {speed:.0f}°/s since "
                    f"the last trusted one, faster than it can turn ({fastest:.0f}°/s); "
                    f"{attempts} readings refused as corrupt; check the cable, then "
                    f"`gimbal doctor --port {self.bus.port_name}`"
                )
        raise AssertionError("unreachable")

    def _parse(self, b: bytes) -> _Reading:
        position = int.from_bytes(b[-4:], "little", signed=True)
        if len(b) == 4:
            return _Reading(position)
        velocity = int.from_bytes(b[-8:-4], "little", signed=True)
        effort = int.from_bytes(b[:2], "little", signed=True) if len(b) == 10 else 0
        return _Reading(position, velocity, effort)

    def _check(self, state: Mapping[int, _Reading]) -> None:
        """A servo that rebooted stops the run, whether it held (torque went off by itself; a
        latched error's Shutdown would have raised the Alert bit and been named before) or was
        limp: a reboot puts the Indirect Address map back to its defaults, so the block reads
        all zeros, which is then confirmed by reading the map (one transaction, only then)."""
        for j in self.joints:
            if state[j.id] == (0, 0, 0) and self._map_lost(j):
                self._rebooted(j)

    def _rebooted(self, j: ServoJoint) -> None:
        if j.id in self._holding:
            raise HardwareFaultError(
                f"{j.label} on {self.bus.port_name}: torque went off by itself: the servo "
                "rebooted (a dip in its supply, a loose cable) and its ring is limp; check "
                "the supply and the cable, then run again (its turns are restored from the "
                "saved state)"
            )
        raise HardwareFaultError(
            f"{j.label} on {self.bus.port_name}: the servo rebooted since connect (a dip "
            "in its supply, a loose cable): its settings and its turn count are gone; "
            "nothing was trusted from it; run again (connecting restores them)"
        )

    def _map_lost(self, j: ServoJoint) -> bool:
        """Whether the servo's first Indirect Address is no longer the tick block's."""
        mapped, _ = self.bus.read_bytes(
            j.id, ct.INDIRECT_ADDRESS_BASE, 2, "Indirect Address", j.label
        )
        return int.from_bytes(mapped, "little") != self._block[0]

    def _check_watchdog(self, force: bool = False) -> None:
        """After a silence longer than the watchdog time (or with ``force``: after a pause, a
        refused goal), ask whether it tripped: then the servos stopped and refuse goals, and
        the run cannot go on."""
        if not self._armed:
            return
        bus = self.bus
        # The gap now, or a longer one between two instructions since the last look: a stall
        # after the tick's Sync Read went out ends with its replies taken as if fresh.
        silence = max(time.monotonic() - bus.last_traffic, bus.longest_silence)
        if silence < _WATCHDOG_LOOK * self._watchdog_s and not force:
            return
        bus.longest_silence = 0.0
        for j in self.joints:
            value, _ = self.bus.read(j.id, j.spec, "Bus_Watchdog", j.label)
            if value == ct.WATCHDOG_TRIPPED:
                when = (
                    f"this host sent nothing for {silence * 1e3:.0f} ms"
                    if silence >= self._watchdog_s
                    else "this host went silent for longer than that"
                )
                raise CommunicationError(
                    f"{j.label}: the Bus Watchdog tripped: {when} (limit "
                    f"{self._watchdog_s * 1e3:.0f} ms), so the servo stopped and refuses goals; "
                    "run again (connecting clears it); if it recurs, lower --rate or find what "
                    "stalls the host"
                )

    def _implausible(self, state: Mapping[int, _Reading]) -> tuple[ServoJoint, float] | None:
        """The first joint whose reading implies more than its fastest speed since the last
        trusted reading, with that speed [°/s]; None when all are plausible."""
        now = time.monotonic()
        for j in self.joints:
            last = self._trusted.get(j.id)
            if last is None:
                continue
            moved = abs(state[j.id].position + self._turns[j.id] - last[0])
            dt = now - last[1]
            if moved > self._max_speed[j.id] * dt + SLACK_TICKS:
                return j, moved * 360.0 / ct.TICKS_PER_REV / max(dt, 1e-6)
        return None

    def check_hardware_errors(self) -> None:
        """Read Hardware Error Status(70) of every servo; raise HardwareFaultError naming the
        first servo with bits set (at connect; the tick's read carries it afterwards)."""
        status, _ = self.bus.sync_read(
            self.ids, self._labels, *_HARDWARE_ERROR, "Hardware Error Status", fast=False
        )
        for j in self.joints:
            bits = status[j.id] & 0xFF
            if bits:
                self._hardware_fault(j, bits)

    def _hardware_fault(self, j: ServoJoint, bits: int) -> None:
        names = ", ".join(ct.decode_hardware_error(bits, j.spec))
        raise HardwareFaultError(
            f"{j.label} on {self.bus.port_name}: hardware error: {names} (Hardware Error Status "
            f"0x{bits:02X}); the servo latched it and its Shutdown bits switch torque off: "
            f"remove the cause (load, supply, heat), then `gimbal reboot {j.id}` clears it"
        )

    # -- stopping --------------------------------------------------------------------------

    def _stop(self, clean: bool) -> None:
        """Hold where the joints are (on an error; a clean exit keeps the last goal), wait
        until they stop, then torque per ``on_exit``; disarm on a clean exit; save the turns.

        Best effort per servo: a silent servo must not keep the others from stopping. The first
        failure is re-raised at the end (the caller drops it when leaving on an error)."""
        bus = self.bus
        if bus.dead or bus._port is None:
            self._save_turns()  # what was last trusted, before the port went
            return
        bus.reset()  # an interrupted transaction must not block the stop
        first: GimbalError | None = None
        quick = 0 if not clean else None  # on a fault, do not spend the retry budget again
        if self._torque:
            try:
                if not clean:
                    self._hold(quick)
                if self.on_exit == "release":
                    self._wait_stopped(quick)
            except GimbalError as err:
                first = first or err
        for j in self.joints:
            try:
                if self._torque and self.on_exit == "release":
                    bus.write(j.id, j.spec, "Torque_Enable", 0, j.label, retries=quick)
                if clean and self._armed:
                    bus.write(j.id, j.spec, "Bus_Watchdog", 0, j.label, retries=quick)
            except GimbalError as err:
                first = first or err
            if bus.dead:
                break
        if self.on_exit == "release":
            self._torque = False
            self._holding.clear()
        self._armed = self._armed and not clean
        self._save_turns()
        if first is not None:
            raise first

    def _hold(self, retries: int | None) -> None:
        """Goal := where each joint is, from a trusted reading; a servo without one keeps its
        last goal (planned, near where it is), never a goal from an untrusted reading."""
        goal: dict[int, int] = {}
        with contextlib.suppress(CommunicationError):
            blocks, _ = self.bus.sync_read(
                self.ids,
                self._labels,
                ct.INDIRECT_DATA_BASE,
                len(self._block),
                "the hold",
                fast=self.fast_read,
                retries=retries,
                raw=True,
            )
            state = {i: self._parse(b) for i, b in blocks.items()}
            now = time.monotonic()
            for j in self.joints:
                r = state[j.id]
                last = self._trusted.get(j.id)
                true = r.position + self._turns[j.id]
                if last is None or r == (0, 0, 0):
                    continue  # never trusted, or maybe rebooted: nothing to hold it to
                if abs(true - last[0]) > self._max_speed[j.id] * (now - last[1]) + SLACK_TICKS:
                    self.bus.stats.implausible += 1
                    continue
                self._trusted[j.id] = (true, self.bus.requested_at)
                goal[j.id] = min(j.hi_tick, max(j.lo_tick, r.position))
        if self.bus.dead:
            raise CommunicationError(f"port {self.bus.port_name} vanished: no hold was sent")
        if goal:
            self.bus.sync_write(*_GOAL_POSITION, goal, "Goal Position (hold)")
            self._goal.update(goal)

    def _wait_stopped(self, retries: int | None) -> None:
        """Wait (up to ``settle_timeout``) until no servo moves by more than a tick per read."""
        deadline = time.monotonic() + self.settle_timeout
        last: dict[int, int] | None = None
        while time.monotonic() < deadline:
            try:
                state = self._read_state(retries)
            except GimbalError:
                return  # a servo is silent or faulty: stopping is all that can be done
            now = {i: r.position for i, r in state.items()}
            if last is not None and all(abs(now[i] - last[i]) <= 1 for i in now):
                return
            last = now
            time.sleep(0.02)
