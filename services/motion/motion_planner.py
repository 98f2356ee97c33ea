"""``plan_motion``: the motion planner's one entry point, a motion request in and a reply out.

Pure: the reply depends only on the request (the world snapshot and the seed), which
is what lets ``tamp replay --verify`` recompute every logged reply. A step that cannot
be planned gives an infeasible reply with its stage and reason, never an exception.
"""

from __future__ import annotations

import numpy as np
import shapely

from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible, WorldError
from services.kernel.messages import ArmState, BaseState, MotionReply, MotionRequest, Trajectory
from services.kernel.speed_profile import SpeedProfile, trajectory_duration_s
from services.motion.primitives import run_primitive
from services.motion.snapshot import Snapshot
from services.motion.world_model import cached_world

START_TOLERANCE_M = 0.005
"""How far outside its range a measured joint may be (encoder and mocap noise) before the start is refused."""
HELD_GAP_M = 0.10
"""How far the gripper point may be from the held object's bounding box (the fingers are on it; mocap and
the arm's kinematics may disagree by a few centimetres) before the start is refused."""


def check_start(snap: Snapshot) -> None:
    """The robot must start where it can be: inside the room, with its joints in their ranges, holding what it
    holds in its fingers.

    A trajectory from an impossible start would be refused by the bridge (or worse, not),
    so the answer is "infeasible from here" with the reason, not a trajectory.
    """
    base = snap.base
    boundary = snap.derived.scene.environment.boundary
    if not shapely.Polygon(boundary).buffer(START_TOLERANCE_M).contains(shapely.Point(base.x, base.y)):
        raise StepInfeasible("start", f"the robot at ({base.x:.3f}, {base.y:.3f}) is outside the environment "
                             "boundary")
    lift_m, extension_m = snap.arm
    if not st.within_limits(lift_m, extension_m, tol_m=START_TOLERANCE_M):
        limits = st.joint_limits()
        (lo_z, hi_z), (lo_d, hi_d) = limits["lift_m"], limits["extension_m"]
        raise StepInfeasible("start", f"the arm at lift {lift_m:.3f} m, extension {extension_m:.3f} m is outside "
                             f"its ranges (lift {lo_z}..{hi_z} m, extension {lo_d}..{hi_d} m)")
    gripper_m = snap.world.arm.gripper_m
    widest_m = max(st.GRIPPER_MAX_M, snap.derived.scene.robot.gripper_max_aperture_m)
    if not st.GRIPPER_MIN_M - START_TOLERANCE_M <= gripper_m <= widest_m + START_TOLERANCE_M:
        raise StepInfeasible("start", f"the gripper at {gripper_m:.3f} m is outside its range "
                             f"({st.GRIPPER_MIN_M}..{widest_m} m)")
    if snap.held is not None and snap.held in snap.derived.geoms:
        geom = snap.derived.geoms[snap.held]
        p = geom.obj.properties
        grip = st.gripper_position(base, lift_m, extension_m)
        local = np.linalg.solve(geom.transform, np.append(grip, 1.0))[:3]
        nearest = np.clip(local, [-p.length / 2, -p.width / 2, 0.0], [p.length / 2, p.width / 2, p.height])
        gap = float(np.linalg.norm(local - nearest))
        if gap > HELD_GAP_M:
            # held 3 m away, the object would be planned as a 3 m lever on the arm that hits everything, and
            # the search would try every base pose (25 s) to say so
            raise StepInfeasible("start", f"the robot holds {snap.held}, but it is {gap:.2f} m from the gripper "
                                 f"(more than {HELD_GAP_M} m): the held object's pose and the arm's disagree")


def plan_motion(request: MotionRequest) -> MotionReply:
    """The motion planner: a trajectory for ``request.step`` in ``request.world``, or why not.

    Pure and deterministic (depends only on the request, including its seed).
    """
    snap: Snapshot | None = None
    try:
        snap = Snapshot(request, cached_world(request.world))
        check_start(snap)
        motion = run_primitive(snap, request.step)
    except WorldError as exc:
        return MotionReply(request_id=request.request_id, step=request.step, feasible=False, reason=str(exc),
                           stage="bad_step", request=request)
    except StepInfeasible as exc:
        return MotionReply(request_id=request.request_id, step=request.step, feasible=False, reason=exc.reason,
                           stage=exc.stage, object=exc.obj, request=request,
                           samples=_rounded(snap.samples if snap is not None else []))
    z, d = motion.end_arm
    end = motion.end_base
    trajectory = _rounded_trajectory(motion.trajectory)
    profile = SpeedProfile.of_scene(snap.derived.scene)
    return MotionReply(
        request_id=request.request_id,
        step=request.step,
        feasible=True,
        trajectory=trajectory,
        end_robot=BaseState(round(end.x, 6), round(end.y, 6), round(end.theta, 6)),
        end_arm=ArmState(lift_m=round(z, 6), extension_m=round(d, 6), gripper_m=motion.gripper_m),
        request=request,
        samples=_rounded(motion.samples),
        duration_s=round(trajectory_duration_s(snap.base, request.world.arm, trajectory, profile), 3),
        moved=motion.moved,
    )


def _rounded(points: list[tuple[float, ...]]) -> list:
    return [tuple(round(v, 6) for v in p) for p in points]


def _rounded_trajectory(traj: Trajectory) -> Trajectory:
    """Micrometre rounding: the wire form is stable across platforms' last-bit differences."""
    traj.base = _rounded(traj.base)
    traj.arm = _rounded(traj.arm)
    traj.pre_arm = _rounded(traj.pre_arm)
    return traj
