"""An IMU on a serial port, read in a background thread that stamps each frame on arrival.

Usage::

    with SerialImu("bno08x-rvc", "/dev/ttyUSB1") as imu:   # opens, waits for the first frame
        reading = imu.latest()            # ImuReading(q, t, index): q in the sensor's frame
        age = imu.clock() - reading.t     # [s] since its last byte arrived
        imu.check()                       # ImuError if silent for 100 ms, or the port is gone

One thread per sensor, in the caller's process; the caller takes the latest reading (a swap of
one reference). The thread's stamp is ``clock()`` right after the read that completed the
frame: a frame waits in the USB adapter and the kernel before that, so ``t`` is late by their
latency, never early, but also by however long the caller's thread keeps the interpreter (the
GIL) from it: a run on hardware reads the IMU in a process of its own instead
(:class:`controller.imu.process.ImuProcess`, this thread inside);
this one is for a caller with a clock of its own (the simulation's lockstep,
:mod:`sim.imu_sim`) or nothing faster to do.

Sensors (``SENSORS``): ``bno08x-rvc`` streams by itself (:mod:`controller.imu.rvc`); ``bno055``
is asked (:mod:`controller.imu.bno055`): CONFIG mode, then NDOF fusion, then its quaternion
polled at 100 Hz, a bus over-run answer resent (counted in ``stats.retries``).

What the thread sees go wrong (the port vanishing, the BNO055 not answering its chip id) is
kept and raised by ``check()`` in the caller's thread, as an ``ImuError`` naming the port.
"""

from __future__ import annotations

import math
import os
import select
import termios
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

import serial

from controller import scalar
from controller.errors import ImuError
from controller.imu import bno055, rvc

__all__ = [
    "SENSORS",
    "SILENCE_S",
    "ImuReading",
    "ImuSensor",
    "SerialImu",
    "Wire",
    "open_port",
    "port_gone",
]

SENSORS = ("bno08x-rvc", "bno055")
#: A sensor that sends nothing for this long stops a run [s] (it streams at 100 Hz).
SILENCE_S = 0.1
#: How long opening waits for the first frame [s] (the BNO08x needs ~0.5 s after power-up).
FIRST_FRAME_S = 2.0
#: The BNO055's poll period [s]: its fusion output rate.
BNO055_PERIOD_S = 0.01
#: How long a BNO055 request waits for its reply [s], and how often it is sent in all.
BNO055_REPLY_S = 0.05
BNO055_ATTEMPTS = 5
#: A BNO055's calibration status is read every this many quaternion polls (twice a second).
BNO055_CALIB_EVERY = 50
#: How often a waiting reader looks whether it is to stop [s].
_WAKE_S = 0.02
_QUATERNION_REQUEST = bno055.read_request(bno055.QUATERNION, 8)
_CALIB_REQUEST = bno055.read_request(bno055.CALIB_STAT, 1)


@dataclass(frozen=True, slots=True)
class ImuReading:
    """The sensor's orientation q (w, x, y, z) in its own reference frame, the ``clock()`` time
    [s] its last byte arrived, and its index (the frame counter: RVC's, or the reads taken)."""

    q: scalar.Quat
    t: float
    index: int


class ImuSensor(Protocol):
    """What a run needs of an IMU: the latest reading, the time in its clock, a health check,
    and what went wrong along the way."""

    name: str

    def clock(self) -> float: ...

    def latest(self) -> ImuReading | None: ...

    def check(self) -> None: ...

    def problems(self) -> str: ...

    #: A BNO055's CALIB_STAT byte (None: none read, or a sensor without one).
    calibration: int | None


Stats = rvc.RvcStats | bno055.Bno055Stats


class _Health:
    """What both readers share: their settings (see :class:`SerialImu`), their use as a context
    manager (``open``, ``close``), and what they judge alike from their latest reading, fault
    and parser counts: the health check, the problems worth a user's attention, and what a
    silence means."""

    def __init__(
        self,
        sensor: str,
        port: str,
        *,
        baudrate: int | None,
        clock: Callable[[], float],
        silence: float,
        first_frame: float,
        poll_period: float,
    ) -> None:
        if sensor not in SENSORS:
            raise ImuError(f"IMU sensor {sensor!r}: expected one of {', '.join(SENSORS)}")
        self.sensor, self.port = sensor, port
        self.name = f"{sensor} on {port}"
        self.baudrate = baudrate or (rvc.BAUDRATE if sensor == "bno08x-rvc" else bno055.BAUDRATE)
        self.clock = clock
        self.silence, self.first_frame = silence, first_frame
        self.poll_period = poll_period
        #: A BNO055's CALIB_STAT byte as last read (None: not yet, or a BNO08x, which has
        #: none); ``bno055.calibration_status`` spells it out.
        self.calibration: int | None = None
        self._latest: ImuReading | None = None
        self._frames = 0
        self._error: str | None = None
        self._opened = 0.0
        # When a reader that fell behind took the newest again (ImuProcess): a silence is
        # judged from then, not from the last reading it could take before.
        self._resumed = -math.inf

    def open(self) -> None:  # each reader has its own
        raise NotImplementedError

    def close(self) -> None:  # each reader has its own
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def stats(self) -> Stats:  # each reader has its own
        raise NotImplementedError

    def check(self) -> None:
        """ImuError if the reader met a fault, or the last frame is older than ``silence``."""
        if self._error is not None:
            raise ImuError(f"IMU {self.name}: {self._error}")
        reading = self._latest
        since = self.clock() - max(
            reading.t if reading is not None else self._opened, self._resumed
        )
        if since > self.silence:
            raise ImuError(f"IMU {self.name}: {self._silent_for(since)}")

    def problems(self) -> str:
        """What the parser counted that a user should hear of ('' when nothing)."""
        return self.stats.problems()

    def _silent_for(self, seconds: float) -> str:
        if self._error is not None:
            return self._error
        seen = self.stats.bytes
        if self._latest is None and seen == 0:
            what = (
                "no bytes at all: check the wiring (the sensor's TX to the adapter's RX), its "
                "power (3.3 V), and for a BNO08x that PS0 is high and PS1 low (RVC mode)"
                if self.sensor == "bno08x-rvc"
                else "no bytes at all: check the wiring (TX to RX both ways), its power (3.3 V), "
                "and that PS1 is high, PS0 low (UART mode)"
            )
        elif self._latest is None:
            problems = self.problems() or "no valid frame"
            what = (
                f"{seen} bytes but no valid frame ({problems}): a wrong baud rate (it sends at "
                f"{self.baudrate}), or another sensor or mode on the port"
            )
        else:
            problems = self.problems()
            what = "silent" + (f" (before that: {problems})" if problems else "")
        return f"{what} for {seconds * 1000:.0f} ms"


class SerialImu(_Health):
    """A ``SENSORS`` sensor on ``port`` (see the module docstring). ``clock`` stamps arrivals
    (default ``time.monotonic``); ``silence`` [s] is how long a quiet sensor is trusted;
    ``poll_period`` [s] paces a BNO055's reads (its fusion's 100 Hz; 0 for as fast as it
    answers, as an emulator in lockstep with a simulation wants). The reader process drives
    a BNO055's start-up and polls itself (:meth:`start_fusion`, :meth:`poll_once`)."""

    def __init__(
        self,
        sensor: str,
        port: str,
        *,
        baudrate: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        silence: float = SILENCE_S,
        first_frame: float = FIRST_FRAME_S,
        poll_period: float = BNO055_PERIOD_S,
    ) -> None:
        super().__init__(
            sensor,
            port,
            baudrate=baudrate,
            clock=clock,
            silence=silence,
            first_frame=first_frame,
            poll_period=poll_period,
        )
        self.rvc = rvc.RvcParser() if sensor == "bno08x-rvc" else None
        self.bno055 = bno055.ResponseParser() if sensor == "bno055" else None
        self._consumed = 0  # bytes read and parsed, their frames taken
        self._polls = self._index = 0  # a BNO055's polls since its fusion started, readings
        self._stop = threading.Event()
        self._arrived = threading.Condition()
        self._serial: serial.Serial | None = None
        self._thread: threading.Thread | None = None

    # --- the caller's side ---------------------------------------------------------------------

    def open(self) -> None:
        """Open the port, start the thread, wait for the first frame (ImuError if none within
        ``first_frame`` seconds; 0: do not wait, for a caller that sends the first itself)."""
        self._serial = open_port(self.name, self.port, self.baudrate)
        self._opened = self.clock()
        self._thread = threading.Thread(target=self._run, name=f"imu {self.port}", daemon=True)
        self._thread.start()
        if self.first_frame > 0 and not self.wait_for(1, self.first_frame):
            self.close()
            raise ImuError(f"IMU {self.name}: {self._silent_for(self.first_frame)}")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._serial is not None:
            self._serial.close()

    def latest(self) -> ImuReading | None:
        return self._latest

    @property
    def frames(self) -> int:
        """Readings taken since the port opened."""
        return self._frames

    def wait_for(self, count: int, timeout: float) -> bool:
        """Block until ``count`` readings have arrived since opening, at most ``timeout`` [s]
        of real time: True if they did."""
        return self._wait(lambda: self._frames >= count, timeout)

    def wait_consumed(self, count: int, timeout: float) -> bool:
        """Block until ``count`` bytes have been read and parsed (their frames taken), at most
        ``timeout`` [s] of real time: True if they were. For lockstep with an emulator."""
        return self._wait(lambda: self._consumed >= count, timeout)

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._arrived:
            while not done() and self._error is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    break
                self._arrived.wait(left)
            return done()

    @property
    def fault(self) -> str | None:
        """What the thread met that ended it (the port gone, no BNO055), or None."""
        return self._error

    @property
    def stats(self) -> Stats:
        """The parser's counts (bytes, frames or replies, what was skipped)."""
        parser = self.rvc if self.rvc is not None else self.bno055
        assert parser is not None
        return parser.stats

    # --- the thread ----------------------------------------------------------------------------

    def _emit(self, readings: list[ImuReading], consumed: int = 0) -> None:
        """Publish ``readings`` (oldest first) and ``consumed`` more bytes parsed: one lock."""
        with self._arrived:
            if readings:
                self._latest = readings[-1]
                self._frames += len(readings)
            self._consumed += consumed
            self._arrived.notify_all()

    def _fail(self, what: str) -> None:
        with self._arrived:
            self._error = what
            self._arrived.notify_all()

    def _run(self) -> None:
        port = self._serial
        assert port is not None
        try:
            wire = Wire(port)
            if self.rvc is not None:
                self._stream(wire, self.rvc)
            else:
                self._poll(wire)
        except (serial.SerialException, OSError) as error:
            if not self._stop.is_set():
                self._fail(port_gone(error))
        except ImuError as error:
            self._fail(str(error))

    def _stream(self, wire: Wire, parser: rvc.RvcParser) -> None:
        clock = self.clock
        while not self._stop.is_set():
            data = wire.read(_WAKE_S)
            if data:
                t = clock()  # right after the read that completed them
                self._emit([ImuReading(f.q, t, f.index) for f in parser.feed(data)], len(data))

    def _poll(self, wire: Wire) -> None:
        """BNO055: check the chip, start NDOF fusion, then read the quaternion at 100 Hz."""
        self.start_fusion(wire)
        next_poll = time.monotonic()
        while not self._stop.is_set():
            reading = self.poll_once(wire)
            if reading is not None:
                self._emit([reading])
            next_poll += self.poll_period
            pause = next_poll - time.monotonic()
            if pause > 0:
                self._stop.wait(pause)
            else:
                next_poll = time.monotonic()  # late: poll now, no burst to catch up

    def start_fusion(self, wire: Wire) -> None:
        """BNO055: its chip id checked, CONFIG mode, then NDOF fusion (ImuError naming what
        answered, or that nothing did)."""
        try:
            chip = self._transact(wire, bno055.read_request(bno055.CHIP_ID, 1), 1)
        except ImuError as error:
            parser = self.bno055
            assert parser is not None
            raise ImuError(
                f"no BNO055 answers: {error}; {parser.stats.bytes} bytes came back: check the "
                "wiring (TX to RX both ways), its power (3.3 V), that PS1 is high and PS0 low "
                f"(UART mode), and the baud rate ({self.baudrate})"
            ) from None
        if chip is None or chip[0] != bno055.CHIP_ID_VALUE:
            seen = f"{chip[0]:#04x}" if chip else "nothing"
            raise ImuError(f"not a BNO055: its chip id reads {seen}, expected 0xa0")
        self._transact(wire, bno055.write_request(bno055.OPR_MODE, bytes([bno055.CONFIG_MODE])))
        time.sleep(bno055.TO_CONFIG_S)
        self._transact(wire, bno055.write_request(bno055.OPR_MODE, bytes([bno055.NDOF_MODE])))
        time.sleep(bno055.FROM_CONFIG_S)
        self._polls = 0

    def poll_once(self, wire: Wire) -> ImuReading | None:
        """BNO055, fusion started: one poll of its quaternion (and, every
        ``BNO055_CALIB_EVERY`` polls, of its calibration status), stamped on arrival; None
        while the fusion has no output yet (zeros). ImuError if it stops answering."""
        if self._polls % BNO055_CALIB_EVERY == 0:  # how far its own calibration has come
            status = self._transact(wire, _CALIB_REQUEST, 1)
            if status is not None:
                self.calibration = status[0]
        self._polls += 1
        data = self._transact(wire, _QUATERNION_REQUEST, 8)
        if data is None:
            return None
        try:
            q = bno055.quaternion_from(data)
        except ValueError:
            return None  # fusion not running yet: zeros
        self._index += 1
        return ImuReading(q, self.clock(), self._index)

    def _transact(self, wire: Wire, request: bytes, length: int | None = None) -> bytes | None:
        """Send ``request``, return a read's data (``length`` bytes) or None for a write's
        success; resend on a bus over-run or no reply. ImuError after ``BNO055_ATTEMPTS``."""
        parser = self.bno055
        assert parser is not None
        parser.expect = length
        seen: list[str] = []
        for attempt in range(BNO055_ATTEMPTS):
            if self._stop.is_set():
                return None
            if attempt:
                parser.stats.retries += 1
            parser.clear()
            wire.send(request)  # what is still in the input (a late reply) is dropped first
            deadline = time.monotonic() + BNO055_REPLY_S
            while (left := deadline - time.monotonic()) > 0:
                replies = parser.feed(wire.read(min(left, _WAKE_S)))
                if not replies:
                    continue
                reply = replies[0]
                if reply.data is not None and length is not None:
                    return reply.data
                if length is None and reply.status == bno055.STATUS_WRITE_SUCCESS:
                    return None
                seen.append(bno055.STATUS.get(reply.status, f"status {reply.status:#04x}"))
                break
            else:
                seen.append("no reply")
        what = "read" if length is not None else "write"
        raise ImuError(
            f"a {what} at register {request[2]:#04x} failed {BNO055_ATTEMPTS} times "
            f"({', '.join(seen)})"
        )


def open_port(name: str, port: str, baudrate: int) -> serial.Serial:
    """``port`` opened and set to ``baudrate``, 8N1 (pyserial); ImuError naming ``name``."""
    try:
        return serial.Serial(port, baudrate, timeout=0.02)
    except (serial.SerialException, OSError, ValueError) as error:
        raise ImuError(f"IMU {name}: cannot open the port: {error}") from None


def port_gone(error: BaseException) -> str:
    """What a read that failed on an open port means, for the fault's message."""
    return f"the port is gone ({error}): unplugged, or the sensor lost power?"


class Wire:
    """A serial port's descriptor, read and written directly: a wake-up per arrival, one read.

    Why not pyserial's ``read()``: a loop reading ``read(max(1, in_waiting))`` wakes for a
    frame's first byte, reads it, then reads the rest, each time with a ``select()``, an ioctl
    and a timeout object. A reader woken 100 times a second from a cold cache pays for every
    line it runs: this way a BNO08x frame costs the reader's thread ~100 us of a core instead
    of ~165 (measured on this VM). pyserial still opens and configures the port."""

    def __init__(self, port: serial.Serial) -> None:
        self.port = port
        self.fd = port.fileno()
        self._poller = select.poll()
        self._poller.register(self.fd, select.POLLIN)

    def read(self, timeout: float) -> bytes:
        """What has arrived, waiting up to ``timeout`` [s] for something (b"" if nothing came).
        SerialException if the port is readable yet gives nothing: it is gone."""
        if not self._poller.poll(timeout * 1000.0):
            return b""
        return self.take()

    def take(self, size: int = 4096) -> bytes:
        """What has arrived, at most ``size`` bytes, once the port was seen readable (b"" if
        it was not after all). SerialException if it is readable yet gives nothing: gone."""
        try:
            data = os.read(self.fd, size)
        except BlockingIOError:  # pyserial opens it non-blocking; someone else took the bytes
            return b""
        if not data:
            raise serial.SerialException("readable, but it gives no data")
        return data

    def send(self, request: bytes) -> None:
        """Drop what is waiting in the input (a late reply to an earlier request), then write.
        Directly, as pyserial's ``write`` would, without the ``select()`` it adds after."""
        termios.tcflush(self.fd, termios.TCIFLUSH)
        written, deadline = 0, time.monotonic() + BNO055_REPLY_S
        while written < len(request):  # all at once, unless the output queue is full
            try:
                written += os.write(self.fd, request[written:])
            except BlockingIOError:  # pyserial opens it non-blocking
                if time.monotonic() > deadline:
                    raise serial.SerialException("it takes no bytes") from None
                select.select([], [self.fd], [], _WAKE_S)
