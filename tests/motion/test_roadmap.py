"""Free-space alley and visibility roadmap on a room with one box in the middle."""

from __future__ import annotations

import math

import networkx as nx
import shapely
from hypothesis import example, given, settings
from hypothesis import strategies as st

from services.motion.free_space import free_space_alley
from services.motion.roadmap import Roadmap, dijkstra_path, shortest_base_path, visibility_roadmap
from tests.motion.worlds import scene
from tests.tiers import examples

BOX = shapely.box(1.5, 1.5, 2.5, 2.5)


def _alley(min_c=0.3, max_c=1.5):
    env = scene([]).environment
    return free_space_alley(env, [BOX], 0.22, min_c, max_c)


def test_alley_keeps_clearance_and_stays_near_objects():
    alley = _alley(0.3, 0.8)
    assert alley.distance(BOX) >= 0.3 - 1e-9
    assert not alley.covers(shapely.Point(0.3, 0.3))  # farther than 0.8 m from the box
    assert alley.covers(shapely.Point(2.0, 1.0))  # 0.5 m from the box
    assert not alley.covers(shapely.Point(2.0, 1.35))  # within the 0.3 m clearance


def test_path_goes_around_the_obstacle_and_is_short():
    alley = _alley()
    path = shortest_base_path((0.7, 2.0, 0.0), (3.3, 2.0, 1.0), visibility_roadmap(alley))
    assert path is not None
    line = shapely.LineString([(p[0], p[1]) for p in path])
    assert line.distance(BOX) >= 0.3 - 1e-6  # never closer than the clearance
    # around the box bloated by 0.3 (a 1.6 m square, mitred corners): 2 * hypot(0.5, 0.8) + 1.6
    assert 2.6 < line.length <= 2 * math.hypot(0.5, 0.8) + 1.6 + 1e-6
    assert path[0] == (0.7, 2.0, 0.0) and path[-1][:2] == (3.3, 2.0) and path[-1][2] == 1.0


def test_straight_line_when_visible_and_heading_of_travel_between():
    alley = _alley()
    path = shortest_base_path((0.7, 1.0, 0.5), (0.7, 3.0, -1.0), visibility_roadmap(alley))
    assert path == [(0.7, 1.0, 0.5), (0.7, 3.0, -1.0)]
    around = shortest_base_path((0.7, 2.0, 0.0), (3.3, 2.0, 1.0), visibility_roadmap(alley))
    for prev, cur in zip(around[:-2], around[1:-1], strict=True):
        assert math.isclose(cur[2], math.atan2(cur[1] - prev[1], cur[0] - prev[0]))


def test_start_outside_the_alley_is_connected():
    alley = _alley(0.3, 0.8)
    start = (0.3, 0.3, 0.0)  # outside: too far from the box
    path = shortest_base_path(start, (2.0, 1.0, 0.0), visibility_roadmap(alley))
    assert path is not None and path[0] == start
    assert alley.buffer(1e-3).covers(shapely.Point(path[1][:2]))


@settings(max_examples=examples(400), deadline=None)
@given(n=st.integers(2, 8), edges=st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7), st.integers(1, 2)),
                                             max_size=30), source=st.integers(0, 7), target=st.integers(0, 7))
@example(n=4, edges=[(0, 1, 1), (0, 2, 1), (1, 3, 1), (2, 3, 1)], source=0, target=3)  # two ways, one length
def test_the_roadmaps_search_gives_networkx_dijkstra_path(n, edges, source, target):
    """The roadmap's own Dijkstra against networkx's, on graphs with few distinct weights (many equally short
    paths, so the tie-breaking shows) and edges added in any order: the same path, or both none."""
    ours = Roadmap(shapely.Polygon(), shapely.Polygon(), {i: {} for i in range(n)})
    theirs = nx.Graph()
    theirs.add_nodes_from(range(n))
    for a, b, w in edges:
        if a < n and b < n and a != b:
            ours.add_edge(a, b, float(w))
            theirs.add_edge(a, b, weight=float(w))
    source, target = source % n, target % n
    try:
        expected = nx.dijkstra_path(theirs, source, target, weight="weight")
    except nx.NetworkXNoPath:
        expected = None
    assert dijkstra_path(ours, source, target) == expected
    assert ours.edges == list(theirs.edges)
