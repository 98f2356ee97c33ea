"""Why a step was rejected, as data (`tamp plan --json --explain`) and as a picture (`--explain OUT.png`).

A verdict such as "lift 1.44 m outside [0, 1.1]" or "lowering hits spoon" is exact but hard
to act on. For each rejected step this module recomputes, from the motion request the planner
was given: where the end effector had to go (the target point, a container's volume), the lift
height that needs, the best base poses the planner tried (those whose end configuration is
least out of the joints' ranges, nearest the target first), the arm's sweep from the best one
(tucked at the travel height, raised, extended, lowered: GENERATEARMWP's shape), and what
failed: the colliding pair (arm or held tool, and the object) or the joint out of range.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible
from services.kernel.messages import BaseState, MotionReply
from services.motion.arm import aim, reach_range_m, robot_queries, tool_queries
from services.motion.base_lattice import lattice_positions
from services.motion.primitives import step_target
from services.motion.roadmap import reachable_region
from services.motion.snapshot import Snapshot
from services.motion.world_model import cached_world

CANDIDATES = 5
"""How many of the tried base poses an explanation shows."""


def _overshoot(z: float, d: float) -> float:
    """How far (m) a lift/extension pair is outside the joints' ranges (0 within them)."""
    return (max(st.LIFT_MIN_M - z, 0.0, z - st.LIFT_MAX_M)
            + max(st.ARM_MIN_M - d, 0.0, d - st.ARM_MAX_M))


def _candidates(reply: MotionReply, snap: Snapshot, tip: np.ndarray, goal: np.ndarray) -> list[dict[str, Any]]:
    """The tried base poses with the joints each needs, least out of range first (then nearest)."""
    poses = list(dict.fromkeys((round(x, 4), round(y, 4)) for x, y, _ in reply.samples))
    if not poses:  # rejected before any base pose was tried (a lift limit): the lattice in reach
        lo, hi = reach_range_m(tip)
        floor = reachable_region(snap.derived.free_space, (snap.base.x, snap.base.y))
        lattice = lattice_positions(floor, goal, (lo, hi), (float(goal[0]), float(goal[1])))
        poses = [(round(float(x), 4), round(float(y), 4)) for x, y in lattice]
    out = []
    for x, y in poses:
        aimed = aim(BaseState(x, y, 0.0), tip, goal)
        if aimed is None:
            continue
        theta, z, d = aimed
        out.append({"x": x, "y": y, "theta": round(theta, 4), "lift_m": round(z, 4), "extension_m": round(d, 4),
                    "out_of_range_m": round(_overshoot(z, d), 4),
                    "distance_m": round(math.hypot(goal[0] - x, goal[1] - y), 4)})
    out.sort(key=lambda c: (c["out_of_range_m"], c["distance_m"], c["x"], c["y"]))
    return out[:CANDIDATES]


def _sweep(travel_m: float, best: dict[str, Any]) -> list[list[float]]:
    """GENERATEARMWP's shape from the best pose: [lift, extension] tucked, raised, extended, lowered."""
    z, d = best["lift_m"], best["extension_m"]
    z_up = max(z, travel_m)
    return [[round(travel_m, 4), 0.0], [round(z_up, 4), 0.0], [round(z_up, 4), d], [z, d]]


def _failure(reply: MotionReply, lift_needed: float) -> dict[str, Any]:
    """What failed: the colliding pair or the joint out of range, as the verdict names it."""
    out: dict[str, Any] = {"stage": reply.stage, "reason": reply.reason, "pair": None, "limit": None}
    if reply.stage == "joint_limit" or not st.LIFT_MIN_M <= lift_needed <= st.LIFT_MAX_M:
        out["limit"] = {"joint": "lift", "needed_m": round(lift_needed, 4), "range_m": [st.LIFT_MIN_M, st.LIFT_MAX_M]}
    elif reply.stage in ("arm_collision", "drive", "retract") and reply.object:
        out["pair"] = ["arm", reply.object]
    elif reply.stage == "reach":
        out["limit"] = {"joint": "extension", "range_m": [st.ARM_MIN_M, st.ARM_MAX_M]}
    return out


def explain_rejection(reply: MotionReply) -> dict[str, Any]:
    """The data of one rejected step (JSON-ready): target, lift needed, best candidates, sweep, failure."""
    request = reply.request
    assert request is not None and not reply.feasible
    out: dict[str, Any] = {"step": str(reply.step), "start": [request.world.robot.x, request.world.robot.y,
                                                              request.world.robot.theta]}
    snap = Snapshot(request, cached_world(request.world))
    try:
        target, case = step_target(snap, reply.step) if reply.step.kind in ("gofromto", "move") else (None, "")
        carried = snap.carried()
    except StepInfeasible:
        target, carried = None, None
    tip = carried.tip_m if carried is not None else np.zeros(3)
    if target is None:
        out.update(_failure(reply, st.LIFT_MIN_M))
        return out | {"target": None, "candidates": [], "sweep": []}
    goal = target.preferred
    lift_needed = float(goal[2]) - st.GRIPPER_Z_OFFSET_M - float(tip[2])
    candidates = _candidates(reply, snap, tip, goal)
    out.update({"case": case, "target": [round(float(v), 4) for v in goal], "target_name": target.name,
                "region": target.region is not None, "lift_needed_m": round(lift_needed, 4),
                "tip_offset_m": [round(float(v), 4) for v in tip], "candidates": candidates,
                "sweep": _sweep(request.world.arm.lift_m, candidates[0]) if candidates else []})
    out.update(_failure(reply, lift_needed))
    if out["pair"] and candidates and carried is not None:
        out["pair"][0] = _hitter(snap, carried, candidates[0], out["sweep"], out["pair"][1])
    return out


def _hitter(snap: Snapshot, carried: Any, best: dict[str, Any], sweep: list[list[float]], obstacle: str) -> str:
    """Which moving part meets ``obstacle`` along the best sweep: "arm" (tube or gripper) or the held tool."""
    world = snap.derived.collision
    base = BaseState(best["x"], best["y"], best["theta"])
    for a, b in zip(sweep, sweep[1:], strict=False):
        if world.first_hit(robot_queries(base, tuple(a), tuple(b), aperture_m=carried.aperture_m), frozenset(),
                           only=obstacle):
            return "arm"
        tools = tool_queries(base, carried, tuple(a), tuple(b))
        if tools and world.first_hit(tools, frozenset(), only=obstacle):
            return carried.name
    return "arm"
