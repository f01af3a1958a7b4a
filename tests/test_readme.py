"""The README's Python example runs as printed, and says what it says it does."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text.split("## From Python", 1)[1]
    (code,) = re.findall(r"```python\n(.*?)```", section.split("\n## ", 1)[0], re.S)
    out = io.StringIO()
    monkeypatch.chdir(tmp_path)  # its log goes to runs/ here
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})  # the README's own code, as printed
    lines = out.getvalue().splitlines()
    assert abs(float(lines[0]) - 120.0) < 1e-9
    assert lines[1] == "[0. 0. 1.]"
    rms, worst = re.fullmatch(r"RMS ([\d.]+)°, max ([\d.]+)°", lines[4]).groups()
    assert float(rms) < 0.5 and float(worst) < 1.0
    assert (tmp_path / "runs" / "python.csv").exists()
