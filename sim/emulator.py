"""Virtual DYNAMIXEL X-series servos on a pseudo-terminal, for the unmodified dynamixel-sdk.

Usage::

    from dynamixel_sdk import PacketHandler, PortHandler
    from sim.emulator import Emulator, FakeClock

    clock = FakeClock()
    with Emulator(clock=clock) as emu:             # ids 1, 2, 3: XL430-W250 at 1 Mbps, at tick 2048
        port = PortHandler(emu.port)               # '/dev/pts/N', exactly as a USB adapter
        port.openPort(); port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        model, result, error = ph.ping(port, 1)    # 1060, COMM_SUCCESS, 0
        ph.write1ByteTxRx(port, 1, 64, 1)          # torque on
        ph.write4ByteTxRx(port, 1, 116, 3072)      # goal: +90°
        clock.advance(1.0)                         # motion follows the injected clock
        ph.read4ByteTxRx(port, 1, 132)             # present position

        emu.delay_replies(0.06, 1, deliver=True)   # hardware faults: see "Faults" below
        emu.power_cycle(2, after=0.5)

    python -m sim.emulator --ids 1 2 3             # prints the pty path, serves until Ctrl-C
    python -m sim.emulator --control               # ... and takes commands on stdin (JSON replies)

What is emulated (e-Manual Protocol 2.0 and the X-series control tables in
``controller.dynamixel.control_table``): ping (also broadcast), read, write, reg write / action,
factory reset, reboot, clear, sync read/write, fast sync read, bulk read/write, fast bulk read;
status packets with the ERR byte (Result Fail, Instruction, CRC, Data Range, Data Length, Data
Limit, Access) and the Alert bit while Hardware Error Status is non-zero; Status Return Level; the
EEPROM lock while torque is on; read-only items; Min/Max Position Limit; latched hardware errors
with Shutdown (torque off, cleared only by a reboot); the Bus Watchdog (20 ms units; reads -1
after tripping and refuses Goal writes with Data Range Error until 0 is written); Baud Rate and
Return Delay Time; Indirect Address/Data 1 ~ 28 (168 ~ 251); Firmware Version per servo (below
45 no Fast Sync/Bulk Read, below 38 no Bus Watchdog); a turn count that a boot forgets.

Motion comes from a :class:`Plant` (default :class:`ProfilePlant`: the velocity-based or
time-based trapezoidal profile of Profile Velocity/Acceleration, 0 meaning the model's no-load
speed capped by Velocity Limit). Time comes from ``clock`` (``time.monotonic`` by default); the
SDK's own timeouts, reply delays, adapter latency and the optional wire timing always use real
time; scheduled errors and power cycles, the watchdog and boot silence use ``clock``.

Faults (methods of :class:`Emulator`; ``gimbal emulate`` flags and control commands in
brackets): ``drop_replies`` [drop], ``corrupt_replies`` [corrupt], ``delay_replies`` [delay;
``--late-replies`` with ``deliver``], ``set_adapter_latency`` / ``adapter_latency``
[adapter-latency; ``--adapter-latency``], ``duplicate_replies`` [duplicate;
``--duplicate-replies``], ``inject_hardware_error`` [hardware-error], ``reboot`` [reboot],
``power_cycle`` [power-cycle], ``inject_noise``, ``vanish``, ``clear_faults`` [clear];
``ServoSpec(firmware=..., status_return_level=...)`` [``--firmware``,
``--status-return-level``]; ``boot_silence`` [``--boot-silence``]. :attr:`Emulator.stats`
counts them. The control channel (:func:`control_loop`, :func:`control_command`) answers each
stdin line with one JSON line; ``tests/emulator_process.py`` drives it from a test.

Choices where the e-Manual is silent (documented so tests can rely on them):

- Baud mismatch: each servo listens at its Baud Rate(8). When the pty's line speed (what pyserial
  set with termios) differs, the servo ignores the packet, as a real UART would see only framing
  errors; the SDK then reports COMM_RX_TIMEOUT. A status packet is sent at the old rate, so a
  write to Baud Rate(8) is still acknowledged. Speeds termios cannot name count as a match.
- The watchdog is fed by any instruction addressed to the servo (its id, broadcast, or its id in
  a sync/bulk list). A non-zero write to Bus Watchdog while it reads -1 is refused (Data Range).
- Torque Enable = 1 while a Shutdown error is latched is refused with Result Fail.
- A new instruction packet on the bus discards replies the servos have not yet sent (a real bus
  would collide), so a reply delayed by the servo past the SDK's timeout never answers the next
  request. Bytes the adapter holds (``delay_replies(..., deliver=True)``, adapter latency) are
  past the bus: they reach the host, in the order sent, even while it waits for a later reply;
  ``Stats.late`` counts replies read after a later instruction arrived.
- A duplicated reply is the same bytes twice in one write; the SDK reads the first, and its
  next ``clearPort`` drops the copy if it has arrived.
- Fast Sync/Bulk Read: a missing servo leaves a gap, so the master receives a short packet
  (COMM_RX_CORRUPT in the SDK) rather than a shortened but valid one. A servo whose firmware
  predates them ignores the packet entirely (no reply, watchdog not fed), as a missing servo.
- Firmware below 38: any read or write that touches Bus Watchdog(98) is an Access Error.
- Turn count: the servo reports the plant's position less a multiple of 4096 (``turn_offset``)
  plus Homing Offset. A reboot or power cycle outside Position Control Mode, and the Clear
  instruction, choose the multiple that puts the encoder part within 0 ~ 4095; Homing Offset
  is not touched, Goal Position is mapped through the same offset (a Clear shifts the Goal
  Position register with it, so nothing moves). Position Control Mode keeps the plant's count
  over a boot (the e-Manual's single-turn reset there is not emulated).
- ``power_cycle`` and ``reboot`` do the same to the servo (RAM to defaults, Indirect Address
  included, torque off, errors cleared, turns forgotten); a power cycle can be scheduled. With
  ``boot_silence`` the servo then ignores the bus for that much clock time (not after the
  power-on at start). Status Return Level returns to the ServoSpec's value, the servo's default.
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

import contextlib
import dataclasses
import fcntl
import functools
import json
import math
import os
import queue
import select
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any, Self

from controller.dynamixel import control_table as ct
from controller.dynamixel.control_table import HardwareError
from sim.protocol2 import (
    BROADCAST_ID,
    CorruptPacket,
    ErrorCode,
    Instruction,
    Packet,
    PacketParser,
    fast_read_status,
    status_packet,
)
from sim.servo_motion import Clock, FakeClock, Limits, Plant, ProfilePlant
from sim.virtual_servo import (
    INTER_BYTE_TIMEOUT,
    READ_INSTRUCTIONS,
    RefusedError,
    ServoSpec,
    VirtualServo,
    to_raw,
)

__all__ = [
    "Emulator",
    "FakeClock",
    "Limits",
    "Plant",
    "ProfilePlant",
    "ServoSpec",
    "Stats",
    "VirtualServo",
    "control_command",
    "control_loop",
    "main",
    "serve",
]

_POLL = 0.005


# --- faults ------------------------------------------------------------------------------------


@dataclass(slots=True)
class _ReplyFaults:
    drop_after: int | None = None  # replies still allowed before dropping; None = never drop
    corrupt_every: int = 0  # 0 = off; 1 = every reply; n = every n-th
    corrupt_count: int = 0
    delay: float = 0.0  # extra real-time hold [s]
    deliver: bool = False  # the delay is the adapter's: a later instruction does not discard it
    duplicate_every: int = 0  # 0 = off; n = every n-th reply is sent twice
    duplicate_count: int = 0


@dataclass(slots=True)
class Stats:
    """Counters for tests and logs. ``late``: replies that reached the host after a later
    instruction had arrived; ``duplicated``: replies sent twice; ``boots``: reboots, power
    cycles and factory resets since the start."""

    packets: int = 0
    corrupt_received: int = 0
    replies: int = 0
    dropped: int = 0
    corrupted: int = 0
    ignored_baud: int = 0
    late: int = 0
    duplicated: int = 0
    boots: int = 0


class _Held(tuple[float, bytes]):
    """A reply on its way to the host; unpacks as ``(release, data)``.

    ``release``: time.monotonic() at which the host can read it; ``sent``: when its last byte left
    the servo; ``kept``: held by the adapter (delivered late or adapter latency), so a later
    instruction discards it only if it arrives before ``sent``; otherwise any later instruction
    discards it; ``seq``: Stats.packets when it was queued (a later instruction makes it late)."""

    sent: float
    kept: bool
    seq: int

    def __new__(cls, release: float, data: bytes, sent: float, kept: bool, seq: int) -> Self:
        held = super().__new__(cls, (release, data))
        held.sent, held.kept, held.seq = sent, kept, seq
        return held


def _termios_speeds() -> dict[int, int]:
    out = {}
    for rate in (
        9600,
        19200,
        38400,
        57600,
        115200,
        230400,
        460800,
        500000,
        576000,
        921600,
        1000000,
        1152000,
        1500000,
        2000000,
        2500000,
        3000000,
        3500000,
        4000000,
    ):
        const = getattr(termios, f"B{rate}", None)
        if const is not None:
            out[const] = rate
    return out


_SPEEDS = _termios_speeds()


def _seconds(value: float, what: str) -> float:
    """``value`` as a finite duration >= 0 [s], else ValueError naming ``what``."""
    t = float(value)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"expected {what} >= 0 [s], got {value}")
    return t


# --- the emulator ------------------------------------------------------------------------------


class Emulator:
    """Virtual servos behind a pty; a context manager that owns one reader thread.

    Parameters
    ----------
    servos : sequence of ServoSpec, optional
        Default: XL430-W250 with ids 1, 2, 3 at tick 2048.
    baudrate : int
        Baud Rate(8) of every servo at start [bit/s]; one of ``control_table.BAUD_RATES``.
    clock : callable, optional
        Returns the time [s] that motion, the watchdog, Realtime Tick and scheduled faults use.
    plant : Plant, optional
        Motion source keyed by the servos' initial ids; default :class:`ProfilePlant`.
    wire_timing : bool
        Time the half-duplex bus: an instruction counts as received once its bytes have crossed
        the line (10 bits a byte at the line rate, after whatever was on it), and each reply is
        held for Return Delay Time plus its own bytes. The pty itself moves bytes at once.
    reply_to_bad_crc : bool
        Answer a unicast packet whose CRC fails with a CRC Error status (else stay silent).
    adapter_latency : float
        Real time [s] between a reply leaving the servo and the host reading it (a USB
        adapter's latency timer, hubs, a VM); such bytes are never discarded by a new
        instruction, and replies reach the host in the order they were sent.
    boot_silence : float
        Clock time [s] a servo ignores the bus after a reboot, power cycle or factory reset
        (not after the power-on at start).
    """

    def __init__(
        self,
        servos: Sequence[ServoSpec] | None = None,
        *,
        baudrate: int = 1_000_000,
        clock: Clock | None = None,
        plant: Plant | None = None,
        wire_timing: bool = False,
        reply_to_bad_crc: bool = True,
        adapter_latency: float = 0.0,
        boot_silence: float = 0.0,
    ) -> None:
        specs = list(servos) if servos is not None else [ServoSpec(i) for i in (1, 2, 3)]
        ids = [s.id for s in specs]
        if len(set(ids)) != len(ids) or not all(0 <= i <= 252 for i in ids):
            raise ValueError(f"expected distinct servo ids 0 ~ 252, got {ids}")
        by_rate = {rate: idx for idx, rate in ct.BAUD_RATES.items()}
        if baudrate not in by_rate:
            raise ValueError(f"expected a baud rate in {sorted(by_rate)}, got {baudrate}")
        self.clock: Clock = clock or time.monotonic
        now = self.clock()
        self.plant: Plant = plant or ProfilePlant({s.id: s.position for s in specs}, start=now)
        self.servos: dict[int, VirtualServo] = {
            s.id: VirtualServo(
                s.id, ct.model(s.model), self.plant, by_rate[baudrate], now, s.voltage,
                firmware=s.firmware, status_return_level=s.status_return_level,
            )
            for s in specs
        }  # fmt: skip
        self.adapter_latency = _seconds(adapter_latency, "adapter_latency")
        self.boot_silence = _seconds(boot_silence, "boot_silence")
        self.wire_timing = wire_timing
        self._baudrate = baudrate
        self._bus_free = 0.0  # time.monotonic() when the last byte on the line has gone
        self.reply_to_bad_crc = reply_to_bad_crc
        self.stats = Stats()
        self._lock = threading.RLock()
        self._parser = PacketParser()
        self._out: list[_Held] = []  # unpack as (release time.monotonic(), bytes)
        self._noise = b""
        self._faults: dict[int | None, _ReplyFaults] = {}
        self._scheduled: list[tuple[float, int, int]] = []  # (clock time, servo key, mask)
        self._scheduled_boots: list[tuple[float, int]] = []  # (clock time, servo key)
        self._master: int | None = None
        self._slave: int | None = None
        self._port = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._vanish = threading.Event()
        self._vanished = threading.Event()
        self._loops = 0  # reader-thread iterations, for settle()

    # -- lifecycle -------------------------------------------------------------------------------

    @property
    def port(self) -> str:
        """The pty path to give the SDK's PortHandler (``/dev/pts/N``)."""
        if not self._port:
            raise RuntimeError("emulator not started: use `with Emulator(...) as emu:`")
        return self._port

    def start(self) -> Self:
        if self._thread is not None:
            raise RuntimeError("emulator already started")
        master, slave = os.openpty()
        # Raw on both ends before the SDK opens it: no echo, no line discipline, 8 bits clean.
        tty.setraw(master)
        tty.setraw(slave)
        self._master, self._slave = master, slave
        self._port = os.ttyname(slave)
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name=f"dxl-emulator {self._port}", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close both fds (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- inspection ------------------------------------------------------------------------------

    def servo(self, servo_id: int) -> VirtualServo:
        """The emulated servo created with ``servo_id``."""
        try:
            return self.servos[servo_id]
        except KeyError:
            raise KeyError(
                f"expected a servo id in {sorted(self.servos)}, got {servo_id}"
            ) from None

    def value(self, servo_id: int, name: str) -> int:
        """A register's value now (motion integrated up to the clock)."""
        with self._lock:
            self.update()
            servo = self.servo(servo_id)
            servo.refresh(self.clock())
            return servo.values[name]

    def settle(self, timeout: float = 1.0) -> None:
        """Wait until every byte written to the port so far has been processed.

        Needed with a fake clock after instructions that get no reply (sync/bulk write,
        broadcast): otherwise the clock may move before the emulator has read the packet.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            master = self._master
            if master is None or self._thread is None:
                return
            try:
                waiting = int.from_bytes(
                    fcntl.ioctl(master, termios.FIONREAD, b"\0\0\0\0"), sys.byteorder
                )
            except OSError:
                return
            if waiting == 0:
                seen = self._loops
                while self._loops < seen + 2 and time.monotonic() < deadline:
                    time.sleep(0.0002)  # one full loop after the read: processed
                if self._loops >= seen + 2:
                    return
            time.sleep(0.0002)
        raise TimeoutError(f"emulator on {self._port} did not drain within {timeout} s")

    def advance(self, dt: float) -> float:
        """With a :class:`FakeClock`: settle, move the clock ``dt`` [s], integrate; returns the
        new time."""
        if not isinstance(self.clock, FakeClock):
            raise TypeError(f"expected the emulator to run on a FakeClock, got {self.clock!r}")
        self.settle()
        with self._lock:
            t = self.clock.advance(dt)
            self.update()
        return t

    def update(self) -> None:
        """Integrate motion and fire due watchdogs / scheduled faults up to ``clock()``."""
        with self._lock:
            now = self.clock()
            while True:
                events: list[tuple[float, Callable[[], None]]] = []
                for servo in self.servos.values():
                    deadline = servo.watchdog_deadline()
                    if deadline is not None and deadline <= now:
                        events.append((deadline, servo.trip_watchdog))
                for item in self._scheduled:
                    if item[0] <= now:
                        events.append((item[0], functools.partial(self._fire, item)))
                for boot in self._scheduled_boots:
                    if boot[0] <= now:
                        events.append((boot[0], functools.partial(self._fire_boot, boot)))
                if not events:
                    break
                t, action = min(events, key=lambda e: e[0])
                self.plant.advance(t)
                action()
            self.plant.advance(now)

    def _fire(self, item: tuple[float, int, int]) -> None:
        self._scheduled.remove(item)
        _, key, mask = item
        self.servos[key].raise_error(mask)

    def _fire_boot(self, item: tuple[float, int]) -> None:
        self._scheduled_boots.remove(item)
        self._boot(self.servos[item[1]], item[0])

    def _boot(self, servo: VirtualServo, at: float) -> None:
        """Boot ``servo`` at clock time ``at`` (motion already integrated up to it)."""
        servo.boot(at)
        servo.silent_until = at + self.boot_silence
        self.stats.boots += 1

    def snapshot(self) -> dict[str, Any]:
        """The state a test or the control channel reports: ``{"t": clock, "servos": {"1":
        {...}, ...}, "stats": {...}}`` (servos by their id at construction; see ``state`` in
        :func:`control_command`)."""
        with self._lock:
            self.update()
            now = self.clock()
            servos = {}
            for key, servo in self.servos.items():
                servo.refresh(now)
                v = servo.values
                servos[str(key)] = {
                    "id": v["ID"],
                    "torque": v["Torque_Enable"],
                    "present": v["Present_Position"],
                    "goal": v["Goal_Position"],
                    "hardware_error": servo.hardware_error,
                    "bus_watchdog": v["Bus_Watchdog"],
                    "turn_offset": servo.turn_offset,
                    "status_return_level": v["Status_Return_Level"],
                    "boots": servo.boots,
                    "firmware": servo.firmware,
                }
            return {"t": now, "servos": servos, "stats": dataclasses.asdict(self.stats)}

    # -- fault injection -------------------------------------------------------------------------

    def _rule(self, servo_id: int | None) -> _ReplyFaults:
        return self._faults.setdefault(servo_id, _ReplyFaults())

    def drop_replies(self, servo_id: int, after: int = 0) -> None:
        """Let ``servo_id`` send ``after`` more replies, then go silent (SDK: COMM_RX_TIMEOUT)."""
        with self._lock:
            self._rule(self.servo(servo_id).key).drop_after = after

    def corrupt_replies(self, servo_id: int | None = None, every: int = 1) -> None:
        """Flip the CRC of every ``every``-th reply of ``servo_id`` (None: of all servos)
        (SDK: COMM_RX_CORRUPT)."""
        if every < 1:
            raise ValueError(f"expected every >= 1, got {every}")
        with self._lock:
            key = None if servo_id is None else self.servo(servo_id).key
            rule = self._rule(key)
            rule.corrupt_every, rule.corrupt_count = every, 0

    def delay_replies(
        self, delay: float, servo_id: int | None = None, *, deliver: bool = False
    ) -> None:
        """Hold replies of ``servo_id`` (None: of all servos) an extra ``delay`` [s] of real
        time (past the SDK's ~34 ms timeout: COMM_RX_TIMEOUT).

        ``deliver=False``: the servo answers late, and the next instruction discards a reply
        not yet sent. ``deliver=True``: the servo answered in time and the adapter holds the
        bytes; they reach the host late, possibly while it waits for its next reply."""
        delay = _seconds(delay, "delay")
        with self._lock:
            key = None if servo_id is None else self.servo(servo_id).key
            rule = self._rule(key)
            rule.delay, rule.deliver = delay, deliver

    def set_adapter_latency(self, latency: float) -> None:
        """Every reply from now on reaches the host ``latency`` [s] after the servo sent it."""
        latency = _seconds(latency, "adapter latency")
        with self._lock:
            self.adapter_latency = latency

    def duplicate_replies(self, servo_id: int | None = None, every: int = 1) -> None:
        """Send every ``every``-th reply of ``servo_id`` (None: of all servos) twice, back to
        back (the SDK reads the first; the copy waits in the host's buffer)."""
        if every < 1:
            raise ValueError(f"expected every >= 1, got {every}")
        with self._lock:
            key = None if servo_id is None else self.servo(servo_id).key
            rule = self._rule(key)
            rule.duplicate_every, rule.duplicate_count = every, 0

    def inject_hardware_error(
        self, servo_id: int, error: int | str | HardwareError, after: float | None = None
    ) -> None:
        """Latch a Hardware Error Status bit (``"overload"``, ``HardwareError.OVERHEATING``, a
        mask) now or ``after`` [s] of clock time. Shutdown bits switch torque off."""
        mask = ct.encode_hardware_error(error) if isinstance(error, str) else int(error)
        with self._lock:
            servo = self.servo(servo_id)
            if after is None:
                self.update()
                servo.raise_error(mask)
            else:
                self._scheduled.append((self.clock() + after, servo.key, mask))

    def reboot(self, servo_id: int) -> None:
        """Reboot a servo as the Reboot instruction does: RAM to defaults, torque off, errors
        cleared, the turn count forgotten (outside Position Control Mode)."""
        with self._lock:
            self.update()
            self._boot(self.servo(servo_id), self.clock())

    def power_cycle(self, servo_id: int, after: float | None = None) -> None:
        """A brown-out of ``servo_id`` now or ``after`` [s] of clock time: as :meth:`reboot`
        (the servo cannot tell a power cycle from a reboot; the host sees torque off, RAM at its
        defaults and Present Position back within one turn)."""
        with self._lock:
            servo = self.servo(servo_id)
            if after is None:
                self.update()
                self._boot(servo, self.clock())
            else:
                self._scheduled_boots.append((self.clock() + _seconds(after, "after"), servo.key))

    def inject_noise(self, data: bytes) -> None:
        """Send ``data`` on the line just before the next reply (the SDK must resynchronise)."""
        with self._lock:
            self._noise += bytes(data)

    def clear_faults(self) -> None:
        """Remove reply faults (drops, corruption, delays, duplicates), scheduled errors and
        power cycles, and pending noise. Latched errors stay until a reboot; the adapter
        latency stays (it is the adapter's: set_adapter_latency(0) removes it)."""
        with self._lock:
            self._faults.clear()
            self._scheduled.clear()
            self._scheduled_boots.clear()
            self._noise = b""

    def vanish(self, timeout: float = 2.0) -> None:
        """Close the pty's master side as if the USB adapter were unplugged; the SDK's next
        call raises ``termios.error`` (EIO, from ``clearPort``) or ``serial.SerialException``;
        the SDK catches neither."""
        self._vanish.set()
        if not self._vanished.wait(timeout):
            raise RuntimeError(f"emulator thread did not close {self._port} within {timeout} s")

    # -- the reader thread ----------------------------------------------------------------------

    def _run(self) -> None:
        assert self._master is not None
        master = self._master
        last_byte = time.monotonic()
        while not self._stop.is_set():
            if self._vanish.is_set():
                with self._lock:
                    os.close(master)
                    self._master = None
                    self._out.clear()
                self._vanished.set()
                return
            with self._lock:
                wait = _POLL
                if self._out:
                    wait = max(0.0, min(wait, self._out[0][0] - time.monotonic()))
            try:
                ready, _, _ = select.select([master], [], [], wait)
                data = os.read(master, 4096) if ready else b""
            except OSError:
                data = b""  # EIO while nobody holds the slave open; we keep one, so rare
            wall = time.monotonic()
            with self._lock:
                if data:
                    last_byte = wall
                    self._on_bytes(data, wall)
                elif self._parser.pending and wall - last_byte > INTER_BYTE_TIMEOUT:
                    self._parser.reset()
                self.update()
                due = self._take_due(wall)
            for chunk in due:
                with contextlib.suppress(OSError):
                    os.write(master, chunk)
            self._loops += 1

    def _take_due(self, wall: float) -> list[bytes]:
        """Remove and return the replies due by ``wall`` (time.monotonic()), counting late ones."""
        due = [h for h in self._out if h[0] <= wall]
        self._out = [h for h in self._out if h[0] > wall]
        self.stats.late += sum(1 for h in due if h.seq < self.stats.packets)
        return [h[1] for h in due]

    def _discard_unsent(self, wall: float) -> None:
        """A new packet on the bus: replies still held would collide; bytes the servos had sent
        before it into the adapter still reach the host."""
        self._out = [h for h in self._out if h.kept and h.sent < wall]

    def _line_rate(self) -> int | None:
        """The pty's current speed as set by pyserial [bit/s]; None if termios cannot name it."""
        if self._slave is None:
            return None
        try:
            return _SPEEDS.get(termios.tcgetattr(self._slave)[5])
        except termios.error:
            return None

    def _on_bytes(self, data: bytes, wall: float) -> None:
        for item in self._parser.feed(data):
            if self.wire_timing:
                # The host's bytes reach the servos only as fast as the line carries them, and
                # not before what was on it has gone (a Sync Write delays the Sync Read after it).
                rate = self._line_rate() or self._baudrate
                wall = max(wall, self._bus_free) + len(item.raw) * 10 / rate
                self._bus_free = wall
            if isinstance(item, CorruptPacket):
                self.stats.corrupt_received += 1
                self._discard_unsent(wall)
                self._on_corrupt(item, wall)
            elif not item.is_status:
                self.stats.packets += 1
                self._discard_unsent(wall)
                self.update()
                self._dispatch(item, wall)

    def _listening(self, rate: int | None) -> Iterator[VirtualServo]:
        now = self.clock()
        for servo in self.servos.values():
            if servo.values["Protocol_Type"] != 2 or servo.silent_until > now:
                continue
            if rate is not None and ct.BAUD_RATES[servo.values["Baud_Rate"]] != rate:
                self.stats.ignored_baud += 1
                continue
            yield servo

    def _on_corrupt(self, item: CorruptPacket, wall: float) -> None:
        if not self.reply_to_bad_crc or item.id == BROADCAST_ID:
            return
        for servo in self._listening(self._line_rate()):
            if servo.values["ID"] == item.id:
                self._reply(servo, servo.status_error(ErrorCode.CRC), b"", wall, Instruction.PING)

    def _dispatch(self, pkt: Packet, wall: float) -> None:
        now = self.clock()
        servos = list(self._listening(self._line_rate()))
        by_id = {s.values["ID"]: s for s in servos}
        inst, p = pkt.instruction, pkt.params
        if pkt.id == BROADCAST_ID:
            targets = servos
        else:
            target = by_id.get(pkt.id)
            targets = [target] if target is not None else []
        if inst in (
            Instruction.SYNC_READ,
            Instruction.FAST_SYNC_READ,
            Instruction.SYNC_WRITE,
            Instruction.BULK_READ,
            Instruction.FAST_BULK_READ,
            Instruction.BULK_WRITE,
        ):
            if pkt.id == BROADCAST_ID:
                self._group(pkt, by_id, now, wall)
            return
        for servo in targets:
            servo.last_rx = now
        if inst == Instruction.PING:
            for servo in sorted(targets, key=lambda s: s.values["ID"]):
                v = servo.values
                params = to_raw(v["Model_Number"], 2) + bytes((v["Firmware_Version"],))
                self._reply(servo, servo.status_error(), params, wall, inst)
            return
        for servo in targets:
            error, params = self._single(servo, inst, p, now)
            if pkt.id != BROADCAST_ID:
                self._reply(servo, servo.status_error(error), params, wall, inst)
            if inst == Instruction.REBOOT and error == 0:
                self.update()
                self._boot(servo, self.clock())

    def _single(self, servo: VirtualServo, inst: int, p: bytes, now: float) -> tuple[int, bytes]:
        """Run one unicast-style instruction; returns (error code, reply params)."""
        try:
            if inst == Instruction.READ:
                if len(p) != 4:
                    raise RefusedError(ErrorCode.DATA_LENGTH)
                return 0, servo.read(p[0] | p[1] << 8, p[2] | p[3] << 8, now)
            if inst == Instruction.WRITE:
                if len(p) < 3:
                    raise RefusedError(ErrorCode.DATA_LENGTH)
                servo.write(p[0] | p[1] << 8, p[2:], now)
            elif inst == Instruction.REG_WRITE:
                if len(p) < 3:
                    raise RefusedError(ErrorCode.DATA_LENGTH)
                servo.check_write(p[0] | p[1] << 8, p[2:])
                servo.registered = (p[0] | p[1] << 8, bytes(p[2:]))
            elif inst == Instruction.ACTION:
                if servo.registered is None:
                    raise RefusedError(ErrorCode.INSTRUCTION)  # "Action without Reg Write"
                address, data = servo.registered
                servo.registered = None
                servo.write(address, data, now)
            elif inst == Instruction.REBOOT:
                pass  # booted by the caller after the status packet is queued
            elif inst == Instruction.FACTORY_RESET:
                if len(p) != 1 or p[0] not in (0x01, 0x02, 0xFF):
                    raise RefusedError(ErrorCode.DATA_RANGE)
                servo.factory_reset(p[0], now)
                servo.silent_until = now + self.boot_silence
                self.stats.boots += 1
            elif inst == Instruction.CLEAR:
                if bytes(p) != b"\x01\x44\x58\x4c\x22":
                    raise RefusedError(ErrorCode.DATA_RANGE)
                servo.clear_multi_turn()
            else:
                raise RefusedError(ErrorCode.INSTRUCTION)
        except RefusedError as refused:
            return int(refused.code), b""
        return 0, b""

    def _group(
        self, pkt: Packet, by_id: Mapping[int, VirtualServo], now: float, wall: float
    ) -> None:
        """Sync/bulk read and write (always broadcast)."""
        inst, p = pkt.instruction, pkt.params
        if inst in (Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ):
            # Older firmware does not know the instruction: it ignores the packet entirely.
            by_id = {i: s for i, s in by_id.items() if s.has_fast_read}
        requests: list[tuple[int, int, int, bytes]] = []  # (id, address, length, data)
        if inst in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ, Instruction.SYNC_WRITE):
            if len(p) < 4:
                return
            address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
            rest = p[4:]
            if inst == Instruction.SYNC_WRITE:
                step = 1 + length
                requests = [
                    (rest[i], address, length, bytes(rest[i + 1 : i + step]))
                    for i in range(0, len(rest) - step + 1, step)
                ]
            else:
                requests = [(sid, address, length, b"") for sid in rest]
        else:
            i = 0
            while i + 5 <= len(p):
                sid, address, length = p[i], p[i + 1] | p[i + 2] << 8, p[i + 3] | p[i + 4] << 8
                data = bytes(p[i + 5 : i + 5 + length]) if inst == Instruction.BULK_WRITE else b""
                requests.append((sid, address, length, data))
                i += 5 + (length if inst == Instruction.BULK_WRITE else 0)
        for sid, *_ in requests:
            if sid in by_id:
                by_id[sid].last_rx = now
        if inst in (Instruction.SYNC_WRITE, Instruction.BULK_WRITE):
            for sid, address, _, data in requests:
                if sid in by_id:
                    self._single(by_id[sid], Instruction.WRITE, to_raw(address, 2) + data, now)
            return
        results = []
        for sid, address, length, _ in requests:
            servo = by_id.get(sid)
            if servo is None or servo.values["Status_Return_Level"] < 1:
                results.append((sid, None, 0, b""))
                continue
            error, data = self._single(
                servo, Instruction.READ, to_raw(address, 2) + to_raw(length, 2), now
            )
            results.append((sid, servo, error, data))
        if inst in (Instruction.SYNC_READ, Instruction.BULK_READ):
            for _, servo, error, data in results:
                if servo is not None:
                    self._reply(servo, servo.status_error(error), data, wall, inst)
        else:
            self._fast_reply(results, [r[2] for r in requests], wall)

    # -- replies ---------------------------------------------------------------------------------

    def _faults_for(self, servo: VirtualServo) -> tuple[bool, bool, float]:
        """(drop, corrupt, extra delay [s]) for the next reply of ``servo``; counts it."""
        drop = corrupt = False
        delay = 0.0
        for key in (servo.key, None):
            rule = self._faults.get(key)
            if rule is None:
                continue
            if key is not None and rule.drop_after is not None:
                if rule.drop_after <= 0:
                    drop = True
                else:
                    rule.drop_after -= 1
            if rule.corrupt_every:
                rule.corrupt_count += 1
                if rule.corrupt_count % rule.corrupt_every == 0:
                    corrupt = True
            delay = max(delay, rule.delay)
        return drop, corrupt, delay

    def _reply_extras(self, servo: VirtualServo) -> tuple[bool, bool]:
        """(duplicate, deliver) for the next reply of ``servo``; counts it for duplication.
        ``deliver`` is that of the rule giving the longest delay."""
        duplicate = deliver = False
        longest = 0.0
        for key in (servo.key, None):
            rule = self._faults.get(key)
            if rule is None:
                continue
            if rule.duplicate_every:
                rule.duplicate_count += 1
                duplicate |= rule.duplicate_count % rule.duplicate_every == 0
            if rule.delay > longest:
                longest, deliver = rule.delay, rule.deliver
        return duplicate, deliver

    def _release_time(self, servo: VirtualServo, nbytes: int, wall: float, delay: float) -> float:
        """When the reply's last byte has left the servo (time.monotonic())."""
        t = wall + delay
        if self.wire_timing:
            start = max(t, max((h.sent for h in self._out), default=t))
            rate = ct.BAUD_RATES[servo.values["Baud_Rate"]]
            delay_s = servo.values["Return_Delay_Time"] * ct.RETURN_DELAY_UNIT_S
            t = start + delay_s + nbytes * 10 / rate  # 10 bits per byte: start, 8 data, stop
            self._bus_free = max(self._bus_free, t)
        return t

    def _queue(
        self, servo: VirtualServo, data: bytes, wall: float, delay: float, duplicate: bool,
        deliver: bool,
    ) -> None:  # fmt: skip
        """Put one reply on its way: held by the servo (``delay``, unless ``deliver``) or by the
        adapter (``delay`` if ``deliver``, plus the adapter latency)."""
        if duplicate:
            data += data
            self.stats.duplicated += 1
        sent = self._release_time(servo, len(data), wall, 0.0 if deliver else delay)
        release = sent + (delay if deliver else 0.0) + self.adapter_latency
        kept = deliver or self.adapter_latency > 0
        if kept:
            # Through the adapter bytes stay in order: nothing overtakes a reply held there.
            release = max(release, max((h[0] for h in self._out), default=release))
        self._send(data, release, sent, kept)

    def _send(
        self, data: bytes, release: float, sent: float | None = None, kept: bool = False
    ) -> None:
        if self._noise:
            data, self._noise = self._noise + data, b""
        sent = release if sent is None else sent
        self._out.append(_Held(release, data, sent, kept, self.stats.packets))
        self._out.sort(key=lambda item: item[0])
        self.stats.replies += 1

    def _reply(
        self, servo: VirtualServo, error: int, params: bytes, wall: float, inst: int
    ) -> None:
        level = servo.values["Status_Return_Level"]
        if inst != Instruction.PING and (
            level == 0 or (level == 1 and inst not in READ_INSTRUCTIONS)
        ):
            return
        drop, corrupt, delay = self._faults_for(servo)
        if drop:
            self.stats.dropped += 1
            return
        duplicate, deliver = self._reply_extras(servo)
        data = status_packet(servo.values["ID"], error, params)
        if corrupt:
            data = data[:-1] + bytes((data[-1] ^ 0xFF,))
            self.stats.corrupted += 1
        self._queue(servo, data, wall, delay, duplicate, deliver)

    def _fast_reply(
        self,
        results: Sequence[tuple[int, VirtualServo | None, int, bytes]],
        lengths: Sequence[int],
        wall: float,
    ) -> None:
        entries: list[tuple[int, int, bytes]] = []
        cut: int | None = None  # byte offset of the first empty slot
        corrupt_any = False
        delay = 0.0
        offset = 8  # header(4) + id + len(2) + instruction
        for (sid, servo, error, data), length in zip(results, lengths, strict=True):
            drop = True
            if servo is not None:
                drop, corrupt, d = self._faults_for(servo)
                corrupt_any |= corrupt and not drop
                delay = max(delay, 0.0 if drop else d)
            if drop and cut is None:
                cut = offset
            # A refused read still fills its slot, padded to the requested length.
            block = bytes(data).ljust(length, b"\0")[:length]
            entries.append((sid, 0 if servo is None else servo.status_error(error), block))
            offset += length + 4
        if cut == 8:
            self.stats.dropped += 1
            return  # the first servo starts the packet; without it the bus stays silent
        data = fast_read_status(entries)
        if cut is not None:
            data = data[:cut]  # the master waits for the rest and reports a short packet
            self.stats.dropped += 1
        elif corrupt_any:
            data = data[:-1] + bytes((data[-1] ^ 0xFF,))
            self.stats.corrupted += 1
        first = next(s for _, s, *_ in results if s is not None)
        duplicate, deliver = self._reply_extras(first)
        self._queue(first, data, wall, delay, duplicate, deliver)


# --- command line ------------------------------------------------------------------------------


def serve(
    servos: Sequence[ServoSpec] | None = None,
    *,
    baudrate: int = 1_000_000,
    wire_timing: bool = False,
    plant: Plant | None = None,
    note: str = "",
    out: IO[str] | None = None,
    stop: threading.Event | None = None,
    adapter_latency: float = 0.0,
    boot_silence: float = 0.0,
    setup: Callable[[Emulator], None] | None = None,
    control: bool = False,
    inp: IO[str] | None = None,
) -> int:
    """Run an emulator until Ctrl-C (or ``stop`` is set); prints the pty path first, then one
    line describing the servos (``note`` appended, e.g. what moves them).

    ``setup(emu)`` runs before the first line is printed (fault injection from flags). With
    ``control`` the commands of :func:`control_command` are read from ``inp`` (stdin), one a
    line, each answered with one JSON line on ``out``; ``quit`` or the end of ``inp`` stops.
    """
    out = out if out is not None else sys.stdout
    stop = stop or threading.Event()
    with Emulator(
        servos, baudrate=baudrate, wire_timing=wire_timing, plant=plant,
        adapter_latency=adapter_latency, boot_silence=boot_silence,
    ) as emu:  # fmt: skip
        if setup is not None:
            setup(emu)
        desc = ", ".join(f"{s.values['ID']}: {s.spec.name}" for s in emu.servos.values())
        how = "commands on stdin, quit to stop" if control else "Ctrl-C to stop"
        print(emu.port, file=out, flush=True)
        print(f"emulating {desc} at {baudrate} bps on {emu.port}{note}; {how}",
              file=out, flush=True)  # fmt: skip
        with contextlib.suppress(KeyboardInterrupt):
            if control:
                return control_loop(emu, inp if inp is not None else sys.stdin, out, stop)
            while not stop.wait(0.2):
                pass
    return 0


# --- the control channel -----------------------------------------------------------------------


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


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim.emulator ...``: the same as ``gimbal emulate ...``."""
    from controller.cli import main as gimbal

    return gimbal(["emulate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
