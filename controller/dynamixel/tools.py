"""The bus tools of ``gimbal doctor``, ``gimbal reboot`` and ``gimbal setup`` (their prompts and
printing live in ``controller.commands``).

Usage::

    from controller.config import load_config
    from controller.dynamixel.tools import find_lone_servo, reboot, scan, setup_servo

    scan("/dev/ttyUSB0", [1_000_000])                      # [ServoInfo(id=1, ...), ...]
    reboot("/dev/ttyUSB0", 1_000_000, 2)                   # clears a latched hardware error

    cfg = load_config("config/gimbal.toml")
    joint = cfg.joints[1]                                  # the middle joint: id 2
    found = find_lone_servo("/dev/ttyUSB0", joint)         # scans 57600 and the config's baud
    result = setup_servo("/dev/ttyUSB0", joint, found, cfg.dynamixel.baudrate)
    result.changes                                         # ("ID 1 -> 2", "Baud Rate ...", ...)

Why one servo at a time: every X-series servo leaves the factory as id 1 at 57 600 bps. Two of
them on one bus answer the same packets at once and their replies collide, so each must be
renumbered alone. :func:`find_lone_servo` refuses when more than one servo answers; two servos
with the *same* id and baud rate cannot be told apart by a ping (on a real bus their replies
garble; the SDK keeps one reply per id), which is why the prompts say "connect only this one".

What :func:`setup_servo` writes, all EEPROM items (so torque goes off first, and only items that
differ are written): ID(7), Return Delay Time(9) = 0 (the factory 250 = 500 µs costs every read
half a millisecond), Baud Rate(8) last (after it the servo listens at the new rate only). Then it
reopens the port at the new rate and confirms by a ping at the new id, the model number and a
read-back of the three items.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence
from dataclasses import dataclass

from controller.config import JointConfig
from controller.dynamixel import control_table as ct
from controller.dynamixel.bus import COMM_SUCCESS, REAL_SDK, Bus, Sdk, status_error_text
from controller.dynamixel.turns import TurnStore, TurnsUnknownError, reconcile
from controller.errors import BusTimeoutError, CommunicationError, ConfigError

__all__ = [
    "ALL_BAUDS",
    "FACTORY_BAUD",
    "ServoInfo",
    "SetupResult",
    "find_lone_servo",
    "reboot",
    "scan",
    "scan_bauds",
    "setup_servo",
]

#: Factory baud rate of X-series servos [bit/s].
FACTORY_BAUD = 57_600
#: Every baud rate ``--scan-all`` tries (the X series' Baud Rate(8) values below 4.5 Mbps, which
#: not every adapter or termios can set) [bit/s]. A broadcast ping takes about 0.8 s per rate
#: (the SDK waits for 252 possible replies), 4 s at 9600.
ALL_BAUDS = (57_600, 1_000_000, 115_200, 2_000_000, 3_000_000, 4_000_000, 9_600)
#: How long a renumbered servo may stay silent at its new rate before setup gives up [s].
CONFIRM_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class SetupResult:
    """What :func:`setup_servo` did to one servo and what it answers now."""

    joint: str  # the config's joint name
    id: int  # new id
    baudrate: int  # new baud rate [bit/s]
    model: str
    return_delay_us: int  # Return Delay Time now [µs]
    changes: tuple[str, ...]  # what was written, e.g. "ID 1 -> 2"; empty if nothing differed
    was: ServoInfo  # the servo as found


@dataclass(frozen=True)
class ServoInfo:
    """One servo found on the bus."""

    id: int
    baudrate: int
    model_number: int
    model: str | None  # None when the model number is not one of control_table.MODELS
    firmware: int
    voltage: float | None  # [V]
    temperature: int | None  # [°C]
    hardware_error: int | None  # Hardware Error Status bits
    hardware_error_names: tuple[str, ...] = ()


def scan(port: str, baudrates: Sequence[int], *, sdk: Sdk = REAL_SDK) -> list[ServoInfo]:
    """Broadcast-ping ``port`` at each baud rate; read voltage, temperature and hardware error
    status of every servo of a known model. CommunicationError if the port cannot be opened."""
    found: list[ServoInfo] = []
    for baud in baudrates:
        bus = Bus(port, baud, sdk=sdk, retries=1)
        bus.open()
        try:
            for dxl_id, (number, fw) in sorted(bus.broadcast_ping().items()):
                spec = ct.MODELS_BY_NUMBER.get(number)
                volt = temp = hw = None
                names: tuple[str, ...] = ()
                if spec is not None:
                    with contextlib.suppress(CommunicationError):
                        units = bus.read(dxl_id, spec, "Present_Input_Voltage")[0]
                        volt = units * ct.VOLTAGE_UNIT_V
                        temp = bus.read(dxl_id, spec, "Present_Temperature")[0]
                        hw = bus.read(dxl_id, spec, "Hardware_Error_Status")[0]
                        names = ct.decode_hardware_error(hw, spec)
                found.append(
                    ServoInfo(
                        dxl_id, baud, number, spec.name if spec else None, fw, volt, temp, hw, names
                    )
                )
        finally:
            bus.close()
    return found


def reboot(
    port: str,
    baudrate: int,
    dxl_id: int,
    *,
    sdk: Sdk = REAL_SDK,
    timeout: float = 2.0,
    turns: TurnStore | None = None,
) -> ServoInfo:
    """Reboot servo ``dxl_id`` (clears a latched hardware error; torque comes up off) and wait
    until it answers a ping again; returns what it reports afterwards.

    A multi-turn servo forgets its turns in a reboot. With ``turns`` (the gimbal's store), its
    true position is saved first (the reading reconciled with what was saved), so the next
    connect restores it; a reading that disagrees with the store is left for that connect to
    refuse."""
    bus = Bus(port, baudrate, sdk=sdk, retries=1)
    bus.open()
    try:
        model, result, _ = bus.ping(dxl_id)
        if result != COMM_SUCCESS:
            raise BusTimeoutError(
                f"servo {dxl_id} did not answer a ping on {bus.where} "
                f"({bus._result_text(result)}); `gimbal doctor --port {port}` scans for servos"
            )
        spec = ct.MODELS_BY_NUMBER.get(model)
        if turns is not None and spec is not None:
            _save_before_reboot(bus, spec, dxl_id, turns)
        result, error = bus.reboot(dxl_id)
        if result != COMM_SUCCESS or error & 0x7F:
            why = bus._result_text(result) if result != COMM_SUCCESS else status_error_text(error)
            raise CommunicationError(
                f"servo {dxl_id} on {bus.where}: reboot failed ({why}); power-cycle it"
            )
        deadline = time.monotonic() + timeout
        while True:
            time.sleep(0.05)  # the servo is silent while it boots (about half a second on X)
            model, result, _ = bus.ping(dxl_id, retries=0)
            if result == COMM_SUCCESS:
                break
            if time.monotonic() > deadline:
                raise BusTimeoutError(
                    f"servo {dxl_id} on {bus.where} did not answer within {timeout} s after the "
                    "reboot; power-cycle it"
                )
        spec = ct.MODELS_BY_NUMBER.get(model)
        hw = None
        names: tuple[str, ...] = ()
        if spec is not None:
            hw = bus.read(dxl_id, spec, "Hardware_Error_Status")[0]
            names = ct.decode_hardware_error(hw, spec)
        fw = bus.read(dxl_id, spec, "Firmware_Version")[0] if spec else 0
        return ServoInfo(
            dxl_id, baudrate, model, spec.name if spec else None, fw, None, None, hw, names
        )
    finally:
        bus.close()


def _save_before_reboot(bus: Bus, spec: ct.ModelSpec, dxl_id: int, turns: TurnStore) -> None:
    """Save a multi-turn servo's true position before a reboot makes it forget its turns."""
    mode = bus.read(dxl_id, spec, "Operating_Mode")[0]
    if mode not in (ct.OperatingMode.EXTENDED_POSITION, ct.OperatingMode.CURRENT_BASED_POSITION):
        return
    reading = bus.read(dxl_id, spec, "Present_Position")[0]
    saved = turns.load()
    try:
        true = reading + reconcile(saved.get(dxl_id), reading)
    except TurnsUnknownError:
        return  # the next connect refuses and says how to recover; do not overwrite the truth
    turns.save({**saved, dxl_id: true})


def scan_bauds(target_baud: int, extra: Sequence[int] = ()) -> list[int]:
    """The rates to scan: the factory 57 600, the config's, then ``extra``, each once."""
    return list(dict.fromkeys([FACTORY_BAUD, target_baud, *extra]))


def find_lone_servo(
    port: str, joint: JointConfig, bauds: Sequence[int] = (FACTORY_BAUD,), *, sdk: Sdk = REAL_SDK
) -> ServoInfo:
    """The one servo answering on ``port`` at any of ``bauds`` [bit/s], checked against the
    model ``joint`` expects. BusTimeoutError if none answers, CommunicationError if more than
    one does (they would collide), ConfigError if the model differs."""
    found = scan(port, bauds, sdk=sdk)
    rates = ", ".join(str(b) for b in bauds)
    if not found:
        raise BusTimeoutError(
            f"no servo answered on {port} at {rates} bps; expected the {joint.name} servo alone: "
            "check its power (the LED blinks once at power-on) and cable; a servo set to another "
            "rate is found with --scan-all"
        )
    if len(found) > 1:
        seen = ", ".join(f"id {s.id} at {s.baudrate} bps" for s in found)
        raise CommunicationError(
            f"{len(found)} servos answer on {port} ({seen}); expected exactly one, since new "
            f"servos share id 1 and would collide: connect only the {joint.name} servo (unplug "
            "the others), then run again"
        )
    servo = found[0]
    if servo.model != joint.servo:
        got = servo.model or f"an unknown model (model number {servo.model_number})"
        raise ConfigError(
            f"the servo on {port} (id {servo.id} at {servo.baudrate} bps) is {got}, expected "
            f"{joint.servo} for the {joint.name} joint (its [[joint]] servo key); connect the "
            "right servo or fix the config; nothing was written"
        )
    return servo


def setup_servo(
    port: str,
    joint: JointConfig,
    found: ServoInfo,
    baudrate: int,
    *,
    sdk: Sdk = REAL_SDK,
    confirm_timeout: float = CONFIRM_TIMEOUT_S,
) -> SetupResult:
    """Give the servo ``found`` (from :func:`find_lone_servo`) ``joint.id``, ``baudrate``
    [bit/s] and Return Delay Time 0; confirm by a ping at the new id and rate."""
    by_rate = {rate: index for index, rate in ct.BAUD_RATES.items()}
    spec = ct.model(joint.servo)
    low, high = spec.ranges.get("Baud_Rate", (0, max(ct.BAUD_RATES)))
    if baudrate not in by_rate or not low <= by_rate[baudrate] <= high:
        valid = ", ".join(str(ct.BAUD_RATES[i]) for i in range(low, high + 1))
        raise ConfigError(
            f"[dynamixel] baudrate: expected one of {valid} for {spec.name}, got {baudrate}"
        )
    changes: list[str] = []
    bus = Bus(port, found.baudrate, sdk=sdk, retries=2)
    bus.open()
    try:
        dxl_id = found.id
        label = f"the {joint.name} servo (id {dxl_id})"
        # EEPROM is locked while torque is on (Access Error): off first, whatever it was.
        if bus.read(dxl_id, spec, "Torque_Enable", label)[0]:
            bus.write(dxl_id, spec, "Torque_Enable", 0, label)
            changes.append("Torque Enable 1 -> 0")
        if dxl_id != joint.id:
            _write_id(bus, spec, dxl_id, joint.id, label)
            changes.append(f"ID {dxl_id} -> {joint.id}")
            dxl_id = joint.id
            label = f"the {joint.name} servo (id {dxl_id})"
        delay = bus.read(dxl_id, spec, "Return_Delay_Time", label)[0]
        if delay != 0:
            bus.write(dxl_id, spec, "Return_Delay_Time", 0, label)
            changes.append(f"Return Delay Time {2 * delay} µs -> 0")
        if found.baudrate != baudrate:
            # Last: the servo acknowledges at the old rate, then listens only at the new one.
            bus.write(dxl_id, spec, "Baud_Rate", by_rate[baudrate], label)
            changes.append(f"Baud Rate {found.baudrate} -> {baudrate} bps")
    finally:
        bus.close()
    return _confirm(port, joint, found, baudrate, tuple(changes), sdk, confirm_timeout)


def _write_id(bus: Bus, spec: ct.ModelSpec, old: int, new: int, label: str) -> None:
    """Write ID(7) once. The status packet may come back under the new id, which the SDK
    discards as not ours (COMM_RX_TIMEOUT), so a missing reply is settled by pinging the new
    id instead; a retry would go to the old id, which no longer exists."""
    with contextlib.suppress(BusTimeoutError):
        bus.write(old, spec, "ID", new, label, retries=0)
    _, result, _ = bus.ping(new)
    if result != COMM_SUCCESS:
        raise BusTimeoutError(
            f"{label} on {bus.where}: no answer at id {new} after writing ID {old} -> {new}; "
            f"expected a ping reply from id {new}: power-cycle the servo and run again (its id "
            "may be either)"
        )


def _confirm(
    port: str,
    joint: JointConfig,
    found: ServoInfo,
    baudrate: int,
    changes: tuple[str, ...],
    sdk: Sdk,
    timeout: float,
) -> SetupResult:
    """Reopen at ``baudrate``, ping ``joint.id`` until it answers, read the items back."""
    spec = ct.model(joint.servo)
    bus = Bus(port, baudrate, sdk=sdk, retries=1)
    bus.open()
    try:
        deadline = time.monotonic() + timeout
        while True:
            model, result, _ = bus.ping(joint.id, retries=0)
            if result == COMM_SUCCESS or time.monotonic() > deadline:
                break
            time.sleep(0.02)  # a servo may take a moment to switch its UART to the new rate
        if result != COMM_SUCCESS:
            raise BusTimeoutError(
                f"the {joint.name} servo did not answer a ping at id {joint.id} on {port} at "
                f"{baudrate} bps after setup ({', '.join(changes) or 'nothing written'}); "
                f"expected it there: `gimbal doctor --port {port} --baud {found.baudrate} "
                f"--baud {baudrate}` shows where it is"
            )
        if model != spec.model_number:
            raise CommunicationError(
                f"id {joint.id} on {port} at {baudrate} bps answers with model number {model}, "
                f"expected {spec.model_number} ({spec.name}): another servo is on the bus; "
                "connect only one and run again"
            )
        label = f"the {joint.name} servo (id {joint.id})"
        got = {
            item: bus.read(joint.id, spec, item, label)[0]
            for item in ("ID", "Return_Delay_Time", "Baud_Rate")
        }
        want = {"ID": joint.id, "Return_Delay_Time": 0, "Baud_Rate": _index(baudrate)}
        wrong = [f"{k} = {got[k]} (expected {v})" for k, v in want.items() if got[k] != v]
        if wrong:
            raise CommunicationError(
                f"{label} on {port}: read back {', '.join(wrong)} after setup; the EEPROM write "
                "did not take: power-cycle the servo and run `gimbal setup` again"
            )
    finally:
        bus.close()
    return SetupResult(joint.name, joint.id, baudrate, spec.name, 0, changes, found)


def _index(baudrate: int) -> int:
    return {rate: index for index, rate in ct.BAUD_RATES.items()}[baudrate]
