"""Virtual DYNAMIXEL X-series servos on a pseudo-terminal, for the unmodified dynamixel-sdk.

Usage::

    from dynamixel_sdk import PacketHandler, PortHandler
    from sim.emulator import Emulator, FakeClock

    clock = FakeClock()
    with Emulator(clock=clock) as emu:             # ids 1, 2, 3: XL430-W250 at 1 Mbps, at tick 2048
        port = PortHandler(emu.port)               # '/dev/pts/N', exactly as a USB adapter
        port.openPort(); port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        model, result, error = ph.ping(port, 1)    # 1060, COMM_SUCCESS, 0
        ph.write1ByteTxRx(port, 1, 64, 1)          # torque on
        ph.write4ByteTxRx(port, 1, 116, 3072)      # goal: +90°
        clock.advance(1.0)                         # motion follows the injected clock
        ph.read4ByteTxRx(port, 1, 132)             # present position

        emu.delay_replies(0.06, 1, deliver=True)   # hardware faults: see sim.emulator.server
        emu.power_cycle(2, after=0.5)

    python -m sim.emulator --ids 1 2 3             # prints the pty path, serves until Ctrl-C
    python -m sim.emulator --control               # ... and takes commands on stdin (JSON replies)

What is emulated (e-Manual Protocol 2.0 and the X-series control tables in
``controller.dynamixel.control_table``): ping (also broadcast), read, write, reg write / action,
factory reset, reboot, clear, sync read/write, fast sync read, bulk read/write, fast bulk read;
status packets with the ERR byte (Result Fail, Instruction, CRC, Data Range, Data Length, Data
Limit, Access) and the Alert bit while Hardware Error Status is non-zero; Status Return Level; the
EEPROM lock while torque is on; read-only items; Min/Max Position Limit; latched hardware errors
with Shutdown (torque off, cleared only by a reboot); the Bus Watchdog (20 ms units; reads -1
after tripping and refuses Goal writes with Data Range Error until 0 is written); Baud Rate and
Return Delay Time; Indirect Address/Data 1 ~ 28 (168 ~ 251); Firmware Version per servo (below
45 no Fast Sync/Bulk Read, below 38 no Bus Watchdog); a turn count that a boot forgets.

The layers, from the wire down (each module lists the choices it makes where the e-Manual is
silent):

- :mod:`~sim.emulator.cli` (``python -m sim.emulator``, and the flags of ``gimbal emulate``) and
  :mod:`~sim.emulator.control` (the ``--control`` channel);
- :mod:`~sim.emulator.server`: :class:`Emulator`, the pty, its reader thread, wire timing and
  the faults of a USB adapter (late, dropped, corrupt, duplicated replies);
- :mod:`~sim.emulator.bus`: :class:`VirtualBus`, the servos' instruction semantics on one bus,
  packet bytes in, :class:`Reply` out, without a port or a thread;
- :mod:`~sim.emulator.virtual_servo`: one servo's control table; :mod:`~sim.emulator.protocol2`:
  the packets; :mod:`~sim.emulator.servo_motion`: how a servo moves (:class:`Plant`,
  :class:`ProfilePlant`, :class:`FakeClock`); :mod:`~sim.emulator.plant`: the MuJoCo gimbal as a
  Plant (imported on its own: it loads MuJoCo).
"""

from sim.emulator.bus import Reply, Stats, VirtualBus
from sim.emulator.control import control_command, control_loop
from sim.emulator.server import Emulator, serve
from sim.emulator.servo_motion import Clock, FakeClock, Limits, Plant, ProfilePlant
from sim.emulator.virtual_servo import ServoSpec, VirtualServo

__all__ = [
    "Clock",
    "Emulator",
    "FakeClock",
    "Limits",
    "Plant",
    "ProfilePlant",
    "Reply",
    "ServoSpec",
    "Stats",
    "VirtualBus",
    "VirtualServo",
    "control_command",
    "control_loop",
    "serve",
]
