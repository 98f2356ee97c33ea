"""A service that cannot open the bus says so in one line and exits 2 (no traceback)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.netutil import free_port

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("argv", [["motion"], ["mocap", "--scene", "scenes/soup_demo1.json"],
                                  ["planner", "--scene", "scenes/soup_demo1.json"],
                                  ["record", "-o", "{tmp}/x.mcap"]])
def test_no_router_at_the_endpoint_is_one_line_and_exit_2(argv: list[str], tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nobody listens there
    cmd = [a.format(tmp=tmp_path) for a in argv]
    done = subprocess.run([sys.executable, "-m", "services.cli", *cmd, "--connect", endpoint], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines() if "cannot open the bus" in line]
    assert len(lines) == 1 and endpoint in lines[0], done.stderr
    assert "Traceback" not in done.stderr and " at /" not in lines[0], done.stderr
