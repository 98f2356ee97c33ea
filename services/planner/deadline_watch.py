"""Deadlines at run time: the executive's account of each ``within`` deadline on the episode's clock.

The clock is execution time, as the scene format defines a seconds deadline: the sum,
over every command the robot ran in the episode (failed and stopped ones too), of the
time from the bridge accepting it to its end, on the bridge's time base (simulated time
in simulation, the robot's clock on hardware). Planning and waiting do not count: they
depend on the machine, and at ``--speed 0`` the simulator's idle clock runs at the wall
clock's rate. It is the time the motions' ``duration_s`` estimate, so a plan judged on
paper is judged on the same clock at run time. Steps count the same commands: a grip
that failed was a step the robot took. A deadline is met when a world state observed after a
step shows its literal; it is missed when its bound has passed unmet. Replanning hands
the planner only the deadlines still pending, with what is left of their bounds, so the
plan it returns is judged against the episode's clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import msgspec

from services.kernel import messages as m
from services.kernel.goal import parse_goal
from services.kernel.scene import Deadline, Scene
from services.kernel.step import Step
from services.planner.deadlines import deadline_results
from services.planner.symbolic_state import SymbolicState, static_facts


def _bounds(deadline: Deadline) -> str:
    return " and ".join(b for b in (f"{deadline.steps} steps" if deadline.steps is not None else "",
                                    f"{deadline.seconds:g} s" if deadline.seconds is not None else "") if b)


@dataclass
class _Met:
    step: int
    seconds: float


class DeadlineWatch:
    """Which deadlines are met, pending or missed, from the world states and steps of one episode."""

    def __init__(self, scene: Scene) -> None:
        self.deadlines: list[Deadline] = list(scene.task.constraints.within)
        self.static = static_facts(scene)
        self.executed_s = 0.0
        self.steps_done = 0
        self.met: dict[int, _Met] = {}

    def command_ran(self, start_ns: int, end_ns: int) -> None:
        """Count a command the robot ran from ``start_ns`` to ``end_ns`` (time base), however it ended."""
        self.steps_done += 1
        self.executed_s += max(0, end_ns - start_ns) / 1e9

    def explain(self) -> str:
        """Where the episode stands against its deadlines, for a reason that names them."""
        return (f"{self.steps_done} step(s) and {self.executed_s:.1f} s of execution done against "
                + "; ".join(f"{d.literal} within {_bounds(d)}" for d in self.deadlines))

    def observe(self, state: SymbolicState) -> list[str]:
        """Mark the pending deadlines whose literal the state shows; one line per newly met one."""
        lines = []
        for k, deadline in enumerate(self.deadlines):
            if k not in self.met and state.holds(parse_goal(deadline.literal), self.static):
                self.met[k] = _Met(self.steps_done, round(self.executed_s, 3))
                lines.append(f"deadline {deadline.literal} met at step {self.steps_done}, "
                             f"{self.met[k].seconds:.1f} s")
        return lines

    def missed(self) -> str:
        """Why a pending deadline can no longer be met (its bound has passed), or ""."""
        return next((why for k in range(len(self.deadlines)) if (why := self._missed(k, self.executed_s))), "")

    def _missed(self, k: int, elapsed: float) -> str:
        deadline = self.deadlines[k]
        if k in self.met:
            return ""
        if deadline.steps is not None and self.steps_done >= deadline.steps:
            return f"deadline {deadline.literal} within {deadline.steps} steps missed: {self.steps_done} steps done"
        if deadline.seconds is not None and elapsed > deadline.seconds:
            return f"deadline {deadline.literal} within {deadline.seconds:g} s missed: {elapsed:.1f} s passed"
        return ""

    def remaining(self, scene: Scene) -> Scene:
        """The scene to plan from now: the pending deadlines with what is left of their bounds."""
        elapsed = self.executed_s
        left = [Deadline(literal=d.literal,
                         steps=None if d.steps is None else d.steps - self.steps_done,
                         seconds=None if d.seconds is None else round(d.seconds - elapsed, 3))
                for k, d in enumerate(self.deadlines) if k not in self.met]
        constraints = msgspec.structs.replace(scene.task.constraints, within=left)
        return msgspec.structs.replace(scene, task=msgspec.structs.replace(scene.task, constraints=constraints))

    def late(self, scene: Scene, state: SymbolicState, rest: Sequence[Step], durations_s: Sequence[float]) -> str:
        """Why the rest of the plan, at its motions' durations from now, misses a pending deadline, or ""."""
        pending = self.remaining(scene)
        for result in deadline_results(pending, state, rest, durations_s):
            if not result.met:
                return f"the rest of the plan misses {result.describe().removeprefix('deadline ')}"
        return ""

    def statuses(self) -> list[m.DeadlineStatus]:
        """Every deadline as the episode status carries it."""
        elapsed = self.executed_s
        out = []
        for k, d in enumerate(self.deadlines):
            met = self.met.get(k)
            state = "met" if met else ("missed" if self._missed(k, elapsed) else "pending")
            out.append(m.DeadlineStatus(literal=d.literal, steps=d.steps, seconds=d.seconds, state=state,
                                        met_at_step=met.step if met else None,
                                        met_at_s=met.seconds if met else None))
        return out
