"""Planning speed: warm solver vs the stock Fast Downward driver, and growth with scene size.

    python benchmarks/bench_planning.py [--json PATH] [--quick]

Rows {name, value, unit, baseline, ratio}: for demo 1 the baseline is one cold
`fast-downward.py` run on the same PDDL files in the same run (ratio = cold /
warm, higher is better); the scaling rows have no baseline. Generated scenes
have N objects in thirds of tools (carryable), sources (have the affordance,
too heavy) and receivers, over four affordance kinds, one affordance each.
The planner drops objects whose affordances the goal does not mention
(``problem_pddl(prune=True)``, what ``Planner`` does); the largest size is also
measured without that pruning.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.bench import report, standalone_arguments  # noqa: E402
from services.kernel.scene_loader import load_scene, scene_from_dict  # noqa: E402
from services.planner.pddl import domain_pddl, problem_pddl  # noqa: E402
from services.planner.solver import WarmSolver, solve_cold_cli  # noqa: E402

KINDS = ("liquid", "powder", "water", "sauce")


def generated_scene(n_objects: int) -> Any:
    """A room of n objects laid out on a grid; goal: the first receiver gets liquid."""
    objects = []
    side = int(n_objects**0.5) + 1
    for i in range(n_objects):
        kind = KINDS[(i // 3) % len(KINDS)]
        role = i % 3
        x, y = 0.5 + 9.0 * (i % side) / side, 0.5 + 9.0 * (i // side) / side
        tool = role == 0
        objects.append({
            "name": f"o{i:03d}",
            "pose": {"position": [x, y, 0.6]},
            "properties": {"length": 0.2 if tool else 0.3, "width": 0.03 if tool else 0.3, "height": 0.1,
                           "mass": 0.1 if tool else 2.0},
            "shape": "box" if tool else "container",
            "affordances": [{"name": kind, "able": role != 1, "has": role == 1}],
        })
    return scene_from_dict({
        "name": f"generated-{n_objects}",
        "robot": {"pose": {"x": 0.1, "y": 0.1}},
        "environment": {"boundary": [[0, 0], [10, 0], [10, 10], [0, 10]]},
        "objects": objects,
        "task": {"goal": ["has_liquid(o002)", "not is_robot_carrying"]},
    }, source="generated")


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Measure and return the rows (see module docstring)."""
    solver = WarmSolver()
    scene = load_scene(ROOT / "scenes" / "soup_demo1.json")
    domain, problem = domain_pddl(scene), problem_pddl(scene)
    solver.solve(domain, problem)  # first call loads the binary into the page cache
    rounds = 3 if quick else 7
    warm_times: list[float] = []
    cold_times: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        d, p = Path(tmp) / "domain.pddl", Path(tmp) / "problem.pddl"
        d.write_text(domain)
        p.write_text(problem)
        # interleaved, three warm solves to one cold: this machine's speed drifts by a third over seconds,
        # and a ratio of two blocks measured one after the other measured the drift as much as the solvers
        for _ in range(rounds):
            warm_times += [_median_time(lambda: solver.solve(domain, problem), 1) for _ in range(3)]
            cold_times.append(_median_time(lambda: solve_cold_cli(d, p), 1))
    warm, cold = statistics.median(warm_times), statistics.median(cold_times)
    rows = [{"name": "demo1 plan (warm solver)", "value": warm * 1000, "unit": "ms",
             "baseline": cold * 1000, "ratio": cold / warm}]
    sizes = (5, 10, 20) if quick else (5, 10, 20, 50, 100)
    for prune in (True, False):
        for n in sizes if prune else sizes[-1:]:
            s = generated_scene(n)
            dom, prob = domain_pddl(s), problem_pddl(s, prune=prune)
            result = solver.solve(dom, prob)
            assert result.status == "solved", result.reason
            t = _median_time(lambda dom=dom, prob=prob: solver.solve(dom, prob), 1 if n >= 50 else 3)
            label = f"plan {n} objects" + ("" if prune else ", no pruning")
            rows.append({"name": f"{label} ({len(result.plan)} steps)", "value": t * 1000, "unit": "ms",
                         "baseline": None, "ratio": None})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    standalone_arguments(parser, "fewer repeats and sizes")
    args = parser.parse_args()
    report("planning", run(quick=args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
