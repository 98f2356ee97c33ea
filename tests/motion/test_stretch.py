"""The Stretch model agrees with the URDF it cites (forward kinematics computed here, independently)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import stretch_urdf
from scipy.spatial.transform import Rotation

from services.kernel import stretch as st
from services.kernel.messages import BaseState

URDF = Path(stretch_urdf.__file__).parent / "RE1V0" / "stretch_description_RE1V0_tool_stretch_gripper.urdf"
ARM_JOINTS = ("joint_arm_l0", "joint_arm_l1", "joint_arm_l2", "joint_arm_l3")


def _fk(link: str, q: dict[str, float]) -> np.ndarray:
    joints = {j.find("child").get("link"): j for j in ET.parse(URDF).getroot().findall("joint")}

    def chain(name: str) -> np.ndarray:
        if name == "base_link":
            return np.eye(4)
        joint = joints[name]
        origin = joint.find("origin")
        tf = np.eye(4)
        tf[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy").split()]).as_matrix()
        tf[:3, 3] = [float(v) for v in origin.get("xyz").split()]
        out = chain(joint.find("parent").get("link")) @ tf
        if joint.get("type") == "prismatic":
            move = np.eye(4)
            move[:3, 3] = np.array([float(v) for v in joint.find("axis").get("xyz").split()]) * q.get(
                joint.get("name"), 0.0
            )
            out = out @ move
        return out

    return chain(link)


def _limits() -> dict[str, tuple[float, float]]:
    out = {}
    for j in ET.parse(URDF).getroot().findall("joint"):
        lim = j.find("limit")
        if lim is not None and j.get("type") == "prismatic":
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))
    return out


@pytest.mark.parametrize(("lift", "ext"), [(0.0, 0.0), (0.5, 0.2), (1.1, 0.52)])
def test_gripper_point_matches_urdf_grasp_center(lift, ext):
    q = {"joint_lift": lift, **{j: ext / 4 for j in ARM_JOINTS}}
    expected = _fk("link_grasp_center", q)[:3, 3]
    assert np.allclose(st.gripper_in_base(lift, ext), expected, atol=2e-3)


def test_joint_limits_match_urdf():
    limits = _limits()
    assert limits["joint_lift"] == (st.LIFT_MIN_M, st.LIFT_MAX_M)
    assert sum(limits[j][1] for j in ARM_JOINTS) == pytest.approx(st.ARM_MAX_M)
    assert st.joint_limits()["extension_m"] == (st.ARM_MIN_M, st.ARM_MAX_M)


def test_gripper_position_rotates_with_the_base():
    # heading +90 deg: base -y points to world +x, so extending moves the gripper along +x
    a = st.gripper_position(BaseState(1.0, 2.0, math.pi / 2), 0.3, 0.0)
    b = st.gripper_position(BaseState(1.0, 2.0, math.pi / 2), 0.3, 0.4)
    assert np.allclose(b - a, [0.4, 0.0, 0.0], atol=1e-9)
    assert a[2] == pytest.approx(0.3 + st.GRIPPER_Z_OFFSET_M)
    assert np.allclose(
        st.world_to_base(
            BaseState(1.0, 2.0, 0.7), st.base_to_world(BaseState(1.0, 2.0, 0.7), np.array([0.1, -0.4, 0.5]))
        ),
        [0.1, -0.4, 0.5],
    )
