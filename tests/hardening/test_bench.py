"""`tamp bench`: the rows it writes, --only, and clear errors; never timings."""

from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from services.bench import BENCHMARKS, ROW_KEYS, BenchError, load_benchmark, run_benchmarks

REPO = Path(__file__).resolve().parents[2]


def test_every_listed_benchmark_file_exists_and_has_run() -> None:
    for name in BENCHMARKS:
        assert callable(load_benchmark(name).run), name


def test_a_benchmarks_functions_can_be_sent_to_a_process_pool() -> None:
    """The corpus benchmark plans its scenes in a process pool, which pickles plan_scene by its module's
    name: `tamp bench --only corpus` failed so before the benchmarks' package was registered."""
    module = load_benchmark("corpus")
    assert pickle.loads(pickle.dumps(module.plan_scene)) is module.plan_scene


@pytest.mark.integration
def test_tamp_bench_quick_only_bus_writes_rows_with_the_keys(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    done = subprocess.run([sys.executable, "-m", "services.cli", "bench", "--quick", "--only", "bus",
                           "--json", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = json.loads(out.read_text())
    assert rows, "no rows"
    for row in rows:
        assert list(row)[: len(ROW_KEYS)] == list(ROW_KEYS)
        assert row["benchmark"] == "bus"
        assert isinstance(row["value"], float) and math.isfinite(row["value"])
        assert row["baseline"] is None or row["ratio"] is not None
    assert "bus one-way latency" in done.stdout   # the table printed the same rows


@pytest.mark.integration
def test_unknown_only_name_is_one_line_exit_2() -> None:
    done = subprocess.run([sys.executable, "-m", "services.cli", "bench", "--only", "warp"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"tamp bench: --only warp: unknown (known: {', '.join(BENCHMARKS)})"]


def test_missing_folder_and_missing_file_are_named(tmp_path: Path) -> None:
    with pytest.raises(BenchError, match="needs a source checkout"):
        load_benchmark("bus", tmp_path / "nowhere")
    with pytest.raises(BenchError, match="bench_bus.py is missing"):
        load_benchmark("bus", tmp_path)


def test_a_failing_benchmark_becomes_an_error_row_and_nan_becomes_null(tmp_path: Path) -> None:
    (tmp_path / "bench_planning.py").write_text(
        "def run(quick):\n    raise ValueError('solver exploded')\n")
    (tmp_path / "bench_bus.py").write_text(
        "def run(quick):\n    return [{'name': 'x', 'value': float('nan'), 'unit': 'us', 'extra': quick}]\n")
    rows = run_benchmarks(["bus", "planning"], quick=True, directory=tmp_path)
    assert [r["benchmark"] for r in rows] == ["planning", "bus"]   # BENCHMARKS order, not argument order
    assert rows[0]["error"] == "ValueError: solver exploded"
    assert rows[1] == {"benchmark": "bus", "name": "x", "value": None, "unit": "us", "baseline": None,
                       "ratio": None, "extra": True}
    json.dumps(rows, allow_nan=False)
