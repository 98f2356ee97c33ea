"""Step deadlines compiled into classical PDDL: a step counter and one bookkeeping action per deadline.

``{"literal": L, "steps": N}`` asks that L hold in some state the plan reaches after at
most N steps. Fast Downward's optimal configuration (A* with LM-cut) supports neither
conditional effects nor axioms, so the encoding uses only STRIPS with typing:

- objects ``c0 .. cH`` of type ``stepnum`` (H = the largest N, plus one), facts
  ``(now c0)`` and ``(next ci ci+1)``, and ``(next cH cH)`` so the counter saturates;
- every skill gets two trailing parameters ``?now ?then - stepnum`` with precondition
  ``(now ?now) (next ?now ?then)`` and effect ``(not (now ?now)) (now ?then)``: each
  step advances the counter by one;
- per deadline k a zero-cost action ``deadline_k ?c ?a1 ..`` that needs L, ``(now ?c)`` and
  ``(bound_k ?c)`` (true for c0 .. cN) and adds ``(met_k)``, which the goal requires. The
  domain cannot name the problem's objects, so L's arguments are parameters pinned by
  the problem fact ``(args_k a1 ..)``.

A plan meets the deadline exactly when L holds after some prefix of at most N steps,
and the bookkeeping actions cost nothing, so the optimal plan among those meeting every
deadline keeps its cost. :func:`decode_action` turns a plan line back into the paper's
step: bookkeeping actions disappear and the two counter arguments are dropped.
Without step deadlines nothing here is emitted and the PDDL is what it always was.
"""

from __future__ import annotations

import re

import msgspec

from services.kernel.goal import parse_goal
from services.kernel.scene import Deadline, Scene
from services.kernel.step import ARITY, Step

_LOC = re.compile(r"^loc[1-9][0-9]*$")

BOOKKEEPING = "deadline_"
"""Prefix of the zero-cost actions that mark a deadline met; they are not robot steps."""

COUNTER_PARAMS = "?now ?then - stepnum"


def step_deadlines(scene: Scene) -> list[tuple[int, Deadline]]:
    """The deadlines with a step bound, numbered from 1 in scene order."""
    return [(k, d) for k, d in enumerate(scene.task.constraints.within, start=1) if d.steps is not None]


def without_deadlines(scene: Scene, dropped: list[Deadline]) -> Scene:
    """The scene with some deadlines left out (by identity), e.g. to find which one blocks the goal."""
    kept = [d for d in scene.task.constraints.within if all(d is not x for x in dropped)]
    constraints = msgspec.structs.replace(scene.task.constraints, within=kept)
    return msgspec.structs.replace(scene, task=msgspec.structs.replace(scene.task, constraints=constraints))


def counter_size(scene: Scene) -> int:
    """How many stepnum objects the counter needs (0: no step deadlines)."""
    bounds = [d.steps for _, d in step_deadlines(scene) if d.steps is not None]
    return max(bounds) + 2 if bounds else 0


def domain_predicates(scene: Scene) -> list[str]:
    """The counter's predicates and each deadline's bound and met facts."""
    if not step_deadlines(scene):
        return []
    preds = ["(now ?c - stepnum)", "(next ?c1 - stepnum ?c2 - stepnum)"]
    for k, deadline in step_deadlines(scene):
        preds += [f"(bound_{k} ?c - stepnum)", f"(met_{k})"]
        params = _params(deadline)
        if params:
            preds.append(f"(args_{k} {params})")
    return preds


def _params(deadline: Deadline) -> str:
    """The literal's arguments as typed parameters "?a1 - obj ?a2 - loc"."""
    args = parse_goal(deadline.literal).args
    return " ".join(f"?a{i} - {'loc' if _LOC.match(a) else 'obj'}" for i, a in enumerate(args, start=1))


def with_counter(action: str) -> str:
    """A skill's PDDL text with the counter's parameters, precondition and effect added."""
    params_end = action.index(")", action.index(":parameters"))
    action = f"{action[:params_end]} {COUNTER_PARAMS}{action[params_end:]}"
    action = action.replace(":precondition (and ", ":precondition (and (now ?now) (next ?now ?then) ", 1)
    return action.replace(":effect (and ", ":effect (and (not (now ?now)) (now ?then) ", 1)


def bookkeeping_actions(scene: Scene) -> list[str]:
    """One zero-cost action per step deadline: the literal holds while the counter is within bound."""
    actions = []
    for k, deadline in step_deadlines(scene):
        literal = parse_goal(deadline.literal)
        names = [f"?a{i}" for i in range(1, len(literal.args) + 1)]
        atom = f"({' '.join((literal.predicate, *names))})"
        holds = f"(not {atom})" if literal.negated else atom
        pinned = f" (args_{k} {' '.join(names)})" if names else ""
        actions.append(f"""  (:action {BOOKKEEPING}{k}
    :parameters (?c - stepnum {_params(deadline)})
    :precondition (and (now ?c) (bound_{k} ?c){pinned} {holds})
    :effect (and (met_{k})))""")
    return actions


def problem_objects(scene: Scene) -> list[str]:
    """The counter's objects line, or nothing."""
    size = counter_size(scene)
    return [f"    {' '.join(f'c{i}' for i in range(size))} - stepnum"] if size else []


def problem_facts(scene: Scene) -> list[str]:
    """The counter at c0, its successor chain (saturating), and each deadline's bound."""
    size = counter_size(scene)
    if not size:
        return []
    facts = ["(now c0)", *(f"(next c{i} c{min(i + 1, size - 1)})" for i in range(size))]
    for k, deadline in step_deadlines(scene):
        facts += [f"(bound_{k} c{i})" for i in range((deadline.steps or 0) + 1)]
        args = parse_goal(deadline.literal).args
        if args:
            facts.append(f"(args_{k} {' '.join(args)})")
    return facts


def goal_atoms(scene: Scene) -> list[str]:
    """Every step deadline must have been marked met."""
    return [f"(met_{k})" for k, _ in step_deadlines(scene)]


def decode_action(text: str) -> Step | None:
    """The robot step a plan line names ("(grip ladle loc1 c0 c1)"), None for bookkeeping actions.

    Without counter arguments it is :meth:`Step.from_pddl` (the domain's ``ungrip O l`` is the paper's
    ``ungrip O``).
    """
    words = text.strip().strip("()").lower().split()
    if not words or words[0].startswith(BOOKKEEPING):
        return None
    kind = next((p[:-1] for p in ("do_", "cease_") if words[0].startswith(p)), words[0])
    arity = ARITY.get(kind)
    if arity is not None:
        arity += kind == "ungrip"  # the domain's ungrip also names the location it is held at
        if len(words) - 1 == arity + 2:
            words = words[: arity + 1]
    return Step.from_pddl(" ".join(words))
