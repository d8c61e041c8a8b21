"""One robot interface for the simulated NAO and the real NAO alike.

Mission code drives a :class:`Robot` and never knows whether it is a ``fleetform.sim.SimRobot`` or a
NAO over NAOqi. Nothing here is simulator-specific, and a robot never reveals its true pose: ground
truth lives in the world that holds simulated robots (``fleetform.sim.World.true_pose``).

Frames and units (see :mod:`fleetform.types`): angles in degrees at this interface (names say so),
positive rotation and positive head yaw are counter-clockwise, to the robot's left; distances in
metres; images are ``(H, W, 3)`` uint8 arrays in BGR order, what OpenCV expects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError

__all__ = [
    "BODY_RADIUS_M",
    "CAMERA_NEAR_M",
    "CAMERA_RANGE_M",
    "HEAD_YAW_LIMIT_DEG",
    "RESOLUTIONS",
    "CameraSpec",
    "Robot",
    "WalkResult",
    "camera_spec",
    "check_head_yaw",
    "compass_yaw",
]

#: Radius of the disc a standing NAO occupies on the floor, metres (feet 0.16 x 0.19 m, arms held
#: in): two NAOs touch when their centres are closer than twice this. The simulated NAO's body
#: (``fleetform.sim.ROBOT_RADIUS_M``) is this disc; the mission takes it as its robots' body.
BODY_RADIUS_M = 0.15

#: How far a NAO's forehead camera recognises another NAO and measures its distance, metres: the
#: paper's recognisable range is [0.5, 1.45] m (Section 3.1.2), the distances the D-base is
#: calibrated at (``fleetform vision dbase``). A mission whose robots find each other by camera
#: cannot keep a profile that claims a longer sensing range (its reports would break the bounds).
CAMERA_RANGE_M = 1.45

#: How near a NAO's forehead camera still recognises another NAO, metres: closer, its head and
#: shoulders leave the picture (the simulated camera misses one at 0.36 m and sees it at 0.40 m,
#: facing either way). Two NAOs that touch stand 0.30 m apart, out of each other's sight.
CAMERA_NEAR_M = 0.4

#: NAO's HeadYaw range is [-119.5, 119.5] degrees (Aldebaran documentation; Section 5.2.2).
HEAD_YAW_LIMIT_DEG = 119.5

#: Resolutions of NAO's cameras that fleetform supports: kQVGA and kVGA.
RESOLUTIONS: dict[str, tuple[int, int]] = {"320x240": (320, 240), "640x480": (640, 480)}


#: The longest a NAO's picture may wait after a motion, seconds (``--settle``): its camera
#: streams at 5-30 fps, so 0.3 s is plenty; more is a typo (inf ended the first picture in
#: time.sleep's OverflowError).
MAX_SETTLE_S = 10.0


@dataclass(frozen=True, slots=True)
class CameraSpec:
    """A pinhole camera: NAO V4's forehead (top) camera by default.

    Attributes
    ----------
    width, height : int
        Image size in pixels (320 x 240 is NAO's kQVGA, 640 x 480 its kVGA).
    hfov_deg, vfov_deg : float
        Horizontal and vertical fields of view, degrees (NAO V4: 60.9 and 47.6).
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = 60.9
    vfov_deg: float = 47.6

    @property
    def focal_px(self) -> float:
        """Focal length in pixels from the horizontal field of view (about 272 px at 320 x 240)."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def center_px(self) -> tuple[float, float]:
        """Principal point ``(cx, cy)`` in pixels: the image centre (pixel edges at integers)."""
        return self.width / 2.0, self.height / 2.0

    def column_of_bearing(self, bearing_deg: float) -> float:
        """Image column (fractional pixels) where a ray ``bearing_deg`` left of the axis lands."""
        return self.width / 2.0 - self.focal_px * math.tan(math.radians(bearing_deg))

    def bearing_of_column(self, column: float) -> float:
        """Bearing in degrees, positive to the left of the optical axis, of an image column."""
        return math.degrees(math.atan((self.width / 2.0 - column) / self.focal_px))


def camera_spec(resolution: str = "320x240") -> CameraSpec:
    """NAO's forehead camera at ``resolution`` ("320x240" or "640x480").

    Raises
    ------
    fleetform.errors.InputError
        Unknown resolution (the message names it).
    """
    if resolution not in RESOLUTIONS:
        known = ", ".join(RESOLUTIONS)
        raise InputError(f"unknown camera resolution {resolution!r}; use one of {known}")
    width, height = RESOLUTIONS[resolution]
    return CameraSpec(width=width, height=height)


def check_head_yaw(deg: float, *, strict: bool) -> float:
    """``deg`` as a HeadYaw in degrees: a finite number, clamped to +-119.5 (or, ``strict``,
    refused outside it).

    Raises
    ------
    fleetform.errors.InputError
        Not a finite number, or outside the range with ``strict``.
    """
    try:
        yaw = float(deg)
    except (TypeError, ValueError):
        raise InputError(f"head yaw {deg!r} is not a number of degrees") from None
    if not math.isfinite(yaw):
        raise InputError(f"head yaw {deg!r} is not a finite number of degrees")
    if abs(yaw) > HEAD_YAW_LIMIT_DEG:
        if strict:
            raise InputError(
                f"head yaw {yaw:g} deg is outside NAO's range "
                f"[-{HEAD_YAW_LIMIT_DEG}, {HEAD_YAW_LIMIT_DEG}]"
            )
        yaw = math.copysign(HEAD_YAW_LIMIT_DEG, yaw)
    return yaw


@dataclass(frozen=True, slots=True)
class WalkResult:
    """What a ``walk`` did, as the robot itself knows it.

    Attributes
    ----------
    commanded_m : float
        Distance asked for, metres (negative walks backwards).
    walked_m : float
        Distance the robot believes it walked before it stopped, metres (equals ``commanded_m``
        unless blocked; the real path may still differ by the walking errors).
    blocked : bool
        True if the walk stopped early at contact with another robot, an obstacle or a wall.
    """

    commanded_m: float
    walked_m: float
    blocked: bool


@runtime_checkable
class Robot(Protocol):
    """What mission code may ask of one NAO, simulated or real.

    Images are ``(H, W, 3)`` uint8 BGR; angles in degrees, counter-clockwise (to the left) positive;
    distances in metres. A robot does not know its true pose; it knows its head yaw, its inertial
    yaw reading and what it sees.

    The robots of a mission find each other with the NAO recognizer (``fleetform.vision``): NAO's
    orange head and shoulders, the shipped M-base and D-base, NAO's 60.9 deg forehead camera. A
    robot of another kind takes part only if it looks like a NAO to that camera (or is recognised
    by bases of its own, ``RobotFleet(..., recognizer=...)``), or through a ``Fleet`` of its own
    (``fleetform.mission``); NAO's limits hold: recognised from ``CAMERA_NEAR_M`` (0.4 m) to
    ``CAMERA_RANGE_M`` (1.45 m).

    A call that fails raises ``fleetform.mission.RobotFailed(k, "...")``, or any exception: an
    ordinary one (an ``Exception``) ends the mission as a failure naming the robot and the call,
    every robot told to stop. Each call must return within a bounded time: implementations time
    out their own calls, fleetform does not (``NaoqiRobot`` does). A robot lacking a member the
    mission calls (all but ``close`` and the context manager), or whose method cannot take the
    arguments written here (``walk(self)``), is refused before any robot moves.
    """

    @property
    def camera(self) -> CameraSpec:
        """The forehead camera's intrinsics."""
        ...

    @property
    def head_yaw(self) -> float:
        """Current HeadYaw, degrees, positive to the left."""
        ...

    def capture(self) -> NDArray[np.uint8]:
        """Take one picture with the forehead camera: (H, W, 3) uint8, BGR."""
        ...

    def set_head_yaw(self, deg: float, *, strict: bool = False) -> None:
        """Turn the head to ``deg`` (degrees, left positive), clamped to +-119.5, and return
        once it is there (the mission reads ``head_yaw`` back: 5 degrees off ends it).

        With ``strict=True`` a value outside the range raises ``InputError`` instead of clamping.
        """
        ...

    def rotate(self, deg: float) -> None:
        """Turn the whole robot in place by ``deg`` degrees (positive counter-clockwise)."""
        ...

    def walk(self, m: float) -> WalkResult:
        """Walk straight ahead ``m`` metres (negative backwards); stops early at contact. Returns
        a :class:`WalkResult` (anything else ends the mission, naming the robot)."""
        ...

    def imu_yaw(self) -> float:
        """Yaw from the inertial unit, degrees counter-clockwise since start-up (drifts slowly)."""
        ...

    def stop(self) -> None:
        """Stop any motion (a no-op for a robot whose motions finish before returning)."""
        ...

    def close(self) -> None:
        """Release the robot (its connection or its place in a world)."""
        ...

    def __enter__(self) -> Robot: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


def compass_yaw(robot: Robot) -> float | None:
    """The robot's inertial yaw for the visual compass, degrees; None when the unit gives nothing
    (a mission's robot answers NaN then, and the compass goes on without it)."""
    yaw = robot.imu_yaw()
    return None if math.isnan(yaw) else yaw
