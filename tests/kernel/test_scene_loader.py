"""Scene loading: every kind of bad scene gives one SceneError naming the field path."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import jsonschema
import pytest

from services.kernel import stretch as st
from services.kernel.scene_loader import SceneError, derive_can_carry, load_scene, scene_from_dict
from services.kernel.scene_schema import SCHEMA_PATH, schema_text

ROOT = Path(__file__).resolve().parents[2]
SCENES = sorted((ROOT / "scenes").glob("*.json"))
DEMO1 = ROOT / "scenes" / "soup_demo1.json"


def demo1() -> dict:
    return json.loads(DEMO1.read_text())


def index_of(data: dict, name: str) -> int:
    return next(i for i, o in enumerate(data["objects"]) if o["name"] == name)


def _set(path: list, value):
    def edit(d: dict) -> None:
        target = d
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return edit


def _ladle(field_path: list, value):
    def edit(d: dict) -> None:
        target = d["objects"][index_of(d, "ladle")]
        for key in field_path[:-1]:
            target = target[key]
        target[field_path[-1]] = value

    return edit


def _dup(d: dict) -> None:
    d["objects"].append(copy.deepcopy(d["objects"][index_of(d, "bowl")]))


def _del_mass(d: dict) -> None:
    del d["objects"][index_of(d, "ladle")]["properties"]["mass"]


BAD = [
    ("missing field", _del_mass, "$.objects[4].properties", "missing required field `mass`"),
    (
        "wrong type",
        _ladle(["properties", "mass"], "heavy"),
        "$.objects[4].properties.mass",
        "Expected `float`",
    ),
    ("unknown field", _ladle(["colour"], "red"), "$.objects[4]", "unknown field `colour`"),
    ("duplicate name", _dup, "$.objects[7].name", "duplicate object name 'bowl'"),
    ("zero size", _ladle(["properties", "width"], 0.0), "$.objects[4].properties.width", "must be > 0"),
    (
        "negative size",
        _ladle(["properties", "height"], -0.1),
        "$.objects[4].properties.height",
        "must be > 0",
    ),
    (
        "negative mass",
        _ladle(["properties", "mass"], -1.0),
        "$.objects[4].properties.mass",
        "must be >= 0, got -1",
    ),
    (
        "not orthonormal",
        _ladle(["affordances", 0, "manipulation", "obj_R"], [[1, 0, 0], [0, 2, 0], [0, 0, 1]]),
        "$.objects[4].affordances[0].manipulation.obj_R",
        "not a rotation",
    ),
    (
        "reflection",
        _ladle(["affordances", 1, "manipulation", "obj_R"], [[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
        "$.objects[4].affordances[1].manipulation.obj_R",
        "determinant",
    ),
    ("goal unparsable", _set(["task", "goal", 0], "has_liquid(bowl"), "$.task.goal[0]", "expected"),
    (
        "goal unknown predicate",
        _set(["task", "goal", 0], "full(bowl)"),
        "$.task.goal[0]",
        "unknown predicate",
    ),
    ("goal arity", _set(["task", "goal", 0], "gripped(bowl, pot)"), "$.task.goal[0]", "takes 1 argument"),
    (
        "goal unknown object",
        _set(["task", "goal", 0], "has_liquid(vase)"),
        "$.task.goal[0]",
        "unknown object 'vase'",
    ),
    (
        "constraint unknown object",
        _set(["task", "constraints"], {"disable": [["ladle", "vase"]]}),
        "$.task.constraints.disable[0][1]",
        "unknown object 'vase'",
    ),
    (
        "can_carry unknown object",
        _set(["task", "constraints"], {"can_carry": {"vase": True}}),
        "$.task.constraints.can_carry.vase",
        "unknown object",
    ),
    (
        "boundary too short",
        _set(["environment", "boundary"], [[0, 0], [4, 0]]),
        "$.environment.boundary",
        "at least 3 points",
    ),
    (
        "boundary not simple",
        _set(["environment", "boundary"], [[0, 0], [4, 4], [4, 0], [0, 4]]),
        "$.environment.boundary",
        "not simple",
    ),
    ("robot model", _set(["robot", "model"], "pr2"), "$.robot.model", "Invalid enum value 'pr2'"),
    (
        "mesh missing",
        _ladle(["shape"], {"mesh": "meshes/nope.stl"}),
        "$.objects[4].shape.mesh",
        "does not exist",
    ),
    ("grip width 0", _ladle(["grip_width_m"], 0.0), "$.objects[4].grip_width_m", "must be > 0"),
    ("grip width text", _ladle(["grip_width_m"], "3 cm"), "$.objects[4].grip_width_m", "Expected `float | null`"),
    ("bad object name", _ladle(["name"], "Big Ladle"), "$.objects[4].name", "lower-case"),
    ("reserved name", _ladle(["name"], "idle"), "$.objects[4].name", "reserved"),
    ("robot outside", _set(["robot", "pose"], {"x": 9.0, "y": 0.5}), "$.robot.pose", "outside"),
    ("deadline unknown object",
     _set(["task", "constraints"], {"within": [{"literal": "has_liquid(vase)", "steps": 4}]}),
     "$.task.constraints.within[0].literal", "unknown object 'vase'"),
    ("deadline unknown predicate",
     _set(["task", "constraints"], {"within": [{"literal": "full(bowl)", "steps": 4}]}),
     "$.task.constraints.within[0].literal", "unknown predicate"),
    ("deadline steps 0",
     _set(["task", "constraints"], {"within": [{"literal": "has_liquid(bowl)", "steps": 0}]}),
     "$.task.constraints.within[0].steps", "must be >= 1"),
    ("deadline seconds 0",
     _set(["task", "constraints"], {"within": [{"literal": "has_liquid(ladle)", "steps": 3},
                                               {"literal": "has_liquid(bowl)", "seconds": 0}]}),
     "$.task.constraints.within[1].seconds", "must be > 0"),
    ("deadline unknown key",
     _set(["task", "constraints"], {"within": [{"literal": "has_liquid(bowl)", "minutes": 2}]}),
     "$.task.constraints.within[0]", "unknown field `minutes`"),
    ("deadline without a bound",
     _set(["task", "constraints"], {"within": [{"literal": "has_liquid(bowl)"}]}),
     "$.task.constraints.within[0]", "give steps"),
]


@pytest.mark.parametrize(("label", "edit", "field_path", "what"), BAD, ids=[b[0] for b in BAD])
def test_bad_scene_names_field(tmp_path: Path, label: str, edit, field_path: str, what: str) -> None:
    data = demo1()
    assert data["objects"][4]["name"] == "ladle"
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {field_path}: "), message
    assert what in message
    assert info.value.field_path == field_path


def test_json_syntax_error_gives_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{\n  "name": "x",\n  "robot": ,\n}')
    with pytest.raises(SceneError, match=r"line 3 column \d+: invalid JSON"):
        load_scene(path)


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_number_rejected(value: float) -> None:
    data = demo1()
    data["objects"][0]["pose"]["position"][1] = value
    with pytest.raises(SceneError, match=r"\$\.objects\[0\]\.pose\.position\[1\]: must be a finite number"):
        scene_from_dict(data, source="mem")


def test_huge_number_in_file_rejected(tmp_path: Path) -> None:
    path = tmp_path / "inf.json"
    path.write_text(DEMO1.read_text().replace('"mass": 0.1', '"mass": 1e999', 1))
    with pytest.raises(SceneError, match=r"\$\.objects\[4\]\.properties\.mass: number out of range"):
        load_scene(path)


def test_unreadable_mesh(tmp_path: Path) -> None:
    (tmp_path / "junk.stl").write_bytes(b"\x00\x01 not a mesh")
    data = demo1()
    data["objects"][4]["shape"] = {"mesh": "junk.stl"}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    with pytest.raises(
        SceneError, match=r"\$\.objects\[4\]\.shape\.mesh: mesh file .* (unreadable|no vertices)"
    ):
        load_scene(path)


def test_mesh_path_resolved_relative_to_scene(tmp_path: Path) -> None:
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.25, 0.03, 0.03)).export(tmp_path / "meshes" / "ladle.stl")
    data = demo1()
    data["objects"][4]["shape"] = {"mesh": "meshes/ladle.stl"}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    scene = load_scene(path)
    mesh = scene.object("ladle").shape.mesh
    assert Path(mesh).is_absolute() and Path(mesh) == (tmp_path / "meshes" / "ladle.stl").resolve()


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_shipped_scenes_load_and_match_schema(path: Path) -> None:
    load_scene(path)
    jsonschema.validate(json.loads(path.read_text()), json.loads(SCHEMA_PATH.read_text()))


def test_committed_schema_is_generated_one() -> None:
    assert SCHEMA_PATH.read_text() == schema_text(), "run: python -m services.kernel.scene_schema"


def test_schema_rejects_what_loader_rejects() -> None:
    data = demo1()
    data["objects"][0]["colour"] = "red"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(data, json.loads(SCHEMA_PATH.read_text()))


def test_can_carry_derivation_and_overrides() -> None:
    data = demo1()
    carry = derive_can_carry(scene_from_dict(data))
    # ladle light and thin; bowl too wide for the gripper; pot too heavy (and wide)
    assert carry["ladle"] and not carry["bowl"] and not carry["pot"]
    data["objects"][index_of(data, "bowl")]["can_carry"] = True
    data["objects"][index_of(data, "ladle")]["can_carry"] = False
    carry = derive_can_carry(scene_from_dict(data))
    assert carry["bowl"] and not carry["ladle"]
    data["task"]["constraints"] = {"can_carry": {"bowl": False, "pot": True}}
    carry = derive_can_carry(scene_from_dict(data))
    assert not carry["bowl"] and carry["pot"] and not carry["ladle"]


def test_can_carry_payload_limit() -> None:
    data = demo1()
    data["robot"]["max_payload_kg"] = 0.05
    assert not derive_can_carry(scene_from_dict(data))["ladle"]
    data["robot"]["max_payload_kg"] = 2.0
    carry = derive_can_carry(scene_from_dict(data))
    assert not carry["pot"], "the pot is still wider than the gripper"


def test_a_grip_width_decides_what_the_gripper_can_carry(tmp_path: Path) -> None:
    """A hook's box is wider than the gripper opens; its handle is not: grip_width_m says so."""
    data = demo1()
    ladle = data["objects"][4]
    ladle["properties"]["width"] = 0.2  # the box, tine and all
    path = tmp_path / "wide.json"
    path.write_text(json.dumps(data))
    assert derive_can_carry(load_scene(path))["ladle"] is False
    ladle["grip_width_m"] = 0.03
    path.write_text(json.dumps(data))
    scene = load_scene(path)
    assert derive_can_carry(scene)["ladle"] is True
    assert st.grip_width_m(scene.object("ladle")) == 0.03
