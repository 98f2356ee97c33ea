"""A stand-in for stretch_body.robot.Robot that records every call and checks units and limits.

Motions complete when pushed (the bridge's loop only waits on the status), optionally
with a slide while rotating so the backend's re-measure-and-correct loop is exercised.
"""

from __future__ import annotations

import math
from typing import Any

LIFT_RANGE_M = (0.0, 1.10)
ARM_RANGE_M = (0.0, 0.52)
GRIPPER_RANGE_PCT = (-100.0, 100.0)
BASE_SPEED_M_S = 0.3
BASE_RATE_RAD_S = 1.9


class FakeStretch:
    """Records calls as (name, args...) tuples; ``violations`` lists out-of-unit or out-of-range calls."""

    def __init__(self, slide_m_per_rad: float = 0.0, gripper_stops_at_pct: float | None = None,
                 lag_polls: int = 0) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.violations: list[str] = []
        self.x = self.y = self.theta = 0.0
        self.lift_m, self.arm_m, self.gripper_pct = 0.2, 0.0, 50.0
        self._pending: list[tuple[str, float]] = []
        self._in_flight: list[tuple[str, float]] = []
        self.lag_polls = lag_polls
        self._countdown = 0
        self.slide_m_per_rad = slide_m_per_rad
        self.gripper_stops_at_pct = gripper_stops_at_pct
        self.started = self.stopped = False
        self.base = _Device(self, "base")
        self.lift = _Device(self, "lift")
        self.arm = _Device(self, "arm")
        self.end_of_arm = _Device(self, "end_of_arm")

    # -- the stretch_body surface ------------------------------------------------

    def startup(self) -> bool:
        self.started = True
        return True

    def stop(self) -> None:
        self.stopped = True
        self.calls.append(("robot.stop",))

    def push_command(self) -> None:
        self.calls.append(("push_command",))
        self._in_flight += self._pending
        self._pending = []
        self._countdown = self.lag_polls
        if not self.lag_polls:
            self._arrive()

    def _arrive(self) -> None:
        """The pushed motions finish."""
        for what, value in self._in_flight:
            if what == "translate":
                self.x += value * math.cos(self.theta)
                self.y += value * math.sin(self.theta)
            elif what == "rotate":
                self.theta += value
                slide = self.slide_m_per_rad * abs(value)
                self.x += slide * math.cos(self.theta)
                self.y += slide * math.sin(self.theta)
            elif what == "lift":
                self.lift_m = value
            elif what == "arm":
                self.arm_m = value
            elif what == "gripper":
                stop = self.gripper_stops_at_pct
                self.gripper_pct = max(value, stop) if stop is not None else value
        self._in_flight = []

    def get_status(self) -> dict[str, Any]:
        if self._in_flight:
            self._countdown -= 1
            if self._countdown <= 0:
                self._arrive()
        return {"base": {"x": self.x, "y": self.y, "theta": self.theta},
                "lift": {"pos": self.lift_m}, "arm": {"pos": self.arm_m},
                "end_of_arm": {"stretch_gripper": {"pos_pct": self.gripper_pct}}}

    # -- checks -------------------------------------------------------------------

    def check(self, ok: bool, what: str) -> None:
        if not ok:
            self.violations.append(what)

    def queue(self, what: str, value: float) -> None:
        self._pending.append((what, value))


class _Device:
    """base / lift / arm / end_of_arm with the methods the backend may call."""

    def __init__(self, robot: FakeStretch, name: str) -> None:
        self.robot = robot
        self.name = name

    def _record(self, method: str, *args: Any, **kwargs: Any) -> None:
        self.robot.calls.append((f"{self.name}.{method}", *args, *sorted(kwargs.items())))
        for value in [*args, *kwargs.values()]:
            if isinstance(value, float | int) and not isinstance(value, bool):
                self.robot.check(math.isfinite(value), f"{self.name}.{method}: {value} not finite")

    def translate_by(self, x_m: float, v_m: float | None = None, a_m: float | None = None) -> None:
        self._record("translate_by", x_m, v_m=v_m)
        self.robot.check(abs(x_m) < 10.0, f"translate_by({x_m}): not metres?")
        self.robot.check(v_m is None or 0 < v_m <= BASE_SPEED_M_S, f"translate_by v_m={v_m}")
        self.robot.queue("translate", float(x_m))

    def rotate_by(self, x_r: float, v_r: float | None = None, a_r: float | None = None) -> None:
        self._record("rotate_by", x_r, v_r=v_r)
        self.robot.check(abs(x_r) <= math.pi + 1e-9, f"rotate_by({x_r}): not radians / not the short way?")
        self.robot.check(v_r is None or 0 < v_r <= BASE_RATE_RAD_S, f"rotate_by v_r={v_r}")
        self.robot.queue("rotate", float(x_r))

    def set_velocity(self, v_m: float, w_r: float, a: float | None = None) -> None:
        self._record("set_velocity", v_m, w_r)

    def move_to(self, *args: Any, v_m: float | None = None, a_m: float | None = None) -> None:
        if self.name == "end_of_arm":
            joint, pct = args
            self._record("move_to", joint, pct)
            self.robot.check(joint == "stretch_gripper", f"end_of_arm joint {joint!r}")
            lo, hi = GRIPPER_RANGE_PCT
            self.robot.check(lo <= pct <= hi, f"gripper pct {pct} outside {lo}..{hi}")
            self.robot.queue("gripper", float(pct))
            return
        (x_m,) = args
        self._record("move_to", x_m, v_m=v_m)
        lo, hi = LIFT_RANGE_M if self.name == "lift" else ARM_RANGE_M
        self.robot.check(lo - 1e-9 <= x_m <= hi + 1e-9, f"{self.name}.move_to({x_m}) outside {lo}..{hi} m")
        self.robot.queue(self.name, float(x_m))
