"""The BNO08x's UART-RVC output (BNO080/085/086 with PS0 high, PS1 low): frames to orientations.

Usage::

    parser = RvcParser()
    for frame in parser.feed(port.read(port.in_waiting or 1)):   # any split of the byte stream
        frame.q                                                  # (w, x, y, z), sensor's frame
    parser.stats                                                 # frames, bad checksums, ...

The frame (Hillcrest/CEVA BNO080 datasheet 1000-3927, §1.3.5.2; 115 200 baud 8N1, 100 Hz), 19
bytes: header ``0xAA 0xAA``; an index that counts frames modulo 256; yaw, pitch, roll as
little-endian int16 in 0.01°; x, y, z acceleration as int16 in mg; three reserved bytes; a
checksum, the sum of the 16 bytes after the header modulo 256. The rotations apply in the
order yaw, pitch, roll (intrinsic z-y′-x″): q = q_z(yaw) q_y(pitch) q_x(roll). Yaw is relative
to the heading the sensor had when it started; pitch and roll to gravity.

Nothing from the wire is trusted: a frame counts only when its checksum holds. Bytes before a
header are skipped (counted in ``skipped_bytes``: the sensor started mid-frame, or the line
carries something else); a header whose checksum fails is passed over by one byte, since
``0xAA 0xAA`` also occurs inside frames (a yaw of −218.46° is ``0xAA 0xAA``) and the real
header may begin within the 19 bytes just rejected. A jump in the index counts the frames
lost between (``missed``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from controller import scalar

__all__ = ["BAUDRATE", "FRAME_LEN", "HEADER", "RATE_HZ", "RvcFrame", "RvcParser", "RvcStats"]

HEADER = b"\xaa\xaa"
FRAME_LEN = 19
BAUDRATE = 115_200
RATE_HZ = 100.0
_BODY = struct.Struct("<B6h3BB")  # index, yaw, pitch, roll, ax, ay, az, 3 reserved, checksum
_CENTIDEG = math.pi / 18000.0
_MILLI_G = 9.80665e-3  # [m/s² per mg]


@dataclass(frozen=True, slots=True)
class RvcFrame:
    """One checked frame: angles [rad] as sent, acceleration [m/s²], the orientation q."""

    index: int
    yaw: float
    pitch: float
    roll: float
    accel: tuple[float, float, float]
    q: scalar.Quat


@dataclass(slots=True)
class RvcStats:
    """What the parser has seen: good frames, bad checksums, bytes skipped, frames missed."""

    frames: int = 0
    bad_checksums: int = 0
    skipped_bytes: int = 0
    missed: int = 0
    bytes: int = 0

    def problems(self) -> str:
        """The counts worth a user's attention, as words ('' when there is nothing)."""
        words = [
            f"{n} {what}"
            for n, what in (
                (self.bad_checksums, "bad checksums"),
                (self.skipped_bytes, "bytes outside frames"),
                (self.missed, "frames missed (gaps in the index)"),
            )
            if n
        ]
        return ", ".join(words)


@dataclass(slots=True)
class RvcParser:
    """Frames from a byte stream fed in pieces of any size (see the module docstring)."""

    stats: RvcStats = field(default_factory=RvcStats)
    _buffer: bytearray = field(default_factory=bytearray)
    _last_index: int | None = None
    _resuming: bool = False  # after skip(): mid-frame until the next good frame

    def skip(self, count: int) -> None:
        """``count`` bytes of the stream passed over on purpose (a reader that fell behind and
        takes the newest): they count in ``bytes``, the frame being assembled is dropped, and
        what comes before the next good frame (the rest of a cut frame) is neither skipped
        bytes nor a bad checksum, nor is the jump in the index frames missed."""
        self.stats.bytes += count
        self._buffer.clear()
        self._last_index = None
        self._resuming = True

    def feed(self, data: bytes) -> list[RvcFrame]:
        """The frames completed by ``data``, in order (bytes of a partial frame are kept)."""
        buf = self._buffer
        buf += data
        stats = self.stats
        stats.bytes += len(data)
        frames: list[RvcFrame] = []
        start = 0
        while True:
            at = buf.find(HEADER, start)
            if at < 0:
                # Keep a trailing 0xAA: it may be the first half of the next header.
                keep = 1 if len(buf) > start and buf[-1] == 0xAA else 0
                if not self._resuming:
                    stats.skipped_bytes += len(buf) - start - keep
                start = len(buf) - keep
                break
            if not self._resuming:
                stats.skipped_bytes += at - start
            if len(buf) - at < FRAME_LEN:
                start = at
                break
            if sum(buf[at + 2 : at + FRAME_LEN - 1]) & 0xFF != buf[at + FRAME_LEN - 1]:
                if not self._resuming:
                    stats.bad_checksums += 1
                    stats.skipped_bytes += 1
                start = at + 1
                continue
            self._resuming = False
            frames.append(self._frame(buf, at))
            start = at + FRAME_LEN
        del buf[:start]
        return frames

    def _frame(self, buf: bytearray, at: int) -> RvcFrame:
        index, yaw, pitch, roll, ax, ay, az, *_ = _BODY.unpack_from(buf, at + 2)
        if self._last_index is not None:
            self.stats.missed += (index - self._last_index - 1) & 0xFF
        self._last_index = index
        self.stats.frames += 1
        yaw_r, pitch_r, roll_r = yaw * _CENTIDEG, pitch * _CENTIDEG, roll * _CENTIDEG
        return RvcFrame(
            index=index,
            yaw=yaw_r,
            pitch=pitch_r,
            roll=roll_r,
            accel=(ax * _MILLI_G, ay * _MILLI_G, az * _MILLI_G),
            q=scalar.from_euler_zyx(yaw_r, pitch_r, roll_r),
        )
