"""Bad frames are dropped and counted per reason, never passed on, never a crash."""

from __future__ import annotations

import math

import pytest

from services.bus.viz import decode_transforms
from services.kernel import messages as m
from services.mocap import frame_filter as ff
from services.mocap.frames import Frame
from services.mocap.pipeline import MocapPipeline
from tests.fakebus import FakeBus
from tests.mocap.helpers import MS, body
from tests.mocap.scenes import demo1

GOOD = body("bowl", (1.0, -0.5, 0.75))

BAD_BODIES = {
    "unknown name": (body("spoon", (0.0, 0.0, 0.0)), ff.UNKNOWN_BODY),
    "nan position": (body("ladle", (math.nan, 0.0, 0.0)), ff.NOT_FINITE),
    "inf position": (body("ladle", (0.0, math.inf, 0.0)), ff.NOT_FINITE),
    "nan quaternion": (body("ladle", (0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)), ff.NOT_FINITE),
    "zero quaternion": (body("ladle", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)), ff.NON_UNIT_QUATERNION),
    "unnormalised quaternion": (body("ladle", (0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 1.0)), ff.NON_UNIT_QUATERNION),
}


@pytest.mark.parametrize("case", sorted(BAD_BODIES))
def test_bad_body_dropped_rest_passes(case):
    bad, reason = BAD_BODIES[case]
    filt = ff.FrameFilter(["bowl", "ladle", "stretch"])
    out = filt.accept(Frame(stamp_ns=1, number=0, bodies=[GOOD, bad]))
    assert out is not None
    assert [b.name for b in out.bodies] == ["bowl"]
    assert filt.drops.snapshot() == {reason: 1}


@pytest.mark.parametrize("case", sorted(set(BAD_BODIES) - {"unknown name"}))
def test_a_bad_body_is_dropped_after_the_same_body_passed_good_and_good_passes_again(case):
    """The filter passes a body whose values are those that passed last time without checking them again
    (most bodies stand still): a bad pose after a good one must still be checked, and dropped."""
    bad, reason = BAD_BODIES[case]
    good = body(bad.name, (0.5, 0.5, 0.5))
    filt = ff.FrameFilter(["ladle", "stretch"])
    frames = [good, good, bad, good, bad]
    kept = [filt.accept(Frame(stamp_ns=(i + 1) * MS, number=i, bodies=[b])) for i, b in enumerate(frames)]
    assert [k is not None for k in kept] == [True, True, False, True, False]
    assert filt.drops.snapshot() == {reason: 2}


@pytest.mark.parametrize("second_stamp", [5 * MS, 10 * MS], ids=["backwards", "repeated"])
def test_time_not_advancing_drops_the_frame(second_stamp):
    filt = ff.FrameFilter(["bowl"])
    assert filt.accept(Frame(stamp_ns=10 * MS, number=0, bodies=[GOOD])) is not None
    assert filt.accept(Frame(stamp_ns=second_stamp, number=1, bodies=[GOOD])) is None
    assert filt.drops.snapshot() == {ff.TIME_BACKWARDS: 1}
    assert filt.accept(Frame(stamp_ns=11 * MS, number=2, bodies=[GOOD])) is not None


def test_untracked_body_passes_with_a_neutral_pose():
    filt = ff.FrameFilter(["ladle"])
    out = filt.accept(Frame(stamp_ns=1, number=0, bodies=[body("ladle", (math.nan,) * 3, (0.0,) * 4,
                                                               tracked=False)]))
    assert out.bodies[0].tracked is False
    assert all(math.isfinite(v) for v in (*out.bodies[0].pose.position, *out.bodies[0].pose.orientation))
    assert filt.drops.total == 0


@pytest.mark.parametrize("case", sorted(BAD_BODIES))
def test_pipeline_never_publishes_a_bad_body(case):
    bad, reason = BAD_BODIES[case]
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, demo1(), gripper=None)
    pipeline.on_frame(Frame(stamp_ns=1 * MS, number=0, bodies=[GOOD, bad]))
    pipeline.on_frame(Frame(stamp_ns=2 * MS, number=1, bodies=[bad]))
    frames = bus.of(m.MOCAP_FRAME)
    assert len(frames) == 1
    assert [b.name for b in frames[0].bodies] == ["bowl"]
    assert pipeline.drops.snapshot() == {reason: 2}
    for state in bus.of(m.WORLD_STATE):
        assert all(math.isfinite(v) for o in state.objects for v in o.pose.position)
    assert [t.child_frame_id for t in decode_transforms(bus.raw[0][1]).transforms] == ["bowl"]


def test_drop_counts_reach_the_bus_report_and_the_log():
    import threading

    from services.bus.session import DropCounter
    from services.mocap.service import _log_drops
    from tests.mocap.test_natnet import wait_until

    bus = FakeBus("mocap")
    bus.drops = DropCounter()  # the real Bus's counter, published on tamp/drops/mocap by run_service
    pipeline = MocapPipeline(bus, demo1(), gripper=None)
    pipeline.on_frame(Frame(stamp_ns=1 * MS, number=0, bodies=[GOOD, body("spoon", (0.0, 0.0, 0.0))]))
    pipeline.on_frame(Frame(stamp_ns=1 * MS, number=1, bodies=[GOOD]))
    assert bus.drops.snapshot() == {"mocap/unknown_body": 1, "mocap/time_backwards": 1}
    stop = threading.Event()
    thread = threading.Thread(target=_log_drops, args=(pipeline, bus, stop), daemon=True)
    thread.start()
    try:
        assert wait_until(lambda: any("time_backwards" in text for _, text in bus.logs), timeout_s=5)
    finally:
        stop.set()
        thread.join(5)
    assert ("warning", "mocap dropped: {'time_backwards': 1, 'unknown_body': 1}") in bus.logs
