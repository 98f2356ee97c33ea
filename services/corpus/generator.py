"""Kitchens nobody tuned for: a seeded generator of scenes for the corpus benchmark.

The shipped scenes were written with the planner in mind; a new user's kitchen was not.
This module draws kitchens from one seed the way a person would set them up: 1 to 4
benches (0.5 to 0.9 m high) against the walls of a 4 x 4 m room, a cabinet or two in
the middle, 1 to 3 tools of different lengths (held at the handle end, some also in the
middle), containers 0.08 to 0.3 m tall (pots and bowls too wide to carry, jars and mugs
the robot can carry) and a goal of 1 or 2 transfers ("has_liquid(bowl)"). Objects lie
near a bench's front edge, rotated a little, sometimes two on one bench.

What a person would not do is not drawn either: no container so tall on so high a bench
that its rim is above what the Stretch's lift can reach over (RIM_MAX_M), no two objects
overlapping, nothing hanging over a bench's edge. Nothing else is filtered: a scene the
planner fails on stays in the corpus.

Deterministic: the same seed gives the same scene, on every machine (``random.Random``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any

from services.kernel.scene_loader import scene_from_dict

ROOM_M = 4.0
"""The room is ROOM_M x ROOM_M; the robot starts at (0.5, 0.5) facing +x."""
START = (0.5, 0.5)
RIM_MAX_M = 1.05
"""Highest rim of a container (bench top + container height): the lift tops at 1.10 m and a
tool's tip must go below the rim."""
EDGE_INSET_M = (0.06, 0.16)
"""How far from a bench's front edge a container's near side lies (a person's reach)."""
TOOL_OVERHANG_M = (0.035, 0.08)
"""How far beyond the front edge a tool's grasp point (its handle end) lies: the gripper's box reaches
1.6 cm past the fingers and ~1 cm sideways when the tool is rotated, plus the 1 cm clearance. The
tool's middle stays on the bench (:func:`_overhang`)."""
YAW_JITTER_RAD = math.radians(12.0)
"""Tools lie with the handle towards the front edge, rotated up to this much."""
GAP_M = 0.05
"""Objects on one bench keep this far apart."""
AFFORDANCES = ("liquid", "powder", "water")
IDENTITY = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]


@dataclass
class Bench:
    """A bench against one wall: its centre, along-wall and depth extents, height, inward normal."""

    name: str
    cx: float
    cy: float
    along_m: float
    depth_m: float
    height_m: float
    normal: tuple[float, float]
    used: list[tuple[float, float]]  # occupied intervals along the front edge (offsets from centre)

    def along_axis(self) -> tuple[float, float]:
        """The unit vector along the front edge (the normal turned by -90 degrees)."""
        return (self.normal[1], -self.normal[0])

    def to_dict(self) -> dict[str, Any]:
        vertical = self.normal[0] != 0  # against the west or east wall: long side along y
        length, width = (self.depth_m, self.along_m) if vertical else (self.along_m, self.depth_m)
        return _box(self.name, (self.cx, self.cy, 0.0), 0.0, (length, width, self.height_m), 20.0)


def _box(name: str, position: tuple[float, float, float], yaw: float, size: tuple[float, float, float],
         mass: float, shape: str = "box", affordances: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    obj: dict[str, Any] = {
        "name": name,
        "pose": {"position": [round(v, 4) for v in position], "rpy": [0.0, 0.0, round(yaw, 4)]},
        "properties": {"length": round(size[0], 4), "width": round(size[1], 4), "height": round(size[2], 4),
                       "mass": round(mass, 3)},
        "shape": shape,
    }
    if affordances:
        obj["affordances"] = affordances
    return obj


def _affordance(name: str, obj_pose: tuple[float, float, float], ee: tuple[float, float, float] = (0, 0, 0),
                has: bool = False) -> dict[str, Any]:
    return {"name": name, "able": True, "has": has,
            "manipulation": {"obj_pose": [round(v, 4) for v in obj_pose], "obj_R": IDENTITY,
                             "EE": [round(v, 4) for v in ee]}}


WALLS = {  # wall -> (inward normal, span of the bench centre along the wall)
    "north": ((0.0, -1.0), (0.9, 3.1)),
    "east": ((-1.0, 0.0), (0.9, 3.1)),
    "south": ((0.0, 1.0), (1.9, 3.1)),   # the robot starts in the south-west corner
    "west": ((1.0, 0.0), (1.9, 3.1)),
}


def _benches(rng: random.Random) -> list[Bench]:
    """1 to 4 benches, each against a different wall, backs 0 to 10 cm off the wall."""
    walls = rng.sample(sorted(WALLS), rng.randint(1, 4))
    out = []
    for i, wall in enumerate(sorted(walls)):
        normal, (lo, hi) = WALLS[wall]
        along, depth = rng.uniform(0.8, 1.2), rng.uniform(0.45, 0.6)
        centre = rng.uniform(lo + along / 2 - 0.4, hi - along / 2 + 0.4)
        centre = min(max(centre, lo), hi)
        off = rng.uniform(0.0, 0.1) + depth / 2
        nx, ny = normal
        cx = off if nx > 0 else ROOM_M - off if nx < 0 else centre
        cy = off if ny > 0 else ROOM_M - off if ny < 0 else centre
        out.append(Bench(f"bench{i + 1}", cx, cy, along, depth, round(rng.uniform(0.5, 0.9), 2), normal, []))
    return out


def _cabinets(rng: random.Random) -> list[dict[str, Any]]:
    """One or two cabinets in the middle of the room, the robot drives around them."""
    count = rng.randint(1, 2)
    if count == 1:
        spots = [(2.0 + rng.uniform(-0.2, 0.2), 2.0 + rng.uniform(-0.2, 0.2))]
    else:
        spots = [(1.65 + rng.uniform(-0.05, 0.05), 2.0 + rng.uniform(-0.1, 0.1)),
                 (2.35 + rng.uniform(-0.05, 0.05), 2.0 + rng.uniform(-0.1, 0.1))]
    out = []
    for i, (x, y) in enumerate(spots):
        side = rng.uniform(0.35, 0.5) if count == 2 else rng.uniform(0.4, 0.6)
        out.append(_box(f"cabinet{i + 1}", (x, y, 0.0), 0.0, (side, side, rng.uniform(0.9, 1.2)), 30.0))
    return out


@dataclass
class Item:
    """An object to put on a bench: its scene entry (pose filled in later), footprint and kind."""

    obj: dict[str, Any]
    kind: str  # "tool" or "container"
    yaw_offset: float  # a tool's rotation from "handle towards the edge"; a container's yaw


def _tool(rng: random.Random, name: str, affordance: str, length_m: float) -> Item:
    """A ladle-like tool: held at the handle end (tip 2 cm from the far end), sometimes also in the middle."""
    width, height = rng.uniform(0.025, 0.04), rng.uniform(0.02, 0.03)
    grasps = [_affordance(affordance, (-length_m / 2 + 0.03, 0, 0), (length_m - 0.05, 0, 0))]
    if rng.random() < 0.5:
        grasps.append(_affordance(affordance, (0, 0, 0), (length_m / 2 - 0.02, 0, 0)))
    obj = _box(name, (0, 0, 0), 0.0, (length_m, width, height), rng.uniform(0.05, 0.2), affordances=grasps)
    return Item(obj, "tool", rng.uniform(-YAW_JITTER_RAD, YAW_JITTER_RAD))


def _container(rng: random.Random, name: str, affordance: str, has: bool, carryable: bool,
               wide: tuple[float, float], tall: tuple[float, float]) -> Item:
    """A container; carryable ones are narrower than the open gripper and light (a mug, a jar)."""
    if carryable:
        side, mass = rng.uniform(0.07, 0.095), rng.uniform(0.15, 0.45)
        length, width = side, side
    else:
        length, width, mass = rng.uniform(*wide), rng.uniform(*wide), rng.uniform(1.0, 3.0)
        length, width = max(length, 0.12), max(width, 0.12)
    height = rng.uniform(*tall)
    if carryable:  # held near the rim like demo 3's cup; its bottom is the tip that dips
        rim = round(height - 0.01, 3)
        manip = _affordance(affordance, (0, 0, rim), (0, 0, -rim), has=has)
    else:  # obj_pose: the preferred point of a tip dipped in, i.e. how deep
        manip = _affordance(affordance, (0, 0, round(height * rng.uniform(0.2, 0.7), 3)), has=has)
    obj = _box(name, (0, 0, 0), 0.0, (length, width, height), mass, "container", [manip])
    return Item(obj, "container", rng.uniform(0.0, math.pi / 2))


def _items(rng: random.Random) -> tuple[list[Item], list[str]]:
    """The tools and containers of 1 or 2 transfers, and the goal."""
    transfers = rng.randint(1, 2)
    kinds = rng.sample(AFFORDANCES, transfers)
    items: list[Item] = []
    goal = []
    for i, kind in enumerate(kinds, start=1):
        items.append(_container(rng, f"source{i}", kind, True, rng.random() < 0.3, (0.2, 0.4), (0.1, 0.3)))
        items.append(_container(rng, f"target{i}", kind, False, rng.random() < 0.4, (0.14, 0.3), (0.08, 0.16)))
        goal.append(f"has_{kind}(target{i})")
    n_tools = rng.randint(transfers, 3)
    lengths = sorted(rng.sample(range(18, 36), n_tools))  # different lengths, in cm
    tool_kinds = list(kinds) + [rng.choice(AFFORDANCES) for _ in range(n_tools - transfers)]
    rng.shuffle(tool_kinds)
    for i, (kind, length) in enumerate(zip(tool_kinds, rng.sample(lengths, n_tools), strict=True), start=1):
        items.append(_tool(rng, f"tool{i}", kind, length / 100))
    return items, [*goal, "not is_robot_carrying"]


def _extents(item: Item, yaw: float, bench: Bench) -> tuple[float, float]:
    """Half extents of an item's footprint at world ``yaw``: along the bench's front edge, and across it."""
    props = item.obj["properties"]
    hl, hw = props["length"] / 2, props["width"] / 2
    ax, ay = bench.along_axis()
    c, s = math.cos(yaw), math.sin(yaw)
    along = abs(hl * (c * ax + s * ay)) + abs(hw * (-s * ax + c * ay))
    nx, ny = bench.normal
    across = abs(hl * (c * nx + s * ny)) + abs(hw * (-s * nx + c * ny))
    return along, across


def _fit_height(item: Item, bench: Bench) -> None:
    """A container as tall as the bench allows: its rim no higher than RIM_MAX_M (its dip depth scaled)."""
    props = item.obj["properties"]
    limit = round(RIM_MAX_M - bench.height_m, 3)
    if item.kind != "container" or props["height"] <= limit:
        return
    manip = item.obj["affordances"][0]["manipulation"]
    for key in ("obj_pose", "EE"):  # a cup's grasp near the rim and its tip at the bottom scale alike
        manip[key][2] = round(manip[key][2] * limit / props["height"], 3)
    props["height"] = limit


def _position(item: Item, bench: Bench, yaw: float, offset: float, inset: float) -> tuple[float, float]:
    """Where an item's origin goes: a container ``inset`` behind the front edge; a tool with its grasp
    point (the handle end) ``inset`` beyond the edge, the handle overhanging it as in the shipped scenes
    (the Stretch's gripper closes horizontally at the grasp's height, so it cannot take a handle lying
    flat on the top)."""
    nx, ny = bench.normal
    ax, ay = bench.along_axis()
    fx = bench.cx + nx * bench.depth_m / 2 + ax * offset
    fy = bench.cy + ny * bench.depth_m / 2 + ay * offset
    if item.kind != "tool":
        return fx - nx * inset, fy - ny * inset
    gx = item.obj["affordances"][0]["manipulation"]["obj_pose"][0]
    grasp_x, grasp_y = fx + nx * inset, fy + ny * inset
    return grasp_x - gx * math.cos(yaw), grasp_y - gx * math.sin(yaw)


def _overhang(item: Item) -> tuple[float, float]:
    """The range of a tool's grasp point beyond the edge that leaves its middle (where its weight
    is) 3 cm on the bench: a short tool overhangs less."""
    length = item.obj["properties"]["length"]
    lo, hi = TOOL_OVERHANG_M
    return lo, max(lo, min(hi, length / 2 - 0.06))


def _place(rng: random.Random, item: Item, benches: list[Bench]) -> bool:
    """Put an item near a random bench's front edge where nothing else is; False if none had room."""
    for _ in range(20):
        bench = rng.choice(benches)
        nx, ny = bench.normal
        yaw = math.atan2(-ny, -nx) + item.yaw_offset if item.kind == "tool" else item.yaw_offset
        along, across = _extents(item, yaw, bench)
        if item.kind == "tool":  # the tool's middle is off its grasp point along the edge when rotated
            along += item.obj["properties"]["length"] / 2 * abs(math.sin(item.yaw_offset))
        room = bench.along_m / 2 - along - 0.02
        if room <= 0 or across * 2 > bench.depth_m - 0.1:
            continue
        offset = rng.uniform(-room, room)
        if any(offset + along + GAP_M > lo and offset - along - GAP_M < hi for lo, hi in bench.used):
            continue
        bench.used.append((offset - along, offset + along))
        _fit_height(item, bench)
        inset = rng.uniform(*(_overhang(item) if item.kind == "tool" else EDGE_INSET_M))
        x, y = _position(item, bench, yaw, offset, inset + (0.0 if item.kind == "tool" else across))
        item.obj["pose"] = {"position": [round(x, 4), round(y, 4), bench.height_m],
                            "rpy": [0.0, 0.0, round(math.atan2(math.sin(yaw), math.cos(yaw)), 4)]}
        return True
    return False


def corpus_scene(seed: int) -> dict[str, Any]:
    """The corpus scene of ``seed`` (a dict as the scene file holds it), checked by the scene loader."""
    rng = random.Random(seed)
    while True:
        benches = _benches(rng)
        items, goal = _items(rng)
        if all(_place(rng, item, benches) for item in items):
            break
    objects = [b.to_dict() for b in benches] + _cabinets(rng) + [item.obj for item in items]
    scene = {
        "name": f"corpus_{seed}",
        "robot": {"pose": {"x": START[0], "y": START[1], "theta": 0.0}, "model": "stretch",
                  "max_payload_kg": 0.5, "gripper_max_aperture_m": 0.1},
        "environment": {"boundary": [[0.0, 0.0], [ROOM_M, 0.0], [ROOM_M, ROOM_M], [0.0, ROOM_M]],
                        "alley": {"min_clearance_m": 0.3, "max_clearance_m": 0.8}},
        "objects": objects,
        "task": {"goal": goal},
    }
    scene_from_dict(scene, source=f"corpus seed {seed}")
    return scene
