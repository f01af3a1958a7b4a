"""Faults injected mid-run into the emulator end in the deliberate stop, through ``gimbal run``.

Each run goes through ``controller.cli.main`` with ``--backend dynamixel --port <pty>``: the exit
code is non-zero, stderr is ONE line naming the servo, the fault and the next step, the run log
is complete up to the fault with ``"ended": {"status": "fault"}`` in its sidecar, and after the
controller stopped no goal reached a servo except the hold (goal = where it stood).
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from controller.cli import main
from tests.dxl_helpers import GIMBAL_TOML, RecordingEmulator, run_on_bus, short_tour

IDS = (1, 2, 3)
#: How far a hold may be from the present position when it arrives [ticks]: the servo may still
#: creep a tick or two between the read the hold comes from and the write.
HOLD_TOLERANCE = 3


def _run(
    emu: RecordingEmulator, tmp: Path, capsys: pytest.CaptureFixture[str]
) -> tuple[int, str, Path]:
    log = tmp / "run.csv"
    code = main(run_on_bus(short_tour(tmp), emu.port, log, "--rate", "100"))
    return code, capsys.readouterr().err, log


def _later(seconds: float, action: Callable[[], object]) -> threading.Timer:
    timer = threading.Timer(seconds, action)
    timer.daemon = True
    timer.start()
    return timer


def _check_stop(emu: RecordingEmulator, log: Path, stop_t: float) -> None:
    """The log is complete up to the fault; after ``stop_t`` only holds reached the servos."""
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    ended = meta["ended"]
    assert ended["status"] == "fault", ended
    rows = log.read_text().splitlines()[1:]
    assert meta["rows"] == len(rows) > 10
    assert ended["ticks"] <= len(rows) <= ended["ticks"] + 1  # the faulty tick may be unlogged
    assert float(rows[-1].split(",")[0]) <= ended["at"] + 1e-9
    after = [e for e in emu.events("goal") if e.t >= stop_t]
    for e in after:
        assert abs(e.value - e.present) <= HOLD_TOLERANCE, f"goal after the stop: {e}"


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def emu():
    with RecordingEmulator() as e:
        yield e


def test_dropped_replies_of_one_servo_stop_the_run(emu, tmp_path, capsys):
    emu.drop_replies(2, after=120)  # about 1 s into the run
    code, err, log = _run(emu, tmp_path, capsys)
    line = _one_line(err)
    assert code != 0
    assert re.search(r"servo 2 \(middle\).*no reply.*3 tries.*gimbal doctor", line), line
    (first,) = emu.events("fault", 2)[:1]
    _check_stop(emu, log, first.t)
    assert [emu.value(i, "Torque_Enable") for i in (1, 3)] == [0, 0]  # released once stopped


def test_corrupt_replies_beyond_the_retry_budget_stop_the_run(emu, tmp_path, capsys):
    _later(0.8, lambda: emu.corrupt_replies(2))
    code, err, log = _run(emu, tmp_path, capsys)
    line = _one_line(err)
    assert code != 0
    assert re.search(r"servo 2 \(middle\).*corrupt reply.*cable", line), line
    _check_stop(emu, log, emu.events("fault", 2)[0].t)


def test_replies_delayed_past_the_timeout_stop_the_run(emu, tmp_path, capsys):
    _later(0.8, lambda: emu.delay_replies(0.08, servo_id=3))
    code, err, log = _run(emu, tmp_path, capsys)
    line = _one_line(err)
    assert code != 0
    assert re.search(r"servo 3 \(inner\).*no reply.*gimbal doctor", line), line
    _check_stop(emu, log, emu.events("fault", 3)[0].t)


def test_overload_mid_run_stops_with_the_reboot_hint(emu, tmp_path, capsys):
    # The emulator's clock is the monotonic clock here: the fault fires between these two.
    earliest = time.monotonic() + 1.0
    emu.inject_hardware_error(1, "overload", after=1.0)
    latest = time.monotonic() + 1.0
    code, err, log = _run(emu, tmp_path, capsys)
    line = _one_line(err)
    assert code != 0
    assert re.search(r"servo 1 \(outer\).*hardware error: overload.*gimbal reboot 1", line), line
    reads = emu.events("hw_read", 1)
    seen = [e for e in reads if e.hardware_error]
    # The first tick's read after the fault sees it (the Alert bit of its status packet) and
    # stops the run: no read saw it before it fired, and the first read surely after it did.
    # No wall-clock bound is asserted, since a loaded machine may run late.
    after = [e for e in reads if e.t > latest]
    assert seen and after and after[0].hardware_error
    assert earliest <= seen[0].t <= after[0].t
    _check_stop(emu, log, seen[0].t)


def test_port_vanishing_mid_run_is_one_line_not_a_traceback(emu, tmp_path, capsys):
    _later(0.8, emu.vanish)
    code, err, log = _run(emu, tmp_path, capsys)
    line = _one_line(err)
    assert code != 0
    assert re.search(r"port /dev/\S+ vanished.*unplugged.*reconnect", line), line
    assert "Traceback" not in err
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    assert meta["ended"]["status"] == "fault"


def test_a_single_corrupt_reply_within_the_budget_is_survived(emu, tmp_path, capsys):
    emu.corrupt_replies(2, every=60)  # a few isolated bad CRCs over the run
    code, err, log = _run(emu, tmp_path, capsys)
    assert code == 0, err
    assert emu.stats.corrupted >= 2
    meta = json.loads(log.with_suffix(".csv.json").read_text())
    assert meta["ended"]["status"] == "ok"
    # The sidecar has the bus' own account: every bad CRC the emulator sent was seen and retried.
    link = meta["link"]
    assert link["corrupt"] == emu.stats.corrupted and link["retries"] >= link["corrupt"]
    assert link["latency_timer_from"] == "assumed" and link["fast_sync_read"] is True


@pytest.mark.watchdog
def test_a_stalled_host_is_caught_by_the_watchdog_check(emu, tmp_path):
    """The host freezes for 0.3 s mid-run (longer than the 100 ms Bus Watchdog): the servos
    stop and refuse goals, which a Sync Write cannot report. The next tick finds the silence,
    reads Bus Watchdog, and stops the run with the named fault instead of carrying on blind."""
    from controller.errors import CommunicationError
    from controller.session import run_tour

    stalled = []

    def stall(t: float, total: float) -> None:  # called by the loop every 50 ticks
        if t >= 0.5 and not stalled:
            stalled.append(time.monotonic())
            time.sleep(0.3)

    log = tmp_path / "run.csv"
    with pytest.raises(CommunicationError, match=r"servo 1 \(outer\): the Bus Watchdog tripped"):
        run_tour(
            short_tour(tmp_path),
            GIMBAL_TOML,
            backend="dynamixel",
            port=emu.port,
            rate_hz=100,
            log=log,
            progress=stall,
        )
    assert stalled
    # The goal written just before the stall may land while it begins; none comes after it.
    _check_stop(emu, log, stalled[0] + 0.05)


@pytest.mark.watchdog
def test_a_stall_while_the_replies_are_on_their_way_is_caught_before_the_next_goal(emu, tmp_path):
    """The Sync Read goes out at a tick's end and its replies are taken at the next tick's
    start, the loop's work (log rows, the plan's sample, a viewer's frame) in between. A stall
    there (a garbage collection, a log write the disk holds up) ends with replies that look
    fresh, yet the servos heard nothing for its length and stopped. The goal after it is not
    sent: the watchdog is read first, and the run stops naming the silence."""
    from controller.config import load_config
    from controller.dynamixel.backend import DynamixelBackend
    from controller.errors import CommunicationError
    from controller.loop import TrackingGuard, execute
    from controller.planner import plan
    from controller.runlog import RunLog
    from controller.tour import load_tour

    cfg = load_config(GIMBAL_TOML)
    stalled: list[float] = []
    ticks = [0]

    def stall(state: object) -> None:  # after each tick, its Sync Read on the wire
        ticks[0] += 1
        if ticks[0] == 40:
            stalled.append(time.monotonic())
            time.sleep(0.3)
            stalled.append(time.monotonic())

    log = tmp_path / "run.csv"
    with DynamixelBackend(cfg, 0.01, port=emu.port) as backend:
        traj = plan(
            load_tour(short_tour(tmp_path)),
            cfg.motion_limits(),
            cfg.gimbal(),
            start_joints=backend.read().position,
        )
        with RunLog(log, {}) as run_log, pytest.raises(CommunicationError) as caught:
            execute(
                traj,
                backend,
                cfg.gimbal(),
                run_log,
                tracking=TrackingGuard.from_config(cfg),
                on_tick=stall,
            )
    message = str(caught.value)
    assert "the Bus Watchdog tripped: this host sent nothing for" in message, message
    silent_ms = float(re.search(r"sent nothing for (\d+) ms", message).group(1))
    assert 300 <= silent_ms < 1000
    # Tripped while the host slept, the servos refuse goals: none but the hold went to them.
    _check_stop(emu, log, stalled[0])


@pytest.mark.watchdog
def test_a_slow_loop_does_not_trip_the_watchdog(emu, tmp_path):
    """At 5 Hz the host is silent 200 ms between ticks: the watchdog is armed at 2.5 periods
    (500 ms) instead of the 100 ms default, so a healthy slow run is not mistaken for a stall."""
    from controller.config import load_config
    from controller.dynamixel.backend import DynamixelBackend
    from controller.session import run_tour

    assert DynamixelBackend(load_config(GIMBAL_TOML), 0.2, port=emu.port).watchdog_units == 25
    assert DynamixelBackend(load_config(GIMBAL_TOML), 0.01, port=emu.port).watchdog_units == 5
    outcome = run_tour(
        short_tour(tmp_path),
        GIMBAL_TOML,
        backend="dynamixel",
        port=emu.port,
        rate_hz=5,
        log=tmp_path / "run.csv",
        settle=0.0,
    )
    assert outcome.result.status == "ok"
    assert [emu.value(i, "Bus_Watchdog") for i in IDS] == [0, 0, 0]  # disarmed, never tripped
    assert outcome.result.final_err_deg < 1.0  # the servos followed to the end
