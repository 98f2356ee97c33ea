"""What a robot backend is to the bridge, and the registry the CLI offers as ``--backend`` choices.

The bridge service checks a command (safety), hands it to ``execute`` (which only
starts it), then calls ``step`` at its rate; the backend reports how each command
ended through ``outcomes``. The simulator and the real Stretch are the same shape.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from services.bus import messages as m
from services.scene.model import Scene, SimFaults


class BackendUnavailable(RuntimeError):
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

    def start(self) -> None:
        """Connect and get ready (home, calibrate...)."""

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

    def close(self) -> None:
        """Release the hardware or the simulation."""


def _make_sim(opts: BackendOptions) -> RobotBackend:
    from services.robot_bridge.sim_backend import SimStretch

    return SimStretch(opts.scene, opts.faults)


def _make_stretch(opts: BackendOptions) -> RobotBackend:
    from services.robot_bridge.stretch_backend import StretchBodyBackend

    return StretchBodyBackend.from_installed(opts.scene)


BACKENDS: dict[str, Callable[[BackendOptions], RobotBackend]] = {
    "sim": _make_sim,
    "stretch": _make_stretch,
}
