from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.vision import CompassParams, VisualCompass, estimate_rotation

W, H = 320, 240
FOCAL = (W / 2) / math.tan(math.radians(60.9) / 2)
# A pure rotation about the optical centre: no lever arm, no tilt.
PURE = CompassParams(camera_forward_m=0.0, tilt_rad=0.0)


def _panorama(seed: int = 3) -> np.ndarray:
    """A textured cylinder around the camera: 360 degrees over 2048 columns."""
    rng = np.random.default_rng(seed)
    pano = rng.integers(60, 200, size=(H, 2048, 3), dtype=np.uint8)
    pano = cv2.GaussianBlur(pano, (0, 0), 3)
    for _ in range(400):
        x, y = int(rng.integers(0, 2048)), int(rng.integers(0, H))
        color = tuple(int(c) for c in rng.integers(0, 255, 3))
        if rng.random() < 0.5:
            cv2.circle(pano, (x, y), int(rng.integers(3, 15)), color, -1)
        else:
            cv2.rectangle(pano, (x, y), (x + int(rng.integers(4, 30)), y + 12), color, -1)
    return pano


def _view(pano: np.ndarray, yaw_deg: float) -> np.ndarray:
    """The pinhole view of the cylinder from a camera turned ``yaw_deg`` to the left."""
    u = np.arange(W) + 0.5
    bearing = np.degrees(np.arctan((W / 2 - u) / FOCAL)) + yaw_deg  # left positive
    col = (-bearing / 360.0 * pano.shape[1]) % pano.shape[1]
    map_x = np.tile(col.astype(np.float32), (H, 1))
    map_y = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, axis=1)
    return cv2.remap(pano, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


@pytest.fixture(scope="module")
def pano() -> np.ndarray:
    return _panorama()


@pytest.mark.parametrize("turn", [-15.0, -5.0, 3.0, 10.0, 15.0, 25.0])
def test_compass_recovers_known_rotations(pano: np.ndarray, turn: float) -> None:
    a, b = _view(pano, 30.0), _view(pano, 30.0 + turn)
    r = estimate_rotation(a, b, FOCAL, params=PURE)
    assert r.accepted, r.flags
    assert r.visual_deg == pytest.approx(turn, abs=0.3)
    assert r.inliers >= 20 and 0 < r.matched_fraction <= 1


def test_compass_integrates_a_half_turn(pano: np.ndarray) -> None:
    compass = VisualCompass(focal_px=FOCAL, params=PURE)
    yaw = 0.0
    compass.reset(_view(pano, yaw), 0.0)
    for _ in range(12):
        yaw += 15.0
        compass.update(_view(pano, yaw), yaw + 0.3)  # the gyro drifts a little
    assert compass.orientation_deg == pytest.approx(180.0, abs=1.0)
    assert len(compass.history) == 12


def test_compass_refuses_a_blank_wall_and_falls_back_on_the_gyro() -> None:
    blank = np.full((H, W, 3), 128, np.uint8)
    r = estimate_rotation(blank, blank, FOCAL, gyro_deg=12.0)
    assert not r.accepted and "few_features" in r.flags
    assert r.delta_deg == 12.0


def test_compass_refuses_repeated_patterns() -> None:
    stripes = np.zeros((H, 2048, 3), np.uint8)
    for x in range(0, 2048, 32):  # the same corner every 32 columns
        cv2.rectangle(stripes, (x, 60), (x + 12, 180), (255, 255, 255), -1)
        cv2.circle(stripes, (x + 20, 100), 4, (200, 200, 200), -1)
    a, b = _view(stripes, 0.0), _view(stripes, 6.0)
    r = estimate_rotation(a, b, FOCAL, gyro_deg=6.2, params=PURE)
    assert not r.accepted
    assert "repeated_pattern" in r.flags or "few_features" in r.flags
    assert r.delta_deg == 6.2


def test_compass_refuses_steps_over_40_degrees(pano: np.ndarray) -> None:
    r = estimate_rotation(_view(pano, 0.0), _view(pano, 45.0), FOCAL, gyro_deg=45.0, params=PURE)
    assert not r.accepted and "large_step" in r.flags
    assert r.delta_deg == 45.0


def test_a_refused_reading_without_a_gyro_has_no_turn(pano: np.ndarray) -> None:
    """A refused step without a gyro carried its refused visual estimate as the turn
    (delta_deg 44.2, accepted False), and a compass updated without an IMU added it."""
    r = estimate_rotation(_view(pano, 0.0), _view(pano, 44.0), FOCAL, params=PURE)
    assert not r.accepted and "large_step" in r.flags
    assert r.visual_deg == pytest.approx(44.0, abs=0.5)  # still reported, as the visual estimate
    assert math.isnan(r.delta_deg) and r.to_json()["delta_deg"] is None
    compass = VisualCompass(focal_px=FOCAL, params=PURE)
    compass.reset(_view(pano, 0.0), orientation_deg=10.0)
    compass.update(_view(pano, 10.0))  # accepted: added
    assert compass.orientation_deg == pytest.approx(20.0, abs=0.3)
    reading = compass.update(_view(pano, 54.0))  # refused, no IMU: the orientation stays
    assert not reading.accepted and math.isnan(reading.delta_deg)
    assert compass.orientation_deg == pytest.approx(20.0, abs=0.3)


def test_compass_rejects_mismatched_images(pano: np.ndarray) -> None:
    with pytest.raises(InputError):
        estimate_rotation(_view(pano, 0.0), np.zeros((120, 160, 3), np.uint8), FOCAL)
    with pytest.raises(InputError):
        VisualCompass(focal_px=FOCAL).update(_view(pano, 0.0))


@pytest.mark.parametrize("gyro", [math.nan, math.inf, -math.inf])
def test_a_non_finite_gyro_reading_is_refused_by_name(pano: np.ndarray, gyro: float) -> None:
    """A NaN gyro reading gave a NaN turn, accepted and unflagged (an infinite one, the turn),
    and a compass given one NaN inertial yaw dropped that turn and the next."""
    a, b = _view(pano, 0.0), _view(pano, 15.0)
    with pytest.raises(InputError, match="gyro_deg"):
        estimate_rotation(a, b, FOCAL, gyro_deg=gyro, params=PURE)
    compass = VisualCompass(focal_px=FOCAL, params=PURE)
    with pytest.raises(InputError, match="imu_yaw_deg"):
        compass.reset(a, gyro)
    compass.reset(a, 0.0)
    with pytest.raises(InputError, match="imu_yaw_deg"):
        compass.update(b, gyro)
    assert compass.orientation_deg == 0.0 and compass.history == []
    # None is no reading: the visual estimate alone
    assert compass.update(b, None).delta_deg == pytest.approx(15.0, abs=0.3)
