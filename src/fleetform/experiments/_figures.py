"""Figures of the study: Fig. 15 (error histograms), Fig. 16 (examples), Fig. 17 (obstacles).

Each function takes results and returns a matplotlib Figure; the caller saves it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from fleetform.experiments._mission import MissionResult
    from fleetform.experiments._study import StudyResult

__all__ = ["plot_errors", "plot_examples", "plot_obstacle_run"]

ROBOT = "tab:red"
OBSTACLE = "tab:blue"
LEADER = "tab:green"


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def plot_errors(
    study: StudyResult, envelope: dict[str, float] | None = None, title: str = ""
) -> Figure:
    """Fig. 15: histograms of r_d and r_phi (percent) over every follower of every run."""
    fig, axes = _figure(1, 2, (10, 4))
    for ax, values, name, label in (
        (axes[0, 0], study.r_d, "r_d", "relative distance error r_d (%)"),
        (axes[0, 1], study.r_phi, "r_phi", "relative angle error r_phi (%)"),
    ):
        v = 100.0 * np.asarray(values)
        ax.hist(v, bins=40, color="tab:gray", edgecolor="black", linewidth=0.4)
        ax.set_xlabel(label)
        ax.set_ylabel("followers")
        lim = 100.0 * study.config.success_threshold
        for x in (-lim, lim):
            ax.axvline(x, color="tab:red", linestyle="--", linewidth=1)
        if envelope and name in envelope:
            for x in (-100 * envelope[name], 100 * envelope[name]):
                ax.axvline(x, color="tab:blue", linestyle=":", linewidth=1.2)
        if v.size:
            p95 = np.percentile(np.abs(v), 95)
            ax.set_title(f"{name}: |.| p95 = {p95:.1f} %, n = {v.size}")
    if title:
        fig.suptitle(title)
    return fig


def _disc(ax: Axes, p: np.ndarray, r: float, **kw: object) -> None:
    from matplotlib.patches import Circle

    ax.add_patch(Circle((float(p[0]), float(p[1])), r, **kw))


def _frame(ax: Axes, pts: np.ndarray) -> None:
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.size == 0:
        pts = np.zeros((1, 2))
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.grid(True, linewidth=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _leader_robot(result: MissionResult) -> int:
    hits = np.flatnonzero(np.asarray(result.slot_of_robot) == 0)
    return int(hits[0]) if hits.size else -1


def plot_examples(results: list[MissionResult]) -> Figure:
    """Fig. 16: for each mission, the initial distribution, then trajectories and the pyramid."""
    cols = len(results)
    fig, axes = _figure(2, cols, (4.2 * cols, 8))
    r = results[0].config.radius if results else 0.2
    for c, res in enumerate(results):
        ax0, ax1 = axes[0, c], axes[1, c]
        for p in res.initial:
            _disc(ax0, p, r, color=ROBOT)
        for ax in (ax0, ax1):
            for p in res.obstacles:
                _disc(ax, p, r, color=OBSTACLE)
        ax0.set_title(f"({chr(97 + 2 * c)}) {res.config.robots} robots: initial distribution")
        pos = res.path.positions
        for i in range(pos.shape[1]):
            ax1.plot(pos[:, i, 0], pos[:, i, 1], color=ROBOT, linewidth=1)
        leader = _leader_robot(res)
        for i, p in enumerate(res.path.final):
            _disc(ax1, p, r, facecolor=LEADER if i == leader else ROBOT, edgecolor="black")
        for t in res.targets:
            if np.isfinite(t).all():
                _disc(ax1, t, r, fill=False, edgecolor="black", linestyle=":")
        md, mp = res.errors.max_abs()
        ax1.set_title(
            f"({chr(98 + 2 * c)}) trajectories and pyramid\nmax |r_d| {100 * md:.0f} %, "
            f"max |r_phi| {100 * mp:.0f} %"
            + (f"\nfailed: {res.failure[:60]}" if res.failure else "")
        )
        allpts = np.vstack([pos.reshape(-1, 2), res.targets])
        _frame(ax0, allpts)
        _frame(ax1, allpts)
    return fig


def plot_obstacle_run(result: MissionResult) -> Figure:
    """Fig. 17's six panels for one mission with static obstacles."""
    fig, axes = _figure(2, 3, (15, 9.5))
    r = result.config.radius
    out = result.obstacle
    path = result.path
    off = result.common_to_world
    panels = axes.ravel()
    everything = [path.positions.reshape(-1, 2), result.obstacles]
    basic = None
    if out is not None:
        basic = out.basic_slots_common + off
        everything.append(basic)
        everything.append(out.slots_common + off)
    allpts = np.vstack(everything)

    def robots(ax: Axes, pts: np.ndarray, edge: str | None = None) -> None:
        for p in pts:
            _disc(ax, p, r, facecolor=ROBOT, edgecolor=edge or ROBOT)

    def obstacles(ax: Axes) -> None:
        for p in result.obstacles:
            _disc(ax, p, r, color=OBSTACLE)

    def trace(ax: Axes, phase: str) -> None:
        for name, t0, t1 in path.phases:
            if name != phase:
                continue
            keep = (path.times >= t0) & (path.times <= t1)
            seg = path.positions[keep]
            for i in range(seg.shape[1]):
                ax.plot(seg[:, i, 0], seg[:, i, 1], color=ROBOT, linewidth=1)

    ax = panels[0]
    robots(ax, result.initial)
    obstacles(ax)
    ax.set_title("(a) initial distribution: robots (red), obstacles (blue)")
    ax = panels[1]
    obstacles(ax)
    trace(ax, "formation")
    robots(ax, path.phase_positions("formation"), "black")
    if out is not None and basic is not None and result.plan is not None:
        held = set(int(s) for s in np.asarray(result.plan.assignment))
        for s, p in enumerate(basic):
            _disc(ax, p, r, fill=False, edgecolor="black", linestyle="-" if s in held else ":")
    ax.set_title("(b) basic pyramid, obstacles counted as robots")
    for idx, (phase, title) in enumerate(
        (("translation", "(c) moving out of the obstacles' area"),)
    ):
        ax = panels[2 + idx]
        obstacles(ax)
        if any(p[0] == phase for p in path.phases):
            trace(ax, phase)
            robots(ax, path.phase_positions(phase, "start"))
        direction = out.direction if out else "none"
        ax.set_title(f"{title} (direction: {direction})")
    ax = panels[3]
    obstacles(ax)
    have_t = any(p[0] == "translation" for p in path.phases)
    robots(ax, path.phase_positions("translation") if have_t else path.phase_positions("formation"))
    ax.set_title("(d) the basic pyramid in the obstacle-free area")
    ax = panels[4]
    obstacles(ax)
    have_r = any(p[0] == "refill" for p in path.phases)
    if have_r:
        trace(ax, "refill")
        _, t0, t1 = [p for p in path.phases if p[0] == "refill"][-1]
        robots(ax, path.at(0.5 * (t0 + t1)))
    ax.set_title("(e) followers refill the obstacles' slots, layer by layer")
    ax = panels[5]
    obstacles(ax)
    leader = _leader_robot(result)
    for i, p in enumerate(path.final):
        _disc(ax, p, r, facecolor=LEADER if i == leader else ROBOT, edgecolor="black")
    for t in result.targets:
        if np.isfinite(t).all():
            _disc(ax, t, r, fill=False, edgecolor="black", linestyle=":")
    md, mp = result.errors.max_abs()
    ax.set_title(
        f"(f) final pyramid: max |r_d| {100 * md:.0f} %, max |r_phi| {100 * mp:.0f} %"
        + ("" if not result.failure else f"\nfailed: {result.failure}")
    )
    for ax in panels:
        _frame(ax, allpts)
    return fig
