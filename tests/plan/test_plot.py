"""plan.png: every mark named in the legend, large fleets still readable, NOT SAFE said."""

import dataclasses
import warnings

import numpy as np
from matplotlib.collections import LineCollection

from fleetform.geometry import jittered_fleet
from fleetform.plan import (
    DRAW_EVERY_ROBOT_MAX,
    TRAJECTORY_SAMPLE,
    PlanGuaranteeWarning,
    PlanSafetyWarning,
    plan_formation,
    plot_plan,
    pyramid_pattern,
)


def _legend(fig):
    (ax,) = [a for a in fig.axes if a.get_legend() is not None]
    return ax, [t.get_text() for t in ax.get_legend().get_texts()]


def _segments(ax):
    return sum(len(c.get_segments()) for c in ax.collections if isinstance(c, LineCollection))


def test_every_mark_of_a_plan_with_obstacles_is_in_the_legend():
    p = jittered_fleet(8, rng=4)
    obs = jittered_fleet(3, rng=5) + [30.0, 0.0]
    plan = plan_formation(p, obstacles=obs)
    assert plan.leader == -1  # an obstacle holds slot 0: no leader's slot to draw
    ax, labels = _legend(plot_plan(plan, obs))
    assert labels == [
        "start",
        "straight trajectory",
        "slot",
        "parent link (pattern)",
        "obstacle's slot",
        "obstacle",
    ]
    # one line per trajectory and one per parent link: every robot is drawn
    assert _segments(ax) == 8 + 10
    plan = plan_formation(p)
    assert plan.leader >= 0
    _, labels = _legend(plot_plan(plan))
    assert labels == [
        "start",
        "straight trajectory",
        "slot",
        "parent link (pattern)",
        "leader's slot",
    ]


def test_a_large_fleet_is_drawn_as_a_density_and_a_sample():
    n = DRAW_EVERY_ROBOT_MAX + 500
    plan = plan_formation(jittered_fleet(n, rng=1))
    fig = plot_plan(plan)
    ax, labels = _legend(fig)
    assert labels[0].startswith("starts (density")
    assert f"{TRAJECTORY_SAMPLE} of {n:,}" in labels[1]
    assert _segments(ax) == TRAJECTORY_SAMPLE  # not 1,500 lines and 1,499 links
    assert "parent links left out" in fig.get_supxlabel()


def test_a_large_fleets_leader_mark_is_drawn_whole():
    """The leader's slot, a mark of fixed size at the pattern's edge, sat on the axes' edge of a
    large fleet's picture and was cut in half."""
    plan = plan_formation(jittered_fleet(DRAW_EVERY_ROBOT_MAX + 500, rng=1))
    ax, _ = _legend(plot_plan(plan))
    fig = ax.figure
    fig.canvas.draw()
    x, y = ax.transData.transform(plan.slots[0])  # pixels
    box = ax.get_window_extent()
    r = np.sqrt(60) / 2 * fig.dpi / 72  # the mark's radius (s=60 points squared), pixels
    assert box.x0 + r <= x <= box.x1 - r and box.y0 + r <= y <= box.y1 - r


def test_an_unsafe_plan_says_not_safe_in_its_title():
    p = np.array([[0.0, 0.0], [0.5, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlanSafetyWarning)
        warnings.simplefilter("ignore", PlanGuaranteeWarning)
        plan = plan_formation(p, radius=0.24, spacing=0.5, angle_deg=80.0)
    assert not plan.stats.safe  # the precondition, not a branch
    ax, _ = _legend(plot_plan(plan))
    assert ax.get_title().startswith("NOT SAFE")
    safe = plan_formation(jittered_fleet(6, rng=2))
    assert "NOT SAFE" not in _legend(plot_plan(safe))[0].get_title()


def test_a_pattern_too_dense_for_dots_is_drawn_as_its_outline():
    """100,000 slots as dots were one black mass that hid the starts and trajectories."""
    from fleetform.plan._plot import _dots_merge

    def alone(n):
        slots = pyramid_pattern(n).slots
        return _dots_merge(slots, float(np.ptp(slots, axis=0).max()))

    assert not alone(5_000)  # 5,000 dots stay apart
    assert alone(20_000)
    plan = plan_formation(jittered_fleet(DRAW_EVERY_ROBOT_MAX + 500, rng=1))
    assert "slot" in _legend(plot_plan(plan))[1]
    dense = dataclasses.replace(plan, slots=plan.slots * 0.02)  # the same count, packed tight
    labels = _legend(plot_plan(dense))[1]
    assert "slot" not in labels
    assert any(t.startswith(f"pattern: {len(plan.slots):,} slots, outline") for t in labels)


def test_the_title_counts_one_crossing_in_the_singular():
    """It read "1 crossings"."""
    plan = plan_formation(jittered_fleet(6, rng=2))
    one = dataclasses.replace(plan, stats=dataclasses.replace(plan.stats, crossings=1))
    assert "\n1 crossing trajectory pair (" in _legend(plot_plan(one))[0].get_title()
    assert "\n0 crossing trajectory pairs (" in _legend(plot_plan(plan))[0].get_title()
    many = dataclasses.replace(plan, stats=dataclasses.replace(plan.stats, crossings=5056772))
    assert "\n5,056,772 crossing trajectory pairs (" in _legend(plot_plan(many))[0].get_title()
