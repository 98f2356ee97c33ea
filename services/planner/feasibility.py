"""The feasibility loop (paper III-B-3): check every step geometrically, constrain, replan.

Three modes (:mod:`services.planner.bans` says what each one's constraint forbids):

- ``action`` (the default): at the first infeasible step add a ``banned_<kind>``
  fact naming the action kind that failed and its arguments - a failed ``move A
  B`` forbids that move, not ``gofromto A B`` - and replan with Fast Downward.
- ``paper``: at the first infeasible step add ``man_disable(A, B)`` for the
  failing pair and replan with Fast Downward, as the paper does. The pair rule
  (see :func:`failing_pair`): a step that brings the empty gripper to T
  (``gofromto * T``, ``grip T``) disables (idle, T) - "the robot cannot get to
  T" - which steers the plan to another object; ``move H D`` disables (H, D);
  ``do_a R S``/``cease_a S R`` their two objects; ``ungrip O`` (O, where it was
  brought). The ban holds for the whole plan, which is the paper's admitted
  over-restriction.
- ``state_aware``: a failure rules out that step only from the symbolic state
  it failed in. The loop searches the translated task's state graph
  (:mod:`services.planner.state_search`) with those (state, step) edges
  blocked, so reaching T from elsewhere stays possible. Motion replies are
  cached by plan prefix, so a prefix already checked is not checked again.

The motion check is injected: ``check_step(step, world, seed) -> MotionReply``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import msgspec

from services.kernel.messages import MotionReply, MotionRequest, MotionWorld, PlanIteration
from services.kernel.scene import Scene
from services.kernel.step import Step
from services.planner.bans import DEADLINE_STAGE, action_ban, describe_ban, failing_pair, unreachable_fact
from services.planner.deadlines import DeadlineResult, deadline_results
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.sim_state import SimState
from services.planner.solver import SolveResult
from services.planner.state_search import parse_sas, uniform_cost
from services.planner.symbolic_planner import (
    Planner,
    PlanProblem,
    default_planner,
    explain_infeasible,
    goal_precheck,
)
from services.planner.symbolic_state import SymbolicState, initial_state

CheckStep = Callable[[Step, MotionWorld, int], MotionReply]
Mode = Literal["action", "paper", "state_aware"]
MODES: tuple[str, ...] = ("action", "paper", "state_aware")
DEFAULT_MODE: Mode = "action"
"""The mode `tamp plan`, `tamp planner` and `tamp up` use unless told: the one that solves most of the corpus."""

__all__ = ["DEFAULT_MODE", "MODES", "FeasibilityResult", "failing_pair", "motion_check", "plan_feasible"]


@dataclass
class FeasibilityResult:
    """The outcome of the loop: the final plan, its motions, and every candidate tried."""

    status: Literal["solved", "infeasible"]
    cost: int
    plan: list[Step]
    iterations: list[PlanIteration] = field(default_factory=list)
    motions: list[MotionReply] = field(default_factory=list)
    constraints: list[list[str]] = field(default_factory=list)
    reason: str = ""
    domain: str = ""
    problem: str = ""
    deadlines: list[DeadlineResult] = field(default_factory=list)


def motion_check(plan_motion: Callable[[MotionRequest], MotionReply]) -> Callable[..., MotionReply]:
    """Wrap a ``plan_motion(MotionRequest)`` function as a step checker (simulate mode)."""

    def check(step: Step, world: MotionWorld, seed: int, request_id: str = "") -> MotionReply:
        request = MotionRequest(request_id=request_id or str(step), step=step, mode="simulate", seed=seed,
                                world=world)
        return plan_motion(request)

    return check


def plan_feasible(scene: Scene, check_step: CheckStep | None = None, *, mode: Mode = DEFAULT_MODE,
                  max_iterations: int = 10, state: SymbolicState | None = None, seed: int = 0,
                  planner: Planner | None = None, start: MotionWorld | None = None) -> FeasibilityResult:
    """Plan, check each step from the state the previous ones leave, constrain and replan (bounded).

    check_step None accepts every step (symbolic planning only). Step i of a plan
    is checked with seed ``seed + i`` so a plan prefix always gets the same motions.
    start: the live world to check from when replanning (None: the scene's start poses).
    """
    if mode not in MODES:
        raise ValueError(f"unknown feasibility mode {mode!r} (known: {', '.join(MODES)})")
    state = state if state is not None else initial_state(scene)
    loop = {"action": _ActionLoop, "paper": _PaperLoop, "state_aware": _StateAwareLoop}[mode]
    return loop(scene, check_step, state, seed, planner or default_planner(), start).run(max_iterations)


class _Loop:
    """Shared parts: checking a plan step by step from a carried-forward SimState."""

    def __init__(self, scene: Scene, check_step: CheckStep | None, state: SymbolicState, seed: int,
                 planner: Planner, start: MotionWorld | None) -> None:
        self.scene = scene
        self.check_step = check_step
        self.state = state
        self.seed = seed
        self.planner = planner
        self.iterations: list[PlanIteration] = []
        self.constraints: list[list[str]] = []
        self._cache: dict[tuple[str, ...], MotionReply] = {}
        self.start = start
        self.best_s: dict[str, float | None] = {}  # missed seconds deadlines: the earliest time a plan met them

    def check_plan(self, plan: list[Step]) -> tuple[list[MotionReply], int | None, SimState]:
        """Motions of the feasible prefix, the failing index (None: all feasible), state before it.

        A plan whose motions miss a seconds deadline fails like an infeasible step, at its
        slowest step before the deadline's literal holds (see :meth:`_missed_deadline`), so
        every mode bans it by its own rule and the loop goes on to a quicker plan.
        """
        sim = self._start_sim()
        replies: list[MotionReply] = []
        for i, step in enumerate(plan):
            if self.check_step is None:
                sim.apply(step, None)
                continue
            prefix = tuple(plan[: i + 1])
            reply = self._cache.get(prefix)
            if reply is None:
                reply = self.check_step(step, sim.to_motion_world(self.scene), self.seed + i)
                self._cache[prefix] = reply
            if not reply.feasible:
                return replies + [reply], i, sim
            replies.append(reply)
            sim.apply(step, reply)
        missed = self._missed_deadline(plan, replies) if self.check_step is not None else None
        if missed is None:
            return replies, None, sim
        index, reply = missed
        before = self._start_sim()
        for step, done in zip(plan[:index], replies[:index], strict=True):
            before.apply(step, done)
        return replies[:index] + [reply], index, before

    def _start_sim(self) -> SimState:
        if self.start is not None:
            return SimState.from_motion_world(self.start, self.state)
        return SimState.initial(self.scene, self.state)

    def _missed_deadline(self, plan: list[Step], replies: list[MotionReply]) -> tuple[int, MotionReply] | None:
        """The step to fail for the first missed seconds deadline and a reply saying why, or None.

        The blamed step is the slowest one before the literal first holds (the whole plan
        if it never does): the one whose ban most likely leads to a quicker plan.
        """
        durations = [r.duration_s for r in replies]
        for result in deadline_results(self.scene, self.state, plan, durations):
            if result.seconds is None or result.met:
                continue
            if result.met_at_s is not None:
                best = self.best_s.get(result.literal)
                self.best_s[result.literal] = result.met_at_s if best is None else min(best, result.met_at_s)
            else:
                self.best_s.setdefault(result.literal, None)
            horizon = len(plan) if result.met_at_step is None else max(1, result.met_at_step)
            index = max(range(horizon), key=lambda i: (durations[i], -i))
            reply = msgspec.structs.replace(replies[index], feasible=False, stage=DEADLINE_STAGE,
                                            reason=result.describe().removeprefix("deadline "))
            return index, reply
        return None

    def record(self, plan: list[Step], failed: int | None, reply: MotionReply | None,
               constraint: list[str] | None) -> None:
        reason = ""
        if reply is not None and failed is not None:
            stage = f"{reply.stage}: " if reply.stage else ""
            reason = f"{stage}{reply.reason}".strip() or "infeasible"
        self.iterations.append(PlanIteration(plan=list(plan), feasible=failed is None, failed_step=failed,
                                             reason=reason, constraint=constraint))
        if constraint is not None:
            self.constraints.append(constraint)

    def result(self, status: Literal["solved", "infeasible"], plan: list[Step], cost: int,
               motions: list[MotionReply], reason: str = "") -> FeasibilityResult:
        last = self.planner.last_problem
        if status == "infeasible" and self.best_s:
            reason = f"{self._deadline_reason()} ({reason})" if reason else self._deadline_reason()
        met = deadline_results(self.scene, self.state, plan, [r.duration_s for r in motions]) if plan else []
        return FeasibilityResult(status=status, cost=cost, plan=plan, iterations=self.iterations,
                                 motions=motions, constraints=self.constraints, reason=reason,
                                 domain=last.domain if last else "", problem=last.problem if last else "",
                                 deadlines=met)

    def _deadline_reason(self) -> str:
        """Which seconds deadlines no plan met, with the best time found."""
        parts = []
        for deadline in self.scene.task.constraints.within:
            if deadline.literal in self.best_s and deadline.seconds is not None:
                best = self.best_s[deadline.literal]
                found = f"the best plan found reaches it at {best:.1f} s" if best is not None else "no plan reaches it"
                parts.append(f"no plan meets deadline {deadline.literal} within {deadline.seconds:g} s: {found}")
        return "; ".join(parts)


class _SolverLoop(_Loop):
    """Fast Downward every iteration under the constraints gathered so far; subclasses say what a failure adds."""

    def run(self, max_iterations: int) -> FeasibilityResult:
        added: set[tuple[str, ...]] = set()
        for _ in range(max_iterations):
            solved = self.solve(added)
            if solved.status == "infeasible":
                return self.result("infeasible", [], 0, [], solved.reason)
            replies, failed, sim = self.check_plan(solved.plan)
            if failed is None:
                self.record(solved.plan, None, None, None)
                return self.result("solved", solved.plan, solved.cost, replies)
            constraint = self.constraint(solved.plan, failed, replies[-1], sim, added)
            self.record(solved.plan, failed, replies[-1], self.shown(constraint))
            if constraint in added or self.given(constraint):
                return self.result("infeasible", [], 0, [],
                                   f"step '{solved.plan[failed]}' fails although {self.already(constraint)}")
            added.add(constraint)
        return self.result("infeasible", [], 0, [], f"no feasible plan within {max_iterations} iterations")

    def given(self, constraint: tuple[str, ...]) -> bool:
        """Whether the starting state already holds the constraint."""
        return False


class _PaperLoop(_SolverLoop):
    """Global man_disable constraints (the paper's pairs)."""

    def solve(self, added: set[tuple[str, ...]]) -> SolveResult:
        return self.planner.plan_from_state(self.scene, self.state, added)  # type: ignore[arg-type]

    def constraint(self, plan: list[Step], failed: int, reply: MotionReply, sim: SimState,
                   added: set[tuple[str, ...]]) -> tuple[str, ...]:
        return failing_pair(plan[failed], sim)

    def shown(self, constraint: tuple[str, ...]) -> list[str]:
        return ["man_disable", *constraint]

    def given(self, constraint: tuple[str, ...]) -> bool:
        return constraint in self.state.disabled

    def already(self, constraint: tuple[str, ...]) -> str:
        return f"{constraint} is already disabled"


class _ActionLoop(_SolverLoop):
    """banned_<kind> facts naming the failed action kind and its arguments."""

    def solve(self, added: set[tuple[str, ...]]) -> SolveResult:
        return self.planner.plan_from_state(self.scene, self.state, banned=added)

    def constraint(self, plan: list[Step], failed: int, reply: MotionReply, sim: SimState,
                   added: set[tuple[str, ...]]) -> tuple[str, ...]:
        fact = unreachable_fact(plan[failed], reply, self.scene, plan, failed)
        if fact is not None and fact not in added:
            return fact
        pushed = frozenset(s.args[2] for s in plan[:failed] if s.kind == "push")
        return action_ban(plan[failed], reply, sim, pushed)

    def shown(self, constraint: tuple[str, ...]) -> list[str]:
        return list(constraint)

    def already(self, constraint: tuple[str, ...]) -> str:
        return f"{describe_ban(constraint)} is already banned"


class _StateAwareLoop(_Loop):
    """(state, step) edges blocked where they failed; uniform-cost search over the state graph."""

    def run(self, max_iterations: int) -> FeasibilityResult:
        precheck = goal_precheck(self.scene)
        domain, problem = domain_pddl(self.scene), problem_pddl(self.scene, self.state)
        self.planner.last_problem = PlanProblem(domain, problem)
        if precheck:
            return self.result("infeasible", [], 0, [], precheck)
        sas, _log = self.planner.solver.translate(domain, problem)
        task = parse_sas(sas)
        blocked: set[tuple[tuple[int, ...], str]] = set()
        for _ in range(max_iterations):
            found = uniform_cost(task, blocked)
            if found.path is None and found.limit_reached:
                return self.result("infeasible", [], 0, [],
                                   f"state search gave up after {found.expanded} states (limit)")
            if found.path is None:
                base = explain_infeasible(self.scene, self.state, [], "search exhausted")
                if blocked:
                    base = f"{base}; {len(blocked)} step(s) blocked where they failed"
                return self.result("infeasible", [], 0, [], base)
            path = [(state, op) for state, op in found.path if op.step is not None]
            plan = [op.step for _, op in path if op.step is not None]
            replies, failed, _sim = self.check_plan(plan)
            if failed is None:
                self.record(plan, None, None, None)
                return self.result("solved", plan, found.cost, replies)
            before, op = path[failed]
            blocked.add((before, op.name))
            self.record(plan, failed, replies[-1], ["blocked", op.name, "from", *task.describe(before)])
        return self.result("infeasible", [], 0, [], f"no feasible plan within {max_iterations} iterations")
