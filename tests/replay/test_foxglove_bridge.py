"""`tamp foxglove`'s own parts: the scene as SceneUpdate boxes, and bad flags refused in one line."""

from __future__ import annotations

import msgspec
import pytest
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from services.cli import main
from services.kernel import scene as sm
from services.replay import view_geometry as g
from services.replay.foxglove_bridge import scene_update
from tests.replay import test_view as tv


def _decoded(update) -> SceneUpdate:
    return SceneUpdate.FromString(update.encode())


def test_every_object_is_boxes_in_its_own_frame_coloured_like_the_rerun_view():
    scene = msgspec.convert(tv._scene(), sm.Scene)
    update = _decoded(scene_update(scene, {}, None, 3_500_000_000))
    by_id = {e.id: e for e in update.entities}
    for obj in scene.objects:
        entity = by_id[f"objects/{obj.name}"]
        assert entity.frame_id == obj.name and entity.frame_locked  # moved by mocap's transforms
        assert len(entity.cubes) == len(g.object_boxes(obj))  # a container: bottom and four walls
        assert entity.texts[0].text == obj.name
    assert by_id["objects/pot"].cubes[0].size.z == pytest.approx(g.object_boxes(scene.objects[1])[0].half_size[2] * 2)
    assert by_id["robot"].frame_id == "stretch" and by_id["environment/boundary"].lines[0].points
    assert by_id["objects/ladle"].timestamp.seconds == 3 and by_id["objects/ladle"].timestamp.nanos == 500_000_000
    ladle = by_id["objects/ladle"].cubes[0].color
    assert (round(ladle.r * 255), round(ladle.g * 255), round(ladle.b * 255)) == g.TOOL[:3]
    filled = {e.id: e for e in _decoded(scene_update(scene, {"ladle": ["liquid"], "pot": ["liquid"]}, "ladle",
                                                     0)).entities}
    soup = filled["objects/ladle"].cubes[0].color
    assert (round(soup.r * 255), round(soup.g * 255), round(soup.b * 255)) == g.affordance_color("liquid")[:3]
    assert len(filled["objects/pot"].cubes) == len(by_id["objects/pot"].cubes) + 1  # its content inside


@pytest.mark.parametrize("argv, says", [
    (["foxglove", "--port", "70000"], "--port 70000: must be 0..65535"),
    (["foxglove", "--cfg", "nonsense"], "--cfg 'nonsense': expected KEY:VALUE"),
])
def test_bad_flags_are_one_line_and_exit_2(argv, says, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1, err
