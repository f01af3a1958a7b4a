"""``gimbal bench bus``: the control cycle on the bus, against the emulator with wire timing.

At 1 Mbps and 4 Mbps, three figures side by side:

1. the theoretical limit: bytes on the wire of one Sync Write of 3 Goal Positions plus one Sync
   Read (plain: 3 status packets; fast: 1) of 3 Present Positions, 10 bits per byte, Return
   Delay Time 0, nothing else on the line;
2. a bare dynamixel-sdk loop doing only that cycle (GroupSyncWrite.changeParam and txPacket
   with goals that change every cycle, then GroupSyncRead.fastSyncRead or the plain Sync
   Read), as fast as it goes;
3. the full control loop (``controller.loop.execute`` on :class:`DynamixelBackend`: planning's
   sampling, IK, the Hardware Error Status and watchdog checks, the CSV log), with a period so
   short that it never sleeps (its late ticks are the point here, not a fault), timed over its
   ticks as the bare loop is over its cycles (connecting and torque-on are not part of a cycle).

Then, for each IMU (a BNO08x streaming its frames, a BNO055 polled at 100 Hz), emulated in a
process of its own (an IMU is hardware of its own): the bare loop again and the full loop reading
it as a run reads it, by :class:`controller.imu.process.ImuProcess` (its reader in a process of
its own too): what reading it costs the loop, as a share of the bare loop (the goal: at least
90 %). Both run beside the emulator, whose own work (~1 % of the host's core here) a real sensor
does not ask of the host: the ratio is the reading's cost, with one part of the emulator's still
in it (a BNO055's emulator answers only when asked: its answers, ~0.5 % of that core, fall on
the reading's side). These compare separate runs, and a shared machine's slow spell can cover
one and miss the next (here such figures moved by up to ~15 % between bench runs, some above
100 %); so the reading's cost to the full loop is measured again inside one run each
(:func:`reading_share`): its reader process run and stopped in turn every half second, the
loop's rate in the one phase as a share of the other.

The emulator runs in a process of its own (as servos are hardware of their own: the host's
loop gets its core to itself) with ``--wire-timing``: an instruction reaches the servos only
once its bytes have crossed the line, after whatever was on it, and each reply is held for its
own bytes, so no loop can beat the limit. The pty adds no USB latency, so a real FTDI adapter
at latency timer 1 ms is slower by about 1 ms per read. Each loop is run five times,
alternating, and the best run counts (noise on a shared machine only ever slows a run).
Figures vary with the machine; the ratios mean the most.
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

from controller.config import load_config
from controller.dynamixel.backend import DynamixelBackend
from controller.dynamixel.bus import REAL_SDK
from controller.dynamixel.turns import TurnStore
from controller.loop import execute
from controller.planner import plan
from controller.runlog import RunLog
from controller.tour import Tour, Waypoint
from sim.emulator.priority import as_hardware
from sim.imu_emulator import IMU_SENSORS

IDS = (1, 2, 3)
ADDR_GOAL, ADDR_PRESENT = 116, 132


def cycle_bytes(n: int = 3, fast: bool = True) -> int:
    """Bytes on the wire of one Sync Write of ``n`` 4-byte goals + one Sync Read of ``n`` 4-byte
    positions and its replies (e-Manual Protocol 2.0 packet layouts, no byte stuffing)."""
    header = 4 + 1 + 2  # FF FF FD 00, id, length
    sync_write = header + 1 + 4 + n * (1 + 4) + 2  # inst, addr+len, (id + data) each, CRC
    sync_read = header + 1 + 4 + n + 2
    fast_replies = header + 1 + n * (1 + 1 + 4 + 2)  # one packet: (error, id, data, CRC) each
    plain_replies = n * (header + 1 + 1 + 4 + 2)  # a packet per servo: inst, error, data, CRC
    replies = fast_replies if fast else plain_replies
    return sync_write + sync_read + replies


def limit_hz(baudrate: int, fast: bool) -> float:
    """Cycles per second the wire allows at ``baudrate`` [bit/s] (10 bits per byte)."""
    return baudrate / (10 * cycle_bytes(fast=fast))


def bare_loop(port: str, baudrate: int, fast: bool, cycles: int) -> float:
    """Cycles per second of a bare SDK loop: Sync Write of goals, (Fast) Sync Read."""
    sdk = REAL_SDK
    handle = sdk.port(port)
    if not (handle.openPort() and handle.setBaudRate(baudrate)):
        raise RuntimeError(f"cannot open {port} at {baudrate} bps")
    ph = sdk.packet_handler()
    try:
        write = sdk.sync_write(handle, ph, ADDR_GOAL, 4)
        read = sdk.sync_read(handle, ph, ADDR_PRESENT, 4)
        # Goals that change every cycle, as a control loop's do (the SDK rebuilds a changed
        # Sync Write's parameters): two poses one tick apart, bytes made before the clock runs.
        poses = [[list(v.to_bytes(4, "little")) for _ in IDS] for v in (2048, 2049)]
        for i in IDS:
            write.addParam(i, poses[0][0])
            read.addParam(i)
        rx = read.fastSyncRead if fast else read.txRxPacket  # type: ignore[attr-defined]
        failed = 0
        start = time.perf_counter()
        for n in range(cycles):
            pose = poses[n & 1]
            for i, data in zip(IDS, pose, strict=True):
                write.changeParam(i, data)
            write.txPacket()
            failed += rx() != 0  # a bare loop has no retry: count, as the timeout is paid
        rate = cycles / (time.perf_counter() - start)
        if failed > cycles // 100:
            raise RuntimeError(f"bare loop: {failed} of {cycles} reads failed against the emulator")
        return rate
    finally:
        handle.closePort()


def full_loop(
    port: str,
    baudrate: int,
    fast: bool,
    yaw_deg: float,
    turns: TurnStore,
    imu: tuple[str, str] | None = None,
) -> tuple[float, int]:
    """Ticks per second of the whole control loop on a yaw of ``yaw_deg``; (rate, ticks).
    ``turns``: the emulated gimbal's own saved turn counts (each emulator is a new gimbal);
    ``imu``: (sensor, port) of an IMU the loop reads too, as a run does (a reader process)."""
    cfg = load_config()
    backend = _backend(port, baudrate, fast, turns)
    tour = _yaw_tour(yaw_deg)
    with contextlib.ExitStack() as stack:
        sensor = None
        if imu is not None:
            from controller.config import ImuConfig
            from controller.imu.process import ImuProcess

            # As a run reads it. A still IMU older than 0.1 s is a stalled reader: a fault here.
            sensor = stack.enter_context(ImuProcess(*imu))
            imu_cfg = ImuConfig(sensor=imu[0], port=imu[1])
        return _full_loop(backend, cfg, tour, (sensor, imu_cfg) if sensor is not None else None)


def _backend(port: str, baudrate: int, fast: bool, turns: TurnStore) -> DynamixelBackend:
    """The full loop's backend: a period so short it never sleeps (the bus sets the pace)."""
    return DynamixelBackend(
        load_config(),
        1.0 / 4000,
        port=port,
        baudrate=baudrate,
        fast_read=fast,
        watchdog_s=0.5,
        return_delay_zero=True,
        turns=turns,
    )


def _yaw_tour(yaw_deg: float) -> Tour:
    """One move, a yaw of ``yaw_deg`` (as fast as the limits allow: at ~1 kHz in loop time at
    4 kHz it takes ~4x longer)."""
    half = math.radians(yaw_deg) / 2
    return Tour(
        name="bench",
        description=None,
        source="<bench>",
        start=(1.0, 0.0, 0.0, 0.0),
        waypoints=(Waypoint(index=1, q=(math.cos(half), 0.0, 0.0, math.sin(half)), hold=0.0),),
    )


def _full_loop(
    backend: DynamixelBackend,
    cfg: Any,
    tour: Tour,
    imu: Any,
    settle: float = 0.0,
    ends: list[float] | None = None,
) -> tuple[float, int]:
    """``ends``: filled with each tick's end (perf_counter) [s]."""
    ends = [] if ends is None else ends
    with tempfile.TemporaryDirectory() as tmp, backend as b:
        traj = plan(tour, cfg.motion_limits(), cfg.gimbal(), start_joints=b.read().position)
        # The loop's ticks alone, from the first tick's end to the last one's, as the bare
        # loop's clock runs only over its cycles: the connect checks and torque-on before the
        # first tick (~2 % of a run at 4 Mbps) are no part of the cycle.
        with RunLog(Path(tmp) / "bench.csv", {}, extra=("imu",) if imu else ()) as log:
            result = execute(
                traj,
                b,
                cfg.gimbal(),
                log,
                settle=settle,
                on_tick=lambda _: ends.append(time.perf_counter()),
                imu=imu,
            )
    return (len(ends) - 1) / (ends[-1] - ends[0]), result.ticks


#: How long the reader runs, then stands, in turn, in :func:`reading_share` [s]; the ticks of
#: a phase's first ``_SETTLE_S`` are not counted (the scheduler and caches catch up).
PHASE_S, _SETTLE_S = 0.5, 0.05


def reading_share(
    port: str, baudrate: int, fast: bool, sensor: str, turns: TurnStore, seconds: float
) -> tuple[float, int]:
    """The full loop's rate while an IMU's reader process runs, as a share of its rate while the
    reader stands (SIGSTOP), alternating every ``PHASE_S`` inside one run of ``seconds`` at a
    held pose: (best phase's rate of the one / of the other, phases of each). Separate runs
    compare moments of a shared machine, whose slow spells can cover a whole run; inside one
    run each spell falls on both. A stopped reader reads nothing, as a loop without an IMU
    does (the loop still looks for news: one load a tick); its emulator goes on as beside the
    bare loop: a BNO055's waits to be asked, a BNO08x's streams into the pty."""
    from controller.config import ImuConfig
    from controller.imu.process import ImuProcess

    cfg = load_config()
    backend = _backend(port, baudrate, fast, turns)
    tour = _yaw_tour(0.5)
    ends: list[float] = []
    phases: list[tuple[float, bool]] = []  # (when, reader running), in order
    stop = threading.Event()
    with imu_emulator(sensor) as imu_port, ImuProcess(sensor, imu_port, silence=math.inf) as imu:
        pid = imu.pid
        assert pid is not None

        def alternate() -> None:
            running = True
            while not stop.wait(PHASE_S):
                running = not running
                os.kill(pid, signal.SIGCONT if running else signal.SIGSTOP)
                phases.append((time.perf_counter(), running))
            os.kill(pid, signal.SIGCONT)

        switcher = threading.Thread(target=alternate, name="reader phases", daemon=True)
        phases.append((time.perf_counter(), True))
        switcher.start()
        try:
            imu_cfg = ImuConfig(sensor=sensor, port=imu_port)
            _full_loop(backend, cfg, tour, (imu, imu_cfg), settle=seconds, ends=ends)
        finally:
            stop.set()
            switcher.join()
    best: dict[bool, float] = {True: 0.0, False: 0.0}
    counted = {True: 0, False: 0}
    for (start, running), (end, _) in itertools.pairwise([*phases, (math.inf, False)]):
        a = bisect.bisect_left(ends, start + _SETTLE_S)
        b = bisect.bisect_left(ends, end)
        if b - a > 10:
            best[running] = max(best[running], (b - a - 1) / (ends[b - 1] - ends[a]))
            counted[running] += 1
    if not (best[True] and best[False]):
        raise RuntimeError(f"reading share: too few ticks in a phase ({counted})")
    return best[True] / best[False], min(counted.values())


@contextlib.contextmanager
def _serving(command: list[str], cores: set[int] | None, what: str) -> Iterator[str]:
    """``command`` (an emulator that prints its pty's path first) at the priority of hardware,
    on ``cores`` (None: anywhere); yields the path, and stops it with SIGINT at the end."""
    proc = subprocess.Popen(
        as_hardware(command),
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=(lambda: os.sched_setaffinity(0, cores)) if cores else None,
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        if not port.startswith("/dev/"):
            raise RuntimeError(f"{what} did not start (printed {port!r})")
        yield port
    finally:
        proc.send_signal(signal.SIGINT)  # its clean stop
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _cpus() -> list[int]:
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


@contextlib.contextmanager
def imu_emulator(sensor: str) -> Iterator[str]:
    """``python -m sim.imu_emulator SENSOR`` in a process of its own (an IMU is hardware of its
    own too), at the priority of hardware, on the host's cores; yields its pty. Not on the servos'
    emulator's core: there its frames delay the servos' wire-timed replies, which no real IMU
    can do (seen: 82 % of the bare loop at 4 Mbps against 95 % on the host's core, one run), while
    on the host's its little work is charged to the host, if to anything: the cautious side."""
    cpus = _cpus()
    host = set(cpus[:-1]) if len(cpus) >= 2 else None
    command = [sys.executable, "-m", "sim.imu_emulator", sensor]
    with _serving(command, host, "the IMU emulator") as port:
        yield port


@contextlib.contextmanager
def emulator(baudrate: int) -> Iterator[str]:
    """``gimbal emulate --wire-timing`` in a process of its own; yields its pty. (In a thread of
    this process it would share the GIL with the SDK's busy-polling reads and the loop: then
    the bench measures the two fighting over one interpreter, not the host.)

    With two or more cores the emulator gets the last one and this process the others, for as
    long as the emulator runs: servos are hardware of their own, and left to the scheduler the
    two busy-waiting processes now and then share a core, which makes a whole run ~1.5x slower
    (per-run medians of 600 or 1000 µs a cycle at 4 Mbps, either loop, at random). It runs at
    the priority of hardware where allowed (:func:`sim.emulator.priority.as_hardware`): on that
    core it still shares the machine with whatever else runs there."""
    cpus = _cpus()
    servo_core = {cpus[-1]} if len(cpus) >= 2 else None
    command = [sys.executable, "-m", "sim.emulator", "--wire-timing", "--baud", str(baudrate)]
    try:
        with _serving(command, servo_core, "the emulator") as port:
            if servo_core:
                os.sched_setaffinity(0, set(cpus[:-1]))
            yield port
    finally:
        if servo_core:
            os.sched_setaffinity(0, set(cpus))


def main(quick: bool = False, out: TextIO | None = None) -> dict[str, Any]:
    out = out or sys.stdout
    cycles = 300 if quick else 2000
    yaw = 5.0 if quick else 30.0
    repeats = 1 if quick else 5
    in_run_s = 1.5 if quick else 8.0
    in_run: list[str] = []  # the second table's rows
    figures: dict[str, Any] = {}
    print(
        "One cycle = Sync Write of 3 goals + Sync Read of 3 positions; emulator with wire "
        "timing, Return Delay Time 0.",
        file=out,
    )
    header = (
        f"  {'baud':>9}  {'read':5}  {'bytes':>5}  {'limit':>8}  {'bare SDK':>15}  "
        f"{'full loop':>15}  {'full/bare':>9}  {'host/cycle':>10}  "
        f"{'+ BNO08x':>9}  {'+ BNO055':>9}"
    )
    print(header, file=out)
    for baud in (1_000_000, 4_000_000):
        for fast in (False, True):
            with emulator(baud) as port, tempfile.TemporaryDirectory() as state:
                turns = TurnStore(Path(state) / "turns.json")
                # Set Return Delay Time 0 (EEPROM) and the modes once, through the backend.
                with DynamixelBackend(
                    load_config(),
                    0.01,
                    port=port,
                    baudrate=baud,
                    return_delay_zero=True,
                    turns=turns,
                ):
                    pass
                bares, fulls = [], []
                # Per sensor: the bare loop and the full loop reading it, both beside its
                # emulator (a real IMU costs the host nothing; its emulator costs this host's
                # core ~1 % of its time: 100 wake-ups a second, ~0.1 ms each on this VM).
                beside: dict[str, list[float]] = {s: [] for s in IMU_SENSORS}
                reading: dict[str, list[float]] = {s: [] for s in IMU_SENSORS}
                # Quick: the IMU at the fastest setting only, where it matters most.
                sensors = IMU_SENSORS if not quick or (baud, fast) == (4_000_000, True) else ()
                targets = itertools.cycle((yaw, 0.0))  # there and back: each run from the last
                for _ in range(repeats):
                    bares.append(bare_loop(port, baud, fast, cycles))
                    fulls.append(full_loop(port, baud, fast, next(targets), turns)[0])
                    for sensor in sensors:
                        with imu_emulator(sensor) as imu_port:
                            beside[sensor].append(bare_loop(port, baud, fast, cycles))
                            imu = (sensor, imu_port)
                            rate = full_loop(port, baud, fast, next(targets), turns, imu)[0]
                            reading[sensor].append(rate)
                # The same reading's cost to the full loop alone, inside one run each.
                shares = {
                    s: reading_share(port, baud, fast, s, turns, in_run_s)[0] for s in sensors
                }
                bare, full_rate = max(bares), max(fulls)
                with_imu = {s: f"{max(reading[s]) / max(beside[s]):9.0%}" for s in sensors}
            limit = limit_hz(baud, fast)
            host_ms = (1 / full_rate - 1 / bare) * 1e3
            name = "fast" if fast else "plain"
            figures[f"{baud}/{name}"] = {
                "limit": limit,
                "bare": bare,
                "full": full_rate,
                **{f"bare beside {s}": max(beside[s]) for s in sensors},
                **{f"full+{s}": max(reading[s]) for s in sensors},
                **{f"in-run share {s}": shares[s] for s in sensors},
            }
            in_run.append(
                f"  {baud:>9}  {name:5}  "
                + "  ".join(
                    f"{shares[s]:8.1%}" if s in shares else f"{'—':>8}" for s in IMU_SENSORS
                )
            )
            print(
                f"  {baud:>9}  {name:5}  {cycle_bytes(fast=fast):>5}  {limit:6.0f} Hz  "
                f"{bare:6.0f} Hz ({bare / limit:4.0%})  "
                f"{full_rate:6.0f} Hz ({full_rate / limit:4.0%})  "
                f"{full_rate / bare:9.0%}  {host_ms:7.3f} ms  "
                f"{with_imu.get('bno08x-rvc', '—'):>9}  {with_imu.get('bno055', '—'):>9}",
                file=out,
            )
    print(
        "  (limit: wire time only; bare SDK and full loop as % of it; host/cycle: the full "
        "loop's extra time per cycle over the bare loop; + BNO08x, + BNO055: the full loop "
        "reading an IMU too (its reader in a process of its own, as a run's), as % of the bare "
        "loop, both beside the IMU's emulator, which a real sensor does not need)",
        file=out,
    )
    print(
        f"Reading an IMU, inside one full-loop run each ({in_run_s:g} s at a held pose, its "
        f"reader process run and stopped in turn, {PHASE_S:g} s each): the loop's rate while "
        "it runs, as % of its rate while it stands (best phase of each).",
        file=out,
    )
    print(f"  {'baud':>9}  {'read':5}  {'BNO08x':>8}  {'BNO055':>8}", file=out)
    for line in in_run:
        print(line, file=out)
    print(
        "  (each slow spell of a shared machine falls on both phases alike, which separate "
        "runs cannot promise: the + columns above move by up to ~15 % between bench runs here)",
        file=out,
    )
    return figures
