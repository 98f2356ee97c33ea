"""Results do not depend on object names or their order in the file.

Each scene is planned as shipped and again with every object renamed (names whose sorted order
is unrelated to the old one) and the objects listed in a shuffled order; the goal and the
constraints are renamed alike. The two must agree on feasibility and on the plan's cost. Which of
several plans of equal cost Fast Downward returns may differ (it breaks ties in its own order of the
grounded actions, e.g. corpus seed 1018 grasps tool1 at loc2 instead of loc1); that is not asserted.
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path
from typing import Any

import pytest

from services.corpus.generator import corpus_scene
from services.kernel.scene_loader import scene_from_dict
from services.motion.motion_planner import plan_motion
from services.planner.feasibility import motion_check, plan_feasible
from tests.tiers import spread

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / "scenes").glob("*.json"))
CORPUS_SEEDS = list(range(1000, 1020))
CHECK = motion_check(plan_motion)


def renamed(data: dict[str, Any], seed: int) -> tuple[dict[str, Any], dict[str, str]]:
    """The scene with objects renamed and reordered (seeded), and the old -> new name map."""
    rng = random.Random(seed)
    objects = [dict(o) for o in data["objects"]]
    numbers = rng.sample(range(10, 99), len(objects))
    names = {o["name"]: f"z{n}_{o['name'][::-1]}" for o, n in zip(objects, numbers, strict=True)}
    for o in objects:
        o["name"] = names[o["name"]]
    rng.shuffle(objects)
    out = json.loads(json.dumps(data))
    out["objects"] = objects
    pattern = re.compile(r"\b(" + "|".join(map(re.escape, sorted(names, key=len, reverse=True))) + r")\b")
    task = out["task"]
    task["goal"] = [pattern.sub(lambda mt: names[mt.group(1)], lit) for lit in task["goal"]]
    constraints = task.get("constraints") or {}
    if "disable" in constraints:
        constraints["disable"] = [[names.get(a, a), names.get(b, b)] for a, b in constraints["disable"]]
    if "can_carry" in constraints:
        constraints["can_carry"] = {names.get(k, k): v for k, v in constraints["can_carry"].items()}
    for deadline in constraints.get("within", []):
        deadline["literal"] = pattern.sub(lambda mt: names[mt.group(1)], deadline["literal"])
    return out, names


def _plan(data: dict[str, Any]):
    return plan_feasible(scene_from_dict(data, base_dir=ROOT / "scenes"), CHECK)


def _same(data: dict[str, Any], seed: int) -> None:
    other, _ = renamed(data, seed)
    a, b = _plan(data), _plan(other)
    assert (a.status, a.cost) == (b.status, b.cost), (a.reason, b.reason)


@pytest.mark.parametrize("name", spread(SHIPPED, 5))
def test_shipped_scenes_plan_alike_renamed_and_reordered(name: str) -> None:
    _same(json.loads((ROOT / "scenes" / f"{name}.json").read_text()), seed=len(name))


@pytest.mark.corpus
@pytest.mark.parametrize("seed", CORPUS_SEEDS)
def test_corpus_scenes_plan_alike_renamed_and_reordered(seed: int) -> None:
    _same(corpus_scene(seed), seed)
