"""A digest of everything mocap publishes for a log's inputs: old and new code must give the same one.

ROOT=<checkout> python mocap_digest.py LOG.mcap
It replays the log's sim truth and robot states through that checkout's SimMocap and MocapPipeline, encodes
every message as the bus would (header: sender, seq, stamp) and hashes topic and bytes; it prints the digest
and the time per frame. Run it with two checkouts on the same logs to show a change kept mocap's outputs.
"""

import contextlib
import hashlib
import os
import sys
import time
from pathlib import Path

ROOT = os.environ.get("ROOT", str(Path(__file__).resolve().parents[3]))
sys.path.insert(0, ROOT)

from services.kernel import messages as m  # noqa: E402
from services.mocap.pipeline import MocapPipeline  # noqa: E402
from services.mocap.sim_source import SimMocap  # noqa: E402
from services.recorder.logfile import decode_logged, read_messages  # noqa: E402


class HashingBus:
    """Stands in for the Bus: fills headers as it does and hashes what would be put."""

    def __init__(self) -> None:
        self.n = 0
        self.digest = hashlib.sha256()

    def publish(self, topic, msg, *, key=None, stamp_ns=None):
        msg.header = m.Header(sender="mocap", seq=self.n, stamp_ns=stamp_ns or 0)
        self.digest.update((key or topic.key).encode() + m.encode(msg))
        self.n += 1
        return msg

    def publish_raw(self, key, payload, *, encoding="", stamp_ns=None):
        self.n += 1
        self.digest.update(key.encode() + payload)

    def batch(self):
        """Bus.batch (mocap sends a truth sample's output as one burst since 33c6ed7); the digest is the same."""
        return contextlib.nullcontext()


def main(log: str) -> None:
    inputs, scene = [], None
    for logged in read_messages(log):
        if logged.topic in (m.SIM_TRUTH.key, m.ROBOT_STATE.key):
            inputs.append((logged.topic, decode_logged(logged)))
        elif logged.topic == m.SCENE.key and scene is None:
            scene = decode_logged(logged).scene
    started = time.perf_counter()
    bus = HashingBus()
    pipeline = MocapPipeline(bus, scene)
    sim = SimMocap(drops=pipeline.drops)
    for key, msg in inputs:
        if key == m.SIM_TRUTH.key:
            pipeline.on_sim_output(*sim.push(msg))
        else:
            pipeline.on_robot_state(msg)
    elapsed = time.perf_counter() - started
    print("digest", bus.digest.hexdigest()[:16])
    print(f"{len(inputs)} inputs, {pipeline.frames_published} frames, {bus.n} published, {elapsed:.2f} s, "
          f"{elapsed / max(1, pipeline.frames_published) * 1e6:.0f} us/frame")


if __name__ == "__main__":
    main(sys.argv[1])
