"""Poses in the Foxglove protobuf form that Rerun and Foxglove decode natively.

JSON channels stay raw blobs in ``rerun mcap convert``; foxglove.FrameTransforms
become real 3-D transforms. Mocap publishes one FrameTransforms per world frame
on :data:`services.kernel.messages.VIZ_TRANSFORMS_KEY`: world -> robot and world ->
each object.
"""

from __future__ import annotations

from collections.abc import Iterable

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet

from services.kernel import messages as m

WORLD_FRAME = "world"
TRANSFORMS_SCHEMA = "foxglove.FrameTransforms"


def frame_transforms(stamp_ns: int, poses: Iterable[tuple[str, m.Pose]],
                     parent: str = WORLD_FRAME) -> FrameTransforms:
    """A FrameTransforms message: parent -> child for every (child name, pose)."""
    msg = FrameTransforms()
    for child, pose in poses:
        tf = FrameTransform(parent_frame_id=parent, child_frame_id=child,
                            translation=Vector3(x=pose.position[0], y=pose.position[1], z=pose.position[2]),
                            rotation=Quaternion(x=pose.orientation[0], y=pose.orientation[1],
                                                z=pose.orientation[2], w=pose.orientation[3]))
        tf.timestamp.FromNanoseconds(stamp_ns)
        msg.transforms.append(tf)
    return msg


def encode_transforms(stamp_ns: int, poses: Iterable[tuple[str, m.Pose]]) -> bytes:
    """The wire form of :func:`frame_transforms`."""
    return frame_transforms(stamp_ns, poses).SerializeToString()


def decode_transforms(payload: bytes) -> FrameTransforms:
    """Parse a FrameTransforms payload (raises google.protobuf.message.DecodeError)."""
    msg = FrameTransforms()
    msg.ParseFromString(payload)
    return msg


def file_descriptor_set(descriptor: FileDescriptor = FrameTransforms.DESCRIPTOR.file) -> bytes:
    """The serialized FileDescriptorSet of a protobuf file and its dependencies (MCAP's protobuf schema)."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: FileDescriptor) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    add(descriptor)
    return fds.SerializeToString()
