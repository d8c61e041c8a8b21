from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fleetform.cli import main


def run_cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.mark.sim
def test_recognize_cli_on_a_rendered_nao(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fleetform.sim import World, WorldConfig

    with World(WorldConfig(walk_errors=False), rng=0) as world:
        world.add_robot(0.0, 0.0, 0.0)
        world.add_robot(0.0, 0.9, 200.0)
        img = world.robots[0].capture()
    png = tmp_path / "view.png"
    cv2.imwrite(str(png), img)
    out = tmp_path / "annotated.png"
    assert run_cli(["vision", "recognize", str(png), "--json", "--annotate", str(out)]) == 0
    res = json.loads(capsys.readouterr().out)
    (det,) = res["detections"]
    assert det["distance_m"] == pytest.approx(0.9, abs=0.05)
    assert abs((det["orientation_deg"] - 200 + 180) % 360 - 180) <= 10
    annotated = cv2.imread(str(out))
    # enlarged twice, pixel for pixel, between a label strip and a key strip
    assert annotated.shape[1] == 2 * img.shape[1] and annotated.shape[0] > 2 * img.shape[0]
    x, y, w, h = det["box"]
    assert (annotated[:, 2 * x] == (0, 255, 0)).all(axis=1).sum() >= 2 * h - 2  # the box's side
    assert run_cli(["vision", "recognize", str(png)]) == 0
    assert "1 NAO(s)" in capsys.readouterr().out


def test_recognize_cli_rejects_bad_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "notes.png"
    bad.write_text("not an image")
    assert run_cli(["vision", "recognize", str(bad)]) == 2
    assert "not an image file" in capsys.readouterr().err
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    assert run_cli(["vision", "recognize", str(empty)]) == 2
    assert "empty file" in capsys.readouterr().err
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((240, 320, 3), 128, np.uint8))
    assert run_cli(["vision", "recognize", str(grey), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["detections"] == []
    # a picture without colour: 'no NAO' and nothing more, where the recognizer needs orange
    why = "the picture has no colour: the recognizer finds NAOs by their orange"
    assert err == f"fleetform: warning: {grey}: {why}\n"
    assert run_cli(["vision", "recognize", str(grey)]) == 0
    assert capsys.readouterr().out == f"{grey}: no NAO ({why})\n"
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), np.full((240, 320, 3), (90, 128, 128), np.uint8))
    assert run_cli(["vision", "recognize", str(colour)]) == 0
    assert capsys.readouterr().out == f"{colour}: no NAO\n"
    corrupt = tmp_path / "m.npz"
    corrupt.write_bytes(b"PK garbage")
    assert run_cli(["vision", "recognize", str(grey), "--mbase", str(corrupt)]) == 2
    assert "M-base" in capsys.readouterr().err
    assert run_cli(["vision", "recognize", str(grey), "--method", "slow"]) == 2


def test_recognize_refuses_to_annotate_over_its_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`vision recognize IMG.png --annotate IMG.png` replaced the picture with the annotated one."""
    import os

    png = tmp_path / "view.png"
    cv2.imwrite(str(png), np.full((240, 320, 3), 128, np.uint8))
    before = png.read_bytes()
    (tmp_path / "link.png").symlink_to(png)
    os.link(png, tmp_path / "hard.png")
    for same in (png, tmp_path / "." / "view.png", tmp_path / "link.png", tmp_path / "hard.png"):
        assert run_cli(["vision", "recognize", str(png), "--annotate", str(same)]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.strip().splitlines() == [
            f"fleetform: error: --annotate {same}: is the input file {png}; give another name "
            "(it would be overwritten)"
        ]
    assert png.read_bytes() == before
    assert run_cli(["vision", "recognize", str(png), "--annotate", str(tmp_path / "a.png")]) == 0
    # vision dbase -o: over its --mbase, refused before the minutes of calibration
    mb = tmp_path / "m.json"
    mb.write_text("{}")
    assert run_cli(["vision", "dbase", "-o", str(mb), "--mbase", str(mb)]) == 2
    assert "--output" in capsys.readouterr().err and mb.read_text() == "{}"


def test_recognize_says_what_to_do_with_a_missions_annotated_frame(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The demo's frames/ are the pictures a user has at hand; recognize refused them saying
    only that 640 x 527 has not the M-base's aspect ratio."""
    from fleetform.mission import draw_detections

    frame = draw_detections(np.full((240, 320, 3), 128, np.uint8), [], label="robot 0")
    png = tmp_path / "robot0_theta000_yaw+000.png"
    cv2.imwrite(str(png), frame)
    assert run_cli(["vision", "recognize", str(png)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "aspect ratio" in err
    assert "annotated pictures" in err
    # `sim view --robots 3` reproduced a frame of seed 0's fleet only: the scene the mission
    # wrote beside its frames reproduces any of them taken at the start (theta000)
    assert "fleetform sim view --scene DIR/scene.json --robot K --yaw Y" in err
    frames = tmp_path / "run" / "frames"
    frames.mkdir(parents=True)
    png = frames / "robot1_theta000_yaw-072.png"
    cv2.imwrite(str(png), frame)
    assert run_cli(["vision", "recognize", str(png)]) == 2
    err = capsys.readouterr().err
    scene = tmp_path / "run" / "scene.json"
    assert f"`fleetform sim view --scene {scene} --robot 1 --yaw -72 -o frame.png`" in err
    # the head's limit, 119.5, is +120 in the name; sim view refuses 120
    png = frames / "robot1_theta000_yaw+120.png"
    cv2.imwrite(str(png), frame)
    assert run_cli(["vision", "recognize", str(png)]) == 2
    assert "--robot 1 --yaw 119.5 -o frame.png`" in capsys.readouterr().err


def test_compass_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(0)
    wide = cv2.GaussianBlur(rng.integers(0, 255, (240, 480, 3), dtype=np.uint8), (0, 0), 2)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), wide[:, 100:420])
    cv2.imwrite(str(b), wide[:, 90:410])  # the scene moved right: a small turn to the left
    assert run_cli(["vision", "compass", str(a), str(b), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["visual_deg"] == pytest.approx(2.1, abs=0.3)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 90, np.uint8))
    assert run_cli(["vision", "compass", str(blank), str(blank), "--gyro", "3"]) == 0
    assert "REFUSED (few_features)" in capsys.readouterr().out
    # refused with a visual estimate and no gyro: no turn ('turn +5.24 deg (visual +5.24 deg,
    # REFUSED (repeated_pattern))' was printed for two unrelated views)
    stripes = np.zeros((240, 480, 3), np.uint8)
    for x in range(0, 480, 32):  # the same corner every 32 columns
        cv2.rectangle(stripes, (x, 60), (x + 12, 180), (255, 255, 255), -1)
        cv2.circle(stripes, (x + 20, 100), 4, (200, 200, 200), -1)
    sa, sb = tmp_path / "sa.png", tmp_path / "sb.png"
    cv2.imwrite(str(sa), stripes[:, 100:420])
    cv2.imwrite(str(sb), stripes[:, 90:410])
    assert run_cli(["vision", "compass", str(sa), str(sb)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("turn n/a (visual ") and "REFUSED (repeated_pattern" in out
    assert run_cli(["vision", "compass", str(sa), str(sb), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["delta_deg"] is None and r["visual_deg"] is not None and not r["accepted"]
    assert run_cli(["vision", "compass", str(a), str(tmp_path / "missing.png")]) == 2
    assert run_cli(["vision", "compass", str(a), str(b), "--gyro", "nan"]) == 2
    assert "--gyro" in capsys.readouterr().err


@pytest.mark.parametrize("gyro", ["1e9", "-181", "360"])
def test_compass_cli_refuses_a_gyro_reading_beyond_one_turn(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], gyro: str
) -> None:
    """`--gyro 1e9` printed `turn +1000000000.00 deg`: a reading between two pictures is one
    turn at most, wrapped to [-180, 180] as the compass wraps the inertial unit's."""
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 90, np.uint8))
    assert run_cli(["vision", "compass", str(blank), str(blank), "--gyro", gyro]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip().splitlines() == [
        f"fleetform: error: --gyro: must be within [-180, 180] degrees (one turn), got {float(gyro)}"
    ]
    assert run_cli(["vision", "compass", str(blank), str(blank), "--gyro", "-180"]) == 0


@pytest.mark.sim
def test_mbase_cli_writes_a_loadable_mbase(tmp_path: Path) -> None:
    from fleetform.vision import default_mbase, load_mbase

    out = tmp_path / "m.npz"
    assert run_cli(["vision", "mbase", "-o", str(out)]) == 0
    mb = load_mbase(out)
    shipped = default_mbase()
    assert mb.count == shipped.count == 74
    same = sum(
        a.shape == b.shape and (a == b).all() for a, b in zip(mb.masks, shipped.masks, strict=True)
    )
    assert same >= 70  # the shipped M-base is this command's output


@pytest.mark.sim
def test_sim_search_cli(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["sim", "search", "--robots", "3", "--seed", "1", "--robot", "0", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["results"][0]
    assert res["robot"] == 0
    assert len(res["observations"]) == 2
    assert all(o["error_m"] < 0.1 for o in res["observations"])
    assert {o["nearest_robot"] for o in res["observations"]} == {1, 2}
    assert run_cli(["sim", "search", "--robots", "3", "--robot", "5"]) == 2
    capsys.readouterr()
    # a NAO seen beyond a NAO's range (and its slack) is marked as the mission leaves it out:
    # robot 1 of seed 0 sees robot 2 at 1.705 m
    assert run_cli(["sim", "search", "--robots", "3", "--seed", "0", "--robot", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["results"][0]
    assert res["range_m"] == pytest.approx(1.595)
    assert [o["used"] for o in res["observations"]] == [
        o["distance_m"] <= 1.595 for o in res["observations"]
    ]
    assert not all(o["used"] for o in res["observations"])
    assert run_cli(["sim", "search", "--robots", "3", "--seed", "0", "--robot", "1"]) == 0
    assert "; beyond 1.59 m: a mission leaves it out" in capsys.readouterr().out


@pytest.mark.sim
def test_sim_search_runs_a_scene_under_its_own_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`sim search --scene S.json` ran seed 0 (--seed defaulted to 0 and replaced the scene's),
    where `sim view`, `sim scene` and `sim serve` use the scene's seed unless --seed is given."""
    from fleetform.sim import random_scene, save_scene

    scene = tmp_path / "s.json"
    save_scene(random_scene(3, seed=1), scene)  # walks and turns with errors, drawn from seed 1

    def search(*extra: str) -> dict[str, object]:
        args = ["sim", "search", "--scene", str(scene), "--robot", "0", "--json", *extra]
        assert run_cli(args) == 0
        return dict(json.loads(capsys.readouterr().out))

    own = search()
    assert own["seed"] == 1
    assert own == search("--seed", "1")
    zero = search("--seed", "0")
    assert zero["seed"] == 0 and zero["results"] != own["results"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["mbase", "-o", "mb.json"], "mb.json: an M-base is written as .npz, not .json"),
        (["mbase", "-o", "mb"], "mb: an M-base is written as .npz, not a name without"),
        (["dbase", "-o", "db.npz"], "db.npz: a D-base is written as .json, not .npz"),
    ],
)
def test_the_m_base_and_d_base_are_written_under_their_formats_names(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    args: list[str],
    words: str,
) -> None:
    """`vision mbase -o mb.json` wrote an .npz archive under a .json name; refused, as a picture
    named .txt is, before the minutes of building."""
    monkeypatch.chdir(tmp_path)
    assert run_cli(["vision", *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fleetform: error: {words}")
    assert list(tmp_path.iterdir()) == []


def test_table1_of_a_coarser_d_base_shows_only_the_rows_it_has() -> None:
    """A D-base of ``build_mbase(step_deg=10)`` had its rows for theta 5, 15 and 25 repeat those
    of 0, 10 and 20, and its summary said "all 72" for 36 front entries."""
    from fleetform._cli.vision import table1
    from fleetform.vision import DistanceModel

    theta = np.append(np.arange(0.0, 360.0, 10.0), [270.0, 270.0])
    db = DistanceModel(
        theta_deg=theta,
        side=np.arange(theta.size) >= 36,
        a=0.4 + theta / 1000.0,
        b=np.full(theta.size, 0.1),
        rmse_m=np.full(theta.size, 0.01),
        n=np.full(theta.size, 20, dtype=np.int64),
    )
    rows = {line.split(" | ")[0].strip("| "): line for line in table1(db).splitlines()}
    assert "0.4100" in rows["10"] and "0.4200" in rows["20"]
    assert all(
        "no entry" in rows[t] and "0.4" not in rows[t].split(" | ", 3)[3] for t in "5 15 25".split()
    )
    assert "all 36 front" in rows and "all 72" not in table1(db)


def test_a_d_base_made_for_another_m_base_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`vision recognize --dbase` of a 4-entry D-base with the shipped M-base recognized with its
    nearest entries; the mission's --mbase/--dbase took it too."""
    from fleetform._cli.mission import bases_recognizer
    from fleetform.errors import InputError
    from fleetform.vision import DistanceModel, default_dbase, save_dbase

    db = default_dbase()
    keep = np.isin(db.theta_deg, [0.0, 90.0, 180.0, 270.0]) & ~db.side
    four = tmp_path / "db4.json"
    save_dbase(
        DistanceModel(
            *(getattr(db, f)[keep] for f in ("theta_deg", "side", "a", "b", "rmse_m", "n"))
        ),
        four,
    )
    png = tmp_path / "view.png"
    cv2.imwrite(str(png), np.full((240, 320, 3), 128, np.uint8))
    assert run_cli(["vision", "recognize", str(png), "--dbase", str(four)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith(f"fleetform: error: --dbase {four} with the shipped M-base: ")
    assert "lacks 68 of the M-base's 72 front orientations (5, 10, 15, ..., 355 deg)" in err
    with pytest.raises(InputError, match=f"--dbase {four} with the shipped M-base"):
        bases_recognizer(None, four)
    assert run_cli(["vision", "recognize", str(png)]) == 0  # the shipped pair


@pytest.mark.sim
def test_recognize_cli_gives_the_bearing_and_the_distance_off_the_axis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A NAO 1.40 m away, 15 degrees off the axis, was printed 'distance 1.308 m' (the D-base's
    on-axis distance) and its pixel centre only, where the search reads 1.355 m at 15.07 deg."""
    import math

    from fleetform.sim import World, WorldConfig

    d, bearing = 1.40, 15.0
    with World(WorldConfig(walk_errors=False), rng=0) as world:
        world.add_robot(0.0, 0.0, 0.0)
        b = math.radians(bearing)
        world.add_robot(-d * math.sin(b), d * math.cos(b), 200.0)
        img = world.robots[0].capture()
    png = tmp_path / "off.png"
    cv2.imwrite(str(png), img)
    assert run_cli(["vision", "recognize", str(png), "--json"]) == 0
    (det,) = json.loads(capsys.readouterr().out)["detections"]
    assert det["bearing_deg"] == pytest.approx(bearing, abs=0.5)
    assert det["polar_distance_m"] == pytest.approx(d, abs=0.06)
    assert det["distance_m"] < det["polar_distance_m"] - 0.03  # the D-base's, on the axis
    assert run_cli(["vision", "recognize", str(png)]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    assert (
        f"distance {det['polar_distance_m']:.3f} m at bearing {det['bearing_deg']:+.2f} deg" in line
    )
    assert f"(on-axis, D-base: {det['distance_m']:.3f} m)" in line
    # the annotated picture is labelled as the line is (it drew the on-axis distance)
    import fleetform.mission

    drawn: list = []
    original = fleetform.mission.draw_detections

    def spy(image, detections, **kw):  # type: ignore[no-untyped-def]
        drawn.extend(detections)
        return original(image, detections, **kw)

    fleetform.mission.draw_detections = spy  # (the CLI imports it when it draws)
    try:
        assert (
            run_cli(["vision", "recognize", str(png), "--annotate", str(tmp_path / "a.png")]) == 0
        )
    finally:
        fleetform.mission.draw_detections = original
    capsys.readouterr()
    assert drawn[0]["distance_m"] == pytest.approx(det["polar_distance_m"], abs=1e-4)
    assert drawn[0]["bearing_deg"] == pytest.approx(det["bearing_deg"], abs=0.01)
    # a D-base of one's own that reads no distance at this scale: the NAO is still listed
    from fleetform.vision import default_dbase, save_dbase

    db = default_dbase()
    save_dbase(dataclasses.replace(db, b=db.b - 3.0), tmp_path / "neg.json")
    argv = ["vision", "recognize", str(png), "--dbase", str(tmp_path / "neg.json")]
    assert run_cli([*argv, "--json"]) == 0
    (det,) = json.loads(capsys.readouterr().out)["detections"]
    assert det["polar_distance_m"] is None and det["bearing_deg"] is None
    assert run_cli(argv) == 0
    assert "distance n/a (the D-base reads -" in capsys.readouterr().out


def _stdin(monkeypatch: pytest.MonkeyPatch, data: bytes) -> None:
    import io
    import sys

    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))


def test_recognize_and_compass_read_a_picture_from_standard_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """`sim view -o - | vision recognize -` said "-: cannot read (No such file or directory)"."""
    rng = np.random.default_rng(0)
    wide = cv2.GaussianBlur(rng.integers(0, 255, (240, 480, 3), dtype=np.uint8), (0, 0), 2)
    ok, a = cv2.imencode(".png", wide[:, 100:420])
    b = tmp_path / "b.png"
    cv2.imwrite(str(b), wide[:, 90:410])
    _stdin(monkeypatch, a.tobytes())
    assert run_cli(["vision", "compass", "-", str(b), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["visual_deg"] == pytest.approx(2.1, abs=0.3)
    _stdin(monkeypatch, a.tobytes())
    assert run_cli(["vision", "recognize", "-"]) == 0
    assert capsys.readouterr().out.startswith("-: no NAO")
    _stdin(monkeypatch, b"not a picture")
    assert run_cli(["vision", "recognize", "-"]) == 2
    assert "- (standard input): not an image file" in capsys.readouterr().err
    _stdin(monkeypatch, b"")  # (the stage before failed: as a JSON stage says it)
    assert run_cli(["vision", "recognize", "-"]) == 2
    assert "standard input is empty (did the command before it fail?)" in capsys.readouterr().err
    # standard input holds one picture
    _stdin(monkeypatch, a.tobytes())
    assert run_cli(["vision", "compass", "-", "-"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip().splitlines() == [
        "fleetform: error: IMAGE_A - and IMAGE_B -: only one input can be '-'"
    ]


@pytest.mark.parametrize(("w", "h"), [(640, 640), (640, 240), (300, 200)])
def test_a_picture_of_another_shape_is_not_taken_for_a_missions_frame(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], w: int, h: int
) -> None:
    """A 640 x 640 picture was refused talking of a mission's frames/ and `sim view`."""
    png = tmp_path / "photo.png"
    cv2.imwrite(str(png), np.full((h, w, 3), 100, np.uint8))
    assert run_cli(["vision", "recognize", str(png)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip().splitlines() == [
        f"fleetform: error: {png}: {w} x {h} pixels does not have the M-base's aspect ratio "
        "(320 x 240, 1.333 to 1): give a camera picture of that shape"
    ]
