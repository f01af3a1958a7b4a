"""What the IMU's reader process adds to the reader thread (both are run through the same
protocol tests in tests/test_imu_serial.py): its lifetime is the parent's, a Ctrl-C at the
terminal is the parent's to handle, and its own death is a clear fault, not a frozen reading.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.errors import ImuError
from controller.imu.process import ImuProcess
from sim.imu_emulator import ImuEmulator

ROOT = Path(__file__).resolve().parent.parent


def still(t: float) -> tuple[float, ...]:
    return (1.0, 0.0, 0.0, 0.0)


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, ended but not yet reaped, counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def wait_until(done, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_the_child_runs_in_its_own_process_group_and_ignores_a_ctrl_c():
    """The terminal sends Ctrl-C to its foreground group; the run must stop the gimbal with the
    IMU still read, so the child is elsewhere, and ignores a SIGINT sent to it anyway."""
    with ImuEmulator("bno08x-rvc", still) as emu, ImuProcess("bno08x-rvc", emu.port) as imu:
        assert imu.pid is not None and imu.pid != os.getpid()
        assert os.getpgid(imu.pid) == imu.pid != os.getpgid(0)
        os.kill(imu.pid, signal.SIGINT)
        frames = imu.frames
        assert imu.wait_for(frames + 20, 2.0)  # still reading
        imu.check()


def test_close_ends_the_child_and_frees_the_port():
    with ImuEmulator("bno08x-rvc", still) as emu:
        imu = ImuProcess("bno08x-rvc", emu.port)
        imu.open()
        pid = imu.pid
        assert pid is not None and alive(pid)
        imu.close()
        assert not alive(pid)
        with ImuProcess("bno08x-rvc", emu.port) as again:  # the port opens again
            assert again.wait_for(again.frames + 5, 2.0)


def test_a_killed_reader_process_is_a_fault_naming_it():
    with ImuEmulator("bno08x-rvc", still) as emu, ImuProcess("bno08x-rvc", emu.port) as imu:
        imu.check()
        os.kill(imu.pid, signal.SIGKILL)
        seen: list[str] = []

        def named() -> bool:  # a check may first see the silence, until the pipe's end arrives
            try:
                imu.check()
            except ImuError as error:
                seen.append(str(error))
            return any("reader process ended" in message for message in seen)

        assert wait_until(named, 2.0), f"no check named the reader's end: {seen}"
        ended = r"bno08x-rvc on \S+: its reader process ended \(exit status -9\)"  # SIGKILL
        assert re.search(ended, seen[-1]), seen
        assert all("silent for" in message for message in seen[:-1]), seen


PARENT = """
import sys, time
from controller.imu.process import ImuProcess
imu = ImuProcess("bno08x-rvc", sys.argv[1]).__enter__()
print(imu.pid, flush=True)
time.sleep(60)
"""


def test_the_child_ends_when_its_parent_dies_without_closing_it():
    """A parent killed outright (SIGKILL, no cleanup at all) leaves no child holding the port:
    the child's stdin closes with the parent, and it stops."""
    with ImuEmulator("bno08x-rvc", still) as emu:
        parent = subprocess.Popen(
            [sys.executable, "-c", PARENT, emu.port], stdout=subprocess.PIPE, text=True, cwd=ROOT
        )
        try:
            assert parent.stdout is not None
            child = int(parent.stdout.readline())
            assert alive(child)
        finally:
            parent.kill()
            parent.wait()
        assert wait_until(lambda: not alive(child), 5.0), "the reader outlived its parent"
        with ImuProcess("bno08x-rvc", emu.port) as again:
            assert again.wait_for(again.frames + 5, 2.0)


def test_its_readings_are_stamped_on_the_parents_clock():
    """CLOCK_MONOTONIC is one clock for every process: a reading's stamp is never after the
    moment the parent takes it, and readings keep coming as the parent's clock runs on."""
    with ImuEmulator("bno08x-rvc", still) as emu, ImuProcess("bno08x-rvc", emu.port) as imu:
        assert imu.clock is time.monotonic
        before = time.monotonic()
        frames = imu.frames
        assert imu.wait_for(frames + 10, 2.0)
        reading = imu.latest()
        assert reading is not None
        assert before <= reading.t <= time.monotonic()


def test_each_new_reading_reaches_latest_without_a_wait():
    """A tick only looks at the news counter the child steps after each record: new frames must
    still show in ``latest()`` alone (no ``wait_for`` or failed ``check`` to read the pipe for
    them), each newer than the last."""
    with ImuEmulator("bno08x-rvc", still) as emu, ImuProcess("bno08x-rvc", emu.port) as imu:
        first = imu.latest()
        assert first is not None
        seen = [first]
        deadline = time.monotonic() + 10.0
        while len(seen) < 30 and time.monotonic() < deadline:
            reading = imu.latest()
            assert reading is not None
            if reading is not seen[-1]:
                seen.append(reading)
            time.sleep(0.001)
        assert len(seen) == 30, f"latest() saw {len(seen)} readings in 10 s"
        assert all(a.t < b.t for a, b in itertools.pairwise(seen))  # never an older one
        assert imu.stats.missed == 0  # and the child lost no frame on the way


def shrink_pipe(imu: ImuProcess) -> None:
    """The pipe from the child holds 4 KiB instead of 64: a pause fills it in ~0.4-1.4 s."""
    fcntl.fcntl(imu._fd, fcntl.F_SETPIPE_SZ, 4096)


@pytest.mark.parametrize("sensor", ["bno08x-rvc", "bno055"])
def test_a_pause_longer_than_the_pipe_holds_reads_as_neither_silence_nor_faults(sensor):
    """A step-through pause stops the loop's reading for as long as a person talks: the child's
    records fill the pipe, and the later ones are dropped. What the pipe then holds is older
    than what was dropped: taking it as the newest would stop the run with a silence of the
    pause's length, and a BNO08x's bytes passed over must not count as frames missed, bad
    checksums or bytes outside frames. The next reading is fresh."""
    with ImuEmulator(sensor, still) as emu, ImuProcess(sensor, emu.port) as imu:
        shrink_pipe(imu)
        time.sleep(3.0)
        imu.latest()
        assert imu._news is not None and imu._news.dropped() > 0  # the pipe did fill
        imu.check()  # not "silent for 2000 ms"

        def fresh() -> bool:
            reading = imu.latest()
            return reading is not None and time.monotonic() - reading.t < 0.5  # not 2.6 s

        assert wait_until(fresh, 2.0)
        imu.check()
        assert imu.stats.problems() == "", imu.stats


def test_a_sensor_that_fell_silent_during_a_pause_is_still_caught():
    """The silence clock restarts when the reader takes the newest again, not later: a sensor
    that stopped during the pause is named within the silence limit of the pause's end."""
    with ImuEmulator("bno08x-rvc", still) as emu, ImuProcess("bno08x-rvc", emu.port) as imu:
        shrink_pipe(imu)
        time.sleep(2.5)
        emu.go_silent()
        time.sleep(0.5)
        imu.latest()
        seen: list[str] = []

        def named() -> bool:
            try:
                imu.check()
            except ImuError as error:
                seen.append(str(error))
            return bool(seen)

        assert wait_until(named, 2.0), "the silent sensor was never named"
        assert "silent for" in seen[0], seen
