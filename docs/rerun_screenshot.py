"""Screenshot a `tamp view --save` recording at a chosen sim time, without a display.

How docs/rerun_demo1.png is made (`--help` shows the commands):
a headless Rerun Viewer (it renders offscreen; on a machine without a GPU it needs Mesa's
lavapipe, Debian package ``mesa-vulkan-drivers``) opens the .rrd, the time cursor is moved
to ``--at`` seconds of the ``sim_time`` timeline and paused, and the whole viewer window
is saved as a PNG. Nothing is fetched from the network.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def screenshot(rrd: Path, png: Path, at_s: float | None, port: int, timeout_s: float = 60.0) -> None:
    """Open ``rrd`` in a headless viewer, seek to ``at_s`` (None: where it opens) and save it as ``png``."""
    import rerun_cli
    from rerun.experimental import ViewerClient

    viewer = ViewerClient.spawn(headless=True, port=port, hide_welcome_screen=True,
                                executable_path=str(Path(rerun_cli.__file__).parent / "rerun"))
    try:
        viewer.open(str(rrd.resolve()))
        deadline = time.monotonic() + timeout_s
        while viewer.get_state().loading:  # the viewer answers before the file is fully loaded
            if time.monotonic() > deadline:
                raise TimeoutError(f"{rrd}: still loading after {timeout_s} s")
            time.sleep(0.5)
        if at_s is not None:
            viewer.set_time("sim_time", duration=at_s, play_state="paused")
        time.sleep(2.0)  # a few frames for the software renderer to draw the new time
        viewer.save_screenshot(str(png.resolve()))
        deadline = time.monotonic() + timeout_s
        while not png.exists():  # the viewer writes the file after answering
            if time.monotonic() > deadline:
                raise TimeoutError(f"{png}: not written after {timeout_s} s")
            time.sleep(0.2)
        for view in viewer.get_state().views:
            for report in view.reports:
                print(f"view {view.name}: {report}", file=sys.stderr)
    finally:
        viewer.quit()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=(
        "e.g. tamp up scenes/soup_demo1.json --speed 0 --log /tmp/d1/d1.mcap && "
        "tamp view /tmp/d1/d1.mcap --save /tmp/d1/d1.rrd && "
        "python docs/rerun_screenshot.py /tmp/d1/d1.rrd /tmp/d1/full.png --at 69.5 && "
        "pngquant --quality 60-85 --output docs/rerun_demo1.png /tmp/d1/full.png"))
    parser.add_argument("rrd", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--at", type=float, help="sim time to show, s (default: where the viewer opens)")
    parser.add_argument("--port", type=int, default=9899, help="the headless viewer's gRPC port")
    args = parser.parse_args(argv)
    if not args.rrd.is_file():
        print(f"rerun_screenshot: {args.rrd}: no such file", file=sys.stderr)
        return 2
    args.png.unlink(missing_ok=True)
    screenshot(args.rrd, args.png, args.at, args.port)
    print(f"rerun_screenshot: wrote {args.png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
