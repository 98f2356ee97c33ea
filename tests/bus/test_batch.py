"""Bus.batch over a real router: the puts of a block go out at its end, in order, with the headers they had.

The bridge's tick and mocap's frames of one truth sample are sent so (services.bus.session.Bus.batch); a
subscriber must see exactly what it saw before, only in one burst.
"""

from __future__ import annotations

import threading

from services.bus.config import BusOptions, build_config
from services.bus.session import Bus, parse_attachment
from services.kernel import messages as m
from tests.netutil import holds_within
from tests.recorder.harness import router


def test_a_batch_is_sent_at_its_end_in_order_and_other_threads_put_at_once() -> None:
    with router() as endpoint:
        sender = Bus("sender", build_config(BusOptions(connect=[endpoint])))
        listener = Bus("listener", build_config(BusOptions(connect=[endpoint])))
        heard: list[tuple[str, int, str]] = []
        lock = threading.Lock()
        probe = m.log_key("probe")
        probed = threading.Event()

        def on_sample(sample) -> None:
            if str(sample.key_expr) == probe:
                probed.set()
                return
            parsed = parse_attachment(sample.attachment.to_bytes() if sample.attachment is not None else None)
            assert parsed is not None
            with lock:
                heard.append((str(sample.key_expr), parsed[1], m.decode(sample.payload.to_bytes(), m.LogRecord).text))

        listener.subscribe_raw("tamp/log/*", on_sample)
        try:
            # the subscription has reached the sender's publisher once a probe gets through
            assert holds_within(lambda: bool(sender.publish(m.LOG, m.LogRecord(level="info", text="probe"),
                                                            key=probe)) and probed.is_set(), 10.0)
            a, b = m.log_key("a"), m.log_key("b")
            with sender.batch():
                first = sender.publish(m.LOG, m.LogRecord(level="info", text="a0"), key=a)
                sender.publish(m.LOG, m.LogRecord(level="info", text="b0"), key=b)
                with sender.batch():  # nested: part of the outer block
                    sender.publish(m.LOG, m.LogRecord(level="info", text="a1"), key=a)
                other = threading.Thread(target=lambda: sender.publish(
                    m.LOG, m.LogRecord(level="info", text="other"), key=m.log_key("other")))
                other.start()
                other.join(10)
                assert first.header.seq == 0, "the header is given at publish(), inside the block"
                assert holds_within(lambda: any(t == "other" for _, _, t in heard), 10.0), \
                    "another thread's put waits for nobody's block"
                with lock:
                    assert [t for _, _, t in heard] == ["other"], "nothing of the block before its end"
            assert holds_within(lambda: len(heard) == 4, 10.0), heard
            with lock:
                assert heard[1:] == [(a, 0, "a0"), (b, 0, "b0"), (a, 1, "a1")]
        finally:
            listener.close()
            sender.close()
