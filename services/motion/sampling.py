"""SAMPLEPOSE (paper section III-D): candidate base positions, Gaussian around the current pose.

The paper draws from a Gaussian centred on the current pose so the robot prefers
nearby positions and does not jump across the free space. Candidates that are outside
the free space, or from which the goal is outside the arm's horizontal reach, are
rejected in bulk (vectorised) before the expensive arm check. If the Gaussian finds
none within its budget, a second batch is drawn uniformly over the reach annulus around
the goal so a reachable position is still found when one exists (probabilistic
completeness). Everything is drawn from the request's seeded generator.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

SIGMA_M = 0.75
"""Standard deviation of the Gaussian around the current base position."""
BATCH = 4096
"""Candidates drawn per batch (cheap: numpy and one vectorised shapely test)."""


def sample_base_pose(
    current: tuple[float, float],
    free_space: BaseGeometry,
    goal_xy: tuple[float, float],
    rng: np.random.Generator,
    max_samples: int,
    reach_m: tuple[float, float] = (0.0, math.inf),
    accept: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """Up to ``max_samples`` candidate base positions (K, 2), best first.

    Each lies in ``free_space`` at a distance from ``goal_xy`` within ``reach_m``
    (min, max) and, if given, passes ``accept`` (a vectorised test (K, 2) -> bool mask, e.g.
    the grasp alignment). Order: the Gaussian draws in draw order, then the annulus draws.
    """
    if free_space.is_empty or max_samples <= 0:
        return np.zeros((0, 2))
    shapely.prepare(free_space)
    goal = np.asarray(goal_xy, dtype=float)
    lo, hi = reach_m

    def keep(points: np.ndarray) -> np.ndarray:
        dist = np.hypot(points[:, 0] - goal[0], points[:, 1] - goal[1])
        points = points[(dist >= lo) & (dist <= hi)]
        if len(points) == 0:
            return points
        points = points[shapely.contains_xy(free_space, points[:, 0], points[:, 1])]
        return points if accept is None or len(points) == 0 else points[accept(points)]

    gaussian = keep(rng.normal(loc=np.asarray(current, dtype=float), scale=SIGMA_M, size=(BATCH, 2)))
    chosen = gaussian[:max_samples]
    if len(chosen) < max_samples and math.isfinite(hi):
        radius = np.sqrt(rng.uniform(lo * lo, hi * hi, size=BATCH))
        angle = rng.uniform(-math.pi, math.pi, size=BATCH)
        ring = keep(goal + np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]))
        chosen = np.vstack([chosen, ring[: max_samples - len(chosen)]])
    return chosen
