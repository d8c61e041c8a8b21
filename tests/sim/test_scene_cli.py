"""Scene files and the ``fleetform sim`` commands."""

from __future__ import annotations

import json
import math

import cv2
import pytest
from pydantic import ValidationError

from fleetform.cli import main
from fleetform.errors import InputError
from fleetform.sim import Scene, World, WorldConfig, load_scene, random_scene, save_scene

pytestmark = pytest.mark.sim


def run_cli(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(args)
    return int(exc.value.code or 0)


def test_random_scene_is_a_fleet_as_the_paper_starts_it():
    sc = random_scene(6, seed=3)
    assert sc == random_scene(6, seed=3)
    assert sc != random_scene(6, seed=4)
    pts = [(r.x, r.y) for r in sc.robots]
    assert len(pts) == 6
    assert all(r.theta_deg == 0.0 and r.head_yaw_deg == 0.0 for r in sc.robots)
    for i, p in enumerate(pts):
        d = [math.dist(p, q) for j, q in enumerate(pts) if j != i]
        assert min(d) >= 0.6 - 1e-9
        assert min(d) <= 1.2 + 1e-9


def test_scene_round_trips_through_json_and_world(tmp_path):
    sc = random_scene(4, seed=5, n_distractors=2, light=0.8)
    path = tmp_path / "scene.json"
    save_scene(sc, path)
    assert load_scene(path) == sc
    with World.from_scene(sc) as world:
        again = world.to_scene()
    assert again.robots == sc.robots
    assert again.distractors == sc.distractors
    assert again.light == 0.8


def test_bad_scene_files_name_the_field(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"robots": [{"x": 0, "y": 0, "head_yaw_deg": 150}]}))
    with pytest.raises(InputError, match=r"field 'robots\.0\.head_yaw_deg'.*150"):
        load_scene(path)
    path.write_text(json.dumps({"robots": [], "resolution": "1024x768"}))
    with pytest.raises(InputError, match="1024x768"):
        load_scene(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="malformed JSON"):
        load_scene(path)


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        (
            {"robots": [{"x": 0, "y": 0}], "roomsize": 8},
            r"'roomsize' \(did you mean 'room_size'\?\)",
        ),
        (
            {"robots": [{"x": 0, "y": 0}, {"x": 1, "y": 0, "theta": 90}]},
            r"robots\.1: unknown field 'theta' \(did you mean 'theta_deg'\?\)",
        ),
        (
            {"robots": [{"x": 0, "y": 0}], "distractors": [{"x": 2, "y": 2, "sise": 0.2}]},
            r"distractors\.0: unknown field 'sise' \(did you mean 'size'\?\)",
        ),
    ],
)
def test_a_misspelt_scene_key_is_refused_naming_the_right_one(tmp_path, doc, match):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=match):
        load_scene(path)


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"robots": [{"x": True, "y": 0}]}, r"'robots\.0\.x': must be a number, not bool"),
        ({"robots": [{"x": "0.66", "y": 0}]}, r"'robots\.0\.x': must be a number, not str"),
        ({"robots": [], "room_size": "5"}, r"'room_size': must be a number, not str"),
        ({"robots": [], "light_tint": [1, "1", 1]}, r"'light_tint\.1': must be a number"),
        ({"robots": [], "seed": True}, r"'seed': must be a number, not bool"),
        ({"robots": [], "walk_errors": "yes"}, r"'walk_errors'"),
    ],
)
def test_a_scene_value_of_the_wrong_type_is_refused_not_converted(tmp_path, doc, match):
    # "x": true ran as x = 1 m and "x": "0.66" as 0.66 m: a typing slip moved a robot
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=match):
        load_scene(path)


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        (
            {"robots": [3, {"x": 0, "y": 0}]},
            r"field 'robots\.0': a robot is a JSON object such as \{\"x\": 0\.0, \"y\": 0\.0\}, "
            r"got 3$",
        ),
        (
            {"robots": [{"x": 0, "y": 0}, [1, 2]]},
            r"field 'robots\.1': a robot is .*, got \[1, 2\]$",
        ),
        (
            {"robots": [], "distractors": ["cube"]},
            r"'distractors\.0': a distractor is .*got \"cube\"$",
        ),
    ],
)
def test_a_scene_item_that_is_not_an_object_is_refused_without_a_class_name(tmp_path, doc, match):
    """ "Input should be a valid dictionary or instance of RobotSpec" named a class of ours."""
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=match) as exc:
        load_scene(path)
    assert "Spec" not in str(exc.value) and str(exc.value).startswith(f"{path}: ")


def test_a_scene_and_the_world_refuse_the_same_placements(tmp_path):
    """One rule: what the world refuses, a scene refuses too (and names the robot)."""
    for robots, why in (
        ([{"x": 0, "y": 0}, {"x": 0.1, "y": 0.05}], "robot 1: .*overlaps robot 0"),
        ([{"x": 4.9, "y": 0}], "robot 0: .*outside the room"),
    ):
        with pytest.raises(ValidationError, match=why):
            Scene.model_validate({"robots": robots})
        with World.from_scene(Scene()) as world, pytest.raises(InputError, match=why):
            for r in robots:
                world.add_robot(r["x"], r["y"])


@pytest.mark.parametrize("room", [2.3, 8.2, 10.1, 11.6])
def test_what_a_walk_leaves_in_contact_saves_reloads_and_backs_away(room):
    """A NAO walked into a wall or another NAO stops in contact; its scene (six decimals) loads
    again, walking on stays blocked and backing away is free."""
    with World(WorldConfig(walk_errors=False, room_size=room), rng=0) as world:
        world.add_robot(0.0, 0.0, -90.0)  # facing east: into the wall
        world.add_robot(-0.6, 0.0, -90.0)  # behind it: into its back
        assert world.robots[0].walk(room).blocked
        assert world.robots[1].walk(room).blocked
        scene = Scene.model_validate(world.to_scene().to_json())
    with World.from_scene(scene) as world:
        for robot in world.robots:
            assert robot.walk(0.3).walked_m == pytest.approx(0.0, abs=1e-4)
        world.robots[1].rotate(180.0)
        assert world.robots[1].walk(0.3).walked_m == pytest.approx(0.3)
        world.robots[0].rotate(90.0)  # along the wall
        assert world.robots[0].walk(0.3).walked_m == pytest.approx(0.3)


def test_cli_view_and_scene_write_pictures(tmp_path):
    view, scene_json, top = tmp_path / "v.png", tmp_path / "s.json", tmp_path / "t.png"
    args = ["sim", "view", "--robots", "3", "--seed", "2", "--yaw", "30", "-o", str(view)]
    assert run_cli([*args, "--save-scene", str(scene_json)]) == 0
    img = cv2.imread(str(view))
    assert img.shape == (240, 320, 3)
    saved = load_scene(scene_json)
    assert len(saved.robots) == 3
    assert saved.robots[0].head_yaw_deg == pytest.approx(30.0)
    # the saved scene reproduces the picture exactly
    view2 = tmp_path / "v2.png"
    assert run_cli(["sim", "view", "--scene", str(scene_json), "-o", str(view2)]) == 0
    assert (cv2.imread(str(view2)) == img).all()
    assert run_cli(["sim", "scene", "--scene", str(scene_json), "-o", str(top)]) == 0
    assert cv2.imread(str(top)).shape[2] == 3


def test_a_scene_without_a_seed_saves_the_seed_its_noise_ran_with(tmp_path):
    """`--save-scene` wrote `seed: null` back for a scene without one, and `sim view --scene` of
    the saved scene drew other noise (up to 34 grey levels off): it saves the seed that ran."""
    unseeded = tmp_path / "u.json"
    unseeded.write_text(
        json.dumps({"robots": [{"x": 0, "y": 0}, {"x": 0, "y": 0.8, "theta_deg": 180}], "noise": 5})
    )
    first, saved = tmp_path / "a.png", tmp_path / "saved.json"
    args = ["sim", "view", "--scene", str(unseeded), "-o", str(first), "--save-scene", str(saved)]
    assert run_cli(args) == 0
    assert isinstance(json.loads(saved.read_text())["seed"], int)
    again, other = tmp_path / "b.png", tmp_path / "c.png"
    assert run_cli(["sim", "view", "--scene", str(saved), "-o", str(again)]) == 0
    assert (cv2.imread(str(again)) == cv2.imread(str(first))).all()
    # the scene itself still gets fresh noise on each run
    assert run_cli(["sim", "view", "--scene", str(unseeded), "-o", str(other)]) == 0
    assert (cv2.imread(str(other)) != cv2.imread(str(first))).any()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robots", "3", "--robot", "7"], "--robot 7"),
        (["--robots", "3", "--yaw", "200"], "200"),
        (["--robots", "3", "--resolution", "100x100"], "100x100"),
        ([], "exactly one of"),
        (["--robots", "3", "--light", "nan"], "finite number"),
        # 100000 ran for over a minute
        (["--robots", "3", "--distractors", "101"], "less than or equal to 100"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "x.png"
    assert run_cli(["sim", "view", *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("command", ["view", "search", "serve"])
def test_a_scene_without_robots_is_named(tmp_path, capsys, command):
    """'the scene has no robots' did not say which scene; `sim serve` served 0 virtual NAOs."""
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"robots": []}))
    args = ["sim", command, "--scene", str(empty)]
    more = {
        "view": ["-o", str(tmp_path / "x.png")],
        "serve": ["--base-port", "0", "--seconds", "0"],
    }
    assert run_cli([*args, *more.get(command, [])]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"fleetform: error: {empty}: the scene has no robots"]


def test_the_top_view_names_its_marks():
    from fleetform.sim import plot_scene, random_scene

    labels = [
        t.get_text()
        for t in plot_scene(random_scene(3, seed=1, n_distractors=1))
        .axes[0]
        .get_legend()
        .get_texts()
    ]
    assert labels == [
        "NAO from above (its index behind it)",
        "footprint, r = 0.15 m (dashed)",
        "forehead camera's view, to 1.45 m",
        "orange distractor",
        "room wall",  # the distractor stands near a wall: the view reaches it
    ]

    def labels(**kw):
        legend = plot_scene(random_scene(3, seed=1), **kw).axes[0].get_legend()
        return [t.get_text() for t in legend.get_texts()]

    assert "orange distractor" not in labels()
    assert "room wall" not in labels()  # cropped to the three robots: no wall in view
    assert labels(full_room=True)[-1] == "room wall"


def test_a_near_miss_overlap_says_the_distance_it_is():
    # 0.2999 m apart read "(0.300 m apart, need 0.300 m)": a refusal that looked wrong
    for x, said in ((0.2999, "0.2999"), (0.29996, "0.29996")):
        with pytest.raises(ValidationError, match=rf"\({said} m apart, need 0\.3 m\)"):
            Scene.model_validate({"robots": [{"x": 0, "y": 0}, {"x": x, "y": 0}]})


def test_distractors_with_a_scene_are_refused_not_ignored(tmp_path, capsys):
    from fleetform.cli import main

    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"robots": [{"x": 0, "y": 0}, {"x": 1, "y": 0}]}))
    picture = tmp_path / "v.png"
    with pytest.raises(SystemExit) as exc:
        main(["sim", "view", "--scene", str(path), "--distractors", "3", "-o", str(picture)])
    assert exc.value.code == 2
    assert "--distractors is for a random fleet" in capsys.readouterr().err
    assert not picture.exists()
