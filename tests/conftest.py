"""Fixtures shared across test folders: the shipped scenes' episodes, each run once per session; the
Hypothesis profile of `make test-fast` (tests/tiers.py).

Several tests read the same episode (a shipped scene run with `tamp up --speed 0`): the contact judge
audits every one, the demo tests check demos 2 and 3's plans, the determinism test compares demo 1 with
a second run, the soak checks clutter30 reaches the goal. Running each once saves five episodes. They
share the episodes only within one pytest process, so under pytest-xdist those tests carry
``xdist_group("shipped")`` (tests.tiers.SHIPPED) and run with ``--dist loadgroup`` on one worker.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
from hypothesis import settings

from tests.integration.episode import Episode, run_up
from tests.tiers import FAST, FAST_DEFAULT_EXAMPLES

if FAST:
    settings.register_profile("fast", max_examples=FAST_DEFAULT_EXAMPLES)
    settings.load_profile("fast")


@pytest.fixture(scope="session")
def shipped_episode(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Episode]:
    """``shipped_episode(name)``: scenes/<name>.json run once with `tamp up --speed 0`, then the same Episode."""
    runs: dict[str, Episode] = {}
    folder = tmp_path_factory.mktemp("shipped")

    def episode(scene: str) -> Episode:
        if scene not in runs:
            runs[scene] = run_up(scene, folder / f"{scene}.mcap")
        return runs[scene]

    return episode
