"""The gimbal config (``controller.config``): the shipped default, and one message per bad input.

Oracles: the values written in config/gimbal.toml converted by hand (degrees -> radians), the XL430
datasheet's no-load speed (57 rpm = 342°/s), and for every error a ``pytest.raises(ConfigError,
match=...)`` naming the file and the key. Test configs are written to ``tmp_path``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from controller.config import DEFAULT_CONFIG, ON_EXIT, load_config
from controller.errors import ConfigError, GimbalError
from controller.gimbal import Gimbal
from controller.timing import MotionLimits

# A complete, valid config, every key written out; each error test changes one thing.
VALID = """\
[gimbal]
name = "test gimbal"

[control]
rate_hz = 200
on_exit = "hold"

[limits]
max_angular_velocity_deg_s = 60
max_angular_acceleration_deg_s2 = 240

[[joint]]
name = "yaw"
axis = [0, 0, 1]
range_deg = [-270, 270]
servo = "XL430-W250"
id = 11
offset_deg = 5
sign = -1
max_velocity_deg_s = 100
max_acceleration_deg_s2 = 500

[[joint]]
name = "pitch"
axis = [0, 1, 0]
range_deg = [-100, 100]
servo = "XM430-W350"
id = 12
offset_deg = 0
sign = 1
max_velocity_deg_s = 90
max_acceleration_deg_s2 = 400

[[joint]]
name = "roll"
axis = [1, 0, 0]
range_deg = [-400, 400]
servo = "XL430-W250"
id = 13
offset_deg = -2.5
sign = 1
max_velocity_deg_s = 110
max_acceleration_deg_s2 = 450

[dynamixel]
port = "/dev/ttyACM0"
baudrate = 57600

[sim]
supply_voltage = 11.1
coulomb_friction = false
"""


def write(tmp_path: Path, text: str, name: str = "gimbal.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def edited(old: str, new: str, count: int = 1) -> str:
    """VALID with the first ``count`` occurrences of ``old`` replaced (which must be there)."""
    assert VALID.count(old) >= count, old
    return VALID.replace(old, new, count)


def bad(tmp_path: Path, text: str, pattern: str) -> ConfigError:
    """Load ``text`` from a file and expect a ConfigError matching ``pattern`` after the file
    name; returns the error."""
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: "), msg
    assert re.search(pattern, msg), f"{pattern!r} not in {msg!r}"
    assert "\n" not in msg
    return info.value


# --------------------------------------------------------------------------------------------
# The shipped default
# --------------------------------------------------------------------------------------------


def test_default_config_is_the_shipped_file() -> None:
    assert DEFAULT_CONFIG.name == "gimbal.toml"
    assert DEFAULT_CONFIG.is_file()
    assert load_config().source == str(DEFAULT_CONFIG)


def test_default_config_gives_the_documented_gimbal() -> None:
    cfg = load_config()
    g = cfg.gimbal()
    assert isinstance(g, Gimbal)
    np.testing.assert_array_equal(g.axes, [[0, 0, 1], [0, 1, 0], [1, 0, 0]])  # z, y, x
    assert not g.symmetric
    # range_deg [-540, 540], [-120, 120], [-760, 760] in radians.
    expected = [
        (-3 * math.pi, 3 * math.pi),
        (-2 * math.pi / 3, 2 * math.pi / 3),
        (-760 * math.pi / 180, 760 * math.pi / 180),
    ]
    np.testing.assert_allclose(g.limits, expected, rtol=1e-15)
    assert [j.name for j in cfg.joints] == ["outer", "middle", "inner"]
    assert [j.id for j in cfg.joints] == [1, 2, 3]
    assert cfg.servo_models == ("XL430-W250",) * 3
    assert all(j.sign == 1 and j.offset == 0.0 for j in cfg.joints)
    # The ZYX gimbal: FK is intrinsic yaw-pitch-roll (checked against the hand formula for a
    # pure pitch: (cos θ/2, 0, sin θ/2, 0)).
    np.testing.assert_allclose(g.forward([0.0, 0.4, 0.0]), [math.cos(0.2), 0, math.sin(0.2), 0])


def test_default_config_gives_the_documented_limits() -> None:
    cfg = load_config()
    lim = cfg.motion_limits()
    assert isinstance(lim, MotionLimits)
    assert lim.max_angular_velocity == pytest.approx(math.pi / 2)  # 90°/s
    assert lim.max_angular_acceleration == pytest.approx(2 * math.pi)  # 360°/s²
    np.testing.assert_allclose(lim.joint_velocity, 2 * math.pi / 3)  # 120°/s
    np.testing.assert_allclose(lim.joint_acceleration, 600 * math.pi / 180)  # 600°/s²
    assert lim.joint_names == ("outer (servo 1)", "middle (servo 2)", "inner (servo 3)")
    # Well below the XL430's no-load speed, 57 rpm = 342°/s.
    assert all(v < math.radians(342) for v in lim.joint_velocity)


def test_default_config_control_bus_and_sim() -> None:
    cfg = load_config()
    assert cfg.rate_hz == 100
    assert cfg.on_exit == "release"
    assert cfg.dynamixel.port == "/dev/ttyUSB0"
    assert cfg.dynamixel.baudrate == 1_000_000
    assert cfg.sim.supply_voltage == 12.0
    assert cfg.sim.coulomb_friction is True


def test_config_is_frozen() -> None:
    cfg = load_config()
    with pytest.raises(AttributeError):
        cfg.rate_hz = 5  # type: ignore[misc]
    with pytest.raises(AttributeError):
        cfg.joints[0].id = 9  # type: ignore[misc]


# --------------------------------------------------------------------------------------------
# A full custom config, every value converted
# --------------------------------------------------------------------------------------------


def test_every_value_is_read_and_converted(tmp_path: Path) -> None:
    path = write(tmp_path, VALID)
    cfg = load_config(path)
    assert cfg.source == str(path)
    assert cfg.name == "test gimbal"
    assert (cfg.rate_hz, cfg.on_exit) == (200, "hold")
    assert cfg.max_angular_velocity == pytest.approx(math.radians(60))
    assert cfg.max_angular_acceleration == pytest.approx(math.radians(240))
    yaw, pitch, roll = cfg.joints
    assert (yaw.name, yaw.id, yaw.servo, yaw.sign) == ("yaw", 11, "XL430-W250", -1)
    assert yaw.axis == (0.0, 0.0, 1.0)
    assert yaw.range == pytest.approx((-1.5 * math.pi, 1.5 * math.pi))
    assert yaw.offset == pytest.approx(math.radians(5))
    assert roll.offset == pytest.approx(math.radians(-2.5))
    assert pitch.servo == "XM430-W350"
    assert [j.max_velocity for j in cfg.joints] == pytest.approx(np.radians([100, 90, 110]))
    assert [j.max_acceleration for j in cfg.joints] == pytest.approx(np.radians([500, 400, 450]))
    assert (cfg.dynamixel.port, cfg.dynamixel.baudrate) == ("/dev/ttyACM0", 57600)
    assert (cfg.sim.supply_voltage, cfg.sim.coulomb_friction) == (11.1, False)
    assert cfg.motion_limits().joint_names == (
        "yaw (servo 11)",
        "pitch (servo 12)",
        "roll (servo 13)",
    )


def test_optional_sections_take_their_defaults(tmp_path: Path) -> None:
    text = "\n".join(
        f'[[joint]]\naxis = {axis}\nservo = "XL430-W250"\nid = {i}\n'
        for i, axis in ((1, "[0, 0, 1]"), (2, "[0, 1, 0]"), (3, "[1, 0, 0]"))
    )
    cfg = load_config(write(tmp_path, text))
    assert (cfg.rate_hz, cfg.on_exit) == (100, "release")
    assert cfg.max_angular_velocity == pytest.approx(math.radians(120))
    assert cfg.max_angular_acceleration == pytest.approx(math.radians(360))
    j = cfg.joints[0]
    assert j.range == pytest.approx((-math.pi, math.pi))
    assert (j.sign, j.offset, j.name) == (1, 0.0, "outer")
    # Default joint speed: half the servo's no-load speed (57 rpm).
    assert j.max_velocity == pytest.approx(0.5 * 57 * 2 * math.pi / 60)
    assert j.max_acceleration == pytest.approx(math.radians(720))
    assert (cfg.dynamixel.port, cfg.dynamixel.baudrate) == ("/dev/ttyUSB0", 1_000_000)


@pytest.mark.parametrize(
    ("axes", "symmetric"),
    [
        (("[0, 0, 1]", "[1, 0, 0]", "[0, 0, 1]"), True),  # z-x-z, proper Euler
        (("[1, 0, 0]", "[0, 0, 1]", "[0, 1, 0]"), False),  # x-z-y
    ],
)
def test_other_perpendicular_axes_are_accepted(tmp_path: Path, axes, symmetric) -> None:
    text = VALID
    for old, new in zip(("[0, 0, 1]", "[0, 1, 0]", "[1, 0, 0]"), axes, strict=True):
        text = text.replace(f"axis = {old}", f"axis = @{new}", 1)
    cfg = load_config(write(tmp_path, text.replace("@", "")))
    assert cfg.gimbal().symmetric is symmetric


# --------------------------------------------------------------------------------------------
# Errors: each names the file and the key
# --------------------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope" / "gimbal.toml"
    with pytest.raises(ConfigError, match=re.escape(f"{path}: expected a readable gimbal config")):
        load_config(path)


def test_toml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    text = edited("[dynamixel]", "[dynamixel")
    line = text.splitlines().index("[dynamixel") + 1
    bad(tmp_path, text, rf"expected valid TOML, got a syntax error: .*line {line}")


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "gimbal.toml"
    path.write_bytes(VALID.encode() + b"\n# \xff\n")
    with pytest.raises(ConfigError, match=r"expected UTF-8 text, got byte 0xff"):
        load_config(path)


def test_config_errors_are_gimbal_errors() -> None:
    assert issubclass(ConfigError, GimbalError)


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        (
            "[gimbal]",
            "[gimbl]",
            r"unknown key 'gimbl' \(did you mean 'gimbal'\?\); expected one of: gimbal, control, "
            r"limits, joint, dynamixel, sim",
        ),
        (
            'name = "test gimbal"',
            'name = "x"\ncolour = "red"',
            r"\[gimbal\]: unknown key 'colour'; expected one of: name",
        ),
        (
            "rate_hz = 200",
            "rate = 200",
            r"\[control\]: unknown key 'rate' \(did you mean 'rate_hz'\?\); "
            "expected one of: rate_hz, on_exit",
        ),
        (
            "max_angular_velocity_deg_s = 60",
            "max_velocity_deg_s = 60",
            r"\[limits\]: unknown key 'max_velocity_deg_s'.*expected one of: "
            "max_angular_velocity_deg_s, max_angular_acceleration_deg_s2",
        ),
        (
            'name = "pitch"',
            'name = "pitch"\ngear = 2',
            r"\[\[joint\]\] 2: unknown key 'gear'; expected one of: name, axis, range_deg, servo, "
            "id, offset_deg, sign, max_velocity_deg_s, max_acceleration_deg_s2",
        ),
        (
            "baudrate = 57600",
            "baudrate = 57600\nparity = 1",
            r"\[dynamixel\]: unknown key 'parity'.*; expected one of: port, baudrate",
        ),
        (
            "coulomb_friction = false",
            "friction = false",
            r"\[sim\]: unknown key 'friction'.*expected one of: supply_voltage, coulomb_friction",
        ),
    ],
)
def test_unknown_keys_list_the_valid_ones(tmp_path: Path, old: str, new: str, pattern: str):
    bad(tmp_path, edited(old, new), pattern)


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        # bool is not a number
        (
            "rate_hz = 200",
            "rate_hz = true",
            r"\[control\]: key 'rate_hz': .* got true \(a boolean\)",
        ),
        (
            "max_angular_velocity_deg_s = 60",
            "max_angular_velocity_deg_s = true",
            r"\[limits\]: key 'max_angular_velocity_deg_s': expected a speed, 0.1 to 10000 "
            r".*got true",
        ),
        (
            "max_angular_acceleration_deg_s2 = 240",
            "max_angular_acceleration_deg_s2 = false",
            r"key 'max_angular_acceleration_deg_s2': .*got false \(a boolean\)",
        ),
        ("offset_deg = 5", "offset_deg = true", r"\[\[joint\]\] 1: key 'offset_deg': .*got true"),
        (
            "range_deg = [-270, 270]",
            "range_deg = [-270, true]",
            r"\[\[joint\]\] 1: key 'range_deg': .*element 2 is a boolean",
        ),
        ("axis = [0, 0, 1]", "axis = [0, 0, true]", r"\[\[joint\]\] 1: key 'axis': .*element 3"),
        ("id = 11", "id = true", r"\[\[joint\]\] 1: key 'id': expected a servo id.*got true"),
        (
            "sign = -1",
            "sign = true",
            r"\[\[joint\]\] 1: key 'sign': expected 1 or -1 \(an integer\), got true",
        ),
        (
            "max_velocity_deg_s = 100",
            "max_velocity_deg_s = true",
            r"\[\[joint\]\] 1: key 'max_velocity_deg_s': .*got true",
        ),
        (
            "max_acceleration_deg_s2 = 500",
            "max_acceleration_deg_s2 = true",
            r"\[\[joint\]\] 1: key 'max_acceleration_deg_s2': .*got true",
        ),
        ("baudrate = 57600", "baudrate = true", r"\[dynamixel\]: key 'baudrate': .*got true"),
        (
            "supply_voltage = 11.1",
            "supply_voltage = true",
            r"\[sim\]: key 'supply_voltage': .*true",
        ),
        # other wrong types
        ("rate_hz = 200", 'rate_hz = "200"', r"key 'rate_hz': .*got \"200\" \(a string\)"),
        (
            'on_exit = "hold"',
            "on_exit = 1",
            r"\[control\]: key 'on_exit': expected a string, got 1",
        ),
        ('servo = "XL430-W250"', "servo = 430", r"\[\[joint\]\] 1: key 'servo': expected a string"),
        ('name = "yaw"', "name = 7", r"\[\[joint\]\] 1: key 'name': expected a string, got 7"),
        ('name = "test gimbal"', "name = 3", r"\[gimbal\]: key 'name': expected a string, got 3"),
        ("axis = [0, 0, 1]", "axis = [0, 1]", r"\[\[joint\]\] 1: key 'axis': .*\(2 elements\)"),
        (
            "range_deg = [-270, 270]",
            "range_deg = 270",
            r"key 'range_deg': .*got 270 \(an integer\)",
        ),
        ("id = 11", "id = 11.0", r"\[\[joint\]\] 1: key 'id': .*got 11\.0 \(a float\)"),
        (
            "id = 11",
            "id = 253",
            r"\[\[joint\]\] 1: key 'id': expected a servo id, an integer 0 to 252",
        ),
        (
            "coulomb_friction = false",
            "coulomb_friction = 0",
            r"\[sim\]: key 'coulomb_friction': expected true or false, got 0",
        ),
        (
            'port = "/dev/ttyACM0"',
            "port = 5",
            r"\[dynamixel\]: key 'port': expected a string, got 5",
        ),
        ("supply_voltage = 11.1", "supply_voltage = nan", r"key 'supply_voltage': .*got nan"),
    ],
)
def test_wrong_types(tmp_path: Path, old: str, new: str, pattern: str) -> None:
    bad(tmp_path, edited(old, new), pattern)


@pytest.mark.parametrize("section", ["gimbal", "control", "limits", "dynamixel", "sim"])
def test_sections_must_be_tables(tmp_path: Path, section: str) -> None:
    start = VALID.index(f"[{section}]")
    end = VALID.find("\n[", start + 1)
    rest = VALID[end + 1 :] if end >= 0 else ""
    text = f"{section} = 3\n" + VALID[:start] + rest
    bad(tmp_path, text, rf"key '{section}': expected a table, got 3 \(an integer\)")


def test_two_joints_with_the_same_id(tmp_path: Path) -> None:
    bad(
        tmp_path,
        edited("id = 12", "id = 11"),
        r"\[\[joint\]\]: expected three different servo ids, got \[11, 11, 13\]",
    )


def test_unknown_servo_model_lists_the_valid_ones(tmp_path: Path) -> None:
    bad(
        tmp_path,
        edited('servo = "XM430-W350"', 'servo = "XM430"'),
        r"\[\[joint\]\] 2: key 'servo': expected one of XC330-M288, XL330-M288, XL430-W250, "
        r"XM430-W350, XM540-W270, got \"XM430\"",
    )


@pytest.mark.parametrize("rng", ["[100, 100]", "[100, -100]", "[0, -1e-3]"])
def test_range_min_must_be_below_max(tmp_path: Path, rng: str) -> None:
    bad(
        tmp_path,
        edited("range_deg = [-100, 100]", f"range_deg = {rng}"),
        r"\[\[joint\]\] 2: key 'range_deg': expected \[min, max\] with min < max",
    )


@pytest.mark.parametrize("sign", ["0", "2", "-2", '"+1"'])
def test_sign_must_be_plus_or_minus_one(tmp_path: Path, sign: str) -> None:
    bad(
        tmp_path,
        edited("sign = -1", f"sign = {sign}"),
        r"\[\[joint\]\] 1: key 'sign': expected 1 or -1 \(an integer\), got",
    )


@pytest.mark.parametrize(("servo", "no_load_deg_s"), [("XL430-W250", 342), ("XM430-W350", 276)])
def test_max_velocity_must_stay_below_the_servos_no_load_speed(tmp_path, servo, no_load_deg_s):
    # Datasheet no-load speeds: XL430-W250 57 rpm, XM430-W350 46 rpm (× 6 = °/s).
    text = edited('servo = "XM430-W350"', f'servo = "{servo}"')
    text = text.replace("max_velocity_deg_s = 90", f"max_velocity_deg_s = {no_load_deg_s}")
    bad(
        tmp_path,
        text,
        rf"\[\[joint\]\] 2: key 'max_velocity_deg_s': expected less than the {servo}'s no-load "
        rf"speed {no_load_deg_s}°/s, got {no_load_deg_s}",
    )
    # Just below is fine.
    ok = text.replace(
        f"max_velocity_deg_s = {no_load_deg_s}", f"max_velocity_deg_s = {no_load_deg_s - 0.5}"
    )
    cfg = load_config(write(tmp_path, ok, "ok.toml"))
    assert cfg.joints[1].max_velocity == pytest.approx(math.radians(no_load_deg_s - 0.5))


@pytest.mark.parametrize("key", ["max_velocity_deg_s = 90", "max_acceleration_deg_s2 = 400"])
@pytest.mark.parametrize("value", ["0", "-5"])
def test_joint_rates_must_be_positive(tmp_path: Path, key: str, value: str) -> None:
    name = key.split(" = ")[0]
    bad(tmp_path, edited(key, f"{name} = {value}"), rf"\[\[joint\]\] 2: key '{name}': expected")


@pytest.mark.parametrize(
    "key", ["max_angular_velocity_deg_s = 60", "max_angular_acceleration_deg_s2 = 240"]
)
def test_payload_limits_must_be_positive(tmp_path: Path, key: str) -> None:
    name = key.split(" = ")[0]
    bad(
        tmp_path,
        edited(key, f"{name} = 0"),
        rf"\[limits\]: key '{name}': expected .*, 0.1 to .*got 0 \(an integer\)",
    )


@pytest.mark.parametrize("rate", ["0", "0.5", "-1", "1001", "1e6", "nan", "inf"])
def test_rate_hz_must_be_1_to_1000(tmp_path: Path, rate: str) -> None:
    bad(
        tmp_path,
        edited("rate_hz = 200", f"rate_hz = {rate}"),
        r"\[control\]: key 'rate_hz': expected a rate in Hz, 1 to 1000",
    )


@pytest.mark.parametrize("rate", ["1", "1000", "333.3"])
def test_rate_hz_edges_are_accepted(tmp_path: Path, rate: str) -> None:
    cfg = load_config(write(tmp_path, edited("rate_hz = 200", f"rate_hz = {rate}")))
    assert cfg.rate_hz == float(rate)


@pytest.mark.parametrize("value", ['"stay"', '"Release"', '""'])
def test_bad_on_exit(tmp_path: Path, value: str) -> None:
    assert ON_EXIT == ("release", "hold")
    bad(
        tmp_path,
        edited('on_exit = "hold"', f"on_exit = {value}"),
        r"\[control\]: key 'on_exit': expected \"release\" or \"hold\", got",
    )


@pytest.mark.parametrize("baud", ["0", "1000001", "250000", "-57600", "4500000"])
def test_bad_baudrate_lists_the_valid_ones(tmp_path: Path, baud: str) -> None:
    bad(
        tmp_path,
        edited("baudrate = 57600", f"baudrate = {baud}"),
        r"\[dynamixel\]: key 'baudrate': expected one of 9600, 57600, 115200, 1000000, 2000000, "
        rf"3000000, 4000000, got {baud}",
    )


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        (
            "axis = [0, 1, 0]",
            "axis = [0, 0.5, 0.8660254037844386]",
            r"axis 1 and axis 2 must be perpendicular, got an angle of 30°",
        ),
        (
            "axis = [1, 0, 0]",
            "axis = [0, 0.7071067811865476, 0.7071067811865476]",
            r"axis 2 and axis 3 must be perpendicular, got an angle of 45°",
        ),
        (
            "axis = [1, 0, 0]",
            "axis = [0.7071067811865476, 0, 0.7071067811865476]",
            r"axis 1 and axis 3 must be parallel or perpendicular, got an angle of 45°",
        ),
    ],
)
def test_bad_axes(tmp_path: Path, old: str, new: str, pattern: str) -> None:
    bad(
        tmp_path,
        edited(old, new),
        r"\[\[joint\]\] key 'axis': expected consecutive joint axes "
        r"perpendicular .*" + pattern,
    )


def test_zero_axis(tmp_path: Path) -> None:
    bad(
        tmp_path,
        edited("axis = [0, 0, 1]", "axis = [0, 0, 0]"),
        r"\[\[joint\]\] 1: key 'axis': expected a non-zero 3-vector, got \[0, 0, 0\]",
    )


def test_axes_are_scaled_to_unit_length(tmp_path: Path) -> None:
    path = tmp_path / "g.toml"
    path.write_text(edited("axis = [0, 0, 1]", "axis = [0, 0, 2.5]"))
    assert load_config(path).joints[0].axis == (0.0, 0.0, 1.0)


@pytest.mark.parametrize("key", ["axis", "servo", "id"])
def test_required_joint_keys(tmp_path: Path, key: str) -> None:
    # Drop the key from joint 1 only.
    lines = VALID.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith(f"{key} = "))
    text = "\n".join(lines[:first] + lines[first + 1 :]) + "\n"
    bad(tmp_path, text, rf"\[\[joint\]\] 1: key '{key}': required, missing")


@pytest.mark.parametrize("count", [0, 2, 4])
def test_exactly_three_joints(tmp_path: Path, count: int) -> None:
    head, *joints = VALID.split("[[joint]]")
    last = joints[-1].split("[dynamixel]")
    bodies = [*joints[:-1], last[0]]
    body = "".join(
        "[[joint]]" + bodies[i % 3].replace(f"id = 1{i % 3 + 1}", f"id = {20 + i}")
        for i in range(count)
    )
    text = head + body + "[dynamixel]" + last[1]
    bad(
        tmp_path,
        text,
        rf"key 'joint': expected three \[\[joint\]\] tables \(outer, middle, inner\), got "
        rf"{count if count else 'none'}",
    )


def test_port_error_names_the_file_even_when_its_path_contains_sim(tmp_path: Path) -> None:
    # Regression (fixed in 48d9fcb): where.replace("sim", "dynamixel") rewrote the path too.
    folder = tmp_path / "simulation"
    folder.mkdir()
    path = write(folder, edited('port = "/dev/ttyACM0"', "port = 5"))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: [dynamixel]: key 'port'"), str(info.value)
