"""Goal literals: the small language users write goals in, e.g. "has_liquid(bowl)".

A literal is an optional ``not`` and an atom ``pred(arg, ...)`` or a bare
``pred``. The predicates are the planner's fixed ones plus ``has_<a>`` and
``able_<a>`` for any affordance name ``a``; arities are checked here so a typo
is reported where the user wrote it, not as a planner failure.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from services.kernel.errors import GoalError

FIXED_ARITY: dict[str, int] = {
    "gripped": 1,
    "at": 2,
    "can_carry": 1,
    "is_robot_carrying": 0,
    "man_disable": 2,
}

_ATOM_RE = re.compile(r"^([a-z][a-z0-9_]*)\s*(?:\(\s*([^()]*?)\s*\))?$")


@dataclass(frozen=True, order=True)
class Literal:
    """A ground literal: predicate, arguments, and whether it is negated."""

    predicate: str
    args: tuple[str, ...] = ()
    negated: bool = False

    @property
    def affordance(self) -> str | None:
        """The affordance name of a has_/able_ literal (None for fixed predicates)."""
        for prefix in ("has_", "able_"):
            if self.predicate.startswith(prefix):
                return self.predicate[len(prefix) :]
        return None

    def atom_text(self) -> str:
        """The atom in the goal language, e.g. "has_liquid(bowl)"."""
        return f"{self.predicate}({','.join(self.args)})" if self.args else self.predicate

    def pddl(self) -> str:
        """The literal in PDDL, e.g. "(not (is_robot_carrying))"."""
        atom = f"({' '.join((self.predicate, *self.args))})"
        return f"(not {atom})" if self.negated else atom

    def __str__(self) -> str:
        return f"not {self.atom_text()}" if self.negated else self.atom_text()


def parse_goal(text: str) -> Literal:
    """Parse one goal literal; raises GoalError saying what is wrong."""
    body = text.strip()
    negated = False
    match = re.match(r"^not\b\s*(.*)$", body)
    if match:
        negated = True
        body = match.group(1).strip()
        if body.startswith("(") and body.endswith(")"):
            body = body[1:-1].strip()
    atom = _ATOM_RE.match(body)
    if not atom:
        raise GoalError("expected 'pred(arg, ...)', 'pred' or 'not pred(...)'")
    predicate = atom.group(1)
    args_text = atom.group(2)
    args = tuple(a for a in re.split(r"[,\s]+", args_text) if a) if args_text else ()
    for arg in args:
        if not re.fullmatch(r"[a-z][a-z0-9_\-]*", arg):
            raise GoalError(f"argument {arg!r} is not a valid name")
    if predicate in FIXED_ARITY:
        arity = FIXED_ARITY[predicate]
    elif predicate.startswith(("has_", "able_")) and predicate.split("_", 1)[1]:
        arity = 1
    else:
        known = ", ".join([*FIXED_ARITY, "has_<affordance>", "able_<affordance>"])
        raise GoalError(f"unknown predicate {predicate!r} (known: {known})")
    if len(args) != arity:
        raise GoalError(f"{predicate} takes {arity} argument(s), got {len(args)}")
    return Literal(predicate, args, negated)
