"""How the executive sees the world: the live scene, the motion planner's snapshot, and what a change touches.

Pure functions and a small value class, no threads and no bus, so the replay
verifier recomputes a plan from a logged world state exactly as the executive
planned it, and tests drive the change rules with plain messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgspec

from services.kernel import messages as m
from services.kernel.scene import Scene, SceneObject
from services.kernel.step import Step
from services.planner.swept_area import FootprintMemo, Sweep, footprints

RELEVANT_EVENTS = ("moved", "removed", "lost", "fact_removed")
MOVED_REPLAN_M = 0.05
"""An object the rest of the plan uses that is this far from where it was planned with: replan."""


def live_scene(scene: Scene, world: m.WorldState) -> Scene:
    """The scene without the objects the world no longer has (removed ones are absent from it)."""
    present = {o.name for o in world.objects}
    return msgspec.structs.replace(scene, objects=[o for o in scene.objects if o.name in present])


def motion_world(scene: Scene, world: m.WorldState) -> m.MotionWorld:
    """The motion planner's snapshot of the observed world."""
    return m.MotionWorld(scene=scene, robot=world.robot, arm=world.arm, objects=list(world.objects),
                         held=world.held, held_loc=world.held_loc)


@dataclass
class PlanWatch:
    """What a running plan relies on, and whether a change of the world touches the rest of it.

    planned_at: where every object was when the plan was made. sweep: what the running
    step's trajectory sweeps (None between steps); clear: the bodies that lay in it when the
    step began (the motion planner judged those).
    """

    plan: list[Step] = field(default_factory=list)
    planned_at: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    sweep: Sweep | None = None
    clear: set[str] = field(default_factory=set)
    objects: dict[str, SceneObject] = field(default_factory=dict)
    footprint_memo: FootprintMemo = field(default_factory=dict, repr=False, compare=False)

    def start_step(self, sweep: Sweep, world: m.WorldState, objects: dict[str, SceneObject]) -> None:
        """A step's trajectory begins: watch what it sweeps for bodies that come into it."""
        self.sweep, self.objects = sweep, objects
        self.clear = set(sweep.bodies_entering(world.robot, footprints(objects, world, set(), self.footprint_memo)))

    def end_step(self) -> None:
        self.sweep = None

    def path_blocked(self, world: m.WorldState, step: Step) -> str:
        """Why the rest of the running trajectory is not clear ("" when it is): a body came into it."""
        if self.sweep is None:
            return ""
        ignore = self.clear | {world.held or ""} | {name for name in step.objects
                                                     if step.handles(name) or step.pushes(name)}
        entering = self.sweep.bodies_entering(world.robot, footprints(self.objects, world, ignore, self.footprint_memo))
        return f"path blocked by {entering[0]}" if entering else ""

    def objects_from(self, index: int) -> set[str]:
        """The objects steps ``index``.. name."""
        return set().union(*(step.objects for step in self.plan[index:]))

    def event_matters(self, event: m.WorldEvent, index: int, held: str | None) -> bool:
        """Whether a world event touches steps ``index``.. (the plan's own doings do not)."""
        if event.kind not in RELEVANT_EVENTS or event.object == held:
            return False
        running = self.plan[index] if index < len(self.plan) else None
        if event.kind == "moved" and running is not None and (running.handles(event.object)
                                                              or running.pushes(event.object)):
            return False  # the object this grip/ungrip handles, or this push slides, moves because of it
        if event.kind == "fact_removed" and not event.detail.startswith("has_"):
            return False  # where the gripper is, what is inside what: consequences of our own steps
        return event.object in self.objects_from(index)

    def change_in(self, world: m.WorldState, index: int, *, during: bool) -> str:
        """Why the rest of the plan no longer holds in ``world`` ("" if it does): an object moved or gone.

        during: step ``index`` is running (so what it picks up or puts down moves as it should).
        """
        now = {o.name: o.pose.position for o in world.objects}
        done = self.plan[: index + 1] if during else self.plan[:index]
        # objects this plan has picked up or put down by now move because of it (a plan made with the
        # tool in hand has no grip of it, but its ungrip drops it all the same)
        handled = {s.subject for s in done if s.kind in ("grip", "ungrip")} | {world.held}
        handled |= {s.args[2] for s in done if s.kind == "push"}
        for name in sorted(self.objects_from(index)):
            if name in handled or name not in self.planned_at:
                continue
            if name not in now:
                return f"world changed: removed {name} no longer present"
            moved = math.dist(now[name], self.planned_at[name])
            if moved > MOVED_REPLAN_M:
                return f"world changed: moved {name} {moved:.3f} m"
        if during and index < len(self.plan):
            return self.path_blocked(world, self.plan[index])
        return ""
