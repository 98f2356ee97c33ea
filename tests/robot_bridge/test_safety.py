"""Every kind of bad command is refused with a reason naming the problem, before anything moves."""

from __future__ import annotations

import pytest

from services.kernel import messages as m
from services.robot_bridge.safety import STALE_AFTER_NS, CommandContext, check_command
from services.robot_bridge.sim_backend import SimStretch
from tests.robot_bridge.fixtures import DT_S, kitchen

NOW_NS = 100_000_000_000


def context(**overrides) -> CommandContext:
    base = dict(now_ns=NOW_NS, base=m.BaseState(x=1.0, y=1.0, theta=0.0),
                objects={"ladle": 2, "pot": 1, "bowl": 1, "wide": 0},
                object_widths_m={"ladle": 0.03, "wide": 0.3},
                boundary=[(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)])
    base.update(overrides)
    return CommandContext(**base)


def command(stamp_ns: int = NOW_NS, **fields) -> m.RobotCommand:
    cmd = m.RobotCommand(command_id=fields.pop("command_id", "c1"), kind=fields.pop("kind", "trajectory"),
                         **fields)
    cmd.header = m.Header(sender="planner", seq=0, stamp_ns=stamp_ns)
    return cmd


def traj(**fields) -> m.Trajectory:
    return m.Trajectory(**fields)


GOOD = [
    command(trajectory=traj(base=[(2.0, 2.0, 0.0)], arm=[(0.8, 0.3)], gripper_m=0.05)),
    command(kind="grip", object="ladle", grasp_loc=2),
    command(kind="ungrip", object="ladle"),
    command(kind="stop", stamp_ns=0),  # a stop is never refused, however old
    command(speeds={"base_m_s": 0.1, "lift_m_s": 0.15}),
    command(effect={"kind": "do", "affordance": "liquid", "receiver": "ladle", "sender": "pot"}),
]


@pytest.mark.parametrize("cmd", GOOD, ids=lambda c: c.kind)
def test_good_commands_pass(cmd):
    held = "ladle" if cmd.kind == "ungrip" else None
    assert check_command(cmd, context(held=held)) is None


REFUSED = [
    ("lift above range", command(trajectory=traj(arm=[(1.3, 0.1)])), {}, "trajectory.arm[0].z 1.300 m"),
    ("lift below range", command(trajectory=traj(arm=[(0.5, 0.1), (-0.1, 0.1)])), {}, "trajectory.arm[1].z"),
    ("arm over-extended", command(trajectory=traj(arm=[(0.5, 0.7)])), {}, "outside arm range"),
    ("pre_arm out of range", command(trajectory=traj(pre_arm=[(0.5, -0.2)])), {}, "trajectory.pre_arm[0].d"),
    ("gripper too wide", command(trajectory=traj(gripper_m=0.2)), {}, "trajectory.gripper_m 0.2"),
    ("not finite", command(trajectory=traj(arm=[(float("nan"), 0.1)])), {}, "not finite"),
    ("speed above limit", command(speeds={"base_m_s": 0.5}), {}, "speeds.base_m_s 0.5"),
    ("unknown speed", command(speeds={"warp": 1.0}), {}, "speeds.warp: unknown"),
    ("waypoint outside", command(trajectory=traj(base=[(5.0, 1.0, 0.0)])), {}, "trajectory.base[0]"),
    ("waypoint too near the wall", command(trajectory=traj(base=[(0.1, 1.0, 0.0)])), {}, "radius"),
    ("path leaves the room", command(trajectory=traj(base=[(3.5, 3.0, 0.0)])),
     {"boundary": [(0, 0), (4, 0), (4, 4), (3.0, 4), (3.0, 1.5), (1.5, 1.5), (1.5, 4), (0, 4)],
      "base": m.BaseState(x=0.5, y=3.0, theta=0.0)}, "path to waypoint 0"),
    ("no scene to drive in", command(trajectory=traj(base=[(2.0, 2.0, 0.0)])), {"boundary": None},
     "no scene"),
    ("unknown object", command(kind="grip", object="spoon"), {}, "object 'spoon' is unknown"),
    ("bad grasp location", command(kind="grip", object="ladle", grasp_loc=3), {}, "grasp_loc 3 of ladle"),
    ("effect on unknown object", command(effect={"kind": "do", "affordance": "liquid", "receiver": "spoon",
                                                 "sender": "pot"}), {}, "effect.receiver 'spoon'"),
    ("bad effect kind", command(effect={"kind": "pour", "affordance": "liquid", "receiver": "ladle",
                                        "sender": "pot"}), {}, "effect.kind 'pour'"),
    ("stale", command(stamp_ns=NOW_NS - STALE_AFTER_NS - 1), {}, "stale command"),
    ("future", command(stamp_ns=NOW_NS + STALE_AFTER_NS + 1), {}, "command from the future"),
    ("busy", command(command_id="c2"), {"running_command_id": "c1"}, "busy with command 'c1'"),
    ("grip while holding", command(kind="grip", object="ladle"), {"held": "pot"}, "already holding pot"),
    ("grip too wide an object", command(kind="grip", object="wide"), {}, "exceeds the gripper"),
    ("ungrip the wrong object", command(kind="ungrip", object="ladle"), {}, "holding nothing"),
    ("empty id", command(command_id=""), {}, "command_id is empty"),
]


@pytest.mark.parametrize(("cmd", "ctx", "expected"), [r[1:] for r in REFUSED],
                         ids=[r[0] for r in REFUSED])
def test_bad_commands_are_refused_with_the_reason(cmd, ctx, expected):
    reason = check_command(cmd, context(**ctx))
    assert reason is not None and expected in reason


def test_a_robot_too_near_a_wall_may_drive_away_but_not_along_it():
    near = {"base": m.BaseState(x=0.1, y=1.0, theta=0.0)}
    assert check_command(command(trajectory=traj(base=[(1.0, 1.0, 0.0)])), context(**near)) is None
    along = command(trajectory=traj(base=[(1.0, 1.0, 0.0), (1.0, 3.0, 0.0), (0.1, 3.0, 0.0)]))
    reason = check_command(along, context(**near))
    assert reason is not None and "trajectory.base[2]" in reason


def test_removed_object_is_unknown_to_the_simulator_context():
    sim = SimStretch(kitchen())
    sim.world.bodies["ladle"].present = False
    reason = check_command(command(kind="grip", object="ladle"), sim.context(NOW_NS))
    assert reason and "no longer present" in reason


def test_refused_command_moves_nothing():
    """The service checks first; a refused command never reaches the backend (see test_service)."""
    sim = SimStretch(kitchen())
    before = sim.state()
    cmd = command(trajectory=traj(base=[(9.0, 9.0, 0.0)]))
    assert check_command(cmd, sim.context(NOW_NS)) is not None
    for _ in range(5):
        sim.step(DT_S)
    assert sim.state() == before
