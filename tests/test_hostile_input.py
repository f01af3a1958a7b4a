"""Hostile tours and configs: each loads, or is refused with the project's own one-line error
naming the file and the key. Never another exception, never a traceback.

The fuzz tests mutate the shipped tours and config (a value replaced by one of another type,
size or sign, NaN/inf, deep nesting, control characters and unicode, a key deleted or an
unknown one added) and write them back as TOML; the cases after them are the ones a fuzzing
session found, one test each.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.config import DEFAULT_CONFIG, load_config
from controller.dynamixel.backend import ServoJoint
from controller.errors import ConfigError, GimbalError
from controller.planner import plan
from controller.tour import load_tour, loads_tour
from tests.toml_writer import dumps

ROOT = Path(__file__).resolve().parent.parent
TOURS = sorted((ROOT / "config" / "tours").glob("*.toml"))
CONFIG = tomllib.loads(DEFAULT_CONFIG.read_text())
TOUR_DATA = {p.name: tomllib.loads(p.read_text()) for p in TOURS}

#: Values a careless or hostile file holds where a number, string, list or table belongs.
HOSTILE = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    5e-324,
    1e-300,
    0,
    -1,
    0.0,
    10**400,
    -(10**400),
    True,
    "",
    "x\ny",
    "☃ \u2028 \x1b[31m",
    "x 1" + "0" * 400,
    [],
    {},
    [[]],
    [1e308, 1e308, 0],
    [1e-200, 0, 0],
    [1e300, 0, 0],
    [0, 0, 0, 0],
    [math.nan, 0, 0, 1],
    {"axis": [0, 0, 1], "deg": 1e308},
    {"seq": "ZY\nX", "deg": [0, 0, 0]},
]
_HOSTILE = st.sampled_from(HOSTILE)
_SCALARS = st.one_of(
    _HOSTILE,  # three times: each of these is a case seen to break a reader once
    _HOSTILE,
    _HOSTILE,
    st.floats(),
    st.integers(),
    st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=12),
    st.booleans(),
)
VALUES = st.one_of(
    _SCALARS,
    st.lists(_SCALARS, max_size=5),
    st.dictionaries(st.sampled_from(["axis", "deg", "seq", "x"]), _SCALARS, max_size=3),
)


def _paths(data: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every place in ``data`` a value sits (dict keys and list indices), outer ones first."""
    if len(prefix) > 20:  # a place nested by an earlier mutation: its outer one will do
        return []
    out = [prefix] if prefix else []
    if isinstance(data, dict):
        for k, v in data.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += _paths(v, (*prefix, i))
    return out


def _copy(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_copy(v) for v in data]
    return data


@st.composite
def mutated(draw: st.DrawFn, original: dict[str, Any]) -> dict[str, Any]:
    data = _copy(original)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        *outer, last = path
        parent: Any = data
        for step in outer:
            parent = parent[step]
        action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "nest"]))
        if action == "delete":
            del parent[last]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.sampled_from(["extra", "Name", "hold ", "ÿ", "a\nb"]))] = 1
        elif action == "nest":
            deep: Any = parent[last]
            for _ in range(draw(st.sampled_from([2, 50, 600, 1500]))):
                deep = [deep]
            parent[last] = deep
        else:
            parent[last] = draw(VALUES)
    return data


def _write(tmp: Path, name: str, data: dict[str, Any]) -> Path | None:
    """``data`` as a TOML file, or None where TOML cannot say it (an empty key path)."""
    try:
        text = dumps(data)
    except (TypeError, RecursionError):
        return None
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


def _assert_one_line_naming(error: Exception, path: Path) -> None:
    message = str(error)
    assert isinstance(error, ConfigError | GimbalError), f"{type(error).__name__}: {message}"
    assert "\n" not in message and "\r" not in message and "\u2028" not in message, message
    assert message.startswith(f"{path}:"), message
    located = ("key '", "keys '", "[[joint]]", ": waypoint ", "line ", "nest", "digits")
    assert any(word in message for word in located), message


CFG = load_config()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(TOUR_DATA)), st.data())
def test_a_mutated_tour_loads_or_says_where_it_is_wrong(tmp_path_factory, name, data):
    tour = data.draw(mutated(TOUR_DATA[name]))
    path = _write(tmp_path_factory.mktemp("tour"), name, tour)
    if path is None:
        return
    try:
        loaded = load_tour(path)
        plan(loaded, CFG.motion_limits(), CFG.gimbal())
    except Exception as error:
        _assert_one_line_naming(error, path)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_a_mutated_config_loads_or_says_where_it_is_wrong(tmp_path_factory, data):
    config = data.draw(mutated(CONFIG))
    path = _write(tmp_path_factory.mktemp("config"), "gimbal.toml", config)
    if path is None:
        return
    try:
        cfg = load_config(path)
        cfg.gimbal()
        cfg.motion_limits()
        for i, joint in enumerate(cfg.joints):  # the bus backend's goal range, ticks
            ServoJoint.from_config(i, joint)
    except ConfigError as error:
        if str(error).startswith("[[joint]]"):  # ServoJoint's own: no file to name
            return
        _assert_one_line_naming(error, path)
    except Exception as error:
        _assert_one_line_naming(error, path)


# --- the cases a fuzzing session found ------------------------------------------------------

W1 = "[[waypoint]]\n"


def _refused(tmp_path: Path, text: str, pattern: str, name: str = "x.toml") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        if name == "gimbal.toml":
            load_config(path)
        else:
            load_tour(path)
    message = str(info.value)
    assert message.startswith(f"{path}:"), message
    assert "\n" not in message
    assert pattern in message, message
    return message


def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path):
    _refused(tmp_path, "name = " + "[" * 600 + "]" * 600 + "\n", "nesting too deep")


def test_a_400_digit_integer_is_refused_not_an_overflow(tmp_path):
    _refused(
        tmp_path,
        W1 + "quat = [1, 0, 0, 0]\nhold = 1" + "0" * 400 + "\n",
        "key 'hold': expected a time in seconds, 0 to 86400 (a day), got an integer of about 401",
    )


def test_a_5000_digit_integer_is_refused_where_toml_reads_it(tmp_path):
    _refused(tmp_path, W1 + "hold = 1" + "0" * 5000 + "\n", "an integer of more than 4300 digits")


@pytest.mark.parametrize(
    "key, value",
    [("hold", "1e308"), ("duration", "1e308"), ("duration", "1e-300"), ("hold", "-0.0001")],
)
def test_times_beyond_a_day_or_below_a_millisecond_are_refused(tmp_path, key, value):
    _refused(tmp_path, W1 + f"quat = [1, 0, 0, 0]\n{key} = {value}\n", f"key '{key}': expected")


@pytest.mark.parametrize("limit", ["1e-9", "5e-324", "0.001", "1e9"])
def test_limits_outside_their_range_are_refused_not_planned(tmp_path, limit):
    _refused(
        tmp_path,
        f"[limits]\nmax_angular_velocity_deg_s = {limit}\n" + W1 + "quat = [1, 0, 0, 0]\n",
        "key 'limits.max_angular_velocity_deg_s': expected a number 0.1 to 10000 [°/s]",
    )


@pytest.mark.parametrize(
    "form",
    [
        "axis_angle = { axis = [1e308, 1e308, 0], deg = 90 }",
        "axis_angle = { axis = [1e-200, 0, 0], deg = 90 }",
    ],
)
def test_huge_and_tiny_axes_are_normalised_without_overflow(form):
    (wp,) = loads_tour(W1 + form + "\n").waypoints
    assert math.isclose(math.fsum(c * c for c in wp.q), 1.0, rel_tol=1e-12)
    assert math.isclose(wp.q[0], math.cos(math.radians(45)), rel_tol=1e-12)


@pytest.mark.parametrize(
    "form, key",
    [
        ("rotvec_deg = [1e300, 0, 0]", "rotvec_deg"),
        ('compose = ["x 1' + "0" * 400 + '"]', "compose"),
        ('euler = { seq = "ZYX", deg = [0, 1e10, 0] }', "euler.deg"),
        ("axis_angle = { axis = [0, 0, 1], deg = 1e308 }", "axis_angle.deg"),
    ],
)
def test_angles_beyond_ten_turns_are_refused_against_their_key(tmp_path, form, key):
    _refused(tmp_path, W1 + form + "\n", f"key '{key}'")


def test_control_characters_are_shown_escaped_on_one_line(tmp_path):
    message = _refused(
        tmp_path, W1 + 'euler = { seq = "ZY\\nX", deg = [0, 0, 0] }\n', "key 'euler.seq'"
    )
    assert '"ZY\\nX"' in message


def test_an_unknown_key_with_a_newline_is_named_on_one_line(tmp_path):
    _refused(tmp_path, W1 + 'quat = [1, 0, 0, 0]\n"a\\nb" = 1\n', "unknown key 'a\\nb'")


def test_too_many_waypoints_are_refused_up_front_with_the_limit(tmp_path):
    text = (W1 + "quat = [1, 0, 0, 0]\n") * 100_000
    _refused(tmp_path, text, "key 'waypoint': expected at most 1000 [[waypoint]] tables")


def _config(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    "old, new, pattern",
    [
        (
            "offset_deg = 0",
            "offset_deg = 1e308",
            "key 'offset_deg': expected an angle, -360 to 360",
        ),
        ("offset_deg = 0", "offset_deg = 1e20", "key 'offset_deg'"),
        ("range_deg = [-540, 540]", "range_deg = [-1e308, 1e308]", "key 'range_deg'"),
        ("range_deg = [-540, 540]", "range_deg = [-92200, 92200]", "key 'range_deg'"),
        (
            "range_deg = [-540, 540]",
            "range_deg = [-92100, 92100]",
            "keys 'range_deg', 'offset_deg'",
        ),
        ("supply_voltage = 12.0", "supply_voltage = 1e-300", "key 'supply_voltage'"),
        (
            "supply_voltage = 12.0",
            "supply_voltage = 30",
            "the XL430-W250 of joint 'outer' runs on, 6 to 14 [V]",
        ),
        (
            "max_tracking_error_deg = 10",
            "max_tracking_error_deg = 5e-324",
            "key 'max_tracking_error_deg'",
        ),
        ("max_angular_velocity_deg_s = 90", "max_angular_velocity_deg_s = 1e-9", "0.1 to 10000"),
    ],
)
def test_config_numbers_outside_their_physical_range_are_refused(tmp_path, old, new, pattern):
    text = DEFAULT_CONFIG.read_text()
    if "92100" in new:  # within the range alone; past it only with an offset
        text = text.replace("offset_deg = 0", "offset_deg = 300", 1)
    _refused(tmp_path, _config(text, old, new), pattern, name="gimbal.toml")


def test_the_default_supply_for_a_5_volt_servo_is_refused_with_the_fix(tmp_path):
    text = DEFAULT_CONFIG.read_text().replace('servo = "XL430-W250"', 'servo = "XL330-M288"')
    text = text.replace("supply_voltage = 12.0", "")
    _refused(tmp_path, text, "got 12 (the default; set it for this servo)", name="gimbal.toml")


@pytest.mark.parametrize("axis", ["[0, 0, 1e308]", "[0, 0, 1e-200]"])
def test_a_joint_axis_of_any_length_is_made_unit_without_overflow(tmp_path, axis):
    path = tmp_path / "gimbal.toml"
    path.write_text(_config(DEFAULT_CONFIG.read_text(), "axis = [0, 0, 1]", f"axis = {axis}"))
    assert load_config(path).joints[0].axis == (0.0, 0.0, 1.0)
