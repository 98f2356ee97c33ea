"""What the executive watches during a step: the floor area the rest of its trajectory sweeps (issue 15)."""

from __future__ import annotations

from pathlib import Path

import msgspec

from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.planner.swept_area import Sweep, body_footprint, footprints
from services.planner.world_view import PlanWatch

SCENE = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
OBJECTS = {o.name: o for o in SCENE.objects}
CRATE = msgspec.convert({"name": "crate", "pose": {"position": [0.0, 0.0, 0.0]},
                         "properties": {"length": 0.3, "width": 0.3, "height": 0.3, "mass": 5.0}},
                        type(SCENE.objects[0]))
DRIVE = m.Trajectory(base=[(0.5, 0.5, 0.0), (2.0, 0.5, 0.0)], arm=[(0.6, 0.0)])
"""A straight drive along y = 0.5 from x = 0.5 to x = 2.0, facing +x (the arm points to -y)."""


def world(robot: m.BaseState, **positions: tuple[float, float, float]) -> m.WorldState:
    objects = [m.ObjectState(name=name, pose=m.Pose(position=pos)) for name, pos in positions.items()]
    return m.WorldState(revision=1, robot=robot, arm=m.ArmState(), objects=objects, facts=[])


def test_the_sweep_covers_the_drive_and_the_tucked_arm_beside_it_but_not_the_room() -> None:
    area = Sweep(m.BaseState(0.5, 0.5, 0.0), m.ArmState(), DRIVE).area()
    assert area.contains(body_footprint(CRATE, m.Pose(position=(1.2, 0.5, 0.0))).centroid)  # on the path
    assert area.intersects(body_footprint(CRATE, m.Pose(position=(1.2, 0.05, 0.0))))  # under the tucked arm
    assert not area.intersects(body_footprint(CRATE, m.Pose(position=(1.2, 1.1, 0.0))))  # 0.6 m to the left
    assert not area.intersects(body_footprint(CRATE, m.Pose(position=(2.8, 0.5, 0.0))))  # beyond the end


def test_only_what_is_still_ahead_counts() -> None:
    sweep = Sweep(m.BaseState(0.5, 0.5, 0.0), m.ArmState(), DRIVE)
    behind = footprints({"crate": CRATE}, world(m.BaseState(1.8, 0.5, 0.0), crate=(0.8, 0.5, 0.0)), set())
    assert sweep.bodies_entering(m.BaseState(1.8, 0.5, 0.0), behind) == []
    ahead = footprints({"crate": CRATE}, world(m.BaseState(1.8, 0.5, 0.0), crate=(2.1, 0.5, 0.0)), set())
    assert sweep.bodies_entering(m.BaseState(1.8, 0.5, 0.0), ahead) == ["crate"]


def test_a_body_that_comes_onto_the_path_blocks_it_one_that_was_there_does_not() -> None:
    objects = {**OBJECTS, "crate": CRATE}
    watch = PlanWatch(plan=[Step.parse("gofromto idle loc1 ladle loc1")])
    start = world(m.BaseState(0.5, 0.5, 0.0), crate=(3.7, 0.3, 0.0), table_pot=(1.2, 0.1, 0.0))
    watch.start_step(Sweep(start.robot, start.arm, DRIVE), start, objects)
    assert watch.clear == {"table_pot"}, "what lay in the sweep when the step began is the planner's"
    moving = world(m.BaseState(0.9, 0.5, 0.0), crate=(3.7, 0.3, 0.0), table_pot=(1.2, 0.1, 0.0))
    assert watch.path_blocked(moving, watch.plan[0]) == ""
    blocked = world(m.BaseState(0.9, 0.5, 0.0), crate=(1.5, 0.5, 0.0), table_pot=(1.2, 0.1, 0.0))
    assert watch.path_blocked(blocked, watch.plan[0]) == "path blocked by crate"
    assert watch.change_in(blocked, 0, during=True) == "path blocked by crate"
    watch.end_step()
    assert watch.path_blocked(blocked, watch.plan[0]) == ""


def test_the_object_a_grip_takes_and_the_held_one_do_not_block() -> None:
    objects = {**OBJECTS}
    watch = PlanWatch(plan=[Step.parse("grip ladle loc1")])
    start = world(m.BaseState(0.5, 0.5, 0.0), ladle=(3.0, 3.0, 0.6))
    watch.start_step(Sweep(start.robot, start.arm, m.Trajectory(arm=[(0.6, 0.3)])), start, objects)
    lifted = world(m.BaseState(0.5, 0.5, 0.0), ladle=(0.5, 0.1, 0.8))
    assert watch.path_blocked(lifted, watch.plan[0]) == ""


def test_the_memo_gives_a_still_body_its_footprint_again_and_a_moved_one_a_new_one() -> None:
    memo: dict = {}
    robot = m.BaseState(1.8, 0.5, 0.0)
    first = footprints({"crate": CRATE}, world(robot, crate=(2.1, 0.5, 0.0)), set(), memo)
    again = footprints({"crate": CRATE}, world(robot, crate=(2.1, 0.5, 0.0)), set(), memo)
    assert again["crate"] is first["crate"]
    moved = footprints({"crate": CRATE}, world(robot, crate=(2.1, 0.9, 0.0)), set(), memo)
    assert moved["crate"].equals(footprints({"crate": CRATE}, world(robot, crate=(2.1, 0.9, 0.0)), set())["crate"])
    assert not moved["crate"].equals(first["crate"])
    turned = world(robot, crate=(2.1, 0.9, 0.0))
    turned.objects[0].pose.orientation = (0.0, 0.0, 0.3826834323650898, 0.9238795325112867)  # 45 degrees
    x0, _, x1, _ = footprints({"crate": CRATE}, turned, set(), memo)["crate"].bounds
    assert x1 - x0 > 0.4, "a square of 0.3 m turned by 45 degrees spans 0.42 m"
    other = msgspec.structs.replace(CRATE, properties=msgspec.structs.replace(CRATE.properties, length=0.6))
    assert footprints({"crate": other}, turned, set(), memo)["crate"].area > moved["crate"].area * 1.5
