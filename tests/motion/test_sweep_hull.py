"""A held object's sweep along one axis reuses the hull shape of an earlier sweep in that direction
(services/motion/arm.py:Carried.sweep): it must be the hull Qhull computes for the move itself.

Random boxes (random sizes and rotations, some exactly aligned with the arm's axes, as a tool lies in the
gripper) swept by random lengths along the lift, the extension and the base's drive, both ways: the reused
hull's vertices are Qhull's vertices of the same points, and FCL finds the same contacts with random boxes.
"""

from __future__ import annotations

import fcl
import numpy as np
from hypothesis import example, given, settings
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


def _qhull(points: np.ndarray) -> ConvexHull:
    try:
        return ConvexHull(points)
    except QhullError:
        return ConvexHull(points, qhull_options="QJ")


def _vertex_set(points: np.ndarray) -> set[tuple[float, ...]]:
    hull = _qhull(points)
    return {tuple(np.round(points[i], 9)) for i in hull.vertices}


ON_SURFACE_M = 1e-9
"""A vertex one hull has and the other has not must lie this close to the other's faces, or inside."""


def _same_hull(ours: np.ndarray, points: np.ndarray) -> None:
    """The reused hull's vertices are Qhull's vertices of the points, but for points on the surface.

    A box turned by 1e-13 rad has corners that far off the plane of a face. Whether Qhull keeps such a
    corner as a vertex or merges it into the face depends on the length of the move, so the shape reused
    from a longer move may lack it (hypothesis found yaw 1.45e-13 rad, CI 2026-12-18). The hulls are then
    the same to 1e-13 m; a vertex off the surface by more than ON_SURFACE_M is still a failure.
    """
    mine, qhull = {tuple(np.round(v, 9)) for v in ours}, _vertex_set(points)
    for extra, other in ((qhull - mine, ours), (mine - qhull, points)):
        if extra:
            faces = _qhull(np.asarray(other)).equations
            outside = (np.asarray(sorted(extra)) @ faces[:, :3].T + faces[:, 3]).max()
            assert outside <= ON_SURFACE_M, (sorted(extra), outside)


size = st_.tuples(st_.floats(0.01, 0.5), st_.floats(0.01, 0.5), st_.floats(0.01, 0.5))
rpy = st_.tuples(st_.floats(-3.1, 3.1), st_.floats(-3.1, 3.1), st_.floats(-3.1, 3.1))
length = st_.floats(0.001, 1.0).flatmap(lambda v: st_.sampled_from([v, -v]))


@settings(max_examples=examples(200), deadline=None)
@given(size=size, rpy=rpy, aligned=st_.booleans(), axis=st_.integers(0, 2), first=length, second=length,
       probe=st_.tuples(st_.floats(-0.6, 0.6), st_.floats(-1.2, 0.6), st_.floats(-0.6, 0.6)))
@example(size=(0.25, 0.03125, 0.125), rpy=(0.0, 0.0, 1.4508803206011493e-13), aligned=False, axis=1, first=1.0,
         second=0.5, probe=(0.0, 0.0, 0.0))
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
        _same_hull(hull.verts, stacked)
        box = fcl.CollisionObject(fcl.Box(0.1, 0.1, 0.1), fcl.Transform(np.eye(3), np.asarray(probe)))
        ours = fcl.collide(fcl.CollisionObject(hull.geom, fcl.Transform()), box, fcl.CollisionRequest(),
                           fcl.CollisionResult())
        theirs = fcl.collide(fcl.CollisionObject(direct.geom, fcl.Transform()), box, fcl.CollisionRequest(),
                             fcl.CollisionResult())
        assert ours == theirs
