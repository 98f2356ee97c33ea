"""plan_motion on every primitive kind, on the paper's demo 1 and on small hand-made worlds."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.errors import StepError
from services.kernel.scene_loader import load_scene, scene_from_dict
from services.kernel.step import Step
from services.motion.motion_planner import plan_motion
from services.motion.world_model import clear_cache
from tests.motion.checker import check_reply
from tests.motion.worlds import after, box, initial_world, ladle, request, world
from tests.paper import DEMO1_PLAN
from tests.tiers import spread

DEMO1 = Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json"


def _pose_of(w: m.MotionWorld, name: str, scene) -> tuple[np.ndarray, np.ndarray]:
    for o in w.objects:
        if o.name == name:
            return np.array(o.pose.position), Rotation.from_quat(o.pose.orientation).as_matrix()
    obj = scene.object(name)
    return np.array(obj.pose.position), Rotation.from_euler("xyz", obj.pose.rpy).as_matrix()


def run_plan(scene, steps, seed=0):
    w = initial_world(scene)
    worlds, replies = [w], []
    for i, step in enumerate(steps):
        reply = plan_motion(request(step, w, seed=seed + i))
        replies.append(reply)
        w = after(w, reply)
        worlds.append(w)
    return worlds, replies


@pytest.fixture(scope="module")
def demo1():
    scene = load_scene(DEMO1)
    return scene, *run_plan(scene, DEMO1_PLAN)


def test_demo1_every_step_is_feasible_and_independently_collision_free(demo1):
    _, _, replies = demo1
    assert all(reply.feasible for reply in replies), [(r.step, r.stage, r.reason) for r in replies]
    for reply in spread(replies, 3):  # the independent check is 0.5 s a step: make test-fast checks three
        assert check_reply(reply) == [], reply.step


def test_demo1_steps_end_where_the_primitives_say(demo1):
    scene, worlds, replies = demo1
    ladle_obj = scene.object("ladle")
    # after gofromto the gripper is at the ladle's handle (loc1 = obj_pose [-0.12, 0, 0]), fingers open
    pos, rot = _pose_of(worlds[0], "ladle", scene)
    handle = pos + rot @ np.array([-0.12, 0.0, 0.0])
    end = replies[0].end_robot
    gripper = st.gripper_position(end, replies[0].end_arm.lift_m, replies[0].end_arm.extension_m)
    assert np.linalg.norm(gripper[:2] - handle[:2]) < 1e-3
    assert handle[2] <= gripper[2] <= handle[2] + ladle_obj.properties.height + 1e-6
    assert replies[0].trajectory.gripper_m == st.GRIPPER_MAX_M
    # grip closes to the ladle's width and lifts it
    assert replies[1].trajectory.gripper_m == pytest.approx(0.03)
    assert _pose_of(worlds[2], "ladle", scene)[0][2] > pos[2]
    # after "move ladle loc1 pot loc1" the ladle's tip (obj_pose + EE = [0.12, 0, 0]) is inside the pot
    for k, dest in ((3, "pot"), (5, "bowl")):
        lpos, lrot = _pose_of(worlds[k], "ladle", scene)
        tip = lpos + lrot @ np.array([0.12, 0.0, 0.0])
        dpos = np.array(scene.object(dest).pose.position)
        props = scene.object(dest).properties
        assert np.linalg.norm(tip[:2] - dpos[:2]) <= 0.05
        assert dpos[2] < tip[2] < dpos[2] + props.height
    # the robot never drives with the arm out: each step that drives starts retracted (pre_arm)
    for w, reply in zip(worlds, replies, strict=False):
        if len(reply.trajectory.base) > 1 and reply.trajectory.base[-1][:2] != reply.trajectory.base[0][:2]:
            arm = (
                reply.trajectory.pre_arm[-1]
                if reply.trajectory.pre_arm
                else (w.arm.lift_m, w.arm.extension_m)
            )
            assert arm[1] == pytest.approx(st.RETRACTED_EXTENSION_M)
    # ungrip leaves the ladle in the bowl and opens
    assert replies[6].trajectory.gripper_m == st.GRIPPER_MAX_M and worlds[7].held is None


def test_plot_of_demo1(demo1, tmp_path):
    scene, _, replies = demo1
    out = tmp_path / "demo1.png"
    from services.motion.plot import plot_plan  # matplotlib: half a second of every xdist worker's collection

    plot_plan(scene, replies, str(out))
    assert out.stat().st_size > 20_000 and out.read_bytes()[:4] == b"\x89PNG"


def test_same_seed_same_reply_and_cache_does_not_change_it():
    objects = [
        box("table", 2.0, 2.0, (0.8, 0.8, 0.6)),
        box("cup", 2.0, 1.75, (0.06, 0.06, 0.1), z=0.6, affordances=[{"name": "liquid"}]),
    ]
    req = request("gofromto idle loc1 cup loc1", world(objects), seed=7)
    clear_cache()
    cold = plan_motion(req)
    warm = plan_motion(req)
    assert cold.feasible, cold.reason
    assert m.encode(cold) == m.encode(warm)
    others = {
        msgspec.json.encode(plan_motion(request(req.step, req.world, seed=s)).samples) for s in range(8)
    }
    assert len(others) > 1  # the seed matters


def test_goal_out_of_reach_from_every_free_pose_is_base_pose():
    # a cup in the middle of a 2.4 m table: >= 1.2 + 0.3 m from any base pose, the arm reaches < 0.9 m
    objects = [
        box("table", 2.0, 2.0, (2.4, 2.4, 0.6)),
        box("cup", 2.0, 2.0, (0.06, 0.06, 0.1), z=0.6, affordances=[{"name": "liquid"}]),
    ]
    reply = plan_motion(request("gofromto idle loc1 cup loc1", world(objects, robot=(0.4, 0.4, 0.0)), seed=1))
    assert not reply.feasible and reply.stage == "base_pose" and reply.object == "cup"


def test_goal_inside_a_closed_cabinet_is_arm_collision():
    objects = [
        box("cabinet", 2.0, 2.0, (0.5, 0.5, 1.2)),
        box("cup", 2.0, 2.0, (0.06, 0.06, 0.1), z=0.5, affordances=[{"name": "liquid"}]),
    ]
    reply = plan_motion(request("gofromto idle loc1 cup loc1", world(objects, robot=(1.0, 1.0, 0.0)), seed=1))
    assert not reply.feasible and reply.stage == "arm_collision" and reply.object == "cabinet"


def test_do_and_cease_need_the_tip_at_the_other_object():
    objects = [
        box("pot", 2.0, 2.0, (0.4, 0.4, 0.25), shape="container", affordances=[{"name": "liquid"}]),
        ladle(0.6, 0.15, 0.21),  # in the fingers: the default world's gripper is at (0.479, 0.15, 0.226)
    ]
    reply = plan_motion(request("do_liquid ladle loc1 pot loc1", world(objects, held="ladle", held_loc=1)))
    assert not reply.feasible and reply.stage == "not_at_target" and reply.object == "pot"


def test_a_held_object_away_from_the_fingers_is_a_refused_start():
    """Found by the fuzz test: a world holding the ladle where it lies on its table, 3.5 m from the gripper,
    was planned as a 3.5 m lever on the arm, and the base-pose search tried all 901 poses (25 s)."""
    objects = [box("pot", 2.0, 2.0, (0.4, 0.4, 0.25), shape="container", affordances=[{"name": "liquid"}]),
               ladle(1.0, 1.0, 0.0)]
    reply = plan_motion(request("move ladle loc1 pot loc1", world(objects, held="ladle", held_loc=1)))
    assert not reply.feasible and reply.stage == "start"
    # the gripper (0.479, 0.15, 0.226) to the ladle's nearest corner (0.875, 0.985, 0.03): 0.94 m
    assert "holds ladle, but it is 0.94 m from the gripper" in reply.reason


MALFORMED = [
    ("grip spoon loc1", "unknown_object"),
    ("grip ladle loc9", "unknown_object"),
    ("move ladle loc1 pot loc1", "bad_step"),
    ("ungrip ladle", "bad_step"),
    ("gofromto idle loc1 nothing loc1", "unknown_object"),
]
"""Steps that parse but name what is not there, or what the robot cannot do from its state."""

NOT_STEPS = ["", "fly ladle", "grip", "grip ladle", "grip ladle spot1", "do_liquid ladle loc1",
             "cease_ ladle loc1 pot loc1", "grip Ladle loc1"]
"""Texts that are no step: refused where they are parsed (decoding a request drops them, counted)."""


@pytest.mark.parametrize(("step", "stage"), MALFORMED)
def test_steps_the_world_cannot_do_are_infeasible_not_exceptions(step, stage):
    objects = [
        box("pot", 2.0, 2.0, (0.4, 0.4, 0.25), shape="container", affordances=[{"name": "liquid"}]),
        ladle(1.0, 1.0, 0.0),
    ]
    reply = plan_motion(request(step, world(objects)))
    assert not reply.feasible and reply.stage == stage, reply.reason
    assert reply.reason and reply.request is not None


@pytest.mark.parametrize("text", NOT_STEPS)
def test_texts_that_are_no_step_are_refused_at_parse_and_at_decode(text):
    with pytest.raises(StepError):
        Step.parse(text)
    payload = m.encode(request("ungrip ladle", world([]))).replace(b'"step":"ungrip ladle"',
                                                                   b'"step":' + msgspec.json.encode(text))
    with pytest.raises(msgspec.ValidationError, match=r"\$\.step"):
        m.decode(payload, m.MotionRequest)


def test_a_scene_a_file_could_not_hold_is_infeasible_with_the_field():
    """The request's scene is typed on decode but checked like a scene file: a negative size is named."""
    w = world([box("table", 2.0, 2.0, (-0.5, 0.5, 0.6))])
    reply = plan_motion(request("ungrip ladle", w))
    assert not reply.feasible and reply.stage == "bad_step", reply
    assert reply.reason.startswith("world.scene: $.objects[0].properties.length"), reply.reason


def test_a_request_whose_scene_is_not_a_scene_is_refused_at_decode():
    payload = m.encode(request("ungrip ladle", world([])))
    broken = payload.replace(b'"robot":{"pose"', b'"robot":{"posture"', 1)
    assert broken != payload
    with pytest.raises(msgspec.ValidationError, match="world.scene.robot"):
        m.decode(broken, m.MotionRequest)


def test_tucked_arm_does_not_sweep_through_a_tall_shelf_while_driving(monkeypatch):
    # the shelf (taller than the lift) is on the robot's right, where the retracted gripper sticks out
    # 0.38 m from the base centre, while the alley lets the base pass 0.3 m from it
    objects = [
        box("shelf", 2.0, 0.5, (1.6, 0.4, 1.5)),
        box("table", 3.45, 1.3, (0.4, 0.4, 0.6)),
        box("cup", 3.45, 1.3, (0.06, 0.06, 0.1), z=0.6, affordances=[{"name": "liquid"}]),
    ]
    w = world(objects, robot=(0.5, 1.0, 0.0))
    careless = None
    import services.motion.navigation as navigation

    with monkeypatch.context() as patch:
        patch.setattr(navigation, "drive_route", lambda world, path, *a, **k: (path, None))
        for seed in range(6):
            reply = plan_motion(request("gofromto idle loc1 cup loc1", w, seed=seed))
            if reply.feasible and any("driving" in p for p in check_reply(reply)):
                careless = seed
                break
    assert careless is not None  # without the drive check the planner would plan through the shelf
    reply = plan_motion(request("gofromto idle loc1 cup loc1", w, seed=careless))
    if reply.feasible:
        assert check_reply(reply) == []
    else:
        assert reply.stage == "drive" and reply.object == "shelf"


@pytest.mark.parametrize(
    ("patch", "where"),
    [
        (lambda w: setattr(w.robot, "x", float("nan")), "world.robot.x"),
        (
            lambda w: w.objects.append(
                m.ObjectState(name="ladle", pose=m.Pose((1.0, 1.0, 0.0), (0.0, 0.0, 0.0, 0.0)))
            ),
            "world.objects['ladle'].pose",
        ),
    ],
)
def test_non_finite_or_degenerate_world_numbers_are_named(patch, where):
    w = world([ladle(1.0, 1.0, 0.0)])
    patch(w)
    reply = plan_motion(request("gofromto idle loc1 ladle loc1", w))
    assert not reply.feasible and reply.stage == "bad_step" and where in reply.reason


def test_grip_lifts_a_tool_out_of_a_container_it_leans_on(monkeypatch):
    # the ladle lies in a 15 cm pot with its bowl end 5 mm into the far wall (as mocap noise leaves it)
    pot = box("pot", 2.0, 2.0, (0.4, 0.4, 0.15), shape="container", affordances=[{"name": "liquid"}])
    tool = ladle(2.0, 1.93, 0.01, yaw=np.pi / 2)
    grasp = np.array([2.0, 1.93, 0.01 + 0.03])  # loc2 (the middle), raised to the fingers' clearance
    from services.motion.arm import aim

    base = m.BaseState(2.0, 2.58, 0.0)
    theta, lift, ext = aim(base, np.zeros(3), grasp)
    w = world([pot, tool], robot=(2.0, 2.58, theta), lift_m=lift, extension_m=ext)
    reply = plan_motion(request("grip ladle loc2", w))
    assert reply.feasible, reply.reason
    assert check_reply(reply) == []
    z_r = reply.trajectory.arm[-1][0]
    assert z_r + st.GRIPPER_Z_OFFSET_M - 0.03 >= 0.15  # the ladle's bottom clears the rim before retracting
    from services.motion.snapshot import Snapshot

    monkeypatch.setattr(Snapshot, "container_at", lambda self, point, ignore: None)
    stuck = plan_motion(request("grip ladle loc2", w))
    assert not stuck.feasible and stuck.object == "pot"  # checked whole, it could never leave the wall


@pytest.mark.parametrize(("start", "message"), [
    ({"robot": (4.5, 1.0, 0.0)}, "the robot at (4.500, 1.000) is outside the environment boundary"),
    ({"lift_m": 1.3}, "the arm at lift 1.300 m, extension 0.000 m is outside its ranges"),
    ({"extension_m": -0.1}, "extension -0.100 m is outside its ranges"),
])
def test_an_impossible_start_is_infeasible_with_the_reason(start, message):
    objects = [box("table", 2.0, 3.0, (0.8, 0.5, 0.6)), ladle(2.0, 2.9, 0.6)]
    reply = plan_motion(request("gofromto idle loc1 ladle loc1", world(objects, **start)))
    assert not reply.feasible and reply.stage == "start"
    assert message in reply.reason
    sane = plan_motion(request("gofromto idle loc1 ladle loc1", world(objects)))
    assert sane.feasible, "the same step from a sane start"


def test_a_rare_but_existing_pose_is_not_lost_to_one_unlucky_batch_of_samples():
    """Regression: with the ladle gripped 25 cm further along the table, lowering its tip into the pot works
    from few base poses; seeds 24 and 26 missed them all in one batch of 60 and paper mode then banned the
    step for the whole episode. Further rounds find them."""
    data = msgspec.json.decode(DEMO1.read_bytes())
    next(o for o in data["objects"] if o["name"] == "ladle")["pose"]["position"][0] = 1.25
    scene = scene_from_dict(data, source="demo 1, ladle at x=1.25")
    w = initial_world(scene)
    for step in ("gofromto idle loc1 ladle loc1", "grip ladle loc1"):
        reply = plan_motion(request(step, w))
        assert reply.feasible, reply.reason
        w = after(w, reply)
    for seed in (24, 26):
        reply = plan_motion(request("move ladle loc1 pot loc1", w, seed=seed))
        assert reply.feasible, reply.reason
        assert check_reply(reply) == [], "and the independent checker agrees it is collision-free"
