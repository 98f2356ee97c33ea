"""The one list of contacts between the robot and the world that are not collisions, and why each is allowed.

Everything else the contact check reports is a collision. Each rule is narrow: it
names which robot parts, which object by its role in what the robot is doing now,
and a geometric condition where the role alone would be too broad.

Roles come from the robot's state and its running command (both known to the
simulator and both in every log): ``held`` the object in the gripper, ``handling``
the object the gripper is about to grasp, grasping or releasing (see
:func:`handled_object`), ``pushing`` the object a push command slides with the held
tool (see :func:`pushed_object`), ``tip`` where the held tool's tip is (its
manipulation point plus EE, in the world).

Not checked at all, so no rule is needed: a body resting on another (a pot on its
table) is no robot contact, and the robot against what it holds or against itself is
not looked at.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from services.kernel.push import PUSH_STANDOFF_M, PUSH_TIP_RADIUS_M
from services.kernel.robot_contacts import Overlap
from services.kernel.solids import Solid
from services.kernel.step import Step
from services.kernel.stretch_urdf import GRIPPER_LINKS

RESTING_TOLERANCE_M = 0.02
"""A held object whose bottom is this close to a body's support surface rests on it (the
simulator's own tolerance for what catches a released object, robot_bridge/world.py)."""
TIP_ABOVE_RIM_M = 0.02
"""A tool tip up to this far above a container's rim still counts as in it (it is leaving or entering)."""
PUSH_REACH_M = PUSH_STANDOFF_M + 0.01
"""A pushing tip up to this far beyond its radius from the object's side counts as at it: the standoff a push
starts and ends at, plus 1 cm for a tool whose scene box reaches past its round tip."""
PUSH_SLACK_M = 0.005
"""A tip up to this far inside its radius still pushes (the simulator keeps it at the radius; a log's body
poses may lag the robot's by a tick). Deeper, the object is not sliding: the tool goes into it."""


@dataclass(frozen=True)
class Roles:
    """What the robot is doing: what it holds, what it is gripping or releasing, where the tool tip is, what
    it pushes."""

    held: str | None = None
    handling: str | None = None
    tip: np.ndarray | None = None
    pushing: str | None = None


def handled_object(command_kind: str | None, command_object: str, held: str | None) -> str | None:
    """The object the running command's gripper goes for: that of a grip or an ungrip, and that of a
    trajectory made with the gripper empty (a gofromto: the planner lowers the open fingers around
    the object it is about to grasp, services/motion/arm.py ignores it there)."""
    if not command_object:
        return None
    if command_kind in ("grip", "ungrip") or (command_kind == "trajectory" and held is None):
        return command_object
    return None


def pushed_object(step: Step | None, command_object: str) -> str | None:
    """The object the running command slides with the held tool: its object when its step is a push."""
    if step is None or step.kind != "push" or not command_object:
        return None
    return command_object


@dataclass(frozen=True)
class AllowedContact:
    """A rule: its name, the reason it is not a collision, and the test of an overlap."""

    name: str
    reason: str
    applies: Callable[[Overlap, Roles, Mapping[str, Solid]], bool]


def _grasped(o: Overlap, roles: Roles, solids: Mapping[str, Solid]) -> bool:
    return not o.held and o.link in GRIPPER_LINKS and o.object == roles.held


def _grasping(o: Overlap, roles: Roles, solids: Mapping[str, Solid]) -> bool:
    return not o.held and o.link in GRIPPER_LINKS and o.object == roles.handling


def _dipping(o: Overlap, roles: Roles, solids: Mapping[str, Solid]) -> bool:
    body = solids.get(o.object)
    return (o.held and o.link == roles.held and roles.tip is not None and body is not None
            and body.contains(roles.tip, above_rim_m=TIP_ABOVE_RIM_M))


def tip_at_side(body: Solid, tip: np.ndarray) -> bool:
    """Whether a pushing tip is at the body's side: at its height, and its distance from the body's
    footprint (its box seen from above) within PUSH_SLACK_M inside to PUSH_REACH_M beyond the tip's radius."""
    local = body.pose[:3, :3].T @ (np.asarray(tip, dtype=float) - body.pose[:3, 3])
    length, width, height = body.size_m
    if not 0.0 <= local[2] <= height:
        return False
    distance = float(np.hypot(max(abs(local[0]) - length / 2, 0.0), max(abs(local[1]) - width / 2, 0.0)))
    return PUSH_TIP_RADIUS_M - PUSH_SLACK_M <= distance <= PUSH_TIP_RADIUS_M + PUSH_REACH_M


def _pushing(o: Overlap, roles: Roles, solids: Mapping[str, Solid]) -> bool:
    body = solids.get(o.object)
    return (o.held and o.link == roles.held and o.object == roles.pushing and roles.tip is not None
            and body is not None and tip_at_side(body, roles.tip))


def _resting(o: Overlap, roles: Roles, solids: Mapping[str, Solid]) -> bool:
    held, body = solids.get(o.link), solids.get(o.object)
    if not o.held or held is None or body is None:
        return False
    return abs(held.bottom_z() - body.support_z()) <= RESTING_TOLERANCE_M


ALLOWED_CONTACTS: tuple[AllowedContact, ...] = (
    AllowedContact(
        "grasped", "the gripper and fingers hold the object in the gripper: touching it is what holding is",
        _grasped),
    AllowedContact(
        "grasping", "on the way to an object to grasp, waiting there for the grip, and during its grip or ungrip "
        "the fingers are lowered around it, close on it, open and slide up off it", _grasping),
    AllowedContact(
        "dipping", "the held tool may pass through the walls of the container its tip is in: the simulator "
        "holds it rigid where a real tool enters tilted, and the planner checks only the tip there "
        "(services/motion/arm.py, tip_only)", _dipping),
    AllowedContact(
        "resting", "the held object touches the surface it rests on when it is picked up and set down "
        f"(its bottom within {RESTING_TOLERANCE_M} m of that surface)", _resting),
    AllowedContact(
        "pushing", "the held tool touches the object a push command slides with its tip: pushing it is "
        "what the step does. Only while the tip is at the object's side (from "
        f"{PUSH_SLACK_M} m inside to {PUSH_REACH_M} m beyond its {PUSH_TIP_RADIUS_M} m radius): a tool "
        "whose tip goes into the object (it did not slide: something blocks it) collides", _pushing),
)


def allowed_by(overlap: Overlap, roles: Roles, solids: Mapping[str, Solid]) -> AllowedContact | None:
    """The rule that allows this overlap, or None: it is a collision."""
    for rule in ALLOWED_CONTACTS:
        if rule.applies(overlap, roles, solids):
            return rule
    return None


def collisions(overlaps: list[Overlap], roles: Roles, solids: Mapping[str, Solid]) -> list[Overlap]:
    """The overlaps no rule allows."""
    return [o for o in overlaps if allowed_by(o, roles, solids) is None]
