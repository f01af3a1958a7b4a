"""DYNAMIXEL X-series control tables (Protocol 2.0) as plain data, plus tiny unit helpers.

Usage::

    from controller.dynamixel.control_table import COMMON, MODELS, ticks_to_rad

    COMMON["Goal_Position"]                            # Register(address=116, size=4, ...)
    MODELS["XM430-W350"].registers["Present_Current"]  # a model's own items too
    ticks_to_rad(3072)                                 # pi/2 [rad]: 2048 ticks is joint angle 0

Sources (ROBOTIS e-Manual; addresses, sizes, access and initial values are copied from these
pages' "Control Table of EEPROM/RAM Area" tables and their "Specifications" tables):

- XL430-W250: https://emanual.robotis.com/docs/en/dxl/x/xl430-w250/
- XM430-W350: https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/
- XL330-M288: https://emanual.robotis.com/docs/en/dxl/x/xl330-m288/
- XC330-M288: https://emanual.robotis.com/docs/en/dxl/x/xc330-m288/
- XM540-W270: https://emanual.robotis.com/docs/en/dxl/x/xm540-w270/
- Bus Watchdog(98): https://emanual.robotis.com/docs/en/dxl/x/xl430-w250/#bus-watchdog
- Shutdown(63) / Hardware Error Status(70): https://emanual.robotis.com/docs/en/dxl/x/xl430-w250/#shutdown
- Profile Velocity(112) / Acceleration(108): https://emanual.robotis.com/docs/en/dxl/x/xl430-w250/#profile-velocity

Conventions: positions are servo ticks, 4096 per revolution; tick 2048 is joint angle 0 (the
horn's centre mark). Velocity registers count 0.229 rev/min, acceleration registers
214.577 rev/min² (velocity-based profile; in time-based profile both are milliseconds).

This module never imports ``dynamixel_sdk``: it is data shared by the SDK backend, the emulator
(``sim.emulator``) and the physics model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from types import MappingProxyType

__all__ = [
    "ACCELERATION_UNIT_RPM2",
    "BAUD_RATES",
    "CENTER_TICK",
    "COMMON",
    "EXTENDED_POSITION_LIMIT",
    "INDIRECT_ADDRESS_BASE",
    "INDIRECT_COUNT",
    "INDIRECT_DATA_BASE",
    "INDIRECT_TARGET_RANGE",
    "MODELS",
    "MODELS_BY_NUMBER",
    "POSITION_D_GAIN_DIVISOR",
    "POSITION_MAX_TICK",
    "POSITION_MIN_TICK",
    "POSITION_P_GAIN_DIVISOR",
    "PRESENT_EFFORT",
    "PWM_FULL_SCALE",
    "RETURN_DELAY_UNIT_S",
    "RW",
    "TICKS_PER_REV",
    "VELOCITY_UNIT_RPM",
    "VOLTAGE_UNIT_V",
    "WATCHDOG_TRIPPED",
    "WATCHDOG_UNIT_S",
    "XC330_M288",
    "XL330_M288",
    "XL430_W250",
    "XM430_W350",
    "XM540_W270",
    "HardwareError",
    "ModelSpec",
    "MovingStatus",
    "OperatingMode",
    "R",
    "Register",
    "acceleration_to_ticks_s2",
    "decode_hardware_error",
    "encode_hardware_error",
    "model",
    "rad_to_ticks",
    "rad_to_ticks_exact",
    "ticks_to_rad",
    "velocity_to_rad_s",
    "velocity_to_ticks_s",
]

# --- units -------------------------------------------------------------------------------------

TICKS_PER_REV = 4096
#: Tick that maps to joint angle 0 (the middle of the 0 ~ 4095 single-turn range).
CENTER_TICK = 2048
POSITION_MIN_TICK = 0
POSITION_MAX_TICK = 4095
#: Goal Position range in Extended Position Control Mode (±256 rev) [ticks].
EXTENDED_POSITION_LIMIT = 1_048_575
#: One count of Velocity Limit, Goal/Present Velocity and Profile Velocity [rev/min].
VELOCITY_UNIT_RPM = 0.229
#: One count of Profile Acceleration in the velocity-based profile [rev/min²].
ACCELERATION_UNIT_RPM2 = 214.577
#: One count of Return Delay Time(9) [s] (2 µs).
RETURN_DELAY_UNIT_S = 2e-6
#: One count of Bus Watchdog(98) [s] (20 ms).
WATCHDOG_UNIT_S = 0.020
#: Value Bus Watchdog(98) reads after it tripped ("-1, Bus Watchdog Error"; 0xFF on the wire).
WATCHDOG_TRIPPED = -1
#: One count of Present Input Voltage(144) and the voltage limits [V].
VOLTAGE_UNIT_V = 0.1
#: PWM units of 100 % duty: PWM Limit(36)'s maximum (e-Manual X series, Goal PWM / PWM Limit).
PWM_FULL_SCALE = 885
#: Position PID Gain scaling (e-Manual X series control table, "Position PID Gain"):
#: KPP = Position P Gain / 128, KPD = Position D Gain / 16, in PWM units per tick of error.
POSITION_P_GAIN_DIVISOR = 128
POSITION_D_GAIN_DIVISOR = 16


# Register access as printed in the e-Manual.
R = "R"
RW = "RW"


@dataclass(frozen=True, slots=True)
class Register:
    """One control-table item.

    Attributes
    ----------
    address, size : int
        Byte address and width [bytes]; values are little-endian.
    access : str
        ``"R"`` (read-only) or ``"RW"``.
    eeprom : bool
        True for the EEPROM area (addresses < 64), which is write-locked while Torque Enable is 1.
    unit : str
        Unit or note as in the e-Manual.
    signed : bool
        Whether the raw value is two's complement.
    """

    address: int
    size: int
    access: str
    unit: str = "-"
    signed: bool = False

    @property
    def eeprom(self) -> bool:
        return self.address < 64


# --- the table shared by every X-series model listed here -------------------------------------
# Addresses, sizes and access from the e-Manual pages cited in the module docstring; they agree
# on every item below for all five models unless a model's ``extra`` adds or replaces one.

_COMMON: dict[str, Register] = {
    # EEPROM area (write-locked while Torque Enable(64) is 1)
    "Model_Number": Register(0, 2, R),
    "Model_Information": Register(2, 4, R),
    "Firmware_Version": Register(6, 1, R),
    "ID": Register(7, 1, RW),
    "Baud_Rate": Register(8, 1, RW, "index into BAUD_RATES"),
    "Return_Delay_Time": Register(9, 1, RW, "2 [µs]"),
    "Drive_Mode": Register(10, 1, RW, "bit0 reverse, bit2 time-based profile"),
    "Operating_Mode": Register(11, 1, RW, "OperatingMode"),
    "Secondary_ID": Register(12, 1, RW, "255 = off"),
    "Protocol_Type": Register(13, 1, RW, "2 = Protocol 2.0"),
    "Homing_Offset": Register(20, 4, RW, "1 [pulse]", signed=True),
    "Moving_Threshold": Register(24, 4, RW, "0.229 [rev/min]"),
    "Temperature_Limit": Register(31, 1, RW, "1 [°C]"),
    "Max_Voltage_Limit": Register(32, 2, RW, "0.1 [V]"),
    "Min_Voltage_Limit": Register(34, 2, RW, "0.1 [V]"),
    "PWM_Limit": Register(36, 2, RW, "0.113 [%]"),
    "Velocity_Limit": Register(44, 4, RW, "0.229 [rev/min]"),
    "Max_Position_Limit": Register(48, 4, RW, "1 [pulse]"),
    "Min_Position_Limit": Register(52, 4, RW, "1 [pulse]"),
    "Startup_Configuration": Register(60, 1, RW, "bit0 torque on at boot, bit1 RAM restore"),
    "Shutdown": Register(63, 1, RW, "HardwareError bits that switch torque off"),
    # RAM area
    "Torque_Enable": Register(64, 1, RW),
    "LED": Register(65, 1, RW),
    "Status_Return_Level": Register(68, 1, RW, "0 ping only, 1 ping+read, 2 all"),
    "Registered_Instruction": Register(69, 1, R),
    "Hardware_Error_Status": Register(70, 1, R, "HardwareError bits"),
    "Velocity_I_Gain": Register(76, 2, RW),
    "Velocity_P_Gain": Register(78, 2, RW),
    "Position_D_Gain": Register(80, 2, RW),
    "Position_I_Gain": Register(82, 2, RW),
    "Position_P_Gain": Register(84, 2, RW),
    "Feedforward_2nd_Gain": Register(88, 2, RW),
    "Feedforward_1st_Gain": Register(90, 2, RW),
    # Signed: reads -1 after it tripped (the e-Manual's "Bus Watchdog Error").
    "Bus_Watchdog": Register(98, 1, RW, "20 [ms]", signed=True),
    "Goal_PWM": Register(100, 2, RW, "0.113 [%]", signed=True),
    "Goal_Velocity": Register(104, 4, RW, "0.229 [rev/min]", signed=True),
    "Profile_Acceleration": Register(108, 4, RW, "214.577 [rev/min²] or 1 [ms]"),
    "Profile_Velocity": Register(112, 4, RW, "0.229 [rev/min] or 1 [ms]"),
    "Goal_Position": Register(116, 4, RW, "1 [pulse]", signed=True),
    "Realtime_Tick": Register(120, 2, R, "1 [ms], wraps at 32767"),
    "Moving": Register(122, 1, R),
    "Moving_Status": Register(123, 1, R, "MovingStatus bits"),
    "Present_PWM": Register(124, 2, R, "0.113 [%]", signed=True),
    "Present_Velocity": Register(128, 4, R, "0.229 [rev/min]", signed=True),
    "Present_Position": Register(132, 4, R, "1 [pulse]", signed=True),
    "Velocity_Trajectory": Register(136, 4, R, "0.229 [rev/min]", signed=True),
    "Position_Trajectory": Register(140, 4, R, "1 [pulse]", signed=True),
    "Present_Input_Voltage": Register(144, 2, R, "0.1 [V]"),
    "Present_Temperature": Register(146, 1, R, "1 [°C]"),
    "Backup_Ready": Register(147, 1, R),
}

#: The items every X-series model here has at the same address, size and access (the registers
#: a bus backend reads and writes on any of them); each model's full table adds its own.
COMMON: Mapping[str, Register] = MappingProxyType(_COMMON)

# Items only some models have.
_CURRENT_MODEL_EXTRA_MA_269 = {  # XM430 / XM540: current in 2.69 mA steps
    "Current_Limit": Register(38, 2, RW, "2.69 [mA]"),
    "Goal_Current": Register(102, 2, RW, "2.69 [mA]", signed=True),
    "Present_Current": Register(126, 2, R, "2.69 [mA]", signed=True),
}
_CURRENT_MODEL_EXTRA_MA_1 = {  # XL330 / XC330: current in 1 mA steps
    "Current_Limit": Register(38, 2, RW, "1 [mA]"),
    "PWM_Slope": Register(62, 1, RW, "1.977 [mV/ms]"),
    "Goal_Current": Register(102, 2, RW, "1 [mA]", signed=True),
    "Present_Current": Register(126, 2, R, "1 [mA]", signed=True),
}
_XL430_EXTRA = {  # XL430 has no current sensing: 126 is Present Load
    "Present_Load": Register(126, 2, R, "0.1 [%]", signed=True),
}
#: The effort item every model has at 126: Present Load (XL430, 0.1 % of the maximum) or Present
#: Current (the others, in their Current Limit's unit); the same address and size on all.
PRESENT_EFFORT = Register(126, 2, R, "Present Load [0.1 %] or Present Current", signed=True)


#: Indirect Address n is at INDIRECT_ADDRESS_BASE + 2*(n-1) (RW, 2 bytes, range 64 ~ 661) and its
#: Indirect Data at INDIRECT_DATA_BASE + (n-1) (1 byte), for n = 1 ~ INDIRECT_COUNT (the e-Manual
#: continues at 578/634 for n = 29 ~ 56; those are not listed here).
INDIRECT_ADDRESS_BASE = 168
INDIRECT_DATA_BASE = 224
INDIRECT_COUNT = 28
#: Indirect Address range (e-Manual: "64 ~ 661, EEPROM address can't be assigned").
INDIRECT_TARGET_RANGE = (64, 661)

# Indirect Address 1 ~ 28 (168, 170 ~ 222: 2 bytes, RW, initial value 224 + (n-1)) and Indirect
# Data 1 ~ 28 (224 ~ 251: 1 byte, RW, initial 0), from the RAM-area table of the XL430-W250 page
# (https://emanual.robotis.com/docs/en/dxl/x/xl430-w250/#indirect-address); the other four models
# list the same addresses. Both are in the RAM area, so they return to these initial values at
# power-on and reboot. The X-series pages state the write lock only for the EEPROM area (Torque
# Enable(64) = 0) and give no such condition for Indirect Address: it is writable with torque on.
_COMMON.update(
    {
        f"Indirect_Address_{n}": Register(
            INDIRECT_ADDRESS_BASE + 2 * (n - 1), 2, RW, "control-table address 64 ~ 661"
        )
        for n in range(1, INDIRECT_COUNT + 1)
    }
)
_COMMON.update(
    {
        f"Indirect_Data_{n}": Register(
            INDIRECT_DATA_BASE + (n - 1), 1, RW, "the byte at Indirect Address n"
        )
        for n in range(1, INDIRECT_COUNT + 1)
    }
)


class OperatingMode(IntEnum):
    """Operating Mode(11) values (e-Manual, "Operating Mode(11)")."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16


class HardwareError(IntEnum):
    """Bits of Hardware Error Status(70) and Shutdown(63) (e-Manual, "Shutdown(63)")."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08  # not on XL330 / XC330-M (bit unused there)
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


class MovingStatus(IntEnum):
    """Bits of Moving Status(123) (e-Manual, "Moving Status(123)")."""

    IN_POSITION = 0x01
    PROFILE_ONGOING = 0x02
    FOLLOWING_ERROR = 0x08
    # bits 4-5: profile type: 00 step, 01 rectangular, 10 triangular, 11 trapezoidal
    PROFILE_RECTANGULAR = 0x10
    PROFILE_TRIANGULAR = 0x20
    PROFILE_TRAPEZOIDAL = 0x30


#: Baud Rate(8) value -> bit rate [bit/s] for Protocol 2.0 X-series (e-Manual "Baud Rate(8)").
#: XL330 / XC330 stop at 6 (4 Mbps).
BAUD_RATES: Mapping[int, int] = MappingProxyType(
    {
        0: 9_600,
        1: 57_600,
        2: 115_200,
        3: 1_000_000,
        4: 2_000_000,
        5: 3_000_000,
        6: 4_000_000,
        7: 4_500_000,
    }
)


@dataclass(frozen=True)
class ModelSpec:
    """One servo model: its control table, defaults, ranges and datasheet performance.

    Attributes
    ----------
    name : str
        e.g. ``"XL430-W250"``.
    model_number : int
        Value of Model Number(0).
    nominal_voltage_v : float
        The recommended supply the torque/speed figures below refer to [V].
    stall_torque_nm : float
        Stall torque at ``nominal_voltage_v`` [N·m] (datasheet).
    no_load_speed_rpm : float
        No-load speed at ``nominal_voltage_v`` [rev/min] (datasheet).
    registers : Mapping[str, Register]
        The full control table of this model.
    defaults : Mapping[str, int]
        Initial values of the RW items (factory settings).
    ranges : Mapping[str, tuple[int, int]]
        Allowed raw values for writable items with a fixed range; Goal items are bounded by the
        limit registers instead (see the emulator).
    operating_modes : frozenset of int
        Operating Mode(11) values the model accepts.
    hardware_error_bits : int
        Mask of Hardware Error Status bits the model uses.
    url : str
        The e-Manual page.
    """

    name: str
    model_number: int
    nominal_voltage_v: float
    stall_torque_nm: float
    no_load_speed_rpm: float
    registers: Mapping[str, Register]
    defaults: Mapping[str, int]
    ranges: Mapping[str, tuple[int, int]]
    operating_modes: frozenset[int]
    hardware_error_bits: int
    url: str
    max_baud_index: int = 7
    notes: tuple[str, ...] = field(default=())

    @property
    def no_load_speed_rad_s(self) -> float:
        """No-load speed at the nominal voltage [rad/s]."""
        return self.no_load_speed_rpm * 2.0 * math.pi / 60.0

    @property
    def supply_range_v(self) -> tuple[float, float]:
        """The factory Min/Max Voltage Limit [V]: outside them the servo flags an Input Voltage
        Error (and shuts down where Shutdown asks it to)."""
        return (
            self.defaults["Min_Voltage_Limit"] * VOLTAGE_UNIT_V,
            self.defaults["Max_Voltage_Limit"] * VOLTAGE_UNIT_V,
        )


# Ranges shared by all five models (e-Manual "Range" column).
_COMMON_RANGES: dict[str, tuple[int, int]] = {
    "ID": (0, 252),
    "Return_Delay_Time": (0, 254),
    "Secondary_ID": (0, 255),
    "Homing_Offset": (-1_044_479, 1_044_479),
    "Moving_Threshold": (0, 1023),
    "Temperature_Limit": (0, 100),
    "PWM_Limit": (0, 885),
    "Max_Position_Limit": (0, 4095),
    "Min_Position_Limit": (0, 4095),
    "Startup_Configuration": (0, 3),
    "Shutdown": (0, 0x3D),
    "Torque_Enable": (0, 1),
    "LED": (0, 1),
    "Status_Return_Level": (0, 2),
    "Velocity_I_Gain": (0, 16383),
    "Velocity_P_Gain": (0, 16383),
    "Position_D_Gain": (0, 16383),
    "Position_I_Gain": (0, 16383),
    "Position_P_Gain": (0, 16383),
    "Feedforward_2nd_Gain": (0, 16383),
    "Feedforward_1st_Gain": (0, 16383),
    "Bus_Watchdog": (0, 127),
    "Profile_Acceleration": (0, 32767),
    "Profile_Velocity": (0, 32767),
    **{f"Indirect_Address_{n}": INDIRECT_TARGET_RANGE for n in range(1, INDIRECT_COUNT + 1)},
}

_COMMON_DEFAULTS: dict[str, int] = {
    "ID": 1,
    "Baud_Rate": 1,  # 57,600 bps from the factory
    "Return_Delay_Time": 250,  # 500 µs
    "Drive_Mode": 0,
    "Operating_Mode": OperatingMode.POSITION,
    "Secondary_ID": 255,
    "Protocol_Type": 2,
    "Homing_Offset": 0,
    "Moving_Threshold": 10,
    "PWM_Limit": 885,
    "Max_Position_Limit": 4095,
    "Min_Position_Limit": 0,
    "Startup_Configuration": 0,
    # 52 = 0x34: overload | electrical shock | overheating
    "Shutdown": HardwareError.OVERLOAD | HardwareError.ELECTRICAL_SHOCK | HardwareError.OVERHEATING,
    "Torque_Enable": 0,
    "LED": 0,
    "Status_Return_Level": 2,
    "Position_I_Gain": 0,
    "Feedforward_2nd_Gain": 0,
    "Feedforward_1st_Gain": 0,
    "Bus_Watchdog": 0,
    "Profile_Acceleration": 0,
    "Profile_Velocity": 0,
    **{f"Indirect_Address_{n}": INDIRECT_DATA_BASE + (n - 1) for n in range(1, INDIRECT_COUNT + 1)},
}

_ALL_MODES = frozenset(int(m) for m in OperatingMode)
_ALL_HW_BITS = sum(int(b) for b in HardwareError)


def _model(
    name: str,
    model_number: int,
    *,
    voltage_v: float,
    stall_torque_nm: float,
    no_load_speed_rpm: float,
    extra: Mapping[str, Register],
    defaults: Mapping[str, int],
    ranges: Mapping[str, tuple[int, int]],
    modes: frozenset[int] = _ALL_MODES,
    hw_bits: int = _ALL_HW_BITS,
    max_baud_index: int = 7,
    notes: tuple[str, ...] = (),
) -> ModelSpec:
    registers = dict(_COMMON)
    registers.update(extra)
    registers = dict(sorted(registers.items(), key=lambda kv: kv[1].address))
    return ModelSpec(
        name=name,
        model_number=model_number,
        nominal_voltage_v=voltage_v,
        stall_torque_nm=stall_torque_nm,
        no_load_speed_rpm=no_load_speed_rpm,
        registers=MappingProxyType(registers),
        defaults=MappingProxyType({**_COMMON_DEFAULTS, **defaults}),
        ranges=MappingProxyType({**_COMMON_RANGES, **ranges}),
        operating_modes=modes,
        hardware_error_bits=hw_bits,
        url=f"https://emanual.robotis.com/docs/en/dxl/x/{name.lower()}/",
        max_baud_index=max_baud_index,
        notes=notes,
    )


XL430_W250 = _model(
    "XL430-W250",
    1060,
    # Specifications: 1.4 N·m (11.1 V, 1.3 A); 57 rev/min (11.1 V). Recommended 11.1 V.
    voltage_v=11.1,
    stall_torque_nm=1.4,
    no_load_speed_rpm=57.0,
    extra=_XL430_EXTRA,
    defaults={
        "Temperature_Limit": 72,
        "Max_Voltage_Limit": 140,
        "Min_Voltage_Limit": 60,
        "Velocity_Limit": 265,
        "Velocity_I_Gain": 1000,
        "Velocity_P_Gain": 100,
        "Position_D_Gain": 4000,
        "Position_P_Gain": 640,
    },
    ranges={
        "Baud_Rate": (0, 7),
        "Drive_Mode": (0, 13),
        "Protocol_Type": (1, 2),
        "Max_Voltage_Limit": (60, 140),
        "Min_Voltage_Limit": (60, 140),
        "Velocity_Limit": (0, 1023),
    },
    # XL430 has no current sensor: no current or current-based position modes.
    modes=frozenset({1, 3, 4, 16}),
)

XM430_W350 = _model(
    "XM430-W350",
    1020,
    # Specifications: 4.1 N·m (12.0 V, 2.3 A); 46 rev/min (12.0 V). Recommended 12.0 V.
    voltage_v=12.0,
    stall_torque_nm=4.1,
    no_load_speed_rpm=46.0,
    extra=_CURRENT_MODEL_EXTRA_MA_269,
    defaults={
        "Temperature_Limit": 80,
        "Max_Voltage_Limit": 160,
        "Min_Voltage_Limit": 95,
        "Current_Limit": 1193,
        "Velocity_Limit": 200,
        "Velocity_I_Gain": 1920,
        "Velocity_P_Gain": 100,
        "Position_D_Gain": 0,
        "Position_P_Gain": 800,
    },
    ranges={
        "Baud_Rate": (0, 7),
        "Drive_Mode": (0, 5),
        "Protocol_Type": (1, 2),
        # The page prints "110 ~ 300" for both voltage limits, which excludes its own defaults
        # (160, 95); the XM540 page's 95 ~ 160 is used instead.
        "Max_Voltage_Limit": (95, 160),
        "Min_Voltage_Limit": (95, 160),
        "Current_Limit": (0, 1193),
        "Velocity_Limit": (0, 1023),
    },
    notes=(
        "Older revisions of this page list Acceleration Limit(40), 4 bytes, default 32767 "
        "(LeRobot's table still names it); current firmware tables do not, nor does this one.",
        "The page revision read prints Bus Watchdog's unit as 20 [µsec]; every other page and "
        "the Bus Watchdog section say 20 [msec].",
    ),
)

XL330_M288 = _model(
    "XL330-M288",
    1200,
    # Specifications: 0.52 N·m (5.0 V, 1.47 A); 103 rev/min (5.0 V). Recommended 5.0 V.
    voltage_v=5.0,
    stall_torque_nm=0.52,
    no_load_speed_rpm=103.0,
    extra=_CURRENT_MODEL_EXTRA_MA_1,
    defaults={
        "Temperature_Limit": 70,
        "Max_Voltage_Limit": 70,
        "Min_Voltage_Limit": 35,
        "Current_Limit": 1750,
        "Velocity_Limit": 445,
        "PWM_Slope": 140,
        # 53 = 0x35: the XL330 also shuts down on input voltage errors by default
        "Shutdown": 53,
        "Velocity_I_Gain": 1600,
        "Velocity_P_Gain": 180,
        "Position_D_Gain": 0,
        "Position_P_Gain": 400,
    },
    ranges={
        "Baud_Rate": (0, 6),
        "Drive_Mode": (0, 5),
        "Protocol_Type": (2, 22),
        "Max_Voltage_Limit": (31, 70),
        "Min_Voltage_Limit": (31, 70),
        "Current_Limit": (0, 1750),
        "Velocity_Limit": (0, 2047),
        "PWM_Slope": (1, 255),
    },
    hw_bits=_ALL_HW_BITS & ~HardwareError.MOTOR_ENCODER,
    max_baud_index=6,
)

XC330_M288 = _model(
    "XC330-M288",
    1240,
    # Specifications: 0.93 N·m (5.0 V, 1.80 A); 81 rev/min (5.0 V). Recommended 5.0 V.
    voltage_v=5.0,
    stall_torque_nm=0.93,
    no_load_speed_rpm=81.0,
    extra=_CURRENT_MODEL_EXTRA_MA_1,
    defaults={
        "Temperature_Limit": 70,
        "Max_Voltage_Limit": 70,
        "Min_Voltage_Limit": 35,
        "Current_Limit": 2352,
        "Velocity_Limit": 350,
        "PWM_Slope": 140,
        "Velocity_I_Gain": 1600,
        "Velocity_P_Gain": 50,
        "Position_D_Gain": 500,
        "Position_P_Gain": 1100,
    },
    ranges={
        "Baud_Rate": (0, 6),
        "Drive_Mode": (0, 5),
        "Protocol_Type": (2, 22),
        "Max_Voltage_Limit": (31, 70),
        "Min_Voltage_Limit": (31, 70),
        "Current_Limit": (0, 2352),
        "Velocity_Limit": (0, 2047),
        "PWM_Slope": (1, 255),
    },
    hw_bits=_ALL_HW_BITS & ~HardwareError.MOTOR_ENCODER,
    max_baud_index=6,
)

XM540_W270 = _model(
    "XM540-W270",
    1120,
    # Specifications: 10.6 N·m (12.0 V, 4.4 A); 30 rev/min (12.0 V). Recommended 12.0 V.
    voltage_v=12.0,
    stall_torque_nm=10.6,
    no_load_speed_rpm=30.0,
    extra=_CURRENT_MODEL_EXTRA_MA_269,
    defaults={
        "Temperature_Limit": 80,
        "Max_Voltage_Limit": 160,
        "Min_Voltage_Limit": 95,
        "Current_Limit": 2047,
        "Velocity_Limit": 128,
        "Velocity_I_Gain": 1920,
        "Velocity_P_Gain": 100,
        "Position_D_Gain": 0,
        "Position_P_Gain": 800,
    },
    ranges={
        "Baud_Rate": (0, 7),
        "Drive_Mode": (0, 5),
        "Protocol_Type": (1, 2),
        "Max_Voltage_Limit": (95, 160),
        "Min_Voltage_Limit": (95, 160),
        "Current_Limit": (0, 2047),
        "Velocity_Limit": (0, 1023),
    },
    notes=("External Port Mode/Data (56-58, 152-156) are not listed here.",),
)

#: Every model by name.
MODELS: Mapping[str, ModelSpec] = MappingProxyType(
    {m.name: m for m in (XL430_W250, XM430_W350, XL330_M288, XC330_M288, XM540_W270)}
)
#: Every model by Model Number(0), for identifying a servo from a ping.
MODELS_BY_NUMBER: Mapping[int, ModelSpec] = MappingProxyType(
    {m.model_number: m for m in MODELS.values()}
)


def model(name_or_number: str | int) -> ModelSpec:
    """Look a model up by name (``"XL430-W250"``) or Model Number (1060)."""
    table = MODELS_BY_NUMBER if isinstance(name_or_number, int) else MODELS
    try:
        return table[name_or_number]  # type: ignore[index]
    except KeyError:
        valid = ", ".join(f"{m.name} ({m.model_number})" for m in MODELS.values())
        raise KeyError(f"expected one of {valid}, got {name_or_number!r}") from None


# --- helpers ------------------------------------------------------------------------------------


def ticks_to_rad(ticks: float, sign: int = 1, offset: float = 0.0) -> float:
    """Servo position [ticks] -> joint angle [rad]: θ = sign · (ticks − 2048) · 2π/4096 − offset.

    The one map between a servo's ticks and its joint's kinematic angle, with the joint's
    direction ``sign`` (±1) and zero ``offset`` [rad] from the config.
    """
    return sign * (ticks - CENTER_TICK) * (2.0 * math.pi / TICKS_PER_REV) - offset


def rad_to_ticks_exact(angle: float, sign: int = 1, offset: float = 0.0) -> float:
    """Joint angle [rad] -> servo position [ticks], unrounded: the inverse of ``ticks_to_rad``."""
    return CENTER_TICK + sign * (angle + offset) * (TICKS_PER_REV / (2.0 * math.pi))


def rad_to_ticks(angle: float, sign: int = 1, offset: float = 0.0) -> int:
    """Joint angle [rad] -> the nearest servo position [ticks] (what a goal can be)."""
    return round(rad_to_ticks_exact(angle, sign, offset))


def velocity_to_rad_s(units: float) -> float:
    """Velocity register counts (0.229 rev/min) -> [rad/s]."""
    return units * VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0


def velocity_to_ticks_s(units: float) -> float:
    """Velocity register counts (0.229 rev/min) -> [ticks/s]."""
    return units * VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_REV


def acceleration_to_ticks_s2(units: float) -> float:
    """Profile Acceleration counts (214.577 rev/min²) -> [ticks/s²]."""
    return units * ACCELERATION_UNIT_RPM2 / 3600.0 * TICKS_PER_REV


def decode_hardware_error(status: int, spec: ModelSpec | None = None) -> tuple[str, ...]:
    """Names of the bits set in Hardware Error Status(70), lowest bit first.

    >>> decode_hardware_error(0x24)
    ('overheating', 'overload')

    Bits the model does not define are reported as ``"unknown bit N"`` rather than dropped, so a
    corrupted or unexpected value stays visible.
    """
    if not 0 <= status <= 0xFF:
        raise ValueError(f"expected a byte 0 ~ 255, got {status}")
    defined = spec.hardware_error_bits if spec is not None else _ALL_HW_BITS
    names = []
    for bit in range(8):
        mask = 1 << bit
        if not status & mask:
            continue
        if mask & defined:
            names.append(HardwareError(mask).name.lower().replace("_", " "))
        else:
            names.append(f"unknown bit {bit}")
    return tuple(names)


def encode_hardware_error(*names: str) -> int:
    """Inverse of :func:`decode_hardware_error` for the defined bits (``"overload"`` -> 0x20)."""
    mask = 0
    for name in names:
        key = name.strip().upper().replace(" ", "_")
        try:
            mask |= HardwareError[key]
        except KeyError:
            valid = ", ".join(b.name.lower() for b in HardwareError)
            raise ValueError(f"expected one of {valid}, got {name!r}") from None
    return mask
