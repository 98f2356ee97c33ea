"""Shared fixtures of the planner tests: scenes by name, edited copies."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from services.kernel.scene import Scene
from services.kernel.scene_loader import load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"


@pytest.fixture
def scene() -> Callable[[str], Scene]:
    """Load a shipped scene by stem."""
    return lambda name: load_scene(SCENES / f"{name}.json")


@pytest.fixture
def edited() -> Callable[..., Scene]:
    """A shipped scene with its data edited by a function (dict -> None)."""

    def make(name: str, edit: Callable[[dict], None]) -> Scene:
        data = json.loads((SCENES / f"{name}.json").read_text())
        edit(data)
        return scene_from_dict(data, source=name, base_dir=SCENES)

    return make
