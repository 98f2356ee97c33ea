"""A process whose daemon thread declared a Zenoh callback exits cleanly after closing its bus.

The planner's executive is a daemon thread; its first ``tamp/episode/status`` declares that key's
queryable (services.bus.latest), and zenoh-python starts the queryable's callback thread as a daemon too.
An ``--exit-when-done`` planner once died of SIGABRT ("FATAL: exception not rethrown") under stress-ng:
that thread, woken by the bus's close after the interpreter began to finalise, was ended by CPython with
pthread_exit inside PyO3's frames (services/bus/joined.py). The child below makes that order certain: a
callback declared from a daemon thread (the status key's queryable, or a subscriber) is still running when
the bus closes; once released, it needs the GIL, which the main thread (a 30 s switch interval) gives up
only in finalisation, where a reference cycle's ``__del__`` waits for the callback to finish. Before
services.bus.joined the child aborted (exit -6) every time here; now the callback thread is not a daemon,
so Python joins it before it finalises, and the ``__del__`` finds it finished.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from tests.recorder.harness import router

CHILD = textwrap.dedent("""
    import sys, threading
    from services.bus.config import BusOptions, build_config
    from services.bus.session import Bus
    from services.kernel import messages as m

    bus = Bus("planner", build_config(BusOptions(connect=[sys.argv[1]])))
    answering, closed, finished = threading.Event(), threading.Event(), threading.Event()


    def held(*_):  # a callback still running as the process stops: it ends once the bus is closed
        answering.set()
        closed.wait(30)
        finished.set()


    if sys.argv[2] == "queryable":  # the executive's first status declares the key's queryable
        first = lambda: bus.publish(m.EPISODE_STATUS, m.EpisodeStatus(episode_id="e1", state="succeeded"))
    else:
        first = lambda: bus.subscribe(m.LOG, held, key=m.log_key("motion"))
    executive = threading.Thread(target=first, daemon=True)
    executive.start()
    executive.join()
    if sys.argv[2] == "queryable":
        bus._latest._answer = held  # answering a late joiner's query
        replies = bus.session.get(m.EPISODE_STATUS.key, timeout=5.0)
    else:
        bus.publish(m.LOG, m.LogRecord(level="info", text="hello"), key=m.log_key("motion"))
    assert answering.wait(10), "the callback never ran"
    bus.close()
    print("closed", flush=True)
    sys.setswitchinterval(30)  # from here the main thread keeps the GIL until something below waits
    closed.set()  # the callback may end now, but it needs the GIL back to


    class Teardown:  # collected while the interpreter finalises: waits there for the callback to end
        def __del__(self, finished=finished):
            finished.wait(10)


    cycle = Teardown()
    cycle.self = cycle
    del cycle
""")


@pytest.mark.parametrize("declared", ["queryable", "subscriber"])
def test_a_bus_whose_daemon_thread_declared_a_callback_exits_with_0(declared: str) -> None:
    with router() as endpoint:
        done = subprocess.run([sys.executable, "-c", CHILD, endpoint, declared], capture_output=True, text=True,
                              timeout=60)
    assert (done.returncode, done.stdout) == (0, "closed\n"), (
        f"exit {done.returncode}, stderr: {done.stderr.strip()[-300:]}")
