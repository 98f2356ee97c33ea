"""VISIBILITYROADMAP (paper section III-D): shortest base paths through the free-space alley.

Shortest paths among polygonal obstacles bend only at reflex corners of the free space
(corners that poke into it), so the roadmap's nodes are those corners and its edges the
corner pairs that see each other inside the free space. Start and goal join per query.
The roadmap depends only on the free space, so callers cache it per world.

The graph is a dict of dicts and the search a Dijkstra of its own, not networkx's: networkx was a tenth of
a second of every motion process's start-up for these two uses. The search breaks ties as
``networkx.dijkstra_path`` does (tests/motion/test_roadmap.py compares the two), so the paths are the same.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from itertools import count

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

VISIBILITY_TOLERANCE_M = 1e-6
"""Segments along the free space's own edges count as inside."""
ENTRY_NUDGE_M = 1e-3
"""A pose outside the free space enters it this far inside its nearest boundary point."""


Node = tuple[float, float] | str
"""A reflex corner (x, y), or a query's "__start__" / "__goal__"."""


@dataclass
class Roadmap:
    """The visibility graph: each corner's neighbours (in the order their edges were added) and the edge
    lengths, with the free space it was built over and that space buffered and prepared (``region``)."""

    free_space: BaseGeometry
    region: BaseGeometry
    adjacency: dict[Node, dict[Node, float]]

    @property
    def nodes(self) -> list[Node]:
        return list(self.adjacency)

    @property
    def edges(self) -> list[tuple[Node, Node]]:
        """Each edge once, from the node added first (networkx.Graph.edges' order)."""
        done: set[Node] = set()
        out = []
        for a, neighbours in self.adjacency.items():
            out += [(a, b) for b in neighbours if b not in done]
            done.add(a)
        return out

    def copy(self) -> Roadmap:
        """A copy with its own adjacency (a query adds its start and goal to it)."""
        return Roadmap(self.free_space, self.region, {a: dict(n) for a, n in self.adjacency.items()})

    def add_edge(self, a: Node, b: Node, length_m: float) -> None:
        self.adjacency.setdefault(a, {})[b] = length_m
        self.adjacency.setdefault(b, {})[a] = length_m


def dijkstra_path(roadmap: Roadmap, source: Node, target: Node) -> list[Node] | None:
    """The shortest path's nodes from source to target, or None: ``networkx.dijkstra_path``'s answer.

    Its ties are broken alike: the heap holds (distance, push count, node), neighbours are relaxed in
    adjacency order, and a node's path changes only for a strictly shorter one."""
    adjacency = roadmap.adjacency
    done: dict[Node, float] = {}
    seen = {source: 0.0}
    paths = {source: [source]}
    pushes = count()
    fringe: list[tuple[float, int, Node]] = [(0.0, next(pushes), source)]
    while fringe:
        d, _, v = heapq.heappop(fringe)
        if v in done:
            continue
        done[v] = d
        if v == target:
            return paths[v]
        for u, length in adjacency[v].items():
            vu = d + length
            if u not in done and (u not in seen or vu < seen[u]):
                seen[u] = vu
                heapq.heappush(fringe, (vu, next(pushes), u))
                paths[u] = paths[v] + [u]
    return None


def _polygons(free_space: BaseGeometry) -> list[shapely.Polygon]:
    if isinstance(free_space, shapely.Polygon):
        return [] if free_space.is_empty else [free_space]
    return [g for g in getattr(free_space, "geoms", []) if isinstance(g, shapely.Polygon) and not g.is_empty]


def _reflex_corners(poly: shapely.Polygon) -> list[tuple[float, float]]:
    """Corners where the free space (left of each oriented ring) turns right: interior angle > 180."""
    poly = orient(poly, sign=1.0)
    out = []
    for ring in [poly.exterior, *poly.interiors]:
        pts = np.asarray(ring.coords)[:-1, :2]
        n = len(pts)
        for i in range(n):
            a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
            cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
            if cross < -1e-12:
                out.append((round(float(b[0]), 9), round(float(b[1]), 9)))
    return out


def _visible(region: BaseGeometry, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vectorised: which segments a[i]-b[i] lie inside the (buffered, prepared) region."""
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    return shapely.covers(region, lines)


def visibility_roadmap(free_space: BaseGeometry) -> Roadmap:
    """A visibility graph over the free space's reflex corners; edge weight = length (m).

    The (tolerance-buffered, prepared) free space is kept as its ``region`` so queries can connect new
    points.
    """
    region = free_space.buffer(VISIBILITY_TOLERANCE_M, join_style="mitre")
    shapely.prepare(region)
    corners = sorted({c for poly in _polygons(free_space) for c in _reflex_corners(poly)})
    graph = Roadmap(free_space, region, {c: {} for c in corners})
    if len(corners) > 1:
        pts = np.array(corners)
        i, j = np.triu_indices(len(corners), k=1)
        ok = _visible(region, pts[i], pts[j])
        for a, b in zip(i[ok], j[ok], strict=True):
            graph.add_edge(corners[a], corners[b], float(np.hypot(*(pts[a] - pts[b]))))
    return graph


def entry_point(free_space: BaseGeometry, xy: tuple[float, float]) -> tuple[float, float]:
    """``xy`` itself if inside the free space, else the nearest point just inside it."""
    point = shapely.Point(xy)
    if free_space.is_empty or free_space.covers(point):
        return xy
    nearest = nearest_points(free_space, point)[0]
    nx_, ny_ = nearest.x, nearest.y
    dx, dy = nx_ - xy[0], ny_ - xy[1]
    dist = math.hypot(dx, dy) or 1.0
    return (nx_ + dx / dist * ENTRY_NUDGE_M, ny_ + dy / dist * ENTRY_NUDGE_M)


def reachable_region(free_space: BaseGeometry, start_xy: tuple[float, float]) -> BaseGeometry:
    """The connected piece of the free space the robot at ``start_xy`` can drive in."""
    polys = _polygons(free_space)
    if not polys:
        return shapely.Polygon()
    entry = shapely.Point(entry_point(free_space, start_xy))
    return min(polys, key=lambda p: (p.distance(entry), p.bounds))


def _heading(a: tuple[float, float], b: tuple[float, float], default: float) -> float:
    if math.hypot(b[0] - a[0], b[1] - a[1]) < 1e-9:
        return default
    return math.atan2(b[1] - a[1], b[0] - a[0])


def shortest_base_path(
    start: tuple[float, float, float], goal: tuple[float, float, float], roadmap: Roadmap
) -> list[tuple[float, float, float]] | None:
    """Waypoints [x, y, theta] from ``start`` to ``goal`` through the free space, or None.

    Intermediate headings face the direction of travel; the last waypoint carries the
    goal's heading (the one the arm needs). A start outside the free space first drives
    to the nearest point inside it.
    """
    region = roadmap.region
    free_space = roadmap.free_space
    s_xy = (float(start[0]), float(start[1]))
    g_xy = (float(goal[0]), float(goal[1]))
    s_in = entry_point(free_space, s_xy)
    prefix = [s_xy] if s_in != s_xy else []
    if _visible(region, np.array([s_in]), np.array([g_xy]))[0]:
        points = [*prefix, s_in, g_xy]
    else:
        graph = roadmap.copy()
        corners = roadmap.nodes
        pts = np.array(corners).reshape(-1, 2)
        for name, xy in (("__start__", s_in), ("__goal__", g_xy)):
            graph.adjacency[name] = {}
            ok = _visible(region, np.repeat([xy], len(pts), axis=0), pts)
            for k in np.flatnonzero(ok):
                graph.add_edge(name, corners[k], float(np.hypot(*(pts[k] - np.array(xy)))))
        nodes = dijkstra_path(graph, "__start__", "__goal__")
        if nodes is None:
            return None
        points = [*prefix, s_in, *[n for n in nodes[1:-1]], g_xy]
    out: list[tuple[float, float, float]] = [(s_xy[0], s_xy[1], float(start[2]))]
    for prev, cur in zip(points, points[1:], strict=False):
        if math.hypot(cur[0] - prev[0], cur[1] - prev[1]) < 1e-9:
            continue
        out.append((cur[0], cur[1], _heading(prev, cur, out[-1][2])))
    out.append((g_xy[0], g_xy[1], float(goal[2])))
    if len(out) >= 2 and math.hypot(out[-1][0] - out[-2][0], out[-1][1] - out[-2][1]) < 1e-9 and len(out) > 2:
        out.pop(-2)
    return out
