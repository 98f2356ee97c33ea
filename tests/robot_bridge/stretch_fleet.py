"""The real stretch_body on emulated hardware: a fleet directory, and the transport stubs plugged in under it.

stretch_body reads its robot's configuration from ``$HELLO_FLEET_PATH/$HELLO_FLEET_ID`` when
``stretch_body.robot_params`` is first imported, so ``use_fleet`` must run before that (the
package's conftest does it). The configuration is the package's own SE3 template: every
speed, range and gain the tests see is stretch_body's.

What is stubbed, and why each is below stretch_body's classes:
- ``aioserial.AioSerial``: the USB serial device (see stretch_firmware.SerialPort);
- ``dynamixel_sdk``'s PortHandler, PacketHandler and GroupSyncRead: the servo bus;
- ``cv2`` and ``pyrealsense2``: camera libraries that ``stretch_body.hello_utils`` imports at
  the top and no class used here calls; they need system libraries or a camera, so they are
  empty modules when not installed;
- the body lock file stretch_body keeps in /tmp moves into the fleet directory, so parallel
  test runs on one machine do not take each other's robot;
- ``stretch_body.transport``'s ``time.sleep``: the transport waits 0.1 s before each RPC of a
  device's shutdown for a real port's late bytes to land; on emulated ports that time passes in
  the hardware's simulated time (``HardwareTime``), not the wall's (0.4 s per robot closed).
"""

from __future__ import annotations

import os
import sys
import time
import types
from pathlib import Path

import yaml

FLEET_ID = "stretch-se3-0000"
USER_PARAMS = {"robot": {"use_asyncio": 0, "use_collision_manager": 0}}
"""use_asyncio 0: stretch_body's synchronous transport path (the asyncio one needs a real serial port's
async API); the collision manager is off as on a new SE3 (it loads meshes in a subprocess)."""


def use_fleet(root: Path) -> None:
    """Write an SE3 fleet configuration under root and point stretch_body at it."""
    from stretch_body import robot_params_SE3

    fleet = root / FLEET_ID
    (fleet / "log" / "stretch_body_logger").mkdir(parents=True, exist_ok=True)
    (fleet / "stretch_configuration_params.yaml").write_text(yaml.dump(robot_params_SE3.configuration_params_template))
    (fleet / "stretch_user_params.yaml").write_text(yaml.dump(USER_PARAMS))
    os.environ["HELLO_FLEET_PATH"] = str(root)
    os.environ["HELLO_FLEET_ID"] = FLEET_ID


class HardwareTime:
    """``time`` as stretch_body's transport sees it: the clocks are the wall's, a sleep is the hardware's."""

    def __getattr__(self, name: str) -> object:
        return getattr(time, name)

    @staticmethod
    def sleep(seconds: float) -> None:
        from tests.robot_bridge.stretch_firmware import Hardware

        if Hardware.current is not None:
            Hardware.current.advance(seconds)


def install(hardware: object) -> None:
    """Plug the emulated hardware in under stretch_body (idempotent; the latest hardware wins)."""
    import aioserial
    import dynamixel_sdk.group_sync_read as gsr
    import dynamixel_sdk.packet_handler as pch
    import dynamixel_sdk.port_handler as prh

    from tests.robot_bridge import stretch_firmware as fw

    for name in ("cv2", "pyrealsense2"):
        if name not in sys.modules:
            try:
                __import__(name)
            except ImportError:
                sys.modules[name] = types.ModuleType(name)
    aioserial.AioSerial = fw.SerialPort
    prh.PortHandler = fw.DxlPortHandler
    pch.PacketHandler = fw.DxlPacketHandler
    gsr.GroupSyncRead = fw.DxlGroupSyncRead
    from stretch_body import hello_utils, transport

    transport.time = HardwareTime()  # type: ignore[assignment]

    lock = Path(os.environ["HELLO_FLEET_PATH"]) / "stretch_body_robot_pid.txt"
    hello_utils.BODY_FILE, hello_utils.BODY_FILELOCK = str(lock), f"{lock}.lock"
    fw.Hardware.current = hardware  # type: ignore[assignment]
