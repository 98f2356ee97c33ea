"""The sim source: 50 Hz truth upsampled to exactly the 240 Hz grid, interpolated, with optional faults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import messages as m
from services.kernel.pose import quat_from_yaw, yaw_of
from services.mocap.frame_filter import TIME_BACKWARDS
from services.mocap.sim_source import NS_PER_S, SimMocap, SimMocapOptions

TRUTH_PERIOD_NS = NS_PER_S // 50
SPEED_M_S = 0.5
YAW_RATE = 0.8  # rad/s


def truth_at(stamp_ns: int, present: bool = True) -> m.SimTruth:
    """A world where the robot drives along x at SPEED and the ladle turns about z at YAW_RATE."""
    t = stamp_ns / NS_PER_S
    msg = m.SimTruth(robot=m.Pose(position=(SPEED_M_S * t, 0.0, 0.0)),
                     bodies=[m.TruthBody(name="ladle", pose=m.Pose(position=(1.0, 2.0, 0.75),
                                                                    orientation=quat_from_yaw(YAW_RATE * t)),
                                         has=["liquid"], present=present),
                             m.TruthBody(name="pot", pose=m.Pose(position=(1.0, 0.5, 0.75)))])
    msg.header = m.Header(sender="bridge", seq=stamp_ns // TRUTH_PERIOD_NS, stamp_ns=stamp_ns)
    return msg


def run(sim: SimMocap, seconds: float, start_ns: int = 0):
    frames, contents = [], []
    for k in range(int(round(seconds * 50)) + 1):
        out, obs = sim.push(truth_at(start_ns + k * TRUTH_PERIOD_NS))
        frames += out
        contents.append(obs)
    return frames, contents


def test_one_second_of_truth_gives_241_consecutive_frames():
    frames, _ = run(SimMocap(), 1.0)
    assert len(frames) == 241  # t = 0, 1/240, ..., 1 s inclusive
    assert [f.number for f in frames] == list(range(241))
    assert all(b.stamp_ns > a.stamp_ns for a, b in zip(frames, frames[1:], strict=False))
    assert frames[-1].stamp_ns == NS_PER_S


def test_frames_follow_the_240_hz_grid_from_an_offset_start():
    start = 7 * NS_PER_S + 3_000_000  # not on the grid
    frames, _ = run(SimMocap(), 2.0, start_ns=start)
    assert len(frames) == 480
    numbers = [f.number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + 480))
    for f in frames:
        assert f.stamp_ns == f.number * NS_PER_S // 240


def test_interpolation_is_linear_in_position_and_slerp_in_orientation():
    frames, _ = run(SimMocap(), 0.5)
    for frame in frames:
        t = frame.stamp_ns / NS_PER_S
        poses = {b.name: b.pose for b in frame.bodies}
        assert poses["stretch"].position[0] == pytest.approx(SPEED_M_S * t, abs=1e-9)
        assert yaw_of(poses["ladle"].orientation) == pytest.approx(YAW_RATE * t, abs=1e-9)
        assert math.isclose(sum(q * q for q in poses["ladle"].orientation), 1.0, rel_tol=1e-12)


def test_a_teleported_body_shows_at_its_new_place_from_the_next_frame_not_halfway():
    sim = SimMocap()
    frames, _ = run(sim, 0.2)
    moved = truth_at(10 * TRUTH_PERIOD_NS + TRUTH_PERIOD_NS)
    moved.bodies[1] = m.TruthBody(name="pot", pose=m.Pose(position=(2.0, 0.5, 0.75)))  # 1 m in 20 ms
    after, _ = sim.push(moved)
    assert after, "the frames between the two truths"
    pots = [next(b.pose.position for b in f.bodies if b.name == "pot") for f in after]
    assert all(p == (2.0, 0.5, 0.75) for p in pots), pots
    robots = [next(b.pose.position[0] for b in f.bodies if b.name == "stretch") for f in after]
    assert robots == sorted(robots) and robots[0] < robots[-1], "what moves at robot speed is still interpolated"


def test_contents_observation_comes_with_each_truth():
    _, contents = run(SimMocap(), 0.1)
    assert len(contents) == 6
    assert contents[-1].has == {"ladle": ["liquid"], "pot": []}
    assert contents[-1].present == {"ladle": True, "pot": True}


def test_absent_body_leaves_the_frames():
    sim = SimMocap()
    sim.push(truth_at(0))
    frames, obs = sim.push(truth_at(TRUTH_PERIOD_NS, present=False))
    assert frames and all("ladle" not in [b.name for b in f.bodies] for f in frames)
    assert obs.present["ladle"] is False


def test_truth_going_backwards_is_dropped_and_counted():
    sim = SimMocap()
    sim.push(truth_at(TRUTH_PERIOD_NS * 2))
    frames, obs = sim.push(truth_at(TRUTH_PERIOD_NS))
    assert frames == [] and obs is None
    assert sim.drops.snapshot() == {TIME_BACKWARDS: 1}


def test_noise_is_seeded_and_has_the_asked_sigma():
    a, _ = run(SimMocap(SimMocapOptions(noise_m=0.002, seed=4)), 2.0)
    b, _ = run(SimMocap(SimMocapOptions(noise_m=0.002, seed=4)), 2.0)
    c, _ = run(SimMocap(SimMocapOptions(noise_m=0.002, seed=5)), 2.0)
    pot = [[bd.pose.position for bd in f.bodies if bd.name == "pot"][0] for f in a]
    assert pot == [[bd.pose.position for bd in f.bodies if bd.name == "pot"][0] for f in b]
    assert pot != [[bd.pose.position for bd in f.bodies if bd.name == "pot"][0] for f in c]
    err = np.asarray(pot) - np.array([1.0, 0.5, 0.75])
    assert 0.0015 < err.std() < 0.0025
    assert abs(err.mean()) < 0.0005


def test_latency_delays_release_not_stamps():
    latency_ns = 50_000_000
    sim = SimMocap(SimMocapOptions(latency_ns=latency_ns))
    frames, _ = run(sim, 1.0)
    assert frames[0].stamp_ns == 0
    # a frame captured at t comes out with the first truth at or after t + latency
    expected = [k for k in range(241) if k * NS_PER_S // 240 + latency_ns <= NS_PER_S]
    assert [f.number for f in frames] == expected
    later, _ = sim.push(truth_at(NS_PER_S + 3 * TRUTH_PERIOD_NS))
    assert later[0].number == frames[-1].number + 1  # nothing lost, only late


def test_drop_rate_loses_about_that_fraction_and_leaves_gaps():
    frames, _ = run(SimMocap(SimMocapOptions(drop_rate=0.25, seed=1)), 4.0)
    kept = len(frames) / 961
    assert 0.70 < kept < 0.80
    assert any(b.number - a.number > 1 for a, b in zip(frames, frames[1:], strict=False))


def test_long_pause_restarts_the_grid_instead_of_flooding():
    sim = SimMocap()
    sim.push(truth_at(0))
    frames, _ = sim.push(truth_at(10 * NS_PER_S))
    assert len(frames) == 1 and frames[0].stamp_ns == 10 * NS_PER_S
