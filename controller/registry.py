"""The registry of backends the ``gimbal`` command can drive, by name.

Usage::

    backend = open_backend("sim", cfg, period=0.01)      # not yet entered: use `with backend:`
    backend = open_backend("dynamixel", cfg, 0.01, port="/dev/ttyUSB0", baudrate=1_000_000)

A small registry instead of string dispatch spread through the code: each entry is a factory
from the validated config to a :class:`controller.backend.Backend`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from controller.backend import Backend
from controller.config import GimbalConfig
from controller.errors import ConfigError

__all__ = [
    "BACKENDS",
    "open_backend",
]


def _sim(cfg: GimbalConfig, period: float, **_: Any) -> Backend:
    from sim.model import PHYSICS_STEP, check_config
    from sim.mujoco_backend import MujocoBackend

    check_config(cfg)
    steps = round(period / PHYSICS_STEP)
    if steps < 1 or abs(steps * PHYSICS_STEP - period) > 1e-9:
        raise ConfigError(
            f"--rate (or [control] rate_hz in {cfg.source}): the sim steps its physics at "
            f"{1 / PHYSICS_STEP:g} Hz, so the control rate must divide it (e.g. 50, 100, 200, "
            f"250, 400, 500, 1000), got {1 / period:g} Hz"
        )
    return MujocoBackend(
        period=period,
        servo_models=cfg.servo_models,
        supply_voltage=cfg.sim.supply_voltage,
        coulomb_friction=cfg.sim.coulomb_friction,
        effort="effort" in cfg.read,
    )


def _dynamixel(
    cfg: GimbalConfig,
    period: float,
    port: str | None = None,
    baudrate: int | None = None,
    **options: Any,
) -> Backend:
    """The Dynamixel bus; ``port``/``baudrate`` override ``[dynamixel]`` (``--port``/``--baud``)."""
    from controller.dynamixel.backend import DynamixelBackend

    return DynamixelBackend(cfg, period, port=port, baudrate=baudrate, **options)


#: name -> factory(config, period, **options)
BACKENDS: dict[str, Callable[..., Backend]] = {"sim": _sim, "dynamixel": _dynamixel}


def open_backend(name: str, cfg: GimbalConfig, period: float, **options: Any) -> Backend:
    """Build backend ``name`` for ``cfg`` at control period ``period`` [s]."""
    try:
        factory = BACKENDS[name]
    except KeyError:
        raise ConfigError(
            f"--backend: expected one of {', '.join(sorted(BACKENDS))}, got {name!r}"
        ) from None
    return factory(cfg, period, **options)
