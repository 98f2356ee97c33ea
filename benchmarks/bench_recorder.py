"""Recorder throughput with zero loss, against the raw mcap Writer in the same run.

One process publishes N small messages as fast as it can over Zenoh, through a
router, into a real `tamp record` process; the file is then counted. The
baseline writes the same payloads with mcap's Writer in-process (no bus, no
validation), so the ratio says what the bus and the recorder's checks cost.
Target: >= 40,000 msg/s with no message lost (issue 16).

    python benchmarks/bench_recorder.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from services.bench import free_port, report, standalone_arguments
from services.bus.config import BusOptions, build_config
from services.bus.router import router_config, run_router
from services.bus.session import Bus
from services.kernel import messages as m
from services.recorder.logfile import LogReader

REPO = Path(__file__).resolve().parents[1]
TARGET_MSG_S = 40_000
MARKER = "bench-end"
KEY = m.log_key("bench")


def _payloads(n: int) -> list[bytes]:
    out = []
    for i in range(n):
        msg = m.LogRecord(level="info", text=f"message {i}")
        msg.header = m.Header(sender="bench", seq=i, stamp_ns=i)
        out.append(m.encode(msg))
    return out


def raw_writer_rate(n: int) -> float:
    """Messages per second of mcap's Writer alone, same payloads, in memory."""
    payloads = _payloads(n)
    start = time.perf_counter()
    writer = Writer(io.BytesIO(), compression=CompressionType.LZ4)
    writer.start()
    schema_json = json.dumps(m.json_schema(m.LogRecord)).encode()
    schema = writer.register_schema("tamp.LogRecord", "jsonschema", schema_json)
    channel = writer.register_channel(KEY, "json", schema, {"sender": "bench"})
    for i, data in enumerate(payloads):
        writer.add_message(channel, i, data, i, i)
    writer.finish()
    return n / (time.perf_counter() - start)


def publish(n: int, endpoint: str) -> None:
    """The publishing process: wait for the recorder, send n messages and a marker, print the start time."""
    bus = Bus("bench", build_config(BusOptions(connect=[endpoint])))
    try:
        missing = bus.wait_for_services({"recorder"}, timeout_s=20)
        if missing:
            raise SystemExit("recorder not alive")
        start_ns = time.time_ns()
        for i in range(n):
            bus.publish(m.LOG, m.LogRecord(level="info", text=f"message {i}"), key=KEY)
        bus.publish(m.LOG, m.LogRecord(level="info", text=MARKER), key=KEY)
        print(start_ns, flush=True)
    finally:
        bus.close()


def _wait_for_router(endpoint: str, timeout_s: float = 20.0) -> None:
    """Until a client can connect (the router thread binds its port asynchronously)."""
    import zenoh

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            Bus("probe", build_config(BusOptions(connect=[endpoint]))).close()
            return
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class MarkerWatch:
    """Whether the marker has reached the file, reading only what was appended since the last look.

    The recorder closes a chunk every half second; reading the whole file each time (tens of
    thousands of messages, decompressed) took the benchmark a second or two of CPU on the same two
    cores as the recorder it measures. Here each complete MCAP record is read once: a chunk is
    decompressed and searched for the marker's bytes, a message record searched as it is.
    """

    MAGIC = b"\x89MCAP0\r\n"
    CHUNK, MESSAGE = 0x06, 0x05

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = len(self.MAGIC)
        self.seen = False

    def __call__(self) -> bool:
        if self.seen:
            return True
        try:
            with self.path.open("rb") as f:
                f.seek(self.offset)
                data = f.read()
        except FileNotFoundError:
            return False
        at = 0
        while len(data) - at >= 9:
            opcode, length = data[at], int.from_bytes(data[at + 1:at + 9], "little")
            end = at + 9 + length
            if end > len(data):
                break  # being written: look again next time from this record
            content = data[at + 9:end]
            if opcode == self.CHUNK:
                content = self._chunk_records(content)
            if opcode in (self.CHUNK, self.MESSAGE) and MARKER.encode() in content:
                self.seen = True
            at = end
        self.offset += at
        return self.seen

    @staticmethod
    def _chunk_records(content: bytes) -> bytes:
        """The records of a chunk: after start, end, uncompressed size and crc, the compression, the records."""
        at = 8 + 8 + 8 + 4
        name_len = int.from_bytes(content[at:at + 4], "little")
        compression = content[at + 4:at + 4 + name_len].decode()
        at += 4 + name_len
        size = int.from_bytes(content[at:at + 8], "little")
        records = content[at + 8:at + 8 + size]
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(records)
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompress(records)
        return records


def recorder_rate(n: int) -> dict[str, float]:
    """Publish n messages through a router into `tamp record`; rates and what the file holds."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    router = threading.Thread(target=run_router, args=(router_config([endpoint]), stop), daemon=True)
    router.start()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        _wait_for_router(endpoint)
        recorder = subprocess.Popen(
            [sys.executable, "-m", "services.cli", "record", "-o", str(out), "-e", endpoint],
            cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
        try:
            pub = subprocess.run([sys.executable, __file__, "--publish", str(n), endpoint], cwd=REPO, env=env,
                                 capture_output=True, text=True, timeout=600)
            if pub.returncode != 0:
                raise RuntimeError(f"publisher failed: {pub.stderr}")
            start_ns = int(pub.stdout.split()[-1])
            deadline = time.monotonic() + 120
            holds_marker = MarkerWatch(out)
            while not holds_marker() and time.monotonic() < deadline:
                time.sleep(0.1)
            seen_ns = time.time_ns()
        finally:
            recorder.send_signal(signal.SIGTERM)
            recorder.communicate(timeout=120)
            stop.set()
        logged = [x for x in LogReader(out, tolerant=False).messages() if x.topic == KEY]
    count = len({x.seq for x in logged if MARKER.encode() not in x.data})
    receive_s = max(1e-9, (logged[-1].log_time_ns - logged[0].log_time_ns) / 1e9)
    return {"end_to_end": n / ((seen_ns - start_ns) / 1e9), "receive": len(logged) / receive_s,
            "written": count, "lost": n - count}


def run(quick: bool = False) -> list[dict]:
    """Rows {name, value, unit, baseline, ratio} of the recorder benchmark."""
    n = 5_000 if quick else 50_000
    baseline = raw_writer_rate(n)
    result = recorder_rate(n)
    return [
        {"name": "recorder_end_to_end", "value": result["end_to_end"], "unit": "msg/s", "baseline": baseline,
         "ratio": result["end_to_end"] / baseline},
        {"name": "recorder_receive", "value": result["receive"], "unit": "msg/s", "baseline": baseline,
         "ratio": result["receive"] / baseline},
        {"name": "recorder_lost", "value": result["lost"], "unit": "messages", "baseline": 0,
         "ratio": result["lost"] / n},
        {"name": "recorder_vs_target", "value": result["end_to_end"], "unit": "msg/s",
         "baseline": TARGET_MSG_S, "ratio": result["end_to_end"] / TARGET_MSG_S},
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    standalone_arguments(parser, "5,000 messages instead of 50,000")
    parser.add_argument("--publish", nargs=2, metavar=("N", "ENDPOINT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        publish(int(args.publish[0]), args.publish[1])
        return 0
    rows = run(quick=args.quick)
    report("recorder", rows, args.json)
    lost = rows[2]["value"]
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
