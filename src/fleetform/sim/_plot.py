"""Top view of a scene: the room, its floor, the robots with heading and camera field of view."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from fleetform.robot import CAMERA_RANGE_M, camera_spec
from fleetform.sim._nao import NECK_Z_M, PALETTE_RGB, ROBOT_RADIUS_M, body_boxes, head_boxes
from fleetform.sim._room import room_textures
from fleetform.sim._scene import Scene

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["plot_scene"]

_VIEW_RANGE_M = CAMERA_RANGE_M  # the recognisable range of the paper (Section 3.1.2: [0.5, 1.45] m)


def _draw_nao(ax: Axes, x: float, y: float, theta: float, head_yaw: float) -> None:
    """A NAO seen from above: its boxes in their colours, the lower ones first."""
    from matplotlib.patches import Polygon

    parts = [(b, theta, 0.0) for b in body_boxes()]
    parts += [(b, theta + head_yaw, NECK_Z_M) for b in head_boxes()]
    parts.sort(key=lambda p: p[2] + p[0].center[2] + p[0].half[2])
    for z, (b, ang, _dz) in enumerate(parts):
        right = np.array([math.cos(ang), math.sin(ang)])
        fwd = np.array([-math.sin(ang), math.cos(ang)])
        corners = [
            np.array([x, y])
            + (b.center[0] + sx * b.half[0]) * right
            + (b.center[1] + sy * b.half[1]) * fwd
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        rgb = tuple(c / 255 for c in PALETTE_RGB[b.color])
        ax.add_patch(Polygon(corners, closed=True, fc=rgb, ec="0.35", lw=0.3, zorder=4 + z * 0.01))


def plot_scene(scene: Scene, *, full_room: bool = False, texture_seed: int = 0) -> Figure:
    """Draw ``scene`` from above; returns a matplotlib Figure (the caller saves it).

    World frame: x east to the right, y north up, metres. Each robot is drawn from above (feet,
    arms stretched forward along its heading, orange shoulder caps and head band) in a dashed disc
    of radius ROBOT_RADIUS_M, its index behind it, and a wedge for its forehead camera's horizontal
    field of view, turned by the head yaw, out to 1.45 m. Distractors are orange squares. A legend
    names the marks. Unless
    ``full_room``, the view is cropped to the robots and distractors with a 1.5 m margin.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle, Wedge

    half = scene.room_size / 2.0
    fig = Figure(figsize=(6.4, 6.4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    floor = next(
        f for f in room_textures(float(scene.room_size), texture_seed) if f.name == "floor"
    )
    small = cv2.resize(floor.texture, (512, 512), interpolation=cv2.INTER_AREA)
    ax.imshow(
        small[..., ::-1], extent=(-half, half, -half, half), origin="upper", alpha=0.55, zorder=0
    )
    ax.add_patch(
        Rectangle((-half, -half), 2 * half, 2 * half, fill=False, lw=3, ec="0.25", zorder=1)
    )
    hfov = camera_spec(scene.resolution).hfov_deg
    for k, r in enumerate(scene.robots):
        look = 90.0 + r.theta_deg + r.head_yaw_deg  # matplotlib angles are from +x
        ax.add_patch(
            Wedge(
                (r.x, r.y),
                _VIEW_RANGE_M,
                look - hfov / 2,
                look + hfov / 2,
                fc=(0.2, 0.5, 1.0, 0.18),
                ec=(0.2, 0.4, 0.9, 0.6),
                lw=0.8,
                zorder=2,
            )
        )
        ax.add_patch(
            Circle((r.x, r.y), ROBOT_RADIUS_M, fill=False, ec="0.2", lw=0.8, ls="--", zorder=3)
        )
        _draw_nao(ax, r.x, r.y, math.radians(r.theta_deg), math.radians(r.head_yaw_deg))
        th = math.radians(r.theta_deg)
        hx, hy = -math.sin(th), math.cos(th)
        ax.text(
            r.x - 0.26 * hx,
            r.y - 0.26 * hy,
            str(k),
            ha="center",
            va="center",
            fontsize=9,
            zorder=30,
            bbox={"boxstyle": "circle,pad=0.15", "fc": "white", "ec": "0.3", "lw": 0.6},
        )
    for d in scene.distractors:
        ax.add_patch(
            Rectangle(
                (d.x - d.size / 2, d.y - d.size / 2),
                d.size,
                d.size,
                fc=(1.0, 0.35, 0.0),
                ec="0.2",
                zorder=3,
            )
        )
    pts = [(r.x, r.y) for r in scene.robots] + [(d.x, d.y) for d in scene.distractors]
    if full_room or not pts:
        lo_x, hi_x, lo_y, hi_y = -half, half, -half, half
    else:
        arr = np.array(pts)
        lo_x, lo_y = np.maximum(arr.min(axis=0) - 1.5, -half - 0.2)
        hi_x, hi_y = np.minimum(arr.max(axis=0) + 1.5, half + 0.2)
        span = max(hi_x - lo_x, hi_y - lo_y)
        cx, cy = (lo_x + hi_x) / 2, (lo_y + hi_y) / 2
        lo_x, hi_x, lo_y, hi_y = cx - span / 2, cx + span / 2, cy - span / 2, cy + span / 2
    ax.set_xlim(lo_x, hi_x)
    ax.set_ylim(lo_y, hi_y)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    n = len(scene.robots)
    ax.set_title(f"{n} NAO{'s' if n != 1 else ''} in a {scene.room_size:g} m room (top view)")
    ax.grid(True, alpha=0.3, zorder=1)
    wall = min(lo_x, lo_y) <= -half or max(hi_x, hi_y) >= half  # is a wall in view?
    ax.legend(
        handles=_legend_handles(bool(scene.distractors), wall),
        loc="upper left",
        fontsize=7,
        framealpha=0.9,
    )
    fig.tight_layout()
    return fig


def _legend_handles(distractors: bool, wall: bool) -> list[object]:
    """What the marks are: a NAO and its footprint, its camera's view, distractors, the walls."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[object] = [
        Line2D(
            [],
            [],
            ls="none",
            marker="s",
            ms=6,
            mfc="0.85",
            mec=tuple(c / 255 for c in PALETTE_RGB["orange"]),
            mew=2,
            label="NAO from above (its index behind it)",
        ),
        Line2D(
            [],
            [],
            ls="none",
            marker="o",
            ms=9,
            mfc="none",
            mec="0.2",
            label=f"footprint, r = {ROBOT_RADIUS_M:g} m (dashed)",
        ),
        Patch(
            fc=(0.2, 0.5, 1.0, 0.18),
            ec=(0.2, 0.4, 0.9, 0.6),
            label=f"forehead camera's view, to {_VIEW_RANGE_M:g} m",
        ),
    ]
    if distractors:
        handles.append(Patch(fc=(1.0, 0.35, 0.0), ec="0.2", label="orange distractor"))
    if wall:
        handles.append(Line2D([], [], color="0.25", lw=3, label="room wall"))
    return handles
