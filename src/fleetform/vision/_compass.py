"""The visual compass (Section 3.2.1, Eq. 2): the turn between two images from matched ORB features.

Each matched keypoint's column becomes a bearing (the camera's small downward tilt taken into
account); the turn is the robust consensus of the bearing differences. The forehead camera sits in
front of the axis the robot turns about, so a turn also moves it sideways and near points shift
more than far ones (parallax: 0.3 degrees per 15 degree step for a wall 3 m away). Features below
the horizon are taken to lie on the floor, which gives their depth from the camera height, and
their shift is corrected for the parallax; the estimate uses those when there are enough of them.

The compass refuses, flagged, where the paper shows it fails (Fig. 22): few features, repeated
patterns (features with near twins in their own image, or two separate consensus shifts), and steps
over 40 degrees; it then falls back on the gyro. Accepted estimates are fused with the gyro by
inverse variance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleetform._fields import is_real
from fleetform.errors import InputError
from fleetform.vision._angle import CAMERA_FORWARD_M
from fleetform.vision._image import check_image

__all__ = ["CompassParams", "CompassReading", "VisualCompass", "estimate_rotation"]


@dataclass(frozen=True, slots=True)
class CompassParams:
    """Tuning of the visual compass.

    Attributes
    ----------
    n_features : ORB keypoints per image.
    ratio : Lowe's ratio test on the two nearest Hamming neighbours.
    min_keypoints, min_matches, min_inliers : below these the compass refuses ("few_features").
    inlier_tol_deg : a match agrees with the consensus when its bearing shift is this close.
    max_step_deg : steps larger than this are refused ("large_step", Fig. 22(c) fails at 40 deg).
    ambiguity : a second consensus shift with at least this share of the first's support, further
        than 1 degree away, means repeated patterns ("repeated_pattern", Fig. 22(b)).
    repeat_hamming : if the median Hamming distance from a feature of the first image to its
        nearest twin in the same image is below this, the scene repeats itself ("repeated_pattern").
    method : "bearing" (robust consensus of per-feature bearing shifts, parallax-corrected) or
        "affine" (cv2.estimateAffinePartial2D with RANSAC, its x shift converted with the focal
        length).
    gyro_sigma_deg : standard deviation of the gyro over one step, for the fusion.
    gyro_tol_deg : an estimate further than this from the gyro is refused ("gyro_disagrees").
    tilt_rad : camera pitch below the horizontal (NAO: 0.0209 rad).
    camera_height_m : optical centre above the floor (for the floor-plane depth of features).
    camera_forward_m : optical centre in front of the turning axis.
    floor_max_m : features whose floor-plane depth is below this are corrected for parallax.
    parallax_sigma : the visual estimate's standard deviation grows by this many degrees per
        degree of floor correction (how far the correction moved the consensus): the nearer the
        scene, the larger the walls' parallax, which cannot be corrected (their depth is not
        known), and the more the fusion trusts the gyro. With too few floor features the
        correction is taken to be ``no_floor_shift_deg``.
    """

    n_features: int = 1000
    ratio: float = 0.75
    min_keypoints: int = 40
    min_matches: int = 20
    min_inliers: int = 12
    inlier_tol_deg: float = 0.5
    max_step_deg: float = 40.0
    ambiguity: float = 0.5
    repeat_hamming: float = 24.0
    method: str = "bearing"
    gyro_sigma_deg: float = 0.5
    gyro_tol_deg: float = 5.0
    tilt_rad: float = 0.0209
    camera_height_m: float = 0.523
    camera_forward_m: float = CAMERA_FORWARD_M
    floor_max_m: float = 25.0
    parallax_sigma: float = 5.0
    no_floor_shift_deg: float = 0.5

    def __post_init__(self) -> None:
        if self.method not in ("bearing", "affine"):
            raise InputError(f"compass method: expected 'bearing' or 'affine', got {self.method!r}")
        if not 0.0 < self.ratio < 1.0:
            raise InputError(f"compass ratio: must be in (0, 1), got {self.ratio}")
        for name in ("parallax_sigma", "no_floor_shift_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputError(f"compass {name}: must be a finite number >= 0, got {value}")


@dataclass(frozen=True, slots=True)
class CompassReading:
    """The turn between two images.

    Attributes
    ----------
    delta_deg : float
        The turn used (fused, or the gyro's on refusal), degrees, positive counter-clockwise
        (to the left); NaN if refused with no gyro reading.
    visual_deg : float or None
        The vision-only estimate (None if none could be made).
    gyro_deg : float or None
    accepted : bool
        The visual estimate was used.
    flags : tuple of str
        Reasons for refusal: few_features, repeated_pattern, large_step, gyro_disagrees.
    keypoints : int  (the smaller count of the two images)
    matches : int    (after the ratio test)
    inliers : int
    matched_fraction : float  (matches / keypoints)
    """

    delta_deg: float
    visual_deg: float | None
    gyro_deg: float | None
    accepted: bool
    flags: tuple[str, ...]
    keypoints: int
    matches: int
    inliers: int
    matched_fraction: float

    def to_json(self) -> dict[str, object]:
        return {
            "delta_deg": None if math.isnan(self.delta_deg) else round(self.delta_deg, 4),
            "visual_deg": None if self.visual_deg is None else round(self.visual_deg, 4),
            "gyro_deg": self.gyro_deg,
            "accepted": self.accepted,
            "flags": list(self.flags),
            "keypoints": self.keypoints,
            "matches": self.matches,
            "inliers": self.inliers,
            "matched_fraction": round(self.matched_fraction, 4),
        }


def _rays(pts: NDArray[np.float64], w: int, h: int, f: float, tilt: float) -> NDArray[np.float64]:
    """Level-frame rays (x right, y down, z forward) of pixel points (N, 2)."""
    x = (pts[:, 0] - (w - 1) / 2.0) / f
    y = (pts[:, 1] - (h - 1) / 2.0) / f
    # The camera looks down by ``tilt``: rotate its rays back up about its x axis.
    c, s = math.cos(tilt), math.sin(tilt)
    y_l = c * y + s
    z_l = -s * y + c
    return np.stack([x, y_l, z_l], axis=1)


def _bearing(rays: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.degrees(np.arctan2(-rays[:, 0], rays[:, 2]))  # positive to the left


def _mode(values: NDArray[np.float64], tol: float) -> tuple[float, int, float, int]:
    """Densest shift (support within tol) and the best support further than 1 degree from it."""
    v = np.sort(values)
    lo = np.searchsorted(v, v - tol, side="left")
    hi = np.searchsorted(v, v + tol, side="right")
    support = hi - lo
    i = int(np.argmax(support))
    centre = float(v[i])
    far = np.abs(v - centre) > max(1.0, 2 * tol)
    second = int(support[far].max()) if far.any() else 0
    second_at = float(v[far][np.argmax(support[far])]) if far.any() else float("nan")
    return centre, int(support[i]), second_at, second


@dataclass
class _Features:
    """ORB keypoints and descriptors of one image; its median twin distance on first use (only
    the first image of a pair needs it: most pictures of a turn are never one)."""

    shape: tuple[int, ...]
    keypoints: tuple[Any, ...]
    descriptors: NDArray[np.uint8] | None
    _twin: tuple[float | None] | None = None

    def twin_median(self) -> float | None:
        """Median Hamming distance from each feature to its nearest twin in the same image."""
        if self._twin is None:
            import cv2

            twin: float | None = None
            if self.descriptors is not None:
                twins = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(
                    self.descriptors, self.descriptors, k=2
                )
                twin_d = [m[1].distance for m in twins if len(m) == 2]
                twin = float(np.median(twin_d)) if twin_d else None
            self._twin = (twin,)
        return self._twin[0]


def _features(image: NDArray[np.uint8], p: CompassParams) -> _Features:
    import cv2

    orb = cv2.ORB_create(  # type: ignore[attr-defined]
        nfeatures=p.n_features, fastThreshold=10
    )
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    kp, desc = orb.detectAndCompute(gray, None)
    return _Features(image.shape, tuple(kp), desc)


def estimate_rotation(
    image_a: NDArray[np.uint8],
    image_b: NDArray[np.uint8],
    focal_px: float,
    *,
    gyro_deg: float | None = None,
    params: CompassParams | None = None,
) -> CompassReading:
    """The turn of the robot from ``image_a`` to ``image_b`` (positive to the left), degrees.

    Parameters
    ----------
    image_a, image_b : (H, W, 3) uint8 BGR, same size, taken with the same head yaw
    focal_px : camera focal length in pixels
    gyro_deg : the gyro's reading of the same turn, degrees, or None for none (a NaN or an
        infinite reading is refused, InputError)
    """
    p = params or CompassParams()
    a = check_image(image_a, "image A")
    b = check_image(image_b, "image B")
    if a.shape != b.shape:
        raise InputError(f"compass: images differ in size ({a.shape} and {b.shape})")
    if not focal_px > 0:
        raise InputError(f"compass: focal_px must be positive, got {focal_px}")
    _check_reading(gyro_deg, "gyro_deg")
    return _estimate(_features(a, p), _features(b, p), focal_px, gyro_deg, p)


def _check_reading(value: float | None, name: str) -> None:
    """A gyro or inertial reading is a finite number of degrees, or None for none: a NaN one
    made every estimate fused with it NaN (accepted, unflagged) and an infinite one the turn."""
    if value is not None and not (is_real(value) and math.isfinite(value)):
        raise InputError(
            f"compass: {name} must be a finite number of degrees (None for no reading), "
            f"got {value!r}"
        )


def _estimate(
    fa: _Features, fb: _Features, focal_px: float, gyro_deg: float | None, p: CompassParams
) -> CompassReading:
    """``estimate_rotation`` on the two images' features (each image's computed once)."""
    import cv2

    if fa.shape != fb.shape:
        raise InputError(f"compass: images differ in size ({fa.shape} and {fb.shape})")
    if not focal_px > 0:
        raise InputError(f"compass: focal_px must be positive, got {focal_px}")
    h, w = fa.shape[:2]
    flags: list[str] = []

    def refuse(
        visual: float | None, kp: int, nm: int, ni: int, reason: list[str]
    ) -> CompassReading:
        # A refused visual estimate is never used: without a gyro there is no turn to give.
        delta = gyro_deg if gyro_deg is not None else math.nan
        frac = nm / kp if kp else 0.0
        return CompassReading(
            float(delta), visual, gyro_deg, False, tuple(reason), kp, nm, ni, frac
        )

    if gyro_deg is not None and abs(gyro_deg) > p.max_step_deg:
        flags.append("large_step")
    kpa, da = fa.keypoints, fa.descriptors
    kpb, db = fb.keypoints, fb.descriptors
    n_kp = min(len(kpa), len(kpb))
    if n_kp < p.min_keypoints or da is None or db is None:
        return refuse(None, n_kp, 0, 0, [*flags, "few_features"])
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    # Repeated patterns (Fig. 22(b)): most features have a near twin in their own image.
    twin = fa.twin_median()
    if twin is not None and twin < p.repeat_hamming:
        flags.append("repeated_pattern")
    pairs = matcher.knnMatch(da, db, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < p.ratio * m[1].distance]
    if len(good) < p.min_matches:
        # No common features (or only ambiguous ones): a blank view or a step too large to overlap.
        return refuse(None, n_kp, len(good), 0, [*flags, "few_features"])
    pa = np.array([kpa[m.queryIdx].pt for m in good], dtype=np.float64)
    pb = np.array([kpb[m.trainIdx].pt for m in good], dtype=np.float64)
    ra = _rays(pa, w, h, focal_px, p.tilt_rad)
    rb = _rays(pb, w, h, focal_px, p.tilt_rad)
    raw = _bearing(ra) - _bearing(rb)  # a left turn moves the scene to the right
    centre, support, _, second = _mode(raw, p.inlier_tol_deg)
    if second >= p.ambiguity * support and "repeated_pattern" not in flags:
        flags.append("repeated_pattern")
    inl = np.abs(raw - centre) <= p.inlier_tol_deg
    n_in = int(inl.sum())
    if n_in < p.min_inliers:
        return refuse(None, n_kp, len(good), n_in, [*flags, "few_features"])
    if p.method == "affine":
        m_aff, mask = cv2.estimateAffinePartial2D(
            pa.astype(np.float32),
            pb.astype(np.float32),
            method=cv2.RANSAC,
            ransacReprojThreshold=2.0,
        )
        if m_aff is None:
            return refuse(None, n_kp, len(good), 0, [*flags, "few_features"])
        n_in = int(mask.sum())
        cx = (w - 1) / 2.0
        u_b = m_aff[0, 0] * cx + m_aff[0, 1] * ((h - 1) / 2.0) + m_aff[0, 2]
        visual = math.degrees(math.atan((u_b - cx) / focal_px))
        sigma = 0.1
    else:
        visual, sigma = _parallax_corrected(ra[inl], raw[inl], centre, p)
    if abs(visual) > p.max_step_deg and "large_step" not in flags:
        flags.append("large_step")
    if gyro_deg is not None and abs(visual - gyro_deg) > p.gyro_tol_deg:
        flags.append("gyro_disagrees")
    if flags:
        return refuse(visual, n_kp, len(good), n_in, flags)
    delta = visual
    if gyro_deg is not None:
        wv = p.gyro_sigma_deg**2 / (p.gyro_sigma_deg**2 + sigma**2)
        delta = wv * visual + (1.0 - wv) * gyro_deg
    return CompassReading(
        float(delta), float(visual), gyro_deg, True, (), n_kp, len(good), n_in, len(good) / n_kp
    )


def _parallax_corrected(
    rays: NDArray[np.float64], raw: NDArray[np.float64], start: float, p: CompassParams
) -> tuple[float, float]:
    """Turn from inlier matches, correcting floor features for the camera's sideways motion."""
    # Features seen steeply enough below the horizon to lie on the floor nearer than
    # ``floor_max_m``; further down-rays may hit the bottom of a wall before the floor.
    floor = rays[:, 1] > p.camera_height_m / p.floor_max_m * rays[:, 2]
    if int(floor.sum()) < p.min_inliers:
        est = float(np.median(raw))
        spread = 1.4826 * float(np.median(np.abs(raw - est))) / math.sqrt(raw.size) + 0.02
        return est, spread + p.parallax_sigma * p.no_floor_shift_deg
    r = rays[floor]
    s = p.camera_height_m / r[:, 1]
    xa, za = r[:, 0] * s, r[:, 2] * s  # floor points in camera A's level frame (x right, z ahead)
    obs = raw[floor]
    c = p.camera_forward_m
    est = start
    for _ in range(3):
        t = math.radians(est)
        # Camera B = camera A turned left by t about an axis c behind it; points move clockwise.
        xs, zs = xa, za + c
        xb = xs * math.cos(t) + zs * math.sin(t)
        zb = -xs * math.sin(t) + zs * math.cos(t) - c
        pred = np.degrees(np.arctan2(-xa, za) - np.arctan2(-xb, zb))
        corrected = obs - (pred - est)
        est = float(np.median(corrected))
    mad = float(np.median(np.abs(corrected - est)))
    # The walls' parallax adds to the turn's size as the floor's does: a large floor correction
    # says the scene is near, and the walls' part of it is left in (bench/compass_accuracy.py
    # --room 3: a half turn off by 3.7 degrees, 1.2 with this; 0.68 and 0.55 in 10 m)
    near = p.parallax_sigma * abs(float(np.median(raw)) - est)
    return est, 1.4826 * mad / math.sqrt(corrected.size) + 0.02 + near


@dataclass
class VisualCompass:
    """The compass of one robot: integrates the turns between consecutive images, Eq. (2).

    ``reset(image, imu_yaw_deg)`` fixes the initial orientation; each ``update`` with the next image
    (same head yaw) adds the turn: theta_c = theta_l + delta_theta. ``imu_yaw_deg`` is the
    inertial unit's yaw in degrees, or None when it gives none (a non-finite one is refused,
    InputError: a robot whose unit answers NaN has its caller pass None).

    Attributes
    ----------
    focal_px : float
    params : CompassParams
    orientation_deg : float  (relative to the initial orientation given to ``reset``)
    history : list of CompassReading
    """

    focal_px: float
    params: CompassParams = field(default_factory=CompassParams)
    orientation_deg: float = 0.0
    history: list[CompassReading] = field(default_factory=list)
    _last: NDArray[np.uint8] | None = None
    _last_imu: float | None = None
    _last_features: _Features | None = None

    def reset(
        self,
        image: NDArray[np.uint8],
        imu_yaw_deg: float | None = None,
        orientation_deg: float = 0.0,
    ) -> None:
        _check_reading(imu_yaw_deg, "imu_yaw_deg")
        self._last = check_image(image)
        self._last_imu = imu_yaw_deg
        self._last_features = None
        self.orientation_deg = orientation_deg
        self.history = []

    def update(self, image: NDArray[np.uint8], imu_yaw_deg: float | None = None) -> CompassReading:
        if self._last is None:
            raise InputError("VisualCompass.update: call reset with a first image")
        _check_reading(imu_yaw_deg, "imu_yaw_deg")
        gyro = None
        if imu_yaw_deg is not None and self._last_imu is not None:
            gyro = (imu_yaw_deg - self._last_imu + 180.0) % 360.0 - 180.0
        image = check_image(image)
        if self._last.shape != image.shape:
            raise InputError(
                f"compass: images differ in size ({self._last.shape} and {image.shape})"
            )
        if not self.focal_px > 0:
            raise InputError(f"compass: focal_px must be positive, got {self.focal_px}")
        # Each picture's features are computed once: this one serves the next update too.
        last = self._last_features or _features(self._last, self.params)
        new = _features(image, self.params)
        reading = _estimate(last, new, self.focal_px, gyro, self.params)
        if not math.isnan(reading.delta_deg):
            self.orientation_deg += reading.delta_deg  # Eq. (2)
        self._last = image
        self._last_features = new
        self._last_imu = imu_yaw_deg
        self.history.append(reading)
        return reading
