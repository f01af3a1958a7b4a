"""One Dynamixel Protocol 2.0 bus: the only module that imports dynamixel_sdk.

Usage::

    from controller.dynamixel.bus import Bus
    from controller.dynamixel import control_table as ct

    bus = Bus("/dev/ttyUSB0", 1_000_000)
    bus.open()                                   # also: SIGINT/SIGTERM wait for a transaction
    model, result, error = bus.ping(1)
    value, error = bus.read(1, ct.model("XL430-W250"), "Present_Position")
    values, alert = bus.sync_read((1, 2, 3), {}, 132, 4, "Present Position")
    bus.sync_write(116, 4, {1: 2048, 2: 2048, 3: 2048}, "Goal Position")
    bus.close()

Nothing from the wire is trusted. The SDK's read helpers check only a reply's id, so a reply that
comes late (an adapter's latency timer, a USB hub, a VM) would be taken as the answer to the next
instruction: a Hardware Error Status byte read as Present Position, a write's acknowledgement as a
position. Here the SDK only moves bytes and whole packets (``writePort`` of an instruction packet
the bus frames itself, ``rxPacket``, which checks header and CRC); the bus matches each reply:

- a reply counts only if it is a status packet (instruction 0x55) from the id expected next (0xFE
  and then each slot's id in request order for a Fast Sync Read) with exactly the length the
  request implies (a refusal from the right id, error byte set and no data, counts too);
- anything else is a stray: dropped, counted (``BusStats.strays``), and waited past;
- after any failed attempt the line is drained: read until it has been quiet for one packet
  timeout, then flushed, so the next instruction does not meet the last one's late replies;
- the packet timeout comes from the adapter's latency timer where Linux shows it (sysfs), else
  from the SDK's assumption of 16 ms: 2 × latency + the packet's bytes on the wire + 2 ms.

Signals never cut a transaction in half. The SDK marks its port busy in ``txPacket`` and clears
the mark at the end of ``rxPacket``, so a KeyboardInterrupt in between used to leave every later
instruction unsent (no hold, no torque off); the bus now frames and writes its instructions
itself, and still never leaves one half done: while the port is open, SIGINT and SIGTERM that
arrive during a transaction are held until it ends, then raised as KeyboardInterrupt, and the
stop path holds them for its whole sequence (:meth:`Bus.shielded`).

The SDK surface used is described by the small Protocols below (``PortLike``, ``PacketLike``,
bundled in :class:`Sdk`), so a fake could stand in; the tests drive the real SDK over a pty.
"""

from __future__ import annotations

import contextlib
import signal
import termios
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import dynamixel_sdk as _sdk

from controller.dynamixel.control_table import ModelSpec
from controller.dynamixel.packet import frame
from controller.dynamixel.serial_port import latency_timer
from controller.errors import BusTimeoutError, CommunicationError, GimbalError, HardwareFaultError

__all__ = [
    "ALERT",
    "COMM_RX_CORRUPT",
    "COMM_RX_TIMEOUT",
    "COMM_SUCCESS",
    "REAL_SDK",
    "Bus",
    "BusStats",
    "Sdk",
    "status_error_text",
]

COMM_SUCCESS = _sdk.COMM_SUCCESS
COMM_RX_TIMEOUT = _sdk.COMM_RX_TIMEOUT
COMM_RX_CORRUPT = _sdk.COMM_RX_CORRUPT
COMM_TX_FAIL = _sdk.COMM_TX_FAIL
#: Status packet error byte: bit 7 is the Alert bit (Hardware Error Status is non-zero).
ALERT = 0x80
#: The latency timer assumed where the system does not show it [ms] (the SDK's, Linux's default).
DEFAULT_LATENCY_MS = 16.0
#: What a reply may take beyond the adapter's latency: Return Delay Time (0.5 ms factory) and the
#: servo's own processing [ms]; the SDK allows 2 ms.
REPLY_MARGIN_MS = 2.0

# Protocol 2.0 packet layout (e-Manual, "Protocol 2.0"): FF FF FD 00 ID LEN_L LEN_H INST ...
_ID, _LEN_L, _LEN_H, _INST, _ERR, _PARAM = 4, 5, 6, 7, 8, 8
_STATUS = 0x55
_BROADCAST = 0xFE
_PING, _READ, _WRITE, _REBOOT = 0x01, 0x02, 0x03, 0x08
_SYNC_READ, _SYNC_WRITE, _FAST_SYNC_READ = 0x82, 0x83, 0x8A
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
    def clearPort(self) -> None: ...
    def readPort(self, length: int) -> bytes: ...
    def writePort(self, packet: bytes) -> int: ...
    def getBytesAvailable(self) -> int: ...
    def setPacketTimeoutMillis(self, msec: float) -> None: ...


class PacketLike(Protocol):
    """What is used of ``dynamixel_sdk.Protocol2PacketHandler``: whole status packets only."""

    def rxPacket(self, port: PortLike, fast_option: bool) -> tuple[list[int], int]: ...
    def getTxRxResult(self, result: int) -> str: ...


@dataclass(frozen=True)
class Sdk:
    """Factories for the SDK objects; :data:`REAL_SDK` is dynamixel-sdk itself. The group
    objects are not used by the bus (it matches replies itself); ``gimbal bench bus`` times a
    bare SDK loop with them as the baseline."""

    port: Any  # Callable[[str], PortLike]
    packet_handler: Any  # Callable[[], PacketLike]
    sync_read: Any = None  # GroupSyncRead(port, packet_handler, address, size)
    sync_write: Any = None  # GroupSyncWrite(port, packet_handler, address, size)


REAL_SDK = Sdk(
    port=_sdk.PortHandler,
    packet_handler=lambda: _sdk.PacketHandler(2.0),
    sync_read=_sdk.GroupSyncRead,
    sync_write=_sdk.GroupSyncWrite,
)


def _le(value: int, size: int) -> bytes:
    """``value`` as ``size`` little-endian bytes (two's complement for a negative one)."""
    return (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")


def status_error_text(error: int) -> str:
    """A status packet's error byte by name (``"Data Limit Error"``, ``"Alert"``)."""
    parts = []
    if error & 0x7F:
        parts.append(STATUS_ERRORS.get(error & 0x7F, f"error {error & 0x7F}"))
    if error & ALERT:
        parts.append("Alert (Hardware Error Status is non-zero)")
    return " + ".join(parts) or "no error"


@dataclass
class BusStats:
    """Counters of one connection: transactions, retries, and what failed or was dropped."""

    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    corrupt: int = 0  # bad CRC or a packet cut short
    strays: int = 0  # whole packets that were not the reply expected (late, duplicated, foreign)
    drains: int = 0  # times the line was drained after a failed attempt
    drained_bytes: int = 0
    fast_fallbacks: int = 0
    implausible: int = 0  # readings refused by the backend's plausibility guard
    deferred_signals: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class _AttemptError(Exception):
    """One attempt of a transaction failed with a COMM result (internal); ``strays``: whole
    packets that came instead of the reply (late or foreign replies, not a bad cable)."""

    def __init__(self, result: int, culprit: int, strays: int = 0) -> None:
        self.result = result
        self.culprit = culprit
        self.strays = strays


class Bus:
    """One serial port at one baud rate, Protocol 2.0, replies matched here, bounded retries.

    Every transaction runs under :attr:`lock` (a heartbeat thread may share the bus) with signals
    deferred; a vanished port is a :class:`CommunicationError`, never a traceback.
    """

    def __init__(
        self,
        port: str,
        baudrate: int,
        *,
        sdk: Sdk = REAL_SDK,
        retries: int = 2,
        latency_ms: float | None = None,
    ) -> None:
        if retries < 0:
            raise ValueError(f"retries: expected >= 0, got {retries}")
        self.port_name = port
        self.baudrate = baudrate
        self.retries = retries
        self.sdk = sdk
        self.stats = BusStats()
        self.dead = False  # the port vanished: nothing more can be sent
        self.lock = threading.RLock()
        self._latency_ms = latency_ms
        self.latency_ms = DEFAULT_LATENCY_MS if latency_ms is None else float(latency_ms)
        self.latency_source = "given" if latency_ms is not None else "assumed"
        self._port: PortLike | None = None
        self._ph: PacketLike = sdk.packet_handler()
        self._byte_ms = 10_000.0 / baudrate  # start, 8 data, stop bits [ms per byte]
        self._sent_ms = 0.0  # the last instruction's time on the line [ms]
        self._fast_step = 1  # bytes of one servo's block in the Fast Sync Read under way
        self._kept: dict[tuple[int, int, bytes], bytes] = {}  # framed packets sent repeatedly
        # A Sync Read whose instruction has gone out and whose replies are still to be taken:
        # ((address, size, ids), fast), see begin_sync_read.
        self._inflight: tuple[tuple[int, int, tuple[int, ...]], bool] | None = None
        self._inflight_sent_at = 0.0
        self._sent_at = 0.0  # when the last instruction began to go out (monotonic) [s]
        #: When the instruction of the last Sync Read that succeeded went out (monotonic) [s]:
        #: its servos sampled their state after that, however late the replies were taken.
        self.requested_at = 0.0
        #: When an instruction last went out (monotonic) [s]: what feeds the servos' watchdog.
        self.last_traffic = time.monotonic()
        #: The longest time between two instructions since the backend last asked [s]: a host
        #: that stalls after an instruction went out (a garbage collection, a log write held by
        #: the disk, the machine paused) feeds nothing meanwhile, however fresh the reply it
        #: then takes; the backend resets it when it checks the watchdog.
        self.longest_silence = 0.0
        # Signal deferral (see the module docstring).
        self._depth = 0  # transactions of the main thread in progress
        self._main = threading.main_thread().ident
        self._pending: int | None = None
        self._previous: dict[int, Any] = {}

    @property
    def where(self) -> str:
        return f"{self.port_name} at {self.baudrate} bps"

    def packet_timeout_ms(self, nbytes: int) -> float:
        """How long a reply of ``nbytes`` may take to arrive [ms]."""
        return 2.0 * self.latency_ms + nbytes * self._byte_ms + REPLY_MARGIN_MS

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
        if self._latency_ms is None:
            measured = latency_timer(self.port_name)
            if measured is not None:
                self.latency_ms, self.latency_source = float(measured), "sysfs"
        # pyserial waits in select() after each write until the port could take more (its
        # write timeout None); a packet is far smaller than the kernel's buffer, so the wait only
        # costs the control tick a system call. Non-blocking, it returns what was written, and
        # _send writes any rest.
        serial_port = getattr(port, "ser", None)
        if serial_port is not None and hasattr(serial_port, "write_timeout"):
            with contextlib.suppress(*_PORT_ERRORS, ValueError):
                serial_port.write_timeout = 0
        self._port = port
        self._hold_signals()

    def close(self) -> None:
        """Close the port (never raises: also called while leaving on an error)."""
        port, self._port = self._port, None
        self._inflight = None
        self.dead = False
        self._release_signals()
        if port is not None:
            with contextlib.suppress(Exception):
                if port.is_open:
                    port.closePort()

    def reset(self) -> None:
        """Make the port usable after an interruption: drop a read in flight, drain the line.
        Never raises (the stop path calls it first)."""
        self._inflight = None
        port = self._port
        if port is None or self.dead:
            return
        with self.lock, contextlib.suppress(GimbalError, *_PORT_ERRORS):
            self._drain(port)

    # -- signals ---------------------------------------------------------------------------

    def _hold_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signals reach the main thread only; an embedding caller keeps its own
        if self._previous:
            return  # opened again without a close: the handlers to restore are kept already
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError, OSError):
                self._previous[sig] = signal.signal(sig, self._on_signal)

    def _release_signals(self) -> None:
        previous, self._previous = self._previous, {}
        for sig, handler in previous.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(sig, handler)
        self._pending = None

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self._depth > 0:
            self._pending = signum
            self.stats.deferred_signals += 1
            return
        self._deliver(signum, frame)

    def _deliver(self, signum: int, frame: Any) -> None:
        handler = self._previous.get(signum)
        if handler is signal.SIG_IGN:
            return
        if callable(handler) and handler is not signal.default_int_handler:
            handler(signum, frame)  # e.g. `gimbal run`'s SIGTERM -> KeyboardInterrupt
            return
        # SIGINT's default, or SIGTERM's (which would kill the process with torque on): the
        # deliberate stop instead.
        raise KeyboardInterrupt(f"signal {signum}")

    def _enter(self) -> PortLike:
        """Start a transaction: the port, with signals held until :meth:`_leave`."""
        if self._port is None or self.dead:
            raise CommunicationError(
                f"port {self.port_name} is closed (it vanished earlier or was never opened); "
                "reconnect the USB adapter and run again"
            )
        # Held before the lock is taken and until it is released: a signal between the two
        # would otherwise leave the lock held, and a heartbeat blocked on it forever.
        main = threading.get_ident() == self._main
        if main:
            self._depth += 1
        self.lock.acquire()
        return self._port

    def _leave(self) -> None:
        self.lock.release()
        if threading.get_ident() == self._main:
            self._depth -= 1
            # Only the main thread takes a held signal (a heartbeat thread's transaction may
            # be what held it; the main thread then gets it at its own next transaction's end,
            # or as soon as it leaves the wait it was in).
            if self._depth == 0 and self._pending is not None:
                signum, self._pending = self._pending, None
                self._deliver(signum, None)

    @contextlib.contextmanager
    def shielded(self) -> Iterator[list[int]]:
        """Hold SIGINT/SIGTERM for a whole sequence of transactions (the stop path: a second
        Ctrl-C must not cut it short, torque on). A signal held meanwhile is appended to the
        yielded list and dropped: the caller decides (the stop path is the answer to it)."""
        held: list[int] = []
        main = threading.get_ident() == self._main
        if main:
            self._depth += 1
        try:
            yield held
        finally:
            if main:
                self._depth -= 1
                if self._pending is not None:
                    held.append(self._pending)
                    self._pending = None

    def _vanished(self, what: str, err: BaseException) -> CommunicationError:
        self.dead = True
        return CommunicationError(
            f"port {self.port_name} vanished during {what} ({type(err).__name__}: {err}); "
            "the USB adapter was unplugged or lost power: reconnect it, then "
            f"`gimbal doctor --port {self.port_name}`"
        )

    # -- packets ---------------------------------------------------------------------------

    def _send(
        self,
        port: PortLike,
        dxl_id: int,
        inst: int,
        params: bytes,
        *,
        keep: bool = False,
        flush: bool = True,
    ) -> None:
        """One instruction packet on the wire, framed here (header, stuffing, LEN, CRC: the
        SDK's ``txPacket`` computes a stuffed copy and then sends the unstuffed original), after
        flushing what was waiting on the line, stale replies included (``flush=False`` for an
        instruction without reply: the next one that has a reply flushes). ``keep``: the packet
        is sent again and again (the tick's Sync Read), so it is framed once and kept."""
        key = (dxl_id, inst, params)
        packet = self._kept.get(key) if keep else None
        if packet is None:
            packet = frame(dxl_id, bytes((inst,)) + params)
            if keep:
                if len(self._kept) >= 16:  # a few reads are repeated; anything else is rare
                    self._kept.clear()
                self._kept[key] = packet
        self._send_packet(port, dxl_id, packet, flush)

    def _send_packet(self, port: PortLike, dxl_id: int, packet: bytes, flush: bool) -> None:
        """A framed instruction packet to ``dxl_id`` on the wire (see :meth:`_send`)."""
        # The replies cannot come before the instruction has crossed the line.
        self._sent_ms = len(packet) * self._byte_ms
        self._sent_at = now = time.monotonic()
        # The gap this instruction ends: the servos heard nothing from this host meanwhile.
        if now - self.last_traffic > self.longest_silence:
            self.longest_silence = now - self.last_traffic
        self.last_traffic = now
        if flush:
            port.clearPort()
        written = port.writePort(packet)
        while 0 < written < len(packet):  # a short write (non-blocking port): the rest
            more = port.writePort(packet[written:])
            written = written + more if more > 0 else -1
        self.stats.transactions += 1
        if written != len(packet):
            raise _AttemptError(COMM_TX_FAIL, dxl_id)

    def _receive(self, port: PortLike, dxl_id: int, length: int, fast: bool = False) -> list[int]:
        """The status packet from ``dxl_id`` whose LEN field is ``length`` (or a refusal: error
        set, no data); strays before it are dropped and counted; ``_AttemptError`` at timeout."""
        # packet_timeout_ms(length + 7), inline: this is the control tick's read
        wait_ms = 2.0 * self.latency_ms + (length + 7) * self._byte_ms + REPLY_MARGIN_MS
        wait_ms += self._sent_ms
        if fast:  # each servo of the chain adds its Return Delay Time (0.5 ms factory)
            wait_ms += 0.5 * (length - 1) / max(1, self._fast_step)
        start = time.monotonic()
        port.setPacketTimeoutMillis(wait_ms)
        packet, result = self._ph.rxPacket(port, fast)
        got = packet[_LEN_L] | packet[_LEN_H] << 8 if result == COMM_SUCCESS else -1
        if got == length and packet[_ID] == dxl_id:
            return packet  # the reply, first: the control tick's case
        return self._receive_past(
            port, dxl_id, length, fast, start + wait_ms / 1000.0, packet, result
        )

    def _receive_past(
        self,
        port: PortLike,
        dxl_id: int,
        length: int,
        fast: bool,
        deadline: float,
        packet: list[int],
        result: int,
    ) -> list[int]:
        """:meth:`_receive` after a first packet that was not plainly the reply: a refusal, a
        stray or a failure; read on until the reply or the ``deadline`` (monotonic [s])."""
        corrupt = strays = 0
        while True:
            if result == COMM_SUCCESS:
                got = packet[_LEN_L] | packet[_LEN_H] << 8
                # A refusal (error set, no data) answers a unicast request; a Fast Sync Read's
                # answer is always whole (a refused slot still fills its place).
                if packet[_ID] == dxl_id and (
                    got == length or (not fast and got == 4 and length != 4 and packet[_ERR] & 0x7F)
                ):
                    self.stats.strays += strays
                    self.stats.corrupt += corrupt
                    return packet
                strays += 1
            elif result == COMM_RX_CORRUPT:
                corrupt += 1  # a broken packet (or a part of one); the reply may still come
            else:
                break
            left = (deadline - time.monotonic()) * 1000.0
            if left <= 0:
                break
            port.setPacketTimeoutMillis(left)
            packet, result = self._ph.rxPacket(port, fast)
        self.stats.corrupt += corrupt
        self.stats.strays += strays
        raise _AttemptError(COMM_RX_CORRUPT if corrupt else COMM_RX_TIMEOUT, dxl_id, strays)

    def _drain(self, port: PortLike) -> None:
        """Wait until the line has been quiet for one packet timeout, then flush it."""
        self.stats.drains += 1
        quiet = self.packet_timeout_ms(16) / 1000.0
        start = time.monotonic()
        last = start
        while True:
            now = time.monotonic()
            if now - last >= quiet or now - start > 10 * quiet:
                break
            waiting = port.getBytesAvailable()
            if waiting:
                self.stats.drained_bytes += len(port.readPort(waiting))
                last = time.monotonic()
            else:
                time.sleep(0.0005)
        port.clearPort()

    def _transact(self, what: str, label: str, attempts: int, run: Any, *args: Any) -> Any:
        """``run(port, *args)`` up to ``attempts`` times, draining after each failure; the
        named error after the last."""
        failure = _AttemptError(COMM_RX_TIMEOUT, 0)
        for attempt in range(attempts):
            port = self._enter()
            try:
                if self._inflight is not None:
                    self._settle(port)
                if attempt:
                    self.stats.retries += 1
                return run(port, *args)
            except _AttemptError as failed:
                failure = failed
                self._count(failed.result)
                self._drain(port)
            except _PORT_ERRORS as err:
                raise self._vanished(what, err) from None
            finally:
                self._leave()
        raise self._fail(label or f"servo {failure.culprit}", what, failure, attempts)

    def _count(self, result: int) -> None:
        if result == COMM_RX_TIMEOUT:
            self.stats.timeouts += 1

    def _result_text(self, result: int) -> str:
        return self._ph.getTxRxResult(result).replace("[TxRxResult] ", "").rstrip("!")

    def _fail(
        self, label: str, what: str, failure: _AttemptError, attempts: int
    ) -> CommunicationError:
        """The named error for a transaction whose last of ``attempts`` tries failed so."""
        if failure.result == COMM_RX_TIMEOUT and failure.strays:
            return BusTimeoutError(
                f"{label} on {self.where}: no reply to {what} ({attempts} tries), but other "
                f"packets came in its place ({self.stats.strays} so far): replies arrive late "
                f"(the USB adapter's latency timer: {self.latency_ms:g} ms, "
                f"{self.latency_source}); `gimbal doctor --port {self.port_name}` checks it"
            )
        if failure.result == COMM_RX_TIMEOUT:
            return BusTimeoutError(
                f"{label} on {self.where}: no reply to {what} ({attempts} tries); check its "
                f"cable and power, then `gimbal doctor --port {self.port_name}`"
            )
        if failure.result == COMM_RX_CORRUPT:
            return CommunicationError(
                f"{label} on {self.where}: corrupt reply to {what} ({attempts} tries: bad CRC "
                "or short packet); check the cable and connectors, try a lower baud rate, then "
                f"`gimbal doctor --port {self.port_name}`"
            )
        return CommunicationError(
            f"{label} on {self.where}: {what} failed ({attempts} tries: "
            f"{self._result_text(failure.result)}); `gimbal doctor --port {self.port_name}`"
        )

    def _attempts(self, retries: int | None) -> int:
        return 1 + (self.retries if retries is None else retries)

    # -- unicast ---------------------------------------------------------------------------

    def ping(self, dxl_id: int, retries: int | None = None) -> tuple[int, int, int]:
        """Ping ``dxl_id``: (model number, COMM result, status error)."""

        def run(port: PortLike) -> tuple[int, int, int]:
            self._send(port, dxl_id, _PING, b"")
            p = self._receive(port, dxl_id, 7)
            return p[_PARAM + 1] | p[_PARAM + 2] << 8, COMM_SUCCESS, p[_ERR]

        try:
            return self._transact(f"a ping of servo {dxl_id}", "", self._attempts(retries), run)
        except CommunicationError as err:
            if self.dead:
                raise
            return 0, COMM_RX_TIMEOUT if isinstance(err, BusTimeoutError) else COMM_RX_CORRUPT, 0

    def read(
        self, dxl_id: int, spec: ModelSpec, item: str, label: str = "", retries: int | None = None
    ) -> tuple[int, int]:
        """One control-table item of ``dxl_id``: (value, status error byte)."""
        reg = spec.registers[item]
        label = label or f"servo {dxl_id}"
        data, error = self.read_bytes(dxl_id, reg.address, reg.size, item, label, retries)
        if error & 0x7F:
            raise CommunicationError(
                f"{label} on {self.where}: read of {item}({reg.address}) refused with "
                f"{status_error_text(error)}; expected the {spec.name} control table: check the "
                "servo model in the config"
            )
        return int.from_bytes(data, "little", signed=reg.signed), error

    def read_bytes(
        self,
        dxl_id: int,
        address: int,
        size: int,
        what: str,
        label: str = "",
        retries: int | None = None,
    ) -> tuple[bytes, int]:
        """``size`` raw bytes at ``address`` of ``dxl_id``: (bytes, status error byte); a
        refusal returns no bytes and its error."""

        def run(port: PortLike) -> tuple[bytes, int]:
            self._send(port, dxl_id, _READ, _le(address, 2) + _le(size, 2))
            p = self._receive(port, dxl_id, 4 + size)
            if p[_LEN_L] | p[_LEN_H] << 8 != 4 + size:
                return b"", p[_ERR]
            return bytes(p[_PARAM + 1 : _PARAM + 1 + size]), p[_ERR]

        label = label or f"servo {dxl_id}"
        return self._transact(f"a read of {what}({address})", label, self._attempts(retries), run)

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

        def run(port: PortLike) -> int:
            self._send(port, dxl_id, _WRITE, _le(reg.address, 2) + _le(value, reg.size))
            return self._receive(port, dxl_id, 4)[_ERR]

        error = self._transact(
            f"a write of {item}({reg.address}) = {value}", label, self._attempts(retries), run
        )
        if error & 0x7F:
            raise _refused(label, self.where, item, reg.address, value, error)
        return error

    def write_bytes(
        self, dxl_id: int, address: int, data: bytes, what: str, label: str = ""
    ) -> int:
        """Write ``data`` at ``address`` (several consecutive items at once) and check the
        status packet; returns its error byte (Alert only)."""
        label = label or f"servo {dxl_id}"

        def run(port: PortLike) -> int:
            self._send(port, dxl_id, _WRITE, _le(address, 2) + bytes(data))
            return self._receive(port, dxl_id, 4)[_ERR]

        error = self._transact(f"a write of {what}({address})", label, self._attempts(None), run)
        if error & 0x7F:
            raise _refused(label, self.where, what, address, int.from_bytes(data, "little"), error)
        return error

    def write_no_reply(self, dxl_id: int, spec: ModelSpec, item: str, value: int) -> None:
        """Write one item without waiting for a status packet (for a servo whose Status Return
        Level says it will send none)."""
        reg = spec.registers[item]

        def run(port: PortLike) -> None:
            self._send(port, dxl_id, _WRITE, _le(reg.address, 2) + _le(value, reg.size))

        self._transact(f"a write of {item}({reg.address})", f"servo {dxl_id}", 1, run)

    def reboot(self, dxl_id: int) -> tuple[int, int]:
        """Send Reboot (0x08) to ``dxl_id``: (COMM result, status error)."""

        def run(port: PortLike) -> tuple[int, int]:
            self._send(port, dxl_id, _REBOOT, b"")
            return COMM_SUCCESS, self._receive(port, dxl_id, 4)[_ERR]

        try:
            return self._transact(f"a reboot of servo {dxl_id}", "", 1, run)
        except CommunicationError as err:
            if self.dead:
                raise
            return COMM_RX_TIMEOUT if isinstance(err, BusTimeoutError) else COMM_RX_CORRUPT, 0

    def broadcast_ping(self) -> dict[int, tuple[int, int]]:
        """Every servo answering at this baud rate: id -> (model number, firmware version).
        Replies are taken until the line has been quiet for the time 253 replies would take."""

        def run(port: PortLike) -> dict[int, tuple[int, int]]:
            self._send(port, _BROADCAST, _PING, b"")
            found: dict[int, tuple[int, int]] = {}
            # Each servo answers after its id's slot (e-Manual: 3 ms per id at most).
            deadline = time.monotonic() + (self.packet_timeout_ms(14 * 253) + 3 * 253) / 1000
            while True:
                left = (deadline - time.monotonic()) * 1000.0
                if left <= 0:
                    break
                port.setPacketTimeoutMillis(left)
                p, result = self._ph.rxPacket(port, False)
                if result == COMM_RX_CORRUPT:
                    self.stats.corrupt += 1
                    continue
                if result != COMM_SUCCESS:
                    break
                if p[_LEN_L] | p[_LEN_H] << 8 == 7:
                    found[p[_ID]] = (p[_PARAM + 1] | p[_PARAM + 2] << 8, p[_PARAM + 3])
                else:
                    self.stats.strays += 1
            return found

        return self._transact("a broadcast ping", "every servo", 1, run)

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
        Read, which tells which servo is missing or corrupt (the next call tries fast again).
        Returns (values, alert): ``alert`` is True when some servo's status had the Alert bit.
        """
        if type(ids) is not tuple:
            ids = tuple(ids)
        sent = False  # the first attempt's instruction went out with begin_sync_read
        if self._inflight is not None and self._inflight == ((address, size, ids), fast):
            self._inflight, sent = None, True
        sent_at = self._inflight_sent_at
        attempts = 1 + (self.retries if retries is None else retries)
        failure: _AttemptError | None = None
        use_fast = fast
        for attempt in range(attempts):
            port = self._enter()
            try:
                if self._inflight is not None:
                    self._settle(port)
                if attempt:
                    self.stats.retries += 1
                if use_fast:
                    values = self._fast_read(port, ids, address, size, sent, raw)
                else:
                    values = self._plain_read(port, ids, address, size, sent, raw)
                self.requested_at = sent_at if sent else self._sent_at
                return values
            except _AttemptError as failed:
                failure = failed
                self._count(failed.result)
                if use_fast:
                    self.stats.fast_fallbacks += 1
                    use_fast = False
                self._drain(port)
            except _PORT_ERRORS as err:
                raise self._vanished(f"a Sync Read of {what}", err) from None
            finally:
                sent = False
                self._leave()
        assert failure is not None  # attempts >= 1, and each one that returns not failed
        if failure.culprit == _BROADCAST:  # a Fast Sync Read's reply, not one servo's
            culprit = "one of " + ", ".join(labels.get(i, f"servo {i}") for i in ids)
        else:
            culprit = labels.get(failure.culprit, f"servo {failure.culprit}")
        raise self._fail(culprit, f"a Sync Read of {what}", failure, attempts)

    def begin_sync_read(
        self, ids: Sequence[int], address: int, size: int, what: str, *, fast: bool = True
    ) -> None:
        """Send a (Fast) Sync Read's instruction and return at once: the servos answer while the
        host works on, and the next :meth:`sync_read` of the same items takes the replies as
        its first attempt. Any other transaction first takes and drops them. A send that fails
        leaves nothing in flight (that read then runs whole, with its retries)."""
        ids = tuple(ids)
        port = self._enter()
        try:
            if self._inflight is not None:
                self._settle(port)
            self._send_sync_read(port, ids, address, size, fast)
            self._inflight = ((address, size, ids), fast)
            self._inflight_sent_at = self._sent_at
        except _AttemptError:
            pass
        except _PORT_ERRORS as err:
            raise self._vanished(f"a Sync Read of {what}", err) from None
        finally:
            self._leave()

    def _send_sync_read(
        self, port: PortLike, ids: Sequence[int], address: int, size: int, fast: bool
    ) -> None:
        params = _le(address, 2) + _le(size, 2) + bytes(ids)
        self._send(port, _BROADCAST, _FAST_SYNC_READ if fast else _SYNC_READ, params, keep=True)

    def _settle(self, port: PortLike) -> None:
        """Take and drop the replies of a read in flight, so the next instruction does not
        meet them on the bus."""
        inflight, self._inflight = self._inflight, None
        if inflight is None:
            return
        (address, size, ids), fast = inflight
        try:
            if fast:
                self._fast_read(port, ids, address, size, True, True)
            else:
                self._plain_read(port, ids, address, size, True, True)
        except _AttemptError:
            self._drain(port)

    def _fast_read(
        self,
        port: PortLike,
        ids: Sequence[int],
        address: int,
        size: int,
        sent: bool,
        raw: bool,
    ) -> tuple[dict[int, Any], bool]:
        """A Fast Sync Read (0x8A): one status packet from 0xFE holding a block per servo,
        ``ERR ID DATA CRC``, in request order; every slot's id is checked."""
        if not sent:
            self._send_sync_read(port, ids, address, size, True)
        step = self._fast_step = size + 4
        p = self._receive(port, _BROADCAST, 1 + step * len(ids), fast=True)
        values: dict[int, Any] = {}
        alert = False
        at = _ERR
        for i in ids:
            if p[at + 1] != i or p[at] & 0x7F:
                # Not the slot expected, or a refused one (its data is padding): the plain
                # read that follows names the servo and what it said.
                self.stats.strays += p[at + 1] != i
                raise _AttemptError(COMM_RX_CORRUPT, i)
            alert |= bool(p[at] & ALERT)
            block = bytes(p[at + 2 : at + 2 + size])
            values[i] = block if raw else int.from_bytes(block, "little", signed=True)
            at += step
        return values, alert

    def _plain_read(
        self,
        port: PortLike,
        ids: Sequence[int],
        address: int,
        size: int,
        sent: bool,
        raw: bool,
    ) -> tuple[dict[int, Any], bool]:
        """Sync Read (0x82): one status packet per servo, in request order; each is matched
        (id and length), and a refused one names its servo."""
        if not sent:
            self._send_sync_read(port, ids, address, size, False)
        values: dict[int, Any] = {}
        alert = False
        for i in ids:
            p = self._receive(port, i, 4 + size)
            if p[_LEN_L] | p[_LEN_H] << 8 != 4 + size:  # a refusal: no data, and no retry helps
                raise CommunicationError(
                    f"servo {i} on {self.where}: a Sync Read of {size} bytes at {address} refused "
                    f"with {status_error_text(p[_ERR])}; expected the X-series control table: "
                    "check the servo model in the config"
                )
            alert |= bool(p[_ERR] & ALERT)
            block = bytes(p[_PARAM + 1 : _PARAM + 1 + size])
            values[i] = block if raw else int.from_bytes(block, "little", signed=True)
        return values, alert

    def sync_write(
        self,
        address: int,
        size: int,
        values: Mapping[int, int],
        what: str,
        packet: bytes | None = None,
    ) -> None:
        """One Sync Write (no reply) of ``size`` bytes at ``address``: id -> value. ``packet``:
        the same, framed ahead by :meth:`sync_write_packet` (then ``values`` are not looked at)."""
        if packet is None:
            packet = self.sync_write_packet(address, size, values)
        port = self._enter()
        try:
            if self._inflight is not None:
                self._settle(port)
            self._send_packet(port, _BROADCAST, packet, flush=False)
        except _AttemptError as failed:
            raise CommunicationError(
                f"Sync Write of {what} on {self.where} failed: "
                f"{self._result_text(failed.result)}; `gimbal doctor --port {self.port_name}`"
            ) from None
        except _PORT_ERRORS as err:
            raise self._vanished(f"a Sync Write of {what}", err) from None
        finally:
            self._leave()

    @staticmethod
    def sync_write_packet(address: int, size: int, values: Mapping[int, int]) -> bytes:
        """The framed Sync Write :meth:`sync_write` sends: a caller that knows its next write
        before it may send it (the control tick's goal, while the tick's replies are on the
        wire) frames it then, and the write that follows the reading only sends it."""
        params = bytearray(_le(address, 2) + _le(size, 2))
        mask = (1 << (8 * size)) - 1
        for i, v in values.items():
            params.append(i)
            params += (v & mask).to_bytes(size, "little")
        return frame(_BROADCAST, bytes((_SYNC_WRITE,)) + bytes(params))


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
