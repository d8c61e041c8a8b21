"""Figures of the study: Fig. 15 (error histograms), Fig. 16 (examples), Fig. 17 (obstacles).

Each function takes results and returns a matplotlib Figure; the caller saves it.
"""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from fleetform.experiments._formation import FormationErrors
    from fleetform.experiments._mission import MissionResult
    from fleetform.experiments._study import StudyResult

__all__ = ["plot_errors", "plot_examples", "plot_obstacle_run"]

from fleetform._text import counted
from fleetform.plan._plot import LEADER, LINK, OBSTACLE, ROBOT

THRESHOLD = "tab:red"
ENVELOPE = "tab:blue"


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def _marker(label: str, **kw: Any) -> Any:
    """A legend entry for a disc-like mark."""
    from matplotlib.lines import Line2D

    style: dict[str, Any] = {"ls": "none", "marker": "o", "ms": 8}
    style.update(kw)
    return Line2D([], [], label=label, **style)


def _line(label: str, **kw: Any) -> Any:
    from matplotlib.lines import Line2D

    return Line2D([], [], label=label, **kw)


# the marks of the top views, one legend entry each (drawn below the panels)
MARKS: dict[str, dict[str, Any]] = {
    "robot": {"color": ROBOT},
    "obstacle": {"color": OBSTACLE},
    "start": {"mfc": "none", "mec": ROBOT, "ms": 6, "mew": 1.2},
    "path walked": {"ls": "-", "marker": "", "color": ROBOT, "lw": 1},
    "where a robot ended": {"mfc": ROBOT, "mec": "black"},
    "leader (where it ended)": {"mfc": LEADER, "mec": "black"},
    "goal: its slot in the pattern (dashed)": {"patch": "--", "ec": "black"},
    "parent link (r_d, r_phi measured along it)": {
        "ls": "-",
        "marker": "",
        "color": LINK,
        "lw": 1,
    },
    "slot held by a robot": {"mfc": "none", "mec": "black", "mew": 1.2},
    "slot counted for an obstacle (dotted)": {"patch": ":", "ec": "0.4"},
    "robot at the start of the step": {"mfc": "none", "mec": ROBOT, "mew": 1.2},
}


def _legend(fig: Figure, drawn: set[str]) -> None:
    """One legend below the panels for the marks that were drawn (``drawn``), in MARKS' order."""
    from matplotlib.patches import Patch

    handles = []
    for name, style in MARKS.items():
        if name not in drawn:
            continue
        if "patch" in style:  # a dashed or dotted outline: a line sample would look solid
            handles.append(Patch(fc="none", ec=style["ec"], ls=style["patch"], lw=1.2, label=name))
        else:
            handles.append(_marker(name, **style))
    if handles:
        fig.legend(
            handles=handles, loc="outside lower center", ncol=min(4, len(handles)), fontsize=8
        )


def _failure(text: str, width: int = 40, lines: int = 4) -> str:
    """A failure under a panel's title, wrapped to the panel's width (at 60 characters it ran
    past the panel into the next one and off the figure), ``lines`` lines at most."""
    if not text:
        return ""
    return "\nfailed: " + "\n".join(textwrap.wrap(text, width, max_lines=lines, placeholder=" ..."))


def _errors_text(errors: FormationErrors) -> str:
    """ "max |r_d| 4 %, max |r_phi| 7 %", or that no follower was measured (a failed run read as
    a perfect one: 0 %)."""
    if errors.r_d.size == 0:
        return "no follower measured"
    md, mp = errors.max_abs()
    return f"max |r_d| {100 * md:.0f} %, max |r_phi| {100 * mp:.0f} %"


def plot_errors(
    study: StudyResult, envelope: dict[str, float] | None = None, title: str = ""
) -> Figure:
    """Fig. 15: histograms of r_d and r_phi (percent) over every follower of every run.

    The success threshold is a red dashed line, the paper's envelope (when given) a blue band;
    the titles say how many followers and runs were counted, and how many runs failed (a failed
    run has no formation errors; it is left out)."""
    fig, axes = _figure(1, 2, (10, 4.4))
    runs = len(study.records)
    failed = sum(1 for r in study.records if r.failure)
    of_runs = f"{runs - failed} of {counted(runs, 'run')}" if failed else counted(runs, "run")
    lim = 100.0 * study.config.success_threshold
    for ax, values, name, label in (
        (axes[0, 0], study.r_d, "r_d", "relative distance error r_d (%)"),
        (axes[0, 1], study.r_phi, "r_phi", "relative angle error r_phi (%)"),
    ):
        v = 100.0 * np.asarray(values)
        handles = []
        if envelope and name in envelope:
            e = 100 * envelope[name]
            band = ax.axvspan(-e, e, color=ENVELOPE, alpha=0.12, lw=0, zorder=0)
            band.set_label(f"paper's envelope (+-{e:.0f} %)")
            handles.append(band)
        if v.size:
            ax.hist(v, bins=40, color="tab:gray", edgecolor="black", linewidth=0.4, zorder=2)
            handles.append(
                _marker(
                    f"followers per bin (n = {v.size:,})", marker="s", color="tab:gray", mec="k"
                )
            )
        else:
            ax.set_ylim(0, 1)
            ax.text(
                0.5,
                0.5,
                "no follower to count: every run failed",
                ha="center",
                va="center",
                transform=ax.transAxes,
                color="0.3",
            )
        for x in (-lim, lim):
            ax.axvline(x, color=THRESHOLD, linestyle="--", linewidth=1.2, zorder=3)
        handles.append(
            _line(f"success threshold (+-{lim:.0f} %)", color=THRESHOLD, ls="--", lw=1.2)
        )
        ax.set_xlabel(label)
        ax.set_ylabel("followers")
        ax.legend(handles=handles, loc="upper left", fontsize=7.5, framealpha=0.9)
        head = f"{name}: n = {v.size:,} followers of {of_runs}"
        if v.size:
            head += f", |.| p95 = {np.percentile(np.abs(v), 95):.1f} %"
        ax.set_title(head, fontsize=10)
    note = (
        f"{failed} run(s) failed, with no formation errors to count, and are left out"
        if failed
        else ""
    )
    if title or note:
        # a title that names the noise and the method runs past the figure on one line
        lines = [textwrap.fill(t, 110) for t in (*title.splitlines(), note) if t]
        fig.suptitle("\n".join(lines), fontsize=11)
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
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")


def _leader_robot(result: MissionResult) -> int:
    if result.plan is None:  # no plan, no leader (slot_of_robot is then the identity)
        return -1
    hits = np.flatnonzero(np.asarray(result.slot_of_robot) == 0)
    return int(hits[0]) if hits.size else -1


def _ending(ax: Axes, result: MissionResult, r: float, drawn: set[str]) -> None:
    """Where each robot ended (the leader green), its goal (dashed) and the parent links along
    which the errors are measured; the marks drawn go into ``drawn``."""
    final = result.path.final
    e = result.errors
    for i, j in zip(e.follower, e.parent, strict=True):
        a, b = final[int(i)], final[int(j)]
        ax.plot([a[0], b[0]], [a[1], b[1]], color=LINK, lw=1, zorder=1)
        drawn.add("parent link (r_d, r_phi measured along it)")
    for t in result.targets:
        if np.isfinite(t).all():
            _disc(ax, t, r, fill=False, edgecolor="black", linestyle="--", lw=0.8, zorder=4)
            drawn.add("goal: its slot in the pattern (dashed)")
    leader = _leader_robot(result)
    for i, p in enumerate(final):
        _disc(ax, p, r, facecolor=LEADER if i == leader else ROBOT, edgecolor="black", zorder=3)
        drawn.add("leader (where it ended)" if i == leader else "where a robot ended")


def plot_examples(results: list[MissionResult], title: str = "") -> Figure:
    """Fig. 16: for each mission, the initial distribution (top), then the paths walked from the
    starts, where the robots ended, their goals and the parent links (bottom); a legend below,
    ``title`` (what drew them: the method, the noise) above."""
    cols = max(1, len(results))
    fig, axes = _figure(2, cols, (4.2 * cols, 8.8))
    if title:  # wrapped to the figure's width (a sensing range's title ran off it)
        width = int(150 * cols / 3)
        fig.suptitle("\n".join(textwrap.fill(t, width) for t in title.splitlines()), fontsize=11)
    r = results[0].config.radius if results else 0.2
    drawn: set[str] = set()
    for c, res in enumerate(results):
        ax0, ax1 = axes[0, c], axes[1, c]
        for p in res.initial:
            _disc(ax0, p, r, color=ROBOT)
            drawn.add("robot")
        for ax in (ax0, ax1):
            for p in res.obstacles:
                _disc(ax, p, r, color=OBSTACLE)
                drawn.add("obstacle")
        ax0.set_title(f"({chr(97 + 2 * c)}) {res.config.robots} robots: initial distribution")
        pos = res.path.positions
        for i in range(pos.shape[1]):
            ax1.plot(pos[:, i, 0], pos[:, i, 1], color=ROBOT, linewidth=1, zorder=2)
            drawn.add("path walked")
        drawn.update(["start"] if len(res.initial) else [])
        ax1.scatter(
            res.initial[:, 0],
            res.initial[:, 1],
            s=22,
            facecolors="none",
            edgecolors=ROBOT,
            zorder=2,
        )
        _ending(ax1, res, r, drawn)
        ax1.set_title(
            f"({chr(98 + 2 * c)}) trajectories and pyramid\n{_errors_text(res.errors)}"
            + _failure(res.failure)
        )
        allpts = np.vstack([pos.reshape(-1, 2), res.targets])
        _frame(ax0, allpts)
        _frame(ax1, allpts)
    _legend(fig, drawn)
    return fig


_COMPASS = (
    "east",
    "north-east",
    "north",
    "north-west",
    "west",
    "south-west",
    "south",
    "south-east",
)


def _heading_name(v: np.ndarray) -> str:
    """The compass direction (world frame: x east, y north) nearest to the vector ``v``."""
    if not np.isfinite(v).all() or np.hypot(*v) < 1e-9:
        return "nowhere"
    k = int(np.round(np.degrees(np.arctan2(v[1], v[0])) / 45.0)) % 8
    return _COMPASS[k]


def _span(path: Any, phase: str) -> tuple[float, float] | None:
    """From the start of the first phase called ``phase`` to the end of the last one."""
    spans = [(t0, t1) for name, t0, t1 in path.phases if name == phase]
    return (spans[0][0], spans[-1][1]) if spans else None


def plot_obstacle_run(result: MissionResult, title: str = "") -> Figure:
    """Fig. 17's six panels for one mission with static obstacles, a legend below them, ``title``
    (what drew them: the fleet, the seed, the method, the noise) above.

    (a) the start; (b) the basic pyramid with the obstacles counted as robots: slots held by a
    robot solid, slots counted for an obstacle dotted; (c) the translation out of the obstacles'
    area, from where the robots started it (hollow) to where they ended it (filled), its
    direction named in the pyramid frame and in the figure's; (d) the basic pyramid in the free
    area; (e) the refill, likewise from hollow to filled; (f) the final pyramid with the goals
    and parent links.
    """
    fig, axes = _figure(2, 3, (15, 10.4))
    if title:
        fig.suptitle("\n".join(textwrap.fill(t, 150) for t in title.splitlines()), fontsize=11)
    out, path, off = result.obstacle, result.path, result.common_to_world
    everything = [path.positions.reshape(-1, 2), result.obstacles]
    basic = None
    if out is not None:
        basic = out.basic_slots_common + off
        everything.append(basic)
        everything.append(out.slots_common + off)
    allpts = np.vstack(everything)
    panels = axes.ravel()
    draw = _ObstaclePanels(result)
    draw.initial(panels[0])
    draw.basic(panels[1], basic)
    draw.translation(panels[2])
    draw.free_area(panels[3])
    draw.refill(panels[4])
    draw.final(panels[5])
    for ax in panels:
        _frame(ax, allpts)
    _legend(fig, draw.drawn)
    return fig


class _ObstaclePanels:
    """The panels of ``plot_obstacle_run``, and the marks they drew (``drawn``, for the legend)."""

    def __init__(self, result: MissionResult) -> None:
        self.result, self.path, self.r = result, result.path, result.config.radius
        self.drawn: set[str] = set()

    # -- marks
    def robots(self, ax: Axes, pts: np.ndarray, edge: str | None = None) -> None:
        for p in pts:
            _disc(ax, p, self.r, facecolor=ROBOT, edgecolor=edge or ROBOT, zorder=3)
            self.drawn.add("robot")

    def hollow(self, ax: Axes, pts: np.ndarray) -> None:
        for p in pts:
            _disc(ax, p, self.r, fill=False, edgecolor=ROBOT, lw=1.2, zorder=3)
            self.drawn.add("robot at the start of the step")

    def obstacles(self, ax: Axes) -> None:
        for p in self.result.obstacles:
            _disc(ax, p, self.r, color=OBSTACLE, zorder=3)
            self.drawn.add("obstacle")

    def trace(self, ax: Axes, phase: str) -> None:
        path = self.path
        for name, t0, t1 in path.phases:
            if name != phase:
                continue
            keep = (path.times >= t0) & (path.times <= t1)
            seg = path.positions[keep]
            for i in range(seg.shape[1]):
                ax.plot(seg[:, i, 0], seg[:, i, 1], color=ROBOT, linewidth=1, zorder=2)
                self.drawn.add("path walked")

    def step(self, ax: Axes, phase: str) -> np.ndarray | None:
        """Draw a step from hollow to filled; returns the mean displacement (or None)."""
        span = _span(self.path, phase)
        if span is None:
            return None
        self.trace(ax, phase)
        a, b = self.path.at(span[0]), self.path.at(span[1])
        self.hollow(ax, a)
        self.robots(ax, b)
        return np.asarray(np.mean(b - a, axis=0))

    # -- panels
    def initial(self, ax: Axes) -> None:
        self.robots(ax, self.result.initial)
        self.obstacles(ax)
        ax.set_title("(a) initial distribution")

    def reached(self, ax: Axes, title: str, *, after_translation: bool = False) -> bool:
        """Whether the run walked the basic pyramid (and, ``after_translation``, found a way out
        of the obstacles' area); if not (it failed before), the panel says so instead of
        drawing the robots where they stopped as that step's result."""
        out = self.result.obstacle
        failed_translation = out is not None and not out.direction  # (no free path)
        if _span(self.path, "formation") is not None and not (
            after_translation and failed_translation
        ):
            return True
        ax.set_title(f"{title}: not reached")
        return False

    def basic(self, ax: Axes, basic: np.ndarray | None) -> None:
        result = self.result
        self.obstacles(ax)
        if not self.reached(ax, "(b) basic pyramid"):
            return
        self.trace(ax, "formation")
        self.robots(ax, self.path.phase_positions("formation"), "black")
        if result.obstacle is not None and basic is not None and result.plan is not None:
            held = set(int(s) for s in np.asarray(result.plan.assignment))
            for s, p in enumerate(basic):
                if s in held:
                    _disc(ax, p, self.r, fill=False, edgecolor="black", lw=1.2, zorder=4)
                    self.drawn.add("slot held by a robot")
                else:
                    _disc(
                        ax, p, self.r, fill=False, edgecolor="0.4", linestyle=":", lw=1.0, zorder=4
                    )
                    self.drawn.add("slot counted for an obstacle (dotted)")
        ax.set_title("(b) basic pyramid, obstacles counted as robots")

    def translation(self, ax: Axes) -> None:
        self.obstacles(ax)
        if not self.reached(ax, "(c) moving out of the obstacles' area"):
            return
        moved = self.step(ax, "translation")
        out = self.result.obstacle
        direction = out.direction if out else "none"
        if out is not None and not out.direction:  # the translation found no free path
            ax.set_title("(c) moving out of the obstacles' area: no free path, failed")
        elif moved is None:
            ax.set_title(f"(c) no move out of the obstacles' area (direction: {direction})")
        else:
            ax.set_title(
                f"(c) moving out of the obstacles' area:\n{direction} in the pyramid frame, "
                f"{_heading_name(moved)} in this figure"
            )

    def free_area(self, ax: Axes) -> None:
        self.obstacles(ax)
        title = "(d) the basic pyramid in the obstacle-free area"
        if not self.reached(ax, title, after_translation=True):
            return
        have_t = _span(self.path, "translation") is not None
        self.robots(ax, self.path.phase_positions("translation" if have_t else "formation"))
        ax.set_title(title)

    def refill(self, ax: Axes) -> None:
        self.obstacles(ax)
        title = "(e) followers refill the obstacles' slots"
        if not self.reached(ax, title, after_translation=True):
            return
        out = self.result.obstacle
        refilled = self.step(ax, "refill")
        if refilled is not None:
            ax.set_title(f"{title}, layer by layer")
        elif out is not None and out.failure.startswith("refill"):
            ax.set_title(f"{title}: failed")
        else:
            ax.set_title("(e) no slot to refill")

    def final(self, ax: Axes) -> None:
        result = self.result
        self.obstacles(ax)
        _ending(ax, result, self.r, self.drawn)
        ax.set_title(f"(f) final pyramid: {_errors_text(result.errors)}" + _failure(result.failure))
