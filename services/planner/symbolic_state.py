"""The symbolic state the planner plans from, and how plan steps change it.

The state is what PDDL sees of the world: where the robot is (an object and
one of its locations, or the pseudo-object ``idle``), what it holds and at
which location, where the held tool's tip was last moved to (``tip_at``: the
PDDL fact ``releasable`` is whether that object receives the tool, see
:mod:`services.planner.resting`), which object has which affordance, and the
man_disable pairs.
Applying a step here mirrors the effects of the PDDL actions in
:mod:`services.planner.pddl` (preconditions are the solver's business), so
the feasibility loop and the executive can carry the state forward.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from services.kernel.contents import initial_has
from services.kernel.goal import Literal, parse_goal
from services.kernel.scene import IDLE, Scene
from services.kernel.scene_loader import derive_can_carry
from services.kernel.step import Step, loc_name

IDLE_LOC = "loc1"


@dataclass
class SymbolicState:
    """What the planner knows: robot location, held object, where its tip is, has-facts and disabled pairs.

    tip_at: the destination of the held object's last move (its tip is there: do and cease
    leave it, grip and ungrip clear it); None while nothing is held or right after a grip.
    """

    at: tuple[str, str] = (IDLE, IDLE_LOC)
    held: str | None = None
    held_loc: str | None = None
    has: dict[str, set[str]] = field(default_factory=dict)
    disabled: set[tuple[str, str]] = field(default_factory=set)
    tip_at: str | None = None

    def copy(self) -> SymbolicState:
        """An independent copy (sets are copied too)."""
        return SymbolicState(
            at=self.at,
            held=self.held,
            held_loc=self.held_loc,
            has={k: set(v) for k, v in self.has.items()},
            disabled=set(self.disabled),
            tip_at=self.tip_at,
        )

    def facts(self) -> list[str]:
        """The dynamic facts of the state as sorted ground atoms, e.g. "has_liquid(pot)"."""
        out = [f"at({self.at[0]},{self.at[1]})"]
        if self.held is not None:
            out += [f"gripped({self.held})", "is_robot_carrying"]
            if self.held_loc is not None:
                out.append(f"held_at({self.held},{self.held_loc})")
            if self.tip_at is not None:
                out.append(f"tip_at({self.tip_at})")
        for obj in sorted(self.has):
            out += [f"has_{aff}({obj})" for aff in sorted(self.has[obj])]
        out += [f"man_disable({a},{b})" for a, b in sorted(self.disabled)]
        return sorted(out)

    def holds(self, literal: Literal, static: frozenset[str] | set[str] = frozenset()) -> bool:
        """Whether a ground literal is true in this state (closed world).

        static: the scene's unchanging facts ("can_carry(ladle)", "able_liquid(bowl)").
        """
        p, args = literal.predicate, literal.args
        if p == "gripped":
            value = self.held == args[0]
        elif p == "is_robot_carrying":
            value = self.held is not None
        elif p == "at":
            value = self.at == (args[0], args[1])
        elif p == "man_disable":
            value = (args[0], args[1]) in self.disabled
        elif p.startswith("has_"):
            value = p[len("has_") :] in self.has.get(args[0], set())
        else:
            value = literal.atom_text() in static
        return value != literal.negated

    def apply(self, step: Step) -> SymbolicState:
        """The state after a plan step (effects only; see the PDDL actions)."""
        new = self.copy()
        args = step.args
        if step.kind in ("gofromto", "move"):
            new.at = (args[2], args[3])
            if step.kind == "move":
                new.tip_at = args[2]
        elif step.kind == "grip":
            new.held, new.held_loc, new.tip_at = args[0], args[1], None
        elif step.kind == "ungrip":  # the open gripper is where it let go: at the released object's grasp
            if self.held is not None and self.held_loc is not None:
                new.at = (self.held, self.held_loc)
            new.held = new.held_loc = new.tip_at = None
        elif step.kind == "push":  # the tool stays in the gripper, back where it is held
            new.at, new.tip_at = (args[0], args[1]), None
        elif step.kind == "do":
            new.has.setdefault(step.subject, set()).add(step.affordance)
            new.at = (args[0], args[1])
        else:  # cease: the sender gives its affordance to the receiver
            new.has.setdefault(args[2], set()).add(step.affordance)
            new.has.get(args[0], set()).discard(step.affordance)
            new.at = (args[0], args[1])
        return new


def initial_state(scene: Scene) -> SymbolicState:
    """The state a scene starts in: robot at idle, nothing held, has-facts and disables from the file."""
    has = {name: kinds for name, kinds in initial_has(scene).items() if kinds}
    disabled = {(a, b) for a, b in scene.task.constraints.disable}
    return SymbolicState(has=has, disabled=disabled)


def goal_literals(scene: Scene) -> list[Literal]:
    """The scene's goal as parsed literals (the loader has validated them)."""
    return [parse_goal(text) for text in scene.task.goal]


def goal_holds(scene: Scene, state: SymbolicState) -> bool:
    """Whether every goal literal of the scene is true in the state."""
    return all(state.holds(lit, static_facts(scene)) for lit in goal_literals(scene))


def static_facts(scene: Scene) -> frozenset[str]:
    """The facts no step changes: can_carry(o) and able_<a>(o), as goal-language atoms."""
    out = {f"can_carry({name})" for name, ok in derive_can_carry(scene).items() if ok}
    for obj in scene.objects:
        out |= {f"able_{aff.name}({obj.name})" for aff in obj.affordances if aff.able}
    return frozenset(out)


_FACT_RE = re.compile(r"^([a-z][a-z0-9_]*)\(([^()]*)\)$")


def state_from_world(scene: Scene, facts: list[str], held: str | None, held_loc: int | None,
                     previous: SymbolicState | None = None) -> SymbolicState:
    """The symbolic state a world state (mocap facts, held object) implies, for replanning.

    facts are WorldState.facts: "has_<a>(OBJ)", "robot_at(OBJ,loc<k>)", "inside(TOOL,BOX)", ...
    The robot's location follows the PDDL encoding: while holding, at a destination object's
    point if the tool is there, else at the held object's grasp point; empty-handed, at the
    (first, sorted) object point the gripper is at, else ``idle`` ("not at any object"). The
    held tool's tip is at the (first, sorted) container its tip is inside of, else at the
    destination it is at. The man_disable pairs are the scene's constraints plus those of
    ``previous``.
    """
    has: dict[str, set[str]] = {}
    near: list[tuple[str, str]] = []
    inside: list[str] = []
    for fact in sorted(facts):
        match = _FACT_RE.match(fact.replace(" ", ""))
        if not match:
            continue
        pred, args = match.group(1), match.group(2).split(",")
        if pred.startswith("has_") and len(args) == 1:
            has.setdefault(args[0], set()).add(pred[len("has_") :])
        elif pred == "robot_at" and len(args) == 2:
            near.append((args[0], args[1]))
        elif pred == "inside" and len(args) == 2 and args[0] == held:
            inside.append(args[1])
    hl = loc_name(held_loc) if held is not None and held_loc is not None else None
    others = [n for n in near if n[0] != held]
    tip_at = None
    if held is not None:
        at = others[0] if others else (held, hl or loc_name(1))
        tip_at = inside[0] if inside else (others[0][0] if others else None)
    else:
        at = near[0] if near else (IDLE, IDLE_LOC)
    disabled = {(a, b) for a, b in scene.task.constraints.disable}
    if previous is not None:
        disabled |= previous.disabled
    return SymbolicState(at=at, held=held, held_loc=hl, has=has, disabled=disabled, tip_at=tip_at)
