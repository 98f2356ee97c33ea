"""Seconds deadlines in the feasibility loop (issue 18): a plan whose motions are too slow is fed back.

The times are the motions' own durations at the speed profile; the plan's deadline
results are recomputed here from those durations, not taken from the loop's verdict.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from services.motion.motion_planner import plan_motion
from services.planner.feasibility import motion_check, plan_feasible
from tests.planner.test_deadlines import with_deadlines

CHECK = motion_check(plan_motion)
ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "scenes" / "soup_two_ladles_deadline.json"


@pytest.mark.parametrize("mode", ["action", "paper", "state_aware"])
def test_the_nearer_ladle_is_taken_only_when_the_deadline_asks(scene, mode) -> None:
    s = scene("soup_two_ladles_deadline")
    free = plan_feasible(with_deadlines(s), CHECK, mode=mode)
    assert free.status == "solved" and str(free.plan[0]) == "gofromto idle loc1 ladle loc1"
    far = sum(m.duration_s for m in free.motions[:6])
    bound = plan_feasible(s, CHECK, mode=mode)
    near = sum(m.duration_s for m in bound.motions[:6])
    assert bound.status == "solved" and str(bound.plan[0]) == "gofromto idle loc1 ladle_near loc1"
    assert bound.cost == free.cost == 7
    [deadline] = s.task.constraints.within
    assert near <= deadline.seconds < far  # the bowl has soup after step 6
    [met] = bound.deadlines
    assert met.met and met.met_at_step == 6 and met.met_at_s == pytest.approx(near, abs=0.01)
    rejected = bound.iterations[0]
    assert not rejected.feasible and rejected.reason.startswith("deadline: has_liquid(bowl) within")


def test_an_impossible_seconds_deadline_names_it_and_the_best_time(scene) -> None:
    s = with_deadlines(scene("soup_two_ladles_deadline"), {"literal": "has_liquid(bowl)", "seconds": 30.0})
    result = plan_feasible(s, CHECK, mode="paper")
    assert result.status == "infeasible" and not result.plan
    assert "no plan meets deadline has_liquid(bowl) within 30 s" in result.reason
    # the plans the motion check passed, each missing the deadline at its time (others failed a step)
    tried = [float(it.reason.split(", ")[-1].rstrip(" s")) for it in result.iterations
             if it.reason.startswith("deadline: ")]
    assert len(tried) >= 2
    assert f"best plan found reaches it at {min(tried):.1f} s" in result.reason


def _tamp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.cli", "plan", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, check=False)


@pytest.mark.integration  # three `tamp plan` processes, 15 s: too slow for the edit-test loop's tier
def test_plan_json_and_text_report_the_deadlines(tmp_path) -> None:
    proc = _tamp(str(SCENE), "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    [deadline] = doc["deadlines"]
    assert set(deadline) == {"literal", "seconds", "met_at_step", "met_at_s"}
    assert deadline["met_at_s"] == pytest.approx(sum(m["duration_s"] for m in doc["motions"][:6]), abs=0.01)
    assert all(m["duration_s"] > 0 for m in doc["motions"] if m["base"])
    plain = _tamp(str(SCENE))
    assert plain.returncode == 0 and "# deadline has_liquid(bowl) within 62 s: met at step 6" in plain.stderr
    data = json.loads(SCENE.read_text())
    data["task"]["constraints"]["within"] = [{"literal": "has_liquid(bowl)", "seconds": 10}]
    (tmp_path / "s.json").write_text(json.dumps(data))
    late = _tamp(str(tmp_path / "s.json"))
    assert late.returncode == 1 and "no plan meets deadline has_liquid(bowl) within 10 s" in late.stdout
