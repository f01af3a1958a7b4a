"""Regenerate ``models/gimbal.xml``: ``python models/make_gimbal.py`` (needs the ``cad`` extra).

The model is made of the printable parts, so it has one generator, ``models/make_parts.py``,
which writes the parts, their meshes and ``gimbal.xml`` together (one geometry: no second model
to drift from the parts). This script only runs it, for whoever looks for the model's generator
by its name; the arguments pass through (``--no-render`` skips the pictures).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

if __name__ == "__main__":
    path = Path(__file__).with_name("make_parts.py")
    spec = importlib.util.spec_from_file_location("make_parts", path)
    make_parts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_parts)
    raise SystemExit(make_parts.main(sys.argv[1:]))
