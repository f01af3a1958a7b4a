"""``python -m sim.emulator ...``: the flags of ``gimbal emulate``, see :mod:`sim.emulator.cli`."""

from sim.emulator.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
