"""The paper's lift search as first written: every Z_STEP_M from the goal's height up, no height skipped.

services/motion/arm.py:clear_height finds the same answer with fewer checks; this is what it is tested
against (tests/motion/test_lift_search.py) and benchmarked against (benchmarks/bench_motion.py). Each
segment goes through ``arm.segment_hit`` looked up at call time, so the benchmark's brute-force segment
check, patched in there, applies here too.
"""

from __future__ import annotations

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.motion import arm
from services.motion.arm import ArmResult, Carried
from services.motion.collision import CollisionWorld


def scan_clear_height(world: CollisionWorld, turned: BaseState, start_arm: tuple[float, float], z_goal: float,
                      d_goal: float, carried: Carried | None, exclude: frozenset[str],
                      rise_base: BaseState | None, rise_memo: dict | None = None) -> float | ArmResult:
    """clear_height's answer by scanning every height (rise_memo is accepted and not used)."""
    z0, d0 = start_arm
    first, z = "", z_goal
    while z <= st.LIFT_MAX_M + 1e-9:
        hit = arm.segment_hit(world, turned, (z, d0), (z, d_goal), carried, exclude) or \
            arm.segment_hit(world, rise_base or turned, (z0, d0), (z, d0), carried, exclude)
        if hit is None:
            return z
        first = first or hit
        z = round(z + arm.Z_STEP_M, 6)
    return ArmResult(False, [], f"no lift height up to {st.LIFT_MAX_M} m lets the arm extend without hitting "
                     f"{first}", turned.theta, "arm_collision", first)
