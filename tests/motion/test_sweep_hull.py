"""A held object's sweep along one axis reuses the hull shape of an earlier sweep in that direction
(services/motion/arm.py:Carried.sweep): it must be the hull Qhull computes for the move itself.

Random boxes (random sizes and rotations, some exactly aligned with the arm's axes, as a tool lies in the
gripper) swept by random lengths along the lift, the extension and the base's drive, both ways: the reused
hull's vertices are Qhull's vertices of the same points, and FCL finds the same contacts with random boxes.
"""

from __future__ import annotations

import fcl
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st_
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from services.motion.arm import Carried
from services.motion.collision import convex_hull
from tests.tiers import examples

CORNERS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])


def _box_points(size, rpy, aligned: bool) -> np.ndarray:
    rotation = np.eye(3) if aligned else Rotation.from_euler("xyz", rpy).as_matrix()
    return (CORNERS * np.asarray(size)) @ rotation.T + np.array([0.1, -0.05, -0.02])


def _vertex_set(points: np.ndarray) -> set[tuple[float, ...]]:
    try:
        hull = ConvexHull(points)
    except QhullError:
        hull = ConvexHull(points, qhull_options="QJ")
    return {tuple(np.round(points[i], 9)) for i in hull.vertices}


size = st_.tuples(st_.floats(0.01, 0.5), st_.floats(0.01, 0.5), st_.floats(0.01, 0.5))
rpy = st_.tuples(st_.floats(-3.1, 3.1), st_.floats(-3.1, 3.1), st_.floats(-3.1, 3.1))
length = st_.floats(0.001, 1.0).flatmap(lambda v: st_.sampled_from([v, -v]))


@settings(max_examples=examples(200), deadline=None)
@given(size=size, rpy=rpy, aligned=st_.booleans(), axis=st_.integers(0, 2), first=length, second=length,
       probe=st_.tuples(st_.floats(-0.6, 0.6), st_.floats(-1.2, 0.6), st_.floats(-0.6, 0.6)))
def test_a_reused_sweep_hull_is_the_hull_of_the_move(size, rpy, aligned, axis, first, second, probe) -> None:
    points = _box_points(size, rpy, aligned)
    carried = Carried("tool", points, np.zeros(3))
    for move in (first, second):  # the first computes the shape, the second may reuse it
        args = [0.0, 0.0, 0.0]
        args[axis] = move
        hull = carried.sweep(*args)
        shift = np.array([args[2], -args[1], args[0]])
        stacked = np.vstack([points, points + np.array([round(v, 6) for v in shift])])
        direct = convex_hull(stacked)
        assert hull is not None and direct is not None
        assert {tuple(np.round(v, 9)) for v in hull.verts} == _vertex_set(stacked)
        box = fcl.CollisionObject(fcl.Box(0.1, 0.1, 0.1), fcl.Transform(np.eye(3), np.asarray(probe)))
        ours = fcl.collide(fcl.CollisionObject(hull.geom, fcl.Transform()), box, fcl.CollisionRequest(),
                           fcl.CollisionResult())
        theirs = fcl.collide(fcl.CollisionObject(direct.geom, fcl.Transform()), box, fcl.CollisionRequest(),
                             fcl.CollisionResult())
        assert ours == theirs
