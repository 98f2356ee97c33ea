"""One-way bus latency between two processes: the typed Bus against raw zenoh-python; a subscriber's CPU
per message for puts sent one at a time and in bursts (Bus.batch).

Method: ping-pong through a local router. The main process sends a small
message, an echo process (another OS process) sends it back, and one-way
latency is half the round trip. The same echo loop runs twice in the same run,
once with raw ``session.put``/``declare_subscriber`` on bytes and once with the
project's typed :class:`services.bus.session.Bus` (header, JSON encoding,
validation on receive), so the ratio is measured side by side.

The bursts: a subscriber process counts messages and reports the CPU it spent on them. The main
process sends the same messages at the same rate (the bridge's 3 per tick, about 700 ticks a
second at --speed 0, are of this order) twice: one put at a time, then five at a time inside a
Bus.batch block. The ratio is the second's CPU per message over the first's.

    python benchmarks/bench_bus.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import queue
import resource
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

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


BURST = "tamp/bench/burst"
BURST_TOPIC = m.Topic(BURST, m.LogRecord)
PROBE_TOPIC = m.Topic("tamp/bench/probe", m.LogRecord)
"""Sent until the counter says it heard one: then its subscriptions are in place on the router."""
PROBE_PERIOD_S = 0.05
BURST_SIZE = 5
BURST_RATE_HZ = 2500.0
"""Messages a second, the same whether sent singly or in bursts."""


def count(endpoint: str, n: int) -> None:
    """The far end of the burst measurement: print the CPU seconds spent from the first message to the n-th."""
    bus = Bus("bench-count", build_config(BusOptions(connect=[endpoint])))
    done = threading.Event()
    seen = [0]
    start: list[float] = []

    def on_msg(_msg: m.LogRecord) -> None:
        if not start:
            usage = resource.getrusage(resource.RUSAGE_SELF)
            start.append(usage.ru_utime + usage.ru_stime)
        seen[0] += 1
        if seen[0] == n:
            done.set()

    heard = threading.Event()

    def on_probe(_msg: m.LogRecord) -> None:
        if not heard.is_set():
            heard.set()
            print("heard", flush=True)

    bus.subscribe(BURST_TOPIC, on_msg)
    bus.subscribe(PROBE_TOPIC, on_probe)
    bus.declare_health()
    print("ready", flush=True)
    if done.wait(120):
        usage = resource.getrusage(resource.RUSAGE_SELF)
        print(f"{usage.ru_utime + usage.ru_stime - start[0]:.6f}", flush=True)
    bus.close()


def burst_cpu(endpoint: str, n: int, size: int) -> float:
    """A subscriber process's CPU seconds per message for n messages sent ``size`` at a time."""
    proc = subprocess.Popen([sys.executable, __file__, "--count", str(n), "--connect", endpoint],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        threading.Thread(target=_lines_into, args=(proc.stdout, lines), daemon=True).start()
        with Bus("bench-burst", build_config(BusOptions(connect=[endpoint]))) as bus:
            if bus.wait_for_services({"bench-count"}, timeout_s=10):
                raise RuntimeError("the counting process did not come up")
            _probe(bus, lines)
            period = size / BURST_RATE_HZ
            due = time.monotonic()
            for _ in range(n // size):
                with bus.batch():
                    for _ in range(size):
                        bus.publish(BURST_TOPIC, m.LogRecord(level="info", text="x" * 200))
                due += period
                time.sleep(max(0.0, due - time.monotonic()))
            cpu_s = lines.get(timeout=60)
        return float(cpu_s) / n
    finally:
        if proc.poll() is None:
            proc.kill()


def _lines_into(stream: IO[str], lines: queue.Queue[str]) -> None:
    """Every line the counter prints, stripped, for burst_cpu to wait on with a timeout."""
    for line in stream:
        lines.put(line.strip())


def _probe(bus: Bus, lines: queue.Queue[str], timeout_s: float = 30.0) -> None:
    """Probe until the counter hears one: its health token can reach this process before its subscriber
    reaches the router, and messages sent before that are lost (the counter would wait for them)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        bus.publish(PROBE_TOPIC, m.LogRecord(level="info", text="probe"))
        try:
            if lines.get(timeout=PROBE_PERIOD_S) == "heard":
                return
        except queue.Empty:
            continue
    raise RuntimeError(f"the counting process heard no probe within {timeout_s:.0f} s")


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
        single = burst_cpu(endpoint, 5 * n, 1)
        bursts = burst_cpu(endpoint, 5 * n, BURST_SIZE)
    finally:
        stop.set()
    rows = []
    for label, q in (("p50", 50), ("p99", 99)):
        b, v = percentile(raw, q), percentile(typed, q)
        rows.append({"name": f"bus one-way latency {label}", "value": round(v, 1), "unit": "us",
                     "baseline": round(b, 1), "baseline_name": "raw zenoh-python", "ratio": round(v / b, 2),
                     "target": "ratio <= 1.5" if q == 50 else ""})
    rows.append({"name": f"subscriber CPU per message, bursts of {BURST_SIZE}", "value": round(bursts * 1e6, 1),
                 "unit": "us", "baseline": round(single * 1e6, 1), "baseline_name": "one put at a time",
                 "ratio": round(bursts / single, 2), "target": "ratio < 1"})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--echo", choices=("raw", "bus"), help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, help=argparse.SUPPRESS)
    standalone_arguments(parser, "fewer messages")
    args = parser.parse_args()
    if args.echo:
        echo(args.echo, args.connect)
        return 0
    if args.count:
        count(args.connect, args.count)
        return 0
    report("bus", run(args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
