"""Issue 8, the service cores behind the bus: built-by-hypothesis requests and commands never crash them.

``plan_motion`` (the motion service's whole logic) must answer every MotionRequest with a
MotionReply the bus can carry; ``check_command`` (the bridge's safety gate) must return a
reason or None, and a command it lets through must be within the robot's limits (checked here
independently) and run on the simulated robot without an exception.
"""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.kernel import messages as m
from services.kernel import stretch as sm
from services.kernel.errors import StepError
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.motion.motion_planner import plan_motion
from services.robot_bridge.safety import SPEED_LIMITS, check_command
from services.robot_bridge.sim_backend import SimStretch
from tests.fuzz.guard import no_hang
from tests.motion.worlds import after, initial_world
from tests.tiers import examples

REPO = Path(__file__).resolve().parents[2]
SCENE = load_scene(REPO / "scenes" / "soup_demo1.json")
WORLD = initial_world(SCENE)
NAMES = sorted(o.name for o in SCENE.objects)
SETTINGS = settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])

any_float = st.floats(allow_nan=True, allow_infinity=True)

PLAN = ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 pot loc1",
        "do_liquid ladle loc1 pot loc1", "move ladle loc1 bowl loc1", "cease_liquid ladle loc1 bowl loc1",
        "ungrip ladle"]
"""Demo 1's plan: the steps the motion planner really gets."""

names = st.sampled_from([*NAMES, "idle", "ghost"])
locs = st.sampled_from(["loc1", "loc2", "loc3", "loc0", "loc-1", "loc", "loc99", "loc\u00b2", "loc\u0661"])
tokens = st.one_of(names, locs, st.text(max_size=6))
step_texts = st.one_of(
    st.sampled_from(PLAN),
    st.builds(lambda a, b, c, d: f"gofromto {a} {b} {c} {d}", names, locs, names, locs),
    st.builds(lambda a, b, c, d: f"move {a} {b} {c} {d}", names, locs, names, locs),
    st.builds(lambda k, a, b, c, d: f"{k} {a} {b} {c} {d}",
              st.sampled_from(["do_liquid", "cease_liquid", "do_x"]), names, locs, names, locs),
    st.builds(lambda k, a, b: f"{k} {a} {b}", st.sampled_from(["grip", "ungrip"]), names, locs),
    st.builds(lambda k, args: " ".join([k, *args]), st.sampled_from(["gofromto", "move", "grip", "fly", ""]),
              st.lists(tokens, max_size=6)),
    st.text(max_size=30),
)


def _parsed(text: str) -> Step | None:
    """The step a text names, or None where decoding a request would drop it as malformed."""
    try:
        return Step.parse(text)
    except StepError:
        return None


steps = step_texts.map(_parsed).filter(lambda step: step is not None)
"""Steps that decode: the motion planner only ever gets these (the bus drops the rest, counted)."""


def _numbers(low: float, high: float, wild: bool) -> st.SearchStrategy[float]:
    plausible = st.floats(low, high, allow_nan=False)
    return st.one_of(plausible, plausible, plausible, any_float) if wild else plausible


@st.composite
def worlds(draw: st.DrawFn, wild: bool | None = None) -> m.MotionWorld:
    """Demo 1's world, moved about: plausibly (planning runs) or wildly (NaN, inf, huge, ghosts)."""
    wild = draw(st.booleans()) if wild is None else wild
    objects = list(WORLD.objects)
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(objects) - 1))
        x, y, z = objects[i].pose.position
        shift = _numbers(-0.3, 0.3, wild)
        position = (x + draw(shift), y + draw(shift), z + draw(shift))
        orientation = objects[i].pose.orientation
        if wild and draw(st.booleans()):
            orientation = tuple(draw(_numbers(-1.0, 1.0, wild)) for _ in range(4))
        name = draw(st.sampled_from([objects[i].name, "ghost"])) if wild else objects[i].name
        objects[i] = m.ObjectState(name=name, pose=m.Pose(position=position, orientation=orientation),
                                   tracked=draw(st.booleans()))
    if wild and draw(st.booleans()):
        objects = objects[: draw(st.integers(0, len(objects)))]
    return msgspec.structs.replace(
        WORLD,
        robot=m.BaseState(draw(_numbers(0.0, 4.0, wild)), draw(_numbers(0.0, 4.0, wild)),
                          draw(_numbers(-7.0, 7.0, wild))),
        arm=m.ArmState(lift_m=draw(_numbers(0.0, 1.1, wild)), extension_m=draw(_numbers(0.0, 0.52, wild)),
                       gripper_m=draw(_numbers(0.0, 0.1, wild))),
        objects=objects,
        held=draw(st.one_of(st.none(), st.none(), st.sampled_from([*NAMES, "ghost"]))),
        held_loc=draw(st.one_of(st.none(), st.integers(-2, 5))),
    )


requests = st.builds(lambda step, world, seed, mode: m.MotionRequest(request_id="fuzz", step=step, mode=mode,
                                                                     seed=seed, world=world),
                     steps, st.one_of(st.just(WORLD), worlds()),
                     st.one_of(st.integers(0, 100), st.integers(0, 100), st.integers(-(2**40), 2**64)),
                     st.sampled_from(["simulate", "execute"]))


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def _demo_worlds() -> list[m.MotionWorld]:
    """The world before each step of demo 1's plan (each step planned and applied in turn)."""
    out = [WORLD]
    for step in PLAN[:-1]:
        request = m.MotionRequest(request_id="demo", step=Step.parse(step), mode="simulate", seed=0,
                                  world=out[-1])
        reply = plan_motion(request)
        assert reply.feasible, (step, reply.reason)
        out.append(after(out[-1], reply))
    return out


DEMO_WORLDS = _demo_worlds()


@st.composite
def demo_requests(draw: st.DrawFn) -> m.MotionRequest:
    """A step of demo 1's plan in its world with the robot and objects nudged a few centimetres."""
    index = draw(st.integers(0, len(PLAN) - 1))
    world = DEMO_WORLDS[index]
    nudge = st.floats(-0.05, 0.05, allow_nan=False)
    objects = [m.ObjectState(name=o.name, pose=m.Pose(
        position=tuple(v + draw(nudge) for v in o.pose.position), orientation=o.pose.orientation))
        if draw(st.booleans()) else o for o in world.objects]
    robot = m.BaseState(world.robot.x + draw(nudge), world.robot.y + draw(nudge),
                        world.robot.theta + draw(nudge))
    world = msgspec.structs.replace(world, objects=objects, robot=robot)
    return m.MotionRequest(request_id="fuzz", step=Step.parse(PLAN[index]), mode="simulate",
                           seed=draw(st.integers(0, 50)), world=world)


@settings(SETTINGS, max_examples=examples(30))  # real planning: ~0.1 s a request
@given(request=demo_requests())
def test_plan_motion_on_demo_steps_in_moved_worlds(request):
    test_plan_motion_answers_every_request.hypothesis.inner_test(request)


@SETTINGS
@given(request=requests)
def test_plan_motion_answers_every_request(request):
    with no_hang(30.0, f"plan_motion({request.step!r})"):
        reply = plan_motion(request)
    assert isinstance(reply, m.MotionReply)
    assert reply.request_id == request.request_id and reply.step == request.step
    if reply.feasible:
        traj = reply.trajectory
        for point in [*traj.base, *traj.arm, *traj.pre_arm]:
            assert _finite(point), (request.step, traj)
    else:
        assert reply.reason and reply.stage, reply
    # what the planner computed must survive the wire (NaN would become null, refused by the planner's bus);
    # the echoed request is left out: a non-finite one never comes over JSON in the first place
    answer = msgspec.structs.replace(reply, request=None, header=m.Header(sender="motion", seq=0, stamp_ns=0))
    wire = m.encode(answer)
    assert m.encode(m.decode(wire, m.MotionReply)) == wire


waypoint_value = st.one_of(st.floats(-1.0, 6.0, allow_nan=False), any_float)
trajectories = st.builds(
    m.Trajectory,
    base=st.lists(st.tuples(waypoint_value, waypoint_value, waypoint_value), max_size=3),
    arm=st.lists(st.tuples(waypoint_value, waypoint_value), max_size=3),
    gripper_m=st.one_of(st.none(), waypoint_value),
    pre_arm=st.lists(st.tuples(waypoint_value, waypoint_value), max_size=2),
    gripper_first=st.booleans(),
)
commands = st.builds(
    m.RobotCommand,
    command_id=st.one_of(st.just("c1"), st.text(max_size=4)),
    kind=st.sampled_from(["trajectory", "grip", "ungrip", "stop"]),
    step=st.one_of(st.none(), st.sampled_from(PLAN).map(Step.parse)),
    trajectory=trajectories,
    object=st.one_of(st.just(""), st.sampled_from([*NAMES, "ghost"])),
    grasp_loc=st.one_of(st.none(), st.integers(-3, 5)),
    effect=st.one_of(st.just({}),
                     st.dictionaries(st.sampled_from(["kind", "affordance", "receiver", "sender"]),
                                     st.sampled_from(["do", "cease", "liquid", *NAMES, ""]))),
    speeds=st.dictionaries(st.sampled_from([*SPEED_LIMITS, "warp"]), any_float, max_size=2),
)


plausible_commands = st.builds(
    m.RobotCommand,
    command_id=st.just("c1"),
    kind=st.sampled_from(["trajectory", "grip", "ungrip"]),
    trajectory=st.builds(
        m.Trajectory,
        base=st.lists(st.tuples(st.floats(0.4, 3.6), st.floats(0.4, 3.6), st.floats(-7.0, 7.0)), max_size=3),
        arm=st.lists(st.tuples(st.floats(sm.LIFT_MIN_M, sm.LIFT_MAX_M), st.floats(sm.ARM_MIN_M, sm.ARM_MAX_M)),
                     max_size=3),
        gripper_m=st.one_of(st.none(), st.floats(sm.GRIPPER_MIN_M, sm.GRIPPER_MAX_M)),
        gripper_first=st.booleans()),
    object=st.sampled_from(["", "ladle", "bowl", "pot"]),
    speeds=st.dictionaries(st.sampled_from(sorted(SPEED_LIMITS)), st.floats(0.01, 0.05), max_size=2),
)
"""Commands the safety check should mostly let through, so the robot really runs them."""


def _within_limits(cmd: m.RobotCommand) -> bool:
    """An independent statement of the joint and speed limits a passed command must respect."""
    lift = (sm.LIFT_MIN_M - 1e-9, sm.LIFT_MAX_M + 1e-9)
    arm = (sm.ARM_MIN_M - 1e-9, sm.ARM_MAX_M + 1e-9)
    for z, d in [*cmd.trajectory.arm, *cmd.trajectory.pre_arm]:
        if not (lift[0] <= z <= lift[1] and arm[0] <= d <= arm[1]):
            return False
    for wp in cmd.trajectory.base:
        if not _finite(wp):
            return False
    g = cmd.trajectory.gripper_m
    if g is not None and not (sm.GRIPPER_MIN_M - 1e-9 <= g <= sm.GRIPPER_MAX_M + 1e-9):
        return False
    return all(name in SPEED_LIMITS and 0.0 < v <= SPEED_LIMITS[name] + 1e-9
               for name, v in cmd.speeds.items())


@settings(max_examples=examples(200), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cmd=st.one_of(plausible_commands, commands),
       stamp_ns=st.one_of(st.integers(9 * 10**9, 10**10), st.integers(0, 10**10)))
def test_check_command_refuses_or_passes_and_the_robot_runs_what_passes(cmd, stamp_ns):
    cmd.header = m.Header(sender="fuzzer", seq=0, stamp_ns=stamp_ns)
    backend = SimStretch(SCENE)
    context = backend.context(now_ns=10**10)
    with no_hang(10.0, "check_command"):
        reason = check_command(cmd, context)
    assert reason is None or (isinstance(reason, str) and reason), reason
    if reason is not None or cmd.kind == "stop":
        return
    assert _within_limits(cmd), cmd
    assert 10**10 - stamp_ns <= 5_000_000_000  # not stale
    with no_hang(10.0, "running the command"):
        backend.execute(cmd)
        for _ in range(200):
            backend.step(0.05)
            if not backend.busy:
                break
        backend.outcomes()


def test_regressions_found_by_fuzzing_are_refusals():
    """A superscript digit passed str.isdigit() and then int() raised (now the step does not decode);
    numpy raised on a negative seed."""
    for text in ("grip ladle loc\u00b2", "gofromto idle loc1 ladle loc\u00b2"):
        with pytest.raises(StepError, match="not a location"):
            Step.parse(text)
        payload = m.encode(m.MotionRequest(request_id="r", step=Step.parse("grip ladle loc1"), mode="simulate",
                                           seed=0, world=WORLD)).replace(b"grip ladle loc1", text.encode())
        with pytest.raises(msgspec.ValidationError, match=r"\$\.step"):
            m.decode(payload, m.MotionRequest)
    request = m.MotionRequest(request_id="r", step=Step.parse("gofromto idle loc1 ladle loc1"), mode="simulate",
                              seed=-1, world=WORLD)
    reply = plan_motion(request)
    assert not reply.feasible and reply.stage == "bad_step" and reply.reason, reply


@given(text=st.text(max_size=40))
def test_a_step_text_parses_to_its_own_words_or_is_refused_in_one_line(text):
    try:
        step = Step.parse(text)
    except StepError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    assert str(step) == " ".join(text.split()) and Step.parse(str(step)) == step
