"""The simulated Stretch's failure modes of section IV-C, drawn from one seeded generator.

The robot "aligns within a threshold": with faults on it stops somewhere inside the
threshold instead of on the goal, and rotating in place translates it a little. A push
(issue 19) may slip and drift: see push_model.py. All parameters default to zero, i.e. a
perfect robot, and a zero parameter draws nothing, so turning one failure mode on does not
change the draws of the others.
"""

from __future__ import annotations

import math

import numpy as np

from services.kernel.scene import SimFaults
from services.robot_bridge.push_model import MAX_PUSH_ANGLE_RAD, PushNoise


class FaultModel:
    """Seeded draws of the stop errors, and the drift of a rotation in place."""

    def __init__(self, faults: SimFaults, position_threshold_m: float, heading_threshold_rad: float) -> None:
        self.faults = faults
        self.rng = np.random.default_rng(faults.seed)
        # an error "within the threshold" must not exceed it, or the controller would never finish
        self.max_position_error_m = min(faults.position_error_m, 0.9 * position_threshold_m)
        self.max_align_error_rad = min(faults.align_error_rad, 0.9 * heading_threshold_rad)

    def position_offset(self) -> np.ndarray:
        """Where, relative to the goal, the next drive stops (uniform in a disc)."""
        if self.max_position_error_m <= 0.0:
            return np.zeros(2)
        radius = self.max_position_error_m * math.sqrt(float(self.rng.uniform()))
        angle = float(self.rng.uniform(-math.pi, math.pi))
        return np.array([radius * math.cos(angle), radius * math.sin(angle)])

    def align_offset(self) -> float:
        """By how much the next alignment misses its heading."""
        if self.max_align_error_rad <= 0.0:
            return 0.0
        return float(self.rng.uniform(-self.max_align_error_rad, self.max_align_error_rad))

    def rotation_drift_m(self, turned_rad: float) -> float:
        """How far the base slides forward while turning ``turned_rad`` in place."""
        return self.faults.rotation_drift_m_per_rad * abs(turned_rad)

    def push_noise(self) -> PushNoise:
        """The noise of the next push command: a slip in [0, push_slip], an angle in +-push_angle_error_rad.

        Drawn once per push command (push_model.py says what each does); push_slip is capped at 1
        and the angle at MAX_PUSH_ANGLE_RAD.
        """
        slip = min(max(self.faults.push_slip, 0.0), 1.0)
        angle = min(max(self.faults.push_angle_error_rad, 0.0), MAX_PUSH_ANGLE_RAD)
        return PushNoise(slip=float(self.rng.uniform(0.0, slip)) if slip > 0.0 else 0.0,
                         angle_rad=float(self.rng.uniform(-angle, angle)) if angle > 0.0 else 0.0)
