"""`tamp bench`: run the benchmarks in the repository's benchmarks/ folder and print one table.

Every benchmark module has ``run(quick: bool) -> list[dict]`` returning rows
``{name, value, unit, baseline, ratio, ...}`` where the baseline was measured in
the same run, so a ratio means the same on a fast and a slow machine. The
modules are not part of the installed package: they are loaded by path from
``benchmarks/`` next to ``services/`` (a source checkout), and `BENCHMARKS` is
the one list of them, so ``--only`` and the files cannot drift.

Exit codes: 0 all ran, 1 a benchmark failed (its row says why), 2 bad input.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import socket
import sys
import traceback
import types
from pathlib import Path
from types import ModuleType
from typing import Any

from services.kernel.errors import TampError

# name -> file in benchmarks/, in the order they run (cheap first).
BENCHMARKS: dict[str, str] = {
    "planning": "bench_planning.py",
    "bus": "bench_bus.py",
    "motion": "bench_motion.py",
    "contact": "bench_contact.py",
    "recorder": "bench_recorder.py",
    "soak": "bench_soak.py",
    "episode": "bench_episode.py",
    "corpus": "bench_corpus.py",
}
ROW_KEYS = ("benchmark", "name", "value", "unit", "baseline", "ratio")


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now (so a benchmark or test never collides on 7447)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class BenchError(TampError):
    """The benchmarks cannot be found or loaded; the message says which and where."""


def benchmarks_dir() -> Path:
    """The benchmarks/ folder of the source checkout this package runs from."""
    return Path(__file__).resolve().parent.parent / "benchmarks"


PACKAGE = "tamp_benchmarks"
"""The name the benchmark scripts are loaded under (benchmarks/ is not an installed package)."""


def load_benchmark(name: str, directory: Path | None = None) -> ModuleType:
    """Import benchmarks/<file> of ``name`` by path; a clear error when it is missing or has no run()."""
    directory = directory or benchmarks_dir()
    if name not in BENCHMARKS:
        raise BenchError(f"unknown benchmark {name!r} (known: {', '.join(BENCHMARKS)})")
    if not directory.is_dir():
        raise BenchError(f"no benchmarks folder at {directory}: `tamp bench` needs a source checkout "
                         "(the benchmarks are not part of the installed package)")
    path = directory / BENCHMARKS[name]
    if not path.is_file():
        raise BenchError(f"benchmark {name!r}: {path} is missing")
    spec = importlib.util.spec_from_file_location(f"{PACKAGE}.{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    # dataclasses and pickling look the module up by name, and pickling (a process pool's function)
    # imports its package first: both must be in sys.modules
    if PACKAGE not in sys.modules:
        package = types.ModuleType(PACKAGE)
        package.__path__ = [str(directory)]
        sys.modules[PACKAGE] = package
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    if not callable(getattr(module, "run", None)):
        raise BenchError(f"benchmark {name!r}: {path} has no run(quick) function")
    return module


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: a figure that could not be measured is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def normalise_row(benchmark: str, row: dict[str, Any]) -> dict[str, Any]:
    """A row with every `ROW_KEYS` key first (missing ones None), extra keys kept after them."""
    out: dict[str, Any] = {"benchmark": benchmark}
    for key in ROW_KEYS[1:]:
        out[key] = _finite(row.get(key))
    for key, value in row.items():
        if key not in out:
            out[key] = _finite(value)
    return out


def run_benchmarks(names: list[str], quick: bool, directory: Path | None = None) -> list[dict[str, Any]]:
    """Run the named benchmarks in `BENCHMARKS` order; a failing one gives a row with its error."""
    rows: list[dict[str, Any]] = []
    for name in [n for n in BENCHMARKS if n in names]:
        print(f"tamp bench: running {name}{' (quick)' if quick else ''} ...", file=sys.stderr, flush=True)
        try:
            module = load_benchmark(name, directory)
            produced = module.run(quick=quick)
        except BenchError:
            raise
        except Exception as exc:  # a benchmark's failure is a result to report, not a crash of the table
            traceback.print_exc(file=sys.stderr)
            rows.append(normalise_row(name, {"name": f"{name} FAILED", "unit": "",
                                             "error": f"{type(exc).__name__}: {exc}"}))
            continue
        rows.extend(normalise_row(name, row) for row in produced)
    return rows


def _figure(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:,.0f}"
    return str(value)


def print_table(rows: list[dict[str, Any]]) -> None:
    """One rich table: each figure, its same-run baseline and the ratio."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title="tamp bench")
    for column, justify in (("benchmark", "left"), ("figure", "left"), ("value", "right"),
                            ("baseline", "right"), ("ratio", "right")):
        table.add_column(column, justify=justify)
    for row in rows:
        unit = row.get("unit") or ""
        baseline = _figure(row["baseline"]) + (f" {unit}" if row["baseline"] is not None and unit else "")
        if row.get("baseline_name"):
            baseline += f" ({row['baseline_name']})"
        ratio = "-" if row["ratio"] is None else f"{row['ratio']:.2f}x"
        name = row["name"] + (f"  [red]{row['error']}[/red]" if row.get("error") else "")
        table.add_row(row["benchmark"], name, f"{_figure(row['value'])} {unit}".strip(), baseline, ratio)
    Console().print(table)


def standalone_arguments(parser: argparse.ArgumentParser, quick_help: str) -> None:
    """The flags every benchmark script takes when it runs alone (`python benchmarks/bench_X.py`)."""
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--json", metavar="PATH", help="also write the rows as JSON")


def report(benchmark: str, rows: list[dict[str, Any]], json_path: str | None) -> None:
    """A benchmark script's output when it runs alone: the same table and JSON as `tamp bench`."""
    rows = [normalise_row(benchmark, row) for row in rows]
    print_table(rows)
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=2, default=str) + "\n")


def run_bench(args: argparse.Namespace) -> int:
    """`tamp bench`: the exit code."""
    names = args.only or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"tamp bench: --only {' '.join(unknown)}: unknown (known: {', '.join(BENCHMARKS)})",
              file=sys.stderr)
        return 2
    try:
        rows = run_benchmarks(names, args.quick)
    except BenchError as exc:
        print(f"tamp bench: {exc}", file=sys.stderr)
        return 2
    print_table(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2, default=str) + "\n")
    return 1 if any(row.get("error") for row in rows) else 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `tamp bench`."""
    bench = sub.add_parser("bench", help="run the benchmarks in benchmarks/ and print figures with baselines")
    bench.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    bench.add_argument("--quick", action="store_true", help="fewer repeats (each benchmark decides how)")
    bench.add_argument("--only", nargs="+", metavar="NAME", help=f"run only these: {', '.join(BENCHMARKS)}")
    bench.set_defaults(func=run_bench)
