"""The corpus generator: seeded, valid scenes with the variety the issue asks for; `tamp corpus`."""

from __future__ import annotations

import json

import pytest

from services.cli import main
from services.corpus.generator import RIM_MAX_M, corpus_scene
from services.kernel.scene_loader import derive_can_carry, load_scene, scene_from_dict

SEEDS = range(60)


@pytest.fixture(scope="module")
def scenes():
    return [corpus_scene(seed) for seed in SEEDS]


def test_the_same_seed_gives_the_same_scene_and_another_seed_another():
    assert json.dumps(corpus_scene(7)) == json.dumps(corpus_scene(7))
    assert json.dumps(corpus_scene(7)) != json.dumps(corpus_scene(8))


def test_every_scene_loads_and_has_the_variety_asked_for(scenes):
    benches, tools, transfers, carry = set(), set(), set(), set()
    for data in scenes:
        scene = scene_from_dict(data)
        objs = scene.objects
        bench = [o for o in objs if o.name.startswith("bench")]
        benches.add(len(bench))
        assert all(0.5 <= o.properties.height <= 0.9 for o in bench)
        assert 1 <= sum(o.name.startswith("cabinet") for o in objs) <= 2
        tool = [o for o in objs if o.name.startswith("tool")]
        tools.add(len(tool))
        assert len({o.properties.length for o in tool}) == len(tool), "tools of different lengths"
        assert all(len(o.affordances) in (1, 2) for o in tool)
        can = derive_can_carry(scene)
        for o in objs:
            if o.shape == "container":
                assert 0.08 - 1e-9 <= o.properties.height <= 0.3 + 1e-9
                assert o.pose.position[2] + o.properties.height <= RIM_MAX_M + 1e-9
                carry.add(can[o.name])
        transfers.add(sum(lit.startswith("has_") for lit in scene.task.goal))
    assert benches == {1, 2, 3, 4} and tools == {1, 2, 3} and transfers == {1, 2} and carry == {True, False}


def test_objects_lie_on_a_bench_near_its_front_edge_without_overlapping(scenes):
    from shapely.affinity import rotate, translate
    from shapely.geometry import box as sbox

    def footprint(o):
        p = o["properties"]
        shape = sbox(-p["length"] / 2, -p["width"] / 2, p["length"] / 2, p["width"] / 2)
        x, y, _ = o["pose"]["position"]
        return translate(rotate(shape, o["pose"]["rpy"][2], use_radians=True, origin=(0, 0)), x, y)

    for data in scenes:
        benches = [o for o in data["objects"] if o["name"].startswith("bench")]
        items = [o for o in data["objects"] if o["name"].startswith(("tool", "source", "target"))]
        for i, item in enumerate(items):
            on = [b for b in benches if abs(b["properties"]["height"] - item["pose"]["position"][2]) < 1e-9
                  and footprint(b).intersects(footprint(item))]
            assert on, f"{data['name']}: {item['name']} is on no bench"
            assert footprint(on[0]).buffer(-0.02).contains(footprint(item).centroid), (
                f"{data['name']}: {item['name']}'s middle is not on its bench: it would fall")
            assert footprint(on[0]).exterior.distance(footprint(item).centroid) < 0.3, "near the front edge"
            for other in items[i + 1:]:
                assert not footprint(item).intersects(footprint(other)), (data["name"], item["name"], other["name"])


def test_tamp_corpus_writes_count_scenes_from_seed_that_the_loader_accepts(tmp_path, capsys):
    assert main(["corpus", "--out", str(tmp_path), "--count", "3", "--seed", "5"]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["corpus_5.json", "corpus_6.json", "corpus_7.json"]
    assert json.loads((tmp_path / "corpus_6.json").read_text()) == corpus_scene(6)
    load_scene(tmp_path / "corpus_7.json")


@pytest.mark.parametrize("argv", [["--count", "0"], ["--seed", "-1"]])
def test_bad_flags_are_one_line_and_exit_2(tmp_path, capsys, argv):
    assert main(["corpus", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "tamp corpus: --" in err
