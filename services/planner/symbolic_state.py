"""The symbolic state the planner plans from, and how plan steps change it.

The state is what PDDL sees of the world: where the robot is (an object and
one of its locations, or the pseudo-object ``idle``), what it holds and at
which location, which object has which affordance, and the man_disable pairs.
Applying a step here mirrors the effects of the PDDL actions in
:mod:`services.planner.pddl` (preconditions are the solver's business), so
the feasibility loop and the executive can carry the state forward.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from services.scene.goal import Literal, parse_goal
from services.scene.load import IDLE, derive_can_carry
from services.scene.model import Scene

IDLE_LOC = "loc1"


def loc_name(index: int) -> str:
    """The PDDL name of an object's index-th manipulation point (from 1)."""
    return f"loc{index}"


def loc_index(name: str) -> int:
    """The index of a location name ("loc2" -> 2); ValueError if it is not one."""
    match = re.fullmatch(r"loc([1-9][0-9]*)", name)
    if not match:
        raise ValueError(f"not a location name: {name!r}")
    return int(match.group(1))


@dataclass
class SymbolicState:
    """What the planner knows: robot location, held object, has-facts and disabled pairs."""

    at: tuple[str, str] = (IDLE, IDLE_LOC)
    held: str | None = None
    held_loc: str | None = None
    has: dict[str, set[str]] = field(default_factory=dict)
    disabled: set[tuple[str, str]] = field(default_factory=set)

    def copy(self) -> SymbolicState:
        """An independent copy (sets are copied too)."""
        return SymbolicState(
            at=self.at,
            held=self.held,
            held_loc=self.held_loc,
            has={k: set(v) for k, v in self.has.items()},
            disabled=set(self.disabled),
        )

    def facts(self) -> list[str]:
        """The dynamic facts of the state as sorted ground atoms, e.g. "has_liquid(pot)"."""
        out = [f"at({self.at[0]},{self.at[1]})"]
        if self.held is not None:
            out += [f"gripped({self.held})", "is_robot_carrying"]
            if self.held_loc is not None:
                out.append(f"held_at({self.held},{self.held_loc})")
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

    def apply(self, step: str) -> SymbolicState:
        """The state after a plan step (effects only; see the PDDL actions)."""
        name, *args = step.split()
        new = self.copy()
        if name == "gofromto" and len(args) == 4:
            new.at = (args[2], args[3])
        elif name == "grip" and len(args) == 2:
            new.held, new.held_loc = args[0], args[1]
        elif name == "move" and len(args) == 4:
            new.at = (args[2], args[3])
        elif name == "ungrip" and len(args) == 1:
            new.held = new.held_loc = None
        elif name.startswith("do_") and len(args) == 4:
            receiver, receiver_loc = args[0], args[1]
            new.has.setdefault(receiver, set()).add(name[len("do_") :])
            new.at = (receiver, receiver_loc)
        elif name.startswith("cease_") and len(args) == 4:
            aff = name[len("cease_") :]
            sender, sender_loc, receiver = args[0], args[1], args[2]
            new.has.setdefault(receiver, set()).add(aff)
            new.has.get(sender, set()).discard(aff)
            new.at = (sender, sender_loc)
        else:
            raise ValueError(f"malformed plan step {step!r}")
        return new


def initial_state(scene: Scene) -> SymbolicState:
    """The state a scene starts in: robot at idle, nothing held, has-facts and disables from the file."""
    from services.mocap.facts import initial_has  # the contents geometry gives (a tool in a pot)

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

    facts are WorldState.facts: "has_<a>(OBJ)", "robot_at(OBJ,loc<k>)", ... The robot's
    location follows the PDDL encoding: while holding, at a destination object's point if
    the tool is there, else at the held object's grasp point; empty-handed, at the (first,
    sorted) object point the gripper is at, else ``idle`` ("not at any object"). The
    man_disable pairs are the scene's constraints plus those of ``previous``.
    """
    has: dict[str, set[str]] = {}
    near: list[tuple[str, str]] = []
    for fact in sorted(facts):
        match = _FACT_RE.match(fact.replace(" ", ""))
        if not match:
            continue
        pred, args = match.group(1), match.group(2).split(",")
        if pred.startswith("has_") and len(args) == 1:
            has.setdefault(args[0], set()).add(pred[len("has_") :])
        elif pred == "robot_at" and len(args) == 2:
            near.append((args[0], args[1]))
    hl = loc_name(held_loc) if held is not None and held_loc is not None else None
    others = [n for n in near if n[0] != held]
    if held is not None:
        at = others[0] if others else (held, hl or loc_name(1))
    else:
        at = near[0] if near else (IDLE, IDLE_LOC)
    disabled = {(a, b) for a, b in scene.task.constraints.disable}
    if previous is not None:
        disabled |= previous.disabled
    return SymbolicState(at=at, held=held, held_loc=hl, has=has, disabled=disabled)
