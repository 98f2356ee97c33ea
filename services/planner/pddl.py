"""PDDL domain and problem text generated from a scene (paper section III-B-1).

Nothing here knows about ladles or soup: the affordance names, objects and
locations all come from the scene. Everything is emitted in sorted order so
the same scene always gives byte-identical text (and Fast Downward, which is
deterministic on identical input, the same plan).

Encoding choices the paper leaves open:

- ``at(?o ?l)`` is the robot's one location. While carrying, ``move`` takes the
  held object's tip from wherever it is to a destination (the paper prints
  ``move ladle loc1 pot loc1`` with the held object and its grasp first), and
  ``do_a``/``cease_a`` hand the location back to ``at(h hl)``: geometrically the
  gripper is always at the held object's grasp point, so this is true.
- ``held_at(?o ?l)`` records the grasp location; ``has_loc(?o ?l)`` and
  ``loc_<a>(?o ?l)`` say which manipulation points an object has and for which
  affordance (the k-th affordance entry is ``loc<k>``).
- ``man_disable(A B)`` forbids every step that brings A to B or makes them
  interact, with ``idle`` standing for the empty gripper: ``gofromto F T`` is
  blocked by (F, T) and (idle, T), ``grip O`` by (idle, O), ``move H D`` by
  (H, D), ``do_a R S`` by (R, S), ``cease_a S R`` by (S, R).
- ``banned_<kind>(...)`` forbid one action kind only (the feasibility loop's
  "action" mode): ``banned_move(H hl D dl)`` the move of H at hl to D's dl and
  nothing else, ``banned_gofromto(F fl T tl)`` one gofromto, ``banned_reach(T tl)``
  every gofromto to T's tl, ``banned_grip(O l)``, ``banned_ungrip(O C)`` letting go
  of O with its tip in C, ``banned_do_a``/``banned_cease_a`` with the step's arguments.

Physically sensible steps (see :mod:`services.planner.resting`):

- ``ungrip`` needs ``(releasable)``: the held tool's tip is in a container that
  receives it. ``move H hl D dl`` sets it exactly when ``receives(D H)`` (and
  letting go of H in D is not banned), clears it otherwise; ``do``/``cease`` leave
  it (the tip stays where the move put it); ``grip`` and ``ungrip`` clear it. Its
  conditions are static facts, so Fast Downward's grounding turns them into plain
  effects: the search sees no conditional effect.
- ``ungrip O l`` (printed ``ungrip O``, the paper's step: l is where O is held) leaves the robot
  at ``at(O l)``: the open gripper is where it let go, not at the container O's tip rests in, so gripping that
  container next needs a ``gofromto`` to its own grasp point.
- ``gofromto`` goes only to an ``approachable`` object: one the robot can carry
  (to grasp it) or a container (above it).

Pushing (beyond the paper, :mod:`services.kernel.push`): a tool with a ``push`` affordance
has the action ``push ?t ?tl ?o`` instead of ``do_push``/``cease_push``. It needs
``(unreachable ?o)``, a fact the feasibility loop adds when the motion check finds no base
pose that reaches ?o, and ``(pushable ?o)``; its effect is that ?o is reachable again.
``gofromto``, ``grip`` and ``move`` never go to an unreachable object. A push tool may be
laid down where it is (``(lays_down ?o)``: ungrip without a container under its tip);
the motion check makes sure it comes to rest on a surface.

A ban on reaching or gripping an object is about where the object lies, and a push moves it. So the
push also sets ``(pushed ?o)``: the bans found before any push of ?o (``banned_reach``,
``banned_grip``) hold only while ?o is not pushed, and those found on steps after a push
(``banned_reach_pushed``, ``banned_grip_pushed``) only once it is. Without that, a reach that failed
next to where a push left the tool (the loop replans from the world after every push) would stay
banned after the next push moved the object away from it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from services.kernel.goal import parse_goal
from services.kernel.push import is_pushable, push_tools
from services.kernel.scene import IDLE, Scene
from services.kernel.scene_loader import derive_can_carry
from services.kernel.step import PUSH, loc_name
from services.planner import step_deadlines as deadlines
from services.planner.resting import approachable, receives
from services.planner.symbolic_state import SymbolicState, initial_state

DOMAIN_NAME = "affordance-tamp"
_LOC = re.compile(r"^loc[1-9][0-9]*$")
REQUIREMENTS = ("(:requirements :strips :typing :negative-preconditions :disjunctive-preconditions "
                ":conditional-effects :action-costs)")


def affordance_names(scene: Scene) -> list[str]:
    """Every distinct affordance name of the scene, sorted."""
    return sorted({aff.name for obj in scene.objects for aff in obj.affordances})


def planning_objects(scene: Scene) -> list[str]:
    """Objects the planner reasons about: those with affordances (the rest are obstacles), sorted."""
    return sorted(obj.name for obj in scene.objects if obj.affordances)


def relevant_objects(scene: Scene, state: SymbolicState, unreachable: bool = False) -> list[str]:
    """Planning objects that can matter for the goal, sorted.

    Steps only change has_<a> facts of the affordance a they name, so an object
    none of whose affordances the goal (or a deadline) mentions can only add steps to a plan -
    unless the goal names it, or the robot is at it or holds it. Dropping the
    others keeps every optimal plan and shrinks grounding (quadratic in objects).
    unreachable: some object is unreachable, so the push tools matter too.
    """
    texts = [*scene.task.goal, *(d.literal for d in scene.task.constraints.within)]
    kinds = {lit.affordance for lit in (parse_goal(t) for t in texts) if lit.affordance}
    named = {arg for t in texts for arg in parse_goal(t).args}
    keep = named | {state.at[0]} | ({state.held, state.tip_at} - {None} if state.held else set())
    if unreachable:  # a push may be what makes one of them reachable
        kinds.add(PUSH)
    return sorted(
        obj.name for obj in scene.objects
        if obj.affordances and (obj.name in keep or any(a.name in kinds for a in obj.affordances))
    )


def location_count(scene: Scene) -> int:
    """How many loc<k> symbols the problem needs (at least 1, for idle)."""
    return max([1, *(len(obj.affordances) for obj in scene.objects)])


def domain_pddl(scene: Scene) -> str:
    """The domain: fixed predicates and skills plus do_/cease_ per affordance."""
    affs = affordance_names(scene)
    preds = [
        "(gripped ?o - obj)",
        "(at ?o - obj ?l - loc)",
        "(can_carry ?o - obj)",
        "(is_robot_carrying)",
        "(man_disable ?o1 - obj ?o2 - obj)",
        "(has_loc ?o - obj ?l - loc)",
        "(held_at ?o - obj ?l - loc)",
        "(receives ?c - obj ?o - obj)",
        "(approachable ?o - obj)",
        "(releasable)",
        "(banned_reach ?t - obj ?tl - loc)",
        "(banned_gofromto ?f - obj ?fl - loc ?t - obj ?tl - loc)",
        "(banned_grip ?o - obj ?l - loc)",
        "(banned_move ?h - obj ?hl - loc ?d - obj ?dl - loc)",
        "(banned_ungrip ?o - obj ?c - obj)",
    ]
    pushing = PUSH in affs
    if pushing:
        preds += ["(unreachable ?o - obj)", "(pushable ?o - obj)", "(lays_down ?o - obj)",
                  "(banned_push ?t - obj ?tl - loc ?o - obj)", "(pushed ?o - obj)",
                  "(banned_reach_pushed ?t - obj ?tl - loc)", "(banned_grip_pushed ?o - obj ?l - loc)"]
    for a in affs:
        preds += [f"(has_{a} ?o - obj)", f"(able_{a} ?o - obj)", f"(loc_{a} ?o - obj ?l - loc)"]
        if a != PUSH:
            preds += [f"(banned_do_{a} ?r - obj ?rl - loc ?s - obj ?sl - loc)",
                      f"(banned_cease_{a} ?s - obj ?sl - loc ?r - obj ?rl - loc)"]
    preds += deadlines.domain_predicates(scene)
    actions = [_GOFROMTO, _MOVE, _GRIP, _UNGRIP] if not pushing else [_with_push(a) for a in
                                                                       (_GOFROMTO, _MOVE, _GRIP, _UNGRIP)]
    for a in affs:
        if a != PUSH:
            actions += [_do_action(a), _cease_action(a)]
    if pushing:
        actions.append(_PUSH)
    counted = bool(deadlines.step_deadlines(scene))
    if counted:
        actions = [deadlines.with_counter(a) for a in actions] + deadlines.bookkeeping_actions(scene)
    lines = [
        f"(define (domain {DOMAIN_NAME})",
        f"  {REQUIREMENTS}",
        "  (:types obj loc stepnum)" if counted else "  (:types obj loc)",
        f"  (:constants {IDLE} - obj)",
        "  (:predicates",
        *(f"    {p}" for p in preds),
        "  )",
        "  (:functions (total-cost) - number)",
        *actions,
        ")",
    ]
    return "\n".join(lines) + "\n"


_COST = "(increase (total-cost) 1)"

_GOFROMTO = f"""  (:action gofromto
    :parameters (?from - obj ?fl - loc ?to - obj ?tl - loc)
    :precondition (and (not (is_robot_carrying)) (at ?from ?fl) (has_loc ?to ?tl) (approachable ?to)
                       (not (man_disable ?from ?to)) (not (man_disable {IDLE} ?to))
                       (not (banned_reach ?to ?tl)) (not (banned_gofromto ?from ?fl ?to ?tl)))
    :effect (and (not (at ?from ?fl)) (at ?to ?tl) {_COST}))"""

_MOVE = f"""  (:action move
    :parameters (?from - obj ?fl - loc ?to - obj ?tl - loc)
    :precondition (and (is_robot_carrying) (gripped ?from) (held_at ?from ?fl)
                       (has_loc ?to ?tl) (not (man_disable ?from ?to)) (not (banned_move ?from ?fl ?to ?tl)))
    :effect (and (forall (?x - obj ?xl - loc) (not (at ?x ?xl))) (at ?to ?tl)
                 (when (and (receives ?to ?from) (not (banned_ungrip ?from ?to))) (releasable))
                 (when (or (not (receives ?to ?from)) (banned_ungrip ?from ?to)) (not (releasable)))
                 {_COST}))"""

_GRIP = f"""  (:action grip
    :parameters (?o - obj ?l - loc)
    :precondition (and (not (gripped ?o)) (not (is_robot_carrying)) (at ?o ?l) (can_carry ?o)
                       (has_loc ?o ?l) (not (man_disable {IDLE} ?o)) (not (banned_grip ?o ?l)))
    :effect (and (gripped ?o) (is_robot_carrying) (held_at ?o ?l) (not (releasable)) {_COST}))"""

_UNGRIP = f"""  (:action ungrip
    :parameters (?o - obj ?l - loc)
    :precondition (and (gripped ?o) (held_at ?o ?l) (releasable))
    :effect (and (not (gripped ?o)) (not (is_robot_carrying)) (not (releasable))
                 (forall (?x - obj ?xl - loc) (not (at ?x ?xl))) (at ?o ?l)
                 (not (held_at ?o ?l)) {_COST}))"""


_PUSH = f"""  (:action push
    :parameters (?t - obj ?tl - loc ?o - obj)
    :precondition (and (gripped ?t) (held_at ?t ?tl) (loc_push ?t ?tl) (unreachable ?o) (pushable ?o)
                       (not (banned_push ?t ?tl ?o)))
    :effect (and (not (unreachable ?o)) (pushed ?o) (forall (?x - obj ?xl - loc) (not (at ?x ?xl))) (at ?t ?tl)
                 (not (releasable)) {_COST}))"""

_WITH_PUSH = {
    "(:action gofromto": [
        ("(approachable ?to)", "(approachable ?to) (not (unreachable ?to))"),
        ("(not (banned_reach ?to ?tl))", "(or (pushed ?to) (not (banned_reach ?to ?tl)))\n"
         "                       (or (not (pushed ?to)) (not (banned_reach_pushed ?to ?tl)))"),
    ],
    "(:action move": [("(has_loc ?to ?tl)", "(has_loc ?to ?tl) (not (unreachable ?to))")],
    "(:action grip": [
        ("(can_carry ?o)", "(can_carry ?o) (not (unreachable ?o))"),
        ("(not (banned_grip ?o ?l))", "(or (pushed ?o) (not (banned_grip ?o ?l)))\n"
         "                       (or (not (pushed ?o)) (not (banned_grip_pushed ?o ?l)))"),
    ],
    "(:action ungrip": [("(releasable))", "(or (releasable) (lays_down ?o)))")],
}


def _with_push(action: str) -> str:
    """An action of a scene with push tools: no step goes to an unreachable object, bans on reaching and gripping
    an object hold for where it lies (before or after a push), push tools may be laid down."""
    for head, edits in _WITH_PUSH.items():
        if head in action:
            for old, new in edits:
                assert old in action, (head, old)
                action = action.replace(old, new, 1)
            return action
    return action


def _do_action(a: str) -> str:
    """Receiver ?r (held at ?rl) takes affordance a from sender ?s where the robot is."""
    return f"""  (:action do_{a}
    :parameters (?r - obj ?rl - loc ?s - obj ?sl - loc)
    :precondition (and (gripped ?r) (held_at ?r ?rl) (at ?s ?sl) (loc_{a} ?r ?rl) (loc_{a} ?s ?sl)
                       (able_{a} ?r) (has_{a} ?s) (not (man_disable ?r ?s)) (not (banned_do_{a} ?r ?rl ?s ?sl)))
    :effect (and (has_{a} ?r) (not (at ?s ?sl)) (at ?r ?rl) {_COST}))"""


def _cease_action(a: str) -> str:
    """Held sender ?s gives affordance a to receiver ?r where the robot is, and loses it."""
    return f"""  (:action cease_{a}
    :parameters (?s - obj ?sl - loc ?r - obj ?rl - loc)
    :precondition (and (gripped ?s) (held_at ?s ?sl) (at ?r ?rl) (loc_{a} ?s ?sl) (loc_{a} ?r ?rl)
                       (has_{a} ?s) (able_{a} ?r) (not (man_disable ?s ?r)) (not (banned_cease_{a} ?s ?sl ?r ?rl)))
    :effect (and (has_{a} ?r) (not (has_{a} ?s)) (not (at ?r ?rl)) (at ?s ?sl) {_COST}))"""


Ban = tuple[str, ...]
"""A banned_<kind> fact as (predicate, *arguments), e.g. ("banned_move", "ladle", "loc1", "spoon", "loc1")."""


def problem_facts(scene: Scene, state: SymbolicState | None = None,
                  extra_disable: Iterable[tuple[str, str]] = (), prune: bool = False,
                  banned: Iterable[Ban] = ()) -> list[str]:
    """The initial facts of the problem as PDDL atoms "(pred a b)", sorted, without duplicates.

    prune: leave out objects irrelevant to the goal (see :func:`relevant_objects`).
    banned: banned_<kind> facts (the action mode's constraints).
    """
    state = state if state is not None else initial_state(scene)
    bans = {tuple(b) for b in banned}
    unreachable = any(b[0] == "unreachable" for b in bans)
    objects = set(relevant_objects(scene, state, unreachable) if prune else planning_objects(scene)) | {IDLE}
    can_carry = derive_can_carry(scene)
    facts: set[tuple[str, ...]] = {("has_loc", IDLE, loc_name(1)), ("at", *state.at)}
    for obj in scene.objects:
        if obj.name not in objects:
            continue
        if can_carry.get(obj.name):
            facts.add(("can_carry", obj.name))
        for k, aff in enumerate(obj.affordances, start=1):
            facts.add(("has_loc", obj.name, loc_name(k)))
            facts.add((f"loc_{aff.name}", obj.name, loc_name(k)))
            if aff.able:
                facts.add((f"able_{aff.name}", obj.name))
    facts |= {("receives", c, o) for c, o in receives(scene) if c in objects and o in objects}
    facts |= {("approachable", o) for o in approachable(scene) if o in objects}
    if push_tools(scene):
        facts |= {("lays_down", t.name) for t in push_tools(scene) if t.name in objects}
        facts |= {("pushable", o.name) for o in scene.objects
                  if o.name in objects and o.affordances and is_pushable(o, bool(can_carry.get(o.name)))}
    affs = set(affordance_names(scene))
    for obj, names in state.has.items():
        if obj in objects:
            facts.update((f"has_{a}", obj) for a in names if a in affs)
    if state.held is not None:
        facts.update({("gripped", state.held), ("is_robot_carrying",)})
        if state.held_loc is not None:
            facts.add(("held_at", state.held, state.held_loc))
        if ("receives", state.tip_at, state.held) in facts and ("banned_ungrip", state.held, state.tip_at) not in bans:
            facts.add(("releasable",))
    for a, b in sorted(set(state.disabled) | set(extra_disable)):
        if a in objects and b in objects:
            facts.add(("man_disable", a, b))
    facts |= {ban for ban in bans if all(arg in objects for arg in ban[1:] if not _LOC.match(arg))}
    return ["(" + " ".join(f) + ")" for f in sorted(facts)]


def problem_pddl(scene: Scene, state: SymbolicState | None = None,
                 extra_disable: Iterable[tuple[str, str]] = (), prune: bool = False,
                 banned: Iterable[Ban] = ()) -> str:
    """The problem: objects, initial state (from ``state`` or the scene), goal, minimise total-cost.

    prune: leave out objects irrelevant to the goal (same optimal plans, faster grounding).
    banned: banned_<kind> facts (the action mode's constraints).
    """
    state = state if state is not None else initial_state(scene)
    banned = list(banned)
    unreachable = any(b[0] == "unreachable" for b in banned)
    objects = relevant_objects(scene, state, unreachable) if prune else planning_objects(scene)
    locs = [loc_name(k) for k in range(1, location_count(scene) + 1)]
    goal = [parse_goal(text).pddl() for text in scene.task.goal]
    lines = [
        f"(define (problem {_symbol(scene.name)})",
        f"  (:domain {DOMAIN_NAME})",
        "  (:objects",
    ]
    if objects:
        lines.append(f"    {' '.join(objects)} - obj")
    lines += [
        f"    {' '.join(locs)} - loc",
        *deadlines.problem_objects(scene),
        "  )",
        "  (:init",
        "    (= (total-cost) 0)",
        *(f"    {f}" for f in problem_facts(scene, state, extra_disable, prune, banned)),
        *(f"    {f}" for f in deadlines.problem_facts(scene)),
        "  )",
        "  (:goal (and",
        *(f"    {g}" for g in [*goal, *deadlines.goal_atoms(scene)]),
        "  ))",
        "  (:metric minimize (total-cost))",
        ")",
    ]
    return "\n".join(lines) + "\n"


def _symbol(name: str) -> str:
    """A PDDL-safe problem name from a free-form scene name."""
    cleaned = "".join(c if c.isalnum() or c in "-_" else "-" for c in name.lower()).strip("-_")
    return cleaned if cleaned and cleaned[0].isalpha() else f"scene-{cleaned or 'unnamed'}"
