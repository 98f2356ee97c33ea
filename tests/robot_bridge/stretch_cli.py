"""``python -m tests.robot_bridge.stretch_cli ARGS``: the ``tamp`` CLI with stretch_body on emulated hardware.

The hardware's state comes from STRETCH_EMULATION (e.g. ``homed=0,runstop=1,voltage_v=10.1``), so a
test can run ``tamp bridge --backend stretch --check`` as a user would, on a robot that is not there.

STRETCH_COLLISION_SAYS=TEXT makes stretch_body's collision-manager child print TEXT when it is stopped. The
real child printed "Unable to load URDF ..." once in a full suite, after the check's verdict: stopped in the
middle of loading its meshes (about 2 s), its SIGTERM handler raises SystemExit there, and trimesh and
pycollada catch BaseException in places, so the load can end in the ValueError that message reports.
"""

from __future__ import annotations

import os
import signal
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


def collision_child_says(text: str) -> None:
    """Wrap the SIGTERM handler stretch_body's collision child installs so that it prints ``text`` first."""
    real = signal.signal

    def installing(sig: int, handler: object) -> object:
        if sig == signal.SIGTERM and callable(handler) and \
                getattr(handler, "__module__", "") == "stretch_body.robot_collision":
            def saying(*args: object) -> None:
                print(text)
                handler(*args)
            return real(sig, saying)
        return real(sig, handler)  # type: ignore[arg-type]

    signal.signal = installing  # type: ignore[assignment]


if __name__ == "__main__":
    if os.environ.get("STRETCH_COLLISION_SAYS"):
        collision_child_says(os.environ["STRETCH_COLLISION_SAYS"])
    install(hardware_from_env(os.environ.get("STRETCH_EMULATION", "")))
    sys.exit(main(sys.argv[1:]))
