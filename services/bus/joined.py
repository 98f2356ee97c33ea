"""Declare Zenoh callbacks so the threads that run them are joined before the interpreter finalises.

zenoh-python runs a Python callback handler (``handlers.Callback``, ``indirect=True``, the default) on a
``threading.Thread`` it starts when the subscriber or queryable is declared. That thread blocks in Rust
waiting for the next sample, and it is a daemon if the thread that declared it is one: the planner's
executive, a daemon, declares the queryable of ``tamp/episode/status`` with its first publish
(services.bus.latest). Python does not join daemon threads at exit. When the bus's close ends such a
thread's wait after the main thread began to finalise, CPython ends the thread with ``pthread_exit`` as it
asks for the GIL back, and the forced unwind through PyO3's frames aborts the whole process: SIGABRT,
"FATAL: exception not rethrown" (PyO3 issues 4874 and 6084). That killed an ``--exit-when-done`` planner
under load, and with it the episode's exit code.

Declared from a non-daemon thread, the dispatch thread is non-daemon too: Python joins it before it
finalises, and it ends as soon as the bus's close drops its callback.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def declare_joined(declare: Callable[[], T]) -> T:
    """``declare()``, run on a non-daemon thread: at once if this is one, else on a short-lived one."""
    if not threading.current_thread().daemon:
        return declare()
    result: list[T] = []
    error: list[BaseException] = []

    def run() -> None:
        try:
            result.append(declare())
        except BaseException as exc:  # re-raised in the caller's thread, as if declared there
            error.append(exc)

    thread = threading.Thread(target=run, name="zenoh-declare", daemon=False)
    thread.start()
    thread.join()
    if error:
        raise error[0]
    return result[0]
