"""An IMU on a pseudo-terminal: a BNO08x in UART-RVC mode or a BNO055 on its UART, fed by the
payload's true orientation, with the faults of a real one.

Usage::

    python -m sim.imu_emulator bno08x-rvc     # a still payload; prints the pty path

    with ImuEmulator("bno08x-rvc", source=lambda t: payload_q(t), effects=ImuEffects(
            mounting=(0.7071, 0.7071, 0, 0), world_yaw_deg=30, noise_deg=0.3)) as emu:
        SerialImu("bno08x-rvc", emu.port)    # '/dev/pts/N', as a USB-serial adapter

    emu = ImuEmulator("bno08x-rvc", source=history.at, clock=sim_clock, paced=False)
    emu.emit_until(t)                         # lockstep with a simulation: frames due by t

What the sensor reports: q_imu = q_z(ψ(t)) ⊗ q_payload(t − latency) ⊗ M ⊗ noise, with M the
mounting rotation (payload ← sensor), ψ(t) = world_yaw + yaw_drift · t the heading of the
sensor's reference frame relative to the gimbal's world (the BNO08x's yaw starts where it was
switched on, the BNO055's at magnetic north), and noise a rotation exp(n), n Gaussian with an
RMS angle of ``noise_deg`` (each axis noise_deg/√3). The BNO08x's frames go out every 10 ms of
``clock``; the BNO055 answers each request with the sample at that moment.

Faults, each set in :class:`ImuEffects` (``gimbal emulate --imu`` flags): ``drop`` (a frame
not sent: the host sees a gap in the index), ``corrupt`` (one byte of a frame flipped: a bad
checksum), ``overrun`` (the BNO055 answers ``0xEE 0x07``), plus :meth:`ImuEmulator.go_silent`
and :meth:`ImuEmulator.vanish` (the port closed, as when the adapter is unplugged).

The encoding is written here from the datasheets, apart from the parsers in
:mod:`controller.imu`, so that each checks the other.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import select
import struct
import sys
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from controller import scalar

__all__ = ["IMU_SENSORS", "ImuEffects", "ImuEmulator", "OrientationHistory"]

IMU_SENSORS = ("bno08x-rvc", "bno055")
_RVC_PERIOD = 0.01
_ONE = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ImuEffects:
    """What makes the emulated sensor real (angles in degrees, times in seconds)."""

    mounting: scalar.Quat = _ONE  # payload ← sensor
    world_yaw_deg: float = 0.0
    noise_deg: float = 0.0  # RMS angle of the white rotation noise
    yaw_drift_deg_s: float = 0.0
    latency_s: float = 0.0
    drop: float = 0.0  # probability per frame
    corrupt: float = 0.0  # probability per frame
    overrun: float = 0.0  # BNO055: probability per read
    calibration: int = 0xFF  # BNO055: CALIB_STAT in fusion (sys, gyro, accel, mag: 2 bits each)
    seed: int = 0


class OrientationHistory:
    """The payload's orientation at past times, for a source with latency: interpolated (SLERP)
    between the samples around t; the first before them, the last after them."""

    def __init__(self, size: int = 1024) -> None:
        self._t: list[float] = []
        self._q: list[scalar.Quat] = []
        self._size = size
        self._lock = threading.Lock()

    def add(self, t: float, q: scalar.Quat) -> None:
        with self._lock:
            self._t.append(t)
            self._q.append(q)
            if len(self._t) > self._size:
                del self._t[: -self._size]
                del self._q[: -self._size]

    @classmethod
    def live(
        cls, now: Callable[[], scalar.Quat], clock: Callable[[], float] = time.monotonic
    ) -> Callable[[float], scalar.Quat]:
        """A source for :class:`ImuEmulator` from one that knows only the present (the servo
        emulator's physics): each call records ``now()`` at ``clock()`` and answers from the
        record, so a latency sees the past."""
        history = cls()

        def source(t: float) -> scalar.Quat:
            history.add(clock(), now())
            return history.at(t)

        return source

    def at(self, t: float) -> scalar.Quat:
        with self._lock:
            if not self._t:
                return _ONE
            times = self._t
            if t >= times[-1]:
                return self._q[-1]
            i = len(times) - 1
            while i > 0 and times[i - 1] > t:
                i -= 1
            if i == 0:
                return self._q[0]
            # A source sampled once a frame, asked for a time a latency ago, falls between two
            # samples: the nearest one would be up to a frame off (10 ms: seen in a run's log).
            t0, t1 = times[i - 1], times[i]
            return scalar.slerp(self._q[i - 1], self._q[i], (t - t0) / (t1 - t0))


class ImuEmulator:
    """``sensor`` (``IMU_SENSORS``) on a new pty (:attr:`port`); ``source(t)`` is the payload's
    true orientation at ``clock()`` time t. ``paced`` (default) sends the BNO08x's frames from
    its own thread in real time; unpaced, :meth:`emit_until` sends them (a simulation's tick)."""

    def __init__(
        self,
        sensor: str,
        source: Callable[[float], scalar.Quat],
        effects: ImuEffects = ImuEffects(),
        *,
        clock: Callable[[], float] = time.monotonic,
        paced: bool = True,
    ) -> None:
        if sensor not in IMU_SENSORS:
            raise ValueError(f"sensor {sensor!r}: expected one of {', '.join(IMU_SENSORS)}")
        self.sensor, self.source, self.effects = sensor, source, effects
        self.clock, self.paced = clock, paced
        self._random = random.Random(effects.seed)
        self._master: int | None = None
        self._slave: int | None = None
        self._port = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._silent = False
        self._lock = threading.Lock()
        self._index = 0
        self._next_frame: float | None = None
        self._mode = 0x00  # BNO055 OPR_MODE: CONFIG at power-up
        self._request = bytearray()
        #: What was sent: frames (or reads answered), dropped, corrupted, over-runs.
        self.sent = self.dropped = self.corrupted = self.overruns = 0
        #: Bytes of RVC frames put on the line.
        self.bytes_sent = 0
        #: Each RVC frame in order: "sent", "dropped" or "corrupt" (corrupt ones were sent too).
        self.record: list[str] = []

    @property
    def port(self) -> str:
        return self._port

    def start(self) -> Self:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self._master, self._slave, self._port = master, slave, os.ttyname(slave)
        os.set_blocking(master, False)
        self._stop.clear()
        if self.paced or self.sensor == "bno055":
            self._thread = threading.Thread(target=self._run, name=f"imu-emulator {self._port}")
            self._thread.daemon = True
            self._thread.start()
        return self

    def stop(self) -> None:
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

    # --- faults ---------------------------------------------------------------------------------

    def go_silent(self, silent: bool = True) -> None:
        """Stop (or resume) sending: a sensor that hung, or lost its supply but not its port."""
        self._silent = silent

    def vanish(self) -> None:
        """Close the port's far side, as an unplugged adapter does."""
        self.stop()

    def write_raw(self, data: bytes) -> None:
        """Put ``data`` on the line as it is (garbage, a partial frame, another baud's bytes)."""
        if self._master is not None:
            os.write(self._master, data)

    # --- what the sensor measures ---------------------------------------------------------------

    def measured(self, t: float) -> scalar.Quat:
        """The sensor's orientation at time t, all effects but the wire's."""
        e = self.effects
        q = self.source(t - e.latency_s)
        yaw = math.radians(e.world_yaw_deg + e.yaw_drift_deg_s * t)
        q = scalar.mul(
            scalar.mul((math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)), q), e.mounting
        )
        if e.noise_deg > 0:
            sigma = math.radians(e.noise_deg) / math.sqrt(3.0)
            n = [self._random.gauss(0.0, sigma) for _ in range(3)]
            angle = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
            if angle > 0:
                axis = (n[0] / angle, n[1] / angle, n[2] / angle)
                q = scalar.mul(q, scalar.from_axis_angle(axis, angle))
        return q

    # --- BNO08x UART-RVC -----------------------------------------------------------------------

    def emit_until(self, t: float) -> int:
        """Send every RVC frame due at or before ``t`` (the first one at the first call's t);
        returns how many went on the wire (dropped ones not counted)."""
        with self._lock:
            if self._next_frame is None:
                self._next_frame = t
            sent = 0
            while self._next_frame <= t + 1e-9:
                sent += self._send_rvc(self._next_frame)
                self._next_frame += _RVC_PERIOD
            return sent

    def _send_rvc(self, t: float) -> int:
        if self._silent or self._master is None:
            return 0
        frame = bytearray(rvc_frame(self._index, self.measured(t)))
        self._index = (self._index + 1) & 0xFF
        e = self.effects
        if e.drop and self._random.random() < e.drop:
            self.dropped += 1
            self.record.append("dropped")
            return 0
        kind = "sent"
        if e.corrupt and self._random.random() < e.corrupt:
            frame[self._random.randrange(2, len(frame))] ^= 1 << self._random.randrange(8)
            self.corrupted += 1
            kind = "corrupt"
        try:
            os.write(self._master, frame)
        except OSError:
            return 0
        self.sent += 1
        self.bytes_sent += len(frame)
        self.record.append(kind)
        return 1

    # --- the thread: RVC pacing, BNO055 answers -------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            master = self._master
            if master is None:
                return
            if self.sensor == "bno08x-rvc":
                self.emit_until(self.clock())
                wait = max(0.0, (self._next_frame or 0.0) - self.clock())
                self._stop.wait(min(wait, _RVC_PERIOD))
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.01)
                if ready:
                    self._answer(os.read(master, 256))
            except OSError:
                return

    def _answer(self, data: bytes) -> None:
        """BNO055: answer each complete request in ``data`` (with what came before)."""
        buf = self._request
        buf += data
        while buf:
            if buf[0] != 0xAA:
                del buf[0]
                self._reply(b"\xee\x06")  # wrong start byte
                continue
            if len(buf) < 4:
                return
            kind, register, length = buf[1], buf[2], buf[3]
            if kind == 0x01:
                del buf[:4]
                self._read(register, length)
            elif kind == 0x00:
                if len(buf) < 4 + length:
                    return
                payload = bytes(buf[4 : 4 + length])
                del buf[: 4 + length]
                self._write(register, payload)
            else:
                del buf[0]
                self._reply(b"\xee\x06")

    def _read(self, register: int, length: int) -> None:
        if self._silent:
            return
        e = self.effects
        if e.overrun and self._random.random() < e.overrun:
            self.overruns += 1
            self._reply(b"\xee\x07")
            return
        regs = bytearray(0x80)
        regs[0x00] = 0xA0  # CHIP_ID
        regs[0x3D] = self._mode
        regs[0x35] = e.calibration if self._mode == 0x0C else 0x00  # CALIB_STAT
        if self._mode == 0x0C:
            q = self.measured(self.clock())
            if q[0] < 0:  # the sensor's own sign: w ≥ 0 (either is the same rotation)
                q = (-q[0], -q[1], -q[2], -q[3])
            regs[0x20:0x28] = struct.pack("<4h", *(round(c * (1 << 14)) for c in q))
        if register + length > len(regs) or length == 0:
            self._reply(b"\xee\x04")  # invalid register address
            return
        self.sent += 1
        self._reply(bytes((0xBB, length)) + bytes(regs[register : register + length]))

    def _write(self, register: int, payload: bytes) -> None:
        if register == 0x3D and len(payload) == 1:
            self._mode = payload[0] & 0x0F
            self._reply(b"\xee\x01")
        elif 0x3B <= register <= 0x3F or register == 0x07:  # UNIT_SEL … SYS_TRIGGER, PAGE_ID
            self._reply(b"\xee\x01")
        else:
            self._reply(b"\xee\x05")  # register write disabled

    def _reply(self, data: bytes) -> None:
        if self._master is not None:
            with contextlib.suppress(OSError):
                os.write(self._master, data)


def rvc_frame(index: int, q: scalar.Quat) -> bytes:
    """The 19-byte UART-RVC frame for orientation q at rest (acceleration: gravity alone)."""
    yaw, pitch, roll = (round(math.degrees(a) * 100) for a in scalar.to_euler_zyx(q))
    yaw = yaw - 36000 if yaw >= 18000 else yaw  # int16 in 0.01°: ±180° is ±18000
    # An accelerometer at rest reads +1 g up: the world's z in the sensor's frame, in mg.
    ax, ay, az = (round(1000 * c) for c in scalar.rotate(scalar.conj(q), (0.0, 0.0, 1.0)))
    body = struct.pack("<B6h3B", index & 0xFF, yaw, pitch, roll, ax, ay, az, 0, 0, 0)
    return b"\xaa\xaa" + body + bytes((sum(body) & 0xFF,))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim.imu_emulator SENSOR``: a still payload's IMU on a pty until Ctrl-C; its
    path on the first line (for ``gimbal imu`` by hand, and the bus bench's IMU in a process of
    its own). For an IMU on the moving gimbal: ``gimbal emulate --physics --imu SENSOR``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1 or args[0] not in IMU_SENSORS:
        print(f"usage: python -m sim.imu_emulator {{{','.join(IMU_SENSORS)}}}", file=sys.stderr)
        return 2
    with ImuEmulator(args[0], lambda t: _ONE) as emu:
        print(emu.port, flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            return 0


if __name__ == "__main__":
    sys.exit(main())
