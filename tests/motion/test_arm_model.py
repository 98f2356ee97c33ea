"""The planner's arm boxes hold the URDF Stretch's arm, so its 1 cm margin is a margin on the real links.

Found by the simulator's contact judge (CI, test_reactive.py, soup_ladle_or_cup with the ladle removed):
in ``move cup loc1 bowl loc1`` the robot turned the long way round at the pot with the tucked arm at lift
0.864 m, beside a 0.9 m cabinet. The base stopped its turn to -1.6306 rad at -1.6409 (the simulated
controller overshoots a turn by 10-15 mrad, within its 0.03 rad threshold) and the right fingertip went
0.5 mm into the cabinet's side. The planner's gripper box was the closed fingers': opened 8 cm around the
cup, the fingertip reaches 27 mm past it, so the "1 cm margin" was 3 mm on the real finger. The wrist
mount (link_arm_l0's front plate, link_wrist_yaw, link_puller) also lay outside every box. The request is
kept as logged: data/cup_turns_past_cabinet.json.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.allowed_contacts import Roles
from services.kernel.pose import transform_from_pose
from services.kernel.stretch_urdf import stretch_model
from services.motion.arm import ROBOT_PARTS, robot_queries
from services.motion.motion_planner import plan_motion
from services.robot_bridge.contact import RobotPose, SceneContacts

MODEL = stretch_model()
ARM_LINKS = ("link_arm_l4", "link_arm_l3", "link_arm_l2", "link_arm_l1", "link_arm_l0", "link_wrist_yaw",
             "link_gripper", "link_puller", "link_gripper_finger_left", "link_gripper_fingertip_left",
             "link_gripper_finger_right", "link_gripper_fingertip_right")
"""The links that ride the lift out along the arm (the carriage, link_lift, is the mast's)."""
REQUEST = Path(__file__).parent / "data" / "cup_turns_past_cabinet.json"
OVERSHOOT_RAD = 0.015
"""The most the simulated base turned past a commanded heading in the logged episode (-0.3494 -> -0.3646)."""
LOGGED_TUCK = (0.864, 0.0)
"""The tucked arm the earlier planner drove that request with (its reply in the log): the turns were the
same, the lift 8 cm lower, level with the cabinet's top."""


def _inside(points: np.ndarray, boxes: list[tuple[np.ndarray, np.ndarray]], tol: float) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for lo, hi in boxes:
        inside |= np.all((points >= lo - tol) & (points <= hi + tol), axis=1)
    return inside


@pytest.mark.parametrize("aperture", [0.0, 0.02, 0.03, 0.05, 0.08, 0.1])
@pytest.mark.parametrize("extension", [0.0, 0.26, 0.52])
@pytest.mark.parametrize("lift", [0.1, 0.5, 1.0])
def test_the_planners_boxes_hold_every_arm_link_of_the_urdf(lift: float, extension: float, aperture: float) -> None:
    """Every vertex of the arm's URDF hulls in front of the mast lies in the unbloated boxes (1 mm: the
    numbers are rounded to it); the part behind them lies in the base's footprint, which the base keeps."""
    queries = robot_queries(m.BaseState(0.0, 0.0, 0.0), (lift, extension), (lift, extension), clearance_m=0.0,
                            aperture_m=aperture)
    assert len(queries) == ROBOT_PARTS
    boxes = [(q.lo, q.hi) for q in queries]
    poses = MODEL.link_poses((0.0, 0.0, 0.0), lift, extension, aperture)
    for link in ARM_LINKS:
        points = MODEL.world_vertices(link, poses[link])
        front = points[:, 1] <= -st.ARM_TUBE_BACK_Y_M
        outside = points[front][~_inside(points[front], boxes, 1e-3)]
        assert len(outside) == 0, f"{link}: {len(outside)} vertices outside, e.g. {outside[0].round(4)}"
        if "finger" in link:  # the hull itself, not only its vertices: the fingers box is convex
            lo, hi = boxes[-1]
            assert np.all((points >= lo - 1e-3) & (points <= hi + 1e-3)), link
        back = points[~front]
        assert np.all((back[:, 0] >= st.BASE_FOOTPRINT_X_M[0]) & (back[:, 0] <= st.BASE_FOOTPRINT_X_M[1])
                      & (np.abs(back[:, 1]) <= st.BASE_FOOTPRINT_Y_M[1])), link


def test_the_fingers_box_grows_with_the_aperture_as_the_urdf_fingers_open() -> None:
    """Not wider than it must be either: each side is the closed box's, or within 2 mm of the fingers (the
    knots are rounded up to the millimetre; the grasp centre is 0.4 mm off GRIPPER_OFFSET_X_M)."""
    for aperture in np.linspace(0.0, 0.1, 41):
        poses = MODEL.link_poses((0.0, 0.0, 0.0), 0.5, 0.0, float(aperture))
        xs = np.concatenate([MODEL.world_vertices(link, poses[link])[:, 0] for link in ARM_LINKS[-4:]])
        lo, hi = st.fingers_box_x(float(aperture))
        assert lo <= xs.min() + 1e-4 and hi >= xs.max() - 1e-4
        assert xs.min() - lo < 2e-3 and hi - xs.max() < 2e-3


def _turn_poses(base: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    """Every 2 mrad of each turn in place of a base path, each carried on OVERSHOOT_RAD past its end."""
    out = []
    for (x0, y0, a), (x1, y1, b) in zip(base, base[1:], strict=False):
        if math.hypot(x1 - x0, y1 - y0) > 1e-6:
            continue
        delta = math.atan2(math.sin(b - a), math.cos(b - a))
        delta += math.copysign(OVERSHOOT_RAD, delta)
        n = max(1, math.ceil(abs(delta) / 0.002))
        out += [(x0, y0, a + delta * i / n) for i in range(n + 1)]
    return out


def _urdf_collisions(request: m.MotionRequest, base: list[tuple[float, float, float]],
                     tuck: tuple[float, float]) -> list[str]:
    """What the URDF Stretch, arm tucked at ``tuck`` and the cup in its fingers, touches on those turns."""
    world = request.world
    contacts = SceneContacts(world.scene)
    poses = {o.name: transform_from_pose(o.pose) for o in world.objects}
    for name, pose in poses.items():
        contacts.set_pose(name, pose)
    start = world.robot
    grip0 = st.gripper_position(start, world.arm.lift_m, world.arm.extension_m)
    cup = poses[world.held]
    found = []
    for x, y, theta in _turn_poses(base):
        pose = m.BaseState(x, y, theta)
        # the cup keeps its place in the gripper: the start's offset from it, turned with the base
        turn = theta - start.theta
        c, s = math.cos(turn), math.sin(turn)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        held = np.eye(4)
        held[:3, :3] = rot @ cup[:3, :3]
        held[:3, 3] = st.gripper_position(pose, *tuck) + rot @ (cup[:3, 3] - grip0)
        contacts.set_pose(world.held, held)
        robot = RobotPose((x, y, theta), tuck[0], tuck[1], world.arm.gripper_m)
        found += [f"{o.part} with {o.object} at {theta:.4f}" for o in
                  contacts.collisions(robot, Roles(held=world.held))]
    return found


@pytest.fixture(scope="module")
def request_() -> m.MotionRequest:
    return m.decode(REQUEST.read_bytes(), m.MotionRequest)


def test_the_logged_turns_touch_the_cabinet_a_little_past_their_heading(request_: m.MotionRequest) -> None:
    """The finding, in the URDF model: the old plan's tucked arm level with the cabinet's top reaches it."""
    logged = [(2.610941, 1.582804, 2.213091), (2.610941, 1.582804, 0.931869), (2.610941, 1.582804, -0.349353),
              (2.610941, 1.582804, -1.630574)]
    hits = _urdf_collisions(request_, logged, LOGGED_TUCK)
    assert hits and all("cabinet" in hit for hit in hits), hits


def test_the_planned_turns_keep_clear_of_everything_past_each_heading(request_: m.MotionRequest) -> None:
    reply = plan_motion(request_)
    assert reply.feasible, reply.reason
    tuck = reply.trajectory.pre_arm[-1]
    assert _urdf_collisions(request_, list(reply.trajectory.base), tuck) == []


@pytest.mark.parametrize("aperture", [0.0, 0.005, 0.03, 0.1])
def test_the_gripper_reach_is_its_farthest_point(aperture: float) -> None:
    """The turn checks' disc: no vertex of the gripper or the fingers lies farther from the base origin."""
    poses = MODEL.link_poses((0.0, 0.0, 0.0), 0.5, 0.1, aperture)
    points = np.vstack([MODEL.world_vertices(link, poses[link]) for link in ARM_LINKS[6:]])
    farthest = float(np.max(np.hypot(points[:, 0], points[:, 1])))
    assert farthest <= st.gripper_reach_m(aperture, 0.1) + 1e-3
    assert st.gripper_reach_m(aperture, 0.1) - farthest < 0.02
