"""Generating the M-base and calibrating the D-base in the simulated world (Sections 3.1.2, 5.2.1).

These are runs that need the simulated world, so they live in experiments/, not in vision/ (no
stage imports the simulator). They touch ``fleetform.sim`` only inside the functions (importing
``fleetform.experiments`` does not load PyBullet), and only through ``World``'s documented calls:
``add_robot``, ``set_pose``, a robot's ``set_head_yaw`` and ``capture``. The results are vision's
``MBase`` and ``DistanceModel``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError
from fleetform.vision._distance import DistanceModel, fit_distance
from fleetform.vision._mbase import MBase
from fleetform.vision._params import VisionParams
from fleetform.vision._recognize import Recognizer
from fleetform.vision._segment import in_centre_part, segment

__all__ = [
    "M_BASE_DISTANCE_M",
    "build_dbase",
    "build_mbase",
    "collect_dbase_samples",
    "cut_mask",
    "dbase_distances",
]

M_BASE_DISTANCE_M = 0.6
#: Tuples whose centre lies below this height (the chest plate, 0.35-0.44 m) are not part of a mask:
#: the mask is the head and the shoulders (Section 3.1.1); the shoulder caps span 0.42-0.48 m.
MASK_CUT_HEIGHT_M = 0.42
CAMERA_HEIGHT_M = 0.4595 + 0.06364
CAMERA_FORWARD_M = 0.05871
CAMERA_TILT_RAD = 0.0209

Progress = Callable[[int, int], None]


def dbase_distances() -> NDArray[np.float64]:
    """The 20 calibration distances 0.5, 0.55, ..., 1.45 m."""
    return np.round(0.5 + 0.05 * np.arange(20, dtype=np.float64), 4)


def _cut_row(height: int, focal_px: float, depth_m: float) -> float:
    """Image row (edge coordinates) of the cut height at ``depth_m`` in front of the camera."""
    below = math.atan2(CAMERA_HEIGHT_M - MASK_CUT_HEIGHT_M, depth_m) - CAMERA_TILT_RAD
    return height / 2.0 + focal_px * math.tan(below)


def cut_mask(
    image: NDArray[np.uint8],
    focal_px: float,
    params: VisionParams | None = None,
    *,
    depth_m: float = M_BASE_DISTANCE_M - CAMERA_FORWARD_M,
) -> tuple[NDArray[np.uint8], float]:
    """The mask of the NAO standing on the optical axis: its head and shoulder tuples in the centre
    part of the image, cut to their bounding box. Returns the 0/1 mask and the column of the NAO's
    body axis (the image centre) as a fraction of the mask width.
    """
    # The mask is the NAO's tuples as segmented (the split stage would only add pieces of them).
    p = replace(params or VisionParams(), split_merged=False)
    seg = segment(image, p)
    h, w = image.shape[:2]
    row = _cut_row(h, focal_px, depth_m)
    keep = []
    for i in range(seg.count):
        x, y, bw, bh, _ = (int(v) for v in seg.stats[i])
        if in_centre_part((x, y, bw, bh), w, p.centre_fraction) and y + bh / 2.0 < row:
            keep.append(i)
    if not keep:
        raise InputError("M-base: no orange tuple of the NAO in the centre part of the image")
    s = seg.stats[keep]
    x0, y0 = int(s[:, 0].min()), int(s[:, 1].min())
    x1, y1 = int((s[:, 0] + s[:, 2]).max()), int((s[:, 1] + s[:, 3]).max())
    lab = seg.labels[y0:y1, x0:x1]
    mask = np.isin(lab, [lab_id for i in keep for lab_id in seg.labels_of(i)]).astype(np.uint8)
    axis = (w / 2.0 - x0) / (x1 - x0)
    return mask, float(min(max(axis, 0.0), 1.0))


def build_mbase(
    *,
    resolution: str = "320x240",
    step_deg: float = 5.0,
    side_lights: Sequence[float] = (1.0, 0.6),
    params: VisionParams | None = None,
    progress: Progress | None = None,
) -> MBase:
    """Generate the M-base as Section 3.1.2 does in V-rep, in the simulated world.

    NAO-i at (0, 0) facing +y (theta 0), NAO-j at (0, 0.6 m) turning in ``step_deg`` steps with head
    yaw 0, both in StandZero; one mask per step from the centre part of NAO-i's image (72 masks).
    Then the supplementary side masks (Section 5.2.2(i)): NAO-j at orientation 270 with head yaw 90,
    one per light level in ``side_lights``.
    """
    from fleetform.sim import World, WorldConfig

    n = int(round(360.0 / step_deg))
    total = n + len(side_lights)
    masks: list[NDArray[np.uint8]] = []
    thetas: list[float] = []
    yaws: list[float] = []
    side: list[bool] = []
    axes: list[float] = []
    hfov = 60.9
    size = (0, 0)
    focal = 0.0
    cfg = WorldConfig(light=1.0, noise=0.0, blur=0.0, resolution=resolution, walk_errors=False)
    with World(cfg, rng=0) as world:
        obs = world.add_robot(0.0, 0.0, 0.0, 0.0)
        world.add_robot(0.0, M_BASE_DISTANCE_M, 0.0, 0.0)
        cam = obs.camera
        hfov, size, focal = cam.hfov_deg, (cam.width, cam.height), cam.focal_px
        for i in range(n):
            theta = i * step_deg
            world.set_pose(1, 0.0, M_BASE_DISTANCE_M, theta)
            m, a = cut_mask(obs.capture(), cam.focal_px, params)
            masks.append(m)
            thetas.append(theta)
            yaws.append(0.0)
            side.append(False)
            axes.append(a)
            if progress:
                progress(i + 1, total)
    for j, light in enumerate(side_lights):
        cfg = WorldConfig(
            light=light, noise=0.0, blur=0.0, resolution=resolution, walk_errors=False
        )
        with World(cfg, rng=0) as world:
            obs = world.add_robot(0.0, 0.0, 0.0, 0.0)
            world.add_robot(0.0, M_BASE_DISTANCE_M, 270.0, 90.0)
            m, a = cut_mask(obs.capture(), obs.camera.focal_px, params)
            masks.append(m)
            thetas.append(270.0)
            yaws.append(90.0)
            side.append(True)
            axes.append(a)
        if progress:
            progress(n + j + 1, total)
    return MBase(
        masks=tuple(masks),
        orientations_deg=np.array(thetas),
        head_yaw_deg=np.array(yaws),
        side=np.array(side, dtype=bool),
        axis_frac=np.array(axes),
        image_size=size,
        hfov_deg=hfov,
        distance_m=M_BASE_DISTANCE_M,
        # Points at the camera's height lie on its horizon, f tan(tilt) below the centre.
        horizon_row=size[1] / 2.0 + focal * math.tan(CAMERA_TILT_RAD),
    )


def collect_dbase_samples(
    mbase: MBase,
    *,
    distances: Sequence[float] | None = None,
    params: VisionParams | None = None,
    progress: Progress | None = None,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Sample pairs (d, r_g) for every mask as Section 5.2.1 does: NAO-j fixed at (0, 1.0 m) in the
    mask's posture, NAO-i on the y axis facing it at the 20 distances 0.5-1.45 m; NAO-i recognises
    NAO-j (the whole M-base, as at run time) and r_g is the scale of the detection. Distances at
    which NAO-j is not recognised are left out of the set.
    """
    from fleetform.sim import World, WorldConfig

    ds = np.asarray(distances if distances is not None else dbase_distances(), dtype=np.float64)
    rec = Recognizer(mbase, params)
    out: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    res = f"{mbase.image_size[0]}x{mbase.image_size[1]}"
    cfg = WorldConfig(light=1.0, noise=0.0, blur=0.0, resolution=res, walk_errors=False)
    target_y = 1.0
    with World(cfg, rng=0) as world:
        world.add_robot(0.0, target_y - float(ds[0]), 0.0, 0.0)
        world.add_robot(0.0, target_y, 0.0, 0.0)
        obs = world.robots[0]
        tgt = world.robots[1]
        for k in range(mbase.count):
            tgt.set_head_yaw(float(mbase.head_yaw_deg[k]))
            world.set_pose(1, 0.0, target_y, float(mbase.orientations_deg[k]))
            d_ok, r_ok = [], []
            for d in ds:
                world.set_pose(0, 0.0, target_y - float(d), 0.0)
                img, _ = rec.prepare(obs.capture())
                dets = rec.recognize_segmented(segment(img, rec.params))
                if dets:
                    d_ok.append(float(d))
                    r_ok.append(dets[0].scale)
            out.append((np.array(d_ok), np.array(r_ok)))
            if progress:
                progress(k + 1, mbase.count)
        tgt.set_head_yaw(0.0)
    return out


def build_dbase(
    mbase: MBase,
    *,
    distances: Sequence[float] | None = None,
    params: VisionParams | None = None,
    progress: Progress | None = None,
) -> DistanceModel:
    """Calibrate the D-base: one fit of d = a / r_g + b (Eq. 6) per mask of ``mbase``."""
    samples = collect_dbase_samples(mbase, distances=distances, params=params, progress=progress)
    return fit_distance(list(mbase.orientations_deg), samples, side=list(mbase.side))
