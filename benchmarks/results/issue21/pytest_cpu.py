"""A pytest plugin: the CPU each test costs, its worker's own and its reaped children's (the episodes).

Why: the suite is CPU-bound on 2 cores, and pytest's --durations gives wall time, which under xdist is
half someone else's. Each test's line in /tmp/pytest_cpu_<pid>.jsonl holds its node id, ``self`` (the
worker's user+sys CPU, RUSAGE_SELF), ``kids`` (children waited for during the test: `tamp up` and the
services it waits for, `tamp audit`, ...), ``wall`` and ``start`` (epoch seconds: when each worker was
busy). Run from the repository root:

    PYTHONPATH=benchmarks/results/issue21 pytest -n auto --dist loadgroup -p pytest_cpu

A child not waited for (a service killed and left) is not counted: the numbers are a floor.
"""

from __future__ import annotations

import json
import os
import resource
import time
from typing import IO, Any

import pytest

_out: IO[str] | None = None


def _cpu(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: Any) -> Any:
    global _out
    if _out is None:
        _out = open(f"/tmp/pytest_cpu_{os.getpid()}.jsonl", "a")  # noqa: SIM115 - open for the session
    own, kids = _cpu(resource.RUSAGE_SELF), _cpu(resource.RUSAGE_CHILDREN)
    wall, start = time.monotonic(), time.time()
    yield
    _out.write(json.dumps({"id": item.nodeid, "self": _cpu(resource.RUSAGE_SELF) - own,
                           "kids": _cpu(resource.RUSAGE_CHILDREN) - kids, "wall": time.monotonic() - wall,
                           "start": start}) + "\n")
    _out.flush()
