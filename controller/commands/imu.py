"""``gimbal imu``: the IMU's orientation, as it reports it, ten lines a second or once.

Usage::

    gimbal imu --port /dev/ttyUSB1                      # a BNO08x in UART-RVC mode
    gimbal imu --port /dev/ttyUSB1 --sensor bno055 --once

Each line: ``q = [w, x, y, z]`` (four decimals, scalar first, in the sensor's own reference
frame: gravity-aligned, its heading where it started (BNO08x) or magnetic north (BNO055)), the
same as intrinsic ZYX angles (yaw, pitch, roll) in degrees, the frame's age, and for a BNO055
its own calibration (sys, gyro, accel, mag: 0-3 each, 3 calibrated; its heading is magnetic
north once mag is 3: turn it slowly in a figure of eight until then). Until Ctrl-C, or one
line with ``--once``. A sensor that is silent, sends garbage or vanishes is one line on
stderr naming the port and what was seen.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from controller.imu.reader import SENSORS

#: Lines a second when printing continuously.
LINES_PER_S = 10.0


def register(sub: argparse._SubParsersAction) -> None:
    imu = sub.add_parser(
        "imu",
        help="print the payload IMU's orientation (BNO08x UART-RVC or BNO055 on a serial port)",
        description="Print the IMU's orientation as q = [w, x, y, z] and ZYX angles, ten lines "
        "a second until Ctrl-C, or once. The sensor's own frame: no mounting or heading "
        "calibration applied.",
    )
    imu.add_argument("--port", required=True, help="serial port of the IMU, e.g. /dev/ttyUSB1")
    imu.add_argument(
        "--sensor", choices=SENSORS, default=SENSORS[0], help="the sensor and its protocol"
    )
    imu.add_argument("--once", action="store_true", help="print one line and stop")
    imu.set_defaults(handler=handle)


def line(q: tuple[float, float, float, float], age_s: float, calibration: int | None = None) -> str:
    """``q = [w, x, y, z]  yaw … pitch … roll …°  (age … ms)``, and a BNO055's calibration
    status (``calib sys 3 gyro 3 accel 3 mag 3``: 0-3 each, 3 calibrated) when it has one."""
    from controller import scalar
    from controller.imu.bno055 import calibration_status

    yaw, pitch, roll = (math.degrees(a) for a in scalar.to_euler_zyx(q))
    text = (
        f"q = [{q[0]:.4f}, {q[1]:.4f}, {q[2]:.4f}, {q[3]:.4f}]  "
        f"ZYX yaw {yaw:8.2f}°  pitch {pitch:7.2f}°  roll {roll:8.2f}°  (age {age_s * 1000:.0f} ms)"
    )
    if calibration is not None:
        parts = calibration_status(calibration).items()
        text += "  calib " + " ".join(f"{part} {level}" for part, level in parts)
    return text


def handle(args: argparse.Namespace) -> int:
    from controller.imu.process import ImuProcess

    with ImuProcess(args.sensor, args.port) as imu:  # as a run reads it
        try:
            while True:
                imu.check()
                reading = imu.latest()
                assert reading is not None  # opening waited for the first frame
                print(line(reading.q, imu.clock() - reading.t, imu.calibration), flush=True)
                if args.once:
                    return 0
                time.sleep(1.0 / LINES_PER_S)
        finally:
            # What the parser skipped along the way, once (a line a second would drown q).
            if imu.problems():
                print(f"gimbal imu: {imu.name}: seen {imu.problems()}", file=sys.stderr)
