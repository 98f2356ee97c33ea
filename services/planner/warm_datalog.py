"""The translator's Datalog program with its domain part built once per domain.

Fast Downward grounds a task through a Datalog program (``pddl_to_prolog.translate``): rules
from the actions' preconditions and conditional effects, from the axioms and from the goal,
and facts from the objects and the initial state. The action rules depend on the domain
alone, yet were built, normalised and split into binary rules on every solve of a
feasibility loop, which solves one domain again and again. :class:`DatalogCache` builds them
once per domain, and per problem adds what the problem brings (facts, axiom and goal rules)
the way ``pddl_to_prolog.translate`` does, in the same order and with the same names for
the helper predicates, so the program, and the SAS task ground from it, is the stock one
(tests/planner/test_solver.py holds the SAS text byte-equal to the stock translator's).

The action rules name the action objects themselves as predicates (that is how
``instantiate`` finds the action of a reachable atom). Each translation unpickles fresh
action objects, so the kept rules are rewritten onto the current task's actions, by
position. A task with axioms (a derived predicate, or a goal the normaliser turned into one)
takes the stock path: its axiom names come from a counter and could differ between calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


class DatalogCache:
    """``translate(task)``: the stock program of a normalised task, action rules kept per domain key."""

    def __init__(self) -> None:
        from fast_downward.translate import normalize, pddl, pddl_to_prolog

        self._normalize = normalize
        self._pddl = pddl
        self._prolog = pddl_to_prolog
        self._key: Any = None
        self._kept: _ActionRules | None = None

    def translate(self, task: Any, key: Any) -> Any:
        """The Datalog program of ``task`` (normalised); ``key`` names its domain (same key, same actions)."""
        prolog = self._prolog
        if task.axioms:
            return prolog.translate(task)
        key = (key, tuple(action.name for action in task.actions))
        if self._kept is None or self._key != key:
            self._kept, self._key = self._action_rules(task), key
        kept = self._kept
        with prolog.timers.timing("Generating Datalog program"):
            prog = prolog.PrologProgram()
            prolog.translate_facts(prog, task)
            rules: list[tuple[list, Any]] = []
            self._normalize.GoalConditionProxy(task).build_rules(rules)
            prog.rules = [prolog.Rule(conditions, effect) for conditions, effect in rules]
        with prolog.timers.timing("Normalizing Datalog program", block=True):
            # pddl_to_prolog.translate normalises all rules, then splits them: the kept action rules
            # come first, so the goal's helper predicates are numbered after theirs
            remap = dict(zip(map(id, kept.actions), task.actions, strict=True))
            if _bind_free_effect_variables(prolog, prog.rules) or kept.needs_object:
                prog.facts += [prolog.Fact(self._pddl.Atom("@object", [obj])) for obj in prog.objects]
            prog.split_duplicate_arguments()
            for fact in kept.trivial_facts:
                prog.add_fact(self._rebind(fact, remap))
            prog.convert_trivial_rules()
            names = prolog.PrologProgram().new_name
            for _ in range(kept.names_used):
                next(names)
            prog.new_name = names
            prog.split_rules()
            prog.rules = [self._rebind_rule(rule, remap) for rule in kept.rules] + prog.rules
        return prog

    def _action_rules(self, task: Any) -> _ActionRules:
        """The action part of the stock program, normalised and split (the first task's actions as predicates)."""
        prolog = self._prolog
        prog = prolog.PrologProgram()
        rules: list[tuple[list, Any]] = []
        for proxy in self._normalize.all_conditions(task, axioms=False, goal=False):
            proxy.build_rules(rules)
        prog.rules = [prolog.Rule(conditions, effect) for conditions, effect in rules]
        needs_object = _bind_free_effect_variables(prolog, prog.rules)
        prog.split_duplicate_arguments()
        trivial = [rule for rule in prog.rules if not rule.conditions]
        prog.rules = [rule for rule in prog.rules if rule.conditions]
        counter = _Counting(prog.new_name)
        prog.new_name = counter
        prog.split_rules()
        facts = [self._pddl.Atom(rule.effect.predicate, rule.effect.args) for rule in trivial]
        return _ActionRules(list(task.actions), prog.rules, facts, needs_object, counter.used)

    def _rebind(self, atom: Any, remap: dict[int, Any]) -> Any:
        new = remap.get(id(atom.predicate))
        if new is None:
            return atom
        return self._pddl.Atom(new, atom.args)

    def _rebind_rule(self, rule: Any, remap: dict[int, Any]) -> Any:
        out = self._prolog.Rule([self._rebind(c, remap) for c in rule.conditions], self._rebind(rule.effect, remap))
        out.type = rule.type
        return out


@dataclass
class _ActionRules:
    """The kept action part: the actions it names, its split rules, the facts of its rules without a
    condition, whether it needs the @object facts, and how many helper predicate names it took."""

    actions: list
    rules: list
    trivial_facts: list
    needs_object: bool
    names_used: int


class _Counting:
    """A name generator that counts the names it hands out."""

    def __init__(self, names: Any) -> None:
        self._names = names
        self.used = 0

    def __iter__(self) -> _Counting:
        return self

    def __next__(self) -> str:
        self.used += 1
        return next(self._names)


def _bind_free_effect_variables(prolog: Any, rules: list) -> bool:
    """The stock PrologProgram.remove_free_effect_variables on ``rules`` (it gives each effect variable no
    condition binds an @object condition), run on a program of one stand-in object so that its @object
    facts say whether the real program needs them; they are the caller's to add, for its own objects."""
    probe = prolog.PrologProgram()
    probe.rules = rules
    probe.objects = {"probe"}
    probe.remove_free_effect_variables()
    return bool(probe.facts)
