"""``fleetform mission`` and ``fleetform demo``: outputs, exit codes, bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from PIL import Image

from fleetform.cli import main

pytestmark = pytest.mark.sim


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_demo_runs_the_three_nao_mission_and_writes_every_output(tmp_path, capsys):
    out = tmp_path / "demo"
    code, text, err = run(["demo", "--out", str(out)], capsys)
    assert code == 0, err
    record = json.loads((out / "mission.json").read_text())
    assert record["success"] and record["robots"] == 3 and record["profile"]["name"] == "nao"
    assert record["max_error_m"] <= 0.1 and record["contacts"] == 0
    with Image.open(out / "mission.png") as png:
        assert png.size[0] > 400
    with Image.open(out / "mission.gif") as gif:
        assert gif.n_frames > 10
    frames = sorted((out / "frames").iterdir())
    assert frames and all(f.suffix == ".png" for f in frames)
    assert json.loads((out / "scene.json").read_text())["robots"]
    assert "pyramid built" in err and "where to go next" in text
    # docs/formats.md's mission.json `truth` names its keys as they are (the README said "starts,
    # final poses"), and every field of mission.json has its row there
    root = Path(__file__).parents[2]
    formats = (root / "docs" / "formats.md").read_text()
    table = formats[formats.index("## mission.json") : formats.index("### fleet up's additions")]
    rows = dict(re.findall(r"^\| (.*?) \| (.*) \|$", table, flags=re.M))
    assert set(re.findall(r"`(\w+)`", rows["`truth`"])) == set(record["truth"])
    assert set(record) <= {f for cell in rows for f in re.findall(r"`(\w+)`", cell)}
    # ... and the README's table of formats names every field of mission.json too
    readme = (root / "README.md").read_text()
    row = next(line for line in readme.splitlines() if line.startswith("| mission.json |"))
    assert set(record) <= set(re.findall(r"`(\w+)`", row))
    # the leader and every robot's heading are measured too, and said
    assert record["leader_error_m"] <= 0.1
    headings = record["heading_errors_deg"]
    assert len(headings) == 3 and record["max_heading_error_deg"] == max(map(abs, headings))
    assert record["max_heading_error_deg"] < 10.0
    assert f"headings within {record['max_heading_error_deg']:.1f} deg" in err


def test_mission_json_summary_and_a_scene_run_again(tmp_path, capsys):
    first = tmp_path / "first"
    code, text, _ = run(
        ["mission", "--robots", "3", "--seed", "0", "--out", str(first), "--json", "--no-gif"],
        capsys,
    )
    assert code == 0
    summary = json.loads(text)
    assert summary["success"] and [p["name"] for p in summary["phases"]][0] == "search"
    assert not (first / "mission.gif").exists()
    again = tmp_path / "again"
    code, text, _ = run(
        [
            "mission",
            "--scene",
            str(first / "scene.json"),
            "--out",
            str(again),
            "--json",
            "--no-gif",
            "--no-frames",
        ],
        capsys,
    )
    assert code == 0
    assert json.loads(text)["max_error_m"] == summary["max_error_m"]
    assert not (again / "frames").exists()


def test_a_failed_mission_exits_1_and_says_why(tmp_path, capsys):
    scene = tmp_path / "scene.json"
    robots = [{"x": 0.0, "y": 0.0}, {"x": 0.8, "y": 0.1}, {"x": -3.5, "y": 0.0}]
    scene.write_text(json.dumps({"robots": robots, "seed": 1}))
    out = tmp_path / "out"
    code, _, err = run(["mission", "--scene", str(scene), "--out", str(out), "--no-gif"], capsys)
    assert code == 1
    record = json.loads((out / "mission.json").read_text())
    assert not record["success"] and record["failure"].startswith("localize")
    assert "mission failed" in err and "robot" in err
    # the scene's seed ran, and is the one recorded (0, --seed's old default, was)
    assert record["seed"] == 1 == json.loads((out / "scene.json").read_text())["seed"]
    argv = ["mission", "--scene", str(scene), "--seed", "5", "--out", str(out), "--no-gif"]
    code, _, err = run(argv, capsys)
    assert code == 1, err
    record = json.loads((out / "mission.json").read_text())
    assert record["seed"] == 5 == json.loads((out / "scene.json").read_text())["seed"]


def test_the_record_holds_the_scenes_room_for_the_pictures(tmp_path, capsys):
    """mission.json's truth carries the room's size and its distractor cubes, as the scene gives
    them, so that mission.png and mission.gif draw its walls and cubes (a mission that fails
    early writes them too)."""
    scene = tmp_path / "scene.json"
    robots = [{"x": 0.0, "y": 0.0}, {"x": 0.8, "y": 0.1}, {"x": -3.5, "y": 0.0}]
    cubes = [{"x": 1.2, "y": 1.1, "size": 0.25}, {"x": -0.8, "y": 0.9, "size": 0.2}]
    scene.write_text(json.dumps({"robots": robots, "distractors": cubes, "room_size": 9.0}))
    out = tmp_path / "out"
    code, _, err = run(
        ["mission", "--scene", str(scene), "--out", str(out), "--no-gif", "--no-frames"], capsys
    )
    assert code == 1, err
    record = json.loads((out / "mission.json").read_text())
    assert record["truth"]["room"] == {"size": 9.0, "distractors": cubes}


BAD_SCENES = [
    ({"robots": [{"x": 0, "y": 0}, {"x": 0.1, "y": 0}]}, "overlaps"),
    ({"robots": [{"x": 0, "y": 0}, {"x": 9, "y": 0}]}, "outside the room"),
    ({"robots": [{"x": 0, "y": 0}, {"x": 0.8, "y": 0, "theta_deg": 90}]}, "different ways"),
    ({"robots": [{"x": 0, "y": 0}]}, "needs 2"),
    ({"robots": [{"x": "NaN", "y": 0}, {"x": 1, "y": 0}]}, "robots.0.x"),
]


@pytest.mark.parametrize(("scene", "words"), BAD_SCENES)
def test_bad_scenes_get_one_line_and_exit_2_and_nothing_written(tmp_path, capsys, scene, words):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "out"
    code, _, err = run(["mission", "--scene", str(path), "--out", str(out)], capsys)
    assert code == 2 and words in err and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.parametrize("robots", [[], [{"x": 0, "y": 0}]])
def test_a_scene_with_too_few_robots_is_named(tmp_path, capsys, robots):
    """ "the scene has 0 robot(s); a mission needs 2 or more" did not say which scene."""
    path = tmp_path / "few.json"
    path.write_text(json.dumps({"robots": robots}))
    out = tmp_path / "out"
    code, _, err = run(["mission", "--scene", str(path), "--out", str(out)], capsys)
    assert code == 2 and not out.exists()
    assert err.splitlines() == [
        f"fleetform: error: {path}: the scene has {len(robots)} robot(s); a mission needs 2 or more"
    ]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["mission", "--out", "X"], "exactly one of"),
        (["mission", "--robots", "3", "--profile", "nope", "--out", "X"], "unknown profile"),
        (["mission", "--robots", "3", "--schedule", "never", "--out", "X"], "schedule"),
        (["mission", "--naoqi", "127.0.0.1:1", "--seed", "3", "--out", "X"], "--seed goes with"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, argv, words):
    argv = [str(tmp_path / a) if a == "X" else a for a in argv]
    code, _, err = run(argv, capsys)
    assert code == 2 and words in err, err
    assert not (tmp_path / "X").exists()


@pytest.mark.parametrize("world", [["--robots", "3"], ["--naoqi", "tcp://127.0.0.1:1,127.0.0.1:2"]])
def test_a_mission_of_naos_refuses_the_paper_simulations_range(tmp_path, capsys, world):
    """paper-sim's robots see each other out to 3.625 m; a NAO's camera recognises NAOs out to
    1.45 m, and beyond it the reports break the bounds localization relies on: one line naming
    the profile, the field and the maximum, exit 2, before a world is built or a robot is
    contacted, nothing written."""
    out = tmp_path / "out"
    code, _, err = run(["mission", *world, "--profile", "paper-sim", "--out", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "profile paper-sim: field 'sensing_range': must be at most 1.45 m" in err
    assert "2D simulation" in err
    assert not out.exists()


@pytest.mark.parametrize("world", [["--robots", "3"], ["--naoqi", "tcp://127.0.0.1:1,127.0.0.1:2"]])
def test_a_mission_of_naos_refuses_a_profile_radius_below_their_bodies(tmp_path, capsys, world):
    """A radius the planner takes (it plans point robots) would plan NAOs into each other: one
    line naming the file, the field and the minimum, exit 2, before a world is built or a robot
    is contacted (nothing listens on those ports), nothing written."""
    from fleetform.sim import ROBOT_RADIUS_M

    path = tmp_path / "points.json"
    path.write_text(json.dumps({"base": "nao", "radius": 0.1}))
    out = tmp_path / "out"
    code, _, err = run(["mission", *world, "--profile", str(path), "--out", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert str(path) in err and "field 'radius'" in err
    assert f"at least {ROBOT_RADIUS_M:g} m" in err
    assert not out.exists()


def test_demo_refuses_a_file_where_its_folder_goes(tmp_path, capsys):
    f = tmp_path / "keep.json"
    f.write_text("{}")
    code, _, err = run(["demo", "--out", str(f)], capsys)
    assert code == 2 and "not a folder" in err
    assert f.read_text() == "{}"


def test_mission_and_sim_serve_take_a_fleet_facing_any_one_way_and_refuse_one_facing_two(
    tmp_path, capsys
):
    """Both build the same world from a scene: a fleet all facing 90 deg runs (`mission --scene`
    refused it before, `sim serve --scene` did not); a fleet facing two ways is refused by both
    with the same line, before anything is served or written."""
    west = tmp_path / "west.json"
    robots = [{"x": 0, "y": 0}, {"x": 0.9, "y": 0}, {"x": 0.4, "y": 0.8}]
    west.write_text(json.dumps({"robots": [{**r, "theta_deg": 90} for r in robots]}))
    out = tmp_path / "west"
    code, _, err = run(["mission", "--scene", str(west), "--out", str(out), "--no-gif"], capsys)
    assert code == 0, err
    assert json.loads((out / "mission.json").read_text())["success"]
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"robots": [robots[0], {**robots[1], "theta_deg": 90}]}))
    lines = []
    for argv in (
        ["mission", "--scene", str(two), "--out", str(tmp_path / "no")],
        ["sim", "serve", "--scene", str(two), "--base-port", "0", "--seconds", "0"],
    ):
        code, text, err = run(argv, capsys)
        assert code == 2 and err.count("\n") == 1 and not text, err
        lines.append(err)
    assert lines[0] == lines[1] and "face different ways (theta_deg 0, 90;" in lines[0]
    assert lines[0].startswith(f"fleetform: error: {two}: the scene's robots")  # the file named
    assert not (tmp_path / "no").exists()


def test_sim_serve_says_which_scenes_it_refuses_and_names_the_file(tmp_path, capsys):
    """`sim serve` refused robots closer than 0.4 m and robots facing two ways without naming
    the scene file, and neither its --help nor docs/sim.md said it would."""
    close = tmp_path / "close.json"
    close.write_text(json.dumps({"robots": [{"x": 0, "y": 0}, {"x": 0.35, "y": 0}]}))
    argv = ["sim", "serve", "--scene", str(close), "--base-port", "0", "--seconds", "0"]
    code, text, err = run(argv, capsys)
    assert code == 2 and not text and err.count("\n") == 1, err
    assert err.startswith(f"fleetform: error: {close}: robots 0 and 1 start 0.35 m apart")
    code, text, _ = run(["sim", "serve", "--help"], capsys)
    assert code == 0
    said = " ".join(text.replace("│", " ").split())
    assert "must all face one way (within 1 degree) and start at least 0.4 m apart" in said


def test_a_reason_with_brackets_is_printed_as_written_not_as_markup(tmp_path):
    """Rich read "[...]" in a failure's text (or a folder's name) as markup and dropped it."""
    from rich.console import Console

    from fleetform._cli.mission import _summary_lines

    why = "localize: robot(s) [1, 2] saw [red]nobody[/red]"
    record = {
        "success": False,
        "max_error_m": None,
        "failure": why,
        "truth": None,
        "sim_seconds": 1.0,
        "wall_seconds": 1.0,
        "bus": {"messages": 0, "bytes": 0},
    }
    out = tmp_path / "[run]"
    out.mkdir()
    console = Console(record=True, width=400)
    for line in _summary_lines(record, out):
        console.print(line)
    text = console.export_text()
    assert why in text and f"wrote {out}/" in text


@pytest.mark.parametrize(
    ("headings", "one_way"),
    [
        ([0.0, 359.5, 0.3], True),  # on the circle, within a degree
        ([0.0, 359.0, 0.0], True),
        ([720.0, 360.0, 0.0], True),
        ([0.0, 1.5, 0.0], False),
        ([90.0, 270.0, 90.0], False),
    ],
)
def test_robots_within_a_degree_face_one_way(headings, one_way):
    """A scene's headings were compared exactly: 0 and 359.9, or 0 and 0.5, were refused."""
    from fleetform.errors import InputError
    from fleetform.experiments._sim_mission import check_one_heading
    from fleetform.sim import Scene

    scene = Scene.model_validate(
        {"robots": [{"x": 1.2 * k, "y": 0.0, "theta_deg": t} for k, t in enumerate(headings)]}
    )
    if one_way:
        check_one_heading(scene)
    else:
        with pytest.raises(InputError, match="face different ways"):
            check_one_heading(scene)


@pytest.mark.parametrize(
    ("argv", "scene", "words"),
    [
        # two robots 0.31 m apart: the map put them in each other's range, neither saw the
        # other, and the mission failed asking whether the range was shorter
        ([], [(0.0, 0.0), (0.31, 0.0), (0.2, 0.8)], "robots 0 and 1 start 0.31 m apart"),
        (["--robots", "3"], None, "start_min_m 0.35 is closer than a NAO's camera"),
    ],
)
def test_robots_starting_closer_than_a_camera_sees_are_refused(
    tmp_path, capsys, argv, scene, words
):
    args = ["mission", *argv, "--out", str(tmp_path / "out")]
    if scene is not None:
        path = tmp_path / "s.json"
        path.write_text(json.dumps({"robots": [{"x": x, "y": y} for x, y in scene]}))
        args += ["--scene", str(path)]
    else:
        path = tmp_path / "tight.json"
        path.write_text(json.dumps({"base": "nao", "start_min_m": 0.35, "start_max_m": 0.5}))
        args += ["--profile", str(path)]
    with pytest.raises(SystemExit) as exc:
        main(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "out").exists()


def test_a_pair_mapped_closer_than_the_camera_sees_is_named_as_such():
    """A fleet not ready because two robots the map puts 0.36 m apart did not see each other
    asked "were the reports made with a shorter sensing range?"; the cause is that they stand
    closer than a camera recognises a NAO."""
    import numpy as np

    from fleetform.localize import Report, localize

    # robots 0 and 1 0.36 m apart, unseen by each other; robot 2 sees both
    reports = [
        Report(id=0, neighbors=np.array([[0.0, 0.8]])),
        Report(id=1, neighbors=np.array([[-0.36, 0.8]])),
        Report(id=2, neighbors=np.array([[0.0, -0.8], [0.36, -0.8]])),
    ]
    loc = localize(reports, epsilon=0.327, sensing_range=1.45)
    assert loc.unseen and not loc.ready
    assert "closer than a camera recognises a robot (0.4 m)" in loc.unseen_text(near_m=0.4)
    assert "shorter sensing range" in loc.unseen_text()


def test_an_absurd_heading_is_bad_input_not_a_failed_mission(tmp_path, capsys):
    """theta_deg 1e300 was accepted: every robot saw nobody and the mission failed (exit 1)."""
    scene = tmp_path / "s.json"
    robots = [{"x": 0, "y": 0}, {"x": 0.9, "y": 0}, {"x": 0.4, "y": 0.8}]
    scene.write_text(json.dumps({"robots": [{**r, "theta_deg": 1e300} for r in robots]}))
    code, _, err = run(["mission", "--scene", str(scene), "--out", str(tmp_path / "m")], capsys)
    assert code == 2 and err.count("\n") == 1 and "theta_deg" in err, err
    assert not (tmp_path / "m").exists()


def _interrupt(*_args, **_kwargs):
    raise KeyboardInterrupt  # Ctrl-C, where the patched call was under way


def test_ctrl_c_in_the_walk_stops_the_robots_and_still_writes_what_is_known(
    tmp_path, capsys, monkeypatch
):
    from fleetform.mission import RobotFleet

    stops = []
    stop = RobotFleet.stop
    monkeypatch.setattr(RobotFleet, "walk", _interrupt)
    monkeypatch.setattr(RobotFleet, "stop", lambda self: stops.append(1) or stop(self))
    out = tmp_path / "m"
    code, _, err = run(["mission", "--robots", "3", "--seed", "0", "--out", str(out)], capsys)
    assert code == 130 and "fleetform: interrupted" in err
    assert stops  # every robot told to stop
    record = json.loads((out / "mission.json").read_text())
    assert record["interrupted"] == {
        "signal": "SIGINT",
        "phase": "walk",
        "skipped": ["mission.gif", "frames/"],
    }
    assert not record["success"] and not record["ran_to_end"]
    assert record["failure"] == "walk: interrupted by SIGINT"
    assert [p["name"] for p in record["phases"]][-2:] == ["plan", "walk"]
    assert record["plan"] is not None and len(record["reports"]) == 3  # what was known
    with Image.open(out / "mission.png") as png:
        assert png.size[0] > 400
    assert (out / "scene.json").exists()
    assert not (out / "mission.gif").exists() and not (out / "frames").exists()
    assert "mission failed: walk: interrupted by SIGINT" in " ".join(err.split())


def test_sigterm_while_the_gif_is_written_keeps_the_mission_and_skips_the_gif(
    tmp_path, capsys, monkeypatch
):
    import fleetform.mission

    def sigterm(_record):
        raise SystemExit(143)  # what SIGTERM raises while the command runs

    monkeypatch.setattr(fleetform.mission, "animate_mission", sigterm)
    out = tmp_path / "m"
    code, _, err = run(["mission", "--robots", "3", "--seed", "0", "--out", str(out)], capsys)
    assert code == 143
    record = json.loads((out / "mission.json").read_text())
    assert record["success"] and record["failure"] is None  # the pyramid stands
    assert record["interrupted"] == {
        "signal": "SIGTERM",
        "phase": None,
        "while": "writing the outputs",
        "skipped": ["mission.gif", "frames/"],
    }
    assert (out / "mission.png").exists() and not (out / "mission.gif").exists()
    assert "interrupted by SIGTERM while writing the outputs" in err


def test_a_second_ctrl_c_while_the_outputs_are_written_ends_at_once(tmp_path, capsys, monkeypatch):
    import fleetform.mission
    from fleetform.mission import RobotFleet

    monkeypatch.setattr(RobotFleet, "walk", _interrupt)
    monkeypatch.setattr(fleetform.mission, "plot_mission", _interrupt)  # the second one
    out = tmp_path / "m"
    code, _, _ = run(["mission", "--robots", "3", "--seed", "0", "--out", str(out)], capsys)
    assert code == 130
    assert not out.exists()  # nothing half-written


def test_a_second_ctrl_c_while_the_robots_are_told_to_stop_ends_at_once(
    tmp_path, capsys, monkeypatch
):
    """The second Ctrl-C came out of the robots' stop (up to 10 s, when a user presses it
    again) and was taken for the first: the record was written all the same."""
    from fleetform.mission import RobotFleet

    stop = RobotFleet.stop
    calls = []

    def stop_pressed_again(self):
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt  # pressed again while the first stop waits
        stop(self)

    monkeypatch.setattr(RobotFleet, "walk", _interrupt)
    monkeypatch.setattr(RobotFleet, "stop", stop_pressed_again)
    out = tmp_path / "m"
    code, _, _ = run(["mission", "--robots", "3", "--seed", "0", "--out", str(out)], capsys)
    assert code == 130
    assert not out.exists()


def test_ctrl_c_from_outside_writes_the_record_of_the_phase_it_came_in(tmp_path, stderr_until):
    import signal
    import subprocess
    import sys

    out = tmp_path / "m"
    argv = [sys.executable, "-m", "fleetform.cli", "mission", "--robots", "3", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, bufsize=0)
    try:
        seen = stderr_until(proc, b" plan ")
        assert b" plan " in seen, seen  # planned: it walks now
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        record = json.loads((out / "mission.json").read_text())
        stopped = record["interrupted"]
        assert stopped["signal"] == "SIGINT" and not record["success"]
        if stopped["phase"] is None:  # it came as the plan's line was printed, before the walk
            assert stopped["after"] == "plan"
            assert record["failure"] == "mission: interrupted by SIGINT after plan"
        else:
            assert stopped["phase"] in ("walk", "turn", "correct")
            assert record["failure"] == f"{stopped['phase']}: interrupted by SIGINT"
        assert not (out / "mission.gif").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        proc.stderr.close()


@pytest.mark.parametrize(
    ("robots", "room"),
    [
        ([(-0.3, 0.85), (0.4, 0.85)], 2.2),  # blocked twice: the mission ends at the second walk
        ([(0.0, 1.1), (0.7, 1.1)], 2.6),  # blocked once, replanned, ran to its end
    ],
)
def test_the_contact_lines_of_the_mission_page_are_what_a_mission_by_a_wall_says(
    tmp_path, capsys, robots, room
):
    """docs/mission.md's contact lines said 't = 51.6 s' and 't = 31.0 s', times a fleet cannot
    reach since each robot's search is counted in its turn (about 19 s a NAO): a contact comes
    after the whole fleet's search."""
    scene = tmp_path / "scene.json"
    scene.write_text(
        json.dumps({"robots": [{"x": x, "y": y} for x, y in robots], "room_size": room})
    )
    out = tmp_path / "out"
    argv = ["mission", "--scene", str(scene), "--no-gif", "--no-frames", "--out", str(out)]
    code, _, err = run(argv, capsys)
    assert code == 1, err
    failure = json.loads((out / "mission.json").read_text())["failure"]
    assert "walk blocked at contact" in failure
    docs = (Path(__file__).parents[2] / "docs" / "mission.md").read_text()
    assert f"`{failure}` (two NAOs at ({robots[0][0]:g}, {robots[0][1]:g})" in docs
