"""Issue 8, scene files: mutated shipped scenes and random bytes give a Scene or one SceneError line.

In process: ``scene_from_dict`` on mutated documents and ``load_scene`` on mutated or random
files must return a Scene or raise SceneError (never another exception, never a hang); a
SceneError is one line naming the file. A Scene that passes must survive its own round trip.
As a process: ``tamp plan`` on a few broken files exits 2 with exactly one line on stderr.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.kernel.scene_loader import SceneError, load_scene, scene_from_dict, scene_to_dict
from tests.fuzz.guard import no_hang
from tests.fuzz.mutate import mutated_bytes, mutated_documents
from tests.tiers import examples

REPO = Path(__file__).resolve().parents[2]
SCENE_FILES = sorted((REPO / "scenes").glob("*.json"))
SCENES = {p.name: json.loads(p.read_text()) for p in SCENE_FILES}
SETTINGS = settings(max_examples=examples(120), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
HANG_S = 10.0


def _check_outcome(load, source: str) -> None:
    """``load()`` gives a Scene or a one-line SceneError that names ``source``."""
    with no_hang(HANG_S, f"loading {source}"):
        try:
            scene = load()
        except SceneError as exc:
            text = str(exc)
            assert text and "\n" not in text, repr(text)
            assert text.startswith(source), text
            return
    # whatever passed validation must come back from its own plain-data form
    again = scene_from_dict(scene_to_dict(scene), source="roundtrip", base_dir=REPO / "scenes")
    assert scene_to_dict(again) == scene_to_dict(scene)


@st.composite
def mutated_scene(draw: st.DrawFn) -> tuple[str, object]:
    name = draw(st.sampled_from(sorted(SCENES)))
    return name, draw(mutated_documents(SCENES[name]))


@SETTINGS
@given(case=mutated_scene())
def test_mutated_scene_documents(case):
    name, doc = case
    _check_outcome(lambda: scene_from_dict(doc, source=name, base_dir=REPO / "scenes"), name)


@SETTINGS
@given(doc=st.one_of(st.none(), st.integers(), st.text(max_size=20), st.lists(st.integers(), max_size=3)))
def test_scene_documents_that_are_not_objects(doc):
    _check_outcome(lambda: scene_from_dict(doc, source="doc"), "doc")


@SETTINGS
@given(name=st.sampled_from(sorted(SCENES)), data=st.data())
def test_mutated_scene_files(tmp_path_factory, name, data):
    raw = (REPO / "scenes" / name).read_bytes()
    path = tmp_path_factory.mktemp("scene") / name
    path.write_bytes(data.draw(mutated_bytes(raw)))
    _check_outcome(lambda: load_scene(path), str(path))


@SETTINGS
@given(raw=st.binary(max_size=2048))
def test_random_bytes_as_a_scene_file(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("scene") / "random.json"
    path.write_bytes(raw)
    _check_outcome(lambda: load_scene(path), str(path))


def _broken_files(tmp_path: Path) -> list[Path]:
    """Five files that are wrong by construction: bytes, JSON syntax, a type, a missing field, a range."""
    rng = np.random.default_rng(8)
    demo = json.loads((REPO / "scenes" / "soup_demo1.json").read_text())
    text = json.dumps(demo)
    wrong_type = dict(demo, objects="all of them")
    missing = {k: v for k, v in demo.items() if k != "environment"}
    negative = json.loads(text)
    negative["objects"][0]["properties"]["mass"] = -float(rng.uniform(1, 100))
    contents = {
        "random.json": b"\x00" + rng.bytes(300),
        "truncated.json": text[: int(rng.integers(10, len(text) - 10))].encode(),
        "wrong_type.json": json.dumps(wrong_type).encode(),
        "missing_environment.json": json.dumps(missing).encode(),
        "negative_mass.json": json.dumps(negative).encode(),
    }
    paths = []
    for name, data in contents.items():
        path = tmp_path / name
        path.write_bytes(data)
        paths.append(path)
    return paths


@pytest.mark.integration
def test_tamp_plan_on_broken_files_exits_2_with_one_line(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for path in _broken_files(tmp_path):
        proc = subprocess.run([sys.executable, "-m", "services.cli", "plan", str(path)], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=60)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (path.name, proc.returncode, proc.stderr)
        assert len(lines) == 1 and path.name in lines[0] and "Traceback" not in proc.stderr, (
            path.name, proc.stderr)
        assert proc.stdout == "", (path.name, proc.stdout)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_shipped_scenes_load(name):
    """The fuzzing starts from valid documents: if these failed, the mutations would prove nothing."""
    scene = load_scene(REPO / "scenes" / name)
    assert scene.objects
