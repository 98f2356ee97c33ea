"""The motion primitives: one per step form of the plan, each the paper's skill in the continuous domain.

- ``gofromto FROM fl TO tl``: drive (Algorithm 1) so the open gripper reaches TO's grasp point,
  or a point above TO when TO is a container the robot cannot carry (never into it).
- ``grip OBJ loc``: close on OBJ (the gripper is already there), lift off, retract holding it.
- ``move HELD hl DEST dl``: retract, drive so the held tool's tip reaches DEST's point, or
  anywhere in DEST's open volume when DEST is a container (:mod:`services.motion.target`).
- ``do_A RECV rl SEND sl`` / ``cease_A SEND sl RECV rl``: hold while the tip is at the
  other object's point (in its open volume, for a container).
- ``ungrip OBJ``: open, rise off the object and retract.

What a trajectory means (the robot bridge executes it so): ``pre_arm`` [z, d] waypoints
first (rise/retract before driving); then ``base`` [x, y, theta]: the first is the
current pose, at each next one the base turns in place to face it and drives straight,
and at the last it turns to the last theta (the heading the arm needs); then
``gripper_m`` and ``arm`` [z, d] (gripper first when ``gripper_first``). Consecutive arm
waypoints differ in one joint only, and every segment was checked as a swept volume,
so any interpolation between two waypoints is collision-free.
"""

from __future__ import annotations

import numpy as np
import shapely

from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible
from services.kernel.messages import Trajectory
from services.kernel.push import is_push_tool
from services.kernel.step import IDLE, Step
from services.motion.arm import retract_waypoints, tip_world
from services.motion.navigation import navigate_and_reach
from services.motion.push import push
from services.motion.snapshot import Motion, Snapshot
from services.motion.target import Target, above_target, tip_target

AT_TARGET_TOL_M = 0.05
"""How close the end effector must already be for grip / do / cease."""
IN_REGION_TOL_M = 0.01
"""How far outside a container's open volume the tip of a do / cease may be (rounding, mocap noise)."""
GRIP_LIFT_M = 0.02
"""How far a grasped object is lifted before the arm retracts."""
LAY_DOWN_DROP_M = 0.03
"""How far above a surface a push tool may be let go of (it then lies on that surface)."""


def gofromto(snap: Snapshot, step: Step) -> Motion:
    """The empty gripper to TO's grasp point, opened on the way."""
    from_obj, from_loc, to_obj, to_loc = step.args
    if from_obj != IDLE:
        snap.loc(snap.geom(from_obj), from_loc)
    if snap.held is not None:
        raise StepInfeasible("bad_step", f"gofromto while carrying {snap.held} (use move)", snap.held)
    motion = navigate_and_reach(snap, *step_target(snap, step))
    motion.trajectory.gripper_m = st.GRIPPER_MAX_M
    motion.trajectory.gripper_first = True
    motion.gripper_m = st.GRIPPER_MAX_M
    return motion


def move(snap: Snapshot, step: Step) -> Motion:
    """The held tool's tip to DEST's point."""
    held, held_loc, dest, dest_loc = step.args
    k = snap.loc(snap.geom(held), held_loc)
    if snap.held != held:
        raise StepInfeasible("bad_step", f"move {held} but the robot holds {snap.held or 'nothing'}", held)
    if snap.world.held_loc is not None and snap.world.held_loc != k:
        raise StepInfeasible("bad_step", f"{held} is held at loc{snap.world.held_loc}, not {held_loc}", held)
    return navigate_and_reach(snap, *step_target(snap, step))


def step_target(snap: Snapshot, step: Step) -> tuple[Target, str]:
    """Where a gofromto or move sends the end effector, and Algorithm 1's case for it: the open
    gripper to a grasp point ("reach") or above a container it cannot carry ("above"); the held
    tip to a point or a container's volume ("place")."""
    _, _, obj, loc = step.args
    geom = snap.geom(obj)
    k = snap.loc(geom, loc)
    if step.kind == "move":
        return tip_target(geom, k), "place"
    if geom.is_container and not snap.can_carry(obj):
        return above_target(geom, k), "above"
    return Target(obj, snap.grasp_point(geom, k)), "reach"


def grip(snap: Snapshot, step: Step) -> Motion:
    """Close on the object where the gripper is, lift it off and retract holding it."""
    name, loc = step.args
    geom = snap.geom(name)
    k = snap.loc(geom, loc)
    if snap.held is not None:
        raise StepInfeasible("bad_step", f"grip {name} while holding {snap.held}", name)
    size = st.grip_width_m(geom.obj)
    if size > st.GRIPPER_MAX_M:
        raise StepInfeasible("joint_limit", f"{name} is {size:.3f} m wide, the gripper opens {st.GRIPPER_MAX_M} m",
                             name)
    point = snap.grasp_point(geom, k)
    miss = float(np.linalg.norm(st.gripper_position(snap.base, *snap.arm) - point))
    if miss > AT_TARGET_TOL_M:
        raise StepInfeasible("not_at_target",
                             f"gripper is {miss:.3f} m from {name}'s {loc} (tolerance {AT_TARGET_TOL_M} m)", name)
    res = retract_waypoints(
        snap.base, snap.arm, snap.derived.collision, carried=snap.carried_as(geom, k), exclude=frozenset({name}),
        min_rise_m=GRIP_LIFT_M, unchecked_rise_m=GRIP_LIFT_M,
        # an object lifted out of a container (a ladle in the pot) may lean on its walls: it rises
        # out checked at its tip only, and must clear the rim before the arm retracts
        rise_tip_only=snap.container_at(geom.to_world((0.0, 0.0, geom.obj.properties.height / 2)), name),
    )
    if not res.reachable:
        raise StepInfeasible(res.stage, f"retract holding {name}: {res.reason}", res.obstacle or name)
    gripper_m = size
    end_arm = res.waypoints[-1] if res.waypoints else snap.arm
    return Motion(Trajectory(arm=list(res.waypoints), gripper_m=gripper_m, gripper_first=True), snap.base,
                  end_arm, gripper_m)


def ungrip(snap: Snapshot, step: Step) -> Motion:
    """Open, rise off the released object and retract."""
    name = step.subject
    snap.geom(name)
    if snap.held != name:
        raise StepInfeasible("bad_step", f"ungrip {name} but the robot holds {snap.held or 'nothing'}", name)
    if is_push_tool(snap.geom(name).obj) and snap.container_of_tip(snap.carried()) is None:
        laid_down(snap, name)
    res = retract_waypoints(snap.base, snap.arm, snap.derived.collision, min_rise_m=GRIP_LIFT_M,
                            rise_exclude=frozenset({name}))
    if not res.reachable:
        raise StepInfeasible(res.stage, f"rise off {name}: {res.reason}", res.obstacle or name)
    end_arm = res.waypoints[-1] if res.waypoints else snap.arm
    return Motion(Trajectory(arm=list(res.waypoints), gripper_m=st.GRIPPER_MAX_M, gripper_first=True),
                  snap.base, end_arm, st.GRIPPER_MAX_M)


def laid_down(snap: Snapshot, name: str) -> None:
    """A push tool let go of outside a container must come to rest: a surface just below it (the
    simulator drops a released object onto the highest surface under its origin)."""
    geom = snap.geom(name)
    origin = shapely.Point(float(geom.transform[0, 3]), float(geom.transform[1, 3]))
    bottom = geom.bottom_z()
    below = [other.top_z() for other_name, other in snap.derived.geoms.items()
             if other_name != name and not other.is_container and other.top_z() <= bottom + LAY_DOWN_DROP_M
             and other.footprint().covers(origin)]
    surface = max(below, default=0.0)
    if bottom - surface > LAY_DOWN_DROP_M:
        raise StepInfeasible("ungrip", f"letting go of {name} here drops it {bottom - surface:.2f} m", name)


def transfer(snap: Snapshot, step: Step) -> Motion:
    """do_A RECV rl SEND sl / cease_A SEND sl RECV rl: hold while the tip is at the other object's point."""
    first, first_loc, second, second_loc = step.args
    geoms = {first: snap.geom(first), second: snap.geom(second)}
    locs = {first: snap.loc(geoms[first], first_loc), second: snap.loc(geoms[second], second_loc)}
    other = second if snap.held == first else first if snap.held == second else second
    carried = snap.carried() if snap.held in (first, second) else None
    target = tip_target(geoms[other], locs[other])
    miss = target.reached(tip_world(snap.base, carried, snap.arm), IN_REGION_TOL_M)
    if miss > AT_TARGET_TOL_M:
        raise StepInfeasible(
            "not_at_target",
            f"{step.action}: end effector is {miss:.3f} m from {other}'s point (tolerance {AT_TARGET_TOL_M} m)",
            other,
        )
    hold = (round(snap.arm[0], 6), round(snap.arm[1], 6))
    return Motion(Trajectory(arm=[hold, hold]), snap.base, snap.arm, snap.gripper_m)


PRIMITIVES = {"gofromto": gofromto, "move": move, "grip": grip, "ungrip": ungrip, "do": transfer, "cease": transfer,
              "push": push}
"""The primitive of each step kind: the skill set the task planner's actions map to."""


def run_primitive(snap: Snapshot, step: Step) -> Motion:
    """The motion of ``step`` from ``snap``, or StepInfeasible saying why not."""
    return PRIMITIVES[step.kind](snap, step)
