"""The mask base (M-base, Section 3.1.2) and its supplementary "side" masks (Section 5.2.2(i)).

File format (``.npz``, no pickles): ``format`` = "fleetform-mbase-1", ``mask_data`` (sum h*w,) uint8
0/1 (masks flattened row-major, one after the other), ``mask_shapes`` (K, 2) int (h, w),
``orientations_deg`` (K,) float (orientation theta of the observed NAO relative to the observer's
line of sight, Section 3.1.2: 0 = facing away from the observer, counter-clockwise),
``head_yaw_deg`` (K,) float (the observed NAO's head yaw), ``side`` (K,) uint8 (1 for the
supplementary side masks), ``axis_frac`` (K,) float (column of the observed NAO's body axis in the
mask, as a fraction of the mask width), ``image_size`` (2,) int (width, height of the images the
masks were cut from), ``hfov_deg`` () float, ``distance_m`` () float (0.6 m); optional
``horizon_row`` () float (the image row at the camera's own height, see ``MBase``).
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError

__all__ = ["MBase", "default_mbase", "load_mbase", "save_mbase"]

FORMAT = "fleetform-mbase-1"


@dataclass(frozen=True, slots=True)
class MBase:
    """Masks of one NAO at d_s = 0.6 m, one per orientation, plus side masks.

    Attributes
    ----------
    masks : tuple of (h, w) uint8 arrays with values 0/1
    orientations_deg : (K,) float, degrees
    head_yaw_deg : (K,) float, degrees
    side : (K,) bool
    axis_frac : (K,) float
    image_size : (width, height) pixels
    hfov_deg : float
    distance_m : float
    horizon_row : float or None
        Row (pixels, edges at integers) of the images where points at the camera's own height
        project (the camera's horizon; below the centre by f tan(tilt) for a camera tilted down):
        every NAO stands on the same floor with its camera at the same height, so the head and
        shoulders of a NAO always span this row. None when unknown (no such rule).
    """

    masks: tuple[NDArray[np.uint8], ...]
    orientations_deg: NDArray[np.float64]
    head_yaw_deg: NDArray[np.float64]
    side: NDArray[np.bool_]
    axis_frac: NDArray[np.float64]
    image_size: tuple[int, int]
    hfov_deg: float
    distance_m: float
    horizon_row: float | None = None

    def __post_init__(self) -> None:
        k = len(self.masks)
        if k == 0:
            raise InputError("M-base: no masks")
        for name in ("orientations_deg", "head_yaw_deg", "side", "axis_frac"):
            arr = getattr(self, name)
            if arr.shape != (k,):
                raise InputError(f"M-base: {name} has shape {arr.shape}, expected ({k},)")
        for i, m in enumerate(self.masks):
            if m.ndim != 2 or min(m.shape) < 2 or m.dtype != np.uint8:
                raise InputError(f"M-base: mask {i} is not a 2-D uint8 array of at least 2 x 2")
            if m.max() > 1 or int(m.sum()) < 4:
                raise InputError(f"M-base: mask {i} must hold 0/1 values with some ones")
        for name in ("orientations_deg", "head_yaw_deg", "axis_frac"):
            if not np.isfinite(getattr(self, name)).all():
                raise InputError(f"M-base: {name} holds non-finite values")
        if not ((self.axis_frac >= 0.0) & (self.axis_frac <= 1.0)).all():
            raise InputError("M-base: axis_frac must lie in [0, 1]")
        w, h = self.image_size
        if w < 32 or h < 32:
            raise InputError(f"M-base: image_size {self.image_size} is too small")
        if not 1.0 < self.hfov_deg < 179.0 or not self.distance_m > 0.0:
            raise InputError("M-base: hfov_deg or distance_m out of range")
        if self.horizon_row is not None and not 0.0 <= self.horizon_row <= h:
            raise InputError(f"M-base: horizon_row {self.horizon_row} lies outside the image")

    @property
    def count(self) -> int:
        return len(self.masks)

    def aspect_range(self) -> tuple[float, float]:
        """Smallest and largest width / height ratio of the masks."""
        a = [m.shape[1] / m.shape[0] for m in self.masks]
        return min(a), max(a)


def save_mbase(mbase: MBase, path: str | Path) -> None:
    """Write ``mbase`` to an ``.npz`` file atomically."""
    from fleetform._io import write_bytes_atomic

    buf = io.BytesIO()
    arrays: dict[str, NDArray[np.generic]] = dict(
        format=np.array(FORMAT),
        mask_data=np.concatenate([m.ravel() for m in mbase.masks]).astype(np.uint8),
        mask_shapes=np.array([m.shape for m in mbase.masks], dtype=np.int64),
        orientations_deg=mbase.orientations_deg.astype(np.float64),
        head_yaw_deg=mbase.head_yaw_deg.astype(np.float64),
        side=mbase.side.astype(np.uint8),
        axis_frac=mbase.axis_frac.astype(np.float64),
        image_size=np.array(mbase.image_size, dtype=np.int64),
        hfov_deg=np.array(mbase.hfov_deg),
        distance_m=np.array(mbase.distance_m),
    )
    if mbase.horizon_row is not None:
        arrays["horizon_row"] = np.array(mbase.horizon_row)
    np.savez_compressed(buf, allow_pickle=False, **arrays)
    write_bytes_atomic(Path(path), buf.getvalue())


def _parse(data: bytes, where: str) -> MBase:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            f = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        # numpy takes any non-archive for a pickle and advises allow_pickle: not ours to repeat.
        why = "not a .npz archive" if "pickle" in str(exc) else str(exc)
        raise InputError(f"{where}: not an M-base file ({why})") from None
    need = (
        "format mask_data mask_shapes orientations_deg head_yaw_deg side axis_frac image_size "
        "hfov_deg distance_m"
    ).split()
    missing = [k for k in need if k not in f]
    if missing:
        raise InputError(f"{where}: not an M-base file (missing {', '.join(missing)})")
    if str(f["format"]) != FORMAT:
        raise InputError(f"{where}: unknown M-base format {str(f['format'])!r}, expected {FORMAT}")
    try:
        shapes = np.asarray(f["mask_shapes"], dtype=np.int64)
        data_flat = np.asarray(f["mask_data"])
        if shapes.ndim != 2 or shapes.shape[1] != 2 or (shapes < 1).any():
            raise InputError(f"{where}: corrupt M-base (mask_shapes has shape {shapes.shape})")
        if data_flat.dtype != np.uint8 or data_flat.ndim != 1:
            raise InputError(f"{where}: corrupt M-base (mask_data is not flat uint8)")
        sizes = shapes[:, 0] * shapes[:, 1]
        if int(sizes.sum()) != data_flat.size:
            raise InputError(
                f"{where}: corrupt M-base ({data_flat.size} mask pixels, shapes say {sizes.sum()})"
            )
        offs = np.concatenate([[0], np.cumsum(sizes)])
        masks = tuple(
            data_flat[offs[i] : offs[i + 1]].reshape(int(shapes[i, 0]), int(shapes[i, 1])).copy()
            for i in range(shapes.shape[0])
        )
        size = np.asarray(f["image_size"], dtype=np.int64).ravel()
        if size.shape != (2,):
            raise InputError(f"{where}: corrupt M-base (image_size has shape {size.shape})")
        return MBase(
            masks=masks,
            orientations_deg=np.asarray(f["orientations_deg"], dtype=np.float64),
            head_yaw_deg=np.asarray(f["head_yaw_deg"], dtype=np.float64),
            side=np.asarray(f["side"]).astype(bool),
            axis_frac=np.asarray(f["axis_frac"], dtype=np.float64),
            image_size=(int(size[0]), int(size[1])),
            hfov_deg=float(f["hfov_deg"]),
            distance_m=float(f["distance_m"]),
            horizon_row=float(f["horizon_row"]) if "horizon_row" in f else None,
        )
    except InputError as exc:
        raise InputError(
            f"{where}: {exc}" if not str(exc).startswith(where) else str(exc)
        ) from None
    except (ValueError, TypeError) as exc:
        raise InputError(f"{where}: corrupt M-base ({exc})") from None


def load_mbase(path: str | Path) -> MBase:
    """Read an M-base file; InputError naming the problem if it is missing or corrupt."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    return _parse(data, str(path))


def default_mbase() -> MBase:
    """The M-base shipped with fleetform (generated in the simulated world, 320 x 240)."""
    ref = resources.files("fleetform.vision").joinpath("data/mbase.npz")
    try:
        data = ref.read_bytes()
    except OSError as exc:
        raise InputError(
            f"shipped M-base missing ({exc}); regenerate with fleetform vision mbase"
        ) from None
    return _parse(data, "shipped M-base")
