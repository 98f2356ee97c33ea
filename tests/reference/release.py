"""A reference for letting go: every rise height, in the planner's collision world and the box checker's.

``ungrip OBJ`` opens the gripper, rises (at least GRIP_LIFT_M, the fingers sliding up along the
released object) and retracts. The motion planner scans rise heights at 1 cm; when none works it
calls the step infeasible. This module tries every height at RISE_STEP_M, from the least rise to
the lift's top: the rise (the released object exempt; what the arm at rest is already within the
clearance of checked without the clearance, as the planner's rule for rising off a grasp) and the
retract, in the same FCL world with the same 1 cm clearance. A height clear there is replayed, as
the trajectory the robot bridge would run, by the independent box checker of
tests/motion/checker.py; only a height both pass is a false "infeasible".

The box checker alone (no clearance) would pass releases that clear the object by less than the
planner's margin: those are not errors of the planner, whose verdict is about its margin.
"""

from __future__ import annotations

import numpy as np

from services.kernel import messages as m
from services.kernel import stretch as st
from services.motion.arm import margin_contacts, segment_hit
from services.motion.primitives import GRIP_LIFT_M
from services.motion.world_model import derive_world
from tests.motion.checker import check_reply

RISE_STEP_M = 0.005
"""Spacing of the rise heights tried (half the planner's 1 cm)."""


def release_reply(request: m.MotionRequest, rise_m: float) -> m.MotionReply:
    """The ungrip as a trajectory: open, rise to ``rise_m``, retract (a feasible reply, for the checker)."""
    d0 = request.world.arm.extension_m
    arm = [(rise_m, d0), (rise_m, st.RETRACTED_EXTENSION_M)] if d0 > st.RETRACTED_EXTENSION_M else [(rise_m, d0)]
    trajectory = m.Trajectory(arm=arm, gripper_m=st.GRIPPER_MAX_M, gripper_first=True)
    return m.MotionReply(request_id=request.request_id, step=request.step, feasible=True, trajectory=trajectory,
                         end_robot=request.world.robot,
                         end_arm=m.ArmState(lift_m=rise_m, extension_m=arm[-1][1], gripper_m=st.GRIPPER_MAX_M),
                         request=request)


def find_release(request: m.MotionRequest) -> float | None:
    """A rise height from which the released arm retracts clear in both models, or None."""
    world = request.world
    collision = derive_world(world).collision
    base, name = world.robot, request.step.subject
    z0, d0 = world.arm.lift_m, world.arm.extension_m
    released = frozenset({name})
    unbloated = margin_contacts(collision, base, (z0, d0), released)
    heights = np.arange(z0 + GRIP_LIFT_M, st.LIFT_MAX_M, RISE_STEP_M).tolist() + [st.LIFT_MAX_M]
    for rise in map(float, heights):
        if segment_hit(collision, base, (z0, d0), (rise, d0), None, released, unbloated=unbloated) is not None:
            continue
        if segment_hit(collision, base, (rise, d0), (rise, st.RETRACTED_EXTENSION_M), None, frozenset()) is not None:
            continue
        if not check_reply(release_reply(request, rise)):
            return rise
    return None
