"""The bridge service's logic under a FakeBus: feedback, state at every tick, watchdog, events."""

from __future__ import annotations

import threading

import msgspec

from services.bus.clock import ManualClock
from services.kernel import messages as m
from services.kernel.scene import Scene
from services.robot_bridge.events import parse_event
from services.robot_bridge.service import BridgeService
from services.robot_bridge.sim_backend import SimStretch
from tests.fakebus import FakeBus
from tests.robot_bridge.fixtures import DT_S, kitchen, kitchen_dict
from tests.robot_bridge.stretch_firmware import Hardware
from tests.robot_bridge.stretch_rig import StretchRig


def make_service(events=()) -> tuple[BridgeService, FakeBus]:
    clock = ManualClock()
    bus = FakeBus("bridge", clock=clock)
    service = BridgeService(bus, SimStretch(kitchen()), clock=clock, events=[parse_event(e) for e in events])
    return service, bus


def send(service: BridgeService, bus: FakeBus, sender: str = "planner", **fields) -> None:
    cmd = m.RobotCommand(command_id=fields.pop("command_id", "c1"), kind=fields.pop("kind", "trajectory"),
                         **fields)
    cmd.header = m.Header(sender=sender, seq=0, stamp_ns=bus.clock.now_ns())
    service.on_command(cmd)


def feedback(bus: FakeBus) -> list[tuple[str, str]]:
    return [(f.command_id, f.status) for f in bus.of(m.ROBOT_FEEDBACK)]


def tick_until_idle(service: BridgeService, max_ticks: int = 5000) -> int:
    for n in range(max_ticks):
        service.tick(DT_S)
        if not service.backend.busy:
            return n + 1
    raise AssertionError("still busy")


def test_command_is_accepted_then_succeeds_and_state_is_published_every_tick():
    service, bus = make_service()
    send(service, bus, trajectory=m.Trajectory(arm=[(0.5, 0.2)]))
    assert feedback(bus) == [("c1", "accepted")]
    ticks = tick_until_idle(service)
    assert feedback(bus) == [("c1", "accepted"), ("c1", "succeeded")]
    states = bus.of(m.ROBOT_STATE)
    clocks = bus.of(m.SIM_CLOCK)
    truths = bus.of(m.SIM_TRUTH)
    assert len(states) == len(clocks) == len(truths) == ticks
    # stamped with simulated time, one tick apart
    stamps = [s.header.stamp_ns for s in states]
    assert stamps == [c.sim_time_ns for c in clocks]
    assert all(b - a == round(DT_S * 1e9) for a, b in zip(stamps, stamps[1:], strict=False))
    assert states[0].moving and states[0].command_id == "c1"
    assert states[-1].arm.lift_m == 0.5 and states[-1].arm.extension_m == 0.2
    assert {b.name for b in truths[-1].bodies} == {"table", "ladle", "pot", "bowl", "cup"}


def test_refused_command_gets_the_reason_and_nothing_moves():
    service, bus = make_service()
    send(service, bus, trajectory=m.Trajectory(arm=[(2.0, 0.0)]))
    [fb] = bus.of(m.ROBOT_FEEDBACK)
    assert fb.status == "refused" and "trajectory.arm[0].z" in fb.reason
    before = service.backend.state()
    for _ in range(10):
        service.tick(DT_S)
    assert service.backend.state() == before
    assert any("refused" in text for _, text in bus.logs)


def test_second_command_while_busy_is_refused_but_stop_is_not():
    service, bus = make_service()
    send(service, bus, trajectory=m.Trajectory(base=[(3.0, 2.0, 0.0)]))
    service.tick(DT_S)
    send(service, bus, command_id="c2", trajectory=m.Trajectory(arm=[(0.5, 0.0)]))
    send(service, bus, command_id="s", kind="stop")
    assert feedback(bus) == [("c1", "accepted"), ("c2", "refused"), ("s", "accepted"), ("c1", "stopped"),
                             ("s", "succeeded")]
    assert not service.backend.busy


def test_watchdog_stops_the_robot_when_its_commander_dies():
    service, bus = make_service()
    send(service, bus, sender="planner", trajectory=m.Trajectory(base=[(3.0, 3.0, 0.0)]))
    for _ in range(20):
        service.tick(DT_S)
    service.on_service_lost("mocap")  # someone else: keep going
    assert service.backend.busy
    service.on_service_lost("planner")
    assert not service.backend.busy
    stopped = [f for f in bus.of(m.ROBOT_FEEDBACK) if f.status == "stopped"]
    assert len(stopped) == 1
    assert "watchdog" in stopped[0].reason and "tamp/health/planner" in stopped[0].reason
    pose = service.backend.state().base
    service.tick(DT_S)
    assert service.backend.state().base == pose and not bus.of(m.ROBOT_STATE)[-1].moving


def test_events_are_applied_at_their_sim_time_and_logged():
    service, bus = make_service(events=["0.1:remove:ladle", "0.04:spill:pot"])
    service.tick(DT_S)
    assert not bus.logs
    service.tick(DT_S)  # t = 0.04 s
    assert [text for _, text in bus.logs] == ["event at 0.04 s: spill pot (lost liquid)"]
    for _ in range(3):
        service.tick(DT_S)  # t = 0.1 s
    assert bus.logs[-1][1] == "event at 0.10 s: remove ladle"
    truth = {b.name: b for b in bus.of(m.SIM_TRUTH)[-1].bodies}
    assert truth["ladle"].present is False and truth["pot"].has == []
    send(service, bus, command_id="g", kind="grip", object="ladle")
    [fb] = [f for f in bus.of(m.ROBOT_FEEDBACK) if f.command_id == "g"]
    assert fb.status == "refused" and "no longer present" in fb.reason


def test_without_a_scene_file_the_simulator_takes_the_published_scene():
    clock = ManualClock()
    bus = FakeBus("bridge", clock=clock)
    service = BridgeService(bus, SimStretch(None), clock=clock)
    send(service, bus, command_id="early", kind="grip", object="ladle")
    assert bus.of(m.ROBOT_FEEDBACK)[-1].status == "refused"  # nothing to grip yet
    service.on_scene(m.SceneMsg(episode_id="e1", scene=msgspec.convert(kitchen_dict(), Scene)))
    assert service.backend.state().base == m.BaseState(x=1.0, y=1.0, theta=0.0)
    bad = kitchen_dict()
    bad["objects"][0]["properties"]["length"] = -1.0  # typed, but no scene file could hold it
    bad["name"] = "other"
    service.on_scene(m.SceneMsg(episode_id="e2", scene=msgspec.convert(bad, Scene)))
    assert service.backend.scene.name == "kitchen"
    assert bus.logs[-1][0] == "error" and "$.objects[0].properties.length" in bus.logs[-1][1]
    service.tick(DT_S)
    assert {b.name for b in bus.of(m.SIM_TRUTH)[-1].bodies} == {"table", "ladle", "pot", "bowl", "cup"}


def test_real_backend_runs_under_the_same_service_on_the_host_clock():
    rig = StretchRig()
    try:
        bus = FakeBus("bridge", clock=ManualClock(1_700_000_000_000_000_000))
        width = kitchen().object("ladle").properties.width
        gripper = rig.robot.end_of_arm.get_joint("stretch_gripper")
        pct = gripper.gripper_conversion.aperture_to_robotis(width)
        rig.hardware.gripper.blocked_at_ticks = gripper.world_rad_to_ticks(gripper.pct_to_world_rad(pct))
        service = BridgeService(bus, rig.backend, clock=None, speed=0.0)
        send(service, bus, command_id="g", kind="grip", object="ladle")
        assert feedback(bus) == [("g", "accepted")]
        for _ in range(500):
            service.tick(DT_S)
            rig.hardware.advance(DT_S)
            if not rig.backend.busy:
                break
        assert feedback(bus)[-1] == ("g", "succeeded")
        [clock] = bus.of(m.SIM_CLOCK)[-1:]
        assert clock.sim_time_ns == bus.clock.now_ns() and clock.speed == 1.0
        assert not bus.of(m.SIM_TRUTH)  # the real world has no ground truth to publish
    finally:
        rig.close()


def test_a_robot_that_is_not_ready_refuses_every_command_with_the_reason_until_it_is():
    rig = StretchRig(Hardware(runstop=True))
    try:
        bus = FakeBus("bridge", clock=ManualClock(1_700_000_000_000_000_000))
        service = BridgeService(bus, rig.backend, clock=None, speed=0.0)
        service.tick(DT_S)
        assert bus.logs[-1] == ("warning", "robot not ready, refusing commands: runstop: the runstop is active: "
                                           "press the runstop button to release it")
        cmd = m.RobotCommand(command_id="c1", kind="trajectory", trajectory=m.Trajectory(arm=[(0.5, 0.0)]))
        cmd.header = m.Header(sender="planner", seq=0, stamp_ns=bus.clock.now_ns())
        service.on_command(cmd)
        [refused] = bus.of(m.ROBOT_FEEDBACK)
        assert (refused.status, refused.reason) == (
            "refused", "robot not ready: runstop: the runstop is active: press the runstop button to release it")
        assert rig.hardware.board("lift").target_rad is None
        rig.hardware.runstop = False  # released: the idle re-check sees it
        for _ in range(60):
            service.tick(DT_S)
            rig.hardware.advance(DT_S)
        assert ("info", "robot ready, accepting commands") in bus.logs
        cmd.command_id = "c2"
        cmd.header = m.Header(sender="planner", seq=1, stamp_ns=bus.clock.now_ns())
        service.on_command(cmd)
        assert (bus.of(m.ROBOT_FEEDBACK)[-1].command_id, bus.of(m.ROBOT_FEEDBACK)[-1].status) == ("c2", "accepted")
    finally:
        rig.close()


def test_a_tick_goes_out_as_one_burst_clock_state_truth_under_the_lock():
    """services.bus.session.Bus.batch: one wake-up downstream per tick; sent before the lock is let go, so a
    command's feedback (published under the same lock) cannot overtake the tick's."""
    service, bus = make_service()
    send(service, bus, trajectory=m.Trajectory(arm=[(0.5, 0.2)]))
    free: list[bool] = []

    def try_lock(_msg: m.SimClock) -> None:
        def probe() -> None:
            got = service._lock.acquire(blocking=False)
            free.append(got)
            if got:
                service._lock.release()

        thread = threading.Thread(target=probe)
        thread.start()
        thread.join(10)

    bus.subscribe(m.SIM_CLOCK, try_lock)
    before = len(bus.bursts)
    service.tick(DT_S)
    [burst] = bus.bursts[before:]
    assert burst[:3] == [m.SIM_CLOCK.key, m.ROBOT_STATE.key, m.SIM_TRUTH.key], burst
    assert free == [False], "the lock is held while the tick's burst is sent"
