"""Signals never cut a bus transaction in half, and a person's pause never trips the watchdog.

The signal tests run ``gimbal run`` and the emulator each in a process of its own, as on real
hardware: the emulator's timing (a 6 ms adapter latency: every reply waits on the wire while
the SDK is inside its transaction) does not share the test's interpreter, and the SIGTERM lands
wherever the run happens to be. Before the fix, 5 of 6 such signals left torque on: the SDK's
port stayed marked busy and the stop path sent nothing.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time

import pytest

from controller.config import load_config
from controller.dynamixel.backend import DynamixelBackend
from controller.dynamixel.convention_check import Seen, Step, check_conventions
from tests.dxl_helpers import GIMBAL_TOML, ROOT, run_on_bus, short_tour
from tests.emulator_process import EmulatorProcess

#: Bound for one run to end after its signal [s] (a bound on a wait, not a measurement).
WAIT_S = 20.0


def _gimbal(args: list[str], tmp_path) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "controller.cli", *args]
    env = {**os.environ, "XDG_STATE_HOME": str(tmp_path)}
    return subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


@pytest.mark.parametrize(
    ("seed", "second"), [(k, None) for k in range(6)] + [(k, 0.002 + 0.01 * k) for k in range(3)]
)
def test_sigterm_at_a_random_moment_ends_with_torque_per_on_exit(seed, second, tmp_path):
    """``second``: a second SIGTERM that many seconds after the first, while the stop runs (an
    impatient person): it must not cut the stop short."""
    rng = random.Random(seed)
    with EmulatorProcess(["--adapter-latency", "6"]) as emu:
        proc = _gimbal(
            run_on_bus(short_tour(tmp_path), emu.port, tmp_path / "run.csv"),
            tmp_path,
        )
        try:
            # Wait for the run to be under way (torque on), then a random moment in its 2.7 s.
            deadline = time.monotonic() + WAIT_S
            while time.monotonic() < deadline and proc.poll() is None:
                if all(s["torque"] for s in emu.command("state")["servos"].values()):
                    break
                time.sleep(0.01)
            time.sleep(rng.uniform(0.0, 2.0))
            proc.terminate()  # SIGTERM
            if second is not None:
                time.sleep(second)
                proc.terminate()
            _, err = proc.communicate(timeout=WAIT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
        servos = emu.command("state")["servos"]
    if proc.returncode != 130:  # the whole of stderr: an assertion's repr would cut it short
        pytest.fail(f"exit {proc.returncode}, expected 130; stderr:\n{err}")
    assert {k: s["torque"] for k, s in servos.items()} == {"1": 0, "2": 0, "3": 0}, err
    assert "Traceback" not in err


# --- a person's pause ---------------------------------------------------------------------------


class SlowPerson:
    """An observer who takes ``seconds`` to read each prompt and to answer (longer than the
    servos' 100 ms watchdog), and saw each ring turn as told."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def watch(self, step: Step) -> None:
        time.sleep(self.seconds)

    def saw(self, step: Step) -> Seen:
        time.sleep(self.seconds)
        return Seen(direction=1)


@pytest.mark.watchdog
def test_a_person_answering_slowly_never_trips_the_watchdog(tmp_path):
    cfg = load_config(GIMBAL_TOML)
    with EmulatorProcess([]) as emu:
        with DynamixelBackend(cfg, 0.01, port=emu.port) as b:
            assert b.watchdog_units == 5  # the 100 ms default
            rows = check_conventions(b, cfg, observer=SlowPerson(0.4), joints=(0,))
            # Asked while still fed: after the check nothing talks to the servos, and on a
            # loaded machine the question itself may take longer than the 100 ms watchdog.
            with b.keep_alive():
                state = emu.command("state")["servos"]
        assert rows[0].ok, rows[0]  # it followed: no goal refused by a tripped watchdog
        assert state["1"]["bus_watchdog"] == 5  # armed, never tripped (-1)


@pytest.mark.watchdog
def test_a_pause_without_keep_alive_trips_the_watchdog_and_is_named(tmp_path):
    """The negative control: the same pause outside keep_alive() is a host stall, caught."""
    from controller.errors import CommunicationError

    cfg = load_config(GIMBAL_TOML)
    with EmulatorProcess([]) as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        b.enable_torque()
        time.sleep(0.4)
        with pytest.raises(CommunicationError, match=r"Bus Watchdog tripped.*sent nothing for"):
            b.tick()


@pytest.mark.watchdog
def test_a_stall_before_a_pause_is_named_when_the_pause_ends(tmp_path):
    """The host stalls just before a person's pause (the watchdog trips), then the heartbeat
    runs and the line is busy again: the end of the pause still finds the trip and names it,
    instead of the next move's goal being refused with a bare Data Range Error."""
    from controller.errors import CommunicationError

    cfg = load_config(GIMBAL_TOML)
    with EmulatorProcess([]) as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        b.enable_torque()
        time.sleep(0.4)  # the stall: nothing sent for 4 watchdog times
        tripped = r"servo 1 \(outer\): the Bus Watchdog trip"
        with pytest.raises(CommunicationError, match=tripped), b.keep_alive():
            time.sleep(0.15)  # heartbeats: the last traffic is recent at the end
        assert emu.command("state")["servos"]["1"]["bus_watchdog"] == -1


@pytest.mark.watchdog
def test_a_goal_refused_by_a_tripped_watchdog_is_named_as_a_stall(tmp_path):
    """Torque on again (the next move of `gimbal live`) after the watchdog tripped: the servo
    refuses Goal Position with Data Range Error; the error says why (the host's silence)."""
    from controller.errors import CommunicationError

    cfg = load_config(GIMBAL_TOML)
    with EmulatorProcess([]) as emu, DynamixelBackend(cfg, 0.01, port=emu.port) as b:
        b.enable_torque()
        time.sleep(0.4)
        b.read()  # traffic again: the silence alone no longer tells
        with pytest.raises(CommunicationError, match=r"the Bus Watchdog tripped.*refuses goals"):
            b.enable_torque()
