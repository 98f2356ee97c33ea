"""The JSON Schema of the scene format, generated from the structs of :mod:`services.kernel.scene`.

The committed ``schema.json`` next to this module is what editors and other
tools validate against; ``python -m services.kernel.scene_schema`` rewrites it, and a
test checks that the committed file is what the structs generate.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import msgspec

from services.kernel.scene import Scene

SCHEMA_PATH = Path(__file__).with_name("scene_schema.json")


def scene_json_schema() -> dict[str, Any]:
    """The scene format's JSON Schema (draft 2020-12, as msgspec emits it)."""
    schema = msgspec.json.schema(Scene)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "Affordance TAMP scene"
    return schema


def schema_text() -> str:
    """The schema as the committed file spells it (sorted keys, 2-space indent)."""
    return json.dumps(scene_json_schema(), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":
    SCHEMA_PATH.write_text(schema_text())
    print(f"wrote {SCHEMA_PATH}")
