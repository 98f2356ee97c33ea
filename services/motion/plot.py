"""Pictures of motion plans: a top-down map and a side view of every arm motion (matplotlib, Agg).

The top-down view shows what the planner reasoned on (boundary, footprints, the
free-space alley, its roadmap, the sampled base poses) and what it chose (each step's
base path in its own colour, the final heading as an arrow). The side views show each
arm motion in the arm's own coordinates: lift z against extension d, with the
obstacles under the arm's line drawn at their heights.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from services.kernel import stretch as st  # noqa: E402
from services.kernel.messages import MotionReply  # noqa: E402
from services.kernel.scene import Scene  # noqa: E402
from services.motion.snapshot import Snapshot  # noqa: E402
from services.motion.world_model import cached_world  # noqa: E402

CORRIDOR_HALF_WIDTH_M = 0.15
"""Objects within this distance of the arm's line appear in its side view."""


def _polys(geom) -> list[shapely.Polygon]:
    if isinstance(geom, shapely.Polygon):
        return [] if geom.is_empty else [geom]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, shapely.Polygon)]


def _top_down(ax, scene: Scene, replies: list[MotionReply]) -> None:
    """The map: boundary, alley, roadmap, objects, sampled base poses, and each step's base path."""
    boundary = np.array(scene.environment.boundary + [scene.environment.boundary[0]])
    ax.plot(boundary[:, 0], boundary[:, 1], "k-", lw=1.5, label="environment boundary")
    first = next((r for r in replies if r.request is not None), None)
    if first is not None:
        _draw_world(ax, cached_world(first.request.world))
    samples = [s for r in replies for s in r.samples]
    if samples:
        pts = np.array(samples)
        ax.scatter(pts[:, 0], pts[:, 1], s=6, c="grey", marker="x", zorder=3, label="sampled base poses")
    colours = plt.get_cmap("tab10")
    for i, reply in enumerate(replies):
        _draw_base_path(ax, i, reply, colours(i % 10))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("top-down: base paths (arrows: final heading, dotted: arm direction)")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))


def _draw_world(ax, derived) -> None:
    """The free-space alley (holes white), the visibility roadmap, and every object's footprint, named."""
    for i, poly in enumerate(_polys(derived.free_space)):
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)
            ax.fill(xy[:, 0], xy[:, 1], color="#cfe8cf", alpha=0.5 if ring is poly.exterior else 1.0,
                    label="free-space alley" if i == 0 and ring is poly.exterior else None, zorder=0)
        for ring in poly.interiors:
            xy = np.asarray(ring.coords)
            ax.fill(xy[:, 0], xy[:, 1], color="white", zorder=0)
    for k, (a, b) in enumerate(derived.roadmap.edges):
        ax.plot([a[0], b[0]], [a[1], b[1]], color="#9ab", lw=0.4, zorder=1,
                label="visibility roadmap" if k == 0 else None)
    for name, geom in sorted(derived.geoms.items()):
        xy = np.asarray(geom.footprint().exterior.coords)
        ax.fill(xy[:, 0], xy[:, 1], color="#c9b18f" if not geom.is_container else "#8fb3c9", ec="k", lw=0.8,
                zorder=2)
        c = geom.footprint().centroid
        ax.annotate(name, (c.x, c.y), xytext=(0, 6 if geom.is_container or geom.obj.affordances else -6),
                    textcoords="offset points", fontsize=7, ha="center", va="center", zorder=6)


def _draw_base_path(ax, index: int, reply: MotionReply, colour) -> None:
    """One step's base path, its final heading (arrow) and arm direction (dotted); an X where it failed."""
    base = reply.trajectory.base
    if len(base) >= 1:
        xy = np.array([(b[0], b[1]) for b in base])
        ax.plot(xy[:, 0], xy[:, 1], "-o", color=colour, ms=3, lw=1.8, zorder=4,
                label=f"{index + 1}: {reply.step}" + ("" if reply.feasible else f" [{reply.stage}]"))
    end = reply.end_robot
    if end is not None and len(base) >= 1:
        ax.annotate("", xy=(end.x + 0.25 * math.cos(end.theta), end.y + 0.25 * math.sin(end.theta)),
                    xytext=(end.x, end.y), arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5}, zorder=5)
        arm_dir = (math.sin(end.theta), -math.cos(end.theta))
        ax.plot([end.x, end.x + 0.35 * arm_dir[0]], [end.y, end.y + 0.35 * arm_dir[1]], ":", color=colour, lw=1,
                zorder=5)
        ax.annotate(str(index + 1), (end.x, end.y), xytext=(4, 4), textcoords="offset points", color=colour,
                    fontsize=9, weight="bold", zorder=6)
    elif not reply.feasible and reply.request is not None:
        rb = reply.request.world.robot
        ax.scatter([rb.x], [rb.y], marker="X", s=60, color=colour, zorder=5)
    if reply.moved and reply.request is not None:
        _draw_moved(ax, reply, colour)


def _draw_moved(ax, reply: MotionReply, colour) -> None:
    """What a push slid: the object's footprint where it ends (dashed) and an arrow from where it was."""
    assert reply.request is not None
    before = cached_world(reply.request.world).geoms
    for obj in reply.moved:
        geom = before.get(obj.name)
        if geom is None:
            continue
        start = np.asarray(geom.footprint().exterior.coords)
        shift = np.asarray(obj.pose.position[:2]) - geom.transform[:2, 3]
        end = start + shift
        ax.plot(end[:, 0], end[:, 1], "--", color=colour, lw=1.2, zorder=6,
                label=f"{obj.name} after step {reply.step}")
        c = start.mean(axis=0)
        ax.annotate("", xy=tuple(c + shift), xytext=tuple(c),
                    arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.2}, zorder=6)


def _side_view(ax, reply: MotionReply, index: int) -> None:
    """Arm motion in the vertical plane of the arm: distance along the arm's line against height."""
    traj = reply.trajectory
    end = reply.end_robot
    if reply.request is None or end is None:
        return
    start = reply.request.world.arm
    configs = [(start.lift_m, start.extension_m), *traj.pre_arm, *traj.arm]
    derived = cached_world(reply.request.world)
    tip = np.zeros(3)
    releasing = reply.step.kind == "ungrip"
    if reply.request.world.held is not None and reply.request.world.held_loc is not None and not releasing:
        carried = Snapshot(reply.request, derived).carried()  # the same tool tip the planner uses
        tip = carried.tip_m if carried is not None else tip
    axis = np.array([math.sin(end.theta), -math.cos(end.theta)])
    normal = np.array([math.cos(end.theta), math.sin(end.theta)])
    origin = np.array([end.x, end.y])
    for name, geom in sorted(derived.geoms.items()):
        if name == reply.request.world.held:
            continue
        rel = np.asarray(geom.footprint().exterior.coords) - origin
        along, across = rel @ axis, rel @ normal
        if across.min() > CORRIDOR_HALF_WIDTH_M or across.max() < -CORRIDOR_HALF_WIDTH_M or along.max() < 0:
            continue
        colour = "#8fb3c9" if geom.is_container else "#c9b18f"
        ax.add_patch(
            Rectangle(
                (along.min(), geom.bottom_z()),
                along.max() - along.min(),
                geom.top_z() - geom.bottom_z(),
                fc=colour,
                ec="k",
                lw=0.6,
                alpha=0.6,
            )
        )
        ax.annotate(
            name, ((along.min() + along.max()) / 2, geom.top_z()), fontsize=6, ha="center", va="bottom"
        )
    grip = np.array([[-st.gripper_in_base(z, d)[1], st.gripper_in_base(z, d)[2]] for z, d in configs])
    ee = grip + np.array([-tip[1], tip[2]])
    ax.plot(grip[:, 0], grip[:, 1], "--", color="grey", lw=1, label="gripper")
    ax.plot(ee[:, 0], ee[:, 1], "-o", ms=3, color="C0", label="end effector" if tip.any() else "gripper = EE")
    ax.plot([ee[-1, 0]], [ee[-1, 1]], "r*", ms=10, label="goal")
    reach = st.GRIPPER_RETRACTED_Y_M + st.ARM_MAX_M - tip[1]
    ax.axvline(reach, color="#bbb", lw=0.8, ls=":")
    ax.set_xlim(0.0, max(reach, float(ee[:, 0].max())) + 0.3)
    ax.set_ylim(0.0, st.LIFT_MAX_M + st.GRIPPER_Z_OFFSET_M + 0.15)
    ax.set_xlabel("distance along the arm from the base centre (m)")
    ax.set_ylabel("height (m)")
    ax.legend(fontsize=6, loc="upper right")
    ax.set_title(f"{index + 1}: {reply.step}", fontsize=8)


def plot_plan(scene: Scene, replies: list[MotionReply], out_png: str) -> None:
    """Write a PNG with the top-down view and one side view per step that moves the arm."""
    arm_steps = [
        (i, r) for i, r in enumerate(replies) if r.feasible and (r.trajectory.arm or r.trajectory.pre_arm)
    ]
    cols = 3
    rows = math.ceil(len(arm_steps) / cols)
    fig = plt.figure(figsize=(15, 8 + 3.2 * rows))
    grid = fig.add_gridspec(1 + rows, cols, height_ratios=[8] + [3.2] * rows)
    _top_down(fig.add_subplot(grid[0, :2]), scene, replies)
    for k, (i, reply) in enumerate(arm_steps):
        _side_view(fig.add_subplot(grid[1 + k // cols, k % cols]), reply, i)
    fig.suptitle(f"motion plan: {scene.name}")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
