"""What a robot backend is to the bridge, and the registry the CLI offers as ``--backend`` choices.

The bridge service checks a command (safety), hands it to ``execute`` (which only
starts it), then calls ``step`` at its rate; the backend reports how each command
ended through ``outcomes``. The simulator and the real Stretch are the same shape:
both implement :class:`RobotBackend` whole, and share :class:`CommandRunner` for
running one command at a time. A simulator also is the world (:class:`Simulation`:
ground truth, world events, contacts); the bridge asks ``backend.simulation()`` for it.

Each backend module registers itself (``register_backend``) when it is imported;
this module imports none of them, so there is no import circle.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Protocol

from services.kernel import messages as m
from services.kernel.errors import TampError
from services.kernel.scene import Scene, SimFaults
from services.robot_bridge.events import ScheduledEvent
from services.robot_bridge.safety import CommandContext


class BackendUnavailable(TampError):
    """A backend's driver is not installed or not reachable; the message says what to do."""


@dataclass(frozen=True)
class Outcome:
    """How a command ended: succeeded, failed or stopped, and why."""

    command_id: str
    status: str
    reason: str = ""


@dataclass
class RobotStatus:
    """The RobotState fields a backend reports."""

    base: m.BaseState
    arm: m.ArmState
    held: str | None = None
    held_loc: int | None = None
    moving: bool = False
    command_id: str = ""


@dataclass
class BackendOptions:
    """What a backend is built from: the scene (may be None for the real robot) and the sim faults."""

    scene: Scene | None = None
    faults: SimFaults = field(default_factory=SimFaults)


Job = Generator[None, None, tuple[str, str]]
"""A running command: one ``next()`` per control tick, returning (status, reason) when it ends."""


class RobotBackend(Protocol):
    """A robot the bridge can drive."""

    simulated: bool
    """True: the backend owns simulated time (the bridge publishes the sim clock and ground truth)."""

    @property
    def busy(self) -> bool:
        """A command is running."""
        ...

    @property
    def command_id(self) -> str | None:
        """The running command's id, or None."""
        ...

    @property
    def not_ready(self) -> list[str]:
        """Why the robot may not be commanded now, each with what to do (empty: ready)."""
        ...

    def start(self) -> None:
        """Connect and get ready (home, calibrate...)."""

    def report(self) -> str:
        """What the robot is, as a short table for people (``--check``, the bridge's start)."""
        ...

    def context(self, now_ns: int) -> CommandContext:
        """What the safety check needs to know about the robot and the world now."""
        ...

    def refusal(self, command: m.RobotCommand) -> str | None:
        """Why this robot cannot take a command that passed the safety check (its own limits), or None."""
        ...

    def execute(self, command: m.RobotCommand) -> None:
        """Start a command that passed the safety check; returns at once."""

    def step(self, dt_s: float) -> None:
        """Advance by one control tick of dt_s."""

    def stop(self, reason: str) -> None:
        """Stop all motion now; a running command ends as "stopped" with the reason."""

    def state(self) -> RobotStatus:
        """The robot's current state."""
        ...

    def outcomes(self) -> list[Outcome]:
        """Commands that ended since the last call, in order."""
        ...

    def observe(self, world: m.WorldState) -> None:
        """What motion capture sees (a real base measures its pose with it; a simulator is the truth)."""

    def simulation(self) -> Simulation | None:
        """The simulated world this backend is (None for a real robot)."""
        ...

    def close(self) -> None:
        """Release the hardware or the simulation."""


class Simulation(Protocol):
    """What only a simulator has: the scene it simulates, ground truth, world events and contacts."""

    scene: Scene | None

    def truth(self) -> tuple[m.Pose, list[m.TruthBody]]:
        """The robot's 3-D pose and every body."""
        ...

    def apply_event(self, event: ScheduledEvent) -> str:
        """Change the world (an --event) and say what happened."""
        ...

    def collisions(self) -> list[m.Collision]:
        """Collisions found since the last call, in order."""
        ...


class CommandRunner:
    """One command at a time, run as a job of ticks; the outcome of each, collected for the bridge.

    Both backends are this plus their joints: the bookkeeping of which command runs and
    how it ended is the same for the simulator and the robot.
    """

    def __init__(self) -> None:
        self._job: Job | None = None
        self._command: m.RobotCommand | None = None
        self._last_command: m.RobotCommand | None = None
        """The command that ran last (the running one while it runs)."""
        self._outcomes: list[Outcome] = []

    @property
    def busy(self) -> bool:
        return self._job is not None

    @property
    def command_id(self) -> str | None:
        return self._command.command_id if self._command is not None else None

    def outcomes(self) -> list[Outcome]:
        done, self._outcomes = self._outcomes, []
        return done

    def _begin(self, command: m.RobotCommand, job: Job) -> None:
        self._command, self._job, self._last_command = command, job, command

    def _acknowledge(self, command: m.RobotCommand) -> None:
        """A command that is done as soon as it is given (a stop)."""
        self._outcomes.append(Outcome(command.command_id, "succeeded"))

    def _advance(self) -> None:
        """One tick of the running job; its end becomes the command's outcome."""
        if self._job is None:
            return
        try:
            next(self._job)
        except StopIteration as done:
            self._finish(*done.value)

    def _abort(self, reason: str) -> None:
        """End the running job now as "stopped"."""
        if self._job is not None:
            self._job.close()
            self._finish("stopped", reason)

    def _finish(self, status: str, reason: str) -> None:
        assert self._command is not None
        self._outcomes.append(Outcome(self._command.command_id, status, reason))
        self._job = None
        self._command = None


Ticks = Generator[None, None, str | None]
"""A phase of a command: ticks, then None when done or the reason it failed."""


def arm_and_gripper(trajectory: m.Trajectory, arm: Ticks, gripper: Ticks) -> Ticks:
    """The end of a trajectory: arm and gripper in the order it asks (gripper_first: close, then lift).

    What a trajectory means is the motion planner's contract (services/motion/primitives.py);
    both backends execute its end through this one function.
    """
    for phase in ([gripper, arm] if trajectory.gripper_first else [arm, gripper]):
        reason = yield from phase
        if reason:
            return reason
    return None


BackendFactory = Callable[[BackendOptions], RobotBackend]

BACKENDS: dict[str, BackendFactory] = {}
"""``--backend`` name -> factory; each backend module adds itself when imported."""


def register_backend(name: str, factory: BackendFactory) -> None:
    """Offer a backend as ``--backend NAME`` (called by the backend's own module)."""
    BACKENDS[name] = factory
