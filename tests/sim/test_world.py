"""The simulated world: camera projection, occlusion, orange segmentation, motion, seeds, errors."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.errors import FleetformError, InputError
from fleetform.robot import CameraSpec, Robot, WalkResult, camera_spec
from fleetform.sim import ROBOT_RADIUS_M, World, WorldConfig, _nao
from fleetform.sim._nao import CAMERA_FORWARD_M

pytestmark = pytest.mark.sim

ORANGE_LO, ORANGE_HI = (2, 170, 50), (10, 255, 255)  # the paper's HSV range (Section 3.1.1)
SHOULDER_HALF_WIDTH_M = 0.134  # outer faces of the shoulder caps


def orange_mask(img: np.ndarray) -> np.ndarray:
    return cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), ORANGE_LO, ORANGE_HI) > 0


@pytest.fixture(scope="module")
def world():
    with World(WorldConfig(walk_errors=False), rng=0) as w:
        w.add_robot(0.0, 0.0, 0.0)
        yield w


def test_camera_spec_matches_nao_forehead_camera():
    cam = camera_spec()
    assert (cam.width, cam.height) == (320, 240)
    assert cam.focal_px == pytest.approx(272.1, abs=0.3)
    assert camera_spec("640x480").focal_px == pytest.approx(2 * cam.focal_px)
    assert cam.column_of_bearing(0.0) == 160.0
    assert cam.bearing_of_column(cam.column_of_bearing(20.0)) == pytest.approx(20.0)
    # the vertical field of view follows from the same focal length
    vfov = math.degrees(2 * math.atan(cam.height / 2 / cam.focal_px))
    assert vfov == pytest.approx(cam.vfov_deg, abs=0.1)
    with pytest.raises(InputError, match="800x600"):
        camera_spec("800x600")


def test_sim_robot_is_a_robot(world):
    robot = world.robots[0]
    assert isinstance(robot, Robot)
    assert isinstance(robot.camera, CameraSpec)
    img = robot.capture()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8


def project_orange_corners(world, observer, x, y, theta_deg):
    """Pinhole projection (u, v) in ``observer``'s camera of the corners of the orange boxes of a
    NAO at (x, y, theta), those inside the image's rows."""
    th = math.radians(theta_deg)
    right, fwd = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    pts = []
    for boxes, dz in ((_nao.body_boxes(), 0.0), (_nao.head_boxes(), _nao.NECK_Z_M)):
        for b in boxes:
            if b.color != "orange":
                continue
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        bx = b.center[0] + sx * b.half[0]
                        by = b.center[1] + sy * b.half[1]
                        xy = np.array([x, y]) + bx * right + by * fwd
                        pts.append([xy[0], xy[1], dz + b.center[2] + sz * b.half[2]])
    eye, R = world.camera_pose(observer)
    cam = (np.array(pts) - eye) @ R
    cs = world.camera
    u = cs.width / 2 + cs.focal_px * cam[:, 0] / cam[:, 2]
    v = cs.height / 2 + cs.focal_px * cam[:, 1] / cam[:, 2]
    keep = (v >= 0) & (v <= cs.height)
    return u[keep], v[keep]


@pytest.mark.parametrize("distance", [0.6, 1.0, 1.4])
@pytest.mark.parametrize("bearing_deg", [-20.0, 0.0, 15.0])
def test_projection_follows_the_pinhole_model(world, distance, bearing_deg):
    """NAO-j facing NAO-i appears where the pinhole model with NAO's field of view puts it."""
    b = math.radians(bearing_deg)
    xj, yj = -distance * math.sin(b), distance * math.cos(b)
    j = world.add_robot(xj, yj, theta_deg=bearing_deg + 180.0)
    try:
        img = world.render(0)
        u, v = project_orange_corners(world, 0, xj, yj, bearing_deg + 180.0)
    finally:
        j.close()
    cam = world.camera
    mask = orange_mask(img)
    cols = np.flatnonzero(mask.any(axis=0))
    rows = np.flatnonzero(mask.any(axis=1))
    # columns from the bearing: leftmost and rightmost orange (the shoulder caps), unless cut off
    if u.min() > 0:
        assert cols[0] == pytest.approx(u.min(), abs=1.5)
    if u.max() < cam.width:
        assert cols[-1] + 1 == pytest.approx(u.max(), abs=1.5)
    # the top of the head band
    assert rows[0] == pytest.approx(max(v.min(), 0.0), abs=1.5)
    if bearing_deg == 0.0:
        # apparent width from the distance: f * 0.268 m / depth (caps' front 0.04 m nearer)
        depth = distance - CAMERA_FORWARD_M - 0.04
        expect_width = cam.focal_px * 2 * SHOULDER_HALF_WIDTH_M / depth
        assert cols[-1] + 1 - cols[0] == pytest.approx(expect_width, abs=1.5)
        assert 0.5 * (cols[0] + cols[-1] + 1) == pytest.approx(cam.width / 2, abs=1.0)


def test_nearer_robot_hides_farther_one(world):
    far = world.add_robot(0.0, 2.0, 180.0)
    alone_far = orange_mask(world.render(0))
    near = world.add_robot(0.0, 1.0, 180.0)
    both = world.render(0)
    far.close()
    near_only = world.render(0)
    near.close()
    assert alone_far.sum() > 200
    # of the far robot's orange, (almost) nothing is left that is not the near robot's picture
    changed = np.any(both != near_only, axis=2)
    assert (changed & alone_far).sum() < 0.05 * alone_far.sum()


def test_default_room_has_no_orange_and_robots_do(world):
    counts = []
    for yaw in range(-110, 120, 20):
        world.robots[0].set_head_yaw(yaw)
        counts.append(int(orange_mask(world.render(0)).sum()))
    world.robots[0].set_head_yaw(0)
    for x, y in ((4.0, -4.0), (-4.2, 3.0)):  # near the walls and corners, all round
        for theta in range(0, 360, 45):
            world.set_pose(0, x, y, theta)
            counts.append(int(orange_mask(world.render(0)).sum()))
    world.set_pose(0, 0.0, 0.0, 0.0)
    assert counts == [0] * len(counts)
    # facing NAO-j at 0.6 m (the M-base distance): head band, both shoulder caps, chest plate
    j = world.add_robot(0.0, 0.6, 180.0)
    try:
        mask = orange_mask(world.render(0)).astype(np.uint8)
    finally:
        j.close()
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask)
    big = [s for s in stats[1:] if s[cv2.CC_STAT_AREA] > 40]
    assert len(big) >= 4


@pytest.mark.parametrize(
    ("light", "tint", "azimuth"),
    [(0.6, (1.0, 1.0, 1.0), 30.0), (1.4, (1.0, 1.0, 1.0), 200.0), (1.0, (1.0, 0.9, 0.75), 120.0)],
)
def test_orange_survives_varied_light(light, tint, azimuth):
    cfg = WorldConfig(light=light, light_tint=tint, light_azimuth_deg=azimuth)
    with World(cfg, rng=0) as w:
        w.add_robot(0.0, 0.0)
        w.add_robot(0.0, 0.8, 180.0)
        img = w.render(0)
        w.robots[1].close()
        empty = w.render(0)
    drawn = np.any(img != empty, axis=2)  # where NAO-j is
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    orangeish = drawn & (hsv[..., 1] > 200)  # the saturated (orange) parts of the body
    in_range = orange_mask(img) & drawn
    assert orangeish.sum() > 300
    assert in_range.sum() >= 0.9 * orangeish.sum()
    assert orange_mask(empty).sum() == 0


def test_visual_compass_finds_many_corners(world):
    orb = cv2.ORB_create(nfeatures=1000)
    for yaw in (-90, 0, 45):
        world.robots[0].set_head_yaw(yaw)
        gray = cv2.cvtColor(world.render(0), cv2.COLOR_BGR2GRAY)
        assert len(orb.detect(gray, None)) >= 300
    world.robots[0].set_head_yaw(0)


def test_head_yaw_clamps_and_strict_mode_raises(world):
    robot = world.robots[0]
    robot.set_head_yaw(150.0)
    assert robot.head_yaw == pytest.approx(119.5)
    robot.set_head_yaw(-150.0)
    assert robot.head_yaw == pytest.approx(-119.5)
    with pytest.raises(InputError, match="130"):
        robot.set_head_yaw(130.0, strict=True)
    robot.set_head_yaw(0.0)


def test_head_yaw_turns_the_view(world):
    """A robot 45 deg to the left appears centred after turning the head 45 deg left."""
    j = world.add_robot(-1.0 * math.sin(math.radians(45)), math.cos(math.radians(45)), 225.0)
    try:
        world.robots[0].set_head_yaw(45.0)
        cols = np.flatnonzero(orange_mask(world.render(0)).any(axis=0))
    finally:
        world.robots[0].set_head_yaw(0.0)
        j.close()
    assert 0.5 * (cols[0] + cols[-1] + 1) == pytest.approx(160.0, abs=1.5)


def test_exact_walk_without_errors():
    with World(WorldConfig(walk_errors=False), rng=1) as w:
        r = w.add_robot(0.5, -1.0, theta_deg=30.0)
        res = r.walk(0.8)
        assert res == WalkResult(commanded_m=0.8, walked_m=0.8, blocked=False)
        x, y, th = w.true_pose(0)
        assert_allclose(
            [x, y, th],
            [0.5 - 0.8 * math.sin(math.radians(30)), -1.0 + 0.8 * math.cos(math.radians(30)), 30.0],
            atol=1e-9,
        )
        r.rotate(-120.0)
        assert w.true_pose(0)[2] == pytest.approx(-90.0)
        assert r.imu_yaw() == pytest.approx(-120.0)  # turned since it was placed
        r.walk(-0.3)  # backwards, facing east: goes west
        assert_allclose(w.true_pose(0)[:2], [x - 0.3, y], atol=1e-9)


def test_blocked_walk_stops_at_contact():
    with World(WorldConfig(walk_errors=False), rng=2) as w:
        a = w.add_robot(0.0, 0.0)
        w.add_robot(0.0, 1.0)
        res = a.walk(2.0)
        assert res.blocked
        assert w.true_pose(0)[1] == pytest.approx(1.0 - 2 * ROBOT_RADIUS_M, abs=1e-3)
        assert res.walked_m == pytest.approx(1.0 - 2 * ROBOT_RADIUS_M, abs=1e-3)
        assert a.walk(0.1).walked_m == pytest.approx(0.0, abs=1e-3)  # still blocked
        assert not a.walk(-0.2).blocked  # backing away is free
        a.rotate(90.0)  # face west, walk into the wall
        res = a.walk(10.0)
        assert res.blocked
        assert w.true_pose(0)[0] == pytest.approx(-5.0 + ROBOT_RADIUS_M, abs=1e-3)


@pytest.mark.parametrize("m", [1e9, -1e4, 14.2])
def test_a_walk_longer_than_the_room_is_refused(m):
    """walk(1e9) was a MemoryError (1.5 TiB of steps); walk(1e4) with walking errors came back
    unblocked after circling 2 cm from its start (the errors' model is fitted to 0.2-1 m)."""
    with World(rng=4) as w:
        a = w.add_robot(0.0, 0.0)
        with pytest.raises(InputError, match="longer than the room's diagonal"):
            a.walk(m)
        assert w.true_pose(0)[:2] == pytest.approx([0.0, 0.0])
        assert not a.walk(-0.1).blocked  # the robot is still there to walk


def test_walk_errors_look_like_table_2():
    """Orientation errors grow with the distance walked: ~0 at 0.2 m, 0.1-0.6 rad at 1 m."""
    with World(rng=3) as w:
        robots = [w.add_robot(-3.5 + 1.0 * k, -4.0) for k in range(8)]
        err_short, err_long = [], []
        for _ in range(6):
            for k, r in enumerate(robots):
                th0 = math.radians(w.true_pose(k)[2])
                r.walk(0.2)
                err_short.append(math.radians(w.true_pose(k)[2]) - th0)
                r.walk(-0.2)
                th0 = math.radians(w.true_pose(k)[2])
                r.walk(1.0)
                err_long.append(math.radians(w.true_pose(k)[2]) - th0)
                w.set_pose(k, -3.5 + 1.0 * k, -4.0, 0.0)
        short, long_ = np.abs(err_short), np.abs(err_long)
        assert np.median(short) < 0.12
        assert 0.15 < np.median(long_) < 0.7
        assert np.median(long_) > 2 * np.median(short)


def test_imu_drifts_slowly():
    with World(rng=4) as w:
        r = w.add_robot(0.0, 0.0)
        for _ in range(4):
            r.rotate(90.0)
        true_turn = w.true_pose(0)[2]
        assert abs(((r.imu_yaw() - true_turn) + 180) % 360 - 180) < 5.0


def test_same_seed_same_image_and_noise_differs_by_seed():
    cfg = WorldConfig(noise=4.0, blur=0.7)
    images = []
    for seed in (5, 5, 6):
        with World(cfg, rng=seed) as w:
            w.add_robot(0.0, 0.0)
            w.add_robot(0.3, 0.9, 160.0)
            images.append(w.robots[0].capture())
    assert np.array_equal(images[0], images[1])
    assert not np.array_equal(images[0], images[2])


def test_two_worlds_side_by_side():
    with World(rng=7) as w1, World(rng=8) as w2:
        w1.add_robot(0.0, 0.0)
        w1.add_robot(0.0, 0.7, 180.0)
        w2.add_robot(0.0, 0.0)
        w2.add_robot(1.0, 1.0, 90.0)
        assert w1.client_id != w2.client_id
        a1, a2 = w1.render(0), w2.render(0)
        w2.set_pose(1, -0.5, 1.2, 10.0)
        w2.robots[0].set_head_yaw(30.0)
        assert np.array_equal(w1.render(0), a1)
        assert not np.array_equal(w2.render(0), a2)
        w2.close()
        assert np.array_equal(w1.render(0), a1)


def test_bad_poses_and_values_name_the_value():
    with World(rng=9) as w:
        with pytest.raises(InputError, match=r"7\.5"):
            w.add_robot(7.5, 0.0)
        w.add_robot(0.0, 0.0)
        with pytest.raises(InputError, match="overlaps robot 0"):
            w.add_robot(0.1, 0.1)
        with pytest.raises(InputError, match="130"):
            w.add_robot(2.0, 2.0, head_yaw_deg=130.0)
        with pytest.raises(InputError, match="nan"):
            w.add_robot(float("nan"), 0.0)
        w.add_robot(1.0, 0.0)
        with pytest.raises(InputError, match="overlaps robot 1"):
            w.set_pose(0, 0.9, 0.1, 0.0)
        w.set_pose(0, 0.0, 0.0, 45.0)  # its own old place is fine
        with pytest.raises(InputError, match="no robot with index 5"):
            w.true_pose(5)
        w.add_distractor(2.0, 2.0, 0.3)
        with pytest.raises(InputError, match="distractor 0"):
            w.add_robot(2.1, 2.1)
        with pytest.raises(InputError, match="size"):
            w.add_distractor(-2.0, 2.0, 5.0)
    with pytest.raises(InputError, match="800x600"):
        World(WorldConfig(resolution="800x600"))
    with pytest.raises(InputError, match="light"):
        World(WorldConfig(light=-1.0))


def test_closing_releases_the_client():
    import pybullet

    w = World(rng=10)
    r = w.add_robot(0.0, 0.0)
    cid = w.client_id
    w.close()
    w.close()  # idempotent
    assert pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"] == 0
    with pytest.raises(FleetformError, match="closed"):
        r.capture()
    with pytest.raises(FleetformError, match="closed"):
        w.add_robot(1.0, 1.0)


def test_vga_resolution():
    with World(WorldConfig(resolution="640x480"), rng=11) as w:
        w.add_robot(0.0, 0.0)
        w.add_robot(0.0, 1.0, 180.0)
        img = w.robots[0].capture()
        assert img.shape == (480, 640, 3)
        cols = np.flatnonzero(orange_mask(img).any(axis=0))
        assert 0.5 * (cols[0] + cols[-1] + 1) == pytest.approx(320.0, abs=2.0)


def test_distractors_are_orange_and_block():
    with World(WorldConfig(walk_errors=False), rng=12) as w:
        r = w.add_robot(0.0, 0.0)
        w.add_distractor(0.0, 1.5, 0.2)
        assert orange_mask(r.capture()).sum() > 100
        res = r.walk(3.0)
        assert res.blocked
        assert w.true_pose(0)[1] == pytest.approx(
            1.5 - 0.2 / math.sqrt(2) - ROBOT_RADIUS_M, abs=1e-3
        )


def test_robot_added_after_a_close_renders_like_a_fresh_world():
    """PyBullet reuses a removed body's id; the new robot must still not see itself."""
    with World(rng=13) as w, World(rng=13) as fresh:
        w.add_robot(0.0, 0.0)
        w.add_robot(0.0, 1.0, 180.0)
        w.render(0)
        w.render(1)
        w.robots[1].close()
        w.add_robot(0.0, 1.0, 180.0)
        fresh.add_robot(0.0, 0.0)
        fresh.add_robot(0.0, 1.0, 180.0)
        assert np.array_equal(w.render(2), fresh.render(1))
        assert np.array_equal(w.render(0), fresh.render(0))


def test_turning_errors_are_seeded_and_switchable():
    def turn(seed, errors):
        with World(WorldConfig(walk_errors=errors), rng=seed) as w:
            r = w.add_robot(0.0, 0.0)
            r.rotate(180.0)
            r.walk(0.5)
            return w.true_pose(0), r.imu_yaw()

    assert turn(14, True) == turn(14, True)
    (x, y, th), imu = turn(14, True)
    assert (x, y, th) != turn(15, True)[0]
    assert abs(abs(th) - 180.0) < 45.0 and th != 180.0
    assert abs(((imu - th) + 180) % 360 - 180) < 3.0  # the gyro follows the true turn closely
    (x, y, th), imu = turn(14, False)
    assert (x, y, abs(th), abs(imu)) == pytest.approx((0.0, -0.5, 180.0, 180.0), abs=1e-9)
