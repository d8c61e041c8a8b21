from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.vision import (
    DistanceModel,
    default_dbase,
    default_mbase,
    fit_distance,
    load_dbase,
    load_mbase,
    local_angle_deg,
    neighbour_polar,
    pixel_bearing_deg,
    save_dbase,
    save_mbase,
)


def test_shipped_mbase_has_72_masks_in_5_degree_steps_and_two_side_masks() -> None:
    mb = default_mbase()
    main = ~mb.side
    assert int(main.sum()) == 72 and int(mb.side.sum()) == 2
    np.testing.assert_allclose(mb.orientations_deg[main], np.arange(0, 360, 5.0))
    assert (mb.head_yaw_deg[main] == 0).all() and (mb.head_yaw_deg[mb.side] == 90).all()
    assert (mb.orientations_deg[mb.side] == 270).all()
    assert mb.distance_m == 0.6 and mb.image_size == (320, 240)
    assert all(m.max() == 1 for m in mb.masks)


def test_shipped_dbase_has_one_pair_per_mask_near_the_papers() -> None:
    db = default_dbase()
    mb = default_mbase()
    assert len(db.a) == mb.count
    assert (db.n == 20).all()
    # Paper's Table 1: a near 0.5, b near 0.1.
    assert 0.35 < float(np.median(db.a)) < 0.6 and 0.0 < float(np.median(db.b)) < 0.25
    assert float(db.rmse_m.max()) < 0.03


def test_mbase_round_trip(tmp_path: Path) -> None:
    mb = default_mbase()
    path = tmp_path / "m.npz"
    save_mbase(mb, path)
    back = load_mbase(path)
    assert back.count == mb.count
    assert all((a == b).all() for a, b in zip(back.masks, mb.masks, strict=True))
    np.testing.assert_array_equal(back.orientations_deg, mb.orientations_deg)
    assert back.horizon_row == mb.horizon_row


def test_shipped_mbase_knows_the_cameras_horizon_row_and_older_files_still_load(
    tmp_path: Path,
) -> None:
    """The horizon row is where points at the camera's height project: f tan(tilt) below the
    centre. A file without it (written before it existed) loads, with no horizon row."""
    import math

    mb = default_mbase()
    f = mb.image_size[0] / 2 / math.tan(math.radians(mb.hfov_deg) / 2)
    assert mb.horizon_row == pytest.approx(mb.image_size[1] / 2 + f * math.tan(0.0209))
    path = tmp_path / "m.npz"
    save_mbase(mb, path)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files if k != "horizon_row"}
    np.savez(tmp_path / "old.npz", **data)
    assert load_mbase(tmp_path / "old.npz").horizon_row is None
    data["horizon_row"] = np.array(1e6)
    np.savez(tmp_path / "far.npz", **data)
    with pytest.raises(InputError, match="horizon_row"):
        load_mbase(tmp_path / "far.npz")


@pytest.mark.parametrize("content", [b"", b"not a zip at all", b"PK\x03\x04garbage"])
def test_corrupt_mbase_files_are_rejected(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    with pytest.raises(InputError, match="bad.npz"):
        load_mbase(path)


def test_mbase_with_inconsistent_arrays_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "m.npz"
    save_mbase(default_mbase(), path)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    data["mask_data"] = data["mask_data"][:-10]
    np.savez(tmp_path / "short.npz", **data)
    with pytest.raises(InputError, match="corrupt M-base"):
        load_mbase(tmp_path / "short.npz")
    data = {k: v for k, v in data.items() if k != "axis_frac"}
    np.savez(tmp_path / "missing.npz", **data)
    with pytest.raises(InputError, match="missing axis_frac"):
        load_mbase(tmp_path / "missing.npz")
    with pytest.raises(InputError, match="cannot read"):
        load_mbase(tmp_path / "nope.npz")


def test_dbase_round_trip_and_corrupt_files(tmp_path: Path) -> None:
    db = default_dbase()
    path = tmp_path / "d.json"
    save_dbase(db, path)
    back = load_dbase(path)
    np.testing.assert_allclose(back.a, db.a)
    obj = json.loads(path.read_text())
    obj["entries"][3]["a"] = -1.0
    (tmp_path / "neg.json").write_text(json.dumps(obj))
    with pytest.raises(InputError, match=r"entries\.3\.a"):
        load_dbase(tmp_path / "neg.json")
    (tmp_path / "trunc.json").write_text(path.read_text()[:200])
    with pytest.raises(InputError, match="malformed JSON"):
        load_dbase(tmp_path / "trunc.json")
    (tmp_path / "fmt.json").write_text(json.dumps({"format": "x", "entries": []}))
    with pytest.raises(InputError):
        load_dbase(tmp_path / "fmt.json")


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("side", "yes", "must be true or false, not str 'yes'"),
        ("side", 1, "must be true or false, not int 1"),
        ("a", "0.5", "must be a number, not str"),
        ("a", True, "must be a number, not bool"),
        ("n", "20", "must be a number, not str"),
        ("n", 20.5, "fractional part"),
    ],
)
def test_a_dbase_entry_takes_json_numbers_and_booleans_only(
    tmp_path: Path, field: str, value: object, words: str
) -> None:
    """pydantic's lax types took "yes" and 1 for a side mask, "0.5" and true for a coefficient
    (true: a = 1.0), "20" for a sample count."""
    entries = default_dbase().table()
    entries[4][field] = value
    with pytest.raises(InputError, match=rf"corrupt D-base at 'entries\.4\.{field}': .*{words}"):
        load_dbase(_dbase_file(tmp_path, "d.json", entries))


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ([1, 2], 'a D-base file holds a JSON object {"format": "fleetform-dbase-1", "entries": '),
        ("dbase", "holds a JSON object"),
        ({"format": "fleetform-dbase-1", "entries": [1]}, "at 'entries.0': must be a JSON object"),
    ],
)
def test_a_dbase_that_is_not_an_object_says_what_it_must_be(
    tmp_path: Path, content: object, words: str
) -> None:
    """A list gave "Input should be a valid dictionary or instance of _File", a class of ours."""
    path = tmp_path / "d.json"
    path.write_text(json.dumps(content))
    with pytest.raises(InputError) as exc:
        load_dbase(path)
    assert str(exc.value).startswith(f"{path}: ") and words in str(exc.value)
    assert "_File" not in str(exc.value) and "_Entry" not in str(exc.value)


def _dbase_file(tmp_path: Path, name: str, entries: list[dict[str, object]]) -> Path:
    path = tmp_path / name
    path.write_text(json.dumps({"format": "fleetform-dbase-1", "entries": entries}))
    return path


def test_a_dbase_that_does_not_cover_the_circle_is_refused_naming_what_is_missing(
    tmp_path: Path,
) -> None:
    """A D-base cut to 10 of its 74 entries, or with an entry moved to theta_deg 7, loaded
    silently, and the nearest entry served the orientations it lacked (0.872 m for 0.847)."""
    entries = default_dbase().table()
    cut = _dbase_file(tmp_path, "cut.json", entries[:10])
    with pytest.raises(InputError) as exc:
        load_dbase(cut)
    assert str(exc.value) == (
        f"{cut}: inconsistent D-base (side masks aside): 10 orientations, where a grid of every "
        "5 deg from 0 has 72: 62 missing (50, 55, 60, ..., 355 deg)"
    )
    moved = [dict(e) for e in entries]
    moved[3]["theta_deg"] = 7.0
    with pytest.raises(
        InputError, match=r"moved\.json: .*1 missing \(15 deg\); 1 off the grid \(7 deg\)"
    ):
        load_dbase(_dbase_file(tmp_path, "moved.json", moved))
    twice = [dict(e) for e in entries]
    twice[3]["theta_deg"] = 10.0
    with pytest.raises(InputError, match=r"1 missing \(15 deg\); 1 given twice \(10 deg\)"):
        load_dbase(_dbase_file(tmp_path, "twice.json", twice))
    uneven = [dict(entries[0], theta_deg=t) for t in (0.0, 50.0, 100.0)]  # 50 is no grid's step
    with pytest.raises(InputError, match=r"not evenly spaced round the circle \(0, 50, 100 deg\)"):
        load_dbase(_dbase_file(tmp_path, "uneven.json", uneven))
    sides = [e for e in entries if e["side"]]
    with pytest.raises(InputError, match="no entries but side ones"):
        load_dbase(_dbase_file(tmp_path, "sides.json", sides))
    with pytest.raises(InputError, match=r"only one orientation \(0 deg\)"):
        load_dbase(_dbase_file(tmp_path, "one.json", entries[:1]))


@pytest.mark.parametrize("step", [5.0, 10.0, 7.2, 120.0])
def test_a_dbase_of_any_even_grid_loads(tmp_path: Path, step: float) -> None:
    """What `vision dbase` writes for an M-base of any step_deg loads (side masks or none)."""
    d = np.linspace(0.5, 1.45, 20)
    thetas = [k * step for k in range(int(round(360 / step)))]
    samples = [(d, 0.6 / (d - 0.1)) for _ in thetas]
    side = [False] * len(thetas)
    if step == 5.0:
        thetas, samples, side = (
            [*thetas, 270.0, 270.0],
            [*samples, *samples[:2]],
            [*side, True, True],
        )
    db = fit_distance(thetas, samples, side=side)
    save_dbase(db, tmp_path / "d.json")
    back = load_dbase(tmp_path / "d.json")
    np.testing.assert_allclose(back.theta_deg, db.theta_deg)
    assert len(back.a) == len(thetas)


def test_fit_distance_recovers_eq6_coefficients() -> None:
    rng = np.random.default_rng(0)
    d = np.round(0.5 + 0.05 * np.arange(20), 2)
    r = 0.52 / (d - 0.09)  # d = 0.52 / r + 0.09
    noisy = d + rng.normal(0, 0.002, d.size)
    model = fit_distance([0.0, 5.0], [(noisy, r), (d, r)])
    np.testing.assert_allclose(model.a, [0.52, 0.52], atol=0.01)
    np.testing.assert_allclose(model.b, [0.09, 0.09], atol=0.01)
    assert model.distance(4.0, 0.52 / 0.91) == pytest.approx(1.0, abs=0.01)
    assert model.entry(358.0) == 0  # orientations wrap around
    with pytest.raises(InputError):
        model.distance(0.0, 0.0)
    with pytest.raises(InputError):
        fit_distance([0.0], [(np.array([1.0]), np.array([0.5]))])


def test_distance_model_uses_the_matching_kind() -> None:
    model = DistanceModel(
        theta_deg=np.array([270.0, 270.0]),
        side=np.array([False, True]),
        a=np.array([0.5, 0.4]),
        b=np.array([0.1, 0.2]),
        rmse_m=np.zeros(2),
        n=np.array([20, 20]),
    )
    assert model.distance(270.0, 1.0) == pytest.approx(0.6)
    assert model.distance(270.0, 1.0, side=True) == pytest.approx(0.6)
    assert model.distance(270.0, 0.5, side=True) == pytest.approx(1.0)


def test_angle_model() -> None:
    assert local_angle_deg(0.0) == 90.0  # Eq. (3): straight ahead is 90 deg in the local frame
    assert local_angle_deg(-30.0) == 60.0
    assert pixel_bearing_deg(160.0, 320, 272.0) == 0.0
    assert pixel_bearing_deg(0.0, 320, 272.0) == pytest.approx(30.46, abs=0.05)
    d, b = neighbour_polar(1.0, 160.0, 20.0, 320, 272.0, mode="paper")
    assert (d, b) == (1.0, 20.0)
    d, b = neighbour_polar(1.0, 160.0, 20.0, 320, 272.0)  # centred: the same in both modes
    assert d == pytest.approx(1.0) and b == pytest.approx(20.0)
    d, b = neighbour_polar(1.0, 60.0, 0.0, 320, 272.0)  # 100 px left of centre
    assert 15.0 < b < 20.2 and d > 1.0
    with pytest.raises(InputError):
        neighbour_polar(1.0, 60.0, 0.0, 320, 272.0, mode="other")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        ((-1.0, 160.0, 0.0), "distance_m"),  # gave 0.0597 m
        ((0.0, 160.0, 0.0), "distance_m"),
        ((math.nan, 160.0, 0.0), "distance_m"),
        ((math.inf, 160.0, 0.0), "distance_m"),
        ((1.0, 5000.0, 0.0), "column u"),  # gave 16.8 m at -86.6 deg
        ((1.0, -321.0, 0.0), "column u"),
        ((1.0, math.nan, 0.0), "column u"),
        ((1.0, 160.0, math.nan), "head_yaw_deg"),
    ],
)
def test_neighbour_polar_refuses_what_no_detection_gives(args: tuple, words: str) -> None:
    for mode in ("pixel", "paper"):
        with pytest.raises(InputError, match=f"neighbour_polar: {words}"):
            neighbour_polar(*args, 320, 272.0, mode=mode)  # type: ignore[arg-type]
    # the columns of a NAO cut by the border, and beyond, up to a picture's width either side
    for u in (-320.0, 0.0, 320.0, 640.0):
        neighbour_polar(1.0, u, 0.0, 320, 272.0)


def test_a_distance_model_refuses_a_nan_orientation() -> None:
    """DistanceModel.distance(nan, 0.5) gave 1.083 m (the first entry's)."""
    with pytest.raises(InputError, match="theta_deg"):
        default_dbase().distance(math.nan, 0.5)


def test_a_recognizer_given_a_path_for_its_mbase_says_load_mbase() -> None:
    """Recognizer("mb.npz") raised AttributeError: 'str' object has no attribute 'masks'."""
    from fleetform.vision import Recognizer

    with pytest.raises(InputError, match=r"mbase must be an MBase \(load_mbase"):
        Recognizer("mb.npz")  # type: ignore[arg-type]
