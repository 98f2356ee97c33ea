"""What the test tiers share: how many examples a property test draws, and the shipped-episode groups.

`make test` (CI) runs every test with every example. `make test-fast`, the edit-test loop, runs the unit and
property tests (not the integration tier) with TAMP_TEST_TIER=fast: each property test draws a fifth of its
examples (at least 3), so the tier stays under a minute on two cores; the full count runs before a merge.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

import pytest

FAST = os.environ.get("TAMP_TEST_TIER") == "fast"
"""True under `make test-fast`."""

FAST_DEFAULT_EXAMPLES = 20
"""max_examples of a property test that sets none, under `make test-fast` (Hypothesis's default is 100)."""

def shipped(scene: str) -> pytest.MarkDecorator:
    """The mark of a test that reads ``shipped_episode(scene)`` (tests/conftest.py): pytest-xdist's
    ``--dist loadgroup`` keeps the tests of one scene on the worker that runs its episode, so each runs once,
    and spreads the scenes over the workers (one group for all of them was a single worker's 15 episodes in
    a row: the longest path of `make test`)."""
    return pytest.mark.xdist_group(f"shipped-{scene}")


def shipped_params(scenes: Iterable[str]) -> list[Any]:
    """``scenes`` as parametrize values, each marked with its scene's group (see :func:`shipped`)."""
    return [pytest.param(scene, marks=shipped(scene)) for scene in scenes]


def examples(n: int) -> int:
    """``n``, or under `make test-fast` a fifth of it (at least 3): a property test's max_examples."""
    return max(3, n // 5) if FAST else n
