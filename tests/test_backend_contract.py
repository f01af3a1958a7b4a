"""The Backend contract (``controller.backend.Backend``), run against every backend.

Each test takes ``case``: one entry of ``BACKEND_CASES``. A case knows how to open its backend at
given joint angles (a context manager yielding a *not yet entered* backend, so the fixture can own
any emulator, pty or thread behind it), how far from a goal its servos may stop (the friction dead
band), whether its clock is simulated, and how to see from outside whether torque is on (the
MuJoCo actuators' state; the emulator's Torque Enable register). Adding the Dynamixel backend
over the pty emulator is one more ``BackendCase`` appended to the list.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from controller.backend import Backend, JointState
from controller.errors import ConfigError
from sim.model import servo_model
from sim.mujoco_backend import MujocoBackend

TICK = 2 * math.pi / 4096  # one encoder tick [rad]
START = (0.25, -0.4, 1.1)  # joint angles the backends are opened at [rad]; not on the tick grid

Opener = Callable[[tuple[float, float, float]], contextlib.AbstractContextManager[Backend]]


@dataclass(frozen=True)
class BackendCase:
    """How to open one backend for the contract tests."""

    name: str
    open: Opener  # open(initial joints [rad]) -> context manager yielding an un-entered backend
    dead_band: float  # [rad] how far from a held goal the joints may come to rest
    simulated_time: bool  # tick() advances time by exactly ``period`` (else a monotonic clock)
    torque_probe: Callable[[Backend], bool]  # torque on? read outside the Backend interface


def _p_only_dead_band(servo: str, supply_voltage: float) -> float:
    """Where a P-only position loop may stop [rad]: Coulomb friction / stiffness, plus one tick.

    The factory firmware has no integral term, so a servo stops wherever the P term's torque
    k·e no longer beats the gearbox's Coulomb friction F: |e| <= F / k. The goal and the reading
    are whole ticks, which adds up to one tick (half each) to the error seen through read().
    """
    model = servo_model(servo)
    return model.coulomb_friction_nm / model.stiffness(supply_voltage) + TICK


@contextlib.contextmanager
def _mujoco(initial: tuple[float, float, float]) -> Iterator[Backend]:
    yield MujocoBackend(period=0.01, initial_position=initial)


def _mujoco_torque(b: Backend) -> bool:
    assert isinstance(b, MujocoBackend)
    return b.torque_enabled


@contextlib.contextmanager
def _dxl_over_emulator(initial: tuple[float, float, float]) -> Iterator[Backend]:
    """The real Dynamixel backend, through the real SDK over a pty, to emulated XL430s whose
    motion follows their profile (the default plant) on the real clock."""
    from controller.config import load_config
    from controller.dynamixel.backend import DynamixelBackend
    from sim.emulator import Emulator, ServoSpec

    ticks = [round(2048 + a * 4096 / (2 * math.pi)) for a in initial]
    with Emulator([ServoSpec(i + 1, position=t) for i, t in enumerate(ticks)]) as emu:
        backend = DynamixelBackend(load_config(), period=0.01, port=emu.port)
        backend._contract_emulator = emu  # type: ignore[attr-defined]  # for the torque probe
        yield backend


def _dxl_torque(b: Backend) -> bool:
    emu = b._contract_emulator  # type: ignore[attr-defined]
    return all(emu.value(i, "Torque_Enable") == 1 for i in (1, 2, 3))


BACKEND_CASES: list[BackendCase] = [
    BackendCase("mujoco", _mujoco, _p_only_dead_band("XL430-W250", 12.0), True, _mujoco_torque),
    # The emulated servo follows its profile exactly: it stops on the goal tick.
    BackendCase("dynamixel-emulator", _dxl_over_emulator, TICK, False, _dxl_torque),
]


@pytest.fixture(params=BACKEND_CASES, ids=[c.name for c in BACKEND_CASES])
def case(request: pytest.FixtureRequest) -> BackendCase:
    return request.param


@pytest.fixture
def backend(case: BackendCase) -> Iterator[Backend]:
    """The case's backend, opened at START, not yet entered."""
    with case.open(START) as b:
        yield b


def _position(b: Backend) -> np.ndarray:
    return np.asarray(b.read().position, dtype=np.float64)


def _on_tick_grid(x: np.ndarray) -> bool:
    return bool(np.all(np.abs(x / TICK - np.round(x / TICK)) < 1e-9))


#: The largest goal step a contract test writes per tick [rad] (1.15°: 115°/s at 100 Hz), as a
#: planned motion would: the Dynamixel backend refuses a goal farther from the present position
#: than a planned one can be.
STEP = 0.02


def _approach(b: Backend, goal: np.ndarray, ticks: int) -> None:
    """Write goals toward ``goal`` at most STEP apart, one a tick, for ``ticks`` ticks (the
    last ones hold ``goal``)."""
    cmd = _position(b)
    for _ in range(ticks):
        cmd = cmd + np.clip(goal - cmd, -STEP, STEP)
        b.write_goal(tuple(cmd))  # type: ignore[arg-type]
        b.tick()


def _torque_on(b: Backend) -> bool:
    """Whether the servos hold, judged from behaviour: a goal 0.3 rad away is approached."""
    before = _position(b)
    _approach(b, before + 0.3, 20)
    return bool(np.any(np.abs(_position(b) - before) > 10 * TICK))


# --------------------------------------------------------------------------------------------


def test_backend_is_a_backend(backend: Backend) -> None:
    assert isinstance(backend, Backend)
    assert isinstance(backend.name, str) and backend.name
    assert isinstance(backend.period, float) and 0 < backend.period <= 1.0


def test_backend_entering_leaves_torque_off_and_the_joints_in_place(backend: Backend) -> None:
    with backend as b:
        assert b is backend
        start = _position(b)
        # Where it was opened, within the half tick of the reading.
        assert np.abs(start - START).max() <= TICK / 2 + 1e-12
        # Torque off: a goal far away is not followed (only gravity and friction act; the
        # balanced rings do not drift either).
        b.write_goal(tuple(start + 0.3))  # type: ignore[arg-type]
        for _ in range(20):
            b.tick()
        assert np.abs(_position(b) - start).max() <= TICK


def test_backend_read_gives_three_finite_quantised_positions(backend: Backend) -> None:
    with backend as b:
        b.enable_torque()
        cmd = _position(b)
        for _ in range(30):
            cmd = cmd + np.clip(np.array([0.6, 0.1, 0.5]) - cmd, -STEP, STEP)
            b.write_goal(tuple(cmd))  # type: ignore[arg-type]
            b.tick()
            s = b.read()
            assert isinstance(s, JointState)
            pos = np.asarray(s.position)
            assert pos.shape == (3,) and np.isfinite(pos).all()
            assert all(isinstance(v, float) for v in s.position)
            assert _on_tick_grid(pos), f"positions {pos.tolist()} not whole ticks"
            assert math.isfinite(s.t)


def test_backend_enable_torque_does_not_move_the_joints(backend: Backend) -> None:
    with backend as b:
        before = _position(b)
        b.enable_torque()
        for _ in range(10):
            b.tick()
            assert np.abs(_position(b) - before).max() <= TICK + 1e-12


def test_backend_enable_torque_ignores_a_goal_written_while_limp(backend: Backend) -> None:
    """The goal is set to the present position first: a stale goal must not make a jump."""
    with backend as b:
        before = _position(b)
        b.write_goal(tuple(before + 0.5))  # type: ignore[arg-type]
        b.tick()
        b.enable_torque()
        for _ in range(20):
            b.tick()
            assert np.abs(_position(b) - before).max() <= TICK + 1e-12


def test_backend_reentering_leaves_the_joints_where_they_are(backend: Backend) -> None:
    """Protocol: ``__enter__`` leaves "the joints where they are" (a reconnect moves nothing)."""
    with backend as b:
        b.enable_torque()
        _approach(b, np.array([0.9, 0.2, -0.3]), 100)
        left_at = _position(b)
    assert np.abs(left_at - (0.9, 0.2, -0.3)).max() < 0.01  # it did move away from START
    with backend as b:
        again = _position(b)
    assert np.abs(again - left_at).max() <= TICK, (
        f"re-entering moved the joints from {left_at.round(4).tolist()} to "
        f"{again.round(4).tolist()} rad"
    )


def test_backend_write_goal_reaches_the_goal_within_the_dead_band(
    backend: Backend, case: BackendCase
) -> None:
    goal = np.array([0.8, -0.1, 0.6])
    with backend as b:
        start = _position(b)
        b.enable_torque()
        _approach(b, goal, 5)
        early = _position(b)
        # Every joint moves toward its goal from the first ticks on ...
        assert np.all(np.abs(goal - early) < np.abs(goal - start) - 2 * TICK)
        # ... and comes to rest within the friction dead band (2 s after the ramp's ~0.5 s).
        _approach(b, goal, round(2.5 / b.period))
        error = np.abs(_position(b) - goal)
        assert error.max() <= case.dead_band, (
            f"rest error {np.degrees(error).round(3).tolist()}° > dead band "
            f"{math.degrees(case.dead_band):.3f}°"
        )


def test_backend_tick_advances_time(backend: Backend, case: BackendCase) -> None:
    with backend as b:
        t0 = b.read().t
        times = [b.tick() for _ in range(50)]
        reads = [b.read().t for _ in range(2)]
    assert all(isinstance(t, float) for t in times)
    assert np.all(np.diff([t0, *times]) > 0)
    assert reads[0] == reads[1] == times[-1]  # read() does not advance time; it reports it
    if case.simulated_time:
        assert t0 == 0.0
        np.testing.assert_allclose(np.diff([t0, *times]), b.period, rtol=0, atol=1e-12)
        assert math.isclose(times[-1], 50 * b.period, rel_tol=0, abs_tol=1e-9)


def test_backend_late_ticks_is_a_count(backend: Backend, case: BackendCase) -> None:
    with backend as b:
        for _ in range(5):
            b.tick()
        late = b.late_ticks
        assert isinstance(late, int) and not isinstance(late, bool) and late >= 0
        if case.simulated_time:
            assert late == 0


def test_backend_exit_disables_torque(backend: Backend, case: BackendCase) -> None:
    with backend as b:
        assert not case.torque_probe(b)
        b.enable_torque()
        assert case.torque_probe(b)
        assert _torque_on(b)
    assert not case.torque_probe(backend)


def test_backend_exit_disables_torque_on_an_exception(backend: Backend, case: BackendCase) -> None:
    with pytest.raises(RuntimeError, match="boom"), backend as b:
        b.enable_torque()
        assert case.torque_probe(b)
        raise RuntimeError("boom")
    assert not case.torque_probe(backend)


def test_backend_exit_disables_torque_on_keyboard_interrupt(
    backend: Backend, case: BackendCase
) -> None:
    with pytest.raises(KeyboardInterrupt), backend as b:
        b.enable_torque()
        raise KeyboardInterrupt
    assert not case.torque_probe(backend)


@pytest.mark.parametrize(
    ("position", "velocity", "match"),
    [
        ((0.1, math.nan, 0.0), None, r"finite"),
        ((0.1, math.inf, 0.0), None, r"finite"),
        ((0.1, 0.2), None, r"3 joint values"),
        ((0.1, 0.2, 0.3, 0.4), None, r"3 joint values"),
        ((0.1, 0.2, 0.3), (0.0, math.nan, 0.0), r"velocity.*finite"),
        ((0.1, 0.2, 0.3), (0.0, 0.0), r"velocity.*3 joint values"),
    ],
    ids=["nan", "inf", "two", "four", "nan-velocity", "short-velocity"],
)
def test_backend_write_goal_rejects_bad_input_and_keeps_the_goal(
    backend: Backend, position: tuple, velocity: tuple | None, match: str
) -> None:
    with backend as b:
        b.enable_torque()
        held = _position(b)
        with pytest.raises((ValueError, ConfigError), match=match) as info:
            b.write_goal(position, velocity)  # type: ignore[arg-type]
        assert str(info.value)
        # The goal is unchanged: the joints keep holding where they were.
        for _ in range(30):
            b.tick()
        assert np.abs(_position(b) - held).max() <= TICK + 1e-12
        if isinstance(b, MujocoBackend):
            np.testing.assert_allclose(b.goal, np.round(np.asarray(START) / TICK) * TICK)
