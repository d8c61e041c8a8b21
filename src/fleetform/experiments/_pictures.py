"""The M-base and D-base from a NAO's own pictures (Sections 3.1.2 and 5.2.1, beyond the simulator).

``build_mbase`` and ``build_dbase`` take their pictures in the simulated world; a real NAO looks
different (its plastic, the room's light), so it needs bases made from its own camera's pictures,
as the paper made its side masks from real images. A manifest, PICTURES.json, lists them:

    {"hfov_deg": 60.9,
     "pictures": [{"file": "m000.png", "theta_deg": 0},
                  {"file": "m005.png", "theta_deg": 5}, ...,
                  {"file": "side.png", "theta_deg": 270, "head_yaw_deg": 90, "side": true},
                  {"file": "d000_050.png", "theta_deg": 0, "distance_m": 0.5}, ...]}

Each picture is NAO-i's forehead camera (head at yaw 0 and pitch 0, standing) looking at NAO-j
on its optical axis, NAO-j standing at orientation ``theta_deg`` (0 when it faces away from
NAO-i, counter-clockwise) with its head at ``head_yaw_deg``. The M-base's pictures have no
``distance_m``: NAO-j stands at the M-base's 0.6 m, centre to centre. The D-base's give it (in
metres, centre to centre, as many as there are: the simulated calibration takes 20, 0.5-1.45 m).
``side`` marks a supplementary side mask (Section 5.2.2(i)); there may be several (one per light,
as the shipped M-base's two), and each side mask is calibrated with every D-base picture of its
posture. File names are relative to the manifest's folder (to the current folder for a manifest
read from standard input); the pictures a command uses have one size. The front masks'
orientations lie evenly round the circle (every 5 degrees from 0, or any step dividing 360), as
a D-base file must (``load_dbase``).

``mbase_from_pictures`` cuts one mask from each picture at 0.6 m exactly as ``build_mbase``
does in the simulated world (``cut_mask``): the same pictures give the same M-base.
``dbase_from_pictures`` recognises NAO-j in each picture with a distance, as
``collect_dbase_samples`` does, and fits d = a / r_g + b (Eq. 6) per mask of the M-base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from fleetform._fields import Flag, Number, first_error, refuse_unknown_keys
from fleetform.errors import InputError
from fleetform.experiments._calibrate import CAMERA_TILT_RAD, M_BASE_DISTANCE_M, cut_mask
from fleetform.vision._distance import DistanceModel, _grid_problem, fit_distance
from fleetform.vision._mbase import MBase
from fleetform.vision._params import VisionParams

__all__ = ["Pictures", "dbase_from_pictures", "load_pictures", "mbase_from_pictures"]

#: NAO V4-V6's forehead camera, degrees (``fleetform.robot.CameraSpec``'s).
NAO_HFOV_DEG = 60.9


class _Picture(BaseModel):
    model_config = ConfigDict(extra="forbid")

    file: str = Field(min_length=1)
    theta_deg: Number = Field(allow_inf_nan=False, ge=0.0, lt=360.0)
    head_yaw_deg: Number = Field(default=0.0, allow_inf_nan=False, ge=-119.5, le=119.5)
    side: Flag = False
    distance_m: Number | None = Field(default=None, allow_inf_nan=False, gt=0.0, le=10.0)


class _Manifest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    hfov_deg: Number = Field(default=NAO_HFOV_DEG, allow_inf_nan=False, gt=1.0, lt=179.0)
    pictures: list[_Picture] = Field(min_length=1)


@dataclass(frozen=True)
class Pictures:
    """A manifest, checked (``load_pictures``); each command reads the pictures it uses
    (``images``)."""

    source: str
    hfov_deg: float
    entries: tuple[_Picture, ...]
    folder: Path

    def images(self, which: list[int]) -> list[NDArray[np.uint8]]:
        """Pictures ``which``, read (BGR); InputError naming the entry for one that cannot be
        read, or one of another size than the first."""
        from fleetform.vision import read_image

        out: list[NDArray[np.uint8]] = []
        for i in which:
            file = Path(self.entries[i].file)
            try:
                img = read_image(file if file.is_absolute() else self.folder / file)
            except InputError as exc:
                raise InputError(f"{self.source}: pictures[{i}]: {exc}") from None
            if out and img.shape != out[0].shape:
                raise InputError(
                    f"{self.named(i)}: {img.shape[1]} x {img.shape[0]} pixels, where "
                    f"pictures[{which[0]}] has {out[0].shape[1]} x {out[0].shape[0]}: the "
                    "pictures have one size"
                )
            out.append(img)
        return out

    def named(self, i: int) -> str:
        """How a message names picture i: ``PICTURES.json: pictures[3] (m015.png)``."""
        return f"{self.source}: pictures[{i}] ({self.entries[i].file})"


def _focal_px(width: int, hfov_deg: float) -> float:
    return (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


def load_pictures(path: str | Path) -> Pictures:
    """Read and check PICTURES.json (``-``: standard input, its file names relative to the
    current folder); InputError naming the file, the entry and the field for a bad one. The
    pictures are read by the commands that use them."""
    from fleetform._io import input_name, read_json

    path = Path(path)
    stdin = str(path) == "-"
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputError(
            f"{path}: a pictures manifest holds a JSON object "
            '({"hfov_deg": ..., "pictures": [...]}), not ' + type(data).__name__
        )
    refuse_unknown_keys(data, _Manifest.model_fields, str(path), "a pictures manifest")
    shown = input_name(path)
    items = data.get("pictures")
    for i, item in enumerate(items if isinstance(items, list) else []):
        if not isinstance(item, dict):
            raise InputError(
                f"{shown}: pictures[{i}]: a picture is a JSON object such as "
                '{"file": "m000.png", "theta_deg": 0}, got ' + type(item).__name__
            )
        refuse_unknown_keys(item, _Picture.model_fields, f"{shown}: pictures[{i}]", "a picture")
    try:
        manifest = _Manifest.model_validate(data)
    except ValidationError as exc:
        where, msg, _ = first_error(exc)
        raise InputError(f"{shown}: field '{where}': {msg}") from None
    folder = Path.cwd() if stdin else path.parent
    return Pictures(shown, float(manifest.hfov_deg), tuple(manifest.pictures), folder)


def _posture(side: bool, theta_deg: float, head_yaw_deg: float) -> tuple[bool, float, float]:
    """A mask's posture: side or front, NAO-j's orientation and head yaw (to the M-base's
    grid tolerance, a thousandth of a degree)."""
    return bool(side), round(float(theta_deg) % 360.0, 3) % 360.0, round(float(head_yaw_deg), 3)


def _key(entry: _Picture) -> tuple[bool, float, float]:
    return _posture(entry.side, entry.theta_deg, entry.head_yaw_deg)


def mbase_from_pictures(pictures: Pictures, params: VisionParams | None = None) -> MBase:
    """The M-base of the pictures without a ``distance_m`` (NAO-j at 0.6 m): one mask per
    picture, front masks by orientation, then the side masks, as ``build_mbase`` orders them.
    InputError when there is none, two show the same orientation (and side), or a picture shows
    no NAO in the centre part above the cut (naming it)."""
    chosen = [i for i, e in enumerate(pictures.entries) if e.distance_m is None]
    if not chosen:
        raise InputError(
            f"{pictures.source}: no picture for the M-base (an entry without distance_m: NAO-j "
            f"at {M_BASE_DISTANCE_M:g} m)"
        )
    seen: dict[tuple[bool, float, float], int] = {}
    for i in chosen:
        k = _key(pictures.entries[i])
        if k in seen and not k[0]:  # (side masks may repeat: one per light)
            raise InputError(
                f"{pictures.named(i)}: the same orientation ({k[1]:g} deg) as "
                f"pictures[{seen[k]}], both for the M-base"
            )
        seen[k] = i
    chosen.sort(key=lambda i: _key(pictures.entries[i]))
    front = [float(pictures.entries[i].theta_deg) for i in chosen if not pictures.entries[i].side]
    problem = _grid_problem(np.array(front))
    if problem is not None:
        raise InputError(
            f"{pictures.source}: the M-base's front pictures: {problem} (a D-base file needs "
            "them evenly round the circle: every 5 degrees from 0, or any step dividing 360)"
        )
    images = pictures.images(chosen)
    h, w = images[0].shape[:2]
    focal = _focal_px(w, pictures.hfov_deg)
    masks, axes = [], []
    for i, image in zip(chosen, images, strict=True):
        try:
            m, a = cut_mask(image, focal, params)
        except InputError as exc:
            raise InputError(f"{pictures.named(i)}: {exc}") from None
        masks.append(m)
        axes.append(a)
    entries = [pictures.entries[i] for i in chosen]
    return MBase(
        masks=tuple(masks),
        orientations_deg=np.array([float(e.theta_deg) for e in entries]),
        head_yaw_deg=np.array([float(e.head_yaw_deg) for e in entries]),
        side=np.array([bool(e.side) for e in entries], dtype=bool),
        axis_frac=np.array(axes),
        image_size=(w, h),
        hfov_deg=pictures.hfov_deg,
        distance_m=M_BASE_DISTANCE_M,
        horizon_row=h / 2.0 + focal * math.tan(CAMERA_TILT_RAD),
    )


def dbase_from_pictures(
    pictures: Pictures, mbase: MBase, params: VisionParams | None = None
) -> DistanceModel:
    """The D-base of ``mbase`` from the pictures with a ``distance_m``: for each mask, the
    pictures of its posture (side or front, orientation, head yaw) at each distance, NAO-j
    recognised with the whole M-base and r_g the scale of the first detection (a picture where no
    NAO is found is left out, as ``collect_dbase_samples`` leaves out such a distance); then one
    fit per mask. Several side masks of one posture share its pictures, as in the simulated
    calibration.

    InputError when the pictures' camera is not the M-base's (field of view, aspect ratio), a
    picture's posture is none of the M-base's masks', or a mask has fewer than two distances at
    which NAO-j was recognised at different scales (naming it)."""
    from fleetform.vision._recognize import Recognizer

    if abs(pictures.hfov_deg - mbase.hfov_deg) > 1e-6:
        raise InputError(
            f"{pictures.source}: hfov_deg {pictures.hfov_deg:g} is not the M-base's "
            f"{mbase.hfov_deg:g}: calibrate the D-base with the camera that made the M-base"
        )
    at = [i for i, e in enumerate(pictures.entries) if e.distance_m is not None]
    if not at:
        raise InputError(f"{pictures.source}: no picture with a distance_m for the D-base")
    postures: dict[tuple[bool, float, float], list[int]] = {}
    for k in range(mbase.count):
        key = _posture(mbase.side[k], mbase.orientations_deg[k], mbase.head_yaw_deg[k])
        postures.setdefault(key, []).append(k)
    by_posture: dict[tuple[bool, float, float], list[int]] = {key: [] for key in postures}
    for i in at:
        key = _key(pictures.entries[i])
        if key not in postures:
            e = pictures.entries[i]
            raise InputError(
                f"{pictures.named(i)}: orientation {float(e.theta_deg):g} deg, head yaw "
                f"{float(e.head_yaw_deg):g}{' (side)' if e.side else ''} is none of the M-base's "
                "masks' postures"
            )
        by_posture[key].append(i)
    rec = Recognizer(mbase, params)
    found_at: dict[tuple[bool, float, float], tuple[list[float], list[float]]] = {}
    for key, which in by_posture.items():
        which = sorted(which, key=lambda i: float(pictures.entries[i].distance_m or 0.0))
        d_ok, r_ok = [], []
        for i, image in zip(which, pictures.images(which), strict=True):
            try:
                found = rec.recognize(image)
            except InputError as exc:
                raise InputError(f"{pictures.named(i)}: {exc}") from None
            if found:
                d_ok.append(float(pictures.entries[i].distance_m or 0.0))
                r_ok.append(found[0].scale)
        scales = len(set(r_ok))
        if scales < 2:
            side, theta, yaw = key
            raise InputError(
                f"{pictures.source}: the M-base's {'side ' if side else ''}mask at {theta:g} deg "
                f"(head yaw {yaw:g}) has {len(which)} picture(s) with a distance, NAO-j "
                f"recognised in {len(r_ok)} at {scales} scale(s): the fit needs two distances "
                "or more at different scales"
            )
        found_at[key] = (d_ok, r_ok)
    samples = []
    for k in range(mbase.count):
        d_ok, r_ok = found_at[
            _posture(mbase.side[k], mbase.orientations_deg[k], mbase.head_yaw_deg[k])
        ]
        samples.append((np.array(d_ok), np.array(r_ok)))
    return fit_distance(list(mbase.orientations_deg), samples, side=list(mbase.side))
