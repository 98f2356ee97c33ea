"""The warm solver's search processes: one is kept ready for the next solve, a dead one is replaced."""

from __future__ import annotations

from pathlib import Path

from services.kernel.scene_loader import load_scene
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.solver import WarmSolver
from tests.tiers import spread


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


def _stock_sas(domain_text: str, problem_text: str) -> str:
    """The translator as its own driver runs it: parse_task on both texts, every time."""
    import contextlib
    import io

    from fast_downward.translate import main as translate_main
    from fast_downward.translate import normalize, options
    from fast_downward.translate.pddl_parser import lisp_parser, parsing_functions

    options.set_options(["domain.pddl", "problem.pddl"])
    with contextlib.redirect_stdout(io.StringIO()):
        task = parsing_functions.parse_task(lisp_parser.parse_nested_list(io.StringIO(domain_text)),
                                            lisp_parser.parse_nested_list(io.StringIO(problem_text)))
        normalize.normalize(task)
        out = io.StringIO()
        translate_main.pddl_to_sas(task).output(out)
    return out.getvalue()


def test_the_domain_parsed_once_translates_every_problem_as_the_stock_translator_does():
    """The warm solver parses a domain once and reuses it for every problem of it: the SAS text must be
    the stock translator's, byte for byte, for every shipped scene and generated ones, for problems with
    bans and for the same problem again (the translator changes the task it is given; the kept parse must
    not see that), switching between domains."""
    from services.corpus.generator import corpus_scene
    from services.kernel.scene_loader import scene_from_dict

    scenes_dir = Path(__file__).resolve().parents[2] / "scenes"
    scenes = [load_scene(p) for p in sorted(scenes_dir.glob("*.json"))]
    scenes += [scene_from_dict(corpus_scene(seed), source=f"corpus {seed}") for seed in range(6)]
    solver = WarmSolver()
    try:
        for scene in spread(scenes, 6):
            domain = domain_pddl(scene)
            tools = sorted(o.name for o in scene.objects if o.affordances)
            problems = [problem_pddl(scene), problem_pddl(scene, prune=True),
                        problem_pddl(scene, banned=[("banned_reach", tools[0], "loc1")])]
            for problem in [*problems, problems[0]]:
                assert solver.translate(domain, problem)[0] == _stock_sas(domain, problem), scene.name
    finally:
        solver.close()


def test_a_search_that_fails_says_why_and_the_next_solve_still_works():
    """The search's output goes to a file, read only when it fails: a task it cannot read must raise with
    the binary's own last lines, and a failed search must not leave the solver without a ready one."""
    import pytest

    from services.planner.solver import SolverError

    scene = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
    domain, problem = domain_pddl(scene), problem_pddl(scene)
    solver = WarmSolver()
    try:
        with pytest.raises(SolverError, match=r"search failed with exit code \d+: .*\S"):
            solver.search_sas("begin_version\n3\nend_version\nnot a task\n")
        assert solver._standby is not None and solver._standby[0].poll() is None
        solved = solver.solve(domain, problem)
        assert solved.status == "solved" and solved.cost == 7
    finally:
        solver.close()


_ODD_DOMAIN = """(define (domain odd)
  (:requirements :strips :typing :negative-preconditions :conditional-effects)
  (:types thing)
  (:predicates (on ?x - thing) (off ?x - thing) (ready) (lit ?x - thing ?y - thing)
    (same ?x - thing ?y - thing) (marked ?x - thing))
  (:action start :parameters () :precondition (and) :effect (ready))
  (:action free :parameters (?x - thing ?y) :precondition (and (ready) (on ?x))
    :effect (and (lit ?x ?y) (when (off ?y) (on ?y)) (forall (?z - thing) (marked ?z))))
  (:action twice :parameters (?x - thing) :precondition (and (lit ?x ?x) (marked ?x) (not (off ?x)))
    :effect (same ?x ?x)))
"""
_ODD_DERIVED_DOMAIN = _ODD_DOMAIN.replace(":conditional-effects)", ":conditional-effects :derived-predicates)").replace(
    "(marked ?x - thing))", "(marked ?x - thing) (both ?x - thing))\n"
    "  (:derived (both ?x - thing) (and (on ?x) (lit ?x ?x)))")


def _odd_problem(n: int, goal: str) -> str:
    things = " ".join(f"t{i}" for i in range(n))
    return (f"(define (problem odd{n}) (:domain odd) (:objects {things} - thing)\n"
            f"  (:init (on t0) {' '.join(f'(off t{i})' for i in range(1, n))})\n  (:goal {goal}))")


def test_the_kept_datalog_rules_give_the_stock_program_where_the_shipped_domains_do_not_go():
    """The shipped domains never need what pddl_to_prolog adds for an effect variable no precondition binds
    (the @object facts), for an action without condition (a fact instead of a rule) or for a variable twice
    in one atom, nor do they have axioms (the stock path). A domain made to need all of these must still
    translate to the stock SAS text, problem after problem, whatever the order."""
    solver = WarmSolver()
    problems = [_odd_problem(n, goal) for n in (2, 3) for goal in ("(same t1 t1)", "(and (lit t0 t1) (on t1))",
                                                                  "(or (same t0 t0) (on t2))")]
    try:
        for domain in (_ODD_DOMAIN, _ODD_DERIVED_DOMAIN, _ODD_DOMAIN):
            for problem in [*problems, problems[0]]:
                if "t2" in problem and "odd2" in problem:
                    continue  # t2 is not an object of the two-thing problem
                if "both" in domain:
                    problem = problem.replace("(same t1 t1)", "(both t1)")
                assert solver.translate(domain, problem)[0] == _stock_sas(domain, problem), (domain[:40], problem)
    finally:
        solver.close()


def test_a_task_only_the_search_finds_unsolvable_ends_infeasible_and_no_search_process_is_left():
    """Relaxed, both goals are reachable (the translator passes it on); each action deletes what the other
    needs, so the search exhausts it. Solved plans are taken before their process ends: those processes
    must still be reaped, none left running after close()."""
    domain = """(define (domain fork) (:requirements :strips :typing) (:types obj loc)
      (:predicates (p) (q) (r))
      (:action grip :parameters (?o - obj ?l - loc) :precondition (p) :effect (and (q) (not (p))))
      (:action ungrip :parameters (?o - obj ?l - loc) :precondition (p) :effect (and (r) (not (p)))))"""
    objects = "(:objects ladle - obj loc1 - loc)"
    problem = f"(define (problem fork1) (:domain fork) {objects} (:init (p)) (:goal (and (q) (r))))"
    solvable = f"(define (problem fork2) (:domain fork) {objects} (:init (p)) (:goal (q)))"
    solver = WarmSolver()
    try:
        result = solver.solve(domain, problem)
        assert result.status == "infeasible" and result.reason == "search exhausted: goal unreachable", result
        for _ in range(4):
            solved = solver.solve(domain, solvable)
            assert solved.status == "solved" and solved.cost == 1
            assert [str(step) for step in solved.plan] == ["grip ladle loc1"]
        retired = list(solver._retired)
        assert retired, "a solved search is taken from its log, before the process ends"
    finally:
        solver.close()
    assert all(p.returncode is not None for p in retired) and solver._retired == []


_ROADS = """(define (domain roads) (:requirements :strips :typing) (:types loc)
  (:predicates (at ?l - loc) (road ?a - loc ?b - loc))
  (:action drive :parameters (?from - loc ?to - loc) :precondition (and (at ?from) (road ?from ?to))
    :effect (and (not (at ?from)) (at ?to))))"""


def _roads_problem(roads: list[tuple[str, str]]) -> str:
    return ("(define (problem r) (:domain roads) (:objects a b c - loc) (:init (at a) "
            + " ".join(f"(road {x} {y})" for x, y in roads) + ") (:goal (at c)))")


def test_invariants_are_kept_per_domain_and_per_parameter_pairs_never_equal():
    """The invariant synthesis reads of a problem only which parameters of an action are never equal in a
    reachable instance: with a road from b to b, drive's ?from and ?to can be equal, without it they cannot.
    The two problems must not share kept invariants, and each must translate as the stock translator does,
    again after the other."""
    plain, loop = _roads_problem([("a", "b"), ("b", "c")]), _roads_problem([("a", "b"), ("b", "b"), ("b", "c")])
    solver = WarmSolver()
    try:
        for problem in (plain, loop, plain, loop):
            assert solver.translate(_ROADS, problem)[0] == _stock_sas(_ROADS, problem)
        kept = [key[2] for key in solver._invariants._kept]
        assert sorted(kept) == [((),), (((0, 1),),)], kept
    finally:
        solver.close()
