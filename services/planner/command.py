"""`tamp plan`: plan a scene offline in one process (symbolic plan + motion feasibility loop).

Exit codes: 0 solved, 1 infeasible, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from services.kernel.messages import MotionReply, MotionRequest
from services.kernel.scene import Scene
from services.kernel.scene_loader import load_scene
from services.planner.deadlines import DeadlineResult
from services.planner.feasibility import DEFAULT_MODE, MODES, FeasibilityResult, motion_check, plan_feasible
from services.planner.solver import SolverError


def register(subparsers: Any) -> None:
    """Add the `plan` sub-command."""
    parser = subparsers.add_parser("plan", help="plan a scene offline (symbolic plan + motion check)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene", metavar="SCENE", help="scene file (JSON)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of steps")
    parser.add_argument("--pddl-dir", metavar="DIR",
                        help="write domain.pddl and problem.pddl (final iteration)")
    parser.add_argument("--mode", "--feasibility", dest="mode", choices=MODES, default=DEFAULT_MODE,
                        help=f"feasibility feedback (default: {DEFAULT_MODE}; paper: the paper's man_disable pairs)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the motion sampling (default 0)")
    parser.add_argument("--max-iterations", type=int, default=10, help="bound of the feasibility loop")
    parser.add_argument("--no-motion", action="store_true", help="symbolic planning only, no motion check")
    parser.add_argument("--plot", metavar="OUT.png", help="draw the plan's motions")
    parser.add_argument("--explain", metavar="OUT.png",
                        help="draw why each rejected step failed (with --json: also as data, key 'explain')")
    parser.set_defaults(func=run_plan)


def run_plan(args: argparse.Namespace) -> int:
    """The `tamp plan` command; returns the exit code."""
    scene = load_scene(args.scene)
    if args.max_iterations < 1:
        print("error: --max-iterations must be >= 1", file=sys.stderr)
        return 2
    for flag, out_png in (("--plot", args.plot), ("--explain", args.explain)):
        if out_png and not Path(out_png).resolve().parent.is_dir():
            print(f"error: {flag} {out_png}: no such folder", file=sys.stderr)
            return 2
    rejected: list[MotionReply] = []
    check = None
    if not args.no_motion:
        # imported here: the motion planner (FCL, scipy's qhull, trimesh) is half a second of start-up,
        # which a bad scene file or --no-motion need not wait for
        from services.motion.motion_planner import plan_motion

        check = motion_check(_recording(rejected, plan_motion) if args.explain else plan_motion)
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
    explained = _explain(scene, rejected, args.explain) if args.explain else None
    if args.json:
        doc = result_to_json(result, motion_checked=check is not None)
        if explained is not None:
            doc["explain"] = explained
        print(json.dumps(doc, indent=2))
    else:
        _print_human(result, motion_checked=check is not None)
    return 0 if result.status == "solved" else 1


def result_to_json(result: FeasibilityResult, motion_checked: bool) -> dict[str, Any]:
    """The --json document: status, cost, plan, iterations, constraints, motions, reason, deadlines."""
    return {
        "status": result.status,
        "cost": result.cost,
        "plan": [str(step) for step in result.plan],
        "iterations": [
            {"plan": [str(step) for step in it.plan], "feasible": it.feasible, "failed_step": it.failed_step,
             "reason": it.reason, "constraint": it.constraint}
            for it in result.iterations
        ],
        "constraints": result.constraints,
        "motions": [
            {"step": str(r.step), "pre_arm": [list(p) for p in r.trajectory.pre_arm],
             "base": [list(p) for p in r.trajectory.base], "arm": [list(p) for p in r.trajectory.arm],
             "gripper": r.trajectory.gripper_m, "gripper_first": r.trajectory.gripper_first,
             "duration_s": r.duration_s,
             **({"moved": {o.name: list(o.pose.position) for o in r.moved}} if r.moved else {})}
            for r in result.motions
        ],
        "motion_checked": motion_checked,
        "reason": result.reason,
        "deadlines": [deadline_json(d) for d in result.deadlines],
    }


def deadline_json(result: DeadlineResult) -> dict[str, Any]:
    """One deadline of the returned plan: its literal, its bound(s), and when the plan meets it."""
    doc: dict[str, Any] = {"literal": result.literal}
    if result.steps is not None:
        doc["steps"] = result.steps
    if result.seconds is not None:
        doc["seconds"] = result.seconds
    return {**doc, "met_at_step": result.met_at_step, "met_at_s": result.met_at_s}


def _print_human(result: FeasibilityResult, motion_checked: bool) -> None:
    for it in result.iterations:
        if not it.feasible and it.failed_step is not None:
            print(f"# rejected: step {it.failed_step + 1} '{it.plan[it.failed_step]}': {it.reason} "
                  f"-> {' '.join(it.constraint or [])}", file=sys.stderr)
    if not motion_checked:
        print("# motion check unavailable: symbolic plan only", file=sys.stderr)
    if result.status == "solved":
        for step in result.plan:
            print(step)
        print(f"# cost {result.cost}, {len(result.iterations)} iteration(s)", file=sys.stderr)
        for deadline in result.deadlines:
            print(f"# {deadline.describe()}", file=sys.stderr)
    else:
        print(f"infeasible: {result.reason}")


def _recording(rejected: list[MotionReply], plan_motion: Callable[[MotionRequest], MotionReply]
               ) -> Callable[[MotionRequest], MotionReply]:
    """plan_motion, keeping every infeasible reply (once per step and start pose) for --explain."""
    seen: set[tuple[str, float, float, float]] = set()

    def plan(request: MotionRequest) -> MotionReply:
        reply = plan_motion(request)
        robot = request.world.robot
        key = (str(request.step), robot.x, robot.y, robot.theta)
        if not reply.feasible and key not in seen:
            seen.add(key)
            rejected.append(reply)
        return reply

    return plan


def _explain(scene: Scene, rejected: list[MotionReply], out_png: str) -> list[dict[str, Any]]:
    """Draw --explain's picture; the data it drew, for --json."""
    from services.motion.explain import explain_rejection
    from services.motion.explain_plot import plot_explain  # matplotlib: imported only when asked for

    infos = [explain_rejection(reply) for reply in rejected]
    plot_explain(scene, list(zip(rejected, infos, strict=True)), out_png)
    return infos


def _plot(scene: Scene, result: FeasibilityResult, out_png: str) -> None:
    from services.motion.plot import plot_plan  # matplotlib: imported only when a plot is asked for

    plot_plan(scene, result.motions, out_png)
