"""Parameters of the vision stage, with the paper's defaults (Section 3 and 5.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleetform._fields import is_real
from fleetform.errors import InputError

__all__ = ["VisionParams"]

#: The largest H, S and V of OpenCV's 8-bit HSV (H is degrees halved).
_HSV_TOP = (180, 255, 255)


#: The fields that switch a rule on or off.
_FLAGS = ("two_sided", "explain_away", "central_detections", "horizon_rule", "split_merged")


def _whole(value: Any) -> bool:
    """Whether ``value`` is a whole number, Python's or numpy's; not a boolean, not 2.5 (which
    OpenCV's uint8 arrays and kernels cut to 2)."""
    return not isinstance(value, bool | np.bool_) and isinstance(value, int | np.integer)


@dataclass(frozen=True, slots=True)
class VisionParams:
    """Everything the recogniser needs to know besides the M-base.

    Attributes
    ----------
    hsv_low, hsv_high : (3,) int
        Orange range in OpenCV's HSV scale (H 0-180, S and V 0-255), Section 3.1.1; one range
        (H does not wrap), so hsv_low <= hsv_high in each channel.
    blur_ksize : int
        Side of the Gaussian filter applied to the binary segmentation (odd, pixels at 320 x 240,
        scaled with the image width; 1: no filter).
    morph_ksize : int
        Side of the elliptic structuring element of the closing and the opening (odd, pixels at
        320 x 240; 1: neither).
    min_tuple_fraction : float
        Tiny-blob rule: a tuple (connected component) covering less than this fraction of the image
        is dropped (0.0003 is 23 px at 320 x 240, while the smallest NAO part at 1.45 m, a shoulder
        cap, covers about 150 px). In [0, 1]; 0 keeps every tuple.
    max_tuples : int
        Safety cap of the pruning rule: only the ``max_tuples`` largest tuples of an image form
        tuple groups (the work grows with the cube of the count). 40 never binds on the vision
        benchmark; the rest of the pruning rule (see ``tuple_groups``) changes no decision.
    link_gap : float or None
        Optional lossy pruning (off by default): the tuples of a group must be linked, two
        tuples being linked when the gap between their boxes is at most this many times the
        taller one's height (>= 0). Faster on cluttered frames, but it loses partly hidden NAOs.
    aspect_limits : (float, float) or None
        Optional lossy pruning (off by default): a group's box width / height must lie within
        (low, high), 0 <= low <= high.
    lambda_threshold : float
        Confidence threshold lambda_th (0.6 in the paper).
    two_sided : bool
        Beyond the paper: rank by ``lambda * kappa`` where ``kappa = sqrt(a / (g * g))`` says how
        much of the group's own pixels the placed mask explains, and require that rank to reach
        ``score_threshold``. The paper's lambda alone (``False``) accepts any solid orange blob.
    score_threshold : float
        Threshold of the two-sided rank (0.62: chosen on a tuning run of the vision benchmark with
        a seed other than the one reported; false groups of distractors and lower bodies stayed
        below 0.61, NAOs mostly above 0.75). In [0, 1], the rank's range.
    explain_away : bool
        Beyond the paper: after the NAOs of an image are found, the pixels their placed masks
        explain are taken away and the rest is segmented and searched once more, so that a NAO
        partly hidden behind a nearer one (their tuples merged in the image) can be found.
    explain_threshold : float
        The rank a detection of that second round must reach (stricter than ``score_threshold``:
        what is left over is more often fragments).
    central_detections : bool
        The centre-part rule applied to the detection too: a group's best mask must place the NAO
        (the column of its body axis) in the centre part, or the group is no NAO. A group's box
        can have its centre inside while the mask sits outside: a NAO cut by the image border
        (whose distance and bearing are then wrong), a side mask on a blob at the border.
    horizon_rule : bool
        Beyond the paper: a tuple group is valid only when its box spans the M-base's
        ``horizon_row`` (the row where points at the camera's height project; all NAOs stand on
        one floor with their cameras at one height and the head pitch at 0, so a NAO's head and
        shoulders always span it, its lower body and objects on the floor never). No effect with
        an M-base that does not know its horizon row.
    split_merged : bool
        Beyond the paper: the split stage of the segmentation (``split_merged`` in
        ``fleetform.vision._segment``) adds the pieces of tuples that are two blobs merged (a
        shoulder cap touching an orange object) as tuples of their own, keeping the merged tuple.
    split_solidity : float
        Only tuples less convex than this (area over the area of their convex hull) are split
        (>= 0; the pixel count over the hull through the pixels' centres, so a small convex tuple
        has more than 1).
    split_persistence : float
        Pixels a core of the distance transform must rise above the level where it stands apart
        (>= 0).
    side_width_ratio : float or None
        Side rule r_w = w_f / w_i of Section 5.2.2(i): with a value (the paper's is 0.225) a 2-tuple
        group is a "side" candidate only when narrower than this fraction of the image width. Off
        (None) by default: the width of a NAO grows as it comes closer, and at 0.5-0.6 m NAOs at
        orientations 60-75 and 270-285 degrees show two tuples (the far shoulder hidden) while being
        wider than 0.225 of the image, so the fixed rule loses them.
    centre_fraction : float
        The "centre part" of the image: groups are valid only when the centre of their box lies in
        the middle ``centre_fraction`` of the width (Section 3.1.3, remarks).
    scale_min, scale_max, scale_step : float
        The scale search of Algorithm 1: r_g in [0.01, 1.5] by 0.01.
    """

    hsv_low: tuple[int, int, int] = (2, 170, 50)
    hsv_high: tuple[int, int, int] = (10, 255, 255)
    blur_ksize: int = 3
    morph_ksize: int = 3
    min_tuple_fraction: float = 0.0003
    max_tuples: int = 40
    link_gap: float | None = None
    aspect_limits: tuple[float, float] | None = None
    lambda_threshold: float = 0.6
    two_sided: bool = True
    score_threshold: float = 0.62
    explain_away: bool = True
    explain_threshold: float = 0.7
    central_detections: bool = True
    horizon_rule: bool = True
    split_merged: bool = True
    split_solidity: float = 0.9
    split_persistence: float = 1.5
    side_width_ratio: float | None = None
    centre_fraction: float = 0.5
    scale_min: float = 0.01
    scale_max: float = 1.5
    scale_step: float = 0.01

    def __post_init__(self) -> None:
        # two_sided="no" is truthy, and ran two-sided; numpy's booleans are taken, as bool
        for name in _FLAGS:
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise InputError(f"VisionParams.{name}: must be True or False, got {value!r:.40}")
            object.__setattr__(self, name, bool(value))
        # OpenCV's 8-bit HSV: H 0-180 (degrees halved), S and V 0-255; one range, no wrap of H
        for name in ("hsv_low", "hsv_high"):
            v = getattr(self, name)
            if len(v) != 3 or not all(
                _whole(c) and 0 <= int(c) <= top for c, top in zip(v, _HSV_TOP, strict=False)
            ):
                raise InputError(
                    f"VisionParams.{name}: expected (H, S, V), whole numbers with H in 0..180 and "
                    f"S, V in 0..255 (OpenCV's scale), got {v}"
                )
        if any(int(lo) > int(hi) for lo, hi in zip(self.hsv_low, self.hsv_high, strict=True)):
            raise InputError(
                f"VisionParams: hsv_low {self.hsv_low} must not exceed hsv_high {self.hsv_high} "
                "in any channel (no pixel could be orange)"
            )
        for name in ("blur_ksize", "morph_ksize"):
            if not _whole(getattr(self, name)):
                raise InputError(
                    f"VisionParams.{name}: must be a whole number, got {getattr(self, name)!r}"
                )
        if self.blur_ksize < 1 or self.morph_ksize < 1:
            raise InputError("VisionParams: blur_ksize and morph_ksize must be at least 1")
        # a kernel is centred on its pixel: the segmentation made an even side odd, and the
        # explain-away round's opening took it as it was
        for name in ("blur_ksize", "morph_ksize"):
            if getattr(self, name) % 2 == 0:
                raise InputError(
                    f"VisionParams.{name}: must be odd (1: none), got {getattr(self, name)}"
                )
        # a tuple covers at most the whole image; 0 keeps every tuple (no tiny-blob rule)
        if not (is_real(self.min_tuple_fraction) and 0.0 <= self.min_tuple_fraction <= 1.0):
            raise InputError(
                "VisionParams.min_tuple_fraction: must be in [0, 1] (a fraction of the image), "
                f"got {self.min_tuple_fraction!r}"
            )
        if isinstance(self.max_tuples, bool) or not isinstance(self.max_tuples, int | np.integer):
            raise InputError(
                f"VisionParams.max_tuples: must be a whole number, got {self.max_tuples!r}"
            )
        if self.max_tuples < 2:
            raise InputError(f"VisionParams.max_tuples: must be at least 2, got {self.max_tuples}")
        if self.link_gap is not None and not (is_real(self.link_gap) and self.link_gap >= 0.0):
            raise InputError(
                f"VisionParams.link_gap: must be a number >= 0 or None, got {self.link_gap!r}"
            )
        if self.aspect_limits is not None:
            lims = tuple(self.aspect_limits)
            if not (
                len(lims) == 2
                and all(is_real(x) for x in lims)
                and 0.0 <= lims[0] <= lims[1]
                and lims[1] > 0.0
            ):
                raise InputError(
                    "VisionParams.aspect_limits: expected (low, high) with 0 <= low <= high and "
                    f"high > 0 (box width / height), or None, got {self.aspect_limits!r}"
                )
        if not 0.0 < self.lambda_threshold <= 1.0:
            raise InputError(
                f"VisionParams.lambda_threshold: must be in (0, 1], got {self.lambda_threshold}"
            )
        # the two-sided rank lambda * kappa lies in [0, 1], as lambda does
        for name in ("score_threshold", "explain_threshold"):
            value = getattr(self, name)
            if not (is_real(value) and 0.0 <= value <= 1.0):
                raise InputError(f"VisionParams.{name}: must be in [0, 1], got {value!r}")
        # NaN split every tuple (no solidity is >= NaN) or none (no core rises NaN pixels)
        for name in ("split_solidity", "split_persistence"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and value >= 0.0):
                raise InputError(f"VisionParams.{name}: must be a number >= 0, got {value!r}")
        ratio = self.side_width_ratio
        if ratio is not None and not (is_real(ratio) and 0.0 < ratio <= 1.0):
            raise InputError(
                "VisionParams.side_width_ratio: must be in (0, 1] (a fraction of the image "
                f"width), or None, got {ratio!r}"
            )
        if not 0.0 < self.centre_fraction <= 1.0:
            raise InputError(
                f"VisionParams.centre_fraction: must be in (0, 1], got {self.centre_fraction}"
            )
        if not (0.0 < self.scale_min < self.scale_max and self.scale_step > 0.0):  # (NaN too)
            raise InputError("VisionParams: need 0 < scale_min < scale_max and scale_step > 0")

    def scales(self) -> list[float]:
        """The scale grid of Algorithm 1, [scale_min, scale_max] by scale_step."""
        n = int(round((self.scale_max - self.scale_min) / self.scale_step)) + 1
        return [round(self.scale_min + i * self.scale_step, 10) for i in range(n)]
