"""The IMU wire protocols: the BNO08x's UART-RVC frames and the BNO055's UART registers.

References independent of the code: the BNO080 datasheet's own example frame (bytes and values
as printed there), scipy for the yaw-pitch-roll convention, and frames built byte by byte here.
The emulator's encoder (``sim.imu_emulator.rvc_frame``) is checked against the same references,
so that the end-to-end tests (tests/test_imu_serial.py) rest on both sides being right.
"""

from __future__ import annotations

import itertools
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from controller.imu import bno055, rvc
from sim.imu_emulator import rvc_frame
from tests.helpers import assert_same_rotation, from_scipy, geodesic_angle, unit_quaternions

#: The example frame of the BNO080 datasheet (1000-3927, §1.3.5.2) and the values it decodes to.
DATASHEET_FRAME = bytes.fromhex("AAAA DE 0100 92FF 2508 8DFE ECFF D103 000000 E7")


def frame(index: int, yaw: int, pitch: int, roll: int, acc=(0, 0, 1000)) -> bytes:
    """A frame built by hand: centidegrees and mg as int16 little-endian, checksum of 16 bytes."""
    body = bytes([index]) + struct.pack("<6h", yaw, pitch, roll, *acc) + bytes(3)
    return b"\xaa\xaa" + body + bytes([sum(body) % 256])


# --- RVC --------------------------------------------------------------------------------------


def test_the_datasheets_example_frame():
    (f,) = rvc.RvcParser().feed(DATASHEET_FRAME)
    assert f.index == 0xDE
    assert math.degrees(f.yaw) == pytest.approx(0.01)
    assert math.degrees(f.pitch) == pytest.approx(-1.10)
    assert math.degrees(f.roll) == pytest.approx(20.85)
    assert np.allclose(np.array(f.accel) / 9.80665e-3, (-371, -20, 977))


@given(st.floats(-179.99, 179.99), st.floats(-89.99, 89.99), st.floats(-179.99, 179.99))
def test_yaw_pitch_roll_apply_in_that_order(yaw, pitch, roll):
    cd = [round(a * 100) for a in (yaw, pitch, roll)]
    (f,) = rvc.RvcParser().feed(frame(0, *cd))
    expected = from_scipy(Rotation.from_euler("ZYX", np.array(cd) / 100, degrees=True).as_quat())
    assert_same_rotation(f.q, expected, atol=1e-12)


def test_a_yaw_alone_turns_about_z():
    (f,) = rvc.RvcParser().feed(frame(0, 3000, 0, 0))
    assert_same_rotation(f.q, (math.cos(math.radians(15)), 0, 0, math.sin(math.radians(15))))


def test_frames_split_anywhere_arrive_whole_and_in_order():
    stream = b"".join(frame(i, 100 * i, -50 * i, 25 * i) for i in range(20))
    for size in (1, 2, 5, 18, 19, 20, 37, 1000):
        parser = rvc.RvcParser()
        got = []
        for k in range(0, len(stream), size):
            got += parser.feed(stream[k : k + size])
        assert [f.index for f in got] == list(range(20)), size
        assert parser.stats.frames == 20 and parser.stats.skipped_bytes == 0
        assert parser.stats.bad_checksums == 0 and parser.stats.missed == 0


@settings(max_examples=200)
@given(
    st.lists(st.binary(max_size=40), min_size=6, max_size=6),
    st.lists(st.integers(1, 30), min_size=1, max_size=50),
)
def test_garbage_between_frames_is_skipped_and_counted(garbage, cuts):
    # Garbage that holds no header (0xAA bytes are dropped from it); the frames must all come.
    garbage = [g.replace(b"\xaa", b"") for g in garbage]
    frames = [frame(i, 1000 * i, 0, 0) for i in range(5)]
    stream = b"".join(g + f for g, f in zip(garbage, [*frames, b""], strict=True))
    parser, got, at = rvc.RvcParser(), [], 0
    for cut in itertools.cycle(cuts):
        if at >= len(stream):
            break
        got += parser.feed(stream[at : at + cut])
        at += cut
    assert [f.index for f in got] == [0, 1, 2, 3, 4]
    assert parser.stats.skipped_bytes == sum(len(g) for g in garbage)


def test_a_bad_checksum_is_skipped_and_the_next_frame_found():
    bad = bytearray(frame(1, 500, 0, 0))
    bad[5] ^= 0x10
    parser = rvc.RvcParser()
    got = parser.feed(frame(0, 0, 0, 0) + bytes(bad) + frame(2, 0, 0, 0))
    assert [f.index for f in got] == [0, 2]
    assert parser.stats.bad_checksums == 1
    assert parser.stats.missed == 1  # index 1 never came
    assert "1 bad checksums" in parser.stats.problems()


def test_a_header_inside_a_frame_does_not_hide_the_real_one():
    # Yaw 0xAAAA (−218.46°, not a real yaw, but the bytes a line can carry) starts a false
    # header two bytes into the data; a partial frame before a good one likewise.
    tricky = frame(7, struct.unpack("<h", b"\xaa\xaa")[0], 0, 0)
    parser = rvc.RvcParser()
    got = parser.feed(frame(0, 0, 0, 0)[:10] + frame(1, 100, 0, 0) + tricky + frame(8, 0, 0, 0))
    assert [f.index for f in got] == [1, 7, 8]


def test_a_checksum_of_0xaa_at_the_end_of_a_read_is_not_taken_for_a_header():
    good = next(f for f in (frame(0, y, 0, 0) for y in range(1000)) if f[-1] == 0xAA)
    parser = rvc.RvcParser()
    assert len(parser.feed(good)) == 1
    assert len(parser.feed(frame(1, 0, 0, 0))) == 1
    assert parser.stats.skipped_bytes == 0 and parser.stats.bad_checksums == 0


def test_a_gap_in_the_index_counts_the_frames_lost_across_the_wrap():
    parser = rvc.RvcParser()
    parser.feed(frame(254, 0, 0, 0) + frame(255, 0, 0, 0) + frame(3, 0, 0, 0))
    assert parser.stats.missed == 3  # 0, 1, 2


@given(unit_quaternions())
def test_the_emulators_frames_read_back_within_their_quantisation(q):
    (f,) = rvc.RvcParser().feed(rvc_frame(9, tuple(q)))
    # 0.005° per angle; near gimbal lock yaw and roll trade places but the rotation holds.
    assert geodesic_angle(f.q, q) < math.radians(0.01)
    # At rest the accelerometer reads +1 g along the world's up, in the sensor's frame.
    up = Rotation.from_quat(np.roll(q, -1)).inv().apply([0, 0, 1])
    assert np.allclose(np.array(f.accel) / 9.80665, up, atol=2e-3)


# --- BNO055 -----------------------------------------------------------------------------------


def test_requests_are_the_datasheets_bytes():
    assert bno055.read_request(0x20, 8) == bytes([0xAA, 0x01, 0x20, 0x08])
    assert bno055.write_request(0x3D, b"\x0c") == bytes([0xAA, 0x00, 0x3D, 0x01, 0x0C])
    with pytest.raises(ValueError):
        bno055.read_request(0x20, 0)
    with pytest.raises(ValueError):
        bno055.write_request(0x80, b"\x00")


def test_the_quaternion_registers_scale_by_two_to_the_fourteen():
    w, x, y, z = 0.5, -0.5, 0.5, 0.5
    data = struct.pack("<4h", *(int(v * 16384) for v in (w, x, y, z)))
    assert bno055.quaternion_from(data) == pytest.approx((w, x, y, z))
    with pytest.raises(ValueError, match="not a unit quaternion"):
        bno055.quaternion_from(bytes(8))  # fusion not started


def test_calibration_status_bits():
    assert bno055.calibration_status(0b11_10_01_00) == {"sys": 3, "gyro": 2, "accel": 1, "mag": 0}


def test_replies_split_anywhere_with_garbage_and_wrong_lengths():
    data = struct.pack("<4h", 16384, 0, 0, 0)
    stream = (
        b"\x13\x37"  # garbage
        + b"\xee\x07"  # bus over-run
        + b"\xbb\x02\x01\x02"  # a read of another length: not the answer
        + b"\xee\x99"  # no such status
        + b"\xbb\x08"
        + data
    )
    for size in (1, 3, 7, len(stream)):
        parser = bno055.ResponseParser(expect=8)
        got = []
        for k in range(0, len(stream), size):
            got += parser.feed(stream[k : k + size])
        statuses = [r.status for r in got if r.data is None]
        datas = [r.data for r in got if r.data is not None]
        assert statuses == [0x07] and datas == [data], size
        assert parser.stats.overruns == 1
        # 2 garbage, the 0xBB and 0x02 of the wrong-length reply, then its 2 data bytes (seen
        # as no header), the 0xEE of the unknown status, and that status byte itself.
        assert parser.stats.skipped_bytes == 8


def test_a_write_success_and_an_error_status_are_told_apart():
    parser = bno055.ResponseParser(expect=None)
    got = parser.feed(b"\xee\x01\xee\x05")
    assert [r.status for r in got] == [0x01, 0x05]
    assert parser.stats.errors == 1 and parser.stats.overruns == 0


def test_a_skip_resumes_mid_frame_without_false_counts():
    """A reader that fell behind passes over bytes on purpose (``skip``): the stream then
    resumes inside a frame, and neither that frame's tail nor the jump in the index is a fault;
    after the next good frame the parser counts as before."""
    q = (1.0, 0.0, 0.0, 0.0)
    frames = [rvc_frame(i, q) for i in range(6)]
    parser = rvc.RvcParser()
    assert [f.index for f in parser.feed(frames[0] + frames[1][:7])] == [0]
    parser.skip(50)  # the rest of frame 1, frame 2 and the start of frame 3 not looked at
    assert [f.index for f in parser.feed(frames[3][-10:] + frames[4])] == [4]
    stats = parser.stats
    assert (stats.missed, stats.bad_checksums, stats.skipped_bytes) == (0, 0, 0)
    assert stats.bytes == 19 + 7 + 50 + 10 + 19
    assert [f.index for f in parser.feed(b"\x01\x02" + frames[5])] == [5]
    assert stats.skipped_bytes == 2  # counting again
