"""Run the spilled-pot episode N times; a probe client on the episode's router hears tamp/plan; compare with the log.

ROOT=<checkout> python spill_probe.py N [KEY_EXPR]   (KEY_EXPR: what the probe subscribes to, default tamp/plan)
Run it under `stress-ng --cpu 2`: the loss it looks for (issue 21) shows about 1 run in 5 there.
"""

import os
import subprocess
import sys
from pathlib import Path

ROOT = os.environ.get("ROOT", str(Path(__file__).resolve().parents[3]))
sys.path.insert(0, ROOT)

from services.bus.config import BusOptions, build_config  # noqa: E402
from services.bus.session import Bus, parse_attachment  # noqa: E402
from services.kernel import messages as m  # noqa: E402
from services.recorder.logfile import read_messages  # noqa: E402
from tests.integration.episode import up_argv  # noqa: E402
from tests.netutil import free_port  # noqa: E402


def _plan_seqs(heard: list[str]):
    """A raw-sample callback that notes the sequence number of every PlanMsg."""
    def on_sample(sample) -> None:
        label = parse_attachment(sample.attachment.to_bytes() if sample.attachment is not None else None)
        if str(sample.key_expr) == m.PLAN.key and label is not None:
            heard.append(str(label[1]))
    return on_sample


def main(runs: int, key_expr: str) -> None:
    for i in range(runs):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        log = Path(f"/tmp/spill{i}.mcap")
        proc = subprocess.Popen(up_argv("soup_demo1", log, endpoint, "--event", "step1+10:spill:pot"), cwd=ROOT,
                                text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        heard: list[str] = []
        probe = None
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("tamp up: router up") and probe is None:
                probe = Bus("probe", build_config(BusOptions(connect=[endpoint])))
                probe.subscribe_raw(key_expr, _plan_seqs(heard))
        proc.wait()
        if probe is not None:
            probe.close()
        logged = [str(x.seq) for x in read_messages(log) if x.topic == m.PLAN.key]
        print(i, "rc", proc.returncode, "probe heard plans", heard, "the log has", logged, flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else m.PLAN.key)
