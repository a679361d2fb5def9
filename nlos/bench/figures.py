"""Fig. 4-style pictures of localized frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bev import BevConfig
from ..tracer import SOURCE_MIRRORED
from .localize import FigureFrame

__all__ = ["draw_frame"]


def draw_frame(path: Path, frame: FigureFrame, bev: BevConfig, title: str) -> None:
    """One localized frame as the paper's Fig. 4: segmentation, surface heatmap, ray tracing and
    estimates against the ground truth (radar frame, x up, y to the left); written as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.labels import LABEL_NAMES
    from sim.plot import LABEL_COLOURS

    fig, axes = plt.subplots(1, 4, figsize=(20, 5.2), layout="constrained")

    def base(ax, name):
        ax.set_title(name)
        # x forward points up; y (left) is drawn to the left, as seen from above
        ax.set_xlim(bev.y_max, bev.y_min)
        ax.set_ylim(bev.x_min, bev.x_max)
        ax.set_aspect("equal")
        ax.set_xlabel("y (m, radar frame, left positive)")
        ax.plot([0], [0], "k^", ms=8)

    ax = axes[0]
    base(ax, "point segmentation (predicted)")
    for lab, name in enumerate(LABEL_NAMES):
        m = frame.pred == lab
        if m.any():
            ax.scatter(frame.xy[m, 1], frame.xy[m, 0], s=8, color=LABEL_COLOURS[lab], label=name)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_ylabel("x (m, radar frame)")
    ax = axes[1]
    base(ax, "reflective surface heatmap")
    ax.imshow(frame.surface, origin="lower", extent=(bev.y_min, bev.y_max, bev.x_min, bev.x_max), cmap="magma", vmin=0, vmax=1)
    ax.set_xlim(bev.y_max, bev.y_min)
    ax = axes[2]
    base(ax, "physics-guided ray tracing")
    ax.imshow(frame.surface, origin="lower", extent=(bev.y_min, bev.y_max, bev.x_min, bev.x_max), cmap="Greys", vmin=0, vmax=2)
    ax.set_xlim(bev.y_max, bev.y_min)
    e = frame.estimates
    for pos, src, cl, rp, rn in zip(e.position, e.source, e.cluster, e.reflector_point, e.reflector_normal):
        if src == SOURCE_MIRRORED:
            ax.plot([0, cl[1]], [0, cl[0]], color="#9467bd", lw=1)
            t = np.array([-rn[1], rn[0]])
            seg = np.array([rp - 1.5 * t, rp + 1.5 * t])
            ax.plot(seg[:, 1], seg[:, 0], color="#17becf", lw=3)
            ax.annotate("", xy=(pos[1], pos[0]), xytext=(cl[1], cl[0]), arrowprops=dict(arrowstyle="->", color="#d62728"))
            ax.scatter([cl[1]], [cl[0]], color="#9467bd", s=30)
    ax = axes[3]
    base(ax, "localization (estimates vs ground truth)")
    ax.scatter(frame.xy[:, 1], frame.xy[:, 0], s=3, color="#cccccc")
    for t, hidden in zip(frame.truth, frame.nlos):
        ax.add_patch(plt.Rectangle((t[1] - 0.3, t[0] - 0.3), 0.6, 0.6, fill=False, color="#d62728", lw=2))
        ax.text(t[1] - 0.4, t[0] + 0.4, "NLOS" if hidden else "LOS", color="#d62728", fontsize=7)
    for pos, src in zip(e.position, e.source):
        ax.add_patch(plt.Rectangle((pos[1] - 0.3, pos[0] - 0.3), 0.6, 0.6, fill=False, color="#2ca02c", lw=2,
                                   ls="-" if src == SOURCE_MIRRORED else "--"))
    fig.suptitle(title)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
