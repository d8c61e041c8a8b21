"""Neighbour search (Section 5.2.2(iii), steps 1-2): scan, turn 180 degrees with the compass, scan.

Uses only the ``fleetform.robot.Robot`` protocol, so the same code runs on simulated and real NAOs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fleetform._fields import is_real
from fleetform.errors import InputError
from fleetform.robot import compass_yaw
from fleetform.types import Observation
from fleetform.vision._angle import BearingMode, neighbour_polar, pixel_bearing_deg
from fleetform.vision._compass import CompassParams, CompassReading, VisualCompass
from fleetform.vision._distance import DistanceModel, default_dbase
from fleetform.vision._recognize import Detection, Method, Recognizer

if TYPE_CHECKING:
    from fleetform.robot import Robot

__all__ = [
    "FrameSink",
    "SearchParams",
    "SearchResult",
    "Sighting",
    "look",
    "merge_sightings",
    "search_neighbors",
]

#: Called with every picture of a search: (image, detections, sightings made of them, head yaw
#: degrees, the observer's orientation degrees), e.g. to save the frames with the detections drawn.
FrameSink = Callable[[NDArray[np.uint8], list[Detection], "list[Sighting]", float, float], None]


@dataclass(frozen=True, slots=True)
class SearchParams:
    """How a robot searches for its neighbours.

    Attributes
    ----------
    yaw_limit_deg : head yaw range scanned, [-limit, limit] (NAO: 119.5).
    yaw_step_deg : largest step between head yaws; smaller than the centre part's width (about 33
        degrees at 320 x 240) so that every bearing falls in some frame's centre part.
    turn_deg : the turn between the two scans (180).
    turn_step_deg : rotation control step, min(15, remaining) as in Section 5.2.2(iii).
    turn_tol_deg : the turn stops when the compass is this close to ``turn_deg``.
    max_turn_steps : give up turning after this many steps.
    merge_radius_m : sightings whose fixed-frame positions lie closer than this are one neighbour
        (0.3 m: two NAOs cannot stand closer than that, centre to centre).
    bearing_mode : "pixel" (head yaw plus the pixel offset) or "paper" (Eq. 3, head yaw alone).
    method : recogniser method.
    """

    yaw_limit_deg: float = 119.5
    yaw_step_deg: float = 24.0
    turn_deg: float = 180.0
    turn_step_deg: float = 15.0
    turn_tol_deg: float = 0.5
    max_turn_steps: int = 30
    merge_radius_m: float = 0.3
    bearing_mode: BearingMode = "pixel"
    method: Method = "fast"

    def __post_init__(self) -> None:
        for name in ("yaw_step_deg", "turn_step_deg", "turn_tol_deg", "merge_radius_m"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and value > 0.0):
                raise InputError(f"SearchParams: {name} must be positive, got {value!r}")
        for name in ("yaw_limit_deg", "turn_deg"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value)):
                raise InputError(f"SearchParams: {name} must be a finite number, got {value!r}")
        if not 0.0 <= self.yaw_limit_deg <= 180.0:
            raise InputError(
                f"SearchParams: yaw_limit_deg must be within 0-180, got {self.yaw_limit_deg!r}"
            )
        # a step of 180 degrees or more wraps: a gyro reading of +170 and one of -190 are the same
        # heading, so the turn (and the inertial-unit check) could no longer tell the way it went
        if self.turn_step_deg >= 180.0:
            raise InputError(
                f"SearchParams: turn_step_deg must be below 180, got {self.turn_step_deg!r}"
            )
        if isinstance(self.max_turn_steps, bool) or not isinstance(
            self.max_turn_steps, int | np.integer
        ):
            raise InputError(
                f"SearchParams: max_turn_steps must be a whole number, got {self.max_turn_steps!r}"
            )
        if self.max_turn_steps < 1:
            raise InputError("SearchParams: max_turn_steps must be at least 1")
        if self.bearing_mode not in ("pixel", "paper"):
            raise InputError(
                f"SearchParams: bearing_mode must be 'pixel' or 'paper', got {self.bearing_mode!r}"
            )
        if self.method not in ("fast", "paper"):
            raise InputError(f"SearchParams: method must be 'fast' or 'paper', got {self.method!r}")

    def yaws(self) -> list[float]:
        """The head yaws of one scan (``__post_init__`` has checked the step and the limit)."""
        n = max(2, math.ceil(2 * self.yaw_limit_deg / self.yaw_step_deg) + 1)
        return [float(v) for v in np.linspace(-self.yaw_limit_deg, self.yaw_limit_deg, n)]


@dataclass(frozen=True, slots=True)
class Sighting:
    """One detection in one frame of the search.

    Attributes
    ----------
    distance_m, bearing_deg : from the observer's centre, bearing in its robot frame (left positive)
    orientation_deg : the observer's orientation (compass) when the frame was taken
    head_yaw_deg : the head yaw of the frame
    offset_deg : bearing of the detection from the optical axis (smaller = more central)
    confidence : the recogniser's lambda
    neighbour_orientation_deg : the seen NAO's orientation relative to the line of sight
    """

    distance_m: float
    bearing_deg: float
    orientation_deg: float
    head_yaw_deg: float
    offset_deg: float
    confidence: float
    neighbour_orientation_deg: float

    def p_fixed(self) -> tuple[float, float]:
        """Position relative to the observer in its fixed frame, metres (Eqs. 3, 7, 8)."""
        ang = math.radians(self.orientation_deg + self.bearing_deg)
        return -self.distance_m * math.sin(ang), self.distance_m * math.cos(ang)

    def observation(self) -> Observation:
        return Observation(
            distance_m=self.distance_m,
            head_yaw_deg=self.bearing_deg,
            orientation_deg=self.orientation_deg,
        )


@dataclass(frozen=True, slots=True)
class SearchResult:
    """What one robot's search found.

    Attributes
    ----------
    observations : one per neighbour, for the localization stage
    sightings : every detection of every frame
    groups : for each observation, the indices of the sightings merged into it
    orientation_deg : the compass orientation after the turn (about 180)
    turn : the compass readings of the turn
    frames : number of images recognised
    commanded_deg : the turn steps the robot was told (``rotate``), one per reading of ``turn``
    unmeasured : detections left out because the D-base gave them no distance (0 m or less at
        their scale: a D-base of one's own, b < 0, read beyond its calibration)
    """

    observations: tuple[Observation, ...]
    sightings: tuple[Sighting, ...]
    groups: tuple[tuple[int, ...], ...]
    orientation_deg: float
    turn: tuple[CompassReading, ...] = field(default_factory=tuple)
    frames: int = 0
    commanded_deg: tuple[float, ...] = field(default_factory=tuple)
    unmeasured: int = 0


def merge_sightings(
    sightings: list[Sighting], radius_m: float
) -> tuple[list[Observation], list[tuple[int, ...]]]:
    """Merge sightings of the same neighbour: the most central sighting of each cluster of
    fixed-frame positions closer than ``radius_m`` stands for it."""
    order = sorted(range(len(sightings)), key=lambda i: (abs(sightings[i].offset_deg), i))
    reps: list[int] = []
    members: list[list[int]] = []
    for i in order:
        px, py = sightings[i].p_fixed()
        for k, r in enumerate(reps):
            qx, qy = sightings[r].p_fixed()
            if math.hypot(px - qx, py - qy) < radius_m:
                members[k].append(i)
                break
        else:
            reps.append(i)
            members.append([i])
    return [sightings[r].observation() for r in reps], [tuple(sorted(m)) for m in members]


def _scan(
    robot: Robot,
    recognizer: Recognizer,
    dbase: DistanceModel,
    orientation_deg: float,
    p: SearchParams,
    out: list[Sighting],
    sink: FrameSink | None = None,
    yaws: list[float] | None = None,
) -> tuple[int, int]:
    """Recognise NAOs at each head yaw, appending a sighting of each to ``out``: the pictures
    taken, and the detections left out for want of a distance."""
    cam = robot.camera
    # The bases were made with the M-base's camera (``MBase.hfov_deg``; the shipped ones with NAO
    # V4's, ``CameraSpec()``'s): a camera of another field of view (a real NAO's own, say) sees a
    # NAO larger or smaller by the ratio of the focal lengths, and its scale is taken back to the
    # bases' camera for the D-base (1 for the bases' own camera, exactly). Pictures are brought
    # to the M-base's resolution first, so the ratio is that of the tangents of half the fields.
    bases_hfov = recognizer.mbase.hfov_deg
    to_bases = (
        1.0  # (exactly: the simulated world's figures stay as they were)
        if cam.hfov_deg == bases_hfov
        else math.tan(math.radians(cam.hfov_deg) / 2.0) / math.tan(math.radians(bases_hfov) / 2.0)
    )
    frames = unmeasured = 0
    for yaw in p.yaws() if yaws is None else yaws:
        robot.set_head_yaw(yaw)
        img = robot.capture()
        frames += 1
        first = len(out)
        detections = recognizer.recognize(img, p.method)
        measured = []
        for det in detections:
            d_model = dbase.distance(det.orientation_deg, det.scale * to_bases, det.side)
            if not d_model > 0.0:
                # a D-base of one's own (b < 0) read at a scale beyond its calibration: no
                # distance, so no measurement (neighbour_polar refuses it; the shipped D-base's
                # b > 0 never gets here); counted, for the mission's notes
                unmeasured += 1
                continue
            measured.append(det)
            u = det.centre[0]
            dist, bearing = neighbour_polar(
                d_model, u, robot.head_yaw, img.shape[1], cam.focal_px, mode=p.bearing_mode
            )
            out.append(
                Sighting(
                    distance_m=dist,
                    bearing_deg=bearing,
                    orientation_deg=orientation_deg,
                    head_yaw_deg=robot.head_yaw,
                    offset_deg=pixel_bearing_deg(u, img.shape[1], cam.focal_px),
                    confidence=det.confidence,
                    neighbour_orientation_deg=det.orientation_deg,
                )
            )
        if sink is not None:
            sink(img, measured, out[first:], robot.head_yaw, orientation_deg)
    return frames, unmeasured


def look(
    robot: Robot,
    yaws: list[float],
    orientation_deg: float,
    *,
    recognizer: Recognizer | None = None,
    dbase: DistanceModel | None = None,
    params: SearchParams | None = None,
    frame_sink: FrameSink | None = None,
) -> list[Sighting]:
    """Every NAO the robot recognises with its head at each of ``yaws`` (degrees, left positive),
    the robot facing ``orientation_deg`` (its compass estimate); the head stays at the last yaw."""
    _check_orientation(orientation_deg, "look")
    p = params or SearchParams()
    rec = recognizer or Recognizer()
    db = dbase or rec.dbase or default_dbase()
    out: list[Sighting] = []
    _scan(robot, rec, db, orientation_deg, p, out, frame_sink, yaws=list(yaws))
    return out


def _check_orientation(orientation_deg: float, who: str) -> None:
    """Before the robot moves: a NaN orientation never reached the turn's goal (the robot spun
    its 30 steps, 450 degrees, and every observation's orientation was NaN)."""
    if not (is_real(orientation_deg) and math.isfinite(orientation_deg)):
        raise InputError(
            f"{who}: orientation_deg must be a finite number of degrees, got {orientation_deg!r}"
        )


def search_neighbors(
    robot: Robot,
    *,
    recognizer: Recognizer | None = None,
    dbase: DistanceModel | None = None,
    params: SearchParams | None = None,
    compass_params: CompassParams | None = None,
    orientation_deg: float = 0.0,
    frame_sink: FrameSink | None = None,
) -> SearchResult:
    """Search a robot's neighbours: scan the head over [-119.5, 119.5] degrees at orientation 0,
    turn 180 degrees under the visual compass (steps of min(15, remaining) degrees), scan again.

    The robot's orientation when called is ``orientation_deg`` (0, its fixed frame's north, at the
    start of a mission, Section 4.1.1; a search made again starts wherever the robot then faces).
    ``frame_sink`` is called with every picture and what was recognised in it.

    Returns
    -------
    SearchResult whose ``observations`` hold one ``Observation`` per neighbour (distance from the
    robot centre in metres, bearing in the robot frame as ``head_yaw_deg``, compass orientation).

    Examples
    --------
    Any ``fleetform.robot.Robot`` searches; here the first NAO of a simulated room:

    >>> from fleetform.sim import World, random_scene
    >>> from fleetform.vision import search_neighbors
    >>> with World.from_scene(random_scene(3, seed=1)) as world:
    ...     found = search_neighbors(world.robots[0])
    >>> len(found.observations), found.frames  # both neighbours, in 22 pictures
    (2, 22)
    """
    _check_orientation(orientation_deg, "search_neighbors")
    p = params or SearchParams()
    rec = recognizer or Recognizer()
    db = dbase or rec.dbase or default_dbase()
    sightings: list[Sighting] = []
    frames, unmeasured = _scan(robot, rec, db, orientation_deg, p, sightings, frame_sink)
    robot.set_head_yaw(0.0)
    compass = VisualCompass(
        focal_px=robot.camera.focal_px, params=compass_params or CompassParams()
    )
    compass.reset(robot.capture(), compass_yaw(robot), orientation_deg)
    commanded: list[float] = []
    for _ in range(p.max_turn_steps):
        remaining = orientation_deg + p.turn_deg - compass.orientation_deg
        if abs(remaining) <= p.turn_tol_deg:
            break
        step = max(-p.turn_step_deg, min(p.turn_step_deg, remaining))
        robot.rotate(step)
        commanded.append(float(step))
        compass.update(robot.capture(), compass_yaw(robot))
    more_frames, more_unmeasured = _scan(
        robot, rec, db, compass.orientation_deg, p, sightings, frame_sink
    )
    robot.set_head_yaw(0.0)
    obs, groups = merge_sightings(sightings, p.merge_radius_m)
    return SearchResult(
        observations=tuple(obs),
        sightings=tuple(sightings),
        groups=tuple(groups),
        orientation_deg=compass.orientation_deg,
        turn=tuple(compass.history),
        frames=frames + more_frames,
        commanded_deg=tuple(commanded),
        unmeasured=unmeasured + more_unmeasured,
    )
