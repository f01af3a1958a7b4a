"""The Dynamixel bus backend (X series, Protocol 2.0): the only module that imports dynamixel_sdk.

Usage::

    from controller.config import load_config
    from controller.dynamixel import DynamixelBackend

    cfg = load_config("config/gimbal.toml")
    with DynamixelBackend(cfg, period=0.01, port="/dev/ttyUSB0") as bus:   # ping, check, set up
        start = bus.read().position          # [rad], outer to inner; torque still as found
        bus.enable_torque()                  # goal := present position, torque on, watchdog armed
        while ...:
            bus.write_goal(theta)            # one Sync Write of Goal Position
            state = bus.read()               # one (Fast) Sync Read of Present Position
            bus.tick()                       # sleep to the next deadline on a monotonic clock
    # exit: hold where the joints are, then torque per [control] on_exit, close the port

    gimbal run config/tours/basic.toml --backend dynamixel --port /dev/ttyUSB0

Ticks and angles: θ = sign · (ticks − 2048) · 2π/4096 − offset [rad] (``offset_deg`` and ``sign``
of each ``[[joint]]``). A joint whose ``range_deg`` fits inside one turn of ticks (0 ~ 4095) runs
in Position Control Mode with Min/Max Position Limit set to that range, so the servo itself
refuses to leave it; a wider range runs in Extended Position Control Mode (multi-turn, ±256 rev,
position limits unused by the firmware). 4-byte items are two's complement on the wire; the SDK
returns them unsigned and they are reinterpreted here, so multi-turn positions below tick 0 read
right.

What the backend does that bare SDK loops usually do not (issue 5):

- Connect: open the port, ping every id (a missing one names id, port and baud and suggests
  ``gimbal doctor``), check each Model Number against the config, refuse a latched hardware error
  (``gimbal reboot ID``), set Operating Mode and position limits only when they differ (EEPROM:
  torque off first), clear a tripped Bus Watchdog, zero the profile (the host plans the motion).
- No jump at start: torque only after Goal Position = Present Position; the plan starts there.
- The Bus Watchdog (98) is armed with torque (``watchdog_s``, 20 ms units), so the servos stop on
  their own when this host hangs or dies; it is disarmed on a clean exit.
- The SDK's group reads drop each status packet's error byte (and with it the Alert bit), so
  Hardware Error Status (70) is read every ``hw_check_s`` (0.05 s: a fault is seen within 0.1 s);
  its bits are decoded by name.
- A missing or corrupt reply is retried ``retries`` times within the tick; past that, or on a
  hardware error, a one-line ``BusTimeoutError`` / ``CommunicationError`` / ``HardwareFaultError``
  names the servo, the fault and the next step. The port vanishing (USB unplugged:
  ``termios.error`` / ``OSError`` / ``SerialException`` from the SDK) is a ``CommunicationError``.
- Exit: goal = present position (hold), then torque per ``on_exit`` ("release": off once the
  joints have stopped; "hold"), never raising over the error that ended the run.

The SDK surface used is described by the small Protocols below (``PortLike``, ``PacketLike``,
``SyncReadLike``, ``SyncWriteLike``, bundled in :class:`Sdk`), so a fake could stand in; the
tests drive the real SDK over a pty against ``sim.emulator``.
"""

from __future__ import annotations

import contextlib
import math
import termios
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol, Self

import dynamixel_sdk as _sdk

from controller import control_table as ct
from controller.backend import Joints, JointState
from controller.config import ON_EXIT, GimbalConfig, JointConfig
from controller.control_table import ModelSpec, OperatingMode
from controller.errors import (
    BusTimeoutError,
    CommunicationError,
    ConfigError,
    GimbalError,
    HardwareFaultError,
)

# The per-tick registers (address, size), from the control table (the same on every X model).
_GOAL_POSITION = ct.addresses("XL430-W250")["Goal_Position"]
_PRESENT_POSITION = ct.addresses("XL430-W250")["Present_Position"]
#: Bus Watchdog time [s] when none is given: the servos stop 100 ms after the host goes quiet.
DEFAULT_WATCHDOG_S = 0.1
_HARDWARE_ERROR = ct.addresses("XL430-W250")["Hardware_Error_Status"]

COMM_SUCCESS = _sdk.COMM_SUCCESS
COMM_RX_TIMEOUT = _sdk.COMM_RX_TIMEOUT
COMM_RX_CORRUPT = _sdk.COMM_RX_CORRUPT
#: Status packet error byte: bit 7 is the Alert bit (Hardware Error Status is non-zero).
ALERT = 0x80
# Errors the SDK lets through when the port disappears: termios.error (tcflush in clearPort)
# is not an OSError; serial.SerialException is.
_PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, termios.error)
#: Status-packet error numbers (e-Manual, Protocol 2.0 "Status Packet") -> name.
STATUS_ERRORS: Mapping[int, str] = {
    1: "Result Fail",
    2: "Instruction Error",
    3: "CRC Error",
    4: "Data Range Error",
    5: "Data Length Error",
    6: "Data Limit Error",
    7: "Access Error",
}


# --- the SDK surface, as Protocols ----------------------------------------------------------


class PortLike(Protocol):
    """What is used of ``dynamixel_sdk.PortHandler``."""

    is_open: bool

    def openPort(self) -> bool: ...
    def setBaudRate(self, baudrate: int) -> bool: ...
    def closePort(self) -> None: ...


class PacketLike(Protocol):
    """What is used of ``dynamixel_sdk.Protocol2PacketHandler`` (results: ``COMM_*`` codes)."""

    def ping(self, port: PortLike, dxl_id: int) -> tuple[int, int, int]: ...
    def broadcastPing(self, port: PortLike) -> tuple[dict[int, list[int]], int]: ...
    def readTxRx(
        self, port: PortLike, dxl_id: int, address: int, length: int
    ) -> tuple[list[int], int, int]: ...
    def writeTxRx(
        self, port: PortLike, dxl_id: int, address: int, length: int, data: list[int]
    ) -> tuple[int, int]: ...
    def reboot(self, port: PortLike, dxl_id: int) -> tuple[int, int]: ...
    def syncReadTx(
        self,
        port: PortLike,
        start_address: int,
        data_length: int,
        param: list[int],
        param_length: int,
        fast_option: bool,
    ) -> int: ...
    def readRx(self, port: PortLike, dxl_id: int, length: int) -> tuple[list[int], int, int]: ...
    def getTxRxResult(self, result: int) -> str: ...


class SyncReadLike(Protocol):
    """What is used of ``dynamixel_sdk.GroupSyncRead`` (4.1: ``fastSyncRead`` sends 0x8A)."""

    data_dict: dict[int, Any]  # id -> the bytes of its last reply (a list or bytearray)

    def addParam(self, dxl_id: int) -> bool: ...
    def fastSyncRead(self) -> int: ...
    def fastSyncReadTxPacket(self) -> int: ...
    def fastSyncReadRxPacket(self) -> int: ...


class SyncWriteLike(Protocol):
    """What is used of ``dynamixel_sdk.GroupSyncWrite``."""

    def addParam(self, dxl_id: int, data: list[int]) -> bool: ...
    def changeParam(self, dxl_id: int, data: list[int]) -> bool: ...
    def txPacket(self) -> int: ...


@dataclass(frozen=True)
class Sdk:
    """Factories for the SDK objects; :data:`REAL_SDK` is dynamixel-sdk itself."""

    port: Callable[[str], PortLike]
    packet_handler: Callable[[], PacketLike]
    sync_read: Callable[[PortLike, PacketLike, int, int], SyncReadLike]
    sync_write: Callable[[PortLike, PacketLike, int, int], SyncWriteLike]


REAL_SDK = Sdk(
    port=_sdk.PortHandler,
    packet_handler=lambda: _sdk.PacketHandler(2.0),
    sync_read=_sdk.GroupSyncRead,
    sync_write=_sdk.GroupSyncWrite,
)


# --- ticks <-> joint angles -----------------------------------------------------------------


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
        return cls(index, joint.name, joint.id, spec, joint.sign, joint.offset, mode, lo, hi)

    def angle(self, ticks: int) -> float:
        """Present Position [ticks] -> joint angle [rad]."""
        return ct.ticks_to_rad(ticks, self.sign, self.offset)

    def ticks(self, angle: float) -> int:
        """Joint angle [rad] -> Goal Position [ticks], within the goal bounds (a goal outside
        them would be refused by the servo with a Data Limit Error, and a Sync Write has no
        reply to tell: the servo would silently keep its old goal)."""
        return min(self.hi_tick, max(self.lo_tick, ct.rad_to_ticks(angle, self.sign, self.offset)))

    @property
    def label(self) -> str:
        return f"servo {self.id} ({self.name})"


def _to_bytes(value: int, size: int) -> list[int]:
    return list((value & ((1 << (8 * size)) - 1)).to_bytes(size, "little"))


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


def _signed(value: int, size: int) -> int:
    bit = 1 << (8 * size - 1)
    return value - (bit << 1) if value & bit else value


def status_error_text(error: int) -> str:
    """A status packet's error byte by name (``"Data Limit Error"``, ``"Alert"``)."""
    parts = []
    if error & 0x7F:
        parts.append(STATUS_ERRORS.get(error & 0x7F, f"error {error & 0x7F}"))
    if error & ALERT:
        parts.append("Alert (Hardware Error Status is non-zero)")
    return " + ".join(parts) or "no error"


# --- the bus --------------------------------------------------------------------------------


@dataclass
class BusStats:
    """Counters of one connection: transactions, retries, and what failed."""

    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    corrupt: int = 0
    fast_fallbacks: int = 0
    hw_checks: int = 0


class Bus:
    """One serial port at one baud rate, Protocol 2.0, with bounded retries and named errors.

    Every call that reaches the SDK runs inside :meth:`_guard`, so a vanished port is a
    :class:`CommunicationError`, never a traceback. Reads and writes retry ``retries`` times.
    """

    def __init__(self, port: str, baudrate: int, *, sdk: Sdk = REAL_SDK, retries: int = 2) -> None:
        if retries < 0:
            raise ValueError(f"retries: expected >= 0, got {retries}")
        self.port_name = port
        self.baudrate = baudrate
        self.retries = retries
        self.sdk = sdk
        self.stats = BusStats()
        self.dead = False  # the port vanished: nothing more can be sent
        self._port: PortLike | None = None
        self._ph: PacketLike = sdk.packet_handler()
        self._reads: dict[tuple[int, int, tuple[int, ...]], SyncReadLike] = {}
        self._writes: dict[tuple[int, int], tuple[SyncWriteLike, set[int]]] = {}
        # A Sync Read whose instruction has gone out and whose replies are still to be taken:
        # ((address, size, ids), fast), see begin_sync_read.
        self._inflight: tuple[tuple[int, int, tuple[int, ...]], bool] | None = None
        self.last_traffic = time.monotonic()  # when an instruction last went out [s]

    @property
    def where(self) -> str:
        return f"{self.port_name} at {self.baudrate} bps"

    # -- lifecycle -------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port at the baud rate; CommunicationError naming the port if it cannot."""
        port = self.sdk.port(self.port_name)
        try:
            ok = port.openPort() and port.setBaudRate(self.baudrate)
        except _PORT_ERRORS as err:
            raise CommunicationError(
                f"cannot open serial port {self.port_name}: {err}; expected a USB adapter "
                "there (is it plugged in, and is --port right?); `gimbal doctor` lists the "
                "serial ports and checks permissions"
            ) from None
        if not ok:
            raise CommunicationError(
                f"cannot set {self.port_name} to {self.baudrate} bps: the SDK refused that "
                "rate; use one of the servo baud rates (1000000 is the default)"
            )
        self._port = port

    def close(self) -> None:
        """Close the port (never raises: also called while leaving on an error)."""
        port, self._port = self._port, None
        self._inflight = None
        # The group packets hold the port they were made with: a reopened port needs new ones.
        self._reads.clear()
        self._writes.clear()
        self.dead = False
        if port is not None:
            with contextlib.suppress(Exception):
                if port.is_open:
                    port.closePort()

    @contextlib.contextmanager
    def _guard(self, what: str) -> Iterator[PortLike]:
        if self._inflight is not None:
            self._settle()
        port = self._open_port(what)
        try:
            yield port
        except _PORT_ERRORS as err:
            raise self._vanished(what, err) from None
        finally:
            self.last_traffic = time.monotonic()

    def _open_port(self, what: str) -> PortLike:
        if self._port is None or self.dead:
            raise CommunicationError(
                f"{what}: port {self.port_name} is closed (it vanished earlier or was never "
                "opened); reconnect the USB adapter and run again"
            )
        return self._port

    def _vanished(self, what: str, err: BaseException) -> CommunicationError:
        self.dead = True
        return CommunicationError(
            f"port {self.port_name} vanished during {what} ({type(err).__name__}: {err}); "
            "the USB adapter was unplugged or lost power: reconnect it, then "
            f"`gimbal doctor --port {self.port_name}`"
        )

    def _result_text(self, result: int) -> str:
        return self._ph.getTxRxResult(result).replace("[TxRxResult] ", "").rstrip("!")

    def _fail(self, label: str, what: str, result: int, attempts: int) -> CommunicationError:
        """The named error for a transaction that failed ``attempts`` times with ``result``."""
        if result == COMM_RX_TIMEOUT:
            return BusTimeoutError(
                f"{label} on {self.where}: no reply to {what} ({attempts} tries: "
                f"{self._result_text(result)}); check its cable and power, then "
                f"`gimbal doctor --port {self.port_name}`"
            )
        if result == COMM_RX_CORRUPT:
            return CommunicationError(
                f"{label} on {self.where}: corrupt reply to {what} ({attempts} tries: bad CRC "
                "or short packet); check the cable and connectors, try a lower baud rate, then "
                f"`gimbal doctor --port {self.port_name}`"
            )
        return CommunicationError(
            f"{label} on {self.where}: {what} failed ({attempts} tries: "
            f"{self._result_text(result)}); `gimbal doctor --port {self.port_name}`"
        )

    def _count(self, result: int) -> None:
        if result == COMM_RX_TIMEOUT:
            self.stats.timeouts += 1
        elif result == COMM_RX_CORRUPT:
            self.stats.corrupt += 1

    # -- unicast ---------------------------------------------------------------------------

    def ping(self, dxl_id: int, retries: int | None = None) -> tuple[int, int, int]:
        """Ping ``dxl_id``: (model number, COMM result, status error)."""
        result, model, error = COMM_RX_TIMEOUT, 0, 0
        for attempt in range(1 + (self.retries if retries is None else retries)):
            with self._guard(f"ping of servo {dxl_id}") as port:
                model, result, error = self._ph.ping(port, dxl_id)
            self.stats.transactions += 1
            if result == COMM_SUCCESS:
                break
            self._count(result)
            self.stats.retries += attempt > 0
        return model, result, error

    def read(
        self, dxl_id: int, spec: ModelSpec, item: str, label: str = "", retries: int | None = None
    ) -> tuple[int, int]:
        """One control-table item of ``dxl_id``: (value, status error byte)."""
        reg = spec.registers[item]
        label = label or f"servo {dxl_id}"
        n = 1 + (self.retries if retries is None else retries)
        for attempt in range(n):
            with self._guard(f"read of {item} from {label}") as port:
                data, result, error = self._ph.readTxRx(port, dxl_id, reg.address, reg.size)
            self.stats.transactions += 1
            if result == COMM_SUCCESS:
                if error & 0x7F:
                    raise CommunicationError(
                        f"{label} on {self.where}: read of {item}({reg.address}) refused with "
                        f"{status_error_text(error)}; expected the {spec.name} control table: "
                        "check the servo model in the config"
                    )
                value = int.from_bytes(bytes(data[: reg.size]), "little", signed=reg.signed)
                return value, error
            self._count(result)
            self.stats.retries += attempt < n - 1
        raise self._fail(label, f"a read of {item}({reg.address})", result, n)

    def write(
        self,
        dxl_id: int,
        spec: ModelSpec,
        item: str,
        value: int,
        label: str = "",
        retries: int | None = None,
    ) -> int:
        """Write one item and check the status packet; returns its error byte (Alert only)."""
        reg = spec.registers[item]
        label = label or f"servo {dxl_id}"
        n = 1 + (self.retries if retries is None else retries)
        for attempt in range(n):
            with self._guard(f"write of {item} to {label}") as port:
                result, error = self._ph.writeTxRx(
                    port, dxl_id, reg.address, reg.size, _to_bytes(value, reg.size)
                )
            self.stats.transactions += 1
            if result == COMM_SUCCESS:
                if error & 0x7F:
                    raise _refused(label, self.where, item, reg.address, value, error)
                return error
            self._count(result)
            self.stats.retries += attempt < n - 1
        raise self._fail(label, f"a write of {item}({reg.address}) = {value}", result, n)

    def reboot(self, dxl_id: int) -> tuple[int, int]:
        """Send Reboot (0x08) to ``dxl_id``: (COMM result, status error)."""
        with self._guard(f"reboot of servo {dxl_id}") as port:
            return self._ph.reboot(port, dxl_id)

    def broadcast_ping(self) -> dict[int, tuple[int, int]]:
        """Every servo answering at this baud rate: id -> (model number, firmware version)."""
        with self._guard("broadcast ping") as port:
            found, result = self._ph.broadcastPing(port)
        if result not in (COMM_SUCCESS, COMM_RX_TIMEOUT, COMM_RX_CORRUPT):
            raise CommunicationError(
                f"broadcast ping on {self.where} failed: {self._result_text(result)}"
            )
        return {i: (int(v[0]), int(v[1])) for i, v in found.items()}

    # -- group -----------------------------------------------------------------------------

    def sync_read(
        self,
        ids: Sequence[int],
        labels: Mapping[int, str],
        address: int,
        size: int,
        what: str,
        *,
        fast: bool = True,
        retries: int | None = None,
        raw: bool = False,
    ) -> tuple[dict[int, Any], bool]:
        """Read ``size`` bytes at ``address`` from every id in one Sync Read (signed values, or
        with ``raw`` the bytes, for a block of several items).

        Tries a Fast Sync Read first when ``fast``; a failed attempt is retried as a plain Sync
        Read, which tells which servo is missing or corrupt. Returns (values, alert): ``alert``
        is True when a plain read saw the Alert bit of some servo.
        """
        n = 1 + (self.retries if retries is None else retries)
        result, culprit = COMM_RX_TIMEOUT, ids[0]
        use_fast = fast
        sent = False  # the first attempt's instruction went out with begin_sync_read
        if self._inflight is not None:
            sent = self._inflight[1] == fast and self._inflight[0] == (address, size, tuple(ids))
            if sent:
                self._inflight = None
            else:
                self._settle()
        for attempt in range(n):
            if use_fast:
                values, result = self._fast_read(ids, address, size, what, sent, raw)
                if result == COMM_SUCCESS:
                    return values, False
                self.stats.fast_fallbacks += 1
                use_fast = False  # the plain read names the servo that fails
            else:
                values, result, culprit, alert = self._plain_read(
                    ids, address, size, what, sent, raw
                )
                if result == COMM_SUCCESS:
                    return values, alert
            sent = False
            self._count(result)
            self.stats.retries += attempt < n - 1
        raise self._fail(labels.get(culprit, f"servo {culprit}"), f"a Sync Read of {what}",
                         result, n)  # fmt: skip

    def begin_sync_read(
        self, ids: Sequence[int], address: int, size: int, what: str, *, fast: bool = True
    ) -> None:
        """Send a (Fast) Sync Read's instruction and return at once: the servos answer while the
        host works on, and the next :meth:`sync_read` of the same items takes the replies as
        its first attempt. Any other transaction first takes and drops them. A send that fails
        leaves nothing in flight (that read then runs whole, with its retries)."""
        if self._inflight is not None:
            self._settle()
        port = self._open_port(f"a Sync Read of {what}")
        try:
            if fast:
                result = self._group(ids, address, size).fastSyncReadTxPacket()
            else:
                result = self._ph.syncReadTx(port, address, size, list(ids), len(ids), False)
        except _PORT_ERRORS as err:
            raise self._vanished(f"a Sync Read of {what}", err) from None
        finally:
            self.last_traffic = time.monotonic()
        if result == COMM_SUCCESS:
            self._inflight = ((address, size, tuple(ids)), fast)

    def _settle(self) -> None:
        """Take and drop the replies of a read in flight, so the next instruction does not
        meet them on the bus (or the SDK's port still marked busy)."""
        inflight, self._inflight = self._inflight, None
        if inflight is None or self._port is None or self.dead:
            return
        (address, size, ids), fast = inflight
        try:
            if fast:
                self._group(ids, address, size).fastSyncReadRxPacket()
            else:
                for i in ids:
                    self._ph.readRx(self._port, i, size)
        except _PORT_ERRORS as err:
            raise self._vanished("the replies of a Sync Read", err) from None
        except IndexError:
            pass  # a stray packet, see _fast_read: dropped either way

    def _group(self, ids: Sequence[int], address: int, size: int) -> SyncReadLike:
        key = (address, size, tuple(ids))
        group = self._reads.get(key)
        if group is None:
            assert self._port is not None or self.dead
            group = self.sdk.sync_read(self._port, self._ph, address, size)  # type: ignore[arg-type]
            for i in ids:
                group.addParam(i)
            self._reads[key] = group
        return group

    def _fast_read(
        self,
        ids: Sequence[int],
        address: int,
        size: int,
        what: str,
        sent: bool = False,
        raw: bool = False,
    ) -> tuple[dict[int, Any], int]:
        """A Fast Sync Read (0x8A) through GroupSyncRead; ``sent``: take the replies of the
        instruction begin_sync_read sent."""
        group = self._reads.get((address, size, tuple(ids))) or self._group(ids, address, size)
        # What _guard does, inline: this is the control tick's read (a generator-based context
        # manager costs more than the rest of the wrapper).
        self._open_port("a Fast Sync Read")
        try:
            result = group.fastSyncReadRxPacket() if sent else group.fastSyncRead()
        except _PORT_ERRORS as err:
            raise self._vanished(f"a Fast Sync Read of {what}", err) from None
        except IndexError:
            # dynamixel-sdk 4.1 indexes the reply's parameters before it checks that the packet
            # is a Fast Sync Read's: a stray status packet of one servo (a reply come after its
            # timeout) raises here. For this read it is a corrupt reply: retried, or plain.
            result = COMM_RX_CORRUPT
        finally:
            self.last_traffic = time.monotonic()
        self.stats.transactions += 1
        if result != COMM_SUCCESS:
            return {}, result
        # The replies' bytes as the SDK stored them (getData would check again what the result
        # already says, at 4 calls per value): little-endian, signed like every X-series item
        # read in a group here.
        data = group.data_dict
        if raw:
            return {i: bytes(data[i]) for i in ids}, result
        return {i: int.from_bytes(data[i], "little", signed=True) for i in ids}, result

    def _plain_read(
        self,
        ids: Sequence[int],
        address: int,
        size: int,
        what: str,
        sent: bool = False,
        raw: bool = False,
    ) -> tuple[dict[int, Any], int, int, bool]:
        """Sync Read (0x82) through the packet handler, so each status packet's error byte (and
        the Alert bit GroupSyncRead drops) is seen; stops at the first servo that fails.
        ``sent``: take the replies of the instruction begin_sync_read sent."""
        values: dict[int, int] = {}
        alert = False
        with self._guard(f"a Sync Read of {what}") as port:
            self.stats.transactions += 1
            result = (
                COMM_SUCCESS
                if sent
                else self._ph.syncReadTx(port, address, size, list(ids), len(ids), False)
            )
            if result != COMM_SUCCESS:
                return values, result, ids[0], alert
            for i in ids:
                data, result, error = self._ph.readRx(port, i, size)
                if result != COMM_SUCCESS:
                    return values, result, i, alert
                alert |= bool(error & ALERT)
                block = bytes(data[:size])
                values[i] = block if raw else int.from_bytes(block, "little", signed=True)
        return values, result, ids[-1], alert

    def sync_write(self, address: int, size: int, values: Mapping[int, int], what: str) -> None:
        """One Sync Write (no reply) of ``size`` bytes at ``address``: id -> value."""
        key = (address, size)
        entry = self._writes.get(key)
        if entry is None:
            entry = (self.sdk.sync_write(self._port, self._ph, address, size), set())  # type: ignore[arg-type]
            self._writes[key] = entry
        group, known = entry
        for i, v in values.items():
            data = _to_bytes(v, size)
            if i in known:
                group.changeParam(i, data)
            else:
                group.addParam(i, data)
                known.add(i)
        if self._inflight is not None:
            self._settle()
        self._open_port(f"a Sync Write of {what}")
        try:  # _guard inline: this is the control tick's write
            result = group.txPacket()
        except _PORT_ERRORS as err:
            raise self._vanished(f"a Sync Write of {what}", err) from None
        finally:
            self.last_traffic = time.monotonic()
        self.stats.transactions += 1
        if result != COMM_SUCCESS:
            raise CommunicationError(
                f"Sync Write of {what} on {self.where} failed: {self._result_text(result)}; "
                f"`gimbal doctor --port {self.port_name}`"
            )


def _refused(
    label: str, where: str, item: str, address: int, value: int, error: int
) -> GimbalError:
    text = status_error_text(error)
    code = error & 0x7F
    if item == "Torque_Enable" and code == 1:
        return HardwareFaultError(
            f"{label} on {where}: torque on refused ({text}): a hardware error is latched; "
            f"read it with `gimbal doctor`, remove the cause, then `gimbal reboot ID`"
        )
    hint = {
        6: "the value is outside the servo's limits (Min/Max Position Limit in position mode)",
        7: "EEPROM items are locked while torque is on, and read-only items cannot be written",
        4: "the value is outside the item's range",
    }.get(code, "see the e-Manual for the item")
    return CommunicationError(
        f"{label} on {where}: write of {item}({address}) = {value} refused with {text}: {hint}"
    )


# --- the backend ----------------------------------------------------------------------------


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
        Extra attempts per bus transaction before a fault (each missing reply costs the SDK's
        timeout, about 34 ms with its 16 ms latency-timer assumption).
    watchdog_s : float, optional
        Bus Watchdog time [s], in 20 ms units (0.1 s -> 5); 0 leaves it off. Default
        :data:`DEFAULT_WATCHDOG_S`, and never less than 2.5 control periods.
    hw_check_s : float
        Interval [s] of the Hardware Error Status read (seen within twice this).
    on_exit : "release" | "hold", optional
        Torque after the run (default: the config's ``[control] on_exit``).
    return_delay_zero : bool
        Set Return Delay Time(9) to 0 (EEPROM; the factory 500 µs costs ~1.5 ms per read).
    fast_read : bool
        Use Fast Sync Read (0x8A) when the firmware answers it.
    settle_timeout : float
        How long [s] the exit waits for the joints to stop before releasing torque.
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
        hw_check_s: float = 0.05,
        on_exit: str | None = None,
        return_delay_zero: bool = False,
        fast_read: bool = True,
        settle_timeout: float = 0.5,
    ) -> None:
        if not (math.isfinite(period) and 0 < period <= 1):
            raise ValueError(f"period: expected 0 < period <= 1 s, got {period!r}")
        exit_mode = on_exit if on_exit is not None else cfg.on_exit
        if exit_mode not in ON_EXIT:
            raise ValueError(f"on_exit: expected one of {', '.join(ON_EXIT)}, got {exit_mode!r}")
        if baudrate is not None and baudrate not in ct.BAUD_RATES.values():
            valid = ", ".join(str(b) for b in sorted(ct.BAUD_RATES.values()))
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
        # The tick's read: Present Position alone, or the block from Present Velocity(128) or
        # Present Current/Load(126) up to it (one Sync Read of consecutive items).
        self.reads_velocity = "velocity" in cfg.read
        self.reads_effort = "effort" in cfg.read
        first = 126 if self.reads_effort else 128 if self.reads_velocity else _PRESENT_POSITION[0]
        self._block = (first, _PRESENT_POSITION[0] + _PRESENT_POSITION[1] - first)
        self._effort_scale: dict[int, float] = {}  # id -> 1 / full scale, set at connect
        # Per joint on the tick: (id, sign, offset, lowest, highest goal) for goals and
        # (id, sign · 2π/4096, offset) for Present Position -> angle.
        self._to_ticks = tuple((j.id, j.sign, j.offset, j.lo_tick, j.hi_tick) for j in self.joints)
        self._to_angle = tuple(
            (j.id, j.sign * 2.0 * math.pi / ct.TICKS_PER_REV, j.offset) for j in self.joints
        )
        self.bus = Bus(
            port if port is not None else cfg.dynamixel.port,
            baudrate if baudrate is not None else cfg.dynamixel.baudrate,
            sdk=sdk,
            retries=retries,
        )
        self.watchdog_units = units
        self._watchdog_s = units * ct.WATCHDOG_UNIT_S
        self.hw_check_s = hw_check_s
        self.return_delay_zero = return_delay_zero
        self.fast_read = fast_read
        self.settle_timeout = settle_timeout
        self.firmware: dict[int, int] = {}
        self.eeprom_writes: list[tuple[int, str, int]] = []  # (id, item, value), for reports
        self._torque = False
        self._armed = False
        self._voltage: dict[int, float] = {}  # Present Input Voltage at connect [V]
        self._late = 0
        self._t0 = time.monotonic()
        self._now = 0.0
        self._deadline: float | None = None
        self._last_hw_check = -math.inf
        self._goal: dict[int, int] = {}

    # -- lifecycle -------------------------------------------------------------------------

    def __enter__(self) -> Self:
        """Open, ping, check models, set up EEPROM/RAM items; torque stays as found."""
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
        """Stop deliberately; raises only on a clean exit that could not stop cleanly."""
        try:
            self._stop(clean=exc is None)
        except GimbalError:
            if exc is None:
                raise
            # Leaving on an error already: that error is the one to report.
        finally:
            self.bus.close()

    def _connect(self) -> None:
        bus = self.bus
        for j in self.joints:
            model, result, _ = bus.ping(j.id)
            if result != COMM_SUCCESS:
                raise CommunicationError(
                    f"{j.label} did not answer a ping on {bus.port_name} at {bus.baudrate} bps "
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
            self.firmware[j.id] = bus.read(j.id, j.spec, "Firmware_Version", j.label)[0]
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
        self.check_hardware_errors(force=True)
        for j in self.joints:
            self._setup(j)
        if self.fast_read:
            # Fast Sync Read needs recent firmware; if it fails here but the plain read works,
            # use the plain one for the whole connection.
            _, result = bus._fast_read(self.ids, *_PRESENT_POSITION, "Present Position")
            if result != COMM_SUCCESS:
                bus.sync_read(
                    self.ids, self._labels, *_PRESENT_POSITION, "Present Position", fast=False
                )
                self.fast_read = False

    def _setup(self, j: ServoJoint) -> None:
        """Operating Mode, position limits and Return Delay Time (EEPROM: torque off first, and
        only for items that differ), a tripped watchdog cleared, the profile switched off."""
        bus, spec, label = self.bus, j.spec, j.label
        wanted: dict[str, int] = {"Operating_Mode": int(j.mode)}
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
        torque = bus.read(j.id, spec, "Torque_Enable", label)[0]
        if changes and torque:
            bus.write(j.id, spec, "Torque_Enable", 0, label)
            torque = 0
        for item, value in changes.items():
            bus.write(j.id, spec, item, value, label)
            self.eeprom_writes.append((j.id, item, value))
        self._torque = self._torque or bool(torque)
        # A tripped watchdog reads -1 and refuses goals until 0 is written.
        if bus.read(j.id, spec, "Bus_Watchdog", label)[0] != 0:
            bus.write(j.id, spec, "Bus_Watchdog", 0, label)
        for item in ("Profile_Velocity", "Profile_Acceleration"):
            # The host plans the motion; a profile left on would smooth (and delay) every goal.
            if bus.read(j.id, spec, item, label)[0] != 0:
                bus.write(j.id, spec, item, 0, label)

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

    def enable_torque(self) -> None:
        """Goal Position := Present Position (each write checked), then torque on and the Bus
        Watchdog armed: the servos hold exactly where they are, no jump to a stale goal."""
        present = self._present()
        for j in self.joints:
            goal = min(j.hi_tick, max(j.lo_tick, present[j.id]))
            if goal != present[j.id]:
                raise HardwareFaultError(
                    f"{j.label}: at {math.degrees(j.angle(present[j.id])):.1f}°, outside its "
                    f"range_deg in {self.cfg.source}; torque stays off: turn the joint by hand "
                    "into its range and run again"
                )
            self.bus.write(j.id, j.spec, "Goal_Position", goal, j.label)
            self._goal[j.id] = goal
        for j in self.joints:
            self.bus.write(j.id, j.spec, "Torque_Enable", 1, j.label)
        self._torque = True
        if self.watchdog_units:
            for j in self.joints:
                self.bus.write(j.id, j.spec, "Bus_Watchdog", self.watchdog_units, j.label)
            self._armed = True
        self._deadline = time.monotonic()

    def disable_torque(self) -> None:
        """Torque off on every servo (each write checked)."""
        for j in self.joints:
            self.bus.write(j.id, j.spec, "Torque_Enable", 0, j.label)
        self._torque = False

    def read(self) -> JointState:
        """Present Position of the three servos (one Sync Read), checking Hardware Error Status
        every ``hw_check_s`` and the Bus Watchdog after a silence."""
        if self._armed:
            self._check_watchdog()
        if self._block[1] != 4:
            return self._read_block()
        present = self._present()
        if time.monotonic() - self._last_hw_check >= self.hw_check_s:
            self.check_hardware_errors()
        (i0, k0, o0), (i1, k1, o1), (i2, k2, o2) = self._to_angle
        c = ct.CENTER_TICK
        # ct.ticks_to_rad inline (θ = sign · (ticks − 2048) · 2π/4096 − offset; sign = ±1 makes
        # the regrouping exact): three function calls less on the tick.
        p = (k0 * (present[i0] - c) - o0, k1 * (present[i1] - c) - o1, k2 * (present[i2] - c) - o2)
        # The loop owns time: a reading belongs to the tick it is taken in (as in the sim).
        return JointState(self._now, p)

    def _read_block(self) -> JointState:
        """read() with Present Velocity (and Present Current/Load) in the same Sync Read."""
        blocks, alert = self.bus.sync_read(
            self.ids, self._labels, *self._block, "Present Position", fast=self.fast_read,
            raw=True,
        )  # fmt: skip
        if alert or time.monotonic() - self._last_hw_check >= self.hw_check_s:
            self.check_hardware_errors(force=alert)
        at = self._block[1] - 4  # Present Position is the block's last 4 bytes
        position, velocity, effort = [], [], []
        for j in self.joints:
            b = blocks[j.id]
            position.append(j.angle(int.from_bytes(b[at:], "little", signed=True)))
            units = int.from_bytes(b[at - 4 : at], "little", signed=True)
            velocity.append(j.sign * ct.velocity_to_rad_s(units))
            if self.reads_effort:
                load = int.from_bytes(b[:2], "little", signed=True)
                effort.append(j.sign * load * self._effort_scale[j.id])
        p0, p1, p2 = position
        v0, v1, v2 = velocity
        e = (effort[0], effort[1], effort[2]) if effort else None
        return JointState(self._now, (p0, p1, p2), (v0, v1, v2), effort=e)

    def write_goal(self, position: Joints, velocity: Joints | None = None) -> None:
        """Goal Position of the three servos in one Sync Write. ``velocity`` is not sent: with
        Profile Velocity 0 and the factory feed-forward gains 0 the servo uses none."""
        a0, a1, a2 = _joint_values(position, "position")
        if velocity is not None:
            _joint_values(velocity, "velocity")
        goal = {}
        c, scale = ct.CENTER_TICK, ct.TICKS_PER_REV / (2.0 * math.pi)
        for (i, sign, offset, lo, hi), a in zip(self._to_ticks, (a0, a1, a2), strict=True):
            # ServoJoint.ticks inline (ct.rad_to_ticks, clamped to the goal bounds).
            tick = round(c + sign * (a + offset) * scale)
            goal[i] = lo if tick < lo else hi if tick > hi else tick
        self.bus.sync_write(*_GOAL_POSITION, goal, "Goal Position")
        self._goal = goal

    def tick(self) -> float:
        """Sleep to the next deadline (``period`` after the last); a tick already late is
        counted and starts now, so missed ticks are never caught up in a burst."""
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
        # The tick's reading starts at its deadline; read() takes the replies. Meanwhile the
        # loop does what needs no reading (the plan's next sample, the last log row).
        self.bus.begin_sync_read(self.ids, *self._block, "Present Position", fast=self.fast_read)
        return self._now

    # -- checks ----------------------------------------------------------------------------

    def _present(self, retries: int | None = None) -> dict[int, int]:
        values, alert = self.bus.sync_read(
            self.ids, self._labels, *_PRESENT_POSITION, "Present Position", fast=self.fast_read,
            retries=retries,
        )  # fmt: skip
        if alert:
            self.check_hardware_errors(force=True)
        return values

    def check_hardware_errors(self, force: bool = False) -> None:
        """Read Hardware Error Status(70) of every servo (at most every ``hw_check_s`` unless
        ``force``); raise HardwareFaultError naming the first servo with bits set."""
        now = time.monotonic()
        if not force and now - self._last_hw_check < self.hw_check_s:
            return
        self._last_hw_check = now
        self.bus.stats.hw_checks += 1
        status, _ = self.bus.sync_read(
            self.ids, self._labels, *_HARDWARE_ERROR, "Hardware Error Status", fast=self.fast_read
        )
        for j in self.joints:
            bits = status[j.id] & 0xFF
            if bits:
                names = ", ".join(ct.decode_hardware_error(bits, j.spec))
                raise HardwareFaultError(
                    f"{j.label} on {self.bus.port_name}: hardware error: {names} (Hardware "
                    f"Error Status 0x{bits:02X}); the servo latched it and its Shutdown bits "
                    f"switch torque off: remove the cause (load, supply, heat), then "
                    f"`gimbal reboot {j.id}` clears it"
                )

    def _check_watchdog(self) -> None:
        """After a silence longer than the watchdog time, ask whether it tripped: then the
        servos stopped and refuse goals, and the run cannot go on."""
        if not self._armed:
            return
        silence = time.monotonic() - self.bus.last_traffic
        if silence < 0.8 * self._watchdog_s:
            return
        for j in self.joints:
            value, _ = self.bus.read(j.id, j.spec, "Bus_Watchdog", j.label)
            if value == ct.WATCHDOG_TRIPPED:
                raise CommunicationError(
                    f"{j.label}: the Bus Watchdog tripped: this host sent nothing for "
                    f"{silence * 1e3:.0f} ms (limit {self.watchdog_units * 20} ms), so the servo "
                    "stopped and refuses goals; run again (connecting clears it); if it recurs, "
                    "lower --rate or find what stalls the host"
                )

    # -- stopping --------------------------------------------------------------------------

    def _stop(self, clean: bool) -> None:
        """Hold where the joints are (on an error; a clean exit keeps the last goal), wait
        until they stop, then torque per ``on_exit``; disarm on a clean exit.

        Best effort per servo: a silent servo must not keep the others from stopping. The first
        failure is re-raised at the end (the caller drops it when leaving on an error)."""
        bus = self.bus
        if bus.dead or bus._port is None:
            return
        first: GimbalError | None = None
        quick = 0 if not clean else None  # on a fault, do not spend the retry budget again
        if self._torque:
            try:
                # After a fault or Ctrl-C the goal becomes where the joints are; after a normal
                # end the last goal was planned (the tour's end, at rest): let it be reached.
                held = self._present(quick) if clean else self._hold(quick)
                if self.on_exit == "release":
                    self._wait_stopped(held, quick)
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
        self._armed = self._armed and not clean
        if first is not None:
            raise first

    def _hold(self, retries: int | None) -> dict[int, int]:
        """Goal := present position; per servo if the group read fails."""
        try:
            present = self._present(retries)
        except CommunicationError:
            if self.bus.dead:
                raise
            present = {}
            for j in self.joints:
                with contextlib.suppress(CommunicationError):
                    present[j.id] = self.bus.read(j.id, j.spec, "Present_Position", j.label, 0)[0]
            if not present:
                raise
        goal = {
            j.id: min(j.hi_tick, max(j.lo_tick, present[j.id]))
            for j in self.joints
            if j.id in present
        }
        self.bus.sync_write(*_GOAL_POSITION, goal, "Goal Position (hold)")
        self._goal.update(goal)
        return present

    def _wait_stopped(self, last: dict[int, int], retries: int | None) -> None:
        """Wait (up to ``settle_timeout``) until no servo moves by more than a tick per read."""
        deadline = time.monotonic() + self.settle_timeout
        ids = [i for i in self.ids if i in last]
        if len(ids) != len(self.ids):
            return  # a servo is silent: stopping is all that can be done
        while time.monotonic() < deadline:
            time.sleep(0.02)
            now = self._present(retries)
            if all(abs(now[i] - last[i]) <= 1 for i in ids):
                return
            last = now


# --- tools for `gimbal doctor` / `gimbal reboot` -------------------------------------------


@dataclass(frozen=True)
class ServoInfo:
    """One servo found on the bus."""

    id: int
    baudrate: int
    model_number: int
    model: str | None  # None when the model number is not one of control_table.MODELS
    firmware: int
    voltage: float | None  # [V]
    temperature: int | None  # [°C]
    hardware_error: int | None  # Hardware Error Status bits
    hardware_error_names: tuple[str, ...] = ()


def scan(port: str, baudrates: Sequence[int], *, sdk: Sdk = REAL_SDK) -> list[ServoInfo]:
    """Broadcast-ping ``port`` at each baud rate; read voltage, temperature and hardware error
    status of every servo of a known model. CommunicationError if the port cannot be opened."""
    found: list[ServoInfo] = []
    for baud in baudrates:
        bus = Bus(port, baud, sdk=sdk, retries=1)
        bus.open()
        try:
            for dxl_id, (number, fw) in sorted(bus.broadcast_ping().items()):
                spec = ct.MODELS_BY_NUMBER.get(number)
                volt = temp = hw = None
                names: tuple[str, ...] = ()
                if spec is not None:
                    with contextlib.suppress(CommunicationError):
                        volt = bus.read(dxl_id, spec, "Present_Input_Voltage")[0] * 0.1
                        temp = bus.read(dxl_id, spec, "Present_Temperature")[0]
                        hw = bus.read(dxl_id, spec, "Hardware_Error_Status")[0]
                        names = ct.decode_hardware_error(hw, spec)
                found.append(ServoInfo(dxl_id, baud, number, spec.name if spec else None, fw,
                                       volt, temp, hw, names))  # fmt: skip
        finally:
            bus.close()
    return found


def reboot(port: str, baudrate: int, dxl_id: int, *, sdk: Sdk = REAL_SDK,
           timeout: float = 2.0) -> ServoInfo:  # fmt: skip
    """Reboot servo ``dxl_id`` (clears a latched hardware error; torque comes up off) and wait
    until it answers a ping again; returns what it reports afterwards."""
    bus = Bus(port, baudrate, sdk=sdk, retries=1)
    bus.open()
    try:
        model, result, _ = bus.ping(dxl_id)
        if result != COMM_SUCCESS:
            raise BusTimeoutError(
                f"servo {dxl_id} did not answer a ping on {bus.where} "
                f"({bus._result_text(result)}); `gimbal doctor --port {port}` scans for servos"
            )
        result, error = bus.reboot(dxl_id)
        if result != COMM_SUCCESS or error & 0x7F:
            why = bus._result_text(result) if result != COMM_SUCCESS else status_error_text(error)
            raise CommunicationError(
                f"servo {dxl_id} on {bus.where}: reboot failed ({why}); power-cycle it"
            )
        deadline = time.monotonic() + timeout
        while True:
            time.sleep(0.05)  # the servo is silent while it boots (about half a second on X)
            model, result, _ = bus.ping(dxl_id, retries=0)
            if result == COMM_SUCCESS:
                break
            if time.monotonic() > deadline:
                raise BusTimeoutError(
                    f"servo {dxl_id} on {bus.where} did not answer within {timeout} s after the "
                    "reboot; power-cycle it"
                )
        spec = ct.MODELS_BY_NUMBER.get(model)
        hw = None
        names: tuple[str, ...] = ()
        if spec is not None:
            hw = bus.read(dxl_id, spec, "Hardware_Error_Status")[0]
            names = ct.decode_hardware_error(hw, spec)
        fw = bus.read(dxl_id, spec, "Firmware_Version")[0] if spec else 0
        return ServoInfo(dxl_id, baudrate, model, spec.name if spec else None, fw, None, None,
                         hw, names)  # fmt: skip
    finally:
        bus.close()
