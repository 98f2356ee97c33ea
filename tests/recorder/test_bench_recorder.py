"""The recorder benchmark runs end to end and loses nothing (its speed is reported, not asserted)."""

from __future__ import annotations

import importlib.util

from tests.recorder.harness import REPO


def test_quick_benchmark_loses_nothing():
    spec = importlib.util.spec_from_file_location("bench_recorder", REPO / "benchmarks" / "bench_recorder.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rows = {row["name"]: row for row in bench.run(quick=True)}
    assert rows["recorder_lost"]["value"] == 0
    for row in rows.values():
        assert set(row) == {"name", "value", "unit", "baseline", "ratio"}
    assert rows["recorder_end_to_end"]["value"] > 0 and rows["recorder_end_to_end"]["baseline"] > 0
