"""RunLog: header at once, rows on disk every ``block`` rows, sidecar at start and end, errors.

The file is read back *while the log is still open*, as a crash would leave it: what is on disk
then is what survives.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from controller.runlog import COLUMNS, RunLog


def _row(k: int) -> tuple[float, ...]:
    """A row of the right width: t = k/100 first, the rest distinct numbers, segment an int."""
    values: list[float] = [k / 100] + [float(k * 1000 + i) for i in range(1, len(COLUMNS))]
    values[COLUMNS.index("segment")] = k  # type: ignore[call-overload]
    return tuple(values)


def _on_disk(path: Path) -> list[list[str]]:
    with path.open(newline="") as f:
        return list(csv.reader(f))


def _sidecar(path: Path) -> dict:
    return json.loads(path.with_suffix(path.suffix + ".json").read_text())


def test_runlog_writes_the_header_when_the_run_begins(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "run.csv"  # the folder does not exist yet
    with RunLog(path, meta={"tour": "t"}) as log:
        assert path.parent.is_dir()
        log.begin()
        assert _on_disk(path) == [list(COLUMNS)]
    assert _on_disk(path) == [list(COLUMNS)]


def test_a_run_refused_before_it_began_leaves_the_last_log_as_it_was(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_text("the last run's rows\n")
    with pytest.raises(RuntimeError), RunLog(path):
        raise RuntimeError("unreachable")  # e.g. planning refused the tour
    assert path.read_text() == "the last run's rows\n"
    assert not path.with_suffix(".csv.json").exists()
    fresh = tmp_path / "fresh.csv"
    with RunLog(fresh):
        pass
    assert not fresh.exists()  # no empty log of a run that never began


def test_runlog_flushes_every_block_rows(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    block = 4
    with RunLog(path, block=block) as log:
        for k in range(block - 1):
            log.row(_row(k))
        # Fewer than a block: nothing beyond the header need be on disk yet (buffered) ...
        assert len(_on_disk(path)) - 1 < block
        log.row(_row(block - 1))
        # ... a whole block is.
        rows = _on_disk(path)
        assert len(rows) - 1 == block
        assert [float(r[0]) for r in rows[1:]] == [k / 100 for k in range(block)]
        for k in range(block, 2 * block + 1):
            log.row(_row(k))
        # Two whole blocks on disk, the ninth row may still be pending.
        assert len(_on_disk(path)) - 1 >= 2 * block
        assert log.rows == 2 * block + 1
    rows = _on_disk(path)
    assert len(rows) - 1 == 2 * block + 1  # closing flushes the rest
    assert all(len(r) == len(COLUMNS) for r in rows)
    seg = COLUMNS.index("segment")
    assert [r[seg] for r in rows[1:]] == [str(k) for k in range(2 * block + 1)]  # ints stay ints
    assert float(rows[1 + 3][1]) == 3001.0  # values round-trip (row k=3 after the header)


def test_runlog_sidecar_written_at_start_and_at_end(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    meta = {"tour": {"source": "basic.toml"}, "config": {"rate_hz": 100}}
    with RunLog(path, meta=meta) as log:
        log.begin()
        start = _sidecar(path)
        assert start["tour"] == {"source": "basic.toml"}
        assert start["config"] == {"rate_hz": 100}
        assert "started" in start and "python" in start["versions"]
        assert "mujoco" in start["versions"] and "gimbal-demonstrator" in start["versions"]
        assert "ended" not in start
        log.row(_row(0))
        log.row(_row(1))
        log.finish("ok", result={"max_err_deg": 0.5, "nan": float("nan")})
    end = _sidecar(path)
    assert end["ended"]["status"] == "ok"
    assert end["ended"]["result"]["max_err_deg"] == 0.5
    assert end["ended"]["result"]["nan"] == "nan"  # non-finite floats stay valid JSON
    assert end["rows"] == 2
    assert end["tour"] == {"source": "basic.toml"}


def test_runlog_records_an_error_when_the_block_raises(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with pytest.raises(RuntimeError, match="servo 2 overheated"), RunLog(path, block=100) as log:
        for k in range(3):
            log.row(_row(k))
        raise RuntimeError("servo 2 overheated")
    end = _sidecar(path)
    assert end["ended"]["status"] == "error"
    assert "RuntimeError" in end["ended"]["error"]
    assert "servo 2 overheated" in end["ended"]["error"]
    assert end["rows"] == 3
    assert len(_on_disk(path)) - 1 == 3  # the pending rows were flushed on the way out


def test_runlog_keeps_a_stopped_status_over_the_exception(tmp_path: Path) -> None:
    """What the loop does on Ctrl-C: finish("stopped") and re-raise; the status stays "stopped"."""
    path = tmp_path / "run.csv"
    with pytest.raises(KeyboardInterrupt), RunLog(path) as log:
        log.row(_row(0))
        log.finish("stopped", at=0.0, ticks=1)
        raise KeyboardInterrupt
    end = _sidecar(path)
    assert end["ended"] == {"status": "stopped", "at": 0.0, "ticks": 1}
