"""The simulated world survives a bridge restart: checkpoint, resume, and refusal of a wrong file."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import numpy as np
import pytest

from services.bus.clock import ManualClock
from services.kernel import messages as m
from services.kernel.scene_loader import scene_from_dict
from services.robot_bridge import checkpoint
from services.robot_bridge.events import parse_event
from services.robot_bridge.service import BridgeService
from services.robot_bridge.sim_backend import SimStretch
from tests.fakebus import FakeBus
from tests.robot_bridge.fixtures import DT_S, grip_ladle, kitchen, kitchen_dict


def truth_of(sim: SimStretch) -> list[tuple[str, tuple, list[str], bool]]:
    return [(b.name, tuple(np.round(b.frame.t, 9)), sorted(b.has), b.present) for b in sim.world.bodies.values()]


def test_a_restored_simulator_is_the_world_that_was_saved(tmp_path: Path) -> None:
    sim = SimStretch(kitchen(position_error_m=0.02, seed=7))
    assert grip_ladle(sim)[0].status == "succeeded"
    sim.apply_event(parse_event("0:spill:pot"))
    sim.apply_event(parse_event("0:grip_fail:cup"))
    path = tmp_path / "state.json"
    checkpoint.save(path, checkpoint.capture(sim, 12_340_000_000, 99))

    fresh = SimStretch(kitchen(position_error_m=0.02, seed=7))
    assert fresh.state().held is None, "a new simulator starts the scene afresh"
    saved = checkpoint.load(path, fresh.scene)
    assert saved is not None and saved.sim_time_ns == 12_340_000_000
    checkpoint.restore(fresh, saved)
    assert fresh.state() == sim.state()
    assert truth_of(fresh) == truth_of(sim)
    assert fresh.grip_fails == {"cup"}
    # the held ladle moves with the restored gripper, and the fault draws continue, not repeat
    assert np.allclose(fresh.gripper_frame().compose(fresh.world.grasp.in_gripper).t,
                       fresh.world.bodies["ladle"].frame.t)
    assert fresh.drive.faults.position_offset().tolist() == sim.drive.faults.position_offset().tolist()


def test_no_file_means_start_afresh_and_a_wrong_file_is_one_clear_error(tmp_path: Path) -> None:
    scene = kitchen()
    path = tmp_path / "state.json"
    assert checkpoint.load(path, scene) is None
    checkpoint.save(path, checkpoint.capture(SimStretch(scene), 0, 0))
    other = kitchen_dict()
    other["objects"][1]["pose"]["position"] = [1.2, 3.1, 0.6]
    with pytest.raises(checkpoint.CheckpointError, match="saved for scene 'kitchen'.*delete the file"):
        checkpoint.load(path, scene_from_dict(other, source="other"))
    path.write_text("{not json")
    with pytest.raises(checkpoint.CheckpointError, match=r"state\.json: not a bridge checkpoint"):
        checkpoint.load(path, scene)
    good = msgspec.to_builtins(checkpoint.capture(SimStretch(scene), 0, 0))
    good["joints"] = [0.2, 0.0]
    path.write_text(json.dumps(good))
    with pytest.raises(checkpoint.CheckpointError, match="not a bridge checkpoint"):
        checkpoint.load(path, scene)


def make_service(path: Path, events: tuple[str, ...] = ()) -> tuple[BridgeService, FakeBus]:
    clock = ManualClock()
    bus = FakeBus("bridge", clock=clock)
    return BridgeService(bus, SimStretch(kitchen()), clock=clock, events=[parse_event(e) for e in events],
                         checkpoint_path=path), bus


def test_a_restarted_bridge_continues_the_world_time_and_reports_the_interrupted_command(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("services.robot_bridge.service.CHECKPOINT_PERIOD_S", 0.0)  # save every tick
    path = tmp_path / "bridge.state.json"
    first, bus = make_service(path, ("0.1:move:cup:2.5,2.5,0", "30:remove:bowl"))
    grip = m.RobotCommand(command_id="g", kind="trajectory", trajectory=m.Trajectory(base=[(2.0, 1.0, 0.0)]))
    grip.header = m.Header(sender="planner", seq=0, stamp_ns=0)
    first.on_command(grip)
    for _ in range(40):
        first.tick(DT_S)
    assert first.backend.busy, "the drive is still going when the bridge dies"
    saved = checkpoint.load(path, first.backend.scene)
    assert saved is not None and saved.running_command_id == "g"
    died_at_x = first.backend.drive.x

    second, bus2 = make_service(path, ("0.1:move:cup:2.5,2.5,0", "30:remove:bowl"))
    second.resume(saved)
    assert not second.backend.busy, "nothing executes the old command any more"
    assert died_at_x > 1.05 and second.backend.drive.x == died_at_x, "the base is where the first bridge left it"
    assert second.backend.world.bodies["cup"].frame.t.tolist() == [2.5, 2.5, 0.0]
    assert [(f.command_id, f.status) for f in bus2.of(m.ROBOT_FEEDBACK)] == [("g", "stopped")]
    assert "bridge restarted" in bus2.of(m.ROBOT_FEEDBACK)[0].reason
    assert second.clock.ns >= saved.sim_time_ns, "the time base does not go backwards"
    second.tick(DT_S)
    assert bus2.of(m.ROBOT_STATE)[-1].last_feedback.status == "stopped", "repeated in case the feedback is lost"
    assert [e.at_ns for e in second.events] == [30_000_000_000], "the event that happened is not replayed"
