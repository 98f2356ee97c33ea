"""A plan step, parsed once where the planner produces it and carried typed from there.

The paper's four skills and the affordance actions, with their argument orders:

- ``gofromto FROM fl TO tl``: the empty gripper goes from FROM's location to TO's.
- ``move HELD hl DEST dl``: the held object (at its grasp hl) goes to DEST's location.
- ``grip OBJ loc`` / ``ungrip OBJ``.
- ``do_A RECV rl SEND sl``: RECV (held, or the robot at it) takes affordance A from SEND.
- ``cease_A SEND sl RECV rl``: SEND gives A to RECV.
- ``push TOOL tl OBJ``: the held TOOL (at its ``push`` location tl) slides OBJ along the surface it
  rests on until OBJ can be reached (beyond the paper: an action whose outcome is not fixed).

``str(step)`` is the text form ("move ladle loc1 pot loc1"), which is what PDDL, the
logs and people read; on the bus a step travels as that text and is parsed again on
decode (a step that does not parse is a malformed message). Everything else uses the
fields.
"""

from __future__ import annotations

import re
from typing import Literal

from services.kernel.errors import StepError
from services.kernel.scene import IDLE

Kind = Literal["gofromto", "move", "grip", "ungrip", "do", "cease", "push"]

ARITY: dict[str, int] = {"gofromto": 4, "move": 4, "grip": 2, "ungrip": 1, "do": 4, "cease": 4, "push": 3}
PUSH = "push"
"""The affordance name of a tool that pushes (its manipulation's EE is the pushing tip); it has a push
step, not do_/cease_ actions."""

_NAME = re.compile(r"^[a-z][a-z0-9_\-]*$")
_LOC = re.compile(r"^loc([1-9][0-9]*)$")
_AFFORDANCE = re.compile(r"^[a-z][a-z0-9_]*$")


def loc_index(loc: str) -> int:
    """The affordance index (from 1) of a location name: "loc2" -> 2; StepError if it is none."""
    match = _LOC.match(loc)
    if not match:
        raise StepError(loc, "is not a location (loc1, loc2, ...)")
    return int(match.group(1))


def loc_name(index: int) -> str:
    """The location name of affordance ``index`` (from 1): 2 -> "loc2"."""
    return f"loc{index}"


class Step:
    """One plan step: its kind, the affordance of a do/cease, and its arguments in the paper's order.

    Immutable and hashable, equal when the text is. A plain class on purpose, not a
    dataclass: msgspec would encode a dataclass as an object, and a step's wire form
    is its text (see the hooks in :mod:`services.kernel.messages`).
    """

    __slots__ = ("_kind", "_args", "_affordance", "_text")

    def __init__(self, kind: Kind, args: tuple[str, ...], affordance: str = "") -> None:
        object.__setattr__(self, "_kind", kind)
        object.__setattr__(self, "_args", tuple(args))
        object.__setattr__(self, "_affordance", affordance)
        action = f"{kind}_{affordance}" if affordance else kind
        object.__setattr__(self, "_text", " ".join((action, *self._args)))

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("a Step is immutable")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Step) and other._text == self._text

    def __hash__(self) -> int:
        return hash(self._text)

    def __repr__(self) -> str:
        return f"Step({self._text!r})"

    def __str__(self) -> str:
        return self._text

    @property
    def kind(self) -> Kind:
        return self._kind

    @property
    def args(self) -> tuple[str, ...]:
        return self._args

    @property
    def affordance(self) -> str:
        """The affordance a do/cease transfers ("" for the four skills)."""
        return self._affordance

    @classmethod
    def parse(cls, text: str) -> Step:
        """The step a text names; StepError saying what is wrong otherwise."""
        words = text.split()
        if not words:
            raise StepError(text, "empty step")
        action, args = words[0], words[1:]
        kind, affordance = action, ""
        for prefix in ("do_", "cease_"):
            if action.startswith(prefix):
                kind, affordance = prefix[:-1], action[len(prefix):]
                if not _AFFORDANCE.match(affordance):
                    raise StepError(text, f"{affordance!r} is not an affordance name")
        if kind not in ARITY:
            raise StepError(text, f"unknown action {action!r} (gofromto, move, grip, ungrip, do_*, cease_*, push)")
        if len(args) != ARITY[kind]:
            raise StepError(text, f"{action} takes {ARITY[kind]} argument(s), got {len(args)}")
        for i, arg in enumerate(args):  # objects and locations alternate: OBJ loc OBJ loc
            if i % 2 and not _LOC.match(arg):
                raise StepError(text, f"argument {i + 1} {arg!r} is not a location (loc1, loc2, ...)")
            if not i % 2 and not _NAME.match(arg):
                raise StepError(text, f"argument {i + 1} {arg!r} is not an object name")
        return cls(kind, tuple(args), affordance)  # type: ignore[arg-type]

    @classmethod
    def from_pddl(cls, text: str) -> Step:
        """The step of a grounded PDDL action ("ungrip ladle loc1"): the domain's ungrip also names the
        location the object is held at (where the open gripper ends up), the paper's step does not."""
        words = text.split()
        if len(words) == 3 and words[0] == "ungrip":
            text = " ".join(words[:2])
        return cls.parse(text)

    @property
    def action(self) -> str:
        """The PDDL action name: "move", "do_liquid", ..."""
        return f"{self.kind}_{self.affordance}" if self.affordance else self.kind

    @property
    def subject(self) -> str:
        """The object the step is about: gripped, released, held, the gripper's start, or do/cease's first."""
        return self.args[0]

    @property
    def subject_loc(self) -> str | None:
        """The subject's location (None for ungrip, which has none)."""
        return self.args[1] if len(self.args) > 1 else None

    @property
    def target(self) -> str | None:
        """The second object: where gofromto/move go, do/cease's other object, what a push pushes."""
        return self.args[2] if len(self.args) >= 3 else None

    @property
    def target_loc(self) -> str | None:
        return self.args[3] if len(self.args) == 4 else None

    @property
    def objects(self) -> frozenset[str]:
        """The scene objects the step names (the pseudo-object idle is not one)."""
        return frozenset(a for a in self.args[0::2] if a != IDLE)

    @property
    def receiver(self) -> str | None:
        """Who gains the affordance of a do/cease (None for other steps)."""
        return self.args[0] if self.kind == "do" else self.args[2] if self.kind == "cease" else None

    @property
    def sender(self) -> str | None:
        """Who gives the affordance of a do/cease (None for other steps)."""
        return self.args[2] if self.kind == "do" else self.args[0] if self.kind == "cease" else None

    def handles(self, obj: str) -> bool:
        """Whether the step picks up or puts down ``obj`` (which then moves, as it should)."""
        return self.kind in ("grip", "ungrip") and self.subject == obj

    def pushes(self, obj: str) -> bool:
        """Whether the step slides ``obj`` (which then moves, as it should)."""
        return self.kind == "push" and self.args[2] == obj


def parse_plan(texts: list[str]) -> list[Step]:
    """Every step of a plan given as text."""
    return [Step.parse(text) for text in texts]
