"""An IMU read in a process of its own: what a run on hardware uses.

Usage (as :class:`controller.imu.SerialImu`)::

    with ImuProcess("bno08x-rvc", "/dev/ttyUSB1") as imu:   # starts it, waits for a frame
        reading = imu.latest()            # ImuReading(q, t, index), t on CLOCK_MONOTONIC
        imu.check()                       # ImuError if silent for 100 ms, the port or it gone

Why a process: a reader thread shares the interpreter with the control loop. It stamps a frame
when it gets the interpreter back, late by whatever else holds it (the web view's or a video's
rendering, a garbage collection), and each of its wake-ups (every frame of a BNO08x at 100 Hz;
a BNO055's poll, its reply, its pacing) takes the GIL from the loop and gives it back. Here the
port is read by a child, ``python -m controller.imu.process``, and the loop's side is a look at
a counter in shared memory a tick (:class:`_News`, ~0.2 us for ``latest()``) and a read of the
pipe when it moved: no lock, no shared interpreter, no system call on a tick without news.

What the child does, by sensor: a BNO08x streams, so the child only stamps each read's bytes
and forwards them (``_forward``), and this side parses them with the same
:class:`controller.imu.rvc.RvcParser` the thread uses: a wake-up of the child runs a few lines
(~60 us of a core a frame on this VM, where every wake-up meets a cold cache; with the parser
and a thread there it was ~100). A BNO055 is asked, with retries, pacing and its calibration
status: the child runs :class:`SerialImu`'s start-up and polls in its one thread (``_ask``) and
forwards the readings (~150 us of a core a poll, two wake-ups: the request's, the reply's).
On a host with a core to spare that core is the child's.

The wire between them: the child stamps on arrival with ``time.monotonic`` (CLOCK_MONOTONIC,
one clock for every process of the machine, so its stamps are in the parent's clock) and writes
to its stdout records of a 2-byte length, a kind and the payload; each record is one
``write()`` of at most ``PIPE_BUF`` bytes, which a pipe delivers whole. Kinds: ``O`` the port is
open; ``B`` a BNO08x's bytes as read, after their stamp; ``R`` a BNO055 reading (t, q, index)
with the parser's counts; ``S`` a BNO055's counts alone (a poll that brought no reading:
garbage, a wrong baud rate); ``C`` a BNO055's calibration status byte, when it changes; ``F``
the reader's fault (the port gone, no BNO055); ``E`` a whole error message (the port would
not open). A full pipe (a parent that stopped reading) drops records rather than stall the
child's stamps: the parent wants the newest reading. The child counts what it dropped
(:class:`_News`), and the parent then passes over what the pipe held, stale by then (see
``_drain``).

Its end: the child stops when its stdin closes, which ``close()`` does and the parent's death
does too: no orphan keeps the port. It runs in a process group of its own, so a Ctrl-C at the
terminal reaches the parent alone: the run stops deliberately, then closes the IMU.
"""

from __future__ import annotations

import contextlib
import dataclasses
import mmap
import os
import select
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import serial

from controller.errors import ImuError
from controller.imu import bno055, rvc
from controller.imu.reader import (
    BNO055_PERIOD_S,
    FIRST_FRAME_S,
    SILENCE_S,
    ImuReading,
    SerialImu,
    Stats,
    Wire,
    _Health,
    open_port,
    port_gone,
)

__all__ = ["STARTUP_S", "ImuProcess", "main"]

#: How long the child may take to start and open its port [s] (an interpreter's start and
#: imports: ~0.2 s on a quiet laptop, seconds on a loaded one).
STARTUP_S = 15.0
#: How long ``close()`` waits for the child to stop before it is killed [s].
STOP_S = 2.0

_HEADER = struct.Struct("<HB")  # payload length, kind
_READING = struct.Struct("<5dq")  # t, w, x, y, z, index
_STAMP = struct.Struct("<d")  # t, before a BNO08x's bytes
#: A BNO08x's bytes per record at most: a record is one write of at most PIPE_BUF (4096).
_CHUNK = 4096 - _HEADER.size - _STAMP.size
_COUNTS = 8  # the parser's counts, padded: RvcStats has 5, Bno055Stats 6
_STATS = struct.Struct(f"<{_COUNTS}q")


def _record(kind: bytes, payload: bytes) -> bytes:
    return _HEADER.pack(len(payload), kind[0]) + payload


def _counts(stats: Stats) -> bytes:
    names = _FIELDS.get(type(stats))
    if names is None:
        names = _FIELDS[type(stats)] = tuple(f.name for f in dataclasses.fields(stats))
    values = [getattr(stats, name) for name in names]
    return _STATS.pack(*values, *([0] * (_COUNTS - len(values))))


_FIELDS: dict[type, tuple[str, ...]] = {}  # a stats class's field names, looked up once


class ImuProcess(_Health):
    """A ``SENSORS`` sensor on ``port``, read by :class:`SerialImu` in a child process (see the
    module docstring); the same arguments, on ``time.monotonic``."""

    def __init__(
        self,
        sensor: str,
        port: str,
        *,
        baudrate: int | None = None,
        silence: float = SILENCE_S,
        first_frame: float = FIRST_FRAME_S,
        poll_period: float = BNO055_PERIOD_S,
    ) -> None:
        super().__init__(
            sensor,
            port,
            baudrate=baudrate,
            clock=time.monotonic,  # the child's stamps: CLOCK_MONOTONIC is every process's
            silence=silence,
            first_frame=first_frame,
            poll_period=poll_period,
        )
        # A BNO08x's bytes come raw and are parsed here; a BNO055's readings come parsed.
        self._rvc = rvc.RvcParser() if sensor == "bno08x-rvc" else None
        self._stats: Stats = self._rvc.stats if self._rvc is not None else bno055.Bno055Stats()
        # The counts a record carries of them (the rest of its slots is padding).
        self._stat_count = len(dataclasses.fields(self._stats))
        self._open_error: str | None = None
        self._is_open = False
        self._proc: subprocess.Popen[bytes] | None = None
        self._fd = -1
        self._buffer = b""
        self._closing = False
        self._poller: select.poll | None = None
        self._news: _News | None = None
        self._news_seen = self._dropped_seen = 0

    # --- the parent's side ---------------------------------------------------------------------

    def open(self) -> None:
        """Start the child, wait for its port to open and for the first frame (ImuError if
        either fails; ``first_frame`` 0: do not wait for a frame)."""
        command = [
            sys.executable,
            "-m",
            "controller.imu.process",
            self.sensor,
            self.port,
            str(self.baudrate),
            repr(self.poll_period),
        ]
        self._news, self._news_seen, self._dropped_seen = _News.create(), 0, 0
        try:
            self._proc = subprocess.Popen(
                [*command, str(self._news.fd)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                process_group=0,  # the terminal's Ctrl-C is the parent's to handle
                pass_fds=(self._news.fd,),
            )
        except BaseException:
            self.close()  # the counter's memory too
            raise
        assert self._proc.stdout is not None
        self._fd = self._proc.stdout.fileno()
        os.set_blocking(self._fd, False)
        # For the waits (the ticks look at the news counter instead).
        self._poller = select.poll()
        self._poller.register(self._fd, select.POLLIN)
        try:
            if not self._wait(lambda: self._is_open or self._gone(), STARTUP_S):
                raise ImuError(
                    f"IMU {self.name}: its reader process did not start in {STARTUP_S:g} s"
                )
            if self._open_error is not None:
                raise ImuError(self._open_error)
            if self._error is not None:
                raise ImuError(f"IMU {self.name}: {self._error}")
            if self.first_frame > 0 and not self.wait_for(1, self.first_frame):
                raise ImuError(f"IMU {self.name}: {self._silent_for(self.first_frame)}")
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop the child (its stdin closed: it closes the port and ends), killed if it will not."""
        proc, self._proc = self._proc, None
        news, self._news = self._news, None
        if news is not None:
            news.close()
        if proc is None:
            return
        self._closing = True
        assert proc.stdin is not None and proc.stdout is not None
        with contextlib.suppress(OSError):  # it is gone already
            proc.stdin.close()
        try:
            proc.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()

    @property
    def pid(self) -> int | None:
        """The child's process id (None when not running)."""
        return self._proc.pid if self._proc is not None else None

    @property
    def frames(self) -> int:
        """Readings taken since the port opened."""
        self._drain()
        return self._frames

    @property
    def stats(self) -> Stats:
        """The parser's counts: a BNO08x's as of the bytes taken, a BNO055's as of the child's
        last record."""
        return self._stats

    def latest(self) -> ImuReading | None:
        self._drain()
        return self._latest

    def check(self) -> None:
        """As :meth:`SerialImu.check`; the pipe is read only when the reading in hand would fail
        (a loop that just took ``latest()`` pays for one look at it a tick, not two)."""
        try:
            super().check()
        except ImuError:
            self._drain(force=True)  # the child's end comes as the pipe's, with no news
            super().check()

    def wait_for(self, count: int, timeout: float) -> bool:
        """Block until ``count`` readings have arrived since opening, at most ``timeout`` [s]."""
        return self._wait(lambda: self._frames >= count, timeout)

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        self._drain(force=True)
        while not done() and self._error is None and self._fd >= 0 and self._poller is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._poller.poll(left * 1000.0)  # [ms]; poll, not select: any fd number will do
            self._drain(force=True)
        return done()

    def _gone(self) -> bool:
        return self._error is not None or self._open_error is not None

    def _drain(self, force: bool = False) -> None:
        """Take every record that has arrived. Unless ``force``d, only when the news counter
        moved: a tick with nothing new costs one load from memory, no system call."""
        news = self._news
        if self._fd < 0 or self._proc is None or news is None:
            return
        # Both before the read: a record written (or dropped) after it moves them again.
        count, dropped = news.count(), news.dropped()
        if count == self._news_seen and dropped == self._dropped_seen and not force:
            return
        self._news_seen = count
        # The child dropped records since the last look (this side stopped reading for longer
        # than the pipe holds: a long pause): everything in the pipe now is older than what was
        # dropped. A BNO08x's bytes are passed over rather than parsed (tens of ms for a full
        # pipe), and a silence is judged from now: the next record is at most a frame away.
        behind = dropped != self._dropped_seen
        self._dropped_seen = dropped
        while True:
            try:
                data = os.read(self._fd, 65536)
            except BlockingIOError:
                break
            if not data:  # the child ended
                self._ended()
                break
            self._buffer += data
            if len(data) < 65536:
                break
        buffer = self._buffer
        at = 0
        while len(buffer) - at >= _HEADER.size:
            length, kind = _HEADER.unpack_from(buffer, at)
            end = at + _HEADER.size + length
            if end > len(buffer):
                break
            if behind and kind == ord("B") and self._rvc is not None:
                self._rvc.skip(length - _STAMP.size)
            else:
                self._take(kind, buffer[at + _HEADER.size : end])
            at = end
        self._buffer = buffer[at:]
        if behind:
            self._resumed = self.clock()

    def _take(self, kind: int, payload: bytes) -> None:
        if kind == ord("B") and self._rvc is not None:
            (t,) = _STAMP.unpack_from(payload)
            frames = self._rvc.feed(payload[_STAMP.size :])
            if frames:
                self._latest = ImuReading(frames[-1].q, t, frames[-1].index)
                self._frames += len(frames)
        elif kind == ord("R"):
            t, w, x, y, z, index = _READING.unpack_from(payload)
            self._latest = ImuReading((w, x, y, z), t, index)
            self._frames += 1
            self._set_stats(payload[_READING.size :])
        elif kind == ord("S"):
            self._set_stats(payload)
        elif kind == ord("C"):
            self.calibration = payload[0] if payload else None
        elif kind == ord("O"):
            self._is_open, self._opened = True, self.clock()
        elif kind == ord("F"):
            self._error = self._error or payload.decode("utf-8", "replace")
        elif kind == ord("E"):
            self._open_error = payload.decode("utf-8", "replace")

    def _set_stats(self, payload: bytes) -> None:
        values = _STATS.unpack_from(payload)
        self._stats = type(self._stats)(*values[: self._stat_count])

    def _ended(self) -> None:
        proc = self._proc
        assert proc is not None
        self._fd = -1
        if self._closing or self._gone():
            return
        code = proc.wait()
        self._error = f"its reader process ended (exit status {code}): killed, or out of memory?"


class _News:
    """Two counters in memory that both processes map: the records the child has written and
    those a full pipe did not take. The parent reads the pipe only when one has moved: a tick's
    look is a load (~0.05 us) instead of a ``poll(0)`` of the pipe (~1 us, a system call: 0.2 %
    of a 4 Mbps loop's ~0.5 ms tick, every tick, for news that comes at 100 Hz); the second
    tells it that what the pipe holds is stale. Counts only ever grow, so neither comes back to
    a value the parent has seen: two threads of the child stepping one at once may lose a
    step, never the news. The child's end writes no record: the parent finds it by reading the
    pipe when the sensor seems silent."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._map = mmap.mmap(fd, 16)
        self._count = memoryview(self._map).cast("Q")  # [0] records written, [1] dropped

    @classmethod
    def create(cls) -> _News:
        """A new counter at 0, in memory of its own (a memfd; elsewhere an unlinked file)."""
        if hasattr(os, "memfd_create"):
            fd = os.memfd_create("imu-news")
        else:
            with tempfile.TemporaryFile() as file:
                fd = os.dup(file.fileno())
        os.ftruncate(fd, 16)
        return cls(fd)

    def count(self) -> int:
        return self._count[0]

    def dropped(self) -> int:
        return self._count[1]

    def step(self, dropped: bool = False) -> None:
        """One more record written (``dropped``: one the full pipe did not take)."""
        i = 1 if dropped else 0
        self._count[i] = (self._count[i] + 1) & 0xFFFF_FFFF_FFFF_FFFF

    def close(self) -> None:
        self._count.release()
        self._map.close()
        os.close(self.fd)


# --- the child -----------------------------------------------------------------------------------


class _Sender:
    """Records to the parent on a non-blocking stdout, each followed by a step of the news
    counter; a record a full pipe does not take is dropped, and counted there."""

    def __init__(self, fd: int, news: _News) -> None:
        self.fd, self.news = fd, news
        os.set_blocking(fd, False)

    def send(self, kind: bytes, payload: bytes = b"", *, must: bool = False) -> bool:
        """One record, True if the pipe took it; ``must``: news the parent needs (open, a
        fault), so wait up to ``STOP_S`` for room. BrokenPipeError if the parent is gone."""
        record = _record(kind, payload)
        deadline = time.monotonic() + STOP_S
        while True:
            try:
                os.write(self.fd, record)  # at most PIPE_BUF: whole, or not at all
                self.news.step()  # after the write: news the parent sees is in the pipe
                return True
            except BlockingIOError:
                left = deadline - time.monotonic()
                if not must or left <= 0:
                    self.news.step(dropped=True)  # what the parent reads next is stale
                    return False
                select.select([], [self.fd], [], left)


def main(argv: list[str] | None = None) -> int:
    """``python -m controller.imu.process SENSOR PORT BAUDRATE POLL_PERIOD NEWS_FD``: the
    child (NEWS_FD: the news counter's shared memory, see :class:`_News`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when this ends
    sensor, port, baud, poll, news_fd = argv if argv is not None else sys.argv[1:]
    out = _Sender(sys.stdout.fileno(), _News(int(news_fd)))
    stdin = sys.stdin.fileno()
    if sensor == "bno08x-rvc":
        try:
            return _forward(f"{sensor} on {port}", port, int(baud), out, stdin)
        except BrokenPipeError:
            return 0  # the parent is gone: nobody to tell
    try:
        return _ask(sensor, port, int(baud), float(poll), out, stdin)
    except BrokenPipeError:
        return 0  # the parent is gone: nobody to tell


def _forward(name: str, port: str, baudrate: int, out: _Sender, stdin: int) -> int:
    """A BNO08x streams: its bytes go to the parent as they come, each read stamped, and the
    parent parses them (the same :class:`rvc.RvcParser`, in a process whose cache is warm). A
    wake-up here then runs a few lines: ~60 us of a core a frame, against ~100 us with the
    parser and the reader thread here (this VM, where each wake-up meets a cold cache)."""
    try:
        serial_port = open_port(name, port, baudrate)
    except ImuError as error:
        out.send(b"E", str(error).encode(), must=True)
        return 1
    try:
        out.send(b"O", must=True)
        wire, stamp = Wire(serial_port), _STAMP.pack
        poller = select.poll()  # the port and the parent's end, together
        poller.register(wire.fd, select.POLLIN)
        poller.register(stdin, select.POLLIN)
        while True:
            for ready, _ in poller.poll():
                if ready == stdin:
                    if not os.read(stdin, 4096):
                        return 0  # stdin closed: the parent is done, or gone
                    continue
                try:
                    data = wire.take(_CHUNK)
                except (serial.SerialException, OSError) as error:
                    out.send(b"F", port_gone(error).encode(), must=True)
                    return 1
                if data:
                    out.send(b"B", stamp(time.monotonic()) + data)  # right after the read
    finally:
        serial_port.close()


def _ask(sensor: str, port: str, baudrate: int, period: float, out: _Sender, stdin: int) -> int:
    """A BNO055 is asked: :class:`SerialImu`'s own start-up and poll (its retries and counts),
    driven here in one thread, the pacing's wait on the parent's end as well. Each poll's two
    wake-ups (the request's time, the reply) then run its lines and a record's, no more: no
    reader thread, event or lock between (~25 % less of a core a poll than with them)."""
    imu = SerialImu(sensor, port, baudrate=baudrate, first_frame=0, poll_period=period)
    try:
        serial_port = open_port(imu.name, port, baudrate)
    except ImuError as error:
        out.send(b"E", str(error).encode(), must=True)
        return 1
    try:
        out.send(b"O", must=True)
        wire = Wire(serial_port)
        parent = select.poll()
        parent.register(stdin, select.POLLIN)
        stats, pack, send, clock = imu.stats, _READING.pack, out.send, time.monotonic
        sent = b""  # the counts the parent has
        calibration: int | None = None  # the status byte the parent has
        try:
            imu.start_fusion(wire)
            next_poll = clock()
            while True:
                reading = imu.poll_once(wire)
                counts = _counts(stats)
                now = imu.calibration  # before the reading it was read with; again if dropped
                if now != calibration and send(b"C", bytes((now,)) if now is not None else b""):
                    calibration = now
                if reading is not None:
                    if send(b"R", pack(reading.t, *reading.q, reading.index) + counts):
                        sent = counts
                elif counts != sent and send(b"S", counts):  # for the parent's diagnosis
                    sent = counts
                next_poll += period
                pause = next_poll - clock()
                if pause <= 0:
                    next_poll = clock()  # late: poll now, no burst to catch up
                    pause = 0.0
                if parent.poll(pause * 1000.0) and not os.read(stdin, 4096):
                    return 0  # stdin closed: the parent is done, or gone
        except BrokenPipeError:
            raise  # the parent's end, not the port's
        except (serial.SerialException, OSError) as error:
            out.send(b"F", port_gone(error).encode(), must=True)
        except ImuError as error:
            out.send(b"F", str(error).encode(), must=True)
        return 1
    finally:
        serial_port.close()


if __name__ == "__main__":
    sys.exit(main())
