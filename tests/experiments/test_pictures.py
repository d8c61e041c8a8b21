"""The M-base and D-base from a NAO's own pictures: the simulated NAO's pictures, saved as files
and listed in a manifest, give the bases the simulated calibration makes from the same views."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from fleetform.cli import main
from fleetform.errors import InputError
from fleetform.experiments import (
    build_dbase,
    build_mbase,
    dbase_from_pictures,
    load_pictures,
    mbase_from_pictures,
)
from fleetform.experiments._calibrate import M_BASE_DISTANCE_M
from fleetform.vision import load_dbase, load_mbase

pytestmark = pytest.mark.sim

STEP_DEG = 30.0  # 12 front masks and one side mask: the shipped M-base's recipe, coarser
DISTANCES = (0.6, 0.9, 1.2)


def _shoot(folder):
    """What NAO-i's camera sees in ``build_mbase`` (NAO-j 0.6 m ahead, turning) and in
    ``collect_dbase_samples`` (NAO-j at each distance), saved as PNG files; the manifest."""
    from fleetform.sim import World, WorldConfig

    cfg = WorldConfig(light=1.0, noise=0.0, blur=0.0, resolution="320x240", walk_errors=False)
    entries = []

    def save(name, image, **fields):
        cv2.imwrite(str(folder / name), image)
        entries.append({"file": name, **fields})

    with World(cfg, rng=0) as world:
        obs = world.add_robot(0.0, 0.0, 0.0, 0.0)
        world.add_robot(0.0, M_BASE_DISTANCE_M, 0.0, 0.0)
        thetas = [i * STEP_DEG for i in range(int(360 / STEP_DEG))]
        for t in thetas:
            world.set_pose(1, 0.0, M_BASE_DISTANCE_M, t)
            save(f"m{int(t):03d}.png", obs.capture(), theta_deg=t)
    for k, light in enumerate((1.0, 0.6)):  # the side masks, under two lights as shipped
        dim = WorldConfig(light=light, noise=0.0, blur=0.0, resolution="320x240", walk_errors=False)
        with World(dim, rng=0) as world:
            obs = world.add_robot(0.0, 0.0, 0.0, 0.0)
            world.add_robot(0.0, M_BASE_DISTANCE_M, 270.0, 90.0)
            save(f"side{k}.png", obs.capture(), theta_deg=270, head_yaw_deg=90, side=True)
    with World(cfg, rng=0) as world:
        world.add_robot(0.0, 1.0 - DISTANCES[0], 0.0, 0.0)
        world.add_robot(0.0, 1.0, 0.0, 0.0)
        obs, tgt = world.robots
        for t, yaw, side in [(t, 0.0, False) for t in thetas] + [(270.0, 90.0, True)]:
            tgt.set_head_yaw(yaw)
            world.set_pose(1, 0.0, 1.0, t)
            for d in DISTANCES:
                world.set_pose(0, 0.0, 1.0 - d, 0.0)
                name = f"d{'s' if side else ''}{int(t):03d}_{int(d * 100):03d}.png"
                save(name, obs.capture(), theta_deg=t, head_yaw_deg=yaw, side=side, distance_m=d)
    manifest = folder / "pictures.json"
    manifest.write_text(json.dumps({"hfov_deg": 60.9, "pictures": entries}))
    return manifest


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    return _shoot(tmp_path_factory.mktemp("pictures"))


@pytest.fixture(scope="module")
def simulated():
    return build_mbase(step_deg=STEP_DEG, side_lights=(1.0, 0.6))


def test_the_same_pictures_give_the_same_m_base(shot, simulated):
    got = mbase_from_pictures(load_pictures(shot))
    assert got.count == simulated.count == 14
    for a, b in zip(got.masks, simulated.masks, strict=True):
        assert np.array_equal(a, b)
    for name in ("orientations_deg", "head_yaw_deg", "side", "axis_frac"):
        np.testing.assert_allclose(getattr(got, name), getattr(simulated, name), atol=1e-12)
    assert got.image_size == simulated.image_size and got.hfov_deg == simulated.hfov_deg
    assert got.horizon_row == pytest.approx(simulated.horizon_row)


def test_the_same_pictures_give_the_same_d_base(shot, simulated):
    got = dbase_from_pictures(load_pictures(shot), simulated)
    want = build_dbase(simulated, distances=DISTANCES)
    for name in ("theta_deg", "side", "n"):
        assert np.array_equal(getattr(got, name), getattr(want, name))
    np.testing.assert_allclose(got.a, want.a, atol=1e-9)
    np.testing.assert_allclose(got.b, want.b, atol=1e-9)


def test_the_command_line_writes_both_bases(shot, tmp_path, capsys):
    mb, db = tmp_path / "m.npz", tmp_path / "d.json"
    for argv in (
        ["vision", "mbase", "--pictures", str(shot), "-o", str(mb)],
        ["vision", "dbase", "--pictures", str(shot), "--mbase", str(mb), "-o", str(db)],
    ):
        try:
            main(argv)
        except SystemExit as exc:
            assert exc.code in (0, None)
    assert load_mbase(mb).count == 14
    assert len(load_dbase(db).a) == 14
    assert "14 masks (2 side)" in capsys.readouterr().out
    # the D-base of a NAO's pictures goes with the M-base of its pictures, not the shipped one
    with pytest.raises(SystemExit):
        main(["vision", "dbase", "--pictures", str(shot), "-o", str(tmp_path / "e.json")])
    assert "--pictures: give --mbase" in capsys.readouterr().err


def _manifest(tmp_path, doc):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    return path


def test_bad_manifests_are_refused_naming_the_entry_and_field(shot, tmp_path):
    good = json.loads(shot.read_text())
    first = {**good["pictures"][0], "file": str(shot.parent / good["pictures"][0]["file"])}
    cases = [
        ([], "holds a JSON object"),
        ({"pictures": []}, "field 'pictures'"),
        ({"pictures": [first], "hfov": 60}, "unknown field 'hfov' (did you mean 'hfov_deg'?)"),
        ({"pictures": [{**first, "theta": 0}]}, "pictures[0]: unknown field 'theta'"),
        ({"pictures": [{**first, "theta_deg": 360}]}, "field 'pictures.0.theta_deg'"),
        ({"pictures": [{**first, "side": "yes"}]}, "must be true or false"),
        ({"pictures": [{**first, "distance_m": 0}]}, "field 'pictures.0.distance_m'"),
    ]
    for doc, words in cases:
        with pytest.raises(InputError, match=None) as err:
            load_pictures(_manifest(tmp_path, doc))
        assert words in str(err.value), (doc, str(err.value))
    # two pictures of one orientation at 0.6 m; a D-base orientation the M-base has not
    cases = [
        ({"pictures": ["m000.png"]}, "pictures[0]: a picture is a JSON object such as"),
    ]
    for doc, words in cases:
        with pytest.raises(InputError) as err:
            load_pictures(_manifest(tmp_path, doc))
        assert words in str(err.value), (doc, str(err.value))
    # the pictures are read when used
    gone = [{**first, "file": "missing.png"}, {**first, "theta_deg": 180, "file": "missing.png"}]
    with pytest.raises(InputError, match=r"pictures\[0\]: .*missing\.png: cannot read"):
        mbase_from_pictures(load_pictures(_manifest(tmp_path, {"pictures": gone})))
    twice = load_pictures(_manifest(tmp_path, {"pictures": [first, first]}))
    with pytest.raises(
        InputError, match=r"pictures\[1\] .* the same orientation \(0 deg\) as pictures\[0\], both"
    ):
        mbase_from_pictures(twice)
    # front pictures not evenly round the circle: no D-base file could hold their orientations
    uneven = [{**first, "theta_deg": t} for t in (0, 90, 180)]
    with pytest.raises(InputError, match=r"front pictures: 3 orientations, .* 1 missing \(270"):
        mbase_from_pictures(load_pictures(_manifest(tmp_path, {"pictures": uneven})))
    odd = {**first, "theta_deg": 10, "distance_m": 0.9}
    with pytest.raises(InputError, match="orientation 10 deg, head yaw 0 is none of the M-base"):
        dbase_from_pictures(
            load_pictures(_manifest(tmp_path, {"pictures": [odd]})),
            build_mbase(step_deg=90, side_lights=()),
        )


def test_a_picture_without_a_nao_is_named(tmp_path):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 128, dtype=np.uint8))
    two = [{"file": "blank.png", "theta_deg": 0}, {"file": "blank.png", "theta_deg": 180}]
    path = _manifest(tmp_path, {"pictures": two})
    with pytest.raises(
        InputError, match=r"p\.json: pictures\[0\] \(blank\.png\): M-base: no orange"
    ):
        mbase_from_pictures(load_pictures(path))


def test_a_manifest_on_standard_input_names_pictures_from_the_current_folder(
    shot, tmp_path, monkeypatch, capsys
):
    import io
    import sys

    monkeypatch.chdir(shot.parent)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(shot.read_bytes())))
    out = tmp_path / "m.npz"
    try:
        main(["vision", "mbase", "--pictures", "-", "-o", str(out)])
    except SystemExit as exc:
        assert exc.code in (0, None)
    assert load_mbase(out).count == 14
