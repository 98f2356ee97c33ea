"""Deadlines in real episodes (issue 18): `tamp up` meets them on the simulated clock, or says which it cannot."""

from __future__ import annotations

import json

import pytest

from services.kernel import messages as m
from tests.integration.episode import REPO, run_up
from tests.tiers import shipped

pytestmark = pytest.mark.integration


@shipped("soup_two_ladles_deadline")
def test_the_nearer_ladle_meets_the_seconds_deadline_in_simulated_time(shipped_episode) -> None:
    episode = shipped_episode("soup_two_ladles_deadline")  # the contact judge's run of it, shared
    assert episode.code == 0, episode.why()
    plan = episode.of(m.PLAN)[0]
    assert "ladle_near" in plan.steps[0].objects and not plan.iterations[0].feasible  # the far one was too slow
    final = episode.of(m.EPISODE_STATUS)[-1]
    [deadline] = final.deadlines
    scene = json.loads((REPO / "scenes" / "soup_two_ladles_deadline.json").read_text())
    [bound] = scene["task"]["constraints"]["within"]
    assert final.state == "succeeded" and deadline.state == "met"
    assert deadline.met_at_step == 6 and 0 < deadline.met_at_s <= bound["seconds"]
    # the clock is execution: the commands' accepted-to-succeeded spans, summed from the log
    spans = _command_spans(episode)
    assert deadline.met_at_s == pytest.approx(sum(spans[:6]), abs=0.1)  # a bridge tick or two
    assert f"deadline has_liquid(bowl) met at step 6, {deadline.met_at_s:.1f} s" in episode.out


def test_a_failed_grip_that_makes_a_step_deadline_unreachable_ends_the_episode(tmp_path) -> None:
    scene = json.loads((REPO / "scenes" / "soup_cup_within_4_steps.json").read_text())
    scene["task"]["constraints"]["within"].append({"literal": "has_liquid(bowl)", "steps": 6})
    path = tmp_path / "cup_and_bowl.json"
    path.write_text(json.dumps(scene))
    episode = run_up(path, tmp_path / "L.mcap", "--event", "step2+0:grip_fail:cup")
    assert episode.code == 1, episode.out
    final = episode.of(m.EPISODE_STATUS)[-1]
    assert final.state == "infeasible"
    assert "no plan meets deadline has_liquid(bowl) within 4 steps" in final.reason  # 6, less the 2 taken
    assert "2 step(s)" in final.reason and "has_liquid(bowl) within 6 steps" in final.reason
    assert [d.state for d in final.deadlines] == ["pending", "pending"]


def _command_spans(episode) -> list[float]:
    """Seconds from accepted to succeeded of every command that succeeded, in order."""
    accepted: dict[str, int] = {}
    spans = []
    for fb in episode.of(m.ROBOT_FEEDBACK):
        if fb.status == "accepted":
            accepted.setdefault(fb.command_id, fb.header.stamp_ns)
        elif fb.status == "succeeded" and fb.command_id in accepted:
            spans.append((fb.header.stamp_ns - accepted.pop(fb.command_id)) / 1e9)
    return spans
