"""Symbolic planning of a scene from a state: PDDL text, warm Fast Downward, clear reasons.

``Planner`` is what a long-running service holds (one warm solver); the
module-level functions use a process-wide default planner.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from services.planner.pddl import affordance_names, domain_pddl, planning_objects, problem_pddl
from services.planner.solver import SolveResult, WarmSolver, default_solver
from services.planner.symbolic_state import (
    SymbolicState,
    goal_literals,
    initial_state,
    loc_index,
    static_facts,
)
from services.scene.load import IDLE
from services.scene.model import Scene


@dataclass
class PlanProblem:
    """The PDDL a plan was computed from (kept for --pddl-dir, logs and replay)."""

    domain: str
    problem: str


class Planner:
    """Holds the warm solver; plans a scene from a symbolic state with extra man_disable pairs."""

    def __init__(self, solver: WarmSolver | None = None, prune: bool = True) -> None:
        self.solver = solver or default_solver()
        self.prune = prune
        self.last_problem: PlanProblem | None = None

    def plan_from_state(self, scene: Scene, state: SymbolicState | None = None,
                        disabled: Iterable[tuple[str, str]] = ()) -> SolveResult:
        """The optimal plan from ``state`` (None: the scene's initial state), or infeasible with a reason."""
        state = state if state is not None else initial_state(scene)
        disabled = sorted(set(disabled))
        domain, problem = domain_pddl(scene), problem_pddl(scene, state, disabled, prune=self.prune)
        self.last_problem = PlanProblem(domain, problem)
        reason = goal_precheck(scene)
        if reason:
            return SolveResult("infeasible", reason=reason)
        result = self.solver.solve(domain, problem)
        if result.status == "infeasible":
            result.reason = explain_infeasible(scene, state, disabled, result.reason)
        return result


def goal_precheck(scene: Scene) -> str:
    """Why the goal cannot even be stated in PDDL (unknown affordance, obstacle, location), or ""."""
    affs = set(affordance_names(scene))
    objects = set(planning_objects(scene)) | {IDLE}
    locs = {obj.name: len(obj.affordances) for obj in scene.objects}
    locs[IDLE] = 1
    for lit in goal_literals(scene):
        if lit.affordance is not None and lit.affordance not in affs:
            return f"no object has affordance {lit.affordance!r} (goal {lit})"
        for arg in lit.args:
            if arg.startswith("loc") and arg[3:].isdigit():
                continue
            if arg not in objects:
                return f"object {arg!r} has no affordances, so no step can involve it (goal {lit})"
        if lit.predicate == "at" and loc_index(lit.args[1]) > locs[lit.args[0]]:
            return f"object {lit.args[0]!r} has no {lit.args[1]} (goal {lit})"
    return ""


def explain_infeasible(scene: Scene, state: SymbolicState, disabled: list[tuple[str, str]],
                       solver_reason: str) -> str:
    """A reason a user can act on when the solver proves there is no plan."""
    static = static_facts(scene)
    hints = []
    for lit in goal_literals(scene):
        aff = lit.affordance
        if lit.predicate.startswith("has_") and not lit.negated and aff is not None:
            receiver = lit.args[0]
            if f"able_{aff}({receiver})" not in static and not state.holds(lit, static):
                hints.append(f"{receiver} is not able to receive {aff}")
            senders = [o for o, names in state.has.items() if aff in names]
            if not senders and not state.holds(lit, static):
                hints.append(f"no object has {aff} yet")
    pairs = sorted(set(disabled) | set(state.disabled))
    if pairs:
        listed = ", ".join(f"man_disable({a},{b})" for a, b in pairs)
        hints.append(f"under constraints {listed}")
    detail = "; ".join(hints) if hints else solver_reason
    return f"goal unreachable: {detail}"


_DEFAULT: Planner | None = None


def default_planner() -> Planner:
    """The process-wide planner (warm solver created on first use)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Planner()
    return _DEFAULT


def plan_from_state(scene: Scene, state: SymbolicState | None = None,
                    disabled: Iterable[tuple[str, str]] = ()) -> SolveResult:
    """Optimal symbolic plan from a state, with the default warm planner."""
    return default_planner().plan_from_state(scene, state, disabled)
