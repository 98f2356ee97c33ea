"""services/cli.py: the COMMANDS table names, for every sub-command, the module that registers it."""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
from pathlib import Path

from services import cli

REPO = Path(__file__).resolve().parents[1]


def _registered(module_name: str) -> set[str]:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    importlib.import_module(module_name).register(sub)
    return set(sub.choices)


def test_every_command_module_registers_exactly_the_commands_listed_for_it():
    for module_name in cli.COMMAND_MODULES:
        listed = {command for command, owner in cli.COMMANDS.items() if owner == module_name}
        assert _registered(module_name) == listed, module_name


def test_a_sub_command_parses_with_only_its_module():
    args = cli.build_parser(["plan", "scenes/soup_demo1.json"]).parse_args(["plan", "scenes/soup_demo1.json"])
    assert args.command == "plan"
    assert set(cli.build_parser(["--help"])._subparsers._group_actions[0].choices) == set(cli.COMMANDS)


def _threads_after_numpy(env: dict[str, str]) -> int:
    """How many threads a process has once it imported services.cli, then numpy (OpenBLAS's pool is made then)."""
    probe = "import os, services.cli, numpy; print(len(os.listdir('/proc/self/task')))"
    done = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=60, check=True)
    return int(done.stdout)


def test_a_tamp_process_runs_numpys_blas_on_one_thread_unless_told_otherwise():
    """Each service is a process of its own; OpenBLAS's pool of a thread per core only cost their start-ups.
    A user's own OPENBLAS_NUM_THREADS is kept (this machine has two cores: the pool is one thread more)."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    assert _threads_after_numpy(env) == 1
    if (os.cpu_count() or 1) > 1:
        assert _threads_after_numpy({**env, "OPENBLAS_NUM_THREADS": "2"}) == 2
