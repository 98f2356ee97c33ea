"""The translator's invariant synthesis, kept per domain and per what it reads of the problem.

Fast Downward's translator finds the mutex groups of a task from invariants
(``invariant_finder.get_groups``): candidates from the fluent predicates, each checked for
balance against every action. That search reads the domain's predicates and actions, and
of the problem only which pairs of each action's parameters are never equal in any
reachable instance (``BalanceChecker.add_inequality_preconds``). A feasibility loop solves
one domain again and again, mostly with the same pairs, so the invariants found are kept
under (domain, those pairs) and only their grounding in the initial state
(``useful_groups``) is done per problem. The search is seeded and ordered by the task's
lists, so the same key gives the same invariants in the same order; tests/planner/
test_solver.py holds the SAS text byte-equal to the stock translator's.
"""

from __future__ import annotations

import itertools
from collections import OrderedDict
from typing import Any

KEPT = 32
"""Invariant sets kept (least recently used dropped): one per domain and parameter-pair pattern."""


class InvariantCache:
    """``get_groups(task, reachable_action_params)`` as invariant_finder's, the invariants kept per key."""

    def __init__(self) -> None:
        from fast_downward.translate import invariant_finder, timers

        self._finder = invariant_finder
        self._timers = timers
        self._kept: OrderedDict[Any, list] = OrderedDict()
        self.domain_key: Any = None
        """Names the domain of the task being translated (set by the solver per translation)."""

    def get_groups(self, task: Any, reachable_action_params: Any = None) -> list:
        """invariant_finder.get_groups, with find_invariants answered from the cache when it can be."""
        finder = self._finder
        key = (self.domain_key, tuple(a.name for a in task.actions), _unequal_pairs(task, reachable_action_params))
        with self._timers.timing("Finding invariants", block=True):
            invariants = self._kept.get(key)
            if invariants is None:
                invariants = list(finder.find_invariants(task, reachable_action_params))
                self._kept[key] = invariants
                if len(self._kept) > KEPT:
                    self._kept.popitem(last=False)
            else:
                self._kept.move_to_end(key)
        with self._timers.timing("Checking invariant weight"):
            return list(finder.useful_groups(invariants, task.init))


def _unequal_pairs(task: Any, reachable_action_params: Any) -> tuple | None:
    """Per action, the parameter position pairs never equal in a reachable instance: all that the balance
    check reads of the problem (BalanceChecker.add_inequality_preconds, same loops)."""
    if reachable_action_params is None:
        return None
    out = []
    for action in task.actions:
        if len(action.parameters) < 2:
            out.append(())
            continue
        instances = reachable_action_params[action]
        out.append(tuple((i, j) for i, j in itertools.combinations(range(len(action.parameters)), 2)
                         if all(params[i] != params[j] for params in instances)))
    return tuple(out)
