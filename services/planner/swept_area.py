"""The floor area the robot covers while a step's trajectory runs, and the bodies that come into it.

The executive watches it during a step (issue 15, "obstacles in the path"): a body that
enters the area the rest of the trajectory sweeps stops the robot and causes a replan,
whatever the body is, not only the plan's objects. The area is the robot seen from
above (the base's footprint and the tucked arm's) at every pose along the base path,
and with the arm at its farthest extension at the end: conservative in height, so a
body under the arm counts too. What already lay in the area when the step began (the
table the arm reaches over, the object it reaches for) was the motion planner's to
judge, and is left to it.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry.base import BaseGeometry

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.pose import transform_point, wrap_angle
from services.kernel.scene import SceneObject
from services.kernel.speed_profile import TURN_IN_PLACE_MIN_RAD

STEP_M = 0.05
"""Spacing of the poses sampled along a drive."""
TURN_STEP_RAD = math.radians(10.0)
"""Spacing of the headings sampled along a turn in place."""
MARGIN_M = 0.05
"""Slack around the sweep: mocap noise, and the controller's thresholds around each waypoint."""


def _robot_outline(base: m.BaseState, extension_m: float) -> shapely.Polygon:
    """The robot seen from above at one pose: the base's footprint and the arm out to ``extension_m``."""
    x0, x1 = st.BASE_FOOTPRINT_X_M
    y0, y1 = st.BASE_FOOTPRINT_Y_M
    fingers = st.fingers_box_x(st.GRIPPER_MAX_M)  # open: the widest the gripper gets
    ax0, ax1 = min(st.ARM_TUBE_X_M[0], fingers[0]), max(st.ARM_TUBE_X_M[1], st.GRIPPER_BOX_X_M[1], fingers[1])
    reach = st.GRIPPER_BOX_Y_M[1] + max(extension_m, 0.0)
    base_box = shapely.box(x0, y0, x1, y1)
    arm_box = shapely.box(ax0, -reach, ax1, -st.ARM_TUBE_BACK_Y_M)
    c, s = math.cos(base.theta), math.sin(base.theta)
    return shapely.affinity.affine_transform(base_box.union(arm_box), [c, -s, s, c, base.x, base.y])


def _poses(start: m.BaseState, waypoints: list[tuple[float, float, float]]) -> list[m.BaseState]:
    """The poses the base passes, as the bridge drives a trajectory: at each next waypoint it turns in
    place to face it and drives straight, then turns to the waypoint's heading (a turn in place at the
    last one, and at a waypoint where the base already stands: how a turn the long way round is sent)."""
    poses = [start]
    x, y, theta = start.x, start.y, start.theta

    def turn_to(heading: float) -> None:
        nonlocal theta
        turn = math.atan2(math.sin(heading - theta), math.cos(heading - theta))
        n = max(1, math.ceil(abs(turn) / TURN_STEP_RAD))
        poses.extend(m.BaseState(x, y, theta + turn * k / n) for k in range(1, n + 1))
        theta = heading

    for index, (wx, wy, wtheta) in enumerate(waypoints):
        distance = math.hypot(wx - x, wy - y)
        if distance > 1e-6:
            turn_to(math.atan2(wy - y, wx - x))
            n = max(1, math.ceil(distance / STEP_M))
            poses.extend(m.BaseState(x + (wx - x) * k / n, y + (wy - y) * k / n, theta) for k in range(1, n + 1))
            x, y = wx, wy
        if index == len(waypoints) - 1 or abs(wrap_angle(wtheta - theta)) > TURN_IN_PLACE_MIN_RAD:
            turn_to(wtheta)
    return poses


class Sweep:
    """The robot's outlines along one step's trajectory, in order, and how far along the robot is."""

    def __init__(self, start: m.BaseState, arm: m.ArmState, trajectory: m.Trajectory) -> None:
        drive_ext = max([arm.extension_m, *(d for _, d in trajectory.pre_arm)])
        self.poses = _poses(start, [tuple(w) for w in trajectory.base[1:]]) if trajectory.base else [start]
        end_ext = max([drive_ext if not trajectory.arm else arm.extension_m, *(d for _, d in trajectory.arm)])
        self.outlines = [_robot_outline(pose, drive_ext).buffer(MARGIN_M) for pose in self.poses]
        self.outlines.append(_robot_outline(self.poses[-1], end_ext).buffer(MARGIN_M))
        self._done = 0

    def area(self) -> BaseGeometry:
        """The whole area the step sweeps."""
        return shapely.unary_union(self.outlines)

    def rest(self, robot: m.BaseState) -> list[shapely.Polygon]:
        """The outlines still ahead of the robot (it never goes back along its own path)."""
        ahead = range(self._done, len(self.poses))
        nearest = min(ahead, key=lambda k: math.hypot(self.poses[k].x - robot.x, self.poses[k].y - robot.y)
                      + 0.1 * abs(math.atan2(math.sin(self.poses[k].theta - robot.theta),
                                             math.cos(self.poses[k].theta - robot.theta))))
        self._done = nearest
        return self.outlines[nearest:]

    def bodies_entering(self, robot: m.BaseState, footprints: dict[str, shapely.Polygon]) -> list[str]:
        """The bodies (by name, sorted) whose footprint meets what the rest of the trajectory sweeps."""
        rest = self.rest(robot)
        return sorted(name for name, foot in footprints.items() if any(o.intersects(foot) for o in rest))


def body_footprint(obj: SceneObject, pose: m.Pose) -> shapely.Polygon:
    """An object's box seen from above at a pose (its eight corners, projected)."""
    p = obj.properties
    corners = [(sx * p.length / 2, sy * p.width / 2, z) for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, p.height)]
    xy = np.array([transform_point(pose, c)[:2] for c in corners])
    return shapely.MultiPoint(xy).convex_hull.buffer(1e-3)


FootprintMemo = dict[str, tuple[SceneObject, tuple[float, ...], tuple[float, ...], shapely.Polygon]]
"""Per body, the object, position and orientation of its last footprint, and that footprint (see
:func:`footprints`); the tuples, not the Pose, so a pose changed in place later cannot match."""


def footprints(objects: dict[str, SceneObject], world: m.WorldState, ignore: set[str],
               memo: FootprintMemo | None = None) -> dict[str, shapely.Polygon]:
    """The footprint of every body the world state shows, but those in ``ignore``.

    memo: a body whose object and pose are those of its last footprint there gets that footprint again.
    The executive asks at every world state while a step runs (is the path still clear?), most bodies
    stand still, and a footprint costs about 0.2 ms (eight points posed, a hull, a buffer): without it
    they were a tenth of the planner's CPU in a demo-1 episode. One entry per body, so a noisy mocap
    stream that changes every pose keeps it small.
    """
    out: dict[str, shapely.Polygon] = {}
    for o in world.objects:
        obj = objects.get(o.name)
        if obj is None or o.name in ignore:
            continue
        kept = memo.get(o.name) if memo is not None else None
        if kept is not None and kept[0] is obj and kept[1] == o.pose.position and kept[2] == o.pose.orientation:
            out[o.name] = kept[3]
            continue
        out[o.name] = body_footprint(obj, o.pose)
        if memo is not None:
            memo[o.name] = (obj, o.pose.position, o.pose.orientation, out[o.name])
    return out
