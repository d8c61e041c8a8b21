"""Tests of the mission pictures: the top view, the GIF and the annotated camera frame."""

from __future__ import annotations

import io
import math

import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from fleetform.errors import InputError
from fleetform.mission._figures import animate_mission, draw_detections, plot_mission

matplotlib.use("Agg")  # CI sets MPLBACKEND=Agg; the figures never touch pyplot anyway

SLOTS = [[0.0, 0.0], [-0.35, -0.6], [0.35, -0.6]]  # a 3-robot pyramid, common frame
OFFSET = [1.0, 2.0]  # common_to_world
ASSIGNMENT = [1, 0, 2]  # robot 1 leads


def _record(*, success: bool = True, truth: bool = True, plan: bool = True) -> dict:
    """A hand-made mission record: 3 robots walk straight from their starts into the slots."""
    starts = [[0.2, 0.1, 0.0], [1.6, 0.5, 30.0], [0.6, 1.3, -90.0]]
    finals, paths = [], []
    for i, s in enumerate(starts):
        q = np.add(SLOTS[ASSIGNMENT[i]], OFFSET) + (0.03 * i, -0.02 * i)
        f = [float(q[0]), float(q[1]), 350.0 if i == 2 else 0.0]  # 350 = -10: short way round
        finals.append(f)
        paths.append([[0.0, *s], [5.0, *s], [20.0, *f]])  # search in place, then walk
    leader = ASSIGNMENT.index(0)
    errors = []
    for i in (0, 2):
        want = np.add(finals[leader][:2], np.subtract(SLOTS[ASSIGNMENT[i]], SLOTS[0]))
        e = float(np.hypot(*np.subtract(finals[i][:2], want)))
        errors.append({"robot": i, "parent": leader, "error_m": e})
    es = [e["error_m"] for e in errors]
    return {
        "robots": 3,
        "success": success,
        "failure": None if success else "robot 2 lost sight of its parent",
        "seed": 11,
        "profile": {"name": "nao"},
        "truth": None
        if not truth
        else {"start": starts, "final": finals, "paths": paths, "common_to_world": OFFSET},
        "plan": None
        if not plan
        else {"slots": SLOTS, "assignment": ASSIGNMENT, "parent": [-1, 0, 0], "leader": leader},
        "errors": errors if plan else [],
        "max_error_m": max(es) if plan else None,
        "median_error_m": float(np.median(es)) if plan else None,
        "contacts": 1,
        "contact_events": [
            {"robot": 0, "other": 1, "phase": "walk", "t": 12.0, "x": 0.7, "y": 1.2}
        ],
        "phases": [
            {"name": "search", "sim_seconds": 5.0, "wall_seconds": 0.1, "summary": "", "notes": []},
            {"name": "walk", "sim_seconds": 15.0, "wall_seconds": 0.1, "summary": "", "notes": []},
        ],
    }  # fmt: skip


def _title(fig: Figure) -> str:
    return fig.axes[0].get_title()


def _legend_texts(fig: Figure) -> list[str]:
    assert fig.legends, "no legend"
    return [t.get_text() for t in fig.legends[0].get_texts()]


def test_plot_mission_success() -> None:
    fig = plot_mission(_record())
    assert isinstance(fig, Figure)
    texts = _legend_texts(fig)
    assert any("leader" in t for t in texts)
    assert any("contact" in t for t in texts)
    title = _title(fig)
    assert "3 robots" in title and "seed 11" in title and "success" in title
    assert "cm" in title
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (m, east)" and ax.get_ylabel() == "y (m, north)"
    assert ax.get_aspect() == 1.0
    fig.savefig(io.BytesIO(), format="png")  # renders without warnings


def test_plot_mission_failure_in_title() -> None:
    fig = plot_mission(_record(success=False))
    assert "FAILED" in _title(fig)
    assert "lost sight of its parent" in _title(fig)
    assert _legend_texts(fig)


def test_plot_mission_error_annotations_in_cm() -> None:
    rec = _record()
    fig = plot_mission(rec)
    texts = [t.get_text() for t in fig.axes[0].texts]
    for e in rec["errors"]:
        assert f"{100 * e['error_m']:.1f} cm" in texts


def test_plot_mission_without_truth() -> None:
    fig = plot_mission(_record(truth=False))
    assert "no ground truth" in _title(fig)
    assert "common frame" in fig.axes[0].get_xlabel()
    assert any("slot" in t for t in _legend_texts(fig))
    fig.savefig(io.BytesIO(), format="png")


def test_plot_mission_without_plan() -> None:
    fig = plot_mission(_record(success=False, plan=False))
    assert "FAILED" in _title(fig)
    texts = _legend_texts(fig)
    assert any("path" in t for t in texts)
    assert not any("slot" in t for t in texts)
    fig.savefig(io.BytesIO(), format="png")


def test_plot_mission_without_truth_or_plan() -> None:
    fig = plot_mission(_record(success=False, truth=False, plan=False))
    assert "no ground truth" in _title(fig)
    fig.savefig(io.BytesIO(), format="png")


def _killed_record(robot: int, *, restarted: bool = False) -> dict:
    """``_record`` as ``fleet up --kill ROBOT@walk --on-death continue`` merges it."""
    rec = _record(success=False)
    rec["faults"] = {
        "drop": 0.0,
        "delay_s": 0.0,
        "on_death": "continue",
        "kill": {"robot": robot, "restarted": restarted, "when": "walk", "at": 1.0e9},
    }
    return rec


def test_a_killed_robot_is_marked_where_it_stopped_with_a_legend_entry_off_the_map() -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    rec = _killed_record(2)
    fig = plot_mission(rec)
    assert "killed (robot 2)" in _legend_texts(fig)
    ax = fig.axes[0]
    marks = [line for line in ax.lines if line.get_label() == "killed (robot 2)"]
    assert len(marks) == 1
    np.testing.assert_allclose(marks[0].get_xydata(), [rec["truth"]["final"][2][:2]])
    FigureCanvasAgg(fig).draw()
    legend = fig.legends[0].get_window_extent()
    assert not legend.overlaps(ax.get_window_extent())  # the legend covers no robot
    # ... and is not cut at the picture's edge (a longer slot label was)
    assert fig.bbox.x0 <= legend.x0 and legend.x1 <= fig.bbox.x1, (legend, fig.bbox)


@pytest.mark.parametrize(
    "faults",
    [None, {"on_death": "rejoin", "kill": {"robot": 2, "restarted": True}}, {"kill": None}],
)
def test_no_robot_is_marked_killed_without_a_kill_or_after_its_restart(faults) -> None:
    rec = _record(success=False)
    if faults is not None:
        rec["faults"] = faults
    assert not any("killed" in t for t in _legend_texts(plot_mission(rec)))


def test_plot_mission_rejects_a_bad_record() -> None:
    rec = _record()
    rec["truth"]["final"] = rec["truth"]["final"][:2]
    with pytest.raises(InputError, match="one start, final pose and path"):
        plot_mission(rec)
    with pytest.raises(InputError):
        plot_mission({"robots": "three"})


def test_animate_mission_gif() -> None:
    data = animate_mission(_record(), frames=6, fps=5)
    assert isinstance(data, bytes)
    assert data.startswith(b"GIF8")
    assert len(data) < 2_000_000
    with Image.open(io.BytesIO(data)) as im:
        assert im.n_frames == 6
        assert im.size == (480, 480)
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info.get("duration"))
    # the start held 1 s, the pyramid built 2.5 s (it showed for 1 / fps before the loop)
    assert durations == [1000, 200, 200, 200, 200, 2500]


def test_the_gif_marks_a_killed_robot_on_its_last_frame_where_it_stopped() -> None:
    """As mission.png: a black cross on the robot ``fleet up --kill`` killed, "killed (robot 2)"
    in the legend. The record times the kill by the wall clock only, so the cross comes on the
    last frame, where the robot stands at the end; the legend covers no robot in any frame."""
    from fleetform.mission._figures import _Animation

    rec = _killed_record(2)
    frames = 5
    anim = _Animation(rec, frames)
    assert "killed (robot 2)" in [t.get_text() for t in anim.ax.get_legend().get_texts()]
    final = rec["truth"]["final"][2][:2]
    for k, t in enumerate(anim.times):
        anim.draw(float(t), k)
        mark = anim.marks.killed_mark.get_xydata()
        if k < frames - 1:
            assert len(mark) == 0, k
        else:
            np.testing.assert_allclose(mark, [final])
        legend = anim.ax.get_legend().get_window_extent()
        for disc in anim.marks.discs:
            assert not legend.overlaps(disc.get_window_extent()), k
    # what the GIF shows: black at the robot's centre on the last frame only, its colour before
    x, y = anim.ax.transData.transform(final)
    row, col = round(anim.fig.bbox.height - y), round(x)
    with Image.open(io.BytesIO(animate_mission(rec, frames=frames))) as im:
        im.seek(frames - 2)
        before = np.asarray(im.convert("RGB"))[row, col]
        im.seek(frames - 1)
        last = np.asarray(im.convert("RGB"))[row, col]
    assert last.max() < 60 and before.max() > 100, (before, last)


@pytest.mark.parametrize("restarted", [None, True])
def test_the_gif_marks_no_robot_killed_without_a_kill_or_after_its_restart(restarted) -> None:
    from fleetform.mission._figures import _Animation

    rec = _record() if restarted is None else _killed_record(2, restarted=True)
    anim = _Animation(rec, 2)
    assert not any("killed" in t.get_text() for t in anim.ax.get_legend().get_texts())
    anim.draw(anim.t1, 1, every_contact=True)
    assert len(anim.marks.killed_mark.get_xydata()) == 0


def test_animate_mission_keeps_still_frames() -> None:
    rec = _record()
    for p, s in zip(rec["truth"]["paths"], rec["truth"]["start"], strict=True):
        p[:] = [[0.0, *s]]  # nobody moves, no clock: frames must not be merged
    rec["phases"] = []
    with Image.open(io.BytesIO(animate_mission(rec, frames=4))) as im:
        assert im.n_frames == 4


def test_animate_mission_needs_truth() -> None:
    with pytest.raises(InputError, match="no ground truth to animate"):
        animate_mission(_record(truth=False))


def test_animate_mission_rejects_bad_frames() -> None:
    with pytest.raises(InputError):
        animate_mission(_record(), frames=0)
    with pytest.raises(InputError):
        animate_mission(_record(), fps=0)


def test_pose_interpolation_takes_the_short_way_round() -> None:
    from fleetform.mission._figures import _Truth

    truth = _Truth(_record()["truth"], 3)
    x0, y0, th0 = truth.pose_at(2, 5.0)
    x1, y1, th1 = truth.pose_at(2, 20.0)
    x, y, th = truth.pose_at(2, 12.5)
    assert math.isclose(x, (x0 + x1) / 2) and math.isclose(y, (y0 + y1) / 2)
    assert math.isclose(th, -50.0)  # from -90 to 350 = -10: +80 degrees, not -280


DETECTIONS = [
    {"box": [100, 80, 40, 60], "distance_m": 1.02, "bearing_deg": 12.5, "confidence": 0.9},
    {"box": [10, 5, 30, 40], "distance_m": None, "bearing_deg": -30.0, "confidence": 0.4},
]


def test_draw_detections_draws_on_a_copy_big_enough_to_read() -> None:
    img = np.full((240, 320, 3), 90, dtype=np.uint8)
    img[100:110, 200:210] = (10, 20, 30)
    before = img.copy()
    out = draw_detections(img, DETECTIONS)
    assert np.array_equal(img, before)  # the input is kept
    # enlarged pixel for pixel to 480 rows, a key strip below
    assert out.shape[1] == 640 and out.shape[0] > 480 and out.dtype == np.uint8
    assert (out[200:220, 400:420] == (10, 20, 30)).all()
    x, y, w, h = (2 * v for v in DETECTIONS[0]["box"])
    outline = np.concatenate(
        [out[y, x : x + w], out[y + h - 1, x : x + w], out[y : y + h, x], out[y : y + h, x + w - 1]]
    )
    assert (outline == (0, 255, 0)).all()  # bright green
    assert np.array_equal(out[y + h // 2, x + w // 2], (90, 90, 90))  # inside kept
    assert not (out[y - 16 : y - 2, x : x + w] == 90).all()  # the caption above the box
    assert (out[482:, :] == 0).mean() > 0.8 and (out[482:] == 255).any()  # the key: white on black


def test_draw_detections_label_goes_above_the_frame() -> None:
    img = np.full((240, 320, 3), 90, dtype=np.uint8)
    plain = draw_detections(img, DETECTIONS)
    labelled = draw_detections(img, DETECTIONS, label="robot 0, yaw +48, theta 0")
    top = labelled.shape[0] - plain.shape[0]
    assert top > 10 and np.array_equal(labelled[top:], plain)
    assert (labelled[:top] == 255).any()


def test_draw_detections_without_detections_or_label_only_enlarges() -> None:
    img = np.full((240, 320, 3), 90, dtype=np.uint8)
    assert np.array_equal(draw_detections(img, []), np.full((480, 640, 3), 90, dtype=np.uint8))
    big = np.full((480, 640, 3), 90, dtype=np.uint8)
    assert np.array_equal(draw_detections(big, []), big)


def test_draw_detections_rejects_bad_images_and_boxes() -> None:
    with pytest.raises(InputError, match=r"\(H, W, 3\)"):
        draw_detections(np.zeros((240, 320), dtype=np.uint8), [])
    with pytest.raises(InputError, match="uint8"):
        draw_detections(np.zeros((240, 320, 3), dtype=np.float32), [])
    with pytest.raises(InputError):
        draw_detections([[0, 0, 0]], [])  # type: ignore[arg-type]
    img = np.zeros((240, 320, 3), dtype=np.uint8)
    with pytest.raises(InputError, match="box"):
        draw_detections(img, [{"distance_m": 1.0, "bearing_deg": 0.0, "confidence": 1.0}])
    with pytest.raises(InputError, match="box"):
        draw_detections(img, [{"box": [0, 0, -5, 10], "distance_m": 1.0, "bearing_deg": 0.0}])


def test_without_common_to_world() -> None:
    rec = _record(success=False)
    rec["truth"]["common_to_world"] = None  # failed before the common frame was fixed
    fig = plot_mission(rec)
    assert "no common_to_world" in _title(fig)
    fig.savefig(io.BytesIO(), format="png")
    with Image.open(io.BytesIO(animate_mission(rec, frames=2))) as im:
        assert im.n_frames == 2


def test_slots_and_errors_are_drawn_where_a_turned_common_frame_puts_them() -> None:
    """A fleet that faced west at the start: its common frame is turned 90 deg in the world, and
    the slots and each follower's place are drawn turned (they were drawn unturned)."""
    rec = _record()
    turned = np.array([[0.0, -1.0], [1.0, 0.0]])  # 90 deg counter-clockwise
    rec["truth"]["common_to_world"] = [*OFFSET, 90.0]
    slots_world = np.asarray(SLOTS) @ turned.T + OFFSET
    finals = slots_world[ASSIGNMENT]
    rec["truth"]["final"] = [[*f, 90.0] for f in finals]
    starts = rec["truth"]["start"]
    rec["truth"]["paths"] = [
        [[0.0, *s], [20.0, *f]] for s, f in zip(starts, rec["truth"]["final"], strict=True)
    ]
    ax = plot_mission(rec).axes[0]
    centres = np.array([c.center for c in ax.patches])
    np.testing.assert_allclose(centres, slots_world, atol=1e-12)
    # each follower's red segment ends at its place: where it stands (zero length)
    red = [ln for ln in ax.lines if ln.get_color() == "tab:red" and len(ln.get_xdata()) == 2]
    for ln in red:
        np.testing.assert_allclose(ln.get_xydata()[0], ln.get_xydata()[1], atol=1e-12)
    assert len(red) == 2


def test_the_animations_legend_band_holds_no_robot_at_any_moment():
    """The legend sits in the map's upper right: the limits leave its band empty, whatever the
    robots' paths (it covered a robot that walked under it)."""
    import numpy as np
    from matplotlib.figure import Figure

    from fleetform.mission._figures import _legend_room, _limits

    rng = np.random.default_rng(4)
    for _ in range(20):
        paths = [rng.uniform(-3, 3, size=(30, 2)) * rng.uniform(0.2, 2.0, size=2)]
        ax = Figure().add_subplot()
        _limits(ax, [*paths, _legend_room(paths)], margin=0.35)
        y0, y1 = ax.get_ylim()
        assert np.vstack(paths)[:, 1].max() <= y1 - 0.28 * (y1 - y0)  # the top band is empty


def _room_record(size: float, distractors=(), contact=None) -> dict:
    """``_record``'s fleet (x 0.2-1.6, y 0.1-2.0) in a room of ``size`` metres centred on the
    origin, with ``distractors`` [(x, y, edge)] and optionally one contact at ``contact``."""
    rec = _record()
    rec["truth"]["room"] = {
        "size": size,
        "distractors": [{"x": x, "y": y, "size": e} for x, y, e in distractors],
    }
    if contact is not None:
        rec["contact_events"] = [
            {
                "robot": 1,
                "other": None,
                "phase": "walk",
                "t": 12.0,
                "x": contact[0],
                "y": contact[1],
            }
        ]
    return rec


def _cubes(ax) -> list:
    from fleetform.mission._figures import CUBE

    return [p for p in ax.patches if p.get_facecolor()[:3] == pytest.approx(CUBE)]


def _wall_in_view(ax, x: float) -> bool:
    x0, x1 = ax.get_xlim()
    return x0 < x < x1


def test_the_top_view_draws_the_wall_a_robot_touched_and_says_what_it_is() -> None:
    """A 4.6 m room (walls at +-2.3 m): the contact at x = 2.15, a robot's body against the east
    wall, is drawn with the wall in view and a legend entry naming the room."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plot_mission(_room_record(4.6, contact=(2.15, 0.6)))
    ax = fig.axes[0]
    assert _wall_in_view(ax, 2.3)
    assert "wall of the 4.6 m room\n(grey: outside it)" in _legend_texts(fig)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    legend = fig.legends[0].get_window_extent()
    assert fig.bbox.x0 <= legend.x0 and legend.x1 <= fig.bbox.x1  # not cut at the edge
    # what a user sees: beyond the wall the floor is grey, inside it white
    rgb = np.asarray(canvas.buffer_rgba())[..., :3]
    h = fig.bbox.height

    def pixel(x, y):
        px, py = ax.transData.transform((x, y))
        return rgb[round(h - py), round(px)]

    assert pixel(2.45, 0.3).max() < 235 and pixel(2.45, 0.3).min() > 200
    assert pixel(2.22, -0.2).min() > 245


def test_a_small_fleet_in_a_big_room_is_not_zoomed_out_to_the_room() -> None:
    """A 10 m room: its walls, 3 m and more from the fleet, are neither in view nor in the
    legend; the view keeps to the fleet."""
    fig = plot_mission(_room_record(10.0))
    ax = fig.axes[0]
    x0, x1 = ax.get_xlim()
    assert x1 - x0 < 3.0
    assert not _wall_in_view(ax, 5.0) and not _wall_in_view(ax, -5.0)
    assert not any(t.startswith("wall") for t in _legend_texts(fig))


def test_distractors_near_the_fleet_are_drawn_at_their_size_and_a_far_one_is_counted() -> None:
    """Cubes a camera could see (within 1.45 m of where a robot stood) are in view, drawn as
    orange squares of their edge; one 4 m away does not zoom the view out but is said."""
    near = [(-0.6, 1.0, 0.2), (2.3, 2.3, 0.3)]
    fig = plot_mission(_room_record(10.0, [*near, (-4.0, -4.0, 0.2)]))
    ax = fig.axes[0]
    cubes = {
        (
            round(c.get_x() + c.get_width() / 2, 6),
            round(c.get_y() + c.get_height() / 2, 6),
        ): c.get_width()
        for c in _cubes(ax)
    }
    for x, y, e in near:
        assert cubes[(x, y)] == pytest.approx(e)
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        assert x0 < x - e / 2 and x + e / 2 < x1 and y0 < y - e / 2 and y + e / 2 < y1
    assert not _wall_in_view(ax, -5.0)
    assert "orange distractor cube (1 more off the map)" in _legend_texts(fig)


def test_without_a_room_nothing_of_one_is_drawn() -> None:
    """A record without truth.room (NAOs over NAOqi, records before it): no wall, no cube."""
    for rec in (_record(), _record(truth=False)):
        fig = plot_mission(rec)
        assert not _cubes(fig.axes[0])
        assert not any("wall" in t or "distractor" in t for t in _legend_texts(fig))


def test_plot_mission_rejects_a_bad_room() -> None:
    rec = _room_record(2.0)
    rec["truth"]["room"]["size"] = "big"
    with pytest.raises(InputError, match="truth.room"):
        plot_mission(rec)
    rec["truth"]["room"] = {"size": 2.0, "distractors": [{"x": 0.0}]}
    with pytest.raises(InputError, match="truth.room"):
        plot_mission(rec)


def test_the_gif_draws_the_room_and_its_distractors_in_every_frame() -> None:
    from fleetform.mission._figures import CUBE, _Animation

    rec = _room_record(4.6, [(-0.6, 1.0, 0.25)], contact=(2.15, 0.6))
    anim = _Animation(rec, 3)
    texts = [t.get_text() for t in anim.ax.get_legend().get_texts()]
    assert "wall of the 4.6 m room\n(grey: outside it)" in texts
    assert "orange distractor cube" in texts
    assert _wall_in_view(anim.ax, 2.3)
    anim.draw(anim.t1, 2)  # (the equal aspect places the axes when drawn)
    x, y = anim.ax.transData.transform((-0.6, 1.0))
    row, col = round(anim.fig.bbox.height - y), round(x)
    with Image.open(io.BytesIO(animate_mission(rec, frames=3))) as im:
        for k in range(3):
            im.seek(k)
            got = np.asarray(im.convert("RGB"))[row, col] / 255
            np.testing.assert_allclose(got, CUBE, atol=0.08)


@pytest.mark.parametrize("radius", [0.2, 0.3])
def test_slots_are_drawn_at_the_planning_radius_the_legend_names(radius) -> None:
    """The planner keeps discs of the profile's radius apart (they touch at 2 x radius): the
    slot circles are drawn at that radius, and the legend says so (it said "NAO, r = 0.15 m"
    beside circles the planner keeps 0.4 m apart)."""
    from matplotlib.patches import Circle

    rec = _record()
    rec["profile"] = {"name": "nao", "radius": radius}
    fig = plot_mission(rec)
    circles = [p for p in fig.axes[0].patches if isinstance(p, Circle)]
    assert len(circles) == len(SLOTS)
    assert all(c.get_radius() == pytest.approx(radius) for c in circles)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    legend = fig.legends[0].get_window_extent()
    assert fig.bbox.x0 <= legend.x0 and legend.x1 <= fig.bbox.x1  # not cut at the edge
    assert f"planned slot (the planner's disc,\nr = {radius:g} m)" in _legend_texts(fig)
    from fleetform.mission._figures import _Animation

    anim = _Animation(rec, 2)
    texts = [t.get_text() for t in anim.ax.get_legend().get_texts()]
    assert f"planned slot (planner's r = {radius:g} m)" in texts
    assert "robot (id), body r = 0.15 m" in texts
    assert all(d.get_radius() == pytest.approx(0.15) for d in anim.marks.discs)


def test_a_record_without_a_planning_radius_draws_slots_as_a_naos_body() -> None:
    from matplotlib.patches import Circle

    rec = _record()
    rec["profile"] = {"name": "old"}
    fig = plot_mission(rec)
    circles = [p for p in fig.axes[0].patches if isinstance(p, Circle)]
    assert all(c.get_radius() == pytest.approx(0.15) for c in circles)
    assert "planned slot (a NAO's body,\nr = 0.15 m)" in _legend_texts(fig)


def _phases(*named: tuple[str, float]) -> list[dict]:
    """Phase records; a plan phase that made a plan has a summary naming it."""
    return [
        {"name": name, "sim_seconds": dt, "wall_seconds": 0.0, "notes": [],
         "summary": "min-squared, synchronized, leader robot 1" if name == "plan" else ""}
        for name, dt in named
    ]  # fmt: skip


def _slots_shown(anim) -> list[bool]:
    return sorted({a.get_visible() for a in anim.plan_artists})


def test_the_gif_draws_the_plan_only_from_when_it_was_made() -> None:
    """Searching from 0 to 5 s, the plan made at 5 s: no slot or pattern line before it (they
    were drawn from the first frame, during the search), all of them after it."""
    from fleetform.mission._figures import _Animation

    rec = _record()
    rec["phases"] = _phases(("search", 5.0), ("exchange", 0.0), ("localize", 0.0), ("plan", 0.0), ("walk", 15.0))  # fmt: skip
    anim = _Animation(rec, 5)
    assert len(anim.plan_artists) == len(SLOTS) + len(SLOTS) - 1  # circles and parent links
    anim.draw(4.9, 0)
    assert _slots_shown(anim) == [False]
    assert "phase: search" in anim.marks.clock.get_text()
    anim.draw(5.0, 1)
    assert _slots_shown(anim) == [True]
    anim.draw(anim.t1, 4, every_contact=True)
    assert _slots_shown(anim) == [True]


def test_a_replanned_mission_draws_the_replan_from_its_own_time_and_says_so() -> None:
    """The record keeps the last plan only: the first walk's plan is not drawn, the replan's
    slots come at its time, and the clock says why none are drawn in between; mission.png's
    legend says its slots are the last of 2 plans."""
    from fleetform.mission._figures import _Animation

    rec = _record()
    rec["phases"] = _phases(
        ("search", 2.0), ("plan", 0.0), ("walk", 4.0), ("back-off", 2.0),
        ("search", 2.0), ("plan", 0.0), ("walk", 10.0),
    )  # fmt: skip
    anim = _Animation(rec, 4)
    anim.draw(1.0, 0)
    assert _slots_shown(anim) == [False] and "not recorded" not in anim.marks.clock.get_text()
    anim.draw(7.0, 1)  # the first walk is over, the replan not made
    assert _slots_shown(anim) == [False]
    assert "1st plan not recorded,\nreplan's slots at 10.0 s" in anim.marks.clock.get_text()
    anim.draw(10.0, 2)
    assert _slots_shown(anim) == [True] and "not recorded" not in anim.marks.clock.get_text()
    assert any("(the last of 2 plans)" in t for t in _legend_texts(plot_mission(rec)))


def test_a_failed_replan_leaves_the_first_plan_drawn_from_its_time() -> None:
    """A plan phase that failed ("failed: every robot told to stop") made no plan: the record's
    plan is the first one, drawn from the first plan phase."""
    from fleetform.mission._figures import _Animation

    rec = _record()
    rec["phases"] = _phases(("search", 2.0), ("plan", 0.0), ("walk", 4.0), ("search", 2.0), ("plan", 0.0))  # fmt: skip
    rec["phases"][-1]["summary"] = "failed: every robot told to stop"  # as the mission says
    anim = _Animation(rec, 3)
    anim.draw(3.0, 1)
    assert _slots_shown(anim) == [True]
    assert not any("plans)" in t for t in _legend_texts(plot_mission(rec)))


def test_the_gifs_robot_ids_are_bold_white_on_a_dark_outline_clear_of_the_heading_tick() -> None:
    """The ids were small white digits, crossed by the heading tick, unreadable on light discs."""
    from fleetform.mission._figures import _Animation

    rec = _record()
    anim = _Animation(rec, 2)
    anim.draw(0.0, 0)
    for i, (label, tick) in enumerate(zip(anim.marks.ids, anim.marks.ticks, strict=True)):
        assert label.get_fontsize() >= 9 and label.get_fontweight() == "bold"
        assert label.get_path_effects(), "no outline"
        root = tick.get_xydata()[0]
        assert np.hypot(*(root - rec["truth"]["start"][i][:2])) >= 0.08  # off the digit


def test_a_detection_the_search_did_not_use_is_a_grey_dashed_box_saying_why() -> None:
    """A NAO measured beyond the range the mission keeps (``used`` False) is not drawn as a green
    "NAO found": a dashed grey box edged in black, its caption and a second key line say so."""
    from fleetform.mission._figures import _caption, _key

    img = np.full((240, 320, 3), 90, dtype=np.uint8)
    dropped = {
        "box": [200, 100, 40, 60], "distance_m": 1.77, "bearing_deg": -63.1, "used": False,
        "range_m": 1.595, "neighbour_m": 1.77,
    }  # fmt: skip
    used = {**DETECTIONS[0], "used": True}
    out = draw_detections(img, [used, dropped])
    x, y, w, h = (2 * v for v in dropped["box"])
    top = out[y, x : x + w]
    assert not (top == (0, 255, 0)).all(axis=1).any()  # no green on its outline
    grey = (top == (185, 185, 185)).all(axis=1)
    assert grey.any() and not grey.all()  # dashed
    x, y, w, h = (2 * v for v in used["box"])
    assert (out[y, x : x + w] == (0, 255, 0)).all()  # the used one stays green
    assert _caption(dropped) == "1.77 m, -63.1 deg: beyond 1.595 m, not used"
    # seen within the range in this frame, dropped by the NAO's more central view
    assert _caption({**dropped, "distance_m": 1.5}).endswith("not used (1.77 m centred)")
    assert _caption(used) == "1.02 m, +12.5 deg"
    key = _key([used, dropped])
    assert key[1] == "grey dashed box: a NAO measured beyond 1.595 m, not used by the mission"
    assert len(_key([used])) == 1
    one_line = draw_detections(img, [used])
    assert out.shape[0] > one_line.shape[0] + 10  # the second key strip


def test_captions_of_boxes_side_by_side_do_not_cover_each_other() -> None:
    img = np.full((240, 320, 3), 90, dtype=np.uint8)
    a = {"box": [100, 80, 40, 60], "distance_m": 1.02, "bearing_deg": 12.5}
    b = {"box": [150, 80, 40, 60], "distance_m": 1.31, "bearing_deg": 2.5}
    alone = draw_detections(img, [a])[: 2 * 80]  # the frame above the boxes: a's caption
    both = draw_detections(img, [a, b])[: 2 * 80]
    x = 2 * 100
    assert np.array_equal(both[:, x : x + 2 * 50], alone[:, x : x + 2 * 50])


def test_the_gifs_timeline_names_its_phases_and_skips_those_that_took_no_time() -> None:
    """Exchange, localize and plan take no simulated time: they get no band (the two greys
    alternated through them, and search and walk came out the same shade) and the caption
    names them; each band that took time has its phase's colour, and its name where it fits."""
    from matplotlib.colors import to_hex

    from fleetform.mission._figures import _Animation

    rec = _record()
    zero = {"sim_seconds": 0.0, "wall_seconds": 0.0, "summary": "", "notes": []}
    rec["phases"][1:1] = [{**zero, "name": n} for n in ("exchange", "localize", "plan")]
    rec["phases"].append({**zero, "name": "correct", "sim_seconds": 0.1})
    anim = _Animation(rec, 2)
    bands = anim.timeline.bands
    assert [name for name, _band in bands] == ["search", "walk", "correct"]
    colours = [to_hex(band.get_facecolor()) for _name, band in bands]
    assert len(set(colours)) == 3, colours
    shown = [t.get_text() for t in anim.timeline.names if t.get_visible()]
    assert shown == ["search", "walk"]  # 'correct' has 0.1 s of 20: no room for its name
    captions = [t.get_text() for t in anim.fig.texts]
    assert any("exchange, localize, plan: no simulated time" in c for c in captions), captions


@pytest.mark.parametrize(
    ("mission", "how"),
    [
        ({"schedule": "synchronized", "closed_loop": True}, "(nao, synchronized, closed loop)"),
        ({"schedule": "leader-first", "closed_loop": False}, "(nao, leader-first, open loop)"),
        (None, "(nao)"),
    ],
)
def test_the_titles_name_the_schedule_and_the_loop(mission, how) -> None:
    """A synchronized closed-loop run and a leader-first open-loop one had the same titles."""
    from fleetform.mission._figures import _Animation

    rec = {**_record(), "mission": mission}
    assert _title(plot_mission(rec)).startswith(f"3 robots {how}, seed 11: success")
    assert _Animation(rec, 2).ax.get_title() == f"3 robots {how}, seed 11: success"


@pytest.mark.parametrize("below", [0.06, 0.08, 0.16])
def test_an_error_label_keeps_off_start_ids_and_heading_lines(below) -> None:
    """A follower's "1.5 cm" sat on a start's id ("7") and heading lines crossed error labels:
    each goes round its point where it meets neither."""
    rec = _record()
    finals = rec["truth"]["final"]
    for f in finals:
        f[2] = -60.0  # heading ticks up-right, through where a label may go
    start = [finals[0][0] + 0.02, finals[0][1] - below, 0.0]
    rec["truth"]["start"][0] = start
    rec["truth"]["paths"][0][0][1:] = start
    rec["truth"]["paths"][0][1][1:] = start
    fig = plot_mission(rec)
    ax = fig.axes[0]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    r = FigureCanvasAgg(fig).get_renderer()
    errors = [t.get_window_extent(r) for t in ax.texts if t.get_text().endswith(" cm")]
    ids = [t.get_window_extent(r) for t in ax.texts if t.get_text().isdigit()]
    assert len(errors) == 2 and len(ids) == 3
    ticks = [ln for ln in ax.lines if ln.get_color() == "black" and len(ln.get_xydata()) == 2]
    assert len(ticks) == 3
    for box in errors:
        assert not any(box.overlaps(i) for i in ids), (box, ids)
        for tick in ticks:
            a, b = ax.transData.transform(tick.get_xydata())
            pts = a + np.linspace(0, 1, 20)[:, None] * (b - a)
            assert not any(box.contains(*p) for p in pts), box
