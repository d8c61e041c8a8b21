"""Vision: recognise neighbour NAOs, their orientation and distance, and the robot's own turns.

The paper's Section 3 on OpenCV: HSV segmentation into orange tuples, tuple groups, the mask base
(M-base) and Algorithm 1 (``Recognizer``, ``method="paper"`` or the default ``"fast"``), the
distance model d = a / r_g + b with its D-base (``DistanceModel``), the angle model (Eq. 3 and the
pixel-offset bearing), the visual compass (``VisualCompass``) and the neighbour search
(``search_neighbors``).

cv2 is imported only inside this package.
"""

from fleetform.vision._angle import (
    CAMERA_FORWARD_M,
    local_angle_deg,
    neighbour_polar,
    pixel_bearing_deg,
)
from fleetform.vision._compass import (
    CompassParams,
    CompassReading,
    VisualCompass,
    estimate_rotation,
)
from fleetform.vision._distance import (
    DistanceModel,
    default_dbase,
    fit_distance,
    load_dbase,
    save_dbase,
)
from fleetform.vision._image import check_image, read_image
from fleetform.vision._mbase import MBase, default_mbase, load_mbase, save_mbase
from fleetform.vision._params import VisionParams
from fleetform.vision._recognize import Detection, Recognizer, recognize
from fleetform.vision._search import (
    FrameSink,
    SearchParams,
    SearchResult,
    Sighting,
    look,
    merge_sightings,
    search_neighbors,
)
from fleetform.vision._segment import Segmentation, TupleGroup, segment, tuple_groups

__all__ = [
    "CAMERA_FORWARD_M",
    "CompassParams",
    "CompassReading",
    "Detection",
    "DistanceModel",
    "FrameSink",
    "MBase",
    "Recognizer",
    "SearchParams",
    "SearchResult",
    "Segmentation",
    "Sighting",
    "TupleGroup",
    "VisionParams",
    "VisualCompass",
    "check_image",
    "default_dbase",
    "default_mbase",
    "estimate_rotation",
    "fit_distance",
    "load_dbase",
    "load_mbase",
    "local_angle_deg",
    "look",
    "merge_sightings",
    "neighbour_polar",
    "pixel_bearing_deg",
    "read_image",
    "recognize",
    "save_dbase",
    "save_mbase",
    "search_neighbors",
    "segment",
    "tuple_groups",
]
