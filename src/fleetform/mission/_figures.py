"""Pictures of a mission record (the dict a mission writes as ``mission.json``).

* ``plot_mission``: a Fig. 24-style top view (starts, paths walked, planned slots, the pattern,
  final poses, each follower's error, contacts); returns a matplotlib Figure.
* ``animate_mission``: the same top view over the simulated clock, as GIF bytes.
* ``draw_detections``: a camera frame, enlarged to be read, with the detector's boxes,
  distances and bearings drawn and a key to them.

Frames and units are the project's (``fleetform.types``): metres, x east, y north, theta degrees
counter-clockwise from north, heading vector (-sin theta, cos theta). matplotlib, Pillow and cv2
are imported inside the functions, so importing this module is cheap.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from fleetform.errors import InputError
from fleetform.geometry import rot2
from fleetform.robot import BODY_RADIUS_M, CAMERA_RANGE_M

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["animate_mission", "draw_detections", "plot_mission"]

TICK_M = 0.24  # length of a heading tick
ERROR = "tab:red"
LEADER = "tab:green"
PATTERN = "0.6"
WALL = "0.25"
OUTSIDE = "0.86"  # the floor beyond a wall
CUBE = (1.0, 0.35, 0.0)  # the orange of fleetform.sim's distractors, as `sim scene` draws them
_MAX_FRAMES = 1000

Record = Mapping[str, Any]


# --------------------------------------------------------------------------- record reading


def _colours(n: int) -> list[tuple[float, float, float, float]]:
    """One colour per robot; red (errors, contacts) and green (the leader's slot) left out."""
    from matplotlib import colormaps

    t10, t20 = colormaps["tab10"], colormaps["tab20"]
    base = [t10(i) for i in range(10) if i not in (2, 3)]
    base += [t20(i) for i in range(1, 20, 2) if i not in (5, 7)]
    return [base[i % len(base)] for i in range(n)]


def _robots(record: Record) -> int:
    try:
        n = int(record["robots"])
    except (KeyError, TypeError, ValueError):
        raise InputError("mission record: 'robots' must be an integer") from None
    if n < 0:
        raise InputError(f"mission record: 'robots' must be >= 0, got {n}")
    return n


def _array(value: Any, what: str, cols: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"mission record: {what} is not a list of numbers") from None
    if arr.size == 0:
        arr = arr.reshape(0, cols)
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise InputError(f"mission record: {what} must be rows of {cols} numbers, got {arr.shape}")
    return arr


class _Truth:
    """The ground truth of a record, checked and as arrays (world frame)."""

    def __init__(self, truth: Mapping[str, Any], n: int) -> None:
        try:
            self.start = _array(truth["start"], "truth.start", 3)
            self.final = _array(truth["final"], "truth.final", 3)
            raw_paths = truth["paths"]
            off = truth.get("common_to_world")
        except (KeyError, TypeError):
            raise InputError("mission record: truth needs start, final and paths") from None
        # The common frame's pose in the world, [x, y] or [x, y, theta_deg] (records before
        # the rotation was kept: theta 0); None when the mission failed before it was fixed.
        self.offset: np.ndarray | None = None
        self.rotation = np.eye(2)
        if off is not None:
            try:
                pose = np.asarray(off, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                pose = np.zeros(0)
            if pose.shape not in ((2,), (3,)) or not np.isfinite(pose).all():
                raise InputError(
                    "mission record: truth.common_to_world must be [x, y, theta_deg] or null"
                )
            self.offset = pose[:2]
            if pose.size == 3:
                self.rotation = rot2(math.radians(pose[2]))
        self.room = _Room.read(truth.get("room"))
        if len(self.start) != n or len(self.final) != n or len(raw_paths) != n:
            raise InputError(
                f"mission record: truth must have one start, final pose and path per robot ({n})"
            )
        self.paths = []
        for i, p in enumerate(raw_paths):
            arr = _array(p, f"truth.paths[{i}]", 4)
            if len(arr) == 0:
                arr = np.array([[0.0, *self.start[i]]])
            if np.any(np.diff(arr[:, 0]) < 0):
                raise InputError(f"mission record: truth.paths[{i}] is not in increasing t")
            self.paths.append(arr)

    def to_world(self, p_common: np.ndarray) -> np.ndarray | None:
        """(K, 2) common-frame points in the world frame, or None without the common frame."""
        if self.offset is None:
            return None
        return np.asarray(p_common, dtype=float) @ self.rotation.T + self.offset

    def pose_at(self, i: int, t: float) -> tuple[float, float, float]:
        """Robot ``i``'s pose at time ``t``, linear in t, the angle the short way round (deg)."""
        p = self.paths[i]
        ts = p[:, 0]
        x = float(np.interp(t, ts, p[:, 1]))
        y = float(np.interp(t, ts, p[:, 2]))
        th = np.unwrap(np.radians(p[:, 3]))
        return x, y, math.degrees(float(np.interp(t, ts, th)))

    def trail_to(self, i: int, t: float) -> np.ndarray:
        """The samples of robot ``i``'s path up to ``t`` and its interpolated position at ``t``."""
        p = self.paths[i]
        keep = p[p[:, 0] <= t, 1:3]
        x, y, _ = self.pose_at(i, t)
        return np.vstack([keep, [[x, y]]])


class _Room:
    """The simulated room of a record (``truth.room``, world frame): walls at +-``half`` metres
    in x and y, and the orange distractor cubes, (K, 3) rows of [x, y, edge] metres."""

    def __init__(self, half: float, distractors: np.ndarray) -> None:
        self.half, self.distractors = half, distractors

    @classmethod
    def read(cls, room: Any) -> _Room | None:
        """``{"size": 2.0, "distractors": [{"x": .., "y": .., "size": ..}]}``, as a scene file
        gives the room (``room_size``, ``distractors``); None (real robots: no room known)."""
        if room is None:
            return None
        bad = InputError(
            "mission record: truth.room must be {size, distractors: [{x, y, size}]} or null"
        )
        try:
            size = float(room["size"])
            rows = [[float(d["x"]), float(d["y"]), float(d["size"])] for d in room["distractors"]]
        except (KeyError, TypeError, ValueError):
            raise bad from None
        cubes = np.array(rows, dtype=float).reshape(-1, 3)
        if not (math.isfinite(size) and size > 0) or not np.isfinite(cubes).all():
            raise bad
        if (cubes[:, 2] <= 0).any():
            raise bad
        return cls(size / 2.0, cubes)

    def wall_beside(self, xy: np.ndarray) -> np.ndarray | None:
        """(2,) a point just beyond the wall a robot centred at ``xy`` touches, or None: the
        robot's body reaches that wall (within 5 cm)."""
        gap = self.half - np.abs(xy)
        k = int(np.argmin(gap))
        if gap[k] > BODY_RADIUS_M + 0.05:
            return None
        out = np.array(xy, dtype=float)
        out[k] = math.copysign(self.half + 0.1, xy[k])
        return out


class _Plan:
    """The plan of a record, checked, slots in the common frame."""

    def __init__(self, plan: Mapping[str, Any], n: int) -> None:
        try:
            self.slots = _array(plan["slots"], "plan.slots", 2)
            self.assignment = [int(a) for a in plan["assignment"]]
            self.parent = [int(p) for p in plan["parent"]]
            self.leader = int(plan.get("leader", -1))
        except (KeyError, TypeError, ValueError):
            raise InputError(
                "mission record: plan needs slots, assignment, parent and leader"
            ) from None
        s = len(self.slots)
        if len(self.parent) != s:
            raise InputError("mission record: plan.parent must have one entry per slot")
        if len(self.assignment) != n:
            raise InputError(f"mission record: plan.assignment must have one slot per robot ({n})")

    def slot_of(self, robot: int) -> int:
        """The slot of ``robot``, or -1 if it has none."""
        if 0 <= robot < len(self.assignment):
            a = self.assignment[robot]
            if 0 <= a < len(self.slots):
                return a
        return -1


def _read(record: Record) -> tuple[int, _Truth | None, _Plan | None]:
    if not isinstance(record, Mapping):
        raise InputError(f"mission record: expected a dict, got {type(record).__name__}")
    n = _robots(record)
    truth = record.get("truth")
    plan = record.get("plan")
    return (
        n,
        _Truth(truth, n) if truth is not None else None,
        _Plan(plan, n) if plan is not None else None,
    )


def _cm(value: Any) -> str:
    if value is None:
        return "n/a"
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "n/a"
    return f"{100 * v:.1f} cm" if math.isfinite(v) else "n/a"


def _how(record: Record, n: int) -> str:
    """The fleet and how it ran, "8 robots (nao, synchronized, closed loop)": the ``n`` robots,
    the profile's name, the mission's schedule and loop, as far as the record has them."""
    profile = record.get("profile") or {}
    name = profile.get("name") if isinstance(profile, Mapping) else None
    mission = record.get("mission")
    mission = mission if isinstance(mission, Mapping) else {}
    schedule = mission.get("schedule")
    closed = mission.get("closed_loop")
    parts = [str(v) for v in (name, schedule) if v]
    if isinstance(closed, bool):
        parts.append("closed loop" if closed else "open loop")
    who = f"{n} robot{'s' if n != 1 else ''}"
    return who + (f" ({', '.join(parts)})" if parts else "")


def _title(record: Record, n: int, truth: _Truth | None, note: str = "", width: int = 80) -> str:
    who = _how(record, n)
    seed = record.get("seed")
    who += f", seed {seed}" if seed is not None else ", no seed"
    if record.get("success"):
        outcome = "success"
    else:
        outcome = "FAILED: " + str(record.get("failure") or "no reason given")
    lines = textwrap.wrap(f"{who}: {outcome}", width, max_lines=3, placeholder=" ...") or [""]
    mx, md = record.get("max_error_m"), record.get("median_error_m")
    if mx is None and md is None:
        stats = "no formation errors measured"
    else:
        stats = f"error max {_cm(mx)}, median {_cm(md)}"
    contacts = record.get("contacts")
    if contacts is not None:
        stats += f"; {contacts} contact{'s' if contacts != 1 else ''}"
    lines.append(stats)
    if truth is None:
        lines.append("no ground truth (real robots): slots and pattern in the common frame")
    if note:
        lines.append(note)
    return "\n".join(lines)


def _heading(theta_deg: float) -> np.ndarray:
    th = math.radians(theta_deg)
    return np.array([-math.sin(th), math.cos(th)])


def _finite_points(pts: list[np.ndarray]) -> np.ndarray:
    """(K, 2) the finite points of ``pts``, in one array."""
    good = [p.reshape(-1, 2) for p in pts if p.size]
    arr = np.vstack(good) if good else np.zeros((0, 2))
    out: np.ndarray = arr[np.isfinite(arr).all(axis=1)]
    return out


def _limits(ax: Axes, pts: list[np.ndarray], margin: float = 0.45) -> None:
    """Square limits around ``pts`` with ``margin`` metres, equal aspect."""
    arr = _finite_points(pts)
    if arr.size == 0:
        arr = np.zeros((1, 2))
    lo, hi = arr.min(axis=0) - margin, arr.max(axis=0) + margin
    span = float(max(hi - lo))
    c = (lo + hi) / 2
    ax.set_xlim(c[0] - span / 2, c[0] + span / 2)
    ax.set_ylim(c[1] - span / 2, c[1] + span / 2)
    ax.set_aspect("equal")


def _contacts(record: Record) -> np.ndarray:
    """(K, 3) rows of [t, x, y] of the contact events that have a finite position."""
    rows = []
    for ev in record.get("contact_events") or []:
        try:
            row = [float(ev.get("t", 0.0)), float(ev["x"]), float(ev["y"])]
        except (KeyError, TypeError, ValueError, AttributeError):
            continue
        if all(math.isfinite(v) for v in row):
            rows.append(row)
    return np.array(rows, dtype=float).reshape(-1, 3)


def _slot_radius(record: Record) -> tuple[float, str]:
    """The radius a slot is drawn with (metres) and what that disc is, "planner's" or "body":
    the profile's planning radius (the discs the planner keeps apart: they touch at 2 x
    radius), else, for a record without one, a NAO's body."""
    profile = record.get("profile")
    try:
        r = float(profile["radius"])  # type: ignore[index]
    except (KeyError, TypeError, ValueError):
        r = math.nan
    if math.isfinite(r) and r > 0:
        return r, "planner's"
    return BODY_RADIUS_M, "body"


def _slot_label(radius: float, what: str) -> str:
    """The top view's legend entry of a slot circle."""
    disc = "the planner's disc" if what == "planner's" else "a NAO's body"
    return f"planned slot ({disc},\nr = {radius:g} m)"


def _draw_slots(ax: Axes, plan: _Plan, slots: np.ndarray, radius: float) -> list[Any]:
    """Dashed slot circles of ``radius`` metres at ``slots`` (the plan's, in the frame drawn),
    the leader's slot, the parent links; returns what was drawn."""
    from matplotlib.patches import Circle

    drawn: list[Any] = []
    for k in range(1, len(slots)):
        p = plan.parent[k]
        if 0 <= p < len(slots):
            a, b = slots[k], slots[p]
            drawn += ax.plot([a[0], b[0]], [a[1], b[1]], color=PATTERN, lw=0.7, zorder=1)
    for k, q in enumerate(slots):
        lead = k == 0
        drawn.append(
            Circle(
                (float(q[0]), float(q[1])),
                radius,
                facecolor=(0.17, 0.63, 0.17, 0.18) if lead else "none",
                edgecolor=LEADER if lead else "0.25",
                lw=1.3 if lead else 0.9,
                ls="--",
                zorder=2,
            )
        )
        ax.add_patch(drawn[-1])
    return drawn


def _room_points(room: _Room, truth: _Truth, contacts: np.ndarray) -> list[np.ndarray]:
    """What of the room the view must hold: the distractors within a camera's range of where a
    robot stood (a camera may have taken one for a NAO, a walk may have met one), and beyond
    each contact the wall the robot touched, when it touched one."""
    out = []
    stood = _finite_points([p[:, 1:3] for p in truth.paths])
    for x, y, edge in room.distractors:
        if stood.size and float(np.hypot(*(stood - (x, y)).T).min()) <= CAMERA_RANGE_M:
            out.append(np.array([[x - edge / 2, y - edge / 2], [x + edge / 2, y + edge / 2]]))
    for _t, x, y in contacts:
        beyond = room.wall_beside(np.array([x, y]))
        if beyond is not None:
            out.append(beyond[None, :])
    return out


def _draw_room(ax: Axes, room: _Room) -> list[Any]:
    """The walls that fall in the view, grey beyond them (outside the room), and the distractor
    cubes; drawn once the limits are set (patches are clipped to them, so only the wall
    segments in view show). Returns their legend entries."""
    from matplotlib.patches import Patch, Rectangle

    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    h = room.half
    handles: list[Any] = []
    if x0 < -h or x1 > h or y0 < -h or y1 > h:
        far = 2 * h + 100.0
        for corner, w, ht in (
            ((h, -far), far, 2 * far),  # east
            ((-h - far, -far), far, 2 * far),  # west
            ((-h, h), 2 * h, far),  # north
            ((-h, -h - far), 2 * h, far),  # south
        ):
            ax.add_patch(Rectangle(corner, w, ht, fc=OUTSIDE, ec="none", lw=0, zorder=0.6))
        ax.add_patch(
            Rectangle(
                (-h, -h), 2 * h, 2 * h, fill=False, ec=WALL, lw=3, joinstyle="miter", zorder=1.5
            )
        )
        handles.append(
            _line(color=WALL, lw=3, label=f"wall of the {2 * h:g} m room\n(grey: outside it)")
        )
    shown = 0
    for x, y, edge in room.distractors:
        ax.add_patch(
            Rectangle(
                (x - edge / 2, y - edge / 2), edge, edge, fc=CUBE, ec="0.15", lw=0.8, zorder=2.5
            )
        )
        shown += bool(
            x0 < x + edge / 2 and x - edge / 2 < x1 and y0 < y + edge / 2 and y - edge / 2 < y1
        )
    off = len(room.distractors) - shown
    if len(room.distractors):
        label = "orange distractor cube" + (f" ({off} more off the map)" if off and shown else "")
        if not shown:
            label = f"orange distractor cube{'s' if off > 1 else ''}: {off}, off the map"
        handles.append(Patch(fc=CUBE, ec="0.15", lw=0.8, label=label))
    return handles


# --------------------------------------------------------------------------- the top view


def plot_mission(record: Record) -> Figure:
    """A Fig. 24-style top view of one mission record; returns a matplotlib Figure.

    With ground truth (world frame): hollow start markers with the robot ids, the paths walked
    (one colour per robot), the planned slots (placed in the world by ``common_to_world``;
    dashed circles of the profile's planning radius, the discs the planner keeps apart, or of
    a NAO's body, 0.15 m, in a record without one; the leader's slot green), thin grey lines from each slot to its
    parent slot, the final poses (filled markers with a heading tick), each follower's error as a
    short red segment from where it stands to where the pattern puts it relative to its parent
    (parent's final position + slot_i - slot_parent, turned into the world) labelled in cm (the
    label round its point where it meets the fewest marks: heading lines, paths, start ids), and
    contact events as red crosses. A robot ``fleet up --kill`` killed (``faults.kill``, unless it
    was restarted) gets a black cross on its final pose, where it stopped, and "killed (robot N)"
    in the legend. With the room (``truth.room``: a simulated world's size and distractor
    cubes) the walls that fall in the view are drawn, grey beyond them, and the cubes as orange
    squares of their edge; the view keeps to the fleet (a 10 m room's walls are not drawn for a
    fleet in its middle) but holds the wall a contact touched and the cubes within a camera's
    range (1.45 m) of where a robot stood; each gets a legend entry.

    Without ground truth (``truth`` None, real robots) the slots and pattern are drawn in the
    common frame, each slot labelled with its robot and that robot's error. Without a plan
    (``plan`` None) only the starts, paths and contacts are drawn. The title gives the number of
    robots, the profile, the schedule and the loop ("8 robots (nao, synchronized, closed
    loop)"), the seed, success or the failure reason, and the max / median error.
    """
    from matplotlib.figure import Figure

    n, truth, plan = _read(record)
    colours = _colours(n)
    # a fixed layout: a square map on the left, the legend to its right (constrained layout
    # and an equal-aspect axes clip the y label or shrink the limits)
    fig = Figure(figsize=(8.4, 6.4), dpi=110)
    ax = fig.add_axes((0.085, 0.08, 0.62, 0.8125))
    handles: list[Any] = []
    pts: list[np.ndarray] = []  # every point drawn, for the limits
    world_slots = (
        None if plan is None else plan.slots if truth is None else truth.to_world(plan.slots)
    )
    note = ""
    if plan is not None and world_slots is None:
        note = "slots not drawn: the record has no common_to_world"
    if plan is not None and world_slots is not None:
        radius, what = _slot_radius(record)
        _draw_slots(ax, plan, world_slots, radius)
        pts.append(world_slots)
        label = _slot_label(radius, what)
        plans = len(_plan_ends(record))
        if plans > 1:  # the first walk went for a plan the record does not hold
            label += f"\n(the last of {plans} plans)"
        handles += _slot_handles(plan, len(world_slots), label)
    if truth is not None:
        _draw_walks(ax, truth, colours, pts)
        handles += _walk_handles(n, colours)
    killed = _killed(record, n)
    if truth is not None and killed is not None:
        f = truth.final[killed]
        label = f"killed (robot {killed})"
        ax.plot([f[0]], [f[1]], zorder=8, label=label, **_KILLED)
        handles.append(_line(label=label, **_KILLED))
    labels: list[tuple[str, np.ndarray]] = []  # error labels, placed once the limits are set
    if plan is not None and _draw_errors(ax, record, plan, truth, n, pts, labels):
        handles.append(_line(color=ERROR, lw=1.8, label="error to the pattern (cm)"))
    if plan is not None and truth is None:
        _label_slots(ax, plan, n)
    contacts = _contacts(record)
    if truth is not None and len(contacts):
        ax.plot(contacts[:, 1], contacts[:, 2], zorder=8, **_CROSS)
        handles.append(_line(label=f"contact ({len(contacts)})", **_CROSS))
        pts.append(contacts[:, 1:3])
    if truth is None and plan is None:
        ax.text(
            0.5,
            0.5,
            "no ground truth and no plan: nothing to draw",
            ha="center",
            va="center",
            transform=ax.transAxes,
            fontsize=9,
            color="0.3",
        )
    room = truth.room if truth is not None else None
    if truth is not None and room is not None:
        pts += _room_points(room, truth, contacts)
    _limits(ax, pts)
    if truth is not None:
        links = []  # the pattern's lines, slot to parent slot
        if plan is not None and world_slots is not None:
            links = [
                world_slots[[k, plan.parent[k]]]
                for k in range(1, len(world_slots))
                if 0 <= plan.parent[k] < len(world_slots)
            ]
        _place_error_labels(ax, truth, labels, links)
    if room is not None:
        handles += _draw_room(ax, room)
    ax.grid(True, linewidth=0.3, alpha=0.6, zorder=0)
    ax.set_axisbelow(True)
    frame = "" if truth is not None else ", common frame"
    ax.set_xlabel(f"x (m, east{frame})")
    ax.set_ylabel(f"y (m, north{frame})")
    ax.set_title(_title(record, n, truth, note), fontsize=9)
    if handles:
        fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.725, 0.893), fontsize=8)
    return fig


_CROSS: dict[str, Any] = {"ls": "none", "marker": "x", "ms": 8, "mew": 2.0, "color": ERROR}
# a killed robot: a black cross on its final pose (the contacts' crosses are thin and red)
_KILLED: dict[str, Any] = {
    "ls": "none",
    "marker": "X",
    "ms": 13,
    "mfc": "black",
    "mec": "white",
    "mew": 1.0,
}


def _killed(record: Record, n: int) -> int | None:
    """The robot ``fleet up --kill`` killed (``faults.kill.robot``) when it stayed dead, else None
    (no kill, a restarted robot, or a kill that names no robot of the record)."""
    faults = record.get("faults")
    kill = faults.get("kill") if isinstance(faults, Mapping) else None
    if not isinstance(kill, Mapping) or kill.get("restarted"):
        return None
    try:
        k = int(kill["robot"])
    except (KeyError, TypeError, ValueError):
        return None
    return k if 0 <= k < n else None


def _line(xs: Sequence[float] = (), ys: Sequence[float] = (), **style: Any) -> Any:
    """A legend entry: a line (or marker) drawn nowhere."""
    from matplotlib.lines import Line2D

    return Line2D(list(xs), list(ys), **style)


def _slot_handles(plan: _Plan, n_slots: int, what: str) -> list[Any]:
    leader = "leader's slot" + (f" (robot {plan.leader})" if plan.leader >= 0 else "")
    out = [
        _line(
            ls="none",
            marker="o",
            ms=11,
            mfc="none",
            mec="0.25",
            mew=0.9,
            label=what,
        ),
        _line(
            ls="none",
            marker="o",
            ms=11,
            mfc=(0.17, 0.63, 0.17, 0.18),
            mec=LEADER,
            mew=1.3,
            label=leader,
        ),
    ]
    if n_slots > 1:
        out.append(_line(color=PATTERN, lw=0.7, label="pattern (slot to parent)"))
    return out


def _draw_walks(ax: Axes, truth: _Truth, colours: Sequence[Any], pts: list[np.ndarray]) -> None:
    """Each robot's path, its start (hollow, with its id) and its final pose (heading tick)."""
    for i, colour in enumerate(colours):
        path = truth.paths[i]
        ax.plot(path[:, 1], path[:, 2], color=colour, lw=1.3, zorder=3)
        pts.append(path[:, 1:3])
        s = truth.start[i]
        ax.plot(
            [s[0]], [s[1]], ls="none", marker="o", ms=8, mfc="white", mec=colour, mew=1.6, zorder=4
        )
        ax.annotate(
            str(i),
            (s[0], s[1]),
            xytext=(6, 5),
            textcoords="offset points",
            fontsize=8,
            color=colour,
            fontweight="bold",
            zorder=9,
        )
        f = truth.final[i]
        tip = f[:2] + TICK_M * _heading(f[2])
        ax.plot([f[0], tip[0]], [f[1], tip[1]], color="black", lw=1.4, zorder=5)
        ax.plot(
            [f[0]], [f[1]], ls="none", marker="o", ms=8, mfc=colour, mec="black", mew=0.8, zorder=6
        )
    pts += [truth.start[:, :2], truth.final[:, :2]]


def _walk_handles(n: int, colours: Sequence[Any]) -> list[Any]:
    if n <= 8:
        out = [_line(color=colours[i], lw=1.3, label=f"robot {i}: path") for i in range(n)]
    else:
        out = [_line(color="0.3", lw=1.3, label="paths (colour per robot)")]
    out.append(
        _line(
            ls="none", marker="o", ms=8, mfc="white", mec="0.3", mew=1.6, label="start (robot id)"
        )
    )
    out.append(
        _line(
            [0, 1],
            [0, 0],
            color="black",
            lw=1.4,
            marker="o",
            ms=8,
            mfc="0.5",
            mec="black",
            markevery=[0],
            label="final pose, heading",
        )
    )
    return out


def _draw_errors(
    ax: Axes,
    record: Record,
    plan: _Plan,
    truth: _Truth | None,
    n: int,
    pts: list[np.ndarray],
    labels: list[tuple[str, np.ndarray]],
) -> bool:
    """Each follower's error: with truth a red segment from where it stands to where its parent
    wants it, its label in cm added to ``labels`` with the segment ((2, 2): here, wanted) for
    ``_place_error_labels``; without, the label under its slot. Whether any was drawn."""
    drew = False
    for e in record.get("errors") or []:
        try:
            i, j, err = int(e["robot"]), int(e["parent"]), e.get("error_m")
        except (KeyError, TypeError, ValueError, AttributeError):
            continue
        if not (0 <= i < n and 0 <= j < n):
            continue
        si, sj = plan.slot_of(i), plan.slot_of(j)
        if si < 0 or sj < 0:
            continue
        text = _cm(err)
        if truth is not None:
            here = truth.final[i, :2]
            want = truth.final[j, :2] + truth.rotation @ (plan.slots[si] - plan.slots[sj])
            ax.plot([here[0], want[0]], [here[1], want[1]], color=ERROR, lw=1.8, zorder=7)
            ax.plot([want[0]], [want[1]], ls="none", marker=".", ms=5, color=ERROR, zorder=7)
            labels.append((text, np.array([here, want])))
            pts.append(want[None, :])
        else:
            q = plan.slots[si]
            ax.annotate(
                f"robot {i}: {text}",
                (q[0], q[1]),
                xytext=(0, -16),
                textcoords="offset points",
                fontsize=7,
                color=ERROR,
                ha="center",
                zorder=9,
            )
        drew = True
    return drew


_ERROR_FONT = 7  # points
# where an error label may go from the point its parent wants the follower at, offset points
# (ha, va of its text): below right first, as it always went, then round the point
_LABEL_SPOTS = [
    ((7, -11), "left", "baseline"), ((7, 5), "left", "baseline"), ((-7, -11), "right", "baseline"),
    ((-7, 5), "right", "baseline"), ((0, -17), "center", "baseline"), ((0, 9), "center", "baseline"),
    ((10, -3), "left", "center"), ((-10, -3), "right", "center"),
]  # fmt: skip


def _place_error_labels(
    ax: Axes, truth: _Truth, labels: list[tuple[str, np.ndarray]], links: Sequence[np.ndarray]
) -> None:
    """Write each error label (text, (2, 2) its segment: here, wanted; world frame) at the spot
    round the wanted point that meets the fewest marks: heading ticks, error segments, paths,
    the pattern's ``links`` ((2, 2) each), start and final markers, the start ids and the
    labels already placed (one below right of
    each point crossed the robot's heading line or sat on a start id). In display pixels, with
    the limits set; text sizes estimated from the font size."""
    ax.apply_aspect()  # the axes box as drawn, for transData
    px = ax.figure.dpi / 72.0  # pixels per point
    to_px = ax.transData.transform
    segments = [to_px(seg) for _t, seg in labels] + [to_px(link) for link in links]
    for i in range(len(truth.final)):
        f = truth.final[i]
        segments.append(to_px(np.array([f[:2], f[:2] + TICK_M * _heading(f[2])])))
        path = to_px(truth.paths[i][:, 1:3])
        segments += [path[k : k + 2] for k in range(len(path) - 1)]
    boxes = []  # x0, y0, x1, y1 pixels (y up)
    for i in range(len(truth.start)):
        s, f = to_px(truth.start[i, :2]), to_px(truth.final[i, :2])
        boxes += [(*(s - 5 * px), *(s + 5 * px)), (*(f - 5 * px), *(f + 5 * px))]
        w = 0.62 * 8 * len(str(i)) * px
        boxes.append((s[0] + 6 * px, s[1] + 5 * px, s[0] + 6 * px + w, s[1] + 13 * px))
    for text, seg in labels:
        anchor = to_px(seg[1])
        w, h = 0.62 * _ERROR_FONT * len(text) * px, 0.75 * _ERROR_FONT * px
        best: tuple[int, int, Any] | None = None
        for rank, ((dx, dy), ha, va) in enumerate(_LABEL_SPOTS):
            x = anchor[0] + dx * px - {"left": 0.0, "center": w / 2, "right": w}[ha]
            y = anchor[1] + dy * px - (h / 2 if va == "center" else 0.0)
            box = (x - 3, y - 3, x + w + 3, y + h + 3)
            hits = sum(_overlap_f(box, b) for b in boxes)
            hits += sum(_crosses(box, seg_px) for seg_px in segments)
            if best is None or (hits, rank) < best[:2]:
                best = (hits, rank, (dx, dy, ha, va, box))
        assert best is not None
        dx, dy, ha, va, box = best[2]
        boxes.append(box)
        ax.annotate(
            text, tuple(seg[1]), xytext=(dx, dy), textcoords="offset points", ha=ha, va=va,
            fontsize=_ERROR_FONT, color=ERROR, zorder=9,
        )  # fmt: skip


def _overlap_f(a: Sequence[float], b: Sequence[float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _crosses(box: Sequence[float], seg: np.ndarray) -> bool:
    """Whether the segment ``seg`` ((2, 2) pixels) passes through ``box`` (x0, y0, x1, y1)."""
    ts = np.linspace(0.0, 1.0, 12)[:, None]
    p = seg[0] + ts * (seg[1] - seg[0])
    inside = (p[:, 0] > box[0]) & (p[:, 0] < box[2]) & (p[:, 1] > box[1]) & (p[:, 1] < box[3])
    return bool(inside.any())


def _label_slots(ax: Axes, plan: _Plan, n: int) -> None:
    """Without truth: each robot's id in a circle on its slot (common frame)."""
    for i in range(n):
        si = plan.slot_of(i)
        if si >= 0:
            q = plan.slots[si]
            ax.annotate(
                str(i),
                (q[0], q[1]),
                ha="center",
                va="center",
                fontsize=8,
                fontweight="bold",
                color="0.15",
                zorder=9,
                bbox={"boxstyle": "circle,pad=0.2", "fc": "white", "ec": "0.4", "lw": 0.6},
            )


# --------------------------------------------------------------------------- the animation


def _timed_phases(record: Record) -> list[tuple[Any, float, float]]:
    """Each phase with its start and end on the simulated clock (phases are consecutive; one
    without a finite, non-negative duration is left out)."""
    out = []
    t = 0.0
    for ph in record.get("phases") or []:
        try:
            dt = float(ph.get("sim_seconds") or 0.0)
        except (TypeError, ValueError, AttributeError):
            continue
        if not math.isfinite(dt) or dt < 0:
            continue
        out.append((ph, t, t + dt))
        t += dt
    return out


def _phase_edges(record: Record) -> list[tuple[str, float, float]]:
    """(name, start, end) of each phase on the simulated clock (phases are consecutive)."""
    return [(str(ph.get("name", "?")), a, b) for ph, a, b in _timed_phases(record)]


#: How a phase that failed or was interrupted ends its summary (``fleetform.mission``).
_STOPPED = "every robot told to stop"


def _plan_ends(record: Record) -> list[float]:
    """When each plan was made, on the simulated clock: the end of every plan phase that made
    one (its summary names the plan; a plan phase that failed or was interrupted says "...
    every robot told to stop", or nothing). A mission plans again after a blocked walk; the
    record's ``plan`` is the last one made."""
    return [
        b
        for ph, _a, b in _timed_phases(record)
        if ph.get("name") == "plan"
        and (summary := str(ph.get("summary") or ""))
        and not summary.endswith(_STOPPED)
    ]


def _phase_at(edges: list[tuple[str, float, float]], t: float) -> str:
    for name, a, b in edges:
        if a <= t < b:
            return name
    live = [e for e in edges if e[2] > e[1]]
    if live and t >= live[-1][2]:
        return live[-1][0]
    return ""


def animate_mission(record: Record, *, frames: int = 60, fps: float = 10) -> bytes:
    """The top view animated over the simulated clock; returns the bytes of a GIF.

    Each of ``frames`` frames (480 x 480 px, evenly spaced from t = 0 to the end of the clock,
    which is the larger of the phases' summed ``sim_seconds`` and the last path sample) shows the
    robots as discs of a NAO's body (0.15 m) with a heading tick at their pose at t (paths interpolated linearly,
    angles the short way round) and their ids in bold white on a dark outline, their trails so
    far, the planned slots and pattern lines as in ``plot_mission`` from the time the plan was
    made (the end of the last plan phase that made one: the record keeps the last plan only, so
    a replanned mission's first plan is not drawn, and the clock says so between the two),
    the contacts that happened so far, the clock ("t = 12.3 s (sim)") and the phase running at t.
    A robot ``fleet up --kill`` killed gets the black cross of ``plot_mission`` on the last
    frame, where it stopped (the record times the kill by the wall clock, ``faults.kill.at``,
    not by the simulated one; its path is only its start and final pose), and "killed (robot
    N)" in the legend. The room's walls and distractors are drawn as in ``plot_mission``. A
    legend names the marks, above every robot; a timeline along the bottom shows the phases
    (a band of its colour for each that took simulated time, its name on it where it fits; the
    caption names those that took none) and the progress. Each frame lasts 1 / ``fps`` s but the
    first, held 1 s, and the last, held 2.5 s, before the GIF loops (forever).

    Raises InputError if the record has no ground truth, or for frames < 1 or fps <= 0.
    """
    frames = _check_animation(frames, fps)
    anim = _Animation(record, frames)
    return _gif(anim.draw, anim.times, anim.t1, fps)


class _Animation:
    """The animation's figure and how to draw its frame at simulated time t (``frames`` of them,
    evenly spaced over ``times``, the last at ``t1``)."""

    def __init__(self, record: Record, frames: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        n, truth, plan = _read(record)
        if truth is None:
            raise InputError("the record has no ground truth to animate")
        self.edges = edges = _phase_edges(record)
        t0 = min(0.0, min(float(p[0, 0]) for p in truth.paths) if n else 0.0)
        t1 = max([edges[-1][2] if edges else 0.0] + [float(p[-1, 0]) for p in truth.paths])
        self.t1 = t1 = max(t1, t0)
        self.frames, self.times = frames, np.linspace(t0, t1, frames)
        contacts = _contacts(record)
        self.fig = fig = Figure(figsize=(4.8, 4.8), dpi=100)
        self.canvas = FigureCanvasAgg(fig)
        self.ax = ax = fig.add_axes((0.12, 0.16, 0.84, 0.74))
        world_slots = None if plan is None else truth.to_world(plan.slots)
        radius, what = _slot_radius(record)
        slot_label = None if world_slots is None else f"planned slot ({what} r = {radius:g} m)"
        pts = [p[:, 1:3] for p in truth.paths] + [truth.start[:, :2], truth.final[:, :2]]
        self.plan_artists: list[Any] = []
        if plan is not None and world_slots is not None:
            self.plan_artists = _draw_slots(ax, plan, world_slots, radius)
            pts.append(world_slots)
        # the plan is drawn from when it was made (a record without a plan phase: throughout)
        self.plan_ends = _plan_ends(record)
        self.plan_from = self.plan_ends[-1] if self.plan_ends else -math.inf
        if len(contacts):
            pts.append(contacts[:, 1:3])
        if truth.room is not None:
            pts += _room_points(truth.room, truth, contacts)
        pts.append(_legend_room(pts))
        _animation_axes(ax, record, n, pts)
        room = [] if truth.room is None else _draw_room(ax, truth.room)
        killed = _killed(record, n)
        # no kill time on the simulated clock: the robot is known stopped at the end
        self.marks = _Marks(ax, truth, _colours(n), contacts, killed=killed, killed_from=t1)
        _animation_legend(ax, slot_label, len(contacts) > 0, killed, room)
        self.marks.add_clock(ax)
        self.timeline = _Timeline(fig, edges, t0, t1, self.canvas.get_renderer())

    def _slots_note(self, t: float) -> str:
        """What the clock adds while a replanned mission walks a plan the record does not hold
        (it keeps the last plan only, drawn from when it was made)."""
        if (
            not self.plan_artists
            or len(self.plan_ends) < 2
            or not (self.plan_ends[0] <= t < self.plan_from)
        ):
            return ""
        return f"1st plan not recorded,\nreplan's slots at {self.plan_from:.1f} s"

    def draw(self, t: float, k: int, every_contact: bool = False) -> np.ndarray:
        """Frame ``k`` at simulated time ``t``: (480, 480, 3) uint8 RGB."""
        planned = t >= self.plan_from
        for artist in self.plan_artists:
            artist.set_visible(planned)
        self.marks.show(t, _phase_at(self.edges, t), every_contact, self._slots_note(t))
        self.timeline.show(t, k, self.frames)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _legend_room(pts: list[np.ndarray]) -> np.ndarray:
    """A point above everything drawn, so that the map's top band, where the legend sits, holds
    no robot at any moment (the legend covered robots that walked under it)."""
    arr = _finite_points(pts)
    if arr.size == 0:
        return np.zeros((0, 2))
    lo, hi = arr.min(axis=0), arr.max(axis=0)
    span = float(max(hi - lo)) + 0.7  # the limits' margins (0.35 m each side)
    return np.array([[hi[0], hi[1] + 0.45 * span]])


def _check_animation(frames: Any, fps: Any) -> int:
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer):
        raise InputError(f"frames must be an integer, got {frames!r}")
    frames = int(frames)
    if not 1 <= frames <= _MAX_FRAMES:
        raise InputError(f"frames must be in 1..{_MAX_FRAMES}, got {frames}")
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    return frames


def _animation_axes(ax: Axes, record: Record, n: int, pts: list[np.ndarray]) -> None:
    """The animation's map: limits around everything drawn, grid, labels, title."""
    _limits(ax, pts, margin=0.35)
    ax.grid(True, linewidth=0.3, alpha=0.6)
    ax.set_axisbelow(True)
    ax.set_xlabel("x (m, east)", fontsize=8, labelpad=1)
    ax.set_ylabel("y (m, north)", fontsize=8, labelpad=1)
    ax.tick_params(labelsize=7)
    seed = record.get("seed")
    outcome = "success" if record.get("success") else "failed"
    ax.set_title(
        _how(record, n) + (f", seed {seed}" if seed is not None else "") + f": {outcome}",
        fontsize=8,
    )


class _Marks:
    """The animation's moving marks: each robot's trail, disc, heading tick and id, the
    contacts so far, and the clock with the phase."""

    def __init__(
        self,
        ax: Axes,
        truth: _Truth,
        colours: Sequence[Any],
        contacts: np.ndarray,
        *,
        killed: int | None = None,
        killed_from: float = math.inf,
    ) -> None:
        from matplotlib import patheffects
        from matplotlib.patches import Circle

        self.truth, self.contacts = truth, contacts
        self.killed, self.killed_from = killed, killed_from
        self.trails, self.discs, self.ticks, self.ids = [], [], [], []
        for i, colour in enumerate(colours):
            (line,) = ax.plot([], [], color=colour, lw=1.1, zorder=3)
            self.trails.append(line)
            disc = Circle((0.0, 0.0), BODY_RADIUS_M, facecolor=colour, edgecolor="black", lw=0.6)
            disc.set_zorder(5)
            disc.set_alpha(0.85)
            ax.add_patch(disc)
            self.discs.append(disc)
            (tick,) = ax.plot([], [], color="black", lw=1.4, zorder=6)
            self.ticks.append(tick)
            label = ax.text(
                0, 0, str(i), ha="center", va="center", fontsize=9, fontweight="bold",
                color="white", zorder=7,
            )  # fmt: skip
            # white on a black outline reads on every robot colour, the light ones too
            label.set_path_effects([patheffects.withStroke(linewidth=2.2, foreground="black")])
            self.ids.append(label)
        (self.crosses,) = ax.plot(
            [], [], ls="none", marker="x", ms=10, mew=2.0, color=ERROR, zorder=8
        )
        (self.killed_mark,) = ax.plot([], [], zorder=9, **_KILLED)

    def add_clock(self, ax: Axes) -> None:
        self.clock = ax.text(
            0.02,
            0.98,
            "",
            transform=ax.transAxes,
            ha="left",
            va="top",
            fontsize=8,
            zorder=10,
            bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "0.6", "alpha": 0.85},
        )

    def show(self, t: float, phase: str, every_contact: bool, note: str = "") -> None:
        for i, (trail, disc, tick, label) in enumerate(
            zip(self.trails, self.discs, self.ticks, self.ids, strict=True)
        ):
            x, y, th = self.truth.pose_at(i, t)
            so_far = self.truth.trail_to(i, t)
            trail.set_data(so_far[:, 0], so_far[:, 1])
            disc.set_center((x, y))
            heading = _heading(th)
            root = np.array([x, y]) + 0.6 * BODY_RADIUS_M * heading  # off the id
            tip = np.array([x, y]) + TICK_M * heading
            tick.set_data([root[0], tip[0]], [root[1], tip[1]])
            label.set_position((x, y))
        seen = self.contacts if every_contact else self.contacts[self.contacts[:, 0] <= t]
        self.crosses.set_data(seen[:, 1], seen[:, 2])
        if self.killed is not None and t >= self.killed_from:
            x, y, _th = self.truth.pose_at(self.killed, t)  # on its disc: where it stopped
            self.killed_mark.set_data([x], [y])
        else:
            self.killed_mark.set_data([], [])
        self.clock.set_text(
            f"t = {t:.1f} s (sim)"
            + (f"\nphase: {phase}" if phase else "")
            + (f"\n{note}" if note else "")
        )


#: Each phase's band on the GIF's timeline (light, so that the blue progress and the names read
#: on them); a phase of another name takes the next of ``_PHASE_OTHER``.
_PHASE_COLOURS = {
    "search": "#fdd49e",
    "exchange": "#e0e0e0",
    "localize": "#e0e0e0",
    "plan": "#e0e0e0",
    "walk": "#c7e9c0",
    "turn": "#dadaeb",
    "correct": "#fcbba1",
}
_PHASE_OTHER = ("0.86", "0.76")


class _Timeline:
    """Along the bottom: one band per phase that took simulated time, each phase its colour and
    its name on it where the name fits, the elapsed part in blue, the frame counter; the phases
    that took none (exchange, localize, plan: instant on the simulated clock) named in the
    caption."""

    def __init__(
        self,
        fig: Figure,
        edges: list[tuple[str, float, float]],
        t0: float,
        t1: float,
        renderer: Any = None,
    ):
        from matplotlib.patches import Rectangle

        tl = fig.add_axes((0.12, 0.025, 0.84, 0.04))
        tl.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
        tl.set_ylim(0, 1)
        tl.set_xticks([])
        tl.set_yticks([])
        self.bands: list[tuple[str, Any]] = []
        self.names: list[Any] = []
        others: dict[str, str] = {}
        instant: list[str] = []
        for name, a, b in edges:
            if b <= a:
                if name not in instant:
                    instant.append(name)
                continue
            fc = _PHASE_COLOURS.get(name) or others.setdefault(
                name, _PHASE_OTHER[len(others) % len(_PHASE_OTHER)]
            )
            band = Rectangle((a, 0), b - a, 1, fc=fc, ec="white", lw=0.8)
            tl.add_patch(band)
            self.bands.append((name, band))
            label = tl.text(
                (a + b) / 2, 0.64, name, ha="center", va="center", fontsize=5.5, color="0.2",
                zorder=4, clip_on=True,
            )  # fmt: skip
            self.names.append(label)
        if renderer is not None:  # a name wider than its band is left out (the clock says it)
            for label, (_name, band) in zip(self.names, self.bands, strict=True):
                wide = label.get_window_extent(renderer).width
                label.set_visible(wide + 2 <= band.get_window_extent(renderer).width)
        self.t0 = t0
        # the progress along the band's foot, under the names
        self.done = Rectangle((t0, 0.0), 0.0, 0.3, fc="tab:blue", ec="none", zorder=3)
        tl.add_patch(self.done)
        self.counter = fig.text(0.96, 0.072, "", ha="right", va="bottom", fontsize=6, color="0.45")
        caption = "phases, time elapsed (blue)"
        if instant:
            caption = f"phases ({', '.join(instant)}: no simulated time), time elapsed (blue)"
        fig.text(0.12, 0.072, caption, ha="left", va="bottom", fontsize=6, color="0.45")

    def show(self, t: float, k: int, frames: int) -> None:
        self.done.set_width(t - self.t0)
        self.counter.set_text(f"frame {k + 1}/{frames}")  # also keeps every frame distinct


#: How long the GIF shows its first frame (the start) and its last (the formation built), ms.
HOLD_FIRST_MS, HOLD_LAST_MS = 1000, 2500


def _durations(frames: int, fps: float) -> list[int]:
    """Each frame's duration, ms: 1 / ``fps``, the first held ``HOLD_FIRST_MS`` and the last
    ``HOLD_LAST_MS`` (at 100 ms a frame, the pyramid built showed for 0.1 s before the loop)."""
    out = [max(10, round(1000 / fps))] * frames
    if frames > 1:
        out[0] = max(out[0], HOLD_FIRST_MS)
    out[-1] = max(out[-1], HOLD_LAST_MS)
    return out


def _gif(draw: Callable[..., np.ndarray], times: np.ndarray, t1: float, fps: float) -> bytes:
    """The frames drawn at ``times`` as a looping GIF, one palette for all of them (from the
    last frame with every contact shown), the first and last frames held (``_durations``)."""
    from PIL import Image

    frames = times.shape[0]
    last = Image.fromarray(draw(t1, frames - 1, every_contact=True))
    palette = last.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    images = [
        Image.fromarray(draw(float(t), k)).quantize(palette=palette, dither=Image.Dither.NONE)
        for k, t in enumerate(times)
    ]
    buf = io.BytesIO()
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=_durations(frames, fps),
        loop=0,
        optimize=False,
    )
    return buf.getvalue()


def _animation_legend(
    ax: Axes, slots: str | None, contacts: bool, killed: int | None, room: Sequence[Any] = ()
) -> None:
    """What the animation's marks are: robot (id, heading), trail, slots (``slots``: their
    entry, None without) and parent links, contacts, the robot killed, the room's walls and
    distractors (``room``: their entries)."""
    from matplotlib.lines import Line2D

    body = f"robot (id), body r = {BODY_RADIUS_M:g} m"
    handles = [
        Line2D([], [], ls="none", marker="o", ms=7, mfc="0.55", mec="black", label=body),
        Line2D([], [], color="black", lw=1.4, label="heading"),
        Line2D([], [], color="0.4", lw=1.1, label="path so far"),
    ]
    if slots:
        handles += [
            Line2D(
                [], [], ls="none", marker="o", ms=7, mfc="none", mec="0.25", label=slots
            ),  # fmt: skip
            Line2D(
                [],
                [],
                ls="none",
                marker="o",
                ms=7,
                mfc=(0.17, 0.63, 0.17, 0.18),
                mec=LEADER,
                label="leader's slot",
            ),  # fmt: skip
            Line2D([], [], color=PATTERN, lw=0.7, label="slot to parent"),
        ]
    if contacts:
        handles.append(
            Line2D([], [], ls="none", marker="x", ms=6, mew=1.8, color=ERROR, label="contact")
        )
    if killed is not None:
        handles.append(Line2D([], [], label=f"killed (robot {killed})", **{**_KILLED, "ms": 8}))
    handles += room
    ax.legend(handles=handles, loc="upper right", fontsize=5.5, framealpha=0.85, borderpad=0.4)


# --------------------------------------------------------------------------- camera frames


_GREEN = (0, 255, 0)  # BGR
_UNUSED = (185, 185, 185)  # BGR: a detection the search did not use (measured out of range)
_DASH_PX = 8  # dashes (and gaps) of an unused detection's box
_FONT_SCALE = 0.5  # on the enlarged frame: readable on the textured room
_READABLE_HEIGHT_PX = 480  # smaller frames are enlarged to at least this, pixel for pixel


def _check_frame(image: Any) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise InputError(
            f"draw_detections: expected an (H, W, 3) uint8 BGR array, got {type(image).__name__}"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(
            f"draw_detections: expected an (H, W, 3) BGR image, got shape {image.shape}"
            + (" (a grey image; convert it to BGR first)" if image.ndim == 2 else "")
        )
    if image.dtype != np.uint8:
        raise InputError(f"draw_detections: expected dtype uint8, got {image.dtype}")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise InputError(f"draw_detections: empty image of shape {image.shape}")
    return image


def _box(det: Any, k: int) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (float(v) for v in det["box"])
    except (KeyError, TypeError, ValueError):
        raise InputError(f"draw_detections: detection {k} needs a box [x, y, w, h]") from None
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise InputError(f"draw_detections: detection {k} has a bad box {det['box']!r}")
    return round(x), round(y), max(1, round(w)), max(1, round(h))


def _darken(img: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """Darken img[y0:y1, x0:x1] (clipped to the image) in place, a backdrop for text."""
    h, w = img.shape[:2]
    x0, x1 = max(0, min(w, x0)), max(0, min(w, x1))
    y0, y1 = max(0, min(h, y0)), max(0, min(h, y1))
    region = img[y0:y1, x0:x1]
    region[:] = (region.astype(np.uint16) * 3 // 10).astype(np.uint8)


def _finite(det: Mapping[str, Any], key: str) -> float | None:
    v = det.get(key)
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _used(det: Mapping[str, Any]) -> bool:
    """Whether the search used the detection (``used`` False: measured beyond its range)."""
    return det.get("used") is not False


def _caption(det: Mapping[str, Any]) -> str:
    d = _finite(det, "distance_m")
    parts = [f"{d:.2f} m" if d is not None else "? m"]
    b = _finite(det, "bearing_deg")
    if b is not None:
        parts.append(f"{b:+.1f} deg")
    o = _finite(det, "orientation_deg")
    if o is not None:
        parts.append(f"facing {o:.0f}")
    text = ", ".join(parts)
    if _used(det):
        return text
    far, merged = _finite(det, "range_m"), _finite(det, "neighbour_m")
    if far is None:
        return text + ": not used"
    if d is not None and d > far:
        return text + f": beyond {far:g} m, not used"
    # within range itself, but a more central view of the same NAO measured it beyond
    return text + (f": not used ({merged:.2f} m centred)" if merged is not None else ": not used")


def _key(detections: Sequence[Mapping[str, Any]]) -> list[str]:
    """The frame's caption, a line or two: what the green (and grey) marks say."""
    parts = ["green box: a NAO found", "distance (m)"]
    if any(_finite(d, "bearing_deg") is not None for d in detections):
        parts.append("bearing (deg, left +)")
    if any(_finite(d, "orientation_deg") is not None for d in detections):
        parts.append("its orientation (deg)")
    lines = [parts[0] + "; text: " + ", ".join(parts[1:])]
    unused = [d for d in detections if not _used(d)]
    if unused:
        far = next((f for d in unused if (f := _finite(d, "range_m")) is not None), None)
        beyond = f"beyond {far:g} m" if far is not None else "out of range"
        lines.append(f"grey dashed box: a NAO measured {beyond}, not used by the mission")
    return lines


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    """Whether the rectangles ``a`` and ``b`` (x0, y0, x1, y1 pixels) overlap."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _patch(tx: int, ty: int, tw: int, th: int, base: int) -> tuple[int, int, int, int]:
    """The darkened patch (x0, y0, x1, y1) under a caption written at (tx, ty), cv2's text
    origin, ``tw`` by ``th`` pixels above the baseline and ``base`` below."""
    return tx - 2, ty - th - 2, tx + tw + 2, ty + base


def _dashed_box(img: np.ndarray, x: int, y: int, w: int, h: int, thick: int) -> None:
    """A dashed rectangle in ``_UNUSED`` edged in black on ``img`` (in place)."""
    import cv2

    x1, y1 = x + w - 1, y + h - 1
    for a, b in (((x, y), (x1, y)), ((x, y1), (x1, y1)), ((x, y), (x, y1)), ((x1, y), (x1, y1))):
        length = max(abs(b[0] - a[0]), abs(b[1] - a[1]))
        for s0 in range(0, length + 1, 2 * _DASH_PX):
            s1 = min(length, s0 + _DASH_PX)
            f0, f1 = s0 / max(length, 1), s1 / max(length, 1)
            p0 = (round(a[0] + f0 * (b[0] - a[0])), round(a[1] + f0 * (b[1] - a[1])))
            p1 = (round(a[0] + f1 * (b[0] - a[0])), round(a[1] + f1 * (b[1] - a[1])))
            cv2.line(img, p0, p1, (0, 0, 0), thick + 2)  # a dark edge: it reads on white
            cv2.line(img, p0, p1, _UNUSED, thick)


def _strip(width: int, text: str, scale: float) -> np.ndarray:
    """A black strip ``width`` pixels wide with ``text`` in white."""
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    (tw, _th), _base = cv2.getTextSize(text, font, scale, 1)
    if tw > width - 10:  # shrink to fit rather than cut the text off
        scale *= (width - 10) / tw
    (_tw, th), base = cv2.getTextSize(text, font, scale, 1)
    strip = np.zeros((th + base + 8, width, 3), dtype=np.uint8)
    cv2.putText(strip, text, (5, th + 4), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return strip


def draw_detections(
    image: np.ndarray, detections: Sequence[Mapping[str, Any]], *, label: str | None = None
) -> np.ndarray:
    """The BGR camera frame ``image`` with the detections drawn, as a new image; the input is kept.

    A frame under 480 px tall is first enlarged by a whole factor, pixel for pixel (nearest
    neighbour), so that the text is readable. Each detection's box ([x, y, w, h] pixels of the
    original frame) is a bright green rectangle, or a grey dashed one for a detection the search
    did not use (``used`` False: its NAO measured beyond ``range_m``, its own distance or, at
    ``neighbour_m``, that of the NAO's more central view); its distance, bearing and orientation,
    as far as the detection has them ("1.23 m, +12.5 deg"; "? m" without a distance; "1.77 m,
    -63.1 deg: beyond 1.60 m, not used"), are written above the box (below it, or inside, when
    there is no room) on a darkened patch. ``label`` (e.g.
    "robot 0, yaw +48, theta 0") goes on a black strip above the frame and, when there are
    detections, a key saying what the marks are on a strip below it (two with one not used). Raises InputError for
    anything but an (H, W, 3) uint8 image or a detection without a usable box.
    """
    import cv2

    frame = _check_frame(image)
    boxes = [_box(det, k) for k, det in enumerate(detections)]
    k = max(1, -(-_READABLE_HEIGHT_PX // frame.shape[0]))  # ceil
    out = cv2.resize(frame, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST) if k > 1 else frame
    out = out.copy()
    h_img, w_img = out.shape[:2]
    font = cv2.FONT_HERSHEY_SIMPLEX
    thick = 2 if k > 1 else 1
    scaled = [(x * k, y * k, w * k, h * k) for x, y, w, h in boxes]
    for det, (x, y, w, h) in zip(detections, scaled, strict=True):
        if _used(det):
            cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), _GREEN, thick)
        else:
            _dashed_box(out, x, y, w, h, thick)
    taken: list[tuple[int, int, int, int]] = []  # the captions placed, x0, y0, x1, y1
    for det, (x, y, _w, h) in zip(detections, scaled, strict=True):
        text = _caption(det)
        colour = _GREEN if _used(det) else _UNUSED
        (tw, th), base = cv2.getTextSize(text, font, _FONT_SCALE, 1)
        tx = min(max(x, 0), max(0, w_img - tw))
        # above the box, below it, inside under its top edge; then higher above it, clear of
        # the captions already placed (two NAOs side by side had theirs on top of each other)
        step = th + base + 5
        tries = [y - 4, y + h + 3 + th, max(y, 0) + th + 4] + [y - 4 - k * step for k in (1, 2, 3)]
        fits = [b for b in tries if b - th - 2 >= 0 and b + base <= h_img] or [max(y, 0) + th + 4]
        free = [b for b in fits if not any(_overlap(_patch(tx, b, tw, th, base), r) for r in taken)]
        ty = (free or fits)[0]
        taken.append(_patch(tx, ty, tw, th, base))
        _darken(out, *taken[-1])
        cv2.putText(out, text, (tx, ty), font, _FONT_SCALE, colour, 1, cv2.LINE_AA)
    rows = []
    if label:
        rows.append(_strip(w_img, str(label), _FONT_SCALE))
    rows.append(out)
    if detections:
        rows += [_strip(w_img, line, 0.42) for line in _key(detections)]
    return np.vstack(rows) if len(rows) > 1 else out
