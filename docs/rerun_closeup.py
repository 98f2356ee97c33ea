"""A close-up screenshot of the Stretch in `tamp view`'s recording of a log, at a chosen sim time.

How docs/rerun_urdf_stretch.png and docs/rerun_collision.png are made (`--help` shows the
commands): the log becomes a Rerun recording exactly as `tamp view --save` makes it, but
with the camera of the 3-D view put near the robot where the log has it at ``--at``;
docs/rerun_screenshot.py then renders it headless and saves the window.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs"))


def robot_at(messages: list, at_s: float):
    """The last logged robot state at or before ``at_s``."""
    from services.kernel import messages as m

    state = None
    for logged in messages:
        if logged.topic == m.ROBOT_STATE.key and logged.publish_time_ns <= at_s * 1e9:
            state = m.decode(logged.data, m.RobotState)
    if state is None:
        raise SystemExit(f"rerun_closeup: no robot state before {at_s} s")
    return state


def closeup_rrd(log: Path, rrd: Path, at_s: float, distance_m: float, bearing_rad: float | None) -> None:
    import rerun as rr
    import rerun.blueprint as rrb

    from services.replay import view_drawing as drawing
    from services.replay.audit import log_scene
    from services.replay.replayer import load_log
    from services.replay.view import build_view

    loaded = load_log(str(log), prog="rerun_closeup")
    if loaded is None:
        raise SystemExit(2)
    messages, _ = loaded
    base = robot_at(messages, at_s).base
    # from the robot's left front by default: the arm (base -y) and the mast both in sight
    bearing = base.theta + math.radians(60.0) if bearing_rad is None else bearing_rad
    eye = rrb.EyeControls3D(kind="orbital", look_target=(base.x, base.y, 0.6), eye_up=(0.0, 0.0, 1.0),
                            position=(base.x + distance_m * math.cos(bearing),
                                      base.y + distance_m * math.sin(bearing), 1.5))
    rec = rr.RecordingStream(drawing.APP_ID)
    rec.save(str(rrd), default_blueprint=drawing.blueprint(log_scene(messages), eye=eye))
    build_view(messages, rec)
    rec.flush()
    rec.disconnect()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=(
        "e.g. tamp up scenes/soup_demo1.json --speed 0 --log /tmp/d1/d1.mcap && "
        "python docs/rerun_closeup.py /tmp/d1/d1.mcap /tmp/d1/urdf.png --at 69.5 && "
        "pngquant --quality 60-85 --output docs/rerun_urdf_stretch.png /tmp/d1/urdf.png"))
    parser.add_argument("log", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--at", type=float, required=True, help="sim time to show, s")
    parser.add_argument("--distance", type=float, default=1.6, help="camera distance from the robot, m")
    parser.add_argument("--bearing-deg", type=float, help="camera direction from the robot, world degrees")
    parser.add_argument("--port", type=int, default=9899, help="the headless viewer's gRPC port")
    args = parser.parse_args(argv)
    from rerun_screenshot import screenshot

    rrd = args.png.with_suffix(".rrd")
    bearing = None if args.bearing_deg is None else math.radians(args.bearing_deg)
    closeup_rrd(args.log, rrd, args.at, args.distance, bearing)
    args.png.unlink(missing_ok=True)
    screenshot(rrd, args.png, args.at, args.port)
    print(f"rerun_closeup: wrote {args.png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
