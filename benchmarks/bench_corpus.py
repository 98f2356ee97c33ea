"""The corpus: kitchens nobody tuned for, planned in the default mode and judged by the reference.

    python benchmarks/bench_corpus.py [--json PATH] [--quick] [--count N] [--seed S] [--jobs J]

Scenes are `tamp corpus` scenes (services/corpus/generator.py), seeds S .. S+N-1 (200 from
0 by default; --quick: 20). Each is planned with `tamp plan`'s loop (default mode, seed 0,
10 iterations). Every step the motion planner called infeasible, in any iteration, is
given to the exhaustive reference (tests/reference/exhaustive.py): a clear configuration
it finds is a false "infeasible". Every motion the planner returned is replayed by the
independent box checker: a collision or joint limit there is a false "feasible".

Rows: scenes solved (of N), false infeasible, false feasible, rejected steps the reference
confirmed, rejected steps it does not model (no base path; grip, do, cease, push), planning time per scene
(median, max; the reference's time is not counted). No baseline: the figures are absolute.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.bench import report, standalone_arguments  # noqa: E402

COUNT, QUICK_COUNT = 200, 20
JOBS = 2


def plan_scene(seed: int) -> dict[str, Any]:
    """Plan corpus scene ``seed`` and judge every motion verdict; a dict of what was found."""
    from services.corpus.generator import corpus_scene
    from services.kernel.scene_loader import scene_from_dict
    from services.motion.motion_planner import plan_motion
    from services.planner.feasibility import motion_check, plan_feasible
    from tests.reference.exhaustive import false_feasible, judge_infeasible

    scene = scene_from_dict(corpus_scene(seed), source=f"corpus seed {seed}")
    replies: list[Any] = []

    def recorded(request: Any) -> Any:
        reply = plan_motion(request)
        replies.append(reply)
        return reply

    start = time.perf_counter()
    result = plan_feasible(scene, motion_check(recorded), max_iterations=10, seed=0)
    seconds = time.perf_counter() - start
    out: dict[str, Any] = {"seed": seed, "status": result.status, "seconds": seconds, "reason": result.reason,
                           "false_infeasible": [], "false_feasible": [], "confirmed": 0, "unchecked": 0}
    out["reference_errors"] = []
    for reply in replies:
        try:
            _judge(reply, out, false_feasible, judge_infeasible)
        except Exception as exc:  # a reference that cannot judge is a result to report, not a crash
            out["reference_errors"].append(f"{reply.step}: {type(exc).__name__}: {exc}")
    return out


def _judge(reply: Any, out: dict[str, Any], false_feasible: Any, judge_infeasible: Any) -> None:
    """The reference's word on one motion reply, added to ``out``."""
    if reply.feasible:
        problems = false_feasible(reply)
        if problems:
            out["false_feasible"].append(f"{reply.step}: {problems[0]}")
        return
    verdict = judge_infeasible(reply.request, reply.stage)
    if verdict == "false_infeasible":
        out["false_infeasible"].append(f"{reply.step}: {reply.reason}")
    else:
        out[verdict] += 1


def corpus_results(count: int, seed: int, jobs: int, log: Path | None = None) -> list[dict[str, Any]]:
    """plan_scene for every seed, in ``jobs`` processes (each scene is independent and seeded); each
    result is printed as it arrives (and appended to ``log`` as a JSON line)."""
    seeds = list(range(seed, seed + count))
    results = []
    with ProcessPoolExecutor(max(jobs, 1)) as pool:
        for result in pool.map(plan_scene, seeds):
            results.append(result)
            print(f"corpus seed {result['seed']}: {result['status']} {result['seconds']:.1f} s"
                  f"{' ' + result['reason'] if result['reason'] else ''}", file=sys.stderr, flush=True)
            if log is not None:
                with log.open("a") as f:
                    f.write(json.dumps(result) + "\n")
    return results


def rows_of(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The benchmark's rows from the per-scene results."""
    n = len(results)
    times = [r["seconds"] for r in results]
    solved = sum(r["status"] == "solved" for r in results)
    unsolved = [r["seed"] for r in results if r["status"] != "solved"]
    false_inf = [f"seed {r['seed']}: {x}" for r in results for x in r["false_infeasible"]]
    false_feas = [f"seed {r['seed']}: {x}" for r in results for x in r["false_feasible"]]
    return [
        {"name": "scenes solved", "value": solved, "unit": f"of {n}", "ratio": solved / n if n else None,
         "unsolved_seeds": unsolved},
        {"name": "false infeasible (reference found a clear configuration)", "value": len(false_inf),
         "unit": "steps", "details": false_inf},
        {"name": "false feasible (motion collides or leaves the limits)", "value": len(false_feas),
         "unit": "motions", "details": false_feas},
        {"name": "infeasible steps confirmed by the reference", "value": sum(r["confirmed"] for r in results),
         "unit": "steps"},
        {"name": "infeasible steps not judged (no base path; grip, do, cease, push)", "unit": "steps",
         "value": sum(r["unchecked"] for r in results)},
        {"name": "replies the reference could not judge (errors)", "unit": "replies",
         "value": sum(len(r.get("reference_errors", [])) for r in results),
         "details": [f"seed {r['seed']}: {x}" for r in results for x in r.get("reference_errors", [])]},
        {"name": "planning time per scene, median", "value": statistics.median(times) if times else None,
         "unit": "s"},
        {"name": "planning time per scene, max", "value": max(times) if times else None, "unit": "s"},
    ]


def run(quick: bool = False, count: int | None = None, seed: int = 0, jobs: int = JOBS,
        log: Path | None = None) -> list[dict[str, Any]]:
    """`tamp bench --only corpus`: N seeded corpus scenes (20 with --quick)."""
    return rows_of(corpus_results(count or (QUICK_COUNT if quick else COUNT), seed, jobs, log))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    standalone_arguments(parser, f"{QUICK_COUNT} scenes instead of {COUNT}")
    parser.add_argument("--count", type=int, help="how many scenes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first scene")
    parser.add_argument("--jobs", type=int, default=JOBS, help="processes")
    parser.add_argument("--log", type=Path, help="append each scene's result to this file (JSON lines)")
    args = parser.parse_args()
    report("corpus", run(args.quick, args.count, args.seed, args.jobs, args.log), args.json)


if __name__ == "__main__":
    main()
