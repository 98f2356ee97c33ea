"""``python -m tests.robot_bridge.stretch_cli ARGS``: the ``tamp`` CLI with stretch_body on emulated hardware.

The hardware's state comes from STRETCH_EMULATION (e.g. ``homed=0,runstop=1,voltage_v=10.1``), so a
test can run ``tamp bridge --backend stretch --check`` as a user would, on a robot that is not there.
"""

from __future__ import annotations

import os
import sys

from services.cli import main
from tests.robot_bridge.stretch_firmware import Hardware
from tests.robot_bridge.stretch_fleet import install


def hardware_from_env(text: str) -> Hardware:
    knobs: dict[str, float] = {}
    for item in filter(None, text.split(",")):
        key, value = item.split("=")
        knobs[key] = float(value)
    return Hardware(homed=bool(knobs.get("homed", 1)), runstop=bool(knobs.get("runstop", 0)),
                    voltage_v=knobs.get("voltage_v", 12.4))


if __name__ == "__main__":
    install(hardware_from_env(os.environ.get("STRETCH_EMULATION", "")))
    sys.exit(main(sys.argv[1:]))
