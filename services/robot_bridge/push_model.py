"""How the simulated Stretch pushes with a held tool (issue 19): the tip, the noise, and the 2-D geometry.

The tip is a vertical cylinder of radius PUSH_TIP_RADIUS_M (services/kernel/push.py, which
the motion planner plans with too). A body it pushes slides on its support, translating
without turning, exactly as far as keeps the tip out of its footprint: it moves while the
tip pushes into it and stops when the tip stops. That is kinematic and deterministic, the
outcome the planner predicts.

A real push is not that: a round tip pressing on a flat side does not hold the object on
its line, and the object slips off the tip and ends short. The executive must see that in
motion capture and push again, so the simulator can make a push noisy (SimFaults.push_slip
and push_angle_error_rad, 0 by default). Noise is drawn once per push command from the fault
model's seeded generator (faults.py), so a noisy episode is reproducible from its seed:

- the angle makes the body slide at that angle to the tip's motion: along the push it still
  keeps contact, sideways it drifts by tan(angle) times the distance it is pushed;
- the slip makes it end short: once it has travelled (1 - slip) of the push's length (how
  far the tip goes on after first touching it, to the farthest point on the push's line
  the command's waypoints put the tip), it slides off the tip, sideways out of the tip's path (to the
  side the angle points, or to the left of the push when 0) by just enough that the tip
  passes beside it, and stays there while the tip goes on. A slide-off that would hit
  another body or leave its support is not made; the body is pushed on normally.

This module is plain geometry on footprints given as the (N, 2) corners of a convex
polygon, plus the records of a push; the world (world.py) owns the bodies and decides
what may move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MAX_PUSH_ANGLE_RAD = math.pi / 4
"""The largest push angle error drawn: an object driven further off the push slides off the tip anyway."""
PUSH_LINE_M = 0.05
"""A waypoint's tip this close to the line of the push is on it (the base stops within its position and
heading thresholds, 2 cm and 0.03 rad at up to 0.9 m of reach, so the tip may be that far off its plan)."""
CLEARANCE_M = 1e-9
"""A pushed body ends this far beyond the tip's radius, so rounding never leaves the tip inside it."""


@dataclass(frozen=True)
class PushNoise:
    """One push command's draw: the slip fraction (0..1) and the angle off the push (rad)."""

    slip: float = 0.0
    angle_rad: float = 0.0


@dataclass
class PushRun:
    """One push command as it runs: its noise, where its waypoints put the tip, and how far it got."""

    noise: PushNoise = field(default_factory=PushNoise)
    tip_ends: list[np.ndarray] = field(default_factory=list)
    """World tip positions at the command's waypoints: the push ends at the farthest on its line
    (push_length_m; none there: the push's length is unknown and there is no slip)."""
    length_m: float | None = None
    """How far the tip goes on after it first touches the body (fixed at that first touch)."""
    travelled_m: float = 0.0
    """How far the body has been pushed along the push so far."""
    slid_off: bool = False


@dataclass(frozen=True)
class Pushed:
    """What one tick of pushing did: which body moved, by how much (world, z 0), and how."""

    name: str
    delta: np.ndarray
    slid_off: bool = False
    """The body slipped off the tip sideways this tick (push noise)."""
    fell: bool = False
    """It was pushed over the edge of its support and fell onto what is below."""


def push_length_m(tip_ends: list[np.ndarray], start: np.ndarray, direction: np.ndarray) -> float | None:
    """How far the tip goes along ``direction`` (unit, 2-D) from ``start``: to the farthest of ``tip_ends`` on
    that line (within PUSH_LINE_M of it; the approach's waypoints elsewhere do not count). None: none is."""
    offsets = [np.asarray(p, dtype=float)[:2] - np.asarray(start, dtype=float)[:2] for p in tip_ends]
    normal = np.array([-direction[1], direction[0]])
    ahead = [float(np.dot(d, direction)) for d in offsets if abs(float(np.dot(d, normal))) <= PUSH_LINE_M]
    return max(0.0, *ahead) if ahead else None


def _ccw(corners: np.ndarray) -> np.ndarray:
    x, y = corners[:, 0], corners[:, 1]
    area = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    return corners if area >= 0.0 else corners[::-1]


def polygon_distance(corners: np.ndarray, point: np.ndarray) -> float:
    """Distance from a 2-D point to a convex polygon (0 inside or on it)."""
    a = _ccw(np.asarray(corners, dtype=float))
    b = np.roll(a, -1, axis=0)
    ab, ap = b - a, np.asarray(point, dtype=float)[:2] - a
    if np.all(ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0] >= 0.0):
        return 0.0
    t = np.clip(np.einsum("ij,ij->i", ap, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(ap - t[:, None] * ab, axis=1)))


def _exit_convex(polygon: np.ndarray, origin: np.ndarray, w: np.ndarray) -> float | None:
    """Where the ray origin + t w (t >= 0) leaves a convex CCW polygon, or None if it misses it."""
    t_in, t_out = 0.0, math.inf
    for e0, e1 in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = e1 - e0
        normal = np.array([edge[1], -edge[0]])  # outward for a CCW polygon
        offset, rate = float(np.dot(normal, origin - e0)), float(np.dot(normal, w))
        if abs(rate) < 1e-15:
            if offset > 0.0:
                return None
        elif rate > 0.0:
            t_out = min(t_out, -offset / rate)
        else:
            t_in = max(t_in, -offset / rate)
    return t_out if t_in <= t_out else None


def _exit_disc(centre: np.ndarray, radius: float, origin: np.ndarray, w: np.ndarray) -> float | None:
    d = origin - centre
    a, b, c = float(np.dot(w, w)), float(np.dot(d, w)), float(np.dot(d, d)) - radius * radius
    disc = b * b - a * c
    if disc < 0.0:
        return None
    t = (-b + math.sqrt(disc)) / a
    return t if t >= 0.0 else None


def push_distance(corners: np.ndarray, tip: np.ndarray, velocity: np.ndarray, radius: float) -> float:
    """The least s >= 0 such that the polygon moved by s * velocity is ``radius`` from ``tip`` (all 2-D).

    Moving the body by s * velocity is moving the tip by -s * velocity relative to it, so s is
    where that ray leaves the polygon grown by the radius: a convex region, the union of the
    polygon's edges swept outward by the radius and the discs around its corners, so the exit
    is the farthest exit from any of those pieces.
    """
    polygon = _ccw(np.asarray(corners, dtype=float))
    origin, w = np.asarray(tip, dtype=float)[:2], -np.asarray(velocity, dtype=float)[:2]
    if polygon_distance(polygon, origin) >= radius:
        return 0.0
    exits = [0.0]
    for e0, e1 in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = e1 - e0
        outward = np.array([edge[1], -edge[0]]) / float(np.linalg.norm(edge))
        swept = np.array([e0, e0 + radius * outward, e1 + radius * outward, e1])  # CCW
        exits += [t for t in (_exit_convex(swept, origin, w), _exit_disc(e0, radius, origin, w)) if t is not None]
    inner = _exit_convex(polygon, origin, w)
    exits += [inner] if inner is not None else []
    return max(exits) + CLEARANCE_M / float(np.linalg.norm(w))


def slide_off_shift(corners: np.ndarray, tip: np.ndarray, side: np.ndarray, radius: float) -> float:
    """How far to move the polygon along ``side`` (unit, 2-D) so the tip's path beside it clears it by ``radius``.

    The tip goes on along the push, perpendicular to ``side``: every corner must end at least
    the radius to that side of the tip's line.
    """
    offsets = (np.asarray(corners, dtype=float) - np.asarray(tip, dtype=float)[:2]) @ np.asarray(side, dtype=float)
    return max(0.0, radius - float(np.min(offsets))) + CLEARANCE_M
