"""Figures of a plan in the style of the paper's Fig. 16 (matplotlib; returns a Figure)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from fleetform.plan._plan import Plan

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["DRAW_EVERY_ROBOT_MAX", "TRAJECTORY_SAMPLE", "draw_plan", "plot_plan"]

# Above this many robots a plan is drawn as a density of starts, the pattern's slots as dots and
# a random sample of trajectories: every disc and line of 5,000 robots is a solid mass.
DRAW_EVERY_ROBOT_MAX = 1000
TRAJECTORY_SAMPLE = 300

ROBOT = "tab:red"
OBSTACLE = "tab:blue"
LEADER = "tab:green"
LINK = "0.6"


def _discs(ax: Axes, centres: np.ndarray, r: float, **kw: Any) -> None:
    """Add one collection of discs of radius ``r`` metres (data units) at ``centres`` (n, 2)."""
    from matplotlib.collections import EllipseCollection

    d = 2.0 * r
    n = len(centres)
    ax.add_collection(
        EllipseCollection(
            np.full(n, d),
            np.full(n, d),
            np.zeros(n),
            units="xy",
            offsets=centres,
            offset_transform=ax.transData,
            **kw,
        )
    )


def _segments(ax: Axes, a: np.ndarray, b: np.ndarray, **kw: Any) -> None:
    """Add one collection of line segments from ``a`` (n, 2) to ``b`` (n, 2)."""
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(list(np.stack([a, b], axis=1)), **kw))


def draw_plan(ax: Axes, plan: Plan, obstacles: np.ndarray | None = None, *, title: str = "") -> str:
    """Draw a plan on ``ax`` in the common frame, every mark named in the axes' legend.

    Up to DRAW_EVERY_ROBOT_MAX robots: the starts (red dots), the straight trajectories (red
    lines), the slots (black circles of the robot's radius; an obstacle's slot dotted), the
    leader's slot (green), the obstacles (blue) and the pattern's parent links (grey). Above that:
    the starts as a density, the slots as dots (the pattern's outline when dots would merge), and
    TRAJECTORY_SAMPLE trajectories chosen at random
    (seed 0). Returns a caption for what is left out ("" when nothing is).
    """
    r = plan.radius if plan.radius > 0 else 0.1
    obs = None if obstacles is None or not len(obstacles) else np.asarray(obstacles, dtype=float)
    on_obstacle = np.zeros(len(plan.slots), dtype=bool)
    on_obstacle[plan.obstacle_slots] = True
    if len(plan.starts) > DRAW_EVERY_ROBOT_MAX:
        handles, caption = _draw_sampled(ax, plan, on_obstacle)
        handles += _draw_fixed_marks(ax, plan, obs, on_obstacle)
    else:
        handles, caption = _draw_every_robot(ax, plan, r, on_obstacle), ""
        handles += _draw_discs(ax, plan, r, obs, on_obstacle)
    pts = np.vstack([plan.starts, plan.slots] + ([] if obs is None else [obs]))
    if len(pts):
        # 2 r around the discs; and room for the fixed-size marks of a large fleet (the leader's
        # slot sits at the pattern's edge and was cut in half)
        span = float(np.ptp(pts, axis=0).max())
        pad = max(2 * r, 0.03 * span)
        lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, common frame)")
    ax.set_ylabel("y (m, common frame)")
    ax.legend(handles=handles, loc="best", fontsize=7, framealpha=0.85)
    if title:
        ax.set_title(title, fontsize=9)
    return caption


def _draw_sampled(ax: Axes, plan: Plan, on_obstacle: np.ndarray) -> tuple[list[object], str]:
    """A large fleet: the starts as a density, TRAJECTORY_SAMPLE trajectories, the slots as dots."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    starts, goals, slots = plan.starts, plan.goals, plan.slots
    n = len(starts)
    hb = ax.hexbin(
        starts[:, 0], starts[:, 1], gridsize=25, cmap="Purples", mincnt=1, linewidths=0, zorder=0
    )
    handles: list[object] = [
        Patch(color=hb.cmap(0.6), label="starts (density: robots per hexagon)")
    ]
    ax.figure.colorbar(hb, ax=ax, shrink=0.6, label="starts per hexagon")
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(n, size=TRAJECTORY_SAMPLE, replace=False))
    _segments(ax, starts[pick], goals[pick], colors=ROBOT, linewidths=0.6, alpha=0.8, zorder=1)
    ax.scatter(starts[pick, 0], starts[pick, 1], s=4, color=ROBOT, zorder=3)
    label = f"trajectory ({TRAJECTORY_SAMPLE:,} of {n:,}, at random)"
    handles.append(Line2D([], [], color=ROBOT, lw=0.8, marker="o", ms=2, label=label))
    free = slots[~on_obstacle]
    if _dots_merge(free, float(np.ptp(np.vstack([starts, slots]), axis=0).max())):
        # 100,000 slots as dots are one black mass that hides the starts: the pattern's outline
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = free[ConvexHull(free).vertices]
        except QhullError:  # a pattern in a line: its dots, then
            hull = None
        if hull is not None:
            face = (0.5, 0.5, 0.5, 0.15)  # the starts show through; the edge stays solid
            ax.fill(*hull.T, facecolor=face, edgecolor="black", lw=1.0, zorder=2)
            label = f"pattern: {len(free):,} slots, outline (too dense to draw one by one)"
            handles.append(Patch(facecolor="0.85", edgecolor="black", label=label))
            free = free[:0]
    if len(free):
        ax.scatter(free[:, 0], free[:, 1], s=0.5, color="black", zorder=2)
        handles.append(Line2D([], [], ls="none", marker=".", ms=3, color="black", label="slot"))
    caption = (
        f"{n:,} robots: starts drawn as a density, {TRAJECTORY_SAMPLE} trajectories at random, "
        "parent links left out"
    )
    return handles, caption


def _dots_merge(slots: np.ndarray, span: float) -> bool:
    """Whether the slots, drawn as dots on a figure about 600 pixels across ``span`` metres,
    would stand less than 3 pixels apart (the pattern's area shared out among them)."""
    if len(slots) < 3 or span <= 0:
        return False
    spacing = float(np.sqrt(np.ptp(slots[:, 0]) * np.ptp(slots[:, 1]) / 2.0 / len(slots)))
    return spacing / span * 600.0 < 3.0


def _draw_every_robot(ax: Axes, plan: Plan, r: float, on_obstacle: np.ndarray) -> list[object]:
    """Every start, trajectory and slot (circles of the robot's radius), the parent links."""
    from matplotlib.lines import Line2D

    starts, goals, slots = plan.starts, plan.goals, plan.slots
    _segments(ax, starts, goals, colors=ROBOT, linewidths=0.8, alpha=0.8)
    ax.scatter(starts[:, 0], starts[:, 1], s=12, color=ROBOT, zorder=3)
    handles: list[object] = [
        Line2D([], [], ls="none", marker="o", ms=4, color=ROBOT, label="start"),
        Line2D([], [], color=ROBOT, lw=0.8, label="straight trajectory"),
    ]
    _discs(ax, slots[~on_obstacle], r, facecolors="none", edgecolors="black", lw=1, zorder=2)
    handles.append(
        Line2D([], [], ls="none", marker="o", ms=8, mfc="none", mec="black", label="slot")
    )
    if len(slots) > 1:
        kids = np.arange(1, len(slots))
        parents = np.asarray(plan.parent)[kids]
        _segments(ax, slots[kids], slots[parents], colors=LINK, linewidths=0.5, zorder=0)
        handles.append(Line2D([], [], color=LINK, lw=0.8, label="parent link (pattern)"))
    return handles


def _draw_fixed_marks(
    ax: Axes, plan: Plan, obs: np.ndarray | None, on_obstacle: np.ndarray
) -> list[object]:
    """A large fleet's obstacles' slots, obstacles and leader's slot: markers of a fixed size
    (discs of the robot's size would be specks)."""
    slots = plan.slots
    if on_obstacle.any():
        ax.scatter(
            slots[on_obstacle, 0],
            slots[on_obstacle, 1],
            s=14,
            facecolors="none",
            edgecolors="black",
            linestyles=":",
            zorder=2,
        )
    if obs is not None:
        ax.scatter(obs[:, 0], obs[:, 1], s=14, color=OBSTACLE, zorder=3)
    if plan.leader >= 0:
        ax.scatter(slots[:1, 0], slots[:1, 1], s=60, color=LEADER, ec="black", zorder=4)
    return _mark_handles(plan, obs, on_obstacle)


def _draw_discs(
    ax: Axes, plan: Plan, r: float, obs: np.ndarray | None, on_obstacle: np.ndarray
) -> list[object]:
    """The obstacles' slots (dotted), the obstacles and the leader's slot as discs of radius r."""
    slots = plan.slots
    if on_obstacle.any():
        _discs(
            ax,
            slots[on_obstacle],
            r,
            facecolors="none",
            edgecolors="black",
            lw=1.0,
            linestyles=":",
            zorder=2,
        )
    if obs is not None:
        _discs(ax, obs, r, color=OBSTACLE, zorder=3)
    if plan.leader >= 0:
        _discs(ax, slots[:1], r, facecolors=LEADER, edgecolors="black", zorder=4)
    return _mark_handles(plan, obs, on_obstacle)


def _mark_handles(plan: Plan, obs: np.ndarray | None, on_obstacle: np.ndarray) -> list[object]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[object] = []
    if on_obstacle.any():
        handles.append(
            Patch(facecolor="none", edgecolor="black", linestyle=":", label="obstacle's slot")
        )
    if obs is not None:
        handles.append(
            Line2D([], [], ls="none", marker="o", ms=8, color=OBSTACLE, label="obstacle")
        )
    if plan.leader >= 0:
        handles.append(
            Line2D(
                [], [], ls="none", marker="o", ms=8, mfc=LEADER, mec="black", label="leader's slot"
            )
        )
    return handles


def plot_plan(
    plan: Plan, obstacles: np.ndarray | None = None, *, title: str | None = None
) -> Figure:
    """A Fig. 16-style picture of ``plan`` (see ``draw_plan``), with a legend; the title begins
    with NOT SAFE when two robots come closer than twice the radius."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 6.8), dpi=110, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    s = plan.stats
    default = (
        f"{len(plan.starts):,} robots, strategy {plan.strategy}: total {s.total_distance:,.1f} m\n"
        f"{s.crossings:,} crossing trajectory {'pair' if s.crossings == 1 else 'pairs'} (paths "
        f"cross, not robots), clearance {s.min_clearance:.2f} m"
    )
    text = default if title is None else title
    if not s.safe:
        text = f"NOT SAFE (clearance {s.min_clearance:.2f} m < 2 x radius)\n" + text
    caption = draw_plan(ax, plan, obstacles, title=text)
    if caption:
        fig.supxlabel(caption, fontsize=7, color="0.3")
    return fig
