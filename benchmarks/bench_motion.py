"""Motion planner speed: GENERATEARMWP, full primitives, and demo 1's whole motion check.

    python benchmarks/bench_motion.py [--json PATH] [--quick]

Rows {name, value, unit, baseline, ratio}. arm_waypoints rows: the baseline is the same
search with every segment checked by static configurations every 1 cm (brute force)
instead of one swept volume, and every height of the lift search checked (no skipping).
Primitive rows: values are medians of warm calls: the world
snapshot was seen before, so FCL obstacles, the free-space alley and its roadmap come
from the cache (what the feasibility loop sees: every plan iteration re-checks the same
world). The baseline is the same call made cold (cache cleared first, so the world is
derived again), measured in the same run; ratio = baseline / value (higher: the cache
helps more). Targets: arm waypoints <= 2 ms, a full primitive <= 20 ms, demo 1's 7 steps
<= 150 ms.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from services.bench import report, standalone_arguments  # noqa: E402
from services.kernel import messages as m  # noqa: E402
from services.kernel.scene_loader import load_scene, scene_from_dict  # noqa: E402
from services.kernel.step import Step  # noqa: E402
from services.kernel.stretch import gripper_position  # noqa: E402
from services.motion import arm as arm_module  # noqa: E402
from services.motion.arm import arm_waypoints  # noqa: E402
from services.motion.motion_planner import plan_motion  # noqa: E402
from services.motion.world_model import cached_world, clear_cache  # noqa: E402
from services.planner.sim_state import SimState  # noqa: E402
from tests.reference.lift_scan import scan_clear_height  # noqa: E402

DEMOS = {
    "demo1": (
        "soup_demo1.json",
        [
            "gofromto idle loc1 ladle loc1",
            "grip ladle loc1",
            "move ladle loc1 pot loc1",
            "do_liquid ladle loc1 pot loc1",
            "move ladle loc1 bowl loc1",
            "cease_liquid ladle loc1 bowl loc1",
            "ungrip ladle",
        ],
    ),
    "demo2": ("soup_demo2.json", ["gofromto idle loc1 ladle loc1"]),
    "demo3": ("soup_demo3.json", ["gofromto idle loc1 cup loc1"]),
}


def generated_scene(n_obstacles: int, seed: int = 0) -> dict[str, Any]:
    """A 10 x 10 m room with n box obstacles (tables, cabinets) on a grid with jitter, a cup on one table."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n_obstacles)))
    pitch = 9.0 / side
    objects = []
    for k in range(n_obstacles):
        i, j = divmod(k, side)
        x, y = (
            1.0 + pitch * (i + 0.5) + rng.uniform(-0.2, 0.2),
            1.0 + pitch * (j + 0.5) + rng.uniform(-0.2, 0.2),
        )
        length, width = rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.7)
        objects.append(
            {
                "name": f"obstacle{k:02d}",
                "pose": {"position": [x, y, 0.0], "rpy": [0, 0, rng.uniform(0, 1.5)]},
                "properties": {
                    "length": length,
                    "width": width,
                    "height": rng.uniform(0.4, 1.0),
                    "mass": 30.0,
                },
            }
        )
    target = objects[n_obstacles // 2]
    tx, ty, _ = target["pose"]["position"]
    objects.append(
        {
            "name": "cup",
            "pose": {"position": [tx, ty, target["properties"]["height"]]},
            "properties": {"length": 0.06, "width": 0.06, "height": 0.1, "mass": 0.2},
            "affordances": [{"name": "liquid", "manipulation": {"obj_pose": [0, 0, 0.04]}}],
        }
    )
    return {
        "name": f"generated{n_obstacles}",
        "robot": {"pose": {"x": 0.5, "y": 0.5, "theta": 0.0}},
        "environment": {"boundary": [[0, 0], [11, 0], [11, 11], [0, 11]]},
        "objects": objects,
        "task": {"goal": ["has_liquid(cup)"]},
    }


def _median_ms(fn: Callable[[], Any], repeats: int, before: Callable[[], Any] | None = None) -> float:
    times = []
    for _ in range(repeats):
        if before is not None:
            before()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1000


def _row(name: str, value: float, baseline: float | None, unit: str = "ms") -> dict[str, Any]:
    return {
        "name": name,
        "value": value,
        "unit": unit,
        "baseline": baseline,
        "ratio": (baseline / value) if baseline is not None and value > 0 else None,
    }


def _chain(world: m.MotionWorld, steps: list[str]) -> list[m.MotionReply]:
    """Each step planned from the world the previous ones leave, as the feasibility loop does."""
    replies = []
    sim = SimState.from_world(world)
    for i, step in enumerate(map(Step.parse, steps)):
        reply = plan_motion(
            m.MotionRequest(request_id=str(i), step=step, mode="simulate", seed=i, world=world)
        )
        replies.append(reply)
        sim.apply(step, reply)
        world = sim.to_motion_world(world.scene)
    return replies


def _arm_call(reply: m.MotionReply) -> Callable[[], Any]:
    """The last GENERATEARMWP of a gofromto: from its chosen base position to its goal."""
    req = reply.request
    assert req is not None and reply.end_robot is not None and reply.end_arm is not None
    end = reply.end_robot
    goal = gripper_position(end, reply.end_arm.lift_m, reply.end_arm.extension_m)
    start = reply.trajectory.pre_arm[-1] if reply.trajectory.pre_arm else (req.world.arm.lift_m, 0.0)
    base = m.BaseState(end.x, end.y, req.world.robot.theta)
    target = req.step.target
    world = req.world
    return lambda: arm_waypoints(
        base, np.zeros(3), goal, cached_world(world).collision, "reach", start_arm=start, target=target
    )


def _discrete_segment_hit(world, base, a, b, carried, exclude, tip_only=None):
    """Brute-force baseline: test static configurations every 1 cm along the segment (no swept volumes)."""
    n = max(1, int(np.ceil(max(abs(b[0] - a[0]), abs(b[1] - a[1])) / 0.01)))
    for i in range(n + 1):
        c = (a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n)
        hit = _swept_segment_hit(world, base, c, c, carried, exclude, tip_only)
        if hit:
            return hit
    return None


def _brute_force(fn: Callable[[], Any]) -> Callable[[], Any]:
    def run_it() -> Any:
        arm_module.segment_hit = _discrete_segment_hit
        arm_module.clear_height = scan_clear_height
        try:
            return fn()
        finally:
            arm_module.segment_hit = _swept_segment_hit
            arm_module.clear_height = _skipping_clear_height

    return run_it


_swept_segment_hit = arm_module.segment_hit
_skipping_clear_height = arm_module.clear_height


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Measure and return the rows (see module docstring)."""
    repeats = 5 if quick else 25
    cold_repeats = 3 if quick else 7
    rows: list[dict[str, Any]] = []
    worlds: dict[str, tuple[m.MotionWorld, list[str]]] = {}
    for label, (fname, steps) in DEMOS.items():
        path = ROOT / "scenes" / fname
        if path.exists():
            scene = load_scene(path)
            worlds[label] = (SimState.initial(scene).to_motion_world(scene), steps)
    gen = scene_from_dict(generated_scene(30), source="generated30")
    worlds["30 obstacles"] = (SimState.initial(gen).to_motion_world(gen),
                              ["gofromto idle loc1 cup loc1"])

    for label, (world, steps) in worlds.items():
        first = _chain(world, steps[:1])[0]
        if not first.feasible:
            rows.append(_row(f"{label}: {steps[0]} INFEASIBLE ({first.stage})", float("nan"), None))
            continue
        arm = _arm_call(first)
        swept = _median_ms(arm, repeats * 4)
        brute = _median_ms(_brute_force(arm), repeats)
        rows.append(_row(f"{label}: arm_waypoints (baseline: 1 cm static checks)", swept, brute))
        req = first.request
        assert req is not None
        warm = _median_ms(lambda r=req: plan_motion(r), repeats)
        cold = _median_ms(lambda r=req: plan_motion(r), cold_repeats, before=clear_cache)
        rows.append(_row(f"{label}: primitive '{steps[0]}'", warm, cold))
    if "demo1" in worlds:
        world, steps = worlds["demo1"]
        warm = _median_ms(lambda: _chain(world, steps), max(3, repeats // 5))
        cold = _median_ms(lambda: _chain(world, steps), cold_repeats, before=clear_cache)
        replies = _chain(world, steps)
        feasible = all(r.feasible for r in replies)
        per_step = [(_median_ms(lambda r=r: plan_motion(r.request), repeats), r.step) for r in replies]
        slowest_ms, slowest = max(per_step)
        rows.append(_row(f"demo1: slowest step '{slowest}'", slowest_ms, None))
        rows.append(
            _row(f"demo1: all {len(steps)} steps ({'feasible' if feasible else 'INFEASIBLE'})", warm, cold)
        )
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    standalone_arguments(parser, "fewer repeats")
    args = parser.parse_args()
    report("motion", run(quick=args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
