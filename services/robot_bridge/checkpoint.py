"""The simulated world saved to a file, so a bridge killed and started again continues the same world.

In simulation the bridge *is* the world: without this, a restarted bridge would put the
ladle back on the table and the robot back at its start while the planner believes the
ladle is in hand. The saved state is what a real robot keeps through a crash of its
driver: where the base, the joints and every object are, what each object has and what
the gripper holds. The command that was running is not resumed (a crashed driver stops
the robot); the restarted bridge reports it as stopped instead.

Writes are atomic (a temporary file renamed over the old one), so a SIGKILL at any
moment leaves either the previous or the new checkpoint, never a torn one.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import msgspec
import numpy as np

from services.kernel.errors import InputError
from services.kernel.pose import Frame
from services.kernel.scene import Scene
from services.kernel.scene_loader import scene_to_dict
from services.robot_bridge.sim_backend import SimStretch
from services.robot_bridge.world import Grasp

CHECKPOINT_VERSION = 1


class CheckpointError(InputError):
    """A checkpoint file that cannot be used; the message names the file and the problem."""


class SavedFrame(msgspec.Struct, frozen=True):
    """A rigid transform: row-major rotation and translation."""

    R: list[float]
    t: list[float]


class SavedBody(msgspec.Struct, frozen=True):
    name: str
    frame: SavedFrame
    has: list[str]
    present: bool


class SavedGrasp(msgspec.Struct, frozen=True):
    name: str
    loc: int
    in_gripper: SavedFrame


class SimCheckpoint(msgspec.Struct, frozen=True):
    """Everything the simulated world is, at one instant of simulated time."""

    version: int
    scene_name: str
    scene_digest: str
    """Which scene the state belongs to: a checkpoint of another scene must not be resumed."""
    sim_time_ns: int
    wall_time_ns: int
    base: tuple[float, float, float]
    joints: tuple[float, float, float]
    """lift, arm extension and gripper opening (m)."""
    bodies: list[SavedBody]
    grasp: SavedGrasp | None
    grip_fails: list[str]
    running_command_id: str | None
    """The command that was executing: the restarted bridge reports it stopped."""
    fault_rng: dict
    """State of the failure modes' seeded generator, so the draws continue instead of repeating."""


def scene_digest(scene: Scene) -> str:
    """A short hash of the scene's content."""
    data = msgspec.json.encode(scene_to_dict(scene), order="sorted")
    return hashlib.sha256(data).hexdigest()[:16]


def _frame(frame: Frame) -> SavedFrame:
    return SavedFrame(R=[float(v) for v in frame.R.reshape(-1)], t=[float(v) for v in frame.t])


def _unframe(saved: SavedFrame) -> Frame:
    return Frame(np.asarray(saved.R, dtype=float).reshape(3, 3), np.asarray(saved.t, dtype=float))


def capture(sim: SimStretch, sim_time_ns: int, wall_time_ns: int) -> SimCheckpoint:
    """The simulator's state now (it must have a scene)."""
    assert sim.scene is not None and sim.world is not None
    world = sim.world
    grasp = world.grasp
    return SimCheckpoint(
        version=CHECKPOINT_VERSION, scene_name=sim.scene.name, scene_digest=scene_digest(sim.scene),
        sim_time_ns=sim_time_ns, wall_time_ns=wall_time_ns,
        base=(sim.drive.x, sim.drive.y, sim.drive.theta),
        joints=(sim.joints.lift.position_m, sim.joints.arm.position_m, sim.joints.gripper.position_m),
        bodies=[SavedBody(name=b.name, frame=_frame(b.frame), has=sorted(b.has), present=b.present)
                for b in world.bodies.values()],
        grasp=None if grasp is None else SavedGrasp(name=grasp.name, loc=grasp.loc,
                                                   in_gripper=_frame(grasp.in_gripper)),
        grip_fails=sorted(sim.grip_fails), running_command_id=sim.command_id,
        fault_rng=sim.drive.faults.rng.bit_generator.state)


def restore(sim: SimStretch, saved: SimCheckpoint) -> None:
    """Put a freshly built simulator of the same scene into the saved state, at rest."""
    assert sim.world is not None
    sim.drive.x, sim.drive.y, sim.drive.theta = saved.base
    sim.drive.halt()
    sim.joints.lift.position_m, sim.joints.arm.position_m, sim.joints.gripper.position_m = saved.joints
    sim.joints.halt()
    for body in saved.bodies:
        live = sim.world.bodies[body.name]
        live.frame = _unframe(body.frame)
        live.has = set(body.has)
        live.present = body.present
    grasp = saved.grasp
    sim.world.grasp = None if grasp is None else Grasp(name=grasp.name, loc=grasp.loc,
                                                       in_gripper=_unframe(grasp.in_gripper))
    sim.grip_fails.clear()
    sim.grip_fails.update(saved.grip_fails)
    sim.drive.faults.rng.bit_generator.state = saved.fault_rng


def save(path: Path, checkpoint: SimCheckpoint) -> None:
    """Write atomically: a kill at any moment leaves a whole checkpoint (the old or the new one)."""
    if not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(msgspec.json.encode(checkpoint))
    os.replace(tmp, path)


def load(path: Path, scene: Scene) -> SimCheckpoint | None:
    """The checkpoint in ``path`` for ``scene``; None if there is none; CheckpointError if unusable."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise CheckpointError(f"--state {path}: cannot read: {exc.strerror or exc}") from None
    try:
        saved = msgspec.json.decode(data, type=SimCheckpoint)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise CheckpointError(f"--state {path}: not a bridge checkpoint: {exc}") from None
    if saved.version != CHECKPOINT_VERSION:
        raise CheckpointError(f"--state {path}: checkpoint version {saved.version}, this bridge reads "
                              f"version {CHECKPOINT_VERSION}; delete the file to start the scene afresh")
    if saved.scene_digest != scene_digest(scene):
        raise CheckpointError(f"--state {path}: saved for scene {saved.scene_name!r} "
                              f"({saved.scene_digest}), not this scene {scene.name!r} ({scene_digest(scene)}); "
                              "delete the file to start the scene afresh")
    names = {b.name for b in saved.bodies}
    live = {o.name for o in scene.objects}
    if names != live or (saved.grasp is not None and saved.grasp.name not in live):
        raise CheckpointError(f"--state {path}: its objects {sorted(names)} are not the scene's {sorted(live)}")
    try:
        restore(SimStretch(scene), saved)  # a dry run on a scratch simulator: shapes and RNG state must fit
    except (ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(f"--state {path}: does not fit the simulator: {exc}") from None
    return saved
