"""Uniform-cost search over the symbolic states of a translated (SAS) task.

The state-aware feasibility loop needs what a single PDDL constraint cannot
say: "this step failed *from this state*", so the same step from another state
stays allowed (the paper's own suggestion: a graph of environment states,
searched breadth first). The states and actions come from Fast Downward's
translator output for the generated PDDL, so the action semantics stay in one
place (the domain), and this module only reads the SAS task and searches it.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

from services.kernel.step import Step
from services.planner.step_deadlines import decode_action

State = tuple[int, ...]


@dataclass(frozen=True)
class Operator:
    """A ground action: name ("grip ladle loc1"), prevail (var, val), effects (var, pre or -1, post)."""

    name: str
    step: Step | None  # None: a step deadline's bookkeeping action (no robot step)
    prevail: tuple[tuple[int, int], ...]
    effects: tuple[tuple[int, int, int], ...]
    cost: int

    def applicable(self, state: State) -> bool:
        """Whether its conditions hold in the state."""
        return all(state[v] == x for v, x in self.prevail) and all(
            pre == -1 or state[v] == pre for v, pre, _ in self.effects
        )

    def apply(self, state: State) -> State:
        """The successor state."""
        values = list(state)
        for v, _, post in self.effects:
            values[v] = post
        return tuple(values)


@dataclass
class SasTask:
    """The parts of a SAS task the search needs."""

    variables: list[list[str]]
    init: State
    goal: tuple[tuple[int, int], ...]
    operators: list[Operator]
    metric: bool

    def is_goal(self, state: State) -> bool:
        """Whether the state satisfies the goal."""
        return all(state[v] == x for v, x in self.goal)

    def describe(self, state: State) -> list[str]:
        """The true atoms of a state, sorted (for logs and constraints)."""
        out = []
        for v, value in enumerate(state):
            text = self.variables[v][value]
            if text.startswith("Atom "):
                out.append(text[len("Atom ") :].replace(", ", ","))
        return sorted(out)


def parse_sas(text: str) -> SasTask:
    """Parse the translator's SAS text (version 3); axioms are not used by our domain."""
    lines = iter(text.splitlines())

    def section(name: str) -> None:
        line = next(lines)
        if line != name:
            raise ValueError(f"SAS: expected {name}, got {line!r}")

    section("begin_version")
    next(lines)
    section("end_version")
    section("begin_metric")
    metric = next(lines).strip() == "1"
    section("end_metric")
    variables: list[list[str]] = []
    for _ in range(int(next(lines))):
        section("begin_variable")
        next(lines)  # name
        next(lines)  # axiom layer
        values = [next(lines) for _ in range(int(next(lines)))]
        section("end_variable")
        variables.append(values)
    for _ in range(int(next(lines))):
        section("begin_mutex_group")
        for _ in range(int(next(lines))):
            next(lines)
        section("end_mutex_group")
    section("begin_state")
    init = tuple(int(next(lines)) for _ in variables)
    section("end_state")
    section("begin_goal")
    goal = tuple(tuple(int(x) for x in next(lines).split()) for _ in range(int(next(lines))))
    section("end_goal")
    operators = []
    for _ in range(int(next(lines))):
        section("begin_operator")
        name = next(lines).strip()
        prevail = tuple(tuple(int(x) for x in next(lines).split()) for _ in range(int(next(lines))))
        effects = []
        for _ in range(int(next(lines))):
            parts = [int(x) for x in next(lines).split()]
            if parts[0] != 0:
                raise ValueError("SAS: conditional effects are not supported")
            effects.append((parts[1], parts[2], parts[3]))
        cost = int(next(lines))
        section("end_operator")
        operators.append(Operator(name, decode_action(name), prevail, tuple(effects), cost if metric else 1))
    operators.sort(key=lambda op: op.name)  # deterministic tie-breaking: by step text
    return SasTask(variables, init, goal, operators, metric)  # type: ignore[arg-type]


@dataclass
class SearchResult:
    """A plan as (state before, operator) pairs, or None with the number of states expanded."""

    path: list[tuple[State, Operator]] | None
    cost: int
    expanded: int
    limit_reached: bool = False


def uniform_cost(task: SasTask, blocked: set[tuple[State, str]] = frozenset(),  # type: ignore[assignment]
                 max_expansions: int = 200_000) -> SearchResult:
    """Cheapest plan avoiding the blocked (state, step) edges; ties broken by insertion order."""
    counter = 0
    frontier: list[tuple[int, int, State]] = [(0, 0, task.init)]
    parent: dict[State, tuple[State, Operator] | None] = {task.init: None}
    best: dict[State, int] = {task.init: 0}
    closed: set[State] = set()
    while frontier:
        g, _, state = heapq.heappop(frontier)
        if state in closed:
            continue
        closed.add(state)
        if task.is_goal(state):
            path: list[tuple[State, Operator]] = []
            node = state
            while parent[node] is not None:
                prev, op = parent[node]  # type: ignore[misc]
                path.append((prev, op))
                node = prev
            return SearchResult(path[::-1], g, len(closed))
        if len(closed) >= max_expansions:
            return SearchResult(None, 0, len(closed), limit_reached=True)
        for op in task.operators:
            if not op.applicable(state) or (state, op.name) in blocked:
                continue
            succ = op.apply(state)
            cost = g + op.cost
            if succ in closed or cost >= best.get(succ, cost + 1):
                continue
            best[succ] = cost
            parent[succ] = (state, op)
            counter += 1
            heapq.heappush(frontier, (cost, counter, succ))
    return SearchResult(None, 0, len(closed))
