"""The ids an episode gives its motion requests and robot commands: built and parsed in one place.

Ids are derived from the plan number and the step index, never from a clock or a
counter shared with anything else, so two runs of the same scene ask the same
questions under the same names, and ``tamp replay --verify`` can find the motion reply
a logged command executed from the command's id alone.

Forms (``E`` the episode id, ``P`` the plan number, ``I`` the step index, ``N`` a count):
``E/pP/checkN`` feasibility check, ``E/pP/execI`` the motion of step I for execution,
``E/pP/sI`` the robot command of step I, ``E/stopP`` the stop sent while plan P ran.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_COMMAND = re.compile(r"^(?P<episode>.+)/p(?P<plan>[0-9]+)/s(?P<index>[0-9]+)$")
_STOP = re.compile(r"^(?P<episode>.+)/stop(?P<plan>-?[0-9]+)$")


@dataclass(frozen=True)
class PlanIds:
    """The ids of one plan of an episode."""

    episode_id: str
    plan_id: int

    def check(self, n: int) -> str:
        """The n-th feasibility check (motion request in simulate mode) of this plan."""
        return f"{self.episode_id}/p{self.plan_id}/check{n}"

    def execute(self, index: int) -> str:
        """The motion request for executing step ``index``."""
        return f"{self.episode_id}/p{self.plan_id}/exec{index}"

    def command(self, index: int) -> str:
        """The robot command of step ``index``."""
        return f"{self.episode_id}/p{self.plan_id}/s{index}"

    def stop(self) -> str:
        """The stop command sent while this plan ran."""
        return f"{self.episode_id}/stop{self.plan_id}"


def step_index_of(command_id: str) -> int | None:
    """The step index (from 0) a step's command is for (None: not a step's command, e.g. a stop)."""
    match = _COMMAND.match(command_id)
    return int(match["index"]) if match is not None else None


def plan_of(command_id: str, episode_id: str) -> int | None:
    """The plan number a command of episode ``episode_id`` (a step's or a stop) was sent under, else None."""
    match = _COMMAND.match(command_id) or _STOP.match(command_id)
    return int(match["plan"]) if match is not None and match["episode"] == episode_id else None


def execute_request_of(command_id: str) -> str | None:
    """The motion request whose trajectory a step's command carries (None: not a step's command)."""
    match = _COMMAND.match(command_id)
    if match is None:
        return None
    return PlanIds(match["episode"], int(match["plan"])).execute(int(match["index"]))
