"""Build a populated example of any bus message type by walking its fields.

Used by the schema tests so that every message type in the topic table is
covered without writing one hand-made example per type (which would drift).
"""

from __future__ import annotations

import types
import typing
from typing import Any, Literal, get_args, get_origin

import msgspec

from services.kernel.step import Step


def example(tp: Any, depth: int = 0) -> Any:
    """A non-default value of type ``tp`` (structs get every field filled)."""
    origin = get_origin(tp)
    if tp is typing.Any:
        return {"k": [1, 2.5, "x"]}
    if origin is Literal:
        return get_args(tp)[-1]
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return example(args[0], depth)
    if origin is list:
        return [example(get_args(tp)[0], depth + 1)]
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return (example(args[0], depth + 1),)
        return tuple(example(a, depth + 1) for a in args)
    if origin is dict:
        return {"key": example(get_args(tp)[1], depth + 1)}
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        hints = typing.get_type_hints(tp)
        kwargs = {}
        for name in tp.__struct_fields__:
            if depth > 3 and name == "request":
                continue
            kwargs[name] = example(hints[name], depth + 1)
        return tp(**kwargs)
    if tp is Step:
        return Step.parse("move ladle loc1 pot loc1")
    if tp is bool:
        return True
    if tp is int:
        return 7
    if tp is float:
        return 1.25
    if tp is str:
        return "s"
    if tp is bytes:
        return b"b"
    raise TypeError(f"no example for {tp!r}")
