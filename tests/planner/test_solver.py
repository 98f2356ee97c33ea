"""The warm solver's search processes: one is kept ready for the next solve, a dead one is replaced."""

from __future__ import annotations

from pathlib import Path

from services.kernel.scene_loader import load_scene
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.solver import WarmSolver


def test_the_warm_solver_keeps_a_search_process_ready_and_replaces_a_dead_one():
    scene = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
    domain, problem = domain_pddl(scene), problem_pddl(scene)
    solver = WarmSolver()
    try:
        first = solver.solve(domain, problem)
        assert first.status == "solved" and solver._standby is not None
        standby = solver._standby[0]
        standby.kill()
        standby.wait()
        assert solver.solve(domain, problem) == first  # the dead one is not used
        assert solver._standby is not None and solver._standby[0] is not standby
    finally:
        solver.close()
    assert solver._standby is None
