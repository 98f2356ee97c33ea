"""The reference checker itself: it confirms true "infeasible" verdicts, finds what a planner
missed, and flags a motion that collides."""

from __future__ import annotations

import msgspec
import numpy as np

from services.kernel.scene_loader import load_scene
from services.motion.arm import tip_world
from services.motion.motion_planner import plan_motion
from services.motion.snapshot import Snapshot
from services.motion.target import tip_target
from services.motion.world_model import derive_world
from tests.motion.test_targets import STEPS, _issue_world, _run
from tests.motion.worlds import initial_world, request, world
from tests.reference.exhaustive import false_feasible, find_configuration, judge_infeasible

SCENES = "scenes"


def test_a_ladle_above_the_lift_is_confirmed_infeasible():
    scene = load_scene(f"{SCENES}/soup_demo3.json")
    req = request("gofromto idle loc1 ladle loc1", initial_world(scene))
    reply = plan_motion(req)
    assert not reply.feasible and reply.stage == "joint_limit"
    assert find_configuration(req) is None
    assert judge_infeasible(req, reply.stage) == "confirmed"


def test_a_reachable_grasp_is_found_so_calling_it_infeasible_would_be_reported():
    scene = load_scene(f"{SCENES}/soup_demo1.json")
    req = request("gofromto idle loc1 ladle loc1", initial_world(scene))
    witness = find_configuration(req)
    assert witness is not None
    assert judge_infeasible(req, "arm_collision") == "false_infeasible"
    assert 0.0 <= witness.extension_m <= 0.52 and 0.0 <= witness.lift_m <= 1.10


def test_the_dip_into_the_pot_is_found_somewhere_in_its_volume_not_at_its_centre():
    replies = _run(_issue_world(), STEPS[:2])
    w = replies[-1].request.world
    from tests.motion.worlds import after

    held = after(w, replies[-1])
    req = request(STEPS[2], held)
    witness = find_configuration(req)
    assert witness is not None
    derived = derive_world(held)
    region = tip_target(derived.geoms["pot"], 1).region
    assert region is not None and region.contains(np.array(witness.aim))
    carried = Snapshot(req, derived).carried()
    from services.kernel.messages import BaseState

    tip = tip_world(BaseState(witness.x, witness.y, witness.theta), carried, (witness.lift_m, witness.extension_m))
    assert np.allclose(tip, witness.aim, atol=1e-6)


def test_a_motion_driven_through_a_bench_is_a_false_feasible():
    objects = [{"name": "bench", "pose": {"position": [2.0, 2.0, 0.0], "rpy": [0, 0, 0]},
                "properties": {"length": 0.6, "width": 0.6, "height": 0.6, "mass": 20.0}, "shape": "box",
                "affordances": []},
               {"name": "cup", "pose": {"position": [2.0, 1.62, 0.6], "rpy": [0, 0, 0]},
                "properties": {"length": 0.06, "width": 0.06, "height": 0.1, "mass": 0.1}, "shape": "box",
                "affordances": [{"name": "liquid", "able": True, "has": False,
                                 "manipulation": {"obj_pose": [0, 0, 0], "obj_R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                                                  "EE": [0, 0, 0]}}]}]
    reply = plan_motion(request("gofromto idle loc1 cup loc1", world(objects)))
    assert reply.feasible and false_feasible(reply) == []
    bad = msgspec.structs.replace(reply.trajectory, base=[*reply.trajectory.base[:-1], (2.0, 2.0, 0.0)])
    tampered = msgspec.structs.replace(reply, trajectory=bad, end_robot=reply.end_robot)
    assert false_feasible(tampered), "driving the base into the bench is caught"
