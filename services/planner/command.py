"""`tamp plan`: plan a scene offline in one process (symbolic plan + motion feasibility loop).

Exit codes: 0 solved, 1 infeasible, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from services.planner.feasibility import MODES, FeasibilityResult, motion_check, plan_feasible
from services.planner.solver import SolverError
from services.scene.load import SceneError, load_scene
from services.scene.model import Scene


def register(subparsers: Any) -> None:
    """Add the `plan` sub-command."""
    parser = subparsers.add_parser("plan", help="plan a scene offline (symbolic plan + motion check)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene", metavar="SCENE", help="scene file (JSON)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of steps")
    parser.add_argument("--pddl-dir", metavar="DIR",
                        help="write domain.pddl and problem.pddl (final iteration)")
    parser.add_argument("--mode", "--feasibility", dest="mode", choices=MODES, default="paper",
                        help="feasibility loop (default: paper)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the motion sampling (default 0)")
    parser.add_argument("--max-iterations", type=int, default=10, help="bound of the feasibility loop")
    parser.add_argument("--no-motion", action="store_true", help="symbolic planning only, no motion check")
    parser.add_argument("--plot", metavar="OUT.png", help="draw the plan's motions (needs services.motion)")
    parser.set_defaults(func=run_plan)


def load_plan_motion() -> Any:
    """The motion library's pure planner, or None while services.motion.primitives does not exist."""
    try:
        from services.motion.primitives import plan_motion
    except ModuleNotFoundError as exc:
        if exc.name in ("services.motion.primitives", "services.motion"):
            return None
        raise
    return plan_motion


def run_plan(args: argparse.Namespace) -> int:
    """The `tamp plan` command; returns the exit code."""
    try:
        scene = load_scene(args.scene)
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.max_iterations < 1:
        print("error: --max-iterations must be >= 1", file=sys.stderr)
        return 2
    plan_motion = None if args.no_motion else load_plan_motion()
    check = motion_check(plan_motion) if plan_motion is not None else None
    try:
        result = plan_feasible(scene, check, mode=args.mode, max_iterations=args.max_iterations,
                               seed=args.seed)
    except SolverError as exc:
        print(f"error: {args.scene}: planner failed: {exc}", file=sys.stderr)
        return 2
    if args.pddl_dir:
        out = Path(args.pddl_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "domain.pddl").write_text(result.domain)
        (out / "problem.pddl").write_text(result.problem)
    if args.plot:
        _plot(scene, result, args.plot)
    if args.json:
        print(json.dumps(result_to_json(result, motion_checked=check is not None), indent=2))
    else:
        _print_human(result, motion_checked=check is not None)
    return 0 if result.status == "solved" else 1


def result_to_json(result: FeasibilityResult, motion_checked: bool) -> dict[str, Any]:
    """The --json document: status, cost, plan, iterations, constraints, motions, reason."""
    return {
        "status": result.status,
        "cost": result.cost,
        "plan": result.plan,
        "iterations": [
            {"plan": it.plan, "feasible": it.feasible, "failed_step": it.failed_step, "reason": it.reason,
             "constraint": it.constraint}
            for it in result.iterations
        ],
        "constraints": result.constraints,
        "motions": [
            {"step": r.step, "pre_arm": [list(p) for p in r.trajectory.pre_arm],
             "base": [list(p) for p in r.trajectory.base], "arm": [list(p) for p in r.trajectory.arm],
             "gripper": r.trajectory.gripper_m, "gripper_first": r.trajectory.gripper_first}
            for r in result.motions
        ],
        "motion_checked": motion_checked,
        "reason": result.reason,
    }


def _print_human(result: FeasibilityResult, motion_checked: bool) -> None:
    for it in result.iterations:
        if not it.feasible and it.failed_step is not None:
            print(f"# rejected: step {it.failed_step + 1} {it.plan[it.failed_step]!r}: {it.reason} "
                  f"-> {' '.join(it.constraint or [])}", file=sys.stderr)
    if not motion_checked:
        print("# motion check unavailable: symbolic plan only", file=sys.stderr)
    if result.status == "solved":
        for step in result.plan:
            print(step)
        print(f"# cost {result.cost}, {len(result.iterations)} iteration(s)", file=sys.stderr)
    else:
        print(f"infeasible: {result.reason}")


def _plot(scene: Scene, result: FeasibilityResult, out_png: str) -> None:
    try:
        from services.motion.plot import plot_plan
    except ModuleNotFoundError:
        print("warning: --plot needs services.motion.plot, which is not available", file=sys.stderr)
        return
    plot_plan(scene, result.motions, out_png)
