"""How far the held ladle may sit from where the gripper holds it before demo 1's step 3 cannot be replanned.

Found while making the fault tests deterministic (issue 21). After a bridge restart mid-step the executive
replans from mocap's world state. Its arm comes from the latest robot state, while the ladle's pose comes
from the frames, which lag behind at --speed 0 or on a loaded machine, and the dead bridge's last frames can
be newer than the checkpoint the restarted bridge resumes from. The two then disagree by centimetres.

data/demo1_step3_replan.json is a real replan of "move ladle loc1 pot loc1" (a `tamp up` run whose bridge was
killed as step 3 began), its snapshot consistent. The lowering into the pot leaves 3 to 4 cm: with the ladle
40 mm above where the gripper holds it, every base pose fails with the line a loaded run printed: "lowering
from 0.85 m to 0.59 m hits pot (from every one of 180 sampled base poses)". Since the pot is a region
target (issue 13: its open volume, obj_pose the preferred depth), 4 cm is planned too.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from services.kernel import messages as m
from services.motion.motion_planner import plan_motion

REPLAN = Path(__file__).parent / "data" / "demo1_step3_replan.json"


def ladle_raised(request: m.MotionRequest, dz_m: float) -> m.MotionRequest:
    """``request`` with the held ladle dz_m higher than the gripper holds it (the arm unchanged)."""
    world = request.world
    objects = [msgspec.structs.replace(o, pose=msgspec.structs.replace(
        o.pose, position=(o.pose.position[0], o.pose.position[1], o.pose.position[2] + dz_m)))
        if o.name == "ladle" else o for o in world.objects]
    return msgspec.structs.replace(request, world=msgspec.structs.replace(world, objects=objects))


@pytest.fixture(scope="module")
def replan() -> m.MotionRequest:
    request = m.decode(REPLAN.read_bytes(), m.MotionRequest)
    assert str(request.step) == "move ladle loc1 pot loc1" and request.world.held == "ladle"
    return request


@pytest.mark.parametrize("dz_mm", [0, 30, 40])
def test_step3_is_replanned_with_the_ladle_up_to_4_cm_above_the_grip(replan: m.MotionRequest, dz_mm: int) -> None:
    """40 mm failed while the pot was a point (issue 21's strict xfail); as a region (issue 13) the tip
    dips less deep where the lowering would hit the pot, still inside its volume."""
    reply = plan_motion(ladle_raised(replan, dz_mm / 1000))
    assert reply.feasible, reply.reason
