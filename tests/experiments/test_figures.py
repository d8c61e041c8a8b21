"""The study's figures (errors.png, examples.png, obstacles.png) name every mark they draw."""

import dataclasses

import numpy as np
from matplotlib.patches import Circle

from fleetform.experiments import (
    MissionConfig,
    plot_errors,
    plot_examples,
    plot_obstacle_run,
    run_study,
    simulate_mission,
)
from fleetform.experiments._figures import _heading_name
from fleetform.plan._plot import LINK


def _labels(legend):
    return [t.get_text() for t in legend.get_texts()]


def test_errors_name_the_threshold_and_the_envelope_apart():
    study = run_study(MissionConfig(robots=5), runs=4, seed=0)
    fig = plot_errors(study, {"r_d": 0.3, "r_phi": 0.15}, "five robots")
    for ax in fig.axes:
        labels = _labels(ax.get_legend())
        assert labels[0] == "paper's envelope (+-30 %)" or labels[0] == "paper's envelope (+-15 %)"
        assert labels[-1] == "success threshold (+-30 %)"
        assert "n = 16 followers of 4 runs" in ax.get_title()
    # where the envelope and the threshold meet, a band and a dashed line: no mixed colour
    from matplotlib.colors import to_rgba

    ax = fig.axes[0]
    assert [(ln.get_linestyle(), ln.get_color()) for ln in ax.lines] == [("--", "tab:red")] * 2
    bands = [p for p in ax.patches if p.get_facecolor() == to_rgba("tab:blue", 0.12)]
    assert len(bands) == 1 and bands[0].get_zorder() < min(ln.get_zorder() for ln in ax.lines)
    assert fig._suptitle.get_text() == "five robots"
    # a title naming the noise and the method is wrapped, not run past the figure's edges
    long = "5 robots, 4 runs, seed 0\n" + "noise (delta_d_ij 0.1), method ... " * 5
    lines = plot_errors(study, None, long)._suptitle.get_text().splitlines()
    assert lines[0] == "5 robots, 4 runs, seed 0" and len(lines) > 2
    assert max(len(line) for line in lines) <= 110


def test_errors_say_when_failed_runs_are_left_out():
    study = run_study(MissionConfig(robots=5), runs=4, seed=0)
    first = study.records[0]
    failed = dataclasses.replace(
        first, failure="localize: no map", r_d=np.zeros(0), r_phi=np.zeros(0)
    )
    study.records[0] = failed
    fig = plot_errors(study)
    assert "n = 12 followers of 3 of 4 runs" in fig.axes[0].get_title()
    assert "1 run(s) failed" in fig._suptitle.get_text()


def test_examples_draw_starts_goals_and_parent_links_and_name_them():
    results = [simulate_mission(MissionConfig(robots=n), n) for n in (4, 6)]
    fig = plot_examples(results, "method fleetform")
    assert fig._suptitle.get_text() == "method fleetform"
    # a long title (the noise, the method, a sensing range) is wrapped to the figure's width
    long = "noise (delta_d_ij 0.1, delta_d_i 0.1, delta_eta_i 0.05), " * 4
    wrapped = plot_examples(results, long.strip())._suptitle.get_text().splitlines()
    assert len(wrapped) > 1 and max(map(len, wrapped)) <= 100
    (legend,) = fig.legends
    labels = _labels(legend)
    for want in ("start", "path walked", "goal: its slot in the pattern (dashed)"):
        assert want in labels
    assert "parent link (r_d, r_phi measured along it)" in labels
    # one grey line per follower in the bottom panels: the links the errors are measured along
    axes = np.asarray(fig.axes).reshape(2, 2)
    for c, res in enumerate(results):
        grey = [ln for ln in axes[1, c].lines if ln.get_color() == LINK]
        assert len(grey) == len(res.errors.follower) == res.config.robots - 1
        dashed = [
            p for p in axes[1, c].patches if isinstance(p, Circle) and p.get_linestyle() == "--"
        ]
        assert len(dashed) == res.config.robots  # every goal


def test_obstacle_panels_name_the_direction_the_robots_really_moved():
    result = simulate_mission(MissionConfig(robots=8, obstacles=7), 0)
    assert result.obstacle is not None and result.obstacle.direction != "none"
    fig = plot_obstacle_run(result)
    (legend,) = fig.legends
    assert "slot counted for an obstacle (dotted)" in _labels(legend)
    title = fig.axes[2].get_title()
    assert f"{result.obstacle.direction} in the pyramid frame" in title
    # the planned shift (common frame, parallel to the world) names the same compass direction
    assert f"{_heading_name(result.obstacle.shift)} in this figure" in title
    # (e): every robot drawn where the refill started (hollow) and where it ended (filled)
    e = fig.axes[4]
    discs = [p for p in e.patches if isinstance(p, Circle) and p.get_edgecolor()[0] > 0.8]
    hollow = [p for p in discs if not p.get_fill()]
    assert len(hollow) == 8 and len(discs) - len(hollow) == 8


def test_compass_names_follow_the_world_frame():
    assert _heading_name(np.array([1.0, 0.0])) == "east"
    assert _heading_name(np.array([0.0, 1.0])) == "north"
    assert _heading_name(np.array([1.0, -1.0])) == "south-east"
    assert _heading_name(np.array([0.0, 0.0])) == "nowhere"


def test_every_run_failed_says_so_instead_of_an_empty_histogram():
    study = run_study(MissionConfig(robots=5), runs=2, seed=0)
    study.records[:] = [
        dataclasses.replace(r, failure="localize: no map", r_d=np.zeros(0), r_phi=np.zeros(0))
        for r in study.records
    ]
    fig = plot_errors(study)
    assert "every run failed" in fig.axes[0].texts[0].get_text()
    assert "followers per bin" not in _labels(fig.axes[0].get_legend())


def test_a_failed_mission_names_only_what_it_drew():
    from fleetform.experiments._mission import _failed

    result = simulate_mission(MissionConfig(robots=4), 1)
    failed = _failed(
        result.config, result.initial, result.obstacles, result.path, "localize: no map"
    )
    (legend,) = plot_examples([failed]).legends
    labels = _labels(legend)
    assert "leader (where it ended)" not in labels  # no plan, no leader
    assert "goal: its slot in the pattern (dashed)" not in labels
    assert "parent link (r_d, r_phi measured along it)" not in labels
    assert "where a robot ended" in labels


def test_a_failed_run_is_not_drawn_as_a_perfect_one():
    """A run with no follower measured read "max |r_d| 0 %, max |r_phi| 0 %", its failure ran past
    the panel, and obstacles.png drew the robots at their starts as the basic pyramid."""
    from fleetform.experiments._mission import _failed

    result = simulate_mission(MissionConfig(robots=4), 1)
    why = "localization: the fleet is not connected: " + "robot(s) 0, 1 have no neighbour; " * 6
    failed = _failed(result.config, result.initial, result.obstacles, result.path, why)
    fig = plot_examples([failed])
    title = fig.axes[1].get_title()
    assert "no follower measured" in title and "0 %" not in title
    assert max(len(line) for line in title.splitlines()) <= 40 and title.endswith("...")
    failed = simulate_mission(MissionConfig(robots=8, obstacles=7, sensing_range=2.0), 0)
    assert failed.failure.startswith("localization") and not failed.path.phases
    titles = [ax.get_title() for ax in plot_obstacle_run(failed).axes[:6]]
    assert all(t.endswith(": not reached") for t in titles[1:5]), titles
    assert titles[5].startswith("(f) final pyramid: no follower measured"), titles


def test_the_examples_title_names_what_differs_from_the_defaults():
    from fleetform._cli.montecarlo import _examples_title

    assert "sensing range" not in _examples_title(MissionConfig())
    title = _examples_title(MissionConfig(obstacles=7, sensing_range=1.9))
    assert title.endswith(", 7 obstacles, sensing range 1.9 m"), title


def test_a_translation_that_found_no_path_is_not_drawn_or_recorded_as_decided(monkeypatch):
    """It recorded direction "none" (which says no obstacle was near) and drew (d) and (e) as if
    the pyramid had moved and had nothing to refill."""
    from fleetform.experiments import _obstacles

    monkeypatch.setattr(_obstacles._Procedure, "choose_translation", lambda self, seen: None)
    for seed in range(10):
        result = simulate_mission(MissionConfig(robots=8, obstacles=7), seed)
        if result.failure:
            break
    assert "no obstacle-free translation path" in result.failure  # (the precondition)
    assert result.to_json()["direction"] is None
    titles = [ax.get_title() for ax in plot_obstacle_run(result).axes[:6]]
    assert titles[2] == "(c) moving out of the obstacles' area: no free path, failed", titles
    assert titles[3].endswith(": not reached") and titles[4].endswith(": not reached"), titles
