"""Deadlines along a plan: when each ``task.constraints.within`` literal first holds, in steps and seconds.

A deadline's literal must hold in some state the plan reaches within N steps from the
start, or within T seconds of execution. Steps count from the episode's start (the
steps already executed count when replanning); seconds are the motions' durations at
the robot's speed profile (``MotionReply.duration_s``), the same profile the simulator
and the real robot move at, so a deadline met on paper is met in the simulator to within
the controllers' corrections.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from services.kernel.goal import parse_goal
from services.kernel.scene import Deadline, Scene
from services.kernel.step import Step
from services.planner.symbolic_state import SymbolicState, static_facts


@dataclass(frozen=True)
class DeadlineResult:
    """One deadline against one plan: the first step (count) and time at which its literal holds.

    met_at_step 0 and met_at_s 0.0: it holds already; None: the plan never reaches it.
    """

    literal: str
    steps: int | None
    seconds: float | None
    met_at_step: int | None
    met_at_s: float | None

    @property
    def met(self) -> bool:
        """Whether the plan meets every bound the deadline gives."""
        if self.met_at_step is None:
            return False
        steps_ok = self.steps is None or self.met_at_step <= self.steps
        seconds_ok = self.seconds is None or (self.met_at_s is not None and self.met_at_s <= self.seconds + 1e-9)
        return steps_ok and seconds_ok

    def describe(self) -> str:
        """One line for people: the bound and when the plan meets it."""
        bounds = " and ".join(b for b in (f"{self.steps} steps" if self.steps is not None else "",
                                           f"{self.seconds:g} s" if self.seconds is not None else "") if b)
        if self.met_at_step is None:
            return f"deadline {self.literal} within {bounds}: not reached by the plan"
        verdict = "met" if self.met else "MISSED"
        return (f"deadline {self.literal} within {bounds}: {verdict} at step {self.met_at_step}, "
                f"{self.met_at_s:.1f} s")


def deadline_results(scene: Scene, state: SymbolicState, plan: Sequence[Step], durations_s: Sequence[float],
                     *, steps_done: int = 0, seconds_done: float = 0.0,
                     deadlines: Sequence[Deadline] | None = None) -> list[DeadlineResult]:
    """When each deadline's literal first holds along ``plan`` from ``state``.

    durations_s: each step's duration (a shorter list counts the missing ones as 0);
    steps_done, seconds_done: what the episode has executed already (a replan's plan
    continues them). A literal that held before the plan began is met where it first held,
    which the caller gives through ``deadlines`` it still has to watch.
    """
    static = static_facts(scene)
    out = []
    for deadline in scene.task.constraints.within if deadlines is None else deadlines:
        literal = parse_goal(deadline.literal)
        current, elapsed = state, seconds_done
        met: tuple[int, float] | None = (steps_done, elapsed) if current.holds(literal, static) else None
        for i, step in enumerate(plan):
            if met is not None:
                break
            current = current.apply(step)
            elapsed += durations_s[i] if i < len(durations_s) else 0.0
            if current.holds(literal, static):
                met = (steps_done + i + 1, elapsed)
        out.append(DeadlineResult(deadline.literal, deadline.steps, deadline.seconds,
                                  met[0] if met else None, round(met[1], 3) if met else None))
    return out
