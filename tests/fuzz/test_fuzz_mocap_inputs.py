"""Issue 8, the mocap service's bus inputs: any SimTruth / RobotState the bus can decode is handled.

The Bus hands decoded messages to these handlers; a handler that raises is counted as a drop
and the message is lost, so the simulated mocap and the world-state pipeline must take any
well-typed value the bus decodes (stamps anywhere in 0..2^63-1, non-increasing; poses far away or
degenerate; unknown and repeated body names; held objects that do not exist).
"""

from __future__ import annotations

import math
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.mocap.pipeline import MocapPipeline
from services.mocap.sim_source import SimMocap
from tests.fakebus import FakeBus
from tests.fuzz.guard import no_hang
from tests.tiers import examples

SCENE = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
NAMES = sorted(o.name for o in SCENE.objects)
MS = 1_000_000

json_float = st.one_of(st.floats(-5.0, 5.0, allow_nan=False), st.floats(allow_nan=False, allow_infinity=False))
"""What a JSON float can be: finite (NaN and inf never arrive over the bus)."""
stamps = st.one_of(st.integers(0, 10**10), st.integers(0, 2**63 - 1))
"""The bus refuses stamps outside 0..2^63-1 at decode (tests/bus checks that)."""
poses = st.builds(m.Pose, position=st.tuples(json_float, json_float, json_float),
                  orientation=st.one_of(st.just((0.0, 0.0, 0.0, 1.0)),
                                        st.tuples(json_float, json_float, json_float, json_float)))
truth_bodies = st.lists(st.builds(m.TruthBody, name=st.sampled_from([*NAMES, "ghost", ""]), pose=poses,
                                  has=st.lists(st.sampled_from(["liquid", "x", ""]), max_size=2),
                                  present=st.booleans()), max_size=10)


def _stamped(msg: m.Message, stamp_ns: int, sender: str) -> m.Message:
    msg.header = m.Header(sender=sender, seq=0, stamp_ns=stamp_ns)
    return msg


inputs = st.lists(st.one_of(
    st.builds(lambda robot, bodies, stamp: ("truth", _stamped(m.SimTruth(robot=robot, bodies=bodies), stamp,
                                                               "bridge")),
              poses, truth_bodies, stamps),
    st.builds(lambda base, arm, held, loc, stamp: ("state", _stamped(
        m.RobotState(base=base, arm=arm, held=held, held_loc=loc), stamp, "bridge")),
        st.builds(m.BaseState, json_float, json_float, json_float),
        st.builds(m.ArmState, lift_m=json_float, extension_m=json_float, gripper_m=json_float),
        st.one_of(st.none(), st.sampled_from([*NAMES, "ghost"])), st.one_of(st.none(), st.integers(-3, 5)),
        stamps),
), min_size=1, max_size=12)


@settings(max_examples=examples(120), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messages=inputs)
@example(messages=[  # regression: the largest stamp, and a jump to it, through the viewer poses' protobuf
    ("truth", _stamped(m.SimTruth(robot=m.Pose(position=(0.0, 0.0, 0.0)), bodies=[]), 0, "bridge")),
    ("truth", _stamped(m.SimTruth(robot=m.Pose(position=(0.0, 0.0, 0.0)), bodies=[]), 2**63 - 1, "bridge"))])
def test_mocap_handlers_take_any_decodable_input(messages):
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, SCENE)
    sim = SimMocap(None, pipeline.drops)
    with no_hang(20.0, f"{len(messages)} mocap inputs"):
        for kind, msg in messages:
            if kind == "truth":
                frames, contents = sim.push(msg)
                assert len(frames) <= 240 * 2  # a gap is filled only up to max_gap_s, never without bound
                pipeline.on_sim_output(frames, contents)
            else:
                pipeline.on_robot_state(msg)
    # whatever went out went through the FakeBus's wire round trip; published poses are finite
    for frame in bus.of(m.MOCAP_FRAME):
        for body in frame.bodies:
            assert all(math.isfinite(v) for v in (*body.pose.position, *body.pose.orientation)), body
