"""Pictures of frames: the bird's-eye view (world frame) and camera panels (matplotlib)."""

from __future__ import annotations

import math

import numpy as np

from .labels import LABEL_NAMES, Label

__all__ = ["LABEL_COLOURS", "SEMANTIC_COLOURS", "draw_bev", "draw_semantic", "radar_to_world"]

LABEL_COLOURS = {
    Label.NONE: "#9e9e9e",
    Label.FIRST: "#d62728",
    Label.SECOND: "#ff7f0e",
    Label.THIRD: "#9467bd",
    Label.FIRST_SURFACE: "#1f77b4",
    Label.THIRD_SURFACE: "#17becf",
}
#: RGB per semantic id (sky, road, sidewalk, wall, pedestrian, object).
SEMANTIC_COLOURS = np.array(
    [[135, 206, 235], [90, 90, 90], [210, 180, 140], [178, 34, 34], [255, 0, 255], [255, 215, 0]], dtype=np.uint8
)


def radar_to_world(points_xy: np.ndarray, radar_pose: np.ndarray) -> np.ndarray:
    """Radar-frame points (n, 2) to the world, given ``radar_pose`` ``[x, y, z, yaw]``."""
    c, s = math.cos(radar_pose[3]), math.sin(radar_pose[3])
    x, y = points_xy[:, 0], points_xy[:, 1]
    return np.column_stack([radar_pose[0] + c * x - s * y, radar_pose[1] + s * x + c * y])


def draw_bev(
    ax,
    *,
    reflectors: np.ndarray,
    radar_pose: np.ndarray,
    ego_pose: np.ndarray,
    points: np.ndarray,
    labels: np.ndarray,
    scatterers: np.ndarray,
    peds_xy: np.ndarray,
    peds_heading: np.ndarray,
    peds_nlos: np.ndarray,
    max_range: float,
    fov_deg: float,
    walls: np.ndarray | None = None,
    curbs: np.ndarray | None = None,
) -> None:
    """Draw reflectors, ego, field of view, pedestrians and labelled points (world frame).

    Args:
        reflectors: (r, 4) segments. radar_pose: ``[x, y, z, yaw]``; ego_pose ``[x, y, yaw]``.
        points: (n, 2) radar frame. labels: (n,). scatterers: (n, 3) true scatterer, world.
        walls: optional (t, 3, 2) wall footprint triangles; curbs: optional (k, 2, 2) segments.
    """
    from matplotlib.patches import Polygon, Wedge

    for tri in walls if walls is not None else ():
        ax.add_patch(Polygon(tri, closed=True, facecolor="#555555", edgecolor="none", zorder=1))
    for x0, y0, x1, y1 in reflectors:
        ax.plot([x0, x1], [y0, y1], color="#222222", lw=0.8, zorder=2)
    for curb in curbs if curbs is not None else ():
        ax.plot(curb[:, 0], curb[:, 1], color="#bbbbbb", lw=0.6, ls="--", zorder=1)
    rp = radar_pose
    ax.add_patch(Wedge((rp[0], rp[1]), max_range, math.degrees(rp[3]) - fov_deg, math.degrees(rp[3]) + fov_deg,
                       facecolor="#fff3c4", edgecolor="#e0c060", alpha=0.5, zorder=0))
    ex, ey, eyaw = ego_pose
    c, s = math.cos(eyaw), math.sin(eyaw)
    body = np.array([[-1.0, -0.9], [3.5, -0.9], [3.5, 0.9], [-1.0, 0.9]])
    corners = np.column_stack([ex + c * body[:, 0] - s * body[:, 1], ey + s * body[:, 0] + c * body[:, 1]])
    ax.add_patch(Polygon(corners, closed=True, facecolor="#2ca02c", edgecolor="k", alpha=0.8, zorder=3))

    world = radar_to_world(np.asarray(points, dtype=np.float64).reshape(-1, 2), rp)
    for lab in Label:
        m = labels == lab
        if np.any(m):
            ax.scatter(world[m, 0], world[m, 1], s=9, color=LABEL_COLOURS[lab], label=f"{LABEL_NAMES[lab]} ({m.sum()})", zorder=5)
    ghost = (labels == Label.SECOND) | (labels == Label.THIRD)
    for p, q in zip(world[ghost], scatterers[ghost]):
        ax.plot([p[0], q[0]], [p[1], q[1]], color="#9467bd", lw=0.4, alpha=0.5, zorder=4)
    for i, (pos, head, nlos) in enumerate(zip(peds_xy, peds_heading, peds_nlos)):
        colour = "#8c564b" if nlos else "#e377c2"
        ax.add_patch(Wedge((pos[0], pos[1]), 0.35, 0, 360, facecolor="none", edgecolor=colour, lw=1.5, zorder=6))
        ax.annotate("", xy=(pos[0] + 0.8 * math.cos(head), pos[1] + 0.8 * math.sin(head)), xytext=(pos[0], pos[1]),
                    arrowprops=dict(arrowstyle="->", color=colour), zorder=6)
        ax.text(pos[0] + 0.4, pos[1] + 0.4, f"P{i} {'NLOS' if nlos else 'LOS'}", fontsize=7, color=colour, zorder=6)
    # the radar's reach, which includes mirror images that appear behind the walls
    reach = max_range + 1.0
    ax.set_xlim(rp[0] - 0.3 * reach, rp[0] + reach)
    ax.set_ylim(rp[1] - reach, rp[1] + reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.legend(loc="upper left", fontsize=7, markerscale=1.5)


def draw_semantic(ax, semantic: np.ndarray, names: list[str]) -> None:
    """Show a semantic mask (H, W) with a legend of the classes present."""
    from matplotlib.patches import Patch

    ax.imshow(SEMANTIC_COLOURS[np.clip(semantic, 0, len(SEMANTIC_COLOURS) - 1)])
    present = np.unique(semantic)
    ax.legend(handles=[Patch(color=SEMANTIC_COLOURS[i] / 255, label=f"{i} {names[i]}") for i in present if i < len(names)],
              loc="lower right", fontsize=6)
    ax.set_axis_off()
