"""``gimbal doctor``: what is wrong with the serial port or the servos, and how to fix it.

Usage::

    gimbal doctor                              # the config's [dynamixel] port
    gimbal doctor --port /dev/ttyUSB0 --baud 57600 --baud 1000000

Checks in order: the serial ports present; that the port exists and this user may read and
write it (else: which group to join); the FTDI latency timer (a warning above 1 ms, with the
command that fixes it); then a broadcast ping at each baud rate (the config's and the factory
57 600 unless ``--baud`` is given), listing id, model, firmware, voltage, temperature and hardware
error status of every servo found. Exit code 1 when something needs fixing.
"""

from __future__ import annotations

import argparse
import getpass

from controller.commands import print_table
from controller.config import DEFAULT_CONFIG

#: Factory baud rate of X-series servos [bit/s].
FACTORY_BAUD = 57_600


def register(sub: argparse._SubParsersAction) -> None:
    doctor = sub.add_parser(
        "doctor",
        help="check the serial port, its latency timer and scan for servos",
        description="Check the serial port (exists, permissions, FTDI latency timer) and scan "
        "baud rates for Dynamixel servos.",
    )
    doctor.add_argument("--port", default=None, help="serial port (config's [dynamixel] port)")
    doctor.add_argument(
        "--baud",
        type=int,
        action="append",
        default=None,
        help="baud rate to scan (repeatable; default: config's and 57600)",
    )
    doctor.add_argument("--config", default=str(DEFAULT_CONFIG), help="gimbal config (TOML)")
    doctor.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from controller.config import load_config
    from controller.dynamixel import serial_port
    from controller.dynamixel.tools import scan

    cfg = load_config(args.config)
    port = args.port or cfg.dynamixel.port
    problems = 0
    ports = serial_port.serial_ports()
    print("serial ports:" if ports else "serial ports: none found (is the USB adapter plugged in?)")
    for p in ports:
        print(f"  {p.device}  {p.description}  {p.hwid}")
    access = serial_port.port_access(port)
    if not access.exists:
        print(f"{port}: does not exist; plug the adapter in, or pass --port (see the list above)")
        return 1
    if not (access.readable and access.writable):
        user = getpass.getuser()
        print(
            f"{port}: not readable/writable by {user}; join group {access.group}: "
            f"`sudo usermod -aG {access.group} {user}`, then log out and in"
        )
        return 1
    print(f"{port}: readable and writable")
    latency = serial_port.latency_timer(port)
    if latency is None:
        print(f"{port}: no FTDI latency timer (not an FTDI adapter, or a pty)")
    elif latency > serial_port.LATE_REPLY_MS:
        problems += 1
        print(
            f"{port}: WARNING latency timer {latency} ms: replies will come late, after the "
            f"SDK's usual {serial_port.LATE_REPLY_MS} ms assumption (the bus waits "
            f"{2 * latency + 2} ms for each), and the loop is capped near "
            f"{1000 / (2 * latency):.0f} Hz; set it to 1 ms: `{serial_port.latency_fix(port)}`"
        )
    elif latency > serial_port.LATENCY_WARN_MS:
        problems += 1
        print(
            f"{port}: WARNING latency timer {latency} ms caps the loop near "
            f"{1000 / (2 * latency):.0f} Hz; set it to 1 ms: `{serial_port.latency_fix(port)}`"
        )
    else:
        print(f"{port}: latency timer {latency} ms")
    bauds = args.baud or list(dict.fromkeys([cfg.dynamixel.baudrate, FACTORY_BAUD]))
    print(f"scanning {port} at {', '.join(str(b) for b in bauds)} bps ...")
    found = scan(port, bauds)
    if not found:
        print(
            "no servos answered: check the servos' power supply and the cable; new servos are "
            "id 1 at 57600 bps"
        )
        return 1
    rows = [["id", "model", "baud", "firmware", "voltage [V]", "temp [°C]", "hardware error"]]
    for s in found:
        hw = "?" if s.hardware_error is None else (", ".join(s.hardware_error_names) or "none")
        rows.append(
            [
                str(s.id),
                s.model or f"unknown ({s.model_number})",
                str(s.baudrate),
                str(s.firmware),
                "?" if s.voltage is None else f"{s.voltage:.1f}",
                "?" if s.temperature is None else str(s.temperature),
                hw,
            ]
        )
    print_table(rows)
    for s in found:
        if s.hardware_error:
            problems += 1
            print(
                f"servo {s.id}: latched hardware error; remove the cause, then "
                f"`gimbal reboot {s.id} --port {port} --baud {s.baudrate}`"
            )
    wanted = {(j.id, j.servo) for j in cfg.joints}
    have = {(s.id, s.model) for s in found if s.baudrate == cfg.dynamixel.baudrate}
    for dxl_id, model in sorted(wanted - have):
        problems += 1
        print(
            f"config {cfg.source}: expected servo {dxl_id} ({model}) at "
            f"{cfg.dynamixel.baudrate} bps, not found there"
        )
    return 1 if problems else 0
