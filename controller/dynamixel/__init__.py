"""The Dynamixel side of the gimbal (X series, Protocol 2.0). No module here is imported by this
``__init__``: the emulator uses the control table without the SDK.

- :mod:`~controller.dynamixel.bus` — the only importer of ``dynamixel_sdk``: packets, reply
  matching, drain, retries, signal deferral, statistics;
- :mod:`~controller.dynamixel.backend` — the three joints as a ``controller.backend.Backend``;
- :mod:`~controller.dynamixel.turns` — multi-turn positions kept across power cycles;
- :mod:`~controller.dynamixel.tools` — scan, reboot and setup for ``gimbal doctor``/``reboot``/
  ``setup``; :mod:`~controller.dynamixel.serial_port` — the port itself (permissions, latency
  timer), no servo traffic;
- :mod:`~controller.dynamixel.calibration`, :mod:`~controller.dynamixel.convention_check` — the
  work of ``gimbal calibrate`` and ``gimbal check``;
- :mod:`~controller.dynamixel.control_table` — the X-series control tables as data (no SDK).
"""
