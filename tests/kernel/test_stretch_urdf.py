"""The URDF model of the Stretch: forward kinematics against the planner's numbers, fingers, hulls, layering."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import fcl
import numpy as np
import pytest

from services.kernel import stretch as st
from services.kernel import stretch_urdf as su
from services.kernel.messages import BaseState

MODEL = su.stretch_model()
KERNEL = Path(su.__file__).parent


@pytest.mark.parametrize(("base", "lift", "ext"), [
    ((0.0, 0.0, 0.0), 0.0, 0.0),
    ((1.0, 2.0, math.pi / 2), 0.5, 0.2),
    ((3.2, 0.4, -2.5), 1.1, 0.52),
    ((2.0, 2.0, 0.7), 0.62, 0.35),
])
def test_grasp_center_is_where_the_planner_puts_the_gripper(base, lift, ext):
    poses = MODEL.link_poses(base, lift, ext, 0.05)
    planner = st.gripper_position(BaseState(*base), lift, ext)
    assert np.allclose(poses[su.GRASP_LINK][:3, 3], planner, atol=3e-3)


def test_fingertip_at_a_known_place_and_turning_with_the_base():
    """Closed fingers at lift 0.5: the left fingertip frame per the URDF's joint chain, measured once."""
    at_origin = MODEL.link_poses((0.0, 0.0, 0.0), 0.5, 0.0, 0.0)["link_gripper_fingertip_left"][:3, 3]
    assert at_origin == pytest.approx((0.0037, -0.3404, 0.5319), abs=5e-4)
    turned = MODEL.link_poses((1.0, 2.0, math.pi / 2), 0.5, 0.1, 0.0)["link_gripper_fingertip_left"][:3, 3]
    # a quarter turn maps base (x, y) to world (-y, x); 10 cm of extension moves it along base -y
    assert turned == pytest.approx((1.0 + 0.3404 + 0.1, 2.0 + 0.0037, 0.5319), abs=5e-4)


def _fingertip_gap_m(aperture_m: float) -> float:
    poses = MODEL.link_poses((0.0, 0.0, 0.0), 0.5, 0.0, aperture_m)
    left, right = (fcl.CollisionObject(su.fcl_convex(MODEL.hulls[name]), su.fcl_transform(poses[name]))
                   for name in ("link_gripper_fingertip_left", "link_gripper_fingertip_right"))
    return float(fcl.distance(left, right, fcl.DistanceRequest(), fcl.DistanceResult()))


@pytest.mark.parametrize("aperture_m", [0.03, 0.05, 0.1])
def test_fingers_open_to_the_commanded_aperture(aperture_m):
    assert _fingertip_gap_m(aperture_m) == pytest.approx(aperture_m, abs=1e-3)
    assert MODEL.aperture_m(MODEL.finger_angle_rad(aperture_m)) == pytest.approx(aperture_m, abs=1e-6)


def test_closed_fingertips_meet_at_the_grasp_center():
    poses = MODEL.link_poses((0.0, 0.0, 0.0), 0.5, 0.0, 0.0)
    left = MODEL.world_vertices("link_gripper_fingertip_left", poses["link_gripper_fingertip_left"])
    right = MODEL.world_vertices("link_gripper_fingertip_right", poses["link_gripper_fingertip_right"])
    centre_x = poses[su.GRASP_LINK][0, 3]
    assert left[:, 0].min() == pytest.approx(centre_x, abs=1e-3)
    assert right[:, 0].max() == pytest.approx(centre_x, abs=1e-3)


def test_the_planners_box_numbers_are_the_urdf_hull_bounds():
    """services/motion/stretch.py cites this URDF: its base footprint and gripper box are these hulls' bounds.

    The gripper box is the closed fingers'; the open fingers are stretch.FINGERS_BOX
    (tests/motion/test_arm_model.py checks every arm link against the planner's boxes).
    """
    lift = 0.4
    poses = MODEL.link_poses((0.0, 0.0, 0.0), lift, 0.0, 0.0)
    base = MODEL.world_vertices("base_link", poses["base_link"])
    assert (base[:, 0].min(), base[:, 0].max()) == pytest.approx(st.BASE_FOOTPRINT_X_M, abs=1e-3)
    assert (base[:, 1].min(), base[:, 1].max()) == pytest.approx(st.BASE_FOOTPRINT_Y_M, abs=1e-3)
    gripper = np.vstack([MODEL.world_vertices(link, poses[link])
                         for link in ("link_wrist_yaw", "link_gripper", *su.FINGER_LINKS)])
    assert -gripper[:, 1].max() == pytest.approx(st.GRIPPER_BOX_Y_M[0], abs=2e-3)
    assert -gripper[:, 1].min() == pytest.approx(st.GRIPPER_BOX_Y_M[1], abs=2e-3)
    assert gripper[:, 2].min() - lift == pytest.approx(st.GRIPPER_BOX_Z_OFFSET_M[0], abs=2e-3)
    assert gripper[:, 0].max() == pytest.approx(st.GRIPPER_BOX_X_M[1], abs=2e-3)


def test_every_checked_link_has_a_hull_loaded_once():
    assert set(MODEL.hulls) == set(su.CHECKED_LINKS)
    assert su.stretch_model() is MODEL
    for hull in MODEL.hulls.values():
        assert len(hull.vertices) >= 4 and hull.faces.shape[1] == 3


def test_the_kernel_imports_no_service_above_it():
    for path in sorted(KERNEL.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                if name.startswith("services"):
                    assert name.startswith("services.kernel"), f"{path.name} imports {name}"


def test_hulls_from_the_disk_cache_are_the_computed_ones(tmp_path, monkeypatch):
    """The cache keeps a hull exactly (the simulator's contacts must not change with it) and is used."""
    monkeypatch.setenv("TAMP_CACHE_DIR", str(tmp_path))
    computed = su.StretchUrdf(su.urdf_path())  # an empty cache: computed, then kept
    kept = sorted(p.name for p in (tmp_path / "stretch_hulls").iterdir())
    assert len(kept) == len(computed.links) and not [n for n in kept if n.endswith(".tmp")]
    monkeypatch.setattr(su.StretchUrdf, "_computed_hull", lambda self, link: pytest.fail(f"{link} computed again"))
    loaded = su.StretchUrdf(su.urdf_path())
    for link in computed.links:
        assert np.array_equal(loaded.hulls[link].vertices, computed.hulls[link].vertices)
        assert np.array_equal(loaded.hulls[link].faces, computed.hulls[link].faces)
        assert loaded.hulls[link].vertices.dtype == computed.hulls[link].vertices.dtype


def test_drawn_meshes_from_the_disk_cache_are_the_computed_ones(tmp_path, monkeypatch):
    """`tamp view` draws each link's mesh from the cache: the same vertices, triangles and normals as trimesh's
    (an independent read of the STL here), and with a cache that holds them, trimesh is not asked again."""
    import trimesh

    monkeypatch.setenv("TAMP_CACHE_DIR", str(tmp_path))
    model = su.StretchUrdf(su.urdf_path(), links=("link_lift", "link_gripper_fingertip_left"))
    computed = {link: model.display_mesh(link) for link in model.links}
    for link, mesh in computed.items():
        path, scale, origin = model._visual_file(link)
        loaded = trimesh.load(path, force="mesh")
        vertices = (np.asarray(loaded.vertices) * scale) @ origin[:3, :3].T + origin[:3, 3]
        normals = trimesh.Trimesh(vertices, loaded.faces, process=False).vertex_normals
        assert np.array_equal(mesh.vertices, vertices.astype(np.float32))
        assert np.array_equal(mesh.faces, np.asarray(loaded.faces).astype(np.uint32))
        assert np.allclose(mesh.normals, normals, atol=1e-6) and np.allclose(np.linalg.norm(mesh.normals, axis=1), 1)
    monkeypatch.setattr(su.StretchUrdf, "visual_mesh", lambda self, link: pytest.fail(f"{link} loaded again"))
    for link, mesh in computed.items():
        kept = model.display_mesh(link)
        for name in ("vertices", "faces", "normals"):
            assert np.array_equal(getattr(kept, name), getattr(mesh, name))
            assert getattr(kept, name).dtype == getattr(mesh, name).dtype


def test_an_unwritable_cache_only_costs_the_computation(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("TAMP_CACHE_DIR", str(blocker))
    model = su.StretchUrdf(su.urdf_path(), links=("link_lift",))
    assert model.hulls["link_lift"].vertices.shape[1] == 3
