"""Closing a bus while another thread publishes: the puts under way finish, later ones are counted drops.

A service's reply thread may still be publishing when the service stops. Undeclaring a publisher during
its put raised RuntimeError("Already borrowed") from the Zenoh binding, and the motion service exited
with a traceback (seen in a fresh-clone CI run of tests/motion/test_service.py).
"""

from __future__ import annotations

import threading

from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from tests.recorder.harness import router


def test_a_bus_closed_while_another_thread_publishes_closes_cleanly() -> None:
    with router() as endpoint:
        for _ in range(5):
            bus = Bus("closer", build_config(BusOptions(connect=[endpoint])))
            errors: list[BaseException] = []
            sent = threading.Event()

            def flood(bus: Bus = bus, errors: list[BaseException] = errors, sent: threading.Event = sent) -> None:
                try:
                    while not bus.drops.snapshot():
                        bus.publish(m.LOG, m.LogRecord(level="info", text="x" * 200), key=m.log_key("closer"))
                        sent.set()
                except BaseException as exc:  # what the thread saw is the test's verdict
                    errors.append(exc)

            thread = threading.Thread(target=flood)
            thread.start()
            assert sent.wait(10), "the flood never published"
            bus.close()
            thread.join(10)
            assert not thread.is_alive() and errors == []
            assert bus.drops.snapshot() == {"closed/tamp/log/closer": 1}, "the first put after close is a drop"


def test_each_put_of_a_burst_sent_after_close_is_a_drop_on_its_own_key() -> None:
    """Bus.batch counts its burst as one put under way; once the bus is closing, none of it is sent, and the
    drops name every key the burst held, not only the first."""
    with router() as endpoint:
        bus = Bus("closer", build_config(BusOptions(connect=[endpoint])))
        bus.close()
        with bus.batch():
            bus.publish(m.LOG, m.LogRecord(level="info", text="b"), key=m.log_key("closer"))
            bus.publish(m.DROPS, m.DropReport(dropped={}, total=0), key=m.drops_key("closer"))
            bus.publish(m.LOG, m.LogRecord(level="info", text="c"), key=m.log_key("closer"))
        assert bus.drops.snapshot() == {"closed/tamp/log/closer": 2, "closed/tamp/drops/closer": 1}
