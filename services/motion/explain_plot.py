"""`tamp plan --explain OUT.png`: one row per rejected step, the map and a side view of the arm.

The map (left) shows the world as the planner saw it, where the robot stood, the target (a
star), the best base poses it tried (dots, the arm's line from each) and, in red, the object
of the colliding pair. The side view (right) is the vertical plane of the arm from the best
pose: the band of heights the end effector can reach with the lift's range, the target
point, the arm's sweep and the objects under the arm's line; a point above the band is out
of the lift's range, and says so in the title.
"""

from __future__ import annotations

import math
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from services.kernel import stretch as st  # noqa: E402
from services.kernel.messages import MotionReply  # noqa: E402
from services.kernel.scene import Scene  # noqa: E402
from services.motion.plot import CORRIDOR_HALF_WIDTH_M, _draw_world  # noqa: E402
from services.motion.world_model import cached_world  # noqa: E402

RED = "#d62728"


def _map(ax, scene: Scene, reply: MotionReply, info: dict[str, Any]) -> None:
    """Top-down: world, start, target, best candidates with the arm's line, the colliding object in red."""
    boundary = np.array(scene.environment.boundary + [scene.environment.boundary[0]])
    ax.plot(boundary[:, 0], boundary[:, 1], "k-", lw=1.2)
    derived = cached_world(reply.request.world)  # type: ignore[union-attr]
    _draw_world(ax, derived)
    pair = info.get("pair")
    if pair and pair[1] in derived.geoms:
        xy = np.asarray(derived.geoms[pair[1]].footprint().exterior.coords)
        ax.fill(xy[:, 0], xy[:, 1], color=RED, alpha=0.7, zorder=3, label=f"hit: {pair[1]}")
    x0, y0, _ = info["start"]
    ax.scatter([x0], [y0], marker="X", s=60, color="k", zorder=5, label="robot at the start")
    if info.get("target"):
        tx, ty, _ = info["target"]
        ax.scatter([tx], [ty], marker="*", s=160, color=RED, zorder=6, label=f"target ({info['target_name']})")
    for k, cand in enumerate(info.get("candidates", [])):
        arm = (math.sin(cand["theta"]), -math.cos(cand["theta"]))
        reach = st.GRIPPER_RETRACTED_Y_M + cand["extension_m"]
        ax.scatter([cand["x"]], [cand["y"]], s=30 if k else 60, color="C1", zorder=5,
                   label="best base poses tried" if k == 0 else None)
        ax.plot([cand["x"], cand["x"] + reach * arm[0]], [cand["y"], cand["y"] + reach * arm[1]], "-",
                color="C1", lw=1.6 if k == 0 else 0.6, zorder=5)
    ax.set_aspect("equal")
    ax.set_title(f"{info['step']}: {info['stage']}", fontsize=9)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))


def _obstacles_under_arm(ax, reply: MotionReply, best: dict[str, Any], hit: str | None) -> None:
    """The objects within the corridor of the arm's line from the best pose, at their heights."""
    derived = cached_world(reply.request.world)  # type: ignore[union-attr]
    axis = np.array([math.sin(best["theta"]), -math.cos(best["theta"])])
    normal = np.array([math.cos(best["theta"]), math.sin(best["theta"])])
    origin = np.array([best["x"], best["y"]])
    for name, geom in sorted(derived.geoms.items()):
        if name == reply.request.world.held:  # type: ignore[union-attr]
            continue
        rel = np.asarray(geom.footprint().exterior.coords) - origin
        along, across = rel @ axis, rel @ normal
        if across.min() > CORRIDOR_HALF_WIDTH_M or across.max() < -CORRIDOR_HALF_WIDTH_M or along.max() < 0:
            continue
        colour = RED if name == hit else "#8fb3c9" if geom.is_container else "#c9b18f"
        ax.add_patch(Rectangle((along.min(), geom.bottom_z()), along.max() - along.min(),
                               geom.top_z() - geom.bottom_z(), fc=colour, ec="k", lw=0.6, alpha=0.6))
        ax.annotate(name, ((along.min() + along.max()) / 2, geom.top_z()), fontsize=6, ha="center", va="bottom")


def _side(ax, reply: MotionReply, info: dict[str, Any]) -> None:
    """The arm's plane from the best pose: reachable heights, the target, the sweep, the obstacles."""
    tip = np.array(info.get("tip_offset_m", [0.0, 0.0, 0.0]))
    low = st.LIFT_MIN_M + st.GRIPPER_Z_OFFSET_M + tip[2]
    high = st.LIFT_MAX_M + st.GRIPPER_Z_OFFSET_M + tip[2]
    ax.axhspan(low, high, color="#e6f2e6", zorder=0, label="end effector heights the lift reaches")
    ax.axhline(high, color="green", lw=1, ls="--")
    cands = info.get("candidates", [])
    if not cands or not info.get("target"):
        ax.set_title(info["reason"][:90], fontsize=7)
        return
    best = cands[0]
    _obstacles_under_arm(ax, reply, best, (info.get("pair") or [None, None])[1])
    target_along = math.hypot(info["target"][0] - best["x"], info["target"][1] - best["y"])
    ax.scatter([target_along], [info["target"][2]], marker="*", s=160, color=RED, zorder=6, label="target point")
    pts = np.array([[st.GRIPPER_RETRACTED_Y_M + d - tip[1], z + st.GRIPPER_Z_OFFSET_M + tip[2]]
                    for z, d in info["sweep"]])
    ax.plot(pts[:, 0], pts[:, 1], "-o", color="C1", ms=3, lw=1.4, label="arm sweep (end effector)")
    limit = info.get("limit")
    title = info["reason"][:90]
    if limit and limit["joint"] == "lift" and limit.get("needed_m") is not None:
        above = limit["needed_m"] > st.LIFT_MAX_M
        title = (f"needs lift {limit['needed_m']:.2f} m, {'above' if above else 'below'} the lift's range "
                 f"[{limit['range_m'][0]:.2f}, {limit['range_m'][1]:.2f}] m")
    ax.set_xlim(0.0, max(target_along, float(pts[:, 0].max())) + 0.3)
    ax.set_ylim(0.0, max(high, info["target"][2]) + 0.25)
    ax.set_xlabel("distance along the arm from the best base pose (m)")
    ax.set_ylabel("height (m)")
    ax.set_title(title, fontsize=7)
    ax.legend(fontsize=6, loc="lower right")


def plot_explain(scene: Scene, rejected: list[tuple[MotionReply, dict[str, Any]]], out_png: str) -> None:
    """Write OUT.png: for every rejected step its map and its side view (a note if none was rejected)."""
    rows = max(len(rejected), 1)
    fig, axes = plt.subplots(rows, 2, figsize=(14, 5.5 * rows), squeeze=False,
                             gridspec_kw={"width_ratios": [1.3, 1]})
    for (map_ax, side_ax), (reply, info) in zip(axes, rejected, strict=False):
        _map(map_ax, scene, reply, info)
        _side(side_ax, reply, info)
    if not rejected:
        axes[0][0].text(0.5, 0.5, "no step was rejected", ha="center", va="center")
    fig.suptitle(f"rejected steps: {scene.name}")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
