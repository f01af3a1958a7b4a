"""Test-suite configuration: deterministic hypothesis profiles.

``ci`` (the default) is derandomized, so every run of the suite sees the same examples and a
failure reproduces anywhere; ``dev`` explores fresh random examples, more of them::

    HYPOTHESIS_PROFILE=dev python -m pytest tests/test_quaternion_properties.py
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    print_blob=True,
)
settings.register_profile("dev", max_examples=2000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# --- tests that need a physical gimbal (tests/test_dynamixel.py): skipped unless --port ---------


def pytest_addoption(parser):
    parser.addoption("--port", default=None, help="serial port of a real gimbal (hardware tests)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--port"):
        return
    skip = pytest.mark.skip(reason="needs a real gimbal: pass --port /dev/ttyUSB0")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


# --- the Bus Watchdog in tests ----------------------------------------------------------------


@pytest.fixture(autouse=True)
def _patient_watchdog(request, monkeypatch):
    """Runs here share one interpreter with the emulator (and a pytest heap whose garbage
    collection can pause it), on a shared machine: a pause past the servos' 100 ms watchdog
    trips it, and the backend then rightly stops the run. Tests that are not about the
    watchdog arm it at 0.5 s; those that are (marked ``watchdog``) keep the product's default."""
    if request.node.get_closest_marker("watchdog") is None:
        import controller.dynamixel.backend as dxl

        monkeypatch.setattr(dxl, "DEFAULT_WATCHDOG_S", 0.5)


# --- the saved turn counts (controller.dynamixel.turns) ---------------------------------------


@pytest.fixture(autouse=True)
def _own_state_folder(tmp_path_factory, monkeypatch):
    """Each test keeps its multi-turn positions in a folder of its own: one test's gimbal must
    not look like another's, turned while unpowered."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("state")))
