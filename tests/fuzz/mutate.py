"""Hypothesis strategies that mutate valid JSON documents and byte strings (shared by the fuzz tests)."""

from __future__ import annotations

import copy
from typing import Any

from hypothesis import strategies as st

json_scalars = (st.none() | st.booleans() | st.integers(-(2**70), 2**70)
                | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12))
json_values = st.recursive(json_scalars, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=12)
"""Any JSON value (no NaN: JSON cannot carry it; numbers far beyond 64 bits included)."""


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value inside ``doc`` (dict keys and list indexes), the root excluded."""
    out: list[tuple] = []
    if isinstance(doc, dict):
        items = list(doc.items())
    elif isinstance(doc, list):
        items = list(enumerate(doc))
    else:
        return out
    for key, value in items:
        out.append((*prefix, key))
        out.extend(_paths(value, (*prefix, key)))
    return out


@st.composite
def mutated_documents(draw: st.DrawFn, doc: Any, max_mutations: int = 3) -> Any:
    """``doc`` with 1..max_mutations of: a value replaced by any JSON value, a field or item
    removed, an unknown field added, a list emptied or its item duplicated."""
    out = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, max_mutations))):
        paths = _paths(out)
        if not paths:
            return draw(json_values)
        path = draw(st.sampled_from(paths))
        parent = out
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        action = draw(st.sampled_from(["replace", "delete", "add_field", "empty", "duplicate"]))
        if action == "replace":
            parent[key] = draw(json_values)
        elif action == "delete":
            del parent[key]
        elif action == "add_field" and isinstance(parent[key], dict):
            parent[key][draw(st.text(min_size=1, max_size=8))] = draw(json_values)
        elif action == "empty" and isinstance(parent[key], list | dict):
            parent[key] = type(parent[key])()
        elif action == "duplicate" and isinstance(parent[key], list) and parent[key]:
            parent[key].append(copy.deepcopy(parent[key][0]))
        else:
            parent[key] = draw(json_values)
    return out


@st.composite
def mutated_bytes(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` truncated, bit-flipped, with a chunk deleted or random bytes spliced in."""
    action = draw(st.sampled_from(["truncate", "flip", "delete", "splice"]))
    if action == "truncate":
        return data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    out = bytearray(data)
    if action == "flip":
        for _ in range(draw(st.integers(1, 8))):
            out[draw(st.integers(0, len(out) - 1))] ^= 1 << draw(st.integers(0, 7))
        return bytes(out)
    start = draw(st.integers(0, len(out)))
    if action == "delete":
        end = draw(st.integers(start, min(len(out), start + 64)))
        return bytes(out[:start] + out[end:])
    return bytes(out[:start] + draw(st.binary(min_size=1, max_size=64)) + out[start:])
