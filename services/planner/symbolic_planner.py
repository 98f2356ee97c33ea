"""Symbolic planning of a scene from a state: PDDL text, warm Fast Downward, clear reasons.

``Planner`` is what a long-running service holds (one warm solver); the
module-level functions use a process-wide default planner.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from services.kernel.scene import IDLE, Scene
from services.kernel.step import loc_index
from services.planner.pddl import Ban, affordance_names, domain_pddl, planning_objects, problem_pddl
from services.planner.solver import SolveResult, WarmSolver, default_solver
from services.planner.step_deadlines import step_deadlines, without_deadlines
from services.planner.symbolic_state import SymbolicState, goal_literals, initial_state, static_facts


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
                        disabled: Iterable[tuple[str, str]] = (), banned: Iterable[Ban] = ()) -> SolveResult:
        """The optimal plan from ``state`` (None: the scene's initial state), or infeasible with a reason.

        disabled: man_disable pairs (the paper mode); banned: banned_<kind> facts (the action mode).
        """
        state = state if state is not None else initial_state(scene)
        disabled = sorted(set(disabled))
        banned = sorted({tuple(b) for b in banned})
        domain = domain_pddl(scene)
        problem = problem_pddl(scene, state, disabled, prune=self.prune, banned=banned)
        self.last_problem = PlanProblem(domain, problem)
        reason = goal_precheck(scene)
        if reason:
            return SolveResult("infeasible", reason=reason)
        result = self.solver.solve(domain, problem)
        if result.status == "infeasible":
            result.reason = self._deadline_reason(scene, state, disabled, banned) or explain_infeasible(
                scene, state, disabled, result.reason, banned)
        return result

    def _deadline_reason(self, scene: Scene, state: SymbolicState, disabled: list[tuple[str, str]],
                         banned: list[Ban]) -> str:
        """Which step deadlines make an otherwise reachable goal unreachable ("" if none is to blame).

        Only asked when the search failed: the goal is solved once without any step
        deadline and once with each alone, so the reason names the ones no plan can meet.
        """
        if not step_deadlines(scene):
            return ""
        free = without_deadlines(scene, [d for _, d in step_deadlines(scene)])
        plain = self.solver.solve(domain_pddl(free), problem_pddl(free, state, disabled, self.prune, banned))
        if plain.status == "infeasible":
            return ""
        blamed = []
        for _, deadline in step_deadlines(scene):
            alone = without_deadlines(scene, [d for _, d in step_deadlines(scene) if d is not deadline])
            solved = self.solver.solve(domain_pddl(alone), problem_pddl(alone, state, disabled, self.prune, banned))
            if solved.status == "infeasible":
                blamed.append(f"{deadline.literal} within {deadline.steps} steps")
        which = "; ".join(f"no plan meets deadline {b}" for b in blamed) or "no plan meets the step deadlines together"
        return f"{which} (without the step deadlines the goal takes {plain.cost} steps)"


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
                       solver_reason: str, banned: Iterable[Ban] = ()) -> str:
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
    listed = [f"man_disable({a},{b})" for a, b in pairs] + [f"{b[0]}({','.join(b[1:])})" for b in sorted(banned)]
    if listed:
        hints.append(f"under constraints {', '.join(listed)}")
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
                    disabled: Iterable[tuple[str, str]] = (), banned: Iterable[Ban] = ()) -> SolveResult:
    """Optimal symbolic plan from a state, with the default warm planner."""
    return default_planner().plan_from_state(scene, state, disabled, banned)
