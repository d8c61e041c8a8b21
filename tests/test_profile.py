"""Fleet profiles: one set of numbers for every stage."""

from __future__ import annotations

import json
import math

import pytest

from fleetform.errors import InputError
from fleetform.localize import DEFAULT_EPSILON, DEFAULT_NOISE, DEFAULT_SENSING_RANGE
from fleetform.profile import PROFILES, load_profile


def test_the_nao_profile_is_the_papers_real_experiment():
    nao = PROFILES["nao"]
    assert (nao.spacing, nao.angle_deg, nao.sensing_range) == (0.8, 30.0, 1.45)
    assert (nao.start_min_m, nao.start_max_m) == (0.6, 1.2)
    # Eq. (9): two errors of 0.1 m plus a 2 degree compass turn at the range's far end, +5 %
    assert nao.epsilon == pytest.approx(
        2 * (0.1 + 2 * 1.45 * 1.1 * math.sin(math.radians(1.0))) * 1.05
    )
    assert nao.epsilon < DEFAULT_EPSILON


def test_the_paper_sim_profile_is_the_stages_defaults():
    sim = PROFILES["paper-sim"]
    assert sim.spacing == 2.0 and sim.sensing_range == pytest.approx(DEFAULT_SENSING_RANGE)
    assert sim.noise_bounds() == DEFAULT_NOISE
    assert sim.epsilon <= DEFAULT_EPSILON


def test_a_profile_file_changes_only_what_it_names(tmp_path):
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({"base": "nao", "spacing": 0.9, "sensing_range": 1.4}))
    prof = load_profile(path)
    assert prof.spacing == 0.9 and prof.sensing_range == 1.4
    assert prof.angle_deg == PROFILES["nao"].angle_deg
    assert "fleet.json" in prof.name
    assert prof.to_json().keys() == PROFILES["nao"].to_json().keys()  # mission.json's fields
    assert load_profile("paper-sim") is PROFILES["paper-sim"]


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ({"base": "nao", "spacing": -1}, "spacing must be positive"),
        ({"base": "nao", "spacing": True}, "spacing"),
        ({"base": "nao", "angle_deg": 95}, "angle_deg"),
        ({"base": "nao", "colour": "red"}, "colour"),
        ({"base": "drone"}, "unknown profile"),
        ([1, 2], "JSON object"),
        # what the planner would refuse only after the robots had searched
        ({"base": "nao", "radius": 0.5}, "closer than 2 x radius"),
        ({"base": "nao", "spacing": 1e9}, "spacing must be at most"),
        ({"base": "nao", "position_noise": 5}, "position_noise must be at most 0.5 x spacing"),
        ({"base": "nao", "orientation_noise_deg": 45}, "orientation_noise_deg"),
    ],
)
def test_bad_profile_files_are_refused_naming_the_field(tmp_path, content, words):
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps(content))
    with pytest.raises(InputError, match=words):
        load_profile(path)


@pytest.mark.parametrize("flag", ["yes", "false", 1, 0, 1.0])
def test_a_flag_of_a_profile_file_is_json_true_or_false_only(tmp_path, flag):
    """ "sharp_range": "yes" was taken as true, and "false" too: a camera fleet localized as if
    it saw every robot in range."""
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({"base": "nao", "sharp_range": flag}))
    with pytest.raises(InputError) as exc:
        load_profile(path)
    assert str(exc.value) == (
        f"{path}: field 'sharp_range': must be true or false, not {type(flag).__name__} {flag!r}"
    )
    path.write_text(json.dumps({"base": "nao", "sharp_range": True, "spacing": "0.9"}))
    with pytest.raises(InputError, match="field 'spacing': must be a number, not str$"):
        load_profile(path)
    path.write_text(json.dumps({"base": "nao", "sharp_range": True}))
    assert load_profile(path).sharp_range is True


@pytest.mark.parametrize("name", [None, "lab"])
@pytest.mark.parametrize(
    ("content", "words"),
    [
        ({"position_noise": -1}, "position_noise must be >= 0, got -1"),
        ({"position_noise": 5}, "position_noise must be at most 0.5 x spacing"),
        ({"start_min_m": 2}, "> start_max_m 1.2"),
        ({"angle_deg": 95}, "angle_deg must be within (0, 90)"),
        ({"base": "drone"}, "field 'base': unknown profile 'drone'"),
        ({"spacing": "far"}, "field 'spacing'"),
        ({"radius": 0.5}, "closer than 2 x radius"),
    ],
)
def test_every_error_about_a_profile_file_names_the_file(tmp_path, name, content, words):
    """The file to edit is named whether or not it names its profile ("name": "lab" used to turn
    the message into "profile lab: ..."), in one line, with what is wrong."""
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({**content, **({} if name is None else {"name": name})}))
    with pytest.raises(InputError) as exc:
        load_profile(path)
    text = str(exc.value)
    assert text.startswith(f"{path}: ") and words in text and "\n" not in text, text


@pytest.mark.parametrize("base", ["nao", "paper-sim", "file"])
def test_the_profile_of_mission_json_reads_back_as_the_same_profile(tmp_path, base):
    """mission.json's ``profile`` (to_json, the derived epsilon included) is a profile file."""
    if base == "file":
        (tmp_path / "lab.json").write_text(json.dumps({"position_noise": 0.05, "spacing": 0.9}))
        prof = load_profile(tmp_path / "lab.json")
    else:
        prof = PROFILES[base]
    path = tmp_path / "again.json"
    path.write_text(json.dumps(prof.to_json()))
    again = load_profile(path)
    assert again == prof and again.to_json() == prof.to_json()


def test_an_epsilon_other_than_the_derived_one_is_refused_with_both_values(tmp_path):
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({**PROFILES["nao"].to_json(), "epsilon": 0.5}))
    with pytest.raises(InputError) as exc:
        load_profile(path)
    text = str(exc.value)
    assert "field 'epsilon'" in text and "0.5" in text and "0.326914" in text, text


def test_a_misspelt_field_is_refused_naming_the_closest_one(tmp_path):
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({"base": "nao", "spacng": 0.9}))
    with pytest.raises(InputError) as exc:
        load_profile(path)
    assert str(exc.value).startswith(
        f"{path}: unknown field 'spacng' (did you mean 'spacing'?); a profile file holds base, "
    )


def test_unknown_names_are_refused():
    with pytest.raises(InputError, match="unknown profile"):
        load_profile("drone")


def test_a_mission_refuses_a_bad_profile_before_any_robot_moves(tmp_path, capsys):
    """A profile whose pattern the planner refuses, or whose starts simulated NAOs cannot take,
    is refused in one line naming the field, exit 2, before the search (it used to search for
    20 s and exit 1 at the plan)."""
    from fleetform.cli import main

    for content, words in (
        ({"base": "nao", "radius": 0.5}, "closer than 2 x radius"),
        ({"base": "nao", "start_min_m": 0.1}, "start_min_m 0.1"),
        ({"base": "nao", "name": "lab", "start_min_m": 0.1}, "start_min_m 0.1"),
    ):
        path = tmp_path / "fleet.json"
        path.write_text(json.dumps(content))
        out = tmp_path / "out"
        with pytest.raises(SystemExit) as exc:
            main(["mission", "--robots", "3", "--profile", str(path), "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and words in err[0], err
        assert str(path) in err[0]  # the file to edit, named or not
        assert not out.exists()


@pytest.mark.parametrize("radius", [0.0, 0.1])
def test_a_radius_below_the_bodies_is_refused_only_where_there_are_bodies(tmp_path, radius):
    """The planner plans point robots (radius 0), so a profile file may ask for it; for robots
    with a body of 0.15 m the same file is refused, naming the file, the field and the minimum."""
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({"base": "nao", "radius": radius}))
    assert load_profile(path).radius == radius
    with pytest.raises(InputError) as exc:
        load_profile(path, body_radius=0.15)
    text = str(exc.value)
    assert str(path) in text and "field 'radius'" in text and "at least 0.15 m" in text
    assert "\n" not in text


def test_a_radius_equal_to_the_bodies_and_the_built_in_profiles_are_taken(tmp_path):
    path = tmp_path / "fleet.json"
    path.write_text(json.dumps({"base": "nao", "radius": 0.15}))
    assert load_profile(path, body_radius=0.15).radius == 0.15
    for name in PROFILES:
        assert load_profile(name, body_radius=0.15) is PROFILES[name]


def test_a_sensing_range_beyond_the_cameras_is_refused_only_where_robots_see_by_camera(tmp_path):
    """paper-sim's 3.625 m is the paper's 2D simulation, where robots see without cameras; robots
    that recognise each other by camera out to 1.45 m refuse it and any file asking for more,
    naming the profile (its file), the field and the maximum; nao's 1.45 m is taken."""
    from fleetform.robot import CAMERA_RANGE_M

    assert load_profile("paper-sim").sensing_range == pytest.approx(3.625)
    with pytest.raises(InputError) as exc:
        load_profile("paper-sim", camera_range=CAMERA_RANGE_M)
    text = str(exc.value)
    assert text.startswith("profile paper-sim: field 'sensing_range': must be at most 1.45 m")
    assert "got 3.625" in text and "2D simulation" in text
    path = tmp_path / "far.json"
    path.write_text(json.dumps({"base": "nao", "sensing_range": 1.5}))
    with pytest.raises(InputError, match="at most 1.45 m") as exc:
        load_profile(path, camera_range=CAMERA_RANGE_M)
    assert str(exc.value).startswith(f"{path}: field 'sensing_range'")
    assert load_profile("nao", camera_range=CAMERA_RANGE_M) is PROFILES["nao"]


def test_random_naos_are_not_started_beyond_the_profiles_sensing_range(tmp_path):
    """A profile based on paper-sim with a NAO's range kept its 2.5 m starts: a robot started
    2.4 m from the nearest other and the fleet failed in localize ("not connected")."""
    from fleetform.experiments import mission_scene

    path = tmp_path / "p6.json"
    path.write_text(json.dumps({"base": "paper-sim", "sensing_range": 1.4}))
    profile = load_profile(path)  # a profile for the 2D study may start robots out of sight
    with pytest.raises(InputError, match="start_max_m 2.5 m is beyond sensing_range 1.4 m"):
        mission_scene(3, seed=0, profile=profile)


def test_a_profile_may_come_from_standard_input_as_every_json_input_may(
    tmp_path, capsys, monkeypatch
):
    """`--profile -` read standard input (it was looked up as a built-in profile named '-'),
    and standard input is refused for a second input of the same command."""
    import io

    from fleetform.cli import main

    out = tmp_path / "plan.json"
    monkeypatch.setattr("sys.stdin", io.StringIO(json.dumps({"base": "nao"})))
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--random", "3", "--seed", "0", "--profile", "-", "-o", str(out)])
    assert exc.value.code == 0, capsys.readouterr().err
    assert json.loads(out.read_text())["spacing"] == 0.8  # the nao profile's d_e
    for argv in (
        ["plan", "-", "--profile", "-", "-o", str(tmp_path / "p2.json")],
        ["localize", "-", "--profile", "-", "-o", str(tmp_path / "r2.json")],
    ):
        monkeypatch.setattr("sys.stdin", io.StringIO("{}"))
        with pytest.raises(SystemExit) as exc:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and "only one input can be '-'" in err[0]


def test_a_profile_on_standard_input_is_refused_where_it_cannot_be_read_once(
    tmp_path, capsys, monkeypatch
):
    """`fleet up --profile -` read standard input, then its agents read it again (closed):
    "standard input is empty"; `mission --scene - --profile -` the same. Both refused first."""
    import io

    from fleetform.cli import main

    for argv, words in (
        (["fleet", "up", "--robots", "2", "--profile", "-"], "give the profile as a file"),
        (["mission", "--scene", "-", "--profile", "-"], "only one input can be '-'"),
    ):
        monkeypatch.setattr("sys.stdin", io.StringIO(json.dumps({"base": "nao"})))
        out = tmp_path / "out"
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and words in err[0], err
        assert not out.exists()
