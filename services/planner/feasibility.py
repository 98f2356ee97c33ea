"""The feasibility loop (paper III-B-3): check every step geometrically, constrain, replan.

Two modes:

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
from typing import Any, Literal

from services.bus.messages import MotionReply, MotionRequest, MotionWorld, PlanIteration
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.planner import (
    Planner,
    PlanProblem,
    default_planner,
    explain_infeasible,
    goal_precheck,
)
from services.planner.sim_state import SimState
from services.planner.state_search import parse_sas, uniform_cost
from services.planner.symbolic_state import SymbolicState, initial_state
from services.scene.load import IDLE, scene_to_dict
from services.scene.model import Scene

CheckStep = Callable[[str, MotionWorld, int], MotionReply]
Mode = Literal["paper", "state_aware"]
MODES: tuple[str, ...] = ("paper", "state_aware")


@dataclass
class FeasibilityResult:
    """The outcome of the loop: the final plan, its motions, and every candidate tried."""

    status: Literal["solved", "infeasible"]
    cost: int
    plan: list[str]
    iterations: list[PlanIteration] = field(default_factory=list)
    motions: list[MotionReply] = field(default_factory=list)
    constraints: list[list[str]] = field(default_factory=list)
    reason: str = ""
    domain: str = ""
    problem: str = ""


def motion_check(plan_motion: Callable[[MotionRequest], MotionReply]) -> Callable[..., MotionReply]:
    """Wrap a ``plan_motion(MotionRequest)`` function as a step checker (simulate mode)."""

    def check(step: str, world: MotionWorld, seed: int, request_id: str = "") -> MotionReply:
        request = MotionRequest(request_id=request_id or step, step=step, mode="simulate", seed=seed,
                                world=world)
        return plan_motion(request)

    return check


def failing_pair(step: str, sim: SimState) -> tuple[str, str]:
    """The man_disable pair the paper mode adds when ``step`` fails from ``sim``."""
    name, *args = step.split()
    if name == "gofromto":
        return (IDLE, args[2])
    if name == "grip":
        return (IDLE, args[0])
    if name in ("move",) or name.startswith(("do_", "cease_")):
        return (args[0], args[2])
    if name == "ungrip":
        place = sim.near if sim.near and sim.near != args[0] else IDLE
        return (args[0], place) if place != IDLE else (IDLE, args[0])
    raise ValueError(f"malformed plan step {step!r}")


def plan_feasible(scene: Scene, check_step: CheckStep | None = None, *, mode: Mode = "paper",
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
    loop = _PaperLoop if mode == "paper" else _StateAwareLoop
    return loop(scene, check_step, state, seed, planner or default_planner(), start).run(max_iterations)


class _Loop:
    """Shared parts: checking a plan step by step from a carried-forward SimState."""

    def __init__(self, scene: Scene, check_step: CheckStep | None, state: SymbolicState, seed: int,
                 planner: Planner, start: MotionWorld | None) -> None:
        self.scene = scene
        self.scene_dict: dict[str, Any] = scene_to_dict(scene)
        self.check_step = check_step
        self.state = state
        self.seed = seed
        self.planner = planner
        self.iterations: list[PlanIteration] = []
        self.constraints: list[list[str]] = []
        self._cache: dict[tuple[str, ...], MotionReply] = {}
        self.start = start

    def check_plan(self, plan: list[str]) -> tuple[list[MotionReply], int | None, SimState]:
        """Motions of the feasible prefix, the failing index (None: all feasible), state before it."""
        if self.start is not None:
            sim = SimState.from_motion_world(self.start, self.state)
        else:
            sim = SimState.initial(self.scene, self.state)
        replies: list[MotionReply] = []
        for i, step in enumerate(plan):
            if self.check_step is None:
                sim.apply(step, None)
                continue
            prefix = tuple(plan[: i + 1])
            reply = self._cache.get(prefix)
            if reply is None:
                reply = self.check_step(step, sim.to_motion_world(self.scene_dict), self.seed + i)
                self._cache[prefix] = reply
            if not reply.feasible:
                return replies + [reply], i, sim
            replies.append(reply)
            sim.apply(step, reply)
        return replies, None, sim

    def record(self, plan: list[str], failed: int | None, reply: MotionReply | None,
               constraint: list[str] | None) -> None:
        reason = ""
        if reply is not None and failed is not None:
            stage = f"{reply.stage}: " if reply.stage else ""
            reason = f"{stage}{reply.reason}".strip() or "infeasible"
        self.iterations.append(PlanIteration(plan=list(plan), feasible=failed is None, failed_step=failed,
                                             reason=reason, constraint=constraint))
        if constraint is not None:
            self.constraints.append(constraint)

    def result(self, status: Literal["solved", "infeasible"], plan: list[str], cost: int,
               motions: list[MotionReply], reason: str = "") -> FeasibilityResult:
        last = self.planner.last_problem
        return FeasibilityResult(status=status, cost=cost, plan=plan, iterations=self.iterations,
                                 motions=motions, constraints=self.constraints, reason=reason,
                                 domain=last.domain if last else "", problem=last.problem if last else "")


class _PaperLoop(_Loop):
    """Global man_disable constraints, Fast Downward every iteration."""

    def run(self, max_iterations: int) -> FeasibilityResult:
        disabled: set[tuple[str, str]] = set()
        for _ in range(max_iterations):
            solved = self.planner.plan_from_state(self.scene, self.state, disabled)
            if solved.status == "infeasible":
                return self.result("infeasible", [], 0, [], solved.reason)
            replies, failed, sim = self.check_plan(solved.plan)
            if failed is None:
                self.record(solved.plan, None, None, None)
                return self.result("solved", solved.plan, solved.cost, replies)
            pair = failing_pair(solved.plan[failed], sim)
            self.record(solved.plan, failed, replies[-1], ["man_disable", *pair])
            if pair in disabled or pair in self.state.disabled:
                return self.result("infeasible", [], 0, [],
                                   f"step {solved.plan[failed]!r} fails although {pair} is already disabled")
            disabled.add(pair)
        return self.result("infeasible", [], 0, [], f"no feasible plan within {max_iterations} iterations")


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
            plan = [op.name for _, op in found.path]
            replies, failed, _sim = self.check_plan(plan)
            if failed is None:
                self.record(plan, None, None, None)
                return self.result("solved", plan, found.cost, replies)
            before, op = found.path[failed]
            blocked.add((before, op.name))
            self.record(plan, failed, replies[-1], ["blocked", op.name, "from", *task.describe(before)])
        return self.result("infeasible", [], 0, [], f"no feasible plan within {max_iterations} iterations")
