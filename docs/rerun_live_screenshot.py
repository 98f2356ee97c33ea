"""Screenshot the live Rerun view while an episode runs, without a display.

How docs/rerun_live.png is made (`--help` shows the command): a headless Rerun Viewer (offscreen;
on a machine without a GPU it needs Mesa's lavapipe, Debian package ``mesa-vulkan-drivers``) is
spawned, `tamp up SCENE` runs the episode, and `tamp view --live --url` streams the bus into that
viewer, joining once the router listens (it catches up on what it missed). When the episode reaches
step ``--step`` the viewer's window is saved as a PNG, live: no .rrd file is involved. Nothing is
fetched from the network.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _tamp(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _follow(proc: subprocess.Popen, lines: list[str]) -> None:
    for line in proc.stdout:
        lines.append(line.rstrip("\n"))


def _wait(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"rerun_live_screenshot: no {what} after {timeout_s:.0f} s")
        time.sleep(0.2)


def live_screenshot(scene: Path, png: Path, step: int, speed: float, settle_s: float, viewer_port: int,
                    bus_port: int) -> None:
    """Run ``scene``, stream it live into a headless viewer, save the window at plan step ``step``."""
    import rerun_cli
    from rerun.experimental import ViewerClient

    from services.bench import free_port

    bus_port = bus_port or free_port()
    endpoint = f"tcp/127.0.0.1:{bus_port}"
    viewer = ViewerClient.spawn(headless=True, port=viewer_port, hide_welcome_screen=True,
                                executable_path=str(Path(rerun_cli.__file__).parent / "rerun"))
    up_lines: list[str] = []
    view_lines: list[str] = []
    log = png.with_suffix(".mcap")
    up = _tamp("up", str(scene), "--speed", str(speed), "--log", str(log), "--listen", endpoint)
    view = None
    try:
        threading.Thread(target=_follow, args=(up, up_lines), daemon=True).start()
        _wait(lambda: any("router up" in line for line in up_lines), 120, "router")
        view = _tamp("view", "--live", "--connect", endpoint, "--url", f"rerun+http://127.0.0.1:{viewer_port}/proxy")
        threading.Thread(target=_follow, args=(view, view_lines), daemon=True).start()
        _wait(lambda: any("tamp view: live" in line for line in view_lines), 120, "live view")
        _wait(lambda: any(f"[{step}/" in line for line in up_lines), 600, f"step {step}")
        time.sleep(settle_s)  # the step under way, and a few frames for the software renderer
        viewer.save_screenshot(str(png.resolve()))
        _wait(png.exists, 60, "screenshot")
    finally:
        for proc in (view, up):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(60)
                except subprocess.TimeoutExpired:
                    proc.kill()
        viewer.quit()
        log.unlink(missing_ok=True)
    print("\n".join(view_lines[-2:]), file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=(
        "e.g. python docs/rerun_live_screenshot.py scenes/soup_demo1.json /tmp/live/full.png --step 5 && "
        "pngquant --quality 60-85 --output docs/rerun_live.png /tmp/live/full.png"))
    parser.add_argument("scene", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--step", type=int, default=5, help="save the window once this plan step runs (from 1)")
    parser.add_argument("--speed", type=float, default=1.0, help="simulated time speed of the episode")
    parser.add_argument("--settle", type=float, default=4.0, help="seconds into the step to wait")
    parser.add_argument("--port", type=int, default=9899, help="the headless viewer's gRPC port")
    parser.add_argument("--bus-port", type=int, default=0, help="the episode's router port (0: a free one)")
    args = parser.parse_args(argv)
    if not args.scene.is_file():
        print(f"rerun_live_screenshot: {args.scene}: no such file", file=sys.stderr)
        return 2
    args.png.parent.mkdir(parents=True, exist_ok=True)
    args.png.unlink(missing_ok=True)
    live_screenshot(args.scene, args.png, args.step, args.speed, args.settle, args.port, args.bus_port)
    print(f"rerun_live_screenshot: wrote {args.png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
