"""FINDFREESPACE (paper section III-D): the alley around the objects the base may stand and drive in.

Inside the environment boundary (shrunk by the robot radius so the whole base stays
inside), outside every object footprint bloated by the minimum clearance (the base must
not touch anything), and inside the union of footprints bloated by the maximum
clearance (far from every object the arm would have to over-extend). Buffers use mitre
joins: rectangular footprints stay rectangles, which keeps the roadmap small and the
clearance along every edge exact (corners get a little more).
"""

from __future__ import annotations

import shapely
from shapely.geometry.base import BaseGeometry

from services.kernel.scene import Environment


def free_space_alley(
    environment: Environment,
    footprints: list[shapely.Polygon],
    robot_radius: float,
    min_clearance: float,
    max_clearance: float,
) -> BaseGeometry:
    """The free-space alley as a shapely (Multi)Polygon (possibly empty).

    footprints: the objects' floor shadows (see ObjectGeometry.footprint). min_clearance is
    measured from a footprint to the base's centre, so it is raised to at least robot_radius.
    """
    min_c = max(min_clearance, robot_radius)
    max_c = max(max_clearance, min_c)
    boundary = shapely.Polygon(environment.boundary)
    if not boundary.is_valid:
        boundary = shapely.make_valid(boundary)
    inner = boundary.buffer(-robot_radius, join_style="mitre")
    if not footprints:
        return inner
    blocked = shapely.union_all([fp.buffer(min_c, join_style="mitre") for fp in footprints])
    near = shapely.union_all([fp.buffer(max_c, join_style="mitre") for fp in footprints])
    return inner.intersection(near).difference(blocked)
