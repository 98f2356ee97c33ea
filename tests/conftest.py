"""Fixtures shared across test folders: the shipped scenes' episodes, each run once per session; the
Hypothesis profile of `make test-fast` (tests/tiers.py).

Several tests read the same episode (a shipped scene run with `tamp up --speed 0`): the contact judge
audits every one, the demo tests check demos 2 and 3's plans, the determinism test compares demo 1 with
a second run, the soak checks clutter30 reaches the goal. Running each once saves five episodes. They
share the episodes only within one pytest process, so under pytest-xdist each test carries the group of
the scene it reads (``tests.tiers.shipped(scene)``) and ``--dist loadgroup`` runs a scene's tests on one
worker, and the scenes on all of them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

from tests.integration.episode import Episode, run_up
from tests.tiers import FAST, FAST_DEFAULT_EXAMPLES, SHIPPED_GROUP

if FAST:
    settings.register_profile("fast", max_examples=FAST_DEFAULT_EXAMPLES)
    settings.load_profile("fast")


@pytest.fixture(scope="session")
def _shipped_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Episode], Path]:
    """The shipped episodes this pytest process has run, and the folder of their logs."""
    return {}, tmp_path_factory.mktemp("shipped")


@pytest.fixture
def shipped_episode(request: pytest.FixtureRequest, _shipped_runs: tuple[dict[str, Episode], Path]
                    ) -> Callable[[str], Episode]:
    """``shipped_episode(name)``: scenes/<name>.json run once with `tamp up --speed 0`, then the same Episode.

    The test must carry ``tests.tiers.shipped(name)``: without it xdist may run the test on another worker
    than the scene's other readers, and the episode would run twice (slower, and silently so).
    """
    runs, folder = _shipped_runs
    groups = {str(mark.args[0] if mark.args else mark.kwargs.get("name")) for mark in
              request.node.iter_markers("xdist_group")}

    def episode(scene: str) -> Episode:
        if SHIPPED_GROUP + scene not in groups:
            pytest.fail(f"{request.node.nodeid} reads the shipped episode of {scene} without the mark "
                        f"tests.tiers.shipped({scene!r})", pytrace=False)
        if scene not in runs:
            runs[scene] = run_up(scene, folder / f"{scene}.mcap")
        return runs[scene]

    return episode
