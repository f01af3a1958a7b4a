"""The IMU readers over a real pseudo-terminal, through pyserial, against the emulator
(``sim.imu_emulator``) of both sensors, with the faults of real ones: each test runs with the
reader thread in this process (``controller.imu.SerialImu``, the simulation's) and in a process
of its own (``controller.imu.process.ImuProcess``, a run's on hardware).

Judged against the emulator's source and effects composed here with scipy (not the code's own
quaternion functions), and against what the emulator records it sent.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time

import numpy as np
import pytest
import serial
from scipy.spatial.transform import Rotation

from controller.errors import ImuError
from controller.imu import SerialImu
from controller.imu.process import ImuProcess
from controller.imu.reader import Wire
from sim.imu_emulator import ImuEffects, ImuEmulator, OrientationHistory
from tests.helpers import from_scipy, geodesic_angle

MOUNT = tuple(from_scipy(Rotation.from_euler("xyz", [180, 0, 90], degrees=True).as_quat()))


@pytest.fixture(params=[SerialImu, ImuProcess], ids=["thread", "process"])
def Reader(request):  # a class
    return request.param


def payload(t: float) -> tuple[float, ...]:
    """A payload turning slowly about a tilted axis (10°/s)."""
    r = Rotation.from_rotvec(np.radians(10.0 * t) * np.array([0.6, 0.0, 0.8]))
    return tuple(
        from_scipy((Rotation.from_euler("ZYX", [20, 30, -40], degrees=True) * r).as_quat())
    )


def expected(t: float, yaw_deg: float, mount) -> np.ndarray:
    """q_z(ψ) q_payload(t) M, composed with scipy."""
    r = Rotation.from_euler("z", yaw_deg, degrees=True) * Rotation.from_quat(
        np.roll(payload(t), -1)
    )
    return from_scipy((r * Rotation.from_quat(np.roll(mount, -1))).as_quat())


@pytest.mark.parametrize("sensor", ["bno08x-rvc", "bno055"])
def test_readings_are_the_payload_seen_through_mount_and_heading(sensor, Reader):
    effects = ImuEffects(mounting=MOUNT, world_yaw_deg=-35.0)
    with ImuEmulator(sensor, payload, effects) as emu, Reader(sensor, emu.port) as imu:
        assert imu.wait_for(imu.frames + 30, 2.0)
        imu.check()
        reading = imu.latest()
        assert reading is not None
        # The frame left the emulator at most a few ms before it was stamped.
        err = geodesic_angle(reading.q, expected(reading.t, -35.0, MOUNT))
        assert math.degrees(err) < 0.05 + 10.0 * 0.01  # quantisation + 10 ms at 10°/s
        assert imu.problems() == ""
        assert emu.sent >= 30
        # A BNO055's own calibration status came with it (the emulator's: all calibrated).
        assert imu.calibration == (0xFF if sensor == "bno055" else None)


def test_rvc_frames_come_at_100_hz_with_consecutive_indexes(Reader):
    with ImuEmulator("bno08x-rvc", payload) as emu, Reader("bno08x-rvc", emu.port) as imu:
        first = imu.latest()
        assert imu.wait_for(imu.frames + 50, 2.0)
        last = imu.latest()
        n = (last.index - first.index) & 0xFF
        assert n >= 50
        # Stamped on arrival: the rate the emulator paced, within scheduling jitter.
        assert (last.t - first.t) / n == pytest.approx(0.01, rel=0.3)
        assert imu.stats.missed == 0


def test_noise_has_the_rms_asked_for(Reader):
    effects = ImuEffects(noise_deg=0.3, seed=4)
    still = lambda t: (1.0, 0.0, 0.0, 0.0)  # noqa: E731
    with ImuEmulator("bno08x-rvc", still, effects) as emu, Reader("bno08x-rvc", emu.port) as imu:
        angles = []
        for _ in range(200):
            n = imu.frames
            imu.wait_for(n + 1, 1.0)
            angles.append(math.degrees(geodesic_angle(imu.latest().q, (1, 0, 0, 0))))
    assert np.sqrt(np.mean(np.square(angles))) == pytest.approx(0.3, rel=0.25)


def test_dropped_and_corrupt_frames_are_counted_and_skipped(Reader):
    effects = ImuEffects(drop=0.1, corrupt=0.1, seed=7)
    with (
        ImuEmulator("bno08x-rvc", payload, effects) as emu,
        Reader("bno08x-rvc", emu.port) as imu,
    ):
        assert imu.wait_for(imu.frames + 150, 4.0)
        err = geodesic_angle(imu.latest().q, expected(imu.latest().t, 0.0, (1, 0, 0, 0)))
        assert math.degrees(err) < 0.2  # what got through is right
        emu.go_silent()
        deadline = time.monotonic() + 5.0  # until the reader has read all it will: quiet 0.1 s
        seen_bytes, quiet_since = -1, time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - quiet_since < 0.1:
            if imu.stats.bytes != seen_bytes:
                seen_bytes, quiet_since = imu.stats.bytes, time.monotonic()
            time.sleep(0.01)
        stats = imu.stats
        assert emu.dropped > 5 and emu.corrupted > 5
        # The frames sent before the port was opened never reached it (pyserial flushes the
        # input on open; a reader process opens it once its interpreter has started, ~0.3 s
        # in): the reader saw the emulator's record from some frame on, whole frames only.
        lost, rest = divmod(19 * emu.sent - stats.bytes, 19)
        assert rest == 0 and 0 <= lost < len(emu.record)
        on_wire = [i for i, k in enumerate(emu.record) if k != "dropped"]  # their positions
        seen = emu.record[on_wire[lost] :]
        good = [i for i, k in enumerate(seen) if k == "sent"]
        # Each corrupt frame fails its checksum; each dropped or corrupt one between two good
        # frames is a gap in the index.
        # (A corrupt frame may hold 0xAA 0xAA in its data too: another candidate that fails.)
        assert seen.count("corrupt") <= stats.bad_checksums <= 2 * seen.count("corrupt")
        assert stats.frames == len(good)
        assert stats.missed == sum(k != "sent" for k in seen[good[0] : good[-1]])
        assert "bad checksums" in imu.problems()


def test_bno055_bus_over_runs_are_resent_and_counted(Reader):
    effects = ImuEffects(overrun=0.3, seed=3)
    with ImuEmulator("bno055", payload, effects) as emu, Reader("bno055", emu.port) as imu:
        assert imu.wait_for(imu.frames + 50, 4.0)
        assert imu.stats.overruns >= 5
        assert imu.stats.retries >= imu.stats.overruns - 1
        assert emu.overruns >= imu.stats.overruns
        imu.check()


def test_a_sensor_that_goes_silent_stops_the_run_naming_the_port(Reader):
    with ImuEmulator("bno08x-rvc", payload) as emu, Reader("bno08x-rvc", emu.port) as imu:
        imu.check()
        emu.go_silent()
        time.sleep(0.25)
        with pytest.raises(ImuError, match=rf"bno08x-rvc on {emu.port}: silent for \d+ ms"):
            imu.check()


def test_a_port_that_vanishes_is_named(Reader):
    emu = ImuEmulator("bno08x-rvc", payload).start()
    with Reader("bno08x-rvc", emu.port) as imu:
        emu.vanish()
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            try:
                imu.check()
            except ImuError as error:
                message = str(error)
                break
            time.sleep(0.01)
        else:
            pytest.fail("no ImuError after the port vanished")
    assert emu.port in message
    assert "gone" in message or "silent" in message


def silent(sensor: str = "bno08x-rvc") -> ImuEmulator:
    """An emulator that sends nothing from the start (not one frame before the port opens)."""
    emu = ImuEmulator(sensor, payload)
    emu.go_silent()
    return emu


def test_no_bytes_at_all_says_check_the_wiring(Reader):
    with (
        silent() as emu,
        pytest.raises(ImuError, match=r"no bytes at all: check the wiring.*PS0"),
    ):
        Reader("bno08x-rvc", emu.port, first_frame=0.3).open()


def test_bytes_but_no_frame_says_wrong_baud(Reader):
    with silent() as emu:
        stop = threading.Event()

        def babble() -> None:  # what a sender at another baud rate looks like: no checksum holds
            while not stop.wait(0.01):
                emu.write_raw(bytes(range(0, 255, 3)))

        thread = threading.Thread(target=babble)
        thread.start()
        try:
            with pytest.raises(ImuError, match=r"\d+ bytes but no valid frame .*wrong baud rate"):
                Reader("bno08x-rvc", emu.port, first_frame=0.3).open()
        finally:
            stop.set()
            thread.join()


def test_a_bno055_reader_on_another_sensor_says_none_answers(Reader):
    with (
        ImuEmulator("bno08x-rvc", payload) as emu,
        # Mostly nothing answers as a BNO055 would; now and then the stream holds the 3 bytes
        # of a 1-byte read's reply (0xBB 0x01 x) by chance, and the chip id is x: both named.
        pytest.raises(
            ImuError,
            match=r"bno055 on .*: (no BNO055 answers: .* bytes came back|not a BNO055: its chip "
            r"id reads 0x[0-9a-f]{2}, expected 0xa0)",
        ),
    ):
        Reader("bno055", emu.port, first_frame=1.5).open()


def test_a_missing_port_is_one_clear_line(Reader):
    with pytest.raises(ImuError, match="IMU bno055 on /dev/nonexistent-imu: cannot open"):
        Reader("bno055", "/dev/nonexistent-imu").open()


def test_an_unknown_sensor_is_refused(Reader):
    with pytest.raises(ImuError, match="expected one of bno08x-rvc, bno055"):
        Reader("mpu6050", "/dev/null")


def test_the_emulators_history_interpolates_between_samples():
    history = OrientationHistory()
    turn = lambda t: tuple(from_scipy(Rotation.from_euler("z", 10.0 * t, degrees=True).as_quat()))  # noqa: E731
    for k in range(10):
        history.add(0.01 * k, turn(0.01 * k))
    for t in (0.0, 0.003, 0.0125, 0.05, 0.0899):
        assert math.degrees(geodesic_angle(history.at(t), turn(t))) < 1e-9
    assert history.at(-1.0) == turn(0.0) and history.at(5.0) == turn(0.09)


def _filled_pty() -> tuple[int, serial.Serial, Wire]:
    """A pty whose far end reads nothing: its queues filled to the brim. The kernel moves what
    the slave holds to the master's side in the background, so a write refused now may be
    taken a moment later: filled until a pause after a refusal frees no room for one byte."""
    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), 115_200, timeout=0.02)
    os.close(slave)
    wire = Wire(port)
    while True:
        taken = 0
        for size in (256, 1):
            with contextlib.suppress(BlockingIOError):
                while True:
                    taken += os.write(wire.fd, b"\x00" * size)
        if not taken:
            return master, port, wire
        time.sleep(0.05)  # for the kernel's move to the master's side


def test_a_request_into_a_full_output_queue_goes_out_whole_once_there_is_room():
    master, port, wire = _filled_pty()
    try:
        drained = bytearray()

        def drain() -> None:  # the far end reads again, a little later
            time.sleep(0.01)
            while bytes(drained[-4:]) != bytes((0xAA, 0x01, 0x20, 0x08)):
                drained.extend(os.read(master, 65536))

        reader = threading.Thread(target=drain)
        reader.start()
        wire.send(bytes((0xAA, 0x01, 0x20, 0x08)))  # blocked until the far end reads
        reader.join(timeout=5)
        assert not reader.is_alive() and drained.endswith(bytes((0xAA, 0x01, 0x20, 0x08)))
    finally:
        port.close()
        os.close(master)


def test_a_port_that_never_takes_the_request_is_a_serial_fault_not_a_hang():
    master, port, wire = _filled_pty()
    try:
        with pytest.raises(serial.SerialException, match="takes no bytes"):
            wire.send(bytes((0xAA, 0x01, 0x20, 0x08)))
    finally:
        port.close()
        os.close(master)
