"""The simulator as a judge: driven into an obstacle (no planner) the Stretch stops, with where and how deep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import messages as m
from services.kernel.stretch_urdf import CHECKED_LINKS
from services.robot_bridge.events import parse_event
from services.robot_bridge.sim_backend import SimStretch
from tests.robot_bridge.fixtures import DT_S, grip_ladle, kitchen, run_until_idle

TABLE_FRONT_Y_M = 3.0
"""The kitchen's table spans y 3.0..3.5; the robot starts at (1, 1) facing +x."""


def _drive_into_the_table(sim: SimStretch) -> m.RobotCommand:
    return m.RobotCommand(command_id="ram", kind="trajectory",
                          trajectory=m.Trajectory(base=[(1.0, 3.25, math.pi / 2)]))


def test_driving_into_a_table_stops_the_robot_at_the_contact_with_the_reason_and_where():
    sim = SimStretch(kitchen())
    [outcome] = run_until_idle(sim, _drive_into_the_table(sim))
    assert outcome.status == "failed"
    assert outcome.reason.startswith("collision: ") and outcome.reason.endswith(" with table")
    hits = sim.collisions()  # every link that touched in that tick (the open fingers reach past the base)
    assert hits and outcome.reason == f"collision: {hits[0].link} with table"
    for collision in hits:
        assert collision.object == "table" and collision.link in CHECKED_LINKS and not collision.held
        assert collision.command_id == "ram"
        # one 20 ms tick at up to 0.3 m/s deep at most, at the table's front face
        assert 0.0 < collision.depth_m <= 0.3 * DT_S + 1e-3
        assert collision.position[1] == pytest.approx(TABLE_FRONT_Y_M, abs=0.01)
    assert not sim.state().moving
    stopped_at = sim.state().base
    for _ in range(50):
        sim.step(DT_S)
    assert sim.state().base == stopped_at and sim.collisions() == []  # a standing contact is reported once


def test_a_robot_stopped_in_contact_may_back_out_but_not_push_on():
    sim = SimStretch(kitchen())
    run_until_idle(sim, _drive_into_the_table(sim))
    sim.collisions()
    base = sim.state().base
    [back] = run_until_idle(sim, m.RobotCommand(command_id="back", kind="trajectory", trajectory=m.Trajectory(
        base=[(base.x, base.y - 0.03, base.theta)])))
    assert back.status == "succeeded", back.reason
    assert sim.collisions() == []
    [again] = run_until_idle(sim, _drive_into_the_table(sim))
    assert again.status == "failed" and "with table" in again.reason
    hits = sim.collisions()  # reported once: every link that touched, on the tick the robot stopped
    assert hits and {c.object for c in hits} == {"table"} and len({c.link for c in hits}) == len(hits)


def test_grasping_is_not_a_collision():
    sim = SimStretch(kitchen())
    assert grip_ladle(sim)[0].status == "succeeded"
    [lifted] = run_until_idle(sim, m.RobotCommand(command_id="up", kind="trajectory",
                                                  trajectory=m.Trajectory(arm=[(0.9, 0.0)])))
    assert lifted.status == "succeeded", lifted.reason
    assert sim.collisions() == []


def test_an_obstacle_moved_onto_the_idle_robot_is_reported_without_a_command():
    sim = SimStretch(kitchen())
    sim.step(DT_S)
    sim.apply_event(parse_event("0:move:cup:1.0,1.0,0"))
    sim.step(DT_S)
    hits = sim.collisions()
    assert hits and {c.object for c in hits} == {"cup"} and all(c.command_id == "" for c in hits)


def test_an_idle_world_is_not_checked_again():
    sim = SimStretch(kitchen())
    sim.step(DT_S)
    checks = sim.contact.checks
    for _ in range(100):
        sim.step(DT_S)
    assert sim.contact.checks == checks
    assert np.isfinite(sim.state().base.x)
