"""Figures of a plan in the style of the paper's Fig. 16 (matplotlib; returns a Figure)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fleetform.plan._plan import Plan

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["draw_plan", "plot_plan"]


def draw_plan(
    ax: Axes, plan: Plan, obstacles: np.ndarray | None = None, *, title: str = ""
) -> None:
    """Draw initial positions, trajectories, the pyramid and the leader on ``ax`` (common frame)."""
    from matplotlib.patches import Circle

    r = plan.radius if plan.radius > 0 else 0.1
    starts, goals = plan.starts, plan.goals
    for s, g in zip(starts, goals, strict=True):
        ax.plot([s[0], g[0]], [s[1], g[1]], color="tab:red", lw=0.8, alpha=0.8, zorder=1)
    obstacle_slot = np.zeros(len(plan.slots), dtype=bool)
    obstacle_slot[plan.obstacle_slots] = True
    for k, q in enumerate(plan.slots):
        ax.add_patch(
            Circle(
                tuple(q),
                r,
                facecolor="none",
                edgecolor="black",
                lw=1.0,
                ls=":" if obstacle_slot[k] else "-",
                zorder=2,
            )
        )
    ax.scatter(starts[:, 0], starts[:, 1], s=12, color="tab:red", zorder=3, label="initial")
    if obstacles is not None and len(obstacles):
        for o in np.asarray(obstacles):
            ax.add_patch(Circle(tuple(o), r, color="tab:blue", zorder=3))
    if plan.leader >= 0:
        q = plan.slots[0]
        ax.add_patch(Circle(tuple(q), r, facecolor="tab:green", edgecolor="black", zorder=4))
    for k in range(1, len(plan.slots)):  # the pattern's parent links, faint
        a, b = plan.slots[k], plan.slots[plan.parent[k]]
        ax.plot([a[0], b[0]], [a[1], b[1]], color="0.6", lw=0.5, zorder=0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, common frame)")
    ax.set_ylabel("y (m, common frame)")
    if title:
        ax.set_title(title, fontsize=9)


def plot_plan(
    plan: Plan, obstacles: np.ndarray | None = None, *, title: str | None = None
) -> Figure:
    """A Fig. 16-style picture: red initial positions and trajectories, black-edged slots, the
    leader's slot green, obstacles blue (their slots dotted)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 6.5), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    s = plan.stats
    default = (
        f"{len(plan.starts)} robots, strategy {plan.strategy}: total {s.total_distance:.1f} m, "
        f"{s.crossings} crossings, clearance {s.min_clearance:.2f} m"
    )
    draw_plan(ax, plan, obstacles, title=default if title is None else title)
    fig.tight_layout()
    return fig
