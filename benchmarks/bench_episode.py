"""End to end: wall time of `tamp up scenes/soup_demo1.json --speed 0`, from start to exit.

Each figure is a subprocess timed from spawn to exit, so it counts everything a user
waits for: the router, five service processes' start-up (imports, Zenoh sessions,
liveliness handshakes), planning over the bus, the simulated execution at full speed,
and the orderly shutdown with the recorder closing the MCAP file.

Baselines, measured in the same run:
- `tamp plan scenes/soup_demo1.json` offline (one process: the same symbolic planner
  and motion feasibility loop, no bus, no execution): the ratio is what running the
  system as separate processes with execution costs on top of the planning itself;
- the 15 s target on a 2-core machine (ratio < 1 meets it);
- without --quick also `tamp up --secure` (TLS, usrpwd, ACL) against the plain episode:
  the ratio is the price of the secure profile.

Without --quick every figure is the median of 3 runs, the kinds interleaved; with
--quick one run of each (no secure episode). One episode is a long, noisy sample on a
shared machine: compare ratios, not seconds.

    python benchmarks/bench_episode.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from services.bench import free_port, report, standalone_arguments

REPO = Path(__file__).resolve().parents[1]
SCENE = "scenes/soup_demo1.json"
TARGET_S = 15.0
EPISODE_TIMEOUT_S = 300.0


def _timed(argv: list[str], what: str) -> float:
    """Wall seconds from spawn to exit of ``tamp <argv>``; raises with its output if it fails."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "services.cli", *argv], cwd=REPO, capture_output=True,
                          text=True, timeout=EPISODE_TIMEOUT_S + 60)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{what} exited {done.returncode}: {(done.stdout + done.stderr)[-1500:]}")
    return elapsed


def episode_s(secure: bool = False) -> float:
    """One `tamp up` of demo 1 at full speed on a free port, logging to a temporary file."""
    proto = "tls" if secure else "tcp"
    with tempfile.TemporaryDirectory() as tmp:
        argv = ["up", SCENE, "--speed", "0", "--listen", f"{proto}/127.0.0.1:{free_port()}",
                "--log", str(Path(tmp) / "episode.mcap"), "--timeout", str(EPISODE_TIMEOUT_S)]
        return _timed([*argv, "--secure"] if secure else argv, "tamp up" + (" --secure" if secure else ""))


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Rows {name, value, unit, baseline, ratio} for `tamp bench` (medians; plain and secure interleaved)."""
    repeats = 1 if quick else 3
    offline_runs: list[float] = []
    plain_runs: list[float] = []
    secure_runs: list[float] = []
    for _ in range(repeats):  # interleaved, so a busy neighbour slows all kinds alike
        offline_runs.append(_timed(["plan", SCENE], "tamp plan"))
        plain_runs.append(episode_s())
        if not quick:
            secure_runs.append(episode_s(secure=True))
    offline, plain = statistics.median(offline_runs), statistics.median(plain_runs)
    rows: list[dict[str, Any]] = [
        {"name": "demo1 episode (tamp up --speed 0)", "value": plain, "unit": "s", "baseline": offline,
         "baseline_name": "tamp plan offline", "ratio": plain / offline},
        {"name": "demo1 episode vs target", "value": plain, "unit": "s", "baseline": TARGET_S,
         "baseline_name": "15 s target", "ratio": plain / TARGET_S, "target": "ratio < 1"},
    ]
    if secure_runs:
        secure = statistics.median(secure_runs)
        rows.append({"name": "demo1 episode --secure", "value": secure, "unit": "s", "baseline": plain,
                     "baseline_name": "plain episode", "ratio": secure / plain})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    standalone_arguments(parser, "one plain episode, no --secure one")
    args = parser.parse_args()
    report("episode", run(quick=args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
