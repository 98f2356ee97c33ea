"""The stretch_body backend on the real stretch_body classes over emulated hardware, ticked in simulated time."""

from __future__ import annotations

from typing import Any

from services.kernel import messages as m
from services.kernel.scene import Scene
from services.robot_bridge.backend import Outcome
from services.robot_bridge.stretch_backend import StretchBodyBackend
from tests.robot_bridge.fixtures import DT_S, kitchen
from tests.robot_bridge.stretch_firmware import Hardware
from tests.robot_bridge.stretch_fleet import install


class StretchRig:
    """One emulated SE3 robot: stretch_body's Robot on ``hardware``, driven by a StretchBodyBackend."""

    def __init__(self, hardware: Hardware | None = None, scene: Scene | None = None) -> None:
        self.hardware = hardware or Hardware()
        install(self.hardware)
        import stretch_body.robot

        self.robot: Any = stretch_body.robot.Robot()
        self.backend = StretchBodyBackend(self.robot, scene if scene is not None else kitchen(), poll_status=True)
        self.backend.start()

    def tick(self, dt_s: float = DT_S) -> None:
        """One bridge tick, then dt_s of hardware time."""
        self.backend.step(dt_s)
        self.hardware.advance(dt_s)

    def run(self, cmd: m.RobotCommand, max_s: float = 120.0) -> list[Outcome]:
        """Execute a command and tick until it ends (simulated time, not wall time)."""
        self.backend.execute(cmd)
        for _ in range(int(max_s / DT_S)):
            if not self.backend.busy:
                return self.backend.outcomes()
            self.tick()
        raise AssertionError(f"still busy after {max_s} s of simulated time")

    @property
    def elapsed_s(self) -> float:
        return self.hardware.now_s

    def close(self) -> None:
        self.backend.close()
