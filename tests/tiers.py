"""What the test tiers share: how many examples a property test draws, and the shipped-episode group.

`make test` (CI) runs every test with every example. `make test-fast`, the edit-test loop, runs the unit and
property tests (not the integration tier) with TAMP_TEST_TIER=fast: each property test draws a fifth of its
examples (at least 3), and a test that repeats one check over many scenes checks a spread of them
(:func:`spread`), to keep the tier near a minute on two cores; the full count runs before a merge.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TypeVar

import pytest

FAST = os.environ.get("TAMP_TEST_TIER") == "fast"
"""True under `make test-fast`."""

T = TypeVar("T")

FAST_DEFAULT_EXAMPLES = 20
"""max_examples of a property test that sets none, under `make test-fast` (Hypothesis's default is 100)."""

SHIPPED_GROUP = "shipped-"
"""The prefix of the xdist group of the tests that read one shipped scene's episode (:func:`shipped`)."""


def shipped(scene: str) -> pytest.MarkDecorator:
    """The mark of a test that reads scenes/<scene>.json's episode from the ``shipped_episode`` fixture
    (tests/conftest.py): pytest-xdist's ``--dist loadgroup`` sends every test of one scene to one worker,
    so the episode runs once, and the scenes' groups spread over the workers (one group of all of them
    was a third of the suite's time on one worker). The fixture refuses a scene its test is not marked for.
    """
    return pytest.mark.xdist_group(SHIPPED_GROUP + scene)


def examples(n: int) -> int:
    """``n``, or under `make test-fast` a fifth of it (at least 3): a property test's max_examples."""
    return max(3, n // 5) if FAST else n


def spread(items: Sequence[T], n: int) -> list[T]:
    """All of ``items``, or under `make test-fast` ``n`` of them spread evenly from the first to the last.

    For a test that repeats one check over many scenes: the edit-test loop checks a few unlike ones (the
    list's own order spreads them: sorted names, seeds), `make test` all of them.
    """
    if not FAST or len(items) <= n:
        return list(items)
    if n <= 1:
        return [items[0]]
    step = (len(items) - 1) / (n - 1)
    return [items[round(i * step)] for i in range(n)]
