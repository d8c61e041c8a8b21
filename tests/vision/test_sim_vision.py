"""Recognition, distance and search on NAOs rendered by the simulated world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleetform.vision import Recognizer, SearchParams, default_dbase, search_neighbors

sim = pytest.importorskip("fleetform.sim")
pytestmark = pytest.mark.sim

TARGET_Y = 1.0


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def rec() -> Recognizer:
    return Recognizer(dbase=default_dbase())


@pytest.fixture(scope="module")
def pair_world():  # type: ignore[no-untyped-def]
    cfg = sim.WorldConfig(walk_errors=False, noise=0.0)
    with sim.World(cfg, rng=0) as world:
        world.add_robot(0.0, 0.0, 0.0)
        world.add_robot(0.0, TARGET_Y, 0.0)
        yield world


def _frame(world, d: float, theta: float, bearing_deg: float = 0.0) -> np.ndarray:  # type: ignore[no-untyped-def]
    world.set_pose(1, 3.0, 3.0, 0.0)
    world.set_pose(0, 0.0, TARGET_Y - d, math.degrees(0.0) + bearing_deg)
    world.set_pose(1, 0.0, TARGET_Y, theta)
    return world.robots[0].capture()


def test_recognition_at_known_poses(pair_world, rec: Recognizer) -> None:  # type: ignore[no-untyped-def]
    orient_err, dist_err = [], []
    for d in (0.5, 0.8, 1.1, 1.45):
        for theta in range(0, 360, 45):
            theta_true = theta + 12.5  # between two masks
            dets = rec.recognize(_frame(pair_world, d, theta_true))
            assert len(dets) == 1, (d, theta_true, dets)
            det = dets[0]
            orient_err.append(abs(_wrap(det.orientation_deg - theta_true)))
            assert det.distance_m is not None
            dist_err.append(abs(det.distance_m - d))
            assert abs(det.centre[0] - 160.0) < 6.0  # the target is on the optical axis
    assert max(dist_err) <= 0.05
    assert np.mean(np.array(orient_err) <= 10.0) >= 0.9


def test_pixel_bearing_locates_an_off_centre_neighbour(pair_world, rec: Recognizer) -> None:  # type: ignore[no-untyped-def]
    from fleetform.vision import neighbour_polar

    img = _frame(
        pair_world, 1.0, 200.0, bearing_deg=10.0
    )  # observer turned left: target on the right
    (det,) = rec.recognize(img)
    assert det.distance_m is not None
    dist, bearing = neighbour_polar(det.distance_m, det.centre[0], 0.0, 320, 272.0)
    assert bearing == pytest.approx(-10.0, abs=1.0)
    assert dist == pytest.approx(1.0, abs=0.05)


def test_no_detection_in_the_empty_room_or_on_distractors(rec: Recognizer) -> None:
    cfg = sim.WorldConfig(walk_errors=False, noise=2.0)
    with sim.World(cfg, rng=1) as world:
        robot = world.add_robot(0.0, 0.0, 0.0)
        for yaw in (-90.0, -30.0, 0.0, 45.0, 110.0):
            robot.set_head_yaw(yaw)
            assert rec.recognize(robot.capture()) == []
        for x, y, size in ((0.3, 0.9, 0.2), (-0.4, 1.3, 0.3), (0.1, 1.8, 0.1), (0.6, 1.5, 0.25)):
            world.add_distractor(x, y, size)
        for yaw in (-20.0, 0.0, 20.0):
            robot.set_head_yaw(yaw)
            assert rec.recognize(robot.capture()) == []
            assert rec.recognize(robot.capture(), "paper") == []


def test_fast_and_paper_methods_agree(pair_world, rec: Recognizer) -> None:  # type: ignore[no-untyped-def]
    for d, theta in ((0.6, 30.0), (0.9, 175.0), (1.2, 265.0), (1.4, 95.0)):
        img = _frame(pair_world, d, theta)
        fast = rec.recognize(img, "fast")
        paper = rec.recognize(img, "paper")
        assert fast == paper


def test_search_returns_every_visible_neighbour_once(rec: Recognizer) -> None:
    scene = sim.random_scene(3, seed=4)
    with sim.World.from_scene(scene) as world:
        poses = world.true_poses()
        res = search_neighbors(world.robots[0], recognizer=rec, params=SearchParams())
    truth = [(p[0] - poses[0, 0], p[1] - poses[0, 1]) for p in poses[1:]]
    found = []
    for o in res.observations:
        ang = math.radians(o.orientation_deg + o.head_yaw_deg)
        found.append((-o.distance_m * math.sin(ang), o.distance_m * math.cos(ang)))
    for tx, ty in truth:
        if math.hypot(tx, ty) <= 1.45:
            hits = [f for f in found if math.hypot(f[0] - tx, f[1] - ty) < 0.15]
            assert len(hits) == 1, (truth, found)
    for fx, fy in found:  # nothing seen where there is no robot
        assert min(math.hypot(fx - tx, fy - ty) for tx, ty in truth) < 0.15
    assert abs(res.orientation_deg - 180.0) < 1.0


def test_a_camera_of_another_field_of_view_still_measures_its_neighbours(rec: Recognizer) -> None:
    """NAO V6's top camera (56.3 degrees across; the bases were made with V4's 60.9): it sees
    NAOs 8 % larger, and the D-base put them 8 cm too near (1.108 m for 1.202)."""
    import dataclasses

    scene = sim.random_scene(3, seed=4)
    with sim.World.from_scene(scene) as world:
        world.camera = dataclasses.replace(world.camera, hfov_deg=56.3, vfov_deg=43.7)
        poses = world.true_poses()
        res = search_neighbors(world.robots[0], recognizer=rec, params=SearchParams())
    truth = [(p[0] - poses[0, 0], p[1] - poses[0, 1]) for p in poses[1:]]
    assert len(res.observations) == 2
    for o in res.observations:
        ang = math.radians(o.orientation_deg + o.head_yaw_deg)
        fx, fy = -o.distance_m * math.sin(ang), o.distance_m * math.cos(ang)
        assert min(math.hypot(fx - tx, fy - ty) for tx, ty in truth) < 0.05
    assert abs(res.orientation_deg - 180.0) < 1.0  # (the compass with its own focal length)


def test_a_d_base_that_reads_no_distance_drops_the_detection_not_the_search(
    rec: Recognizer,
) -> None:
    """A D-base of one's own with b < 0 reads a distance of 0 or less at scales beyond its
    calibration: no measurement. neighbour_polar refuses such a distance; the search leaves the
    detection out (it must not end a mission), and keeps those the D-base can read."""
    import dataclasses

    db = default_dbase()
    scene = sim.random_scene(3, seed=4)
    for b, seen in ((db.b - 10.0, 0), (db.b, 2)):
        broken = dataclasses.replace(db, b=b)
        with sim.World.from_scene(scene) as world:
            res = search_neighbors(
                world.robots[0], recognizer=Recognizer(rec.mbase, rec.params, broken),
                params=SearchParams(), dbase=broken,
            )  # fmt: skip
        assert len(res.observations) == seen
        assert (res.unmeasured > 0) == (seen == 0), res.unmeasured  # counted, not silent


def test_the_scale_is_taken_to_the_m_bases_own_camera(rec: Recognizer) -> None:
    """The search took every camera's scale to 60.9 degrees, whatever camera the M-base said it
    was made with: bases made with a 50-degree camera read a NAO at 0.8 m as 0.975 m. An M-base
    that says it was made with the robot's own camera (56.3 here) has its scale used as it is:
    these masks, made at 60.9, then put the NAOs about 8 % too near, as before the correction."""
    import dataclasses

    scene = sim.random_scene(3, seed=4)
    said_563 = Recognizer(dataclasses.replace(rec.mbase, hfov_deg=56.3), rec.params, rec.dbase)
    errors = {}
    for name, r in (("60.9", rec), ("56.3", said_563)):
        with sim.World.from_scene(scene) as world:
            world.camera = dataclasses.replace(world.camera, hfov_deg=56.3, vfov_deg=43.7)
            poses = world.true_poses()
            res = search_neighbors(world.robots[0], recognizer=r, params=SearchParams())
        true = sorted(math.dist(p[:2], poses[0, :2]) for p in poses[1:])
        got = sorted(o.distance_m for o in res.observations)
        assert len(got) == 2
        errors[name] = [g - t for g, t in zip(got, true, strict=True)]
    assert max(abs(e) for e in errors["60.9"]) < 0.04, errors
    assert all(-0.14 < e < -0.04 for e in errors["56.3"]), errors


@pytest.mark.parametrize("start", [(0.5, -0.4, 30.0), (-0.6, 0.3, 200.0)])
def test_a_half_turn_in_a_3_m_room_keeps_within_2_degrees(start) -> None:  # type: ignore[no-untyped-def]
    """Near walls vision alone over-read a half turn by 3.7 degrees (median; their parallax is
    not corrected), and 3-NAO missions in a 3 m room failed: the fused compass leans on the gyro
    when the floor correction says the scene is near."""
    from fleetform.vision import VisualCompass

    cfg = sim.WorldConfig(walk_errors=True, room_size=3.0, texture_seed=3)
    with sim.World(cfg, rng=5) as world:
        robot = world.add_robot(*start)
        compass = VisualCompass(focal_px=robot.camera.focal_px)
        compass.reset(robot.capture(), robot.imu_yaw())
        first = world.true_pose(0)[2]
        visual = 0.0
        for _ in range(12):
            robot.rotate(15.0)
            reading = compass.update(robot.capture(), robot.imu_yaw())
            visual += reading.visual_deg if reading.visual_deg is not None else reading.delta_deg
        true = (world.true_pose(0)[2] - first) % 360.0
        assert abs(_wrap(compass.orientation_deg - true)) < 2.0
        assert _wrap(visual - true) > 2.0  # vision alone is off here: the test is not idle
