"""Fast Downward, kept warm: the translator runs in this process, the search binary per call.

The stock driver (``fast-downward.py``) starts a Python interpreter for the
translator and writes files on every call; for the small problems of a
feasibility loop that start-up dominates. Here the translator package is
imported once and called on the PDDL text, and only the C++ search runs as a
subprocess, reading the SAS task on stdin in a private temporary directory.
A solve starts the next search process while its own search runs (a
feasibility loop and every replan solve again), so loading the binary is not
on the next solve's path; a process that has died meanwhile is replaced.
``solve_cold_cli`` runs the stock driver, as the benchmark's baseline.
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import importlib.util
import io
import os
import pickle
import re
import select
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import types
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from services.kernel.errors import TampError
from services.kernel.step import Step
from services.planner.step_deadlines import decode_action

SEARCH = "astar(lmcut(verbosity=silent), verbosity=silent)"
"""Optimal search: A* with the admissible LM-cut heuristic. Silent: its progress log is not needed (the plan is
in the plan file, a failure's reason in the last lines it still prints), and writing it was a tenth of a
search of demo 1."""

SEARCH_UNSOLVABLE_CODES = {11, 12}
"""Search exit codes meaning the task has no plan (unsolvable / exhausted)."""


class SolverError(TampError):
    """Fast Downward failed for a reason other than "no plan" (bad PDDL, crash, missing binary)."""


@dataclass
class SolveResult:
    """status "solved" or "infeasible"; the plan's steps, parsed; cost in units."""

    status: Literal["solved", "infeasible"]
    cost: int = 0
    plan: list[Step] = field(default_factory=list)
    reason: str = ""


def downward_root() -> Path:
    """The directory of the Fast Downward distribution shipped by up-fast-downward.

    Found without importing the package: its __init__ pulls in unified_planning, which
    only its planner classes need, not the binary we run.
    """
    spec = importlib.util.find_spec("up_fast_downward")
    if spec is None or not spec.submodule_search_locations:
        raise SolverError("Fast Downward is not installed: pip install up-fast-downward")
    return Path(next(iter(spec.submodule_search_locations))).resolve() / "downward"


def search_binary() -> Path:
    """The search component's executable."""
    path = downward_root() / "builds" / "release" / "bin" / "downward"
    if not path.is_file():
        raise SolverError(f"Fast Downward search binary not found at {path}")
    return path


class WarmSolver:
    """Translator imported once; one lock because the translator keeps module-level state."""

    def __init__(self, search: str = SEARCH, timeout_s: float = 60.0) -> None:
        self.search = search
        self.timeout_s = timeout_s
        self._binary = str(search_binary())
        self._lock = threading.Lock()
        self._standby_lock = threading.Lock()
        self._standby: tuple[subprocess.Popen, str] | None = None
        """A search process already started, waiting on stdin for the next task, and its folder."""
        self._retired: list[subprocess.Popen] = []
        """Searches whose plan was taken before they exited, not reaped yet."""
        atexit.register(_discard_standby, weakref.ref(self))
        from fast_downward.translate import fact_groups, instantiate, normalize, options, pddl, pddl_parser
        from fast_downward.translate import main as translate_main  # the warm part
        from fast_downward.translate.pddl_parser import lisp_parser, parsing_functions

        from services.planner.warm_datalog import DatalogCache
        from services.planner.warm_invariants import InvariantCache

        self._translate_main = translate_main
        self._normalize = normalize
        self._options = options
        self._parse_error = pddl_parser.ParseError
        self._lisp = lisp_parser
        self._parsing = parsing_functions
        self._pddl = pddl
        self._domain: tuple[str, bytes] | None = None
        """The last domain text and its parse, pickled (the translator changes the objects it is given)."""
        self._instantiate = instantiate
        self._fact_groups = fact_groups
        self._datalog = DatalogCache()
        self._datalog_shim = types.SimpleNamespace(translate=self._datalog_program)
        """Stands in for the pddl_to_prolog module in instantiate during our translations (only)."""
        self._invariants = InvariantCache()
        self._invariants_shim = types.SimpleNamespace(get_groups=self._invariants.get_groups)
        """Stands in for the invariant_finder module in fact_groups during our translations (only)."""
        # The translator reads its options from a module global, which nothing in it writes: set once (argparse
        # on every call was a millisecond of each translation).
        options.set_options(["domain.pddl", "problem.pddl"])

    def translate(self, domain_text: str, problem_text: str) -> tuple[str, str]:
        """PDDL text -> (SAS text, translator log). Raises SolverError on bad PDDL."""
        with self._lock, _gc_paused():
            log = io.StringIO()
            try:
                with contextlib.redirect_stdout(log):
                    task = self._parse_task(domain_text, problem_text)
                    self._normalize.normalize(task)
                    with self._cached_datalog():
                        sas_task = self._translate_main.pddl_to_sas(task)
                    out = io.StringIO()
                    sas_task.output(out)
            except self._parse_error as exc:
                raise SolverError(f"invalid PDDL: {exc}") from None
            except SystemExit as exc:  # the translator exits on some input errors
                raise SolverError(f"invalid PDDL: {log.getvalue().strip().splitlines()[-1:]} {exc}") from None
            return out.getvalue(), log.getvalue()

    @contextlib.contextmanager
    def _cached_datalog(self):  # noqa: ANN202 (a context manager)
        """The translator with the domain's Datalog rules and invariants kept (services.planner.warm_datalog,
        services.planner.warm_invariants).

        ``instantiate.explore`` calls ``pddl_to_prolog.translate`` and ``fact_groups.compute_groups`` calls
        ``invariant_finder.get_groups``; for the length of one of our translations (under our lock) those
        names are our cached versions, and the stock modules are put back after.
        """
        stock = self._instantiate.pddl_to_prolog, self._fact_groups.invariant_finder
        assert self._domain is not None
        self._invariants.domain_key = self._domain[0]
        self._instantiate.pddl_to_prolog = self._datalog_shim
        self._fact_groups.invariant_finder = self._invariants_shim
        try:
            yield
        finally:
            self._instantiate.pddl_to_prolog, self._fact_groups.invariant_finder = stock

    def _datalog_program(self, task):  # noqa: ANN001, ANN202 (the translator's Task and PrologProgram)
        assert self._domain is not None
        return self._datalog.translate(task, self._domain[0])

    def _parse_task(self, domain_text: str, problem_text: str):  # noqa: ANN202 (the translator's pddl.Task)
        """The translator's ``parse_task``, with the domain parsed once per domain text.

        A feasibility loop solves the same domain again and again (only the problem's bans and
        initial state change), and parsing it was a sixth of a translation (demo 1: 23.0 -> 19.7 ms,
        measured interleaved in one process). The parse is kept
        pickled and unpickled per call: normalising the task changes its actions in place, and a
        pickle copies them faster than parsing them again. What follows the domain is
        ``parse_task``'s own code (fast_downward/translate/pddl_parser/parsing_functions.py);
        tests/planner/test_solver.py holds the SAS text equal to the stock path's.
        """
        parsing = self._parsing
        problem_list = self._lisp.parse_nested_list(io.StringIO(problem_text))
        if self._domain is None or self._domain[0] != domain_text:
            domain_list = self._lisp.parse_nested_list(io.StringIO(domain_text))
            if not isinstance(domain_list, list):
                return parsing.parse_task(domain_list, problem_list)  # its own error
            parsed = tuple(parsing.parse_domain_pddl(parsing.Context(), domain_list))
            self._domain = (domain_text, pickle.dumps(parsed, protocol=pickle.HIGHEST_PROTOCOL))
        (domain_name, domain_requirements, types, type_dict, constants, predicates, predicate_dict, functions,
         actions, axioms) = pickle.loads(self._domain[1])
        context = parsing.Context()
        if not isinstance(problem_list, list):
            context.error("Invalid definition of a PDDL problem.")
        problem_name, problem_domain_name, problem_requirements, objects, init, goal, use_metric = \
            parsing.parse_problem_pddl(context, problem_list, type_dict, predicate_dict, {c.name for c in constants})
        if domain_name != problem_domain_name:
            context.error(f"The domain name specified by the problem file ({problem_domain_name}) does not match "
                          f"the name specified by the domain file ({domain_name}).")
        pddl = self._pddl
        requirements = pddl.Requirements(sorted(set(domain_requirements.requirements
                                                    + problem_requirements.requirements)))
        objects = constants + objects
        parsing.check_for_duplicates(context, [o.name for o in objects], "object")
        parsing.check_for_duplicates(context, [a.name for a in actions], "action")
        init += [pddl.Atom("=", (obj.name, obj.name)) for obj in objects]
        return pddl.Task(domain_name, problem_name, requirements, types, objects, predicates, functions, init, goal,
                         actions, axioms, use_metric)

    def solve(self, domain_text: str, problem_text: str) -> SolveResult:
        """Translate in-process, search in a subprocess, return the optimal plan or infeasible.

        The search process was started during the previous solve's search (or is started now, first),
        so that its start-up (loading a large binary) is not on this solve's path.
        """
        proc, tmp = self._search_process()
        try:
            try:
                sas, log = self.translate(domain_text, problem_text)
            except BaseException:
                _discard(proc)
                raise
            unsolvable = re.search(r"^(.*)! Generating unsolvable task", log, re.M)
            if unsolvable:
                _discard(proc)
                return SolveResult("infeasible", reason=f"translator: {unsolvable.group(1).lower()}")
            return self._finish_search(proc, sas, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
            self._prepare_standby()  # already done during the search, unless it ended early

    def search_sas(self, sas: str) -> SolveResult:
        """Run the search binary on a SAS task and read its plan file."""
        proc, tmp = self._search_process()
        try:
            return self._finish_search(proc, sas, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
            self._prepare_standby()

    def _search_process(self) -> tuple[subprocess.Popen, str]:
        """The standby search process if it is still waiting, else a new one; with its folder."""
        with self._standby_lock:
            standby, self._standby = self._standby, None
        if standby is not None:
            if standby[0].poll() is None:
                return standby
            _discard(standby[0])
            shutil.rmtree(standby[1], ignore_errors=True)
        tmp = tempfile.mkdtemp(prefix="tamp-fd-")
        return self._start_search(tmp), tmp

    def _prepare_standby(self) -> None:
        """Start the next solve's search process now (it waits on stdin)."""
        with self._standby_lock:
            if self._standby is not None:
                return
            tmp = tempfile.mkdtemp(prefix="tamp-fd-")
            try:
                self._standby = (self._start_search(tmp), tmp)
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)  # the next solve starts one itself

    def close(self) -> None:
        """Stop the standby search process and reap the retired ones (at exit this happens by itself)."""
        with self._standby_lock:
            standby, self._standby = self._standby, None
            retired, self._retired = self._retired, []
        for proc in retired:
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                _discard(proc)
        if standby is not None:
            _discard(standby[0])
            shutil.rmtree(standby[1], ignore_errors=True)

    def _start_search(self, tmp: str) -> subprocess.Popen:
        """A search process waiting on stdin, its log (stdout and stderr) on a pipe."""
        return subprocess.Popen(
            [self._binary, "--search", self.search, "--internal-plan-file", os.path.join(tmp, "sas_plan")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tmp,
        )

    def _finish_search(self, proc: subprocess.Popen, sas: str, tmp: str) -> SolveResult:
        """Hand the task to the search and take its plan as soon as the plan file is complete.

        The search logs "Plan cost: N" after it has written and closed the plan file; the file's last
        line is "; cost = N". With both, the plan is what the process would leave at its exit, which
        (freeing the search and printing statistics) was a quarter of a search of demo 1: the process
        is left to end by itself and reaped later. Without them (no plan, a crash) we wait for the exit
        code as before.
        """
        assert proc.stdin is not None and proc.stdout is not None
        try:
            proc.stdin.write(sas.encode())
            proc.stdin.close()
        except BrokenPipeError:
            pass  # it died before reading: its exit code and log say why
        self._prepare_standby()  # while this search runs on the other core
        deadline = time.monotonic() + self.timeout_s
        log = bytearray()
        fd = proc.stdout.fileno()
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                _discard(proc)
                return SolveResult("infeasible", reason=f"search timed out after {self.timeout_s:g} s")
            if not select.select([fd], [], [], remaining)[0]:
                continue
            chunk = os.read(fd, 65536)
            if not chunk:
                break  # the log ended: the process is ending
            start = max(0, len(log) - 64)  # the marker may straddle two reads
            log += chunk
            logged = PLAN_LOGGED.search(log, start)
            if logged is not None:
                plan = complete_plan_file(os.path.join(tmp, "sas_plan"), int(logged.group(1)))
                if plan is not None:
                    self._retire(proc)
                    return plan
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _discard(proc)
            return SolveResult("infeasible", reason=f"search timed out after {self.timeout_s:g} s")
        proc.stdout.close()
        if proc.returncode in SEARCH_UNSOLVABLE_CODES:
            return SolveResult("infeasible", reason="search exhausted: goal unreachable")
        if proc.returncode != 0:
            tail = log.decode(errors="replace").strip().splitlines()[-3:]
            raise SolverError(f"search failed with exit code {proc.returncode}: {' | '.join(tail)}")
        return parse_plan_file(os.path.join(tmp, "sas_plan"))

    def _retire(self, proc: subprocess.Popen) -> None:
        """A search whose plan is taken: it ends by itself (its log's reader is gone); reap the ended ones."""
        assert proc.stdout is not None
        proc.stdout.close()
        with self._standby_lock:
            self._retired = [p for p in self._retired if p.poll() is None]
            self._retired.append(proc)


PLAN_LOGGED = re.compile(rb"\] Plan cost: (\d+)\n")
"""The search's log line written after the plan file is closed."""


def complete_plan_file(path: str, cost: int) -> SolveResult | None:
    """The plan in ``path`` if the file is whole (its "; cost = N" line, with the logged N, is there)."""
    try:
        text = Path(path).read_text()
    except OSError:
        return None
    if not re.search(rf"^; cost = {cost} \(", text, re.M):
        return None
    return parse_plan_text(text)


@contextlib.contextmanager
def _gc_paused():  # noqa: ANN202 (a context manager)
    """The cyclic collector off while the translator runs: it makes tens of thousands of short-lived
    objects, freed by reference counting, and the collections they trigger walk the whole heap of the
    service (scene, bus, caches) for nothing. Measured on demo 1: 0.7 ms of an 18 ms solve."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _discard_standby(ref: weakref.ref) -> None:
    solver = ref()
    if solver is not None:
        solver.close()


def _discard(proc: subprocess.Popen) -> None:
    """Stop a search process we no longer need and reap it."""
    proc.kill()
    for pipe in (proc.stdin, proc.stdout):
        if pipe is not None and not pipe.closed:
            with contextlib.suppress(OSError):
                pipe.close()
    proc.wait()


def parse_plan_file(path: str | Path) -> SolveResult:
    """Read a Fast Downward plan file: "(action a b)" lines and "; cost = N (unit cost)"."""
    return parse_plan_text(Path(path).read_text())


def parse_plan_text(text: str) -> SolveResult:
    """A plan file's text as a result (see :func:`parse_plan_file`)."""
    steps: list[Step] = []
    cost = 0
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("("):
            step = decode_action(line)
            if step is not None:  # a step deadline's bookkeeping action is no robot step
                steps.append(step)
        elif line.startswith(";"):
            match = re.search(r"cost = (\d+)", line)
            if match:
                cost = int(match.group(1))
    return SolveResult("solved", cost=cost, plan=steps)


_DEFAULT: WarmSolver | None = None
_DEFAULT_LOCK = threading.Lock()


def default_solver() -> WarmSolver:
    """The process-wide warm solver (created on first use)."""
    global _DEFAULT
    with _DEFAULT_LOCK:
        if _DEFAULT is None:
            _DEFAULT = WarmSolver()
        return _DEFAULT


def solve(domain_text: str, problem_text: str) -> SolveResult:
    """Optimal plan for PDDL text with the warm solver; infeasible is a result, not an exception."""
    return default_solver().solve(domain_text, problem_text)


def solve_cold_cli(domain_path: str | Path, problem_path: str | Path, search: str = SEARCH,
                   timeout_s: float = 120.0) -> SolveResult:
    """The stock driver as a subprocess on files (translator + search, cold start every time)."""
    driver = downward_root() / "fast-downward.py"
    with tempfile.TemporaryDirectory(prefix="tamp-fd-cold-") as tmp:
        plan_file = os.path.join(tmp, "sas_plan")
        proc = subprocess.run(
            [sys.executable, str(driver), "--plan-file", plan_file, "--sas-file",
             os.path.join(tmp, "output.sas"), str(Path(domain_path).resolve()),
             str(Path(problem_path).resolve()), "--search", search],
            capture_output=True, text=True, cwd=tmp, timeout=timeout_s, check=False,
        )
        if proc.returncode in {10, *SEARCH_UNSOLVABLE_CODES}:
            return SolveResult("infeasible", reason="goal unreachable")
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise SolverError(f"fast-downward.py failed with exit code {proc.returncode}: {' | '.join(tail)}")
        return parse_plan_file(plan_file)
