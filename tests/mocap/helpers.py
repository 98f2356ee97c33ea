"""Small builders shared by the mocap tests."""

from __future__ import annotations

from services.kernel import messages as m
from services.kernel.scene import Scene
from services.mocap.frames import Frame
from services.mocap.world_state import WorldStateEstimator

MS = 1_000_000


def body(name: str, position: tuple[float, float, float], orientation=(0.0, 0.0, 0.0, 1.0), *,
         tracked: bool = True, id: int = 0) -> m.RigidBody:
    pose = m.Pose(position=position, orientation=orientation)
    return m.RigidBody(name=name, id=id, pose=pose, tracked=tracked)


def scene_frame(scene: Scene, stamp_ns: int, number: int = 0, moved: dict | None = None,
                missing: tuple[str, ...] = (), untracked: tuple[str, ...] = ()) -> Frame:
    """A frame with every scene object at its scene position (or as ``moved`` says) plus the robot."""
    moved = moved or {}
    bodies = [body("stretch", (scene.robot.pose.x, scene.robot.pose.y, 0.0))]
    for obj in scene.objects:
        if obj.name in missing:
            continue
        bodies.append(body(obj.name, moved.get(obj.name, tuple(obj.pose.position)),
                           tracked=obj.name not in untracked))
    return Frame(stamp_ns=stamp_ns, number=number, bodies=bodies)


def robot_state(stamp_ns: int, held: str | None = None, held_loc: int | None = None) -> m.RobotState:
    msg = m.RobotState(base=m.BaseState(x=0.0, y=0.0, theta=0.0), arm=m.ArmState(), held=held,
                       held_loc=held_loc)
    msg.header = m.Header(sender="bridge", seq=0, stamp_ns=stamp_ns)
    return msg


def estimator(scene: Scene, **kw) -> WorldStateEstimator:
    """An estimator with no gripper model unless one is given (robot_at tests pass their own)."""
    kw.setdefault("gripper", None)
    return WorldStateEstimator(scene, **kw)


def run_frames(est: WorldStateEstimator, scene: Scene, start_ns: int, count: int, period_ns: int = 4 * MS,
               **frame_kw):
    """Feed ``count`` frames; returns (states, events) produced."""
    states, events = [], []
    for i in range(count):
        update = est.on_frame(scene_frame(scene, start_ns + i * period_ns, i, **frame_kw))
        if update.state is not None:
            states.append(update.state)
        events += update.events
    return states, events
