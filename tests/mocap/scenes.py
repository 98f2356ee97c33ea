"""The paper's soup scenes (Example 1), small enough to read: ladle, pot, bowl, robot.

Built with msgspec.convert from plain data, the way a scene file is decoded.
"""

from __future__ import annotations

import copy
from typing import Any

import msgspec

from services.kernel.scene import Scene

POT_XY = (1.0, 0.5)
TABLE_Z = 0.75

_LADLE_AFFORDANCES = [
    {"name": "liquid", "able": True, "has": False,
     "manipulation": {"obj_pose": [-0.12, 0.0, 0.0], "EE": [0.24, 0.0, 0.0]}},
    {"name": "liquid", "able": True, "has": False,
     "manipulation": {"obj_pose": [0.0, 0.0, 0.0], "EE": [0.12, 0.0, 0.0]}},
]

BASE: dict[str, Any] = {
    "name": "soup_demo",
    "robot": {"pose": {"x": 0.0, "y": 0.0, "theta": 0.0}},
    "environment": {"boundary": [[-2.0, -2.0], [3.0, -2.0], [3.0, 3.0], [-2.0, 3.0]]},
    "objects": [
        {"name": "pot", "shape": "container",
         "pose": {"position": [POT_XY[0], POT_XY[1], TABLE_Z]},
         "properties": {"length": 0.40, "width": 0.40, "height": 0.25, "mass": 1.0},
         "affordances": [{"name": "liquid", "able": True, "has": True}]},
        {"name": "bowl", "shape": "container",
         "pose": {"position": [1.0, -0.5, TABLE_Z]},
         "properties": {"length": 0.30, "width": 0.30, "height": 0.14, "mass": 0.3},
         "affordances": [{"name": "liquid", "able": True, "has": False}]},
        {"name": "ladle",
         "pose": {"position": [0.5, 1.2, TABLE_Z]},
         "properties": {"length": 0.25, "width": 0.03, "height": 0.03, "mass": 0.1},
         "affordances": _LADLE_AFFORDANCES},
    ],
    "task": {"goal": ["has_liquid(bowl)", "not is_robot_carrying"]},
}

LADLE_IN_POT = (POT_XY[0] - 0.05, POT_XY[1], TABLE_Z + 0.05)
"""Demo 2: the ladle lies in the pot; its tips (x + 0.12) are inside the pot's interior."""


def demo1() -> Scene:
    """The ladle on the table, reachable and outside the pot."""
    return msgspec.convert(BASE, Scene)


def demo2() -> Scene:
    """The ladle starts inside the pot."""
    data = copy.deepcopy(BASE)
    for obj in data["objects"]:
        if obj["name"] == "ladle":
            obj["pose"]["position"] = list(LADLE_IN_POT)
    return msgspec.convert(data, Scene)
