"""One-way bus latency between two processes: the typed Bus against raw zenoh-python.

Method: ping-pong through a local router. The main process sends a small
message, an echo process (another OS process) sends it back, and one-way
latency is half the round trip. The same echo loop runs twice in the same run,
once with raw ``session.put``/``declare_subscriber`` on bytes and once with the
project's typed :class:`services.bus.session.Bus` (header, JSON encoding,
validation on receive), so the ratio is measured side by side.

    python benchmarks/bench_bus.py [--n 2000] [--json PATH]
"""

from __future__ import annotations

import argparse
import queue
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

from services.bench import free_port, report, standalone_arguments
from services.bus.config import BusOptions, build_config  # noqa: E402
from services.bus.router import router_config, run_router  # noqa: E402
from services.bus.session import Bus  # noqa: E402
from services.kernel import messages as m  # noqa: E402

PING = "tamp/bench/ping"
PONG = "tamp/bench/pong"
PING_TOPIC = m.Topic(PING, m.LogRecord)
PONG_TOPIC = m.Topic(PONG, m.LogRecord)


def echo(kind: str, endpoint: str) -> None:
    """The far end: send every ping back as a pong until stdin closes."""
    conf = build_config(BusOptions(connect=[endpoint]))
    if kind == "raw":
        session = zenoh.open(conf)
        pub = session.declare_publisher(PONG, congestion_control=zenoh.CongestionControl.BLOCK)
        keep = (session.declare_subscriber(PING, lambda s: pub.put(s.payload.to_bytes())),
                session.liveliness().declare_token("tamp/health/bench-echo"))
    else:
        bus = Bus("bench-echo", conf)
        bus.subscribe(PING_TOPIC, lambda msg: bus.publish(PONG_TOPIC, m.LogRecord(level="info", text=msg.text)))
        bus.declare_health()
        keep = (bus,)
    sys.stdin.read()
    for item in keep:
        if isinstance(item, Bus):
            item.close()
    del keep


def measure(kind: str, endpoint: str, n: int) -> list[float]:
    """One-way latencies in microseconds of ``n`` ping-pongs through the echo process."""
    proc = subprocess.Popen([sys.executable, __file__, "--echo", kind, "--connect", endpoint],
                            stdin=subprocess.PIPE)
    bus = Bus("bench", build_config(BusOptions(connect=[endpoint])))
    got: queue.Queue[int] = queue.Queue()
    try:
        if kind == "raw":
            pub = bus.session.declare_publisher(PING, congestion_control=zenoh.CongestionControl.BLOCK)
            bus.subscribe_raw(PONG, lambda s: got.put(time.perf_counter_ns()))

            def send(i: int) -> None:
                pub.put(b"%d" % i)
        else:
            bus.subscribe(PONG_TOPIC, lambda msg: got.put(time.perf_counter_ns()))

            def send(i: int) -> None:
                bus.publish(PING_TOPIC, m.LogRecord(level="info", text=str(i)))
        if bus.wait_for_services({"bench-echo"}, 20):
            raise RuntimeError("echo process did not come up")
        # the subscriber on the far end may be declared before the router has routed it: warm up
        for i in range(50):
            send(i)
            try:
                got.get(timeout=2)
            except queue.Empty:
                continue
        lat: list[float] = []
        for i in range(n):
            t0 = time.perf_counter_ns()
            send(i)
            t1 = got.get(timeout=5)
            lat.append((t1 - t0) / 2 / 1000.0)
        return lat
    finally:
        bus.close()
        proc.stdin.close()
        proc.wait(10)


def percentile(data: list[float], q: float) -> float:
    return statistics.quantiles(data, n=100)[int(q) - 1]


def run(quick: bool = False) -> list[dict]:
    """Rows {name, value, unit, baseline, ratio} for `tamp bench`."""
    n = 300 if quick else 2000
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    router = threading.Thread(target=run_router, args=(router_config([endpoint]), stop), daemon=True)
    router.start()
    time.sleep(0.3)  # router start-up; the echo process retries its connection anyway
    try:
        raw = measure("raw", endpoint, n)
        typed = measure("bus", endpoint, n)
    finally:
        stop.set()
    rows = []
    for label, q in (("p50", 50), ("p99", 99)):
        b, v = percentile(raw, q), percentile(typed, q)
        rows.append({"name": f"bus one-way latency {label}", "value": round(v, 1), "unit": "us",
                     "baseline": round(b, 1), "baseline_name": "raw zenoh-python", "ratio": round(v / b, 2),
                     "target": "ratio <= 1.5" if q == 50 else ""})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--echo", choices=("raw", "bus"), help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    standalone_arguments(parser, "fewer messages")
    args = parser.parse_args()
    if args.echo:
        echo(args.echo, args.connect)
        return 0
    report("bus", run(args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
