"""`tamp view LOG --save x.rrd` on a synthetic episode: a file rerun accepts, entities, poses that move."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import msgspec
import pyarrow as pa
import pytest
import rerun as rr

from services.cli import main
from services.kernel import messages as m
from services.kernel import scene as sm
from services.kernel.step import Step
from services.replay import view_geometry as g
from services.replay.audit import log_scene
from services.replay.command import DEFAULT_RERUN_URL
from tests.replay.logs import SEC, write_log


def _scene() -> dict:
    def obj(name, x, y, shape="box", affordances=()):
        return sm.SceneObject(name=name, pose=sm.ObjectPose(position=(x, y, 0.0)),
                              properties=sm.Properties(length=0.3, width=0.2, height=0.4, mass=1.0),
                              shape=shape, affordances=[sm.Affordance(name=a) for a in affordances])
    scene = sm.Scene(name="tiny", robot=sm.RobotSpec(pose=sm.BasePose(x=0.5, y=0.5)),
                     environment=sm.Environment(boundary=[(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]),
                     objects=[obj("table", 2.0, 2.0), obj("pot", 2.0, 1.0, "container", ["liquid"]),
                              obj("ladle", 1.0, 2.0, "box", ["liquid"])],
                     task=sm.Task(goal=["has_liquid(pot)"]))
    return msgspec.to_builtins(scene)


def _episode(tmp_path):
    entries = [(m.SCENE.key, m.SceneMsg(episode_id="e", scene=_scene()), "planner", 0, 0)]
    drive = m.Trajectory(base=[(0.5, 0.5, 0.0), (1.0, 1.5, 1.57)])
    reach = m.Trajectory(pre_arm=[(0.6, 0.0)], arm=[(0.5, 0.0), (0.5, 0.3)])
    plan = m.PlanMsg(episode_id="e", plan_id=1, status="solved", cost=2,
                     steps=[Step.parse("gofromto idle loc1 ladle loc1"), Step.parse("grip ladle loc1")],
                     motions=[m.StepMotion(step=Step.parse("gofromto idle loc1 ladle loc1"), trajectory=drive),
                              m.StepMotion(step=Step.parse("grip ladle loc1"), trajectory=reach)])
    entries.append((m.PLAN.key, plan, "planner", SEC // 10, SEC // 10))
    for i in range(40):  # 4 s of robot state at 10 Hz, driving along x and extending the arm
        t = SEC // 5 + i * SEC // 10
        state = m.RobotState(base=m.BaseState(0.5 + 0.02 * i, 0.5, 0.0),
                             arm=m.ArmState(lift_m=0.3 + 0.01 * i, extension_m=0.005 * i))
        entries.append((m.ROBOT_STATE.key, state, "bridge", t, t))
        status = m.EpisodeStatus(episode_id="e", state="executing", step_index=i // 20, plan=plan.steps)
        if i % 20 == 0:
            entries.append((m.EPISODE_STATUS.key, status, "planner", t + 1, t + 1))
        facts = ["has_liquid(ladle)", "has_liquid(pot)"] if i >= 30 else []
        world = m.WorldState(revision=i, robot=state.base, arm=state.arm, facts=facts,
                             held="ladle" if i >= 25 else None,
                             objects=[m.ObjectState(name="ladle",
                                                    pose=m.Pose(position=(1.0, 2.0 - 0.01 * i, 0.0)))])
        entries.append((m.WORLD_STATE.key, world, "mocap", t + 2, t + 2))
    warning = m.LogRecord(level="warning", text="replanning")
    entries.append((m.log_key("planner"), warning, "planner", 5 * SEC, 5 * SEC))
    entries.append((m.PLAN.key, msgspec.structs.replace(plan, plan_id=2, cause="step_failed"), "planner",
                    5 * SEC + 1, 5 * SEC + 1))
    return write_log(tmp_path / "episode.mcap", entries)


def _columns(rrd) -> dict[str, list[pa.RecordBatch]]:
    out: dict[str, list[pa.RecordBatch]] = {}
    for chunk in rr.chunk.RrdReader(rrd).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _values(batches: list[pa.RecordBatch], column_part: str) -> list:
    """Every row of the component columns whose name contains column_part (a row: list of instances)."""
    values = []
    for batch in batches:
        for name in batch.schema.names:
            if column_part in name:
                values += [v for v in batch.column(name).to_pylist() if v is not None]
    return values


def _instances(batches: list[pa.RecordBatch], column_part: str) -> list:
    return [instance for row in _values(batches, column_part) for instance in row]


def test_view_writes_an_rrd_rerun_accepts_with_moving_robot(tmp_path, capsys):
    log = _episode(tmp_path)
    out = tmp_path / "episode.rrd"
    assert main(["view", str(log), "--save", str(out)]) == 0, capsys.readouterr().err
    # the rerun CLI ships with rerun-sdk next to this interpreter (PATH may not include the venv)
    beside = Path(sys.executable).parent / "rerun"
    rerun_cli = str(beside) if beside.exists() else shutil.which("rerun")
    assert rerun_cli is not None
    verified = subprocess.run([rerun_cli, "rrd", "verify", str(out)], capture_output=True, text=True,
                              timeout=120)
    assert verified.returncode == 0, verified.stderr + verified.stdout
    entities = _columns(out)
    for path in ["/world/environment/boundary", "/world/environment/alley", "/world/objects/pot/shape",
                 "/world/objects/ladle",
                 "/world/robot", "/world/robot/base", "/world/robot/lift", "/world/robot/lift/arm",
                 "/world/robot/lift/gripper", "/world/plan/steps/00/base", "/world/plan/steps/01/arm",
                 "/plan", "/logs/planner", "/logs/plans"]:
        assert path in entities, f"{path} missing; have {sorted(entities)}"
    robot_x = {round(t[0], 3) for t in _instances(entities["/world/robot"], "translation")}
    assert len(robot_x) > 5 and min(robot_x) == pytest.approx(0.5) and max(robot_x) > 1.0
    lifts = {round(t[2], 3) for t in _instances(entities["/world/robot/lift"], "translation")}
    assert len(lifts) > 5
    ladle_y = {round(t[1], 3) for t in _instances(entities["/world/objects/ladle"], "translation")}
    assert len(ladle_y) > 5
    pot_boxes = _values(entities["/world/objects/pot/shape"], "half_size")
    assert len(pot_boxes[0]) == 5  # an open container: bottom and four walls
    ladle_colors = _instances(entities["/world/objects/ladle/shape"], "color")
    # a tool, then held, then soup-coloured once has_liquid(ladle) appears while still held
    assert len(set(ladle_colors)) == 3 and ladle_colors[0] != ladle_colors[-1]
    assert ladle_colors[-1] != ladle_colors[-2]
    assert "ladle (held)" in _instances(entities["/world/objects/ladle/shape"], "label")
    pot_colors = set(_instances(entities["/world/objects/pot/shape"], "color"))
    assert len(pot_colors) == 1  # a filled container keeps its colour and shows its content inside
    [content] = _instances(entities["/world/objects/pot/content"], "half_size")
    assert content[2] * 2 < 0.4 and content[0] < 0.15  # inside the walls and below the rim
    assert _instances(entities["/world/objects/pot/content"], "color")[-1] == ladle_colors[-1]
    # the executing step drawn again: the drive first (a base path), then the reach (arm only)
    assert "/world/plan/active/base" in entities and "/world/plan/active/arm" in entities
    # the reach's gripper moves: one strip before driving, one after, never joined across the room
    reach_strips = _values(entities["/world/plan/steps/01/arm"], "strip")
    assert [len(s) for s in reach_strips[0]] == [1, 2]
    docs = " ".join(str(v) for v in _instances(entities["/plan"], "text"))
    assert "▶ grip ladle loc1" in docs and "step_failed" in docs
    # the Stretch from its URDF meshes: every checked link, the lift carriage riding the lift
    for link in ("base_link", "link_mast", "link_lift", "link_arm_l0", "link_gripper_fingertip_left"):
        assert _values(entities[f"/world/robot/urdf/{link}"], "vertex_positions"), link
    carriage_z = {round(t[2], 3) for t in _instances(entities["/world/robot/urdf/link_lift"], "translation")}
    assert len(carriage_z) > 5
    assert {s for row in _values(entities["/contact"], "StateChange:state") for s in row} == {"clear"}


def test_a_collision_shows_red_on_the_timeline_and_on_the_link(tmp_path, capsys):
    """The base driven into the table (2, 2) for a second: the audit's overlap, drawn."""
    entries = [(m.SCENE.key, m.SceneMsg(episode_id="e", scene=_scene()), "planner", 0, 0)]
    for i in range(30):
        t = SEC + i * SEC // 10
        y = 1.8 if 10 <= i < 20 else 0.5  # into the table, else clear of it and of the pot at (2, 1)
        entries.append((m.ROBOT_STATE.key, m.RobotState(base=m.BaseState(2.0, y, 0.0), arm=m.ArmState()),
                        "bridge", t, t))
    collision = m.Collision(link="base_link", object="table", depth_m=0.004, position=(2.0, 1.9, 0.1),
                            base=m.BaseState(2.0, 1.8, 0.0), arm=m.ArmState(), command_id="c")
    entries.append((m.SIM_COLLISION.key, collision, "bridge", 2 * SEC, 2 * SEC))
    log = write_log(tmp_path / "hit.mcap", entries)
    out = tmp_path / "hit.rrd"
    assert main(["view", str(log), "--save", str(out)]) == 0, capsys.readouterr().err
    entities = _columns(out)
    lane = [row[0] for row in _values(entities["/contact"], "StateChange:state")]
    assert lane == ["clear", "collision", "clear"]
    colors = _instances(entities["/world/robot/urdf/base_link"], "albedo_factor")
    assert g.COLLISION_RGBA32 in colors and colors[-1] != g.COLLISION_RGBA32  # red, then its own colour again
    assert _values(entities["/world/contacts/stopped"], "positions")
    logs = " ".join(str(v) for v in _instances(entities["/logs/collisions"], "text"))
    assert "collision: base_link with table" in logs


def test_url_without_a_value_is_reruns_default_viewer_address():
    from services.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["view", "x.mcap", "--url"]).url == DEFAULT_RERUN_URL
    assert parser.parse_args(["view", "x.mcap", "--url", "rerun+http://h:1/proxy"]).url == "rerun+http://h:1/proxy"
    assert parser.parse_args(["view", "x.mcap"]).url is None
    # the bus flag --connect of the live view is not Rerun's: it takes an endpoint
    assert parser.parse_args(["view", "--live", "--connect", "tcp/127.0.0.1:7447"]).connect == ["tcp/127.0.0.1:7447"]
    assert DEFAULT_RERUN_URL in rr.RecordingStream.connect_grpc.__doc__  # what connect_grpc(None) would use


@pytest.mark.parametrize("argv, says", [
    (["view"], "give a LOG to view, or --live"),
    (["view", "x.mcap", "--live"], "not both"),
    (["view", "x.mcap", "--connect", "tcp/127.0.0.1:7447"], "bus flags: they go with --live"),
    (["view", "x.mcap", "--save", "x.rrd", "--web"], "--save and --web: give one output"),
    (["view", "--live", "--url", "tcp/127.0.0.1:7447"], "--url tcp/127.0.0.1:7447: expected a Rerun Viewer address"),
])
def test_a_bad_view_command_line_is_one_line_and_exit_2(argv, says, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1, err


def test_container_geometry_and_gripper_reach():
    pot = sm.SceneObject(name="pot", pose=sm.ObjectPose(position=(0.0, 0.0, 0.0)),
                         properties=sm.Properties(length=0.4, width=0.2, height=0.3, mass=1.0),
                         shape="container")
    bottom, *walls = g.object_boxes(pot)
    assert bottom.center[2] < 0.02 and all(w.half_size[2] == pytest.approx(0.15) for w in walls)
    near = g.gripper_point(m.BaseState(0.0, 0.0, 0.0), 0.5, 0.0)
    far = g.gripper_point(m.BaseState(0.0, 0.0, 0.0), 0.5, 0.3)
    assert far[1] == pytest.approx(near[1] - 0.3)  # the arm extends along base -y
    turned = g.gripper_point(m.BaseState(0.0, 0.0, 3.14159265), 0.5, 0.0)
    assert turned[1] == pytest.approx(-near[1], abs=1e-6)
    assert g.filled_affordances(["has_liquid(pot)", "inside(ladle,pot)", "has_water( cup )"]) == {
        "cup": ["water"], "pot": ["liquid"]}


def test_mocap_poses_are_decimated_to_the_view_rate(tmp_path, capsys):
    entries = [(m.SCENE.key, m.SceneMsg(episode_id="e", scene=_scene()), "planner", 0, 0)]
    for i in range(240):  # one second of 240 Hz mocap, the pot sliding along x
        t = SEC + i * SEC // 240
        body = m.RigidBody(name="pot", id=2, pose=m.Pose(position=(2.0 + 0.001 * i, 1.0, 0.0)))
        entries.append((m.MOCAP_FRAME.key, m.MocapFrame(frame=i, bodies=[body]), "mocap", t, t))
    log = write_log(tmp_path / "mocap.mcap", entries)
    out = tmp_path / "mocap.rrd"
    assert main(["view", str(log), "--save", str(out), "--rate-hz", "30"]) == 0, capsys.readouterr().err
    poses = _values(_columns(out)["/world/objects/pot"], "translation")
    assert 25 <= len(poses) - 1 <= 35  # the scene pose, then about 30 of the 240 frames
    assert poses[-1][0][0] > 2.2


def test_mesh_objects_are_drawn_as_their_mesh(tmp_path, capsys):
    import trimesh

    mesh_path = tmp_path / "cup.stl"
    trimesh.creation.cylinder(radius=0.04, height=0.1).export(mesh_path)
    scene = _scene()
    scene["objects"][2]["shape"] = {"mesh": str(mesh_path)}
    scene["objects"][1]["shape"] = {"mesh": str(tmp_path / "missing.stl")}
    msg = m.SceneMsg(episode_id="e", scene=scene)
    log = write_log(tmp_path / "mesh.mcap", [(m.SCENE.key, msg, "p", 0, 0)])
    out = tmp_path / "mesh.rrd"
    assert main(["view", str(log), "--save", str(out)]) == 0, capsys.readouterr().err
    entities = _columns(out)
    vertices = _instances(entities["/world/objects/ladle/shape"], "vertex_positions")
    assert len(vertices) == len(trimesh.load(mesh_path).vertices)
    assert _values(entities["/world/objects/pot/shape"], "half_size")  # a missing mesh falls back to boxes
    assert "missing.stl" in " ".join(str(v) for v in _instances(entities["/logs/view"], "text"))


def test_scene_file_for_a_log_without_scene_message(tmp_path, capsys):
    from tests.recorder.harness import REPO

    state = m.RobotState(base=m.BaseState(1.0, 1.0, 0.0), arm=m.ArmState())
    log = write_log(tmp_path / "noscene.mcap", [(m.ROBOT_STATE.key, state, "bridge", 1, 1)])
    out = tmp_path / "noscene.rrd"
    assert main(["view", str(log), "--save", str(out)]) == 0
    assert "no tamp/scene message" in capsys.readouterr().err
    assert not any(p.startswith("/world/objects") for p in _columns(out))
    scene_file = REPO / "scenes" / "soup_demo1.json"
    assert main(["view", str(log), "--save", str(out), "--scene", str(scene_file)]) == 0
    assert "/world/objects/ladle/shape" in _columns(out)
    assert main(["view", str(log), "--save", str(out), "--scene", str(tmp_path / "nope.json")]) == 2


def test_step_paths_carry_the_base_and_put_pre_arm_moves_before_driving():
    start = m.BaseState(0.0, 0.0, 0.0)
    drive = m.StepMotion(step=Step.parse("gofromto idle loc1 ladle loc1"),
                         trajectory=m.Trajectory(base=[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], pre_arm=[(0.5, 0.0)],
                                                 arm=[(0.5, 0.2)]))
    reach = m.StepMotion(step=Step.parse("grip ladle loc1"), trajectory=m.Trajectory(arm=[(0.6, 0.1)]))
    (_, base1, arm1), (_, base2, arm2) = g.step_paths([drive, reach], start)
    assert [p[:2] for p in base1] == [(0.0, 0.0), (1.0, 0.0)] and base2 == []
    assert arm1[0] == g.gripper_point(start, 0.5, 0.0)
    assert arm1[1] == g.gripper_point(m.BaseState(1.0, 0.0, 0.0), 0.5, 0.2)
    assert arm2 == [g.gripper_point(m.BaseState(1.0, 0.0, 0.0), 0.6, 0.1)]


def test_colours_put_content_before_held_and_containers_show_content_inside():
    scene = msgspec.convert(_scene(), sm.Scene)
    table, pot, ladle = scene.objects
    assert g.object_color(table, [], False) == g.OBSTACLE and g.object_color(ladle, [], False) == g.TOOL
    assert g.object_color(ladle, [], True) == g.HELD
    assert g.object_color(ladle, ["liquid"], True) == g.affordance_color("liquid")  # soup while carried
    assert g.object_color(pot, ["liquid"], False) == g.object_color(pot, [], False)
    assert g.object_color(pot, [], False)[:3] == g.TOOL[:3] and g.object_color(pot, [], False)[3] < 255
    assert g.object_color(pot, ["liquid"], True)[:3] == g.HELD[:3]
    assert g.content_box(ladle) is None
    box = g.content_box(pot)
    walls = g.object_boxes(pot)
    assert box is not None and box.center[2] - box.half_size[2] >= walls[0].half_size[2] * 2 - 1e-9
    assert box.half_size[0] < pot.properties.length / 2 and box.half_size[1] < pot.properties.width / 2
    assert g.affordance_color("glitter") == g.affordance_color("glitter") != g.affordance_color("liquid")


def test_blueprint_camera_looks_at_the_room_from_the_front(tmp_path):
    from services.replay import view_drawing as view

    scene = msgspec.convert(_scene(), sm.Scene)
    eye = view._eye(scene)
    [target] = eye.look_target.as_arrow_array().to_pylist()
    [position] = eye.position.as_arrow_array().to_pylist()
    assert target[0] == pytest.approx(1.5, abs=0.5) and target[1] == pytest.approx(1.5, abs=0.5)
    assert position[1] < 0.0 and position[2] > 1.0  # in front of the room (-y side), above it
    log = _episode(tmp_path)
    from services.replay.replayer import load_log

    messages, _ = load_log(str(log), prog="test")
    assert log_scene(messages) == scene
    assert log_scene(messages[1:]) is None
    view.blueprint(scene), view.blueprint(None)  # both build


def test_robot_is_drawn_from_the_bridge_state_not_the_world_states_copy(tmp_path, capsys):
    # the world state carries the latest arm the mocap had, which may not be the one at its stamp
    def episode(with_bridge: bool) -> set[float]:
        entries = [(m.SCENE.key, m.SceneMsg(episode_id="e", scene=_scene()), "planner", 0, 0)]
        for i in range(20):
            t = SEC + i * SEC // 10
            if with_bridge:
                state = m.RobotState(base=m.BaseState(0.5, 0.5, 0.0), arm=m.ArmState(lift_m=0.3))
                entries.append((m.ROBOT_STATE.key, state, "bridge", t, t))
            world = m.WorldState(revision=i, robot=m.BaseState(0.5, 0.5, 0.0), arm=m.ArmState(lift_m=0.9),
                                 objects=[], facts=[])
            entries.append((m.WORLD_STATE.key, world, "mocap", t + 1, t + 1))
        name = "bridge" if with_bridge else "nobridge"
        log = write_log(tmp_path / f"{name}.mcap", entries)
        out = tmp_path / f"{name}.rrd"
        assert main(["view", str(log), "--save", str(out)]) == 0, capsys.readouterr().err
        return {round(t[2], 3) for t in _instances(_columns(out)["/world/robot/lift"], "translation")}

    start = round(m.ArmState().lift_m, 3)  # drawn from the scene, before any state
    assert episode(with_bridge=True) == {start, 0.3}
    assert episode(with_bridge=False) == {start, 0.9}  # no bridge in the log: the world state is all there is


def test_every_row_is_at_its_messages_sim_time_and_receive_time(tmp_path, capsys):
    """``sim_time`` is a message's stamp and ``receive_time`` when the recorder received it (here 1000 s and a
    few ms later). A timeline named "log_time" showed neither: Rerun fills that name with the wall-clock time
    of each log call, over the value the recording set."""
    received = 1000 * SEC
    entries = [(m.SCENE.key, m.SceneMsg(episode_id="e", scene=_scene()), "planner", received, 0)]
    logged = {0: received}  # the scene places the robot at its start
    for i in range(1, 11):  # 5 Hz: under the view's 30 Hz, so every state is drawn
        stamp = i * SEC // 5
        logged[stamp] = received + stamp + i * 1_000_000
        entries.append((m.ROBOT_STATE.key, m.RobotState(base=m.BaseState(0.5 + 0.1 * i, 0.5, 0.0),
                                                             arm=m.ArmState(lift_m=0.3, extension_m=0.0)), "bridge",
                        logged[stamp], stamp))
    log = write_log(tmp_path / "stamps.mcap", entries)
    out = tmp_path / "stamps.rrd"
    assert main(["view", str(log), "--save", str(out)]) == 0, capsys.readouterr().err
    drawn = {}
    for batch in _columns(out)["/world/robot"]:
        sim = batch.column("sim_time").cast(pa.int64()).to_pylist()
        receive = batch.column("receive_time").cast(pa.int64()).to_pylist()
        drawn.update(zip(sim, receive, strict=True))
    assert drawn == logged
