"""Point stretch_body at a fleet configuration the tests write, before anything imports it.

stretch_body reads ``$HELLO_FLEET_PATH/$HELLO_FLEET_ID`` once, when stretch_body.robot_params is
first imported, so this runs at collection; subprocesses the tests start inherit the variables.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

from tests.robot_bridge.stretch_fleet import use_fleet

_FLEET_ROOT = Path(tempfile.mkdtemp(prefix="tamp-stretch-fleet-"))
atexit.register(shutil.rmtree, _FLEET_ROOT, ignore_errors=True)
use_fleet(_FLEET_ROOT)
