"""The base positions an exhaustive search tries: a world-aligned lattice around a target.

Sampling (SAMPLEPOSE) finds a base pose quickly when many work; when few do it may miss
them all, and in the feasibility loop one miss bans a step for the rest of the plan. So
before a step is called infeasible, every lattice position within the arm's reach of the
target in the free space the robot can drive in is tried. The lattice is fixed in the world
(multiples of LATTICE_M), so the same target gives the same positions whatever the robot's
seed, and a reference checker can walk the same positions.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

LATTICE_M = 0.04
"""Spacing of the lattice of base positions."""


def lattice_positions(free_space: BaseGeometry, centre: np.ndarray, band_m: tuple[float, float],
                      near: tuple[float, float]) -> np.ndarray:
    """Lattice points (N, 2) in ``free_space`` whose distance from ``centre`` lies in ``band_m``,
    nearest to ``near`` first (ties by x, then y)."""
    lo, hi = band_m
    if free_space.is_empty or hi <= 0:
        return np.zeros((0, 2))
    cx, cy = float(centre[0]), float(centre[1])
    xs = np.arange(math.floor((cx - hi) / LATTICE_M), math.ceil((cx + hi) / LATTICE_M) + 1) * LATTICE_M
    ys = np.arange(math.floor((cy - hi) / LATTICE_M), math.ceil((cy + hi) / LATTICE_M) + 1) * LATTICE_M
    grid = np.array(np.meshgrid(np.round(xs, 9), np.round(ys, 9), indexing="ij")).reshape(2, -1).T
    dist = np.hypot(grid[:, 0] - cx, grid[:, 1] - cy)
    grid = grid[(dist >= lo) & (dist <= hi)]
    if len(grid) == 0:
        return grid
    shapely.prepare(free_space)
    grid = grid[shapely.contains_xy(free_space, grid[:, 0], grid[:, 1])]
    order = np.lexsort((grid[:, 1], grid[:, 0], np.round(np.hypot(grid[:, 0] - near[0], grid[:, 1] - near[1]), 9)))
    return grid[order]
