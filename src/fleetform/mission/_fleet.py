"""The world's side of the mission: a fleet that observes, moves and measures when told to.

The mission (``_mission``) decides every step; a :class:`Fleet` carries them out in its world and
says what happened. Two fleets exist: :class:`RobotFleet` here, robots on the
:class:`fleetform.robot.Robot` protocol with their cameras and the kinematic control (simulated
NAOs, real NAOs), and the 2D disc world of the Monte-Carlo study (``fleetform.experiments``), with
the paper's noise instead of cameras.
"""

from __future__ import annotations

import inspect
import logging
import math
import reprlib
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from fleetform._fields import is_real
from fleetform.control import ControlParams, Heading, heading_of, rotate_to, walk_to
from fleetform.errors import FleetformError, InputError
from fleetform.geometry import wrap_deg
from fleetform.robot import (
    BODY_RADIUS_M,
    CAMERA_RANGE_M,
    HEAD_YAW_LIMIT_DEG,
    CameraSpec,
    WalkResult,
    check_head_yaw,
)

if TYPE_CHECKING:
    from fleetform.control import MotionCommand
    from fleetform.control._kinematic import Motion
    from fleetform.localize import Report
    from fleetform.plan import Trajectory
    from fleetform.robot import Robot
    from fleetform.vision import Detection, Recognizer, SearchParams, SearchResult, Sighting

__all__ = [
    "Context",
    "Fleet",
    "Moved",
    "RobotFailed",
    "RobotFleet",
    "SavedFrame",
    "check_robots",
    "pose_row",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
#: (N, 3) true poses: x, y metres (world frame), theta radians counter-clockwise from north.
Truth = Callable[[], FloatArray]
#: Seconds on robot k's clock.
Clock = Callable[[int], float]
# Events one interleaved group of controls may take in all (a bound, never reached in practice:
# a rotation takes at most ControlParams.max_turn_steps turns).
_MAX_EVENTS = 200_000
#: Seconds ``RobotFleet.stop`` waits for its robots to confirm the stop, all together (beyond a
#: NAOqi call's own timeout, 5 s): a robot that does not answer holds up no other.
STOP_WAIT_S = 10.0
# A true heading at the start beyond this, radians, is taken for degrees (later ones are wrapped).
_TRUTH_THETA_MAX = 2.0 * math.pi
#: What a RobotFleet asks of its robots: the Robot protocol's members but ``close`` and the
#: context manager, which are for whoever opened the robot.
ROBOT_MEMBERS = (
    "camera",
    "head_yaw",
    "capture",
    "set_head_yaw",
    "rotate",
    "walk",
    "imu_yaw",
    "stop",
)
#: The arguments a RobotFleet passes to each of its robots' methods, as they are written in the
#: Robot protocol (``set_head_yaw``'s ``strict`` only when asked for, which the mission never
#: does) and as they are passed: a robot whose method cannot take them is refused at the start.
ROBOT_CALLS: dict[str, tuple[str, tuple[float, ...]]] = {
    "capture": ("capture()", ()),
    "set_head_yaw": ("set_head_yaw(deg)", (0.0,)),
    "rotate": ("rotate(deg)", (15.0,)),
    "walk": ("walk(m)", (0.2,)),
    "imu_yaw": ("imu_yaw()", ()),
    "stop": ("stop()", ()),
}
#: How far a robot's ``head_yaw`` may read from the yaw its ``set_head_yaw`` was just told,
#: degrees (``NaoqiRobot`` returns once its head has stopped within 3 of it).
HEAD_YAW_TOL_DEG = 5.0
_T = TypeVar("_T")
# The search turn over which a robot's inertial unit and pictures are checked against the turn
# it was told
_UNIT_CHECK_DEG = 90.0


class RobotFailed(FleetformError):
    """One robot could not carry out a step (its compass and gyro both failed, its connection
    was lost): names the robot."""

    def __init__(self, robot: int, what: str) -> None:
        # A backend's own error may name the robot already ("robot 2 (tcp://...): ...").
        named = what.startswith(f"robot {robot} ") or what.startswith(f"robot {robot}:")
        super().__init__(what if named else f"robot {robot}: {what}")
        self.robot = robot
        self.what = what


def check_robots(robots: Mapping[int, object]) -> None:
    """InputError, before any robot is asked anything, unless every robot has what a
    RobotFleet calls of the Robot protocol (``ROBOT_MEMBERS``); the message lists, per robot id,
    what it lacks. A robot whose members come from its ``__getattr__`` (a wrapper) is asked
    for its methods, and taken at its word for its properties (reading one may ask the robot).
    One robot object under two ids (``[bot, bot, other]``, ``[LabBot(r)] * 3``) is refused
    naming both: it would search as both, and the map would hold one NAO twice.
    """
    first_id: dict[int, int] = {}
    for i, r in sorted(robots.items()):
        j = first_id.setdefault(id(r), i)
        if j != i:
            raise InputError(
                f"robots {j} and {i} are the same robot object ({type(r).__name__}): "
                "give each robot of the fleet its own"
            )
    missing = {i: [m for m in ROBOT_MEMBERS if not _has(r, m)] for i, r in robots.items()}
    lacking = "; ".join(f"robot {i}: {', '.join(ms)}" for i, ms in sorted(missing.items()) if ms)
    if lacking:
        raise InputError(
            f"robots lack what the mission calls of the Robot protocol (fleetform.robot.Robot): "
            f"{lacking}"
        )
    # A method that cannot take the protocol's arguments (``walk(self)``) failed only when first
    # called: after every robot had searched, turning 360 degrees.
    wrong = [
        f"robot {i}: {why}"
        for i, r in sorted(robots.items())
        for m in ROBOT_CALLS
        if (why := _cannot_call(r, m)) is not None
    ]
    if wrong:
        raise InputError(
            "robots' methods do not take what the mission passes (fleetform.robot.Robot): "
            + "; ".join(wrong)
        )


def _cannot_call(robot: object, member: str) -> str | None:
    """Why the mission cannot call ``robot``'s ``member`` with the protocol's arguments, or None
    (also when its signature cannot be read: a builtin's, a C extension's, which are taken at
    their word, or it is no function at all: a placeholder of a robot that is only stopped)."""
    call, args = ROBOT_CALLS[member]
    try:
        method = getattr(robot, member)
    except Exception:  # noqa: BLE001 - a wrapper's own lookup: left for the call to say
        return None
    try:
        signature = inspect.signature(method)
    except (TypeError, ValueError):
        return None
    try:
        signature.bind(*args)
    except TypeError as exc:
        empty = inspect.Parameter.empty
        bare = signature.replace(
            parameters=[p.replace(annotation=empty) for p in signature.parameters.values()],
            return_annotation=empty,
        )
        return f"{member}{bare} cannot be called as {call}: {exc}"
    return None


def _has(robot: object, member: str) -> bool:
    try:
        inspect.getattr_static(robot, member)
        return True
    except AttributeError:
        pass
    if inspect.getattr_static(type(robot), "__getattr__", None) is None:
        return False
    return member in ("camera", "head_yaw") or hasattr(robot, member)


class _Answerable:
    """Robot ``index`` as a RobotFleet calls it: an ordinary exception its own call raises (a
    RuntimeError, a lost connection's OSError) becomes a :class:`RobotFailed` naming the robot and
    the call, so that the mission ends as a failure with every robot told to stop, its phases
    kept. So does a fleetform error the robot's code raised (an InputError from
    ``check_head_yaw``, one of its own): it was the phase's failure with no robot named. One that
    names the robot already (a ``RobotFailed``, a ``NaoqiError``) passes as it is; and a
    ``walk`` must return a WalkResult."""

    def __init__(self, index: int, robot: Robot) -> None:
        self.index = index
        self.robot = robot

    def _ask(self, call: str, answer: Callable[[], _T]) -> _T:
        try:
            return answer()
        except FleetformError as exc:
            what = str(exc)
            if isinstance(exc, RobotFailed) or what.startswith(
                (f"robot {self.index} ", f"robot {self.index}:")
            ):
                raise
            log.warning("robot %d: %s raised", self.index, call, exc_info=True)
            raise RobotFailed(self.index, f"{call} raised {type(exc).__name__}: {what}") from exc
        except Exception as exc:  # noqa: BLE001 - the robot's own failure ends the mission
            # (its traceback logged: the mission's record keeps only the line)
            log.warning("robot %d: %s raised", self.index, call, exc_info=True)
            raise RobotFailed(self.index, f"{call} raised {type(exc).__name__}: {exc}") from exc

    def _refuse(self, call: str, answer: object, expected: str) -> InputError:
        return InputError(
            f"robot {self.index}: {call} returned {reprlib.repr(answer)}, not {expected}"
        )

    def _degrees(self, call: str, answer: object, *, nan: bool = False) -> float:
        """A number of degrees; with ``nan``, NaN too (an inertial unit that gives nothing: the
        compass goes on without it)."""
        value = float(answer) if is_real(answer) else None  # type: ignore[arg-type]
        if value is None or not (math.isfinite(value) or (nan and math.isnan(value))):
            raise self._refuse(call, answer, "a finite number of degrees")
        return value

    @property
    def camera(self) -> CameraSpec:
        spec = self._ask("camera", lambda: self.robot.camera)
        if not isinstance(spec, CameraSpec):
            raise self._refuse("camera", spec, "a fleetform.robot.CameraSpec")
        return spec

    @property
    def head_yaw(self) -> float:
        return self._degrees("head_yaw", self._ask("head_yaw", lambda: self.robot.head_yaw))

    def capture(self) -> NDArray[np.uint8]:
        image = self._ask("capture()", self.robot.capture)
        if not (
            isinstance(image, np.ndarray)
            and image.dtype == np.uint8
            and image.ndim == 3
            and image.shape[2] == 3
        ):
            got = (
                f"a {image.dtype} array of shape {image.shape}"
                if isinstance(image, np.ndarray)
                else reprlib.repr(image)
            )
            raise InputError(
                f"robot {self.index}: capture() returned {got}, not a uint8 (H, W, 3) BGR picture"
            )
        # The bearings take the picture's width with the camera's focal length, and the compass
        # the focal length alone: a picture of another size than the camera says (a 320 x 240
        # one from a camera said to be 640 x 480) put every bearing off by the ratio.
        spec = self.camera
        height, width = image.shape[:2]
        if (width, height) != (spec.width, spec.height):
            raise InputError(
                f"robot {self.index}: capture() returned a {width} x {height} picture, not the "
                f"{spec.width} x {spec.height} its camera (CameraSpec) says"
            )
        return image

    def set_head_yaw(self, deg: float, *, strict: bool = False) -> None:
        # (strict only when asked for: a robot's set_head_yaw(deg) without it serves the mission)
        call = (lambda: self.robot.set_head_yaw(deg, strict=True)) if strict else None
        self._ask(f"set_head_yaw({deg:.1f})", call or (lambda: self.robot.set_head_yaw(deg)))
        # A head that did not go where it was told (set_head_yaw ignored, or taking radians)
        # made every bearing wrong: "nobody sees anybody", or a map that disagreed with itself.
        # NaoqiRobot returns once its head is within 3 degrees, SimRobot at the yaw exactly.
        # (clamped to +-119.5 as the protocol says, or not: a head that turns further is taken)
        told = check_head_yaw(deg, strict=strict)
        yaw = self.head_yaw
        if min(abs(yaw - told), abs(yaw - deg)) > HEAD_YAW_TOL_DEG:
            raise InputError(
                f"robot {self.index}: set_head_yaw({deg:.1f}) left head_yaw at {yaw:.1f}, more "
                f"than {HEAD_YAW_TOL_DEG:g} deg from {told:.1f}: it turns the head there "
                "(degrees, left positive) before it returns"
            )

    def rotate(self, deg: float) -> None:
        self._ask(f"rotate({deg:.1f})", lambda: self.robot.rotate(deg))

    def walk(self, m: float) -> WalkResult:
        result = self._ask(f"walk({m:.3f})", lambda: self.robot.walk(m))
        if not isinstance(result, WalkResult):
            raise InputError(
                f"robot {self.index}: walk({m:.3f}) returned {reprlib.repr(result)}, "
                "not a fleetform.robot.WalkResult"
            )
        return result

    def imu_yaw(self) -> float:
        return self._degrees("imu_yaw()", self._ask("imu_yaw()", self.robot.imu_yaw), nan=True)

    def stop(self) -> None:
        self._ask("stop()", self.robot.stop)

    # (the rest of the protocol, for whoever opened the robot: a fleet never closes one)
    def close(self) -> None:
        self.robot.close()

    def __enter__(self) -> _Answerable:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class Context(Protocol):
    """What the mission lends a fleet while it carries out a step."""

    def note(self, robot: int | None, what: str) -> None:
        """Something the phase recovered from or could not do, naming the robot."""

    def now(self, robot: int) -> float:
        """Robot ``robot``'s time in the mission, seconds."""

    def sync(self, robots: Sequence[int]) -> None:
        """Robots ``robots`` go on together: each waits until the last of them is there."""

    def wait_for_everyone(self, robots: Sequence[int]) -> None:
        """Robots ``robots`` start what comes next when every robot has done what it was doing."""


@dataclass(frozen=True, slots=True)
class Moved:
    """How one robot's motion ended: stopped at contact (with whom, where), or converged."""

    blocked: bool = False
    converged: bool = True
    other: int | None = None
    where: tuple[float, float] | None = None


@dataclass(frozen=True)
class SavedFrame:
    """One picture of the first search: whose, at which head yaw and orientation, what was seen
    (``detections``: box, distance, bearing, confidence and, once the search has merged its
    sightings, ``used``: False, with ``range_m`` and ``neighbour_m``, for a NAO it dropped as
    measured beyond 1.1 x the sensing range)."""

    robot: int
    head_yaw_deg: float
    orientation_deg: float
    image: NDArray[np.uint8]
    detections: list[dict[str, Any]]

    @property
    def name(self) -> str:
        """``robot2_theta000_yaw-048``: the file name's yaw is rounded to the degree (+120 for
        the head's limit, 119.5)."""
        return (
            f"robot{self.robot}_theta{round(self.orientation_deg) % 360:03d}"
            f"_yaw{self.head_yaw_deg:+04.0f}"
        )

    @property
    def caption(self) -> str:
        """``robot 2, theta 0, yaw -47.8``: the picture's label, the yaw as the head had it."""
        return f"robot {self.robot}, theta {self.orientation_deg:.0f}, yaw {self.head_yaw_deg:+.1f}"


class Fleet(Protocol):
    """A world's robots as the mission drives them (robot k has id k).

    Positions and orientations are each robot's own: fixed frame, metres, degrees from north.
    A fleet whose robots are driven by several processes (one agent per robot) also has
    ``here``, the ids it drives; the mission then publishes only their messages and measures
    only with them.
    """

    @property
    def size(self) -> int: ...

    def search(self, who: Sequence[int], *, first: bool, ctx: Context) -> dict[int, Report]:
        """Each robot in ``who`` observes its neighbours from where it stands; its report."""
        ...

    def walk(self, trajectories: Sequence[Trajectory], ctx: Context) -> dict[int, Moved]:
        """The robots walk these trajectories under their schedule (``start_time``: robots that
        start together walk together and arrive together)."""
        ...

    def face(self, who: Sequence[int], orientation_deg: float, ctx: Context) -> dict[int, Moved]:
        """The robots turn in place to ``orientation_deg``."""
        ...

    def orientation_deg(self, robot: int) -> float:
        """The robot's own estimate of its orientation, degrees."""
        ...

    def measure(
        self,
        robot: int,
        expected: FloatArray,
        gate: float,
        samples: int,
        ctx: Context,
        neighbour: int | None = None,
    ) -> Any:
        """The robot measures the neighbour it expects at ``expected`` (fixed frame, metres),
        averaging ``samples`` measurements; the (2,) position, or None when nothing is seen
        within ``gate`` of it. ``neighbour`` names the robot meant, for a world that can tell
        (a camera cannot: it takes what it sees there)."""
        ...

    def correct(
        self, commands: dict[int, MotionCommand], face_deg: float | None, ctx: Context
    ) -> dict[int, Moved]:
        """The robots carry out these commands together (then turn to ``face_deg``)."""
        ...

    def clock(self, robot: int) -> float:
        """Seconds on the robot's clock (its own activity; simulated, or wall time)."""
        ...

    def truth(self) -> FloatArray | None:
        """(N, 3) true poses (x, y metres world frame, theta radians), or None (real robots)."""
        ...

    def paths(self) -> list[list[list[float]]] | None:
        """Per robot, [t, x, y, theta_deg] samples of its true path, or None."""
        ...

    def stop(self) -> None:
        """Tell every robot to stop."""
        ...


class RobotFleet:
    """Robots on the Robot protocol: cameras for searching and measuring, the paper's kinematic
    control for moving (``fleetform.control``), every robot's heading kept by its visual compass.

    Robots that move at the same time move together: their controls are generators stepped in
    turn, one motion each (a turn of <= 15 degrees or a step of <= 20 cm), so the world sees them
    where they are at the same moment; robots walking together take each step together.

    Parameters
    ----------
    robots : the robots, all facing the same way (their common initial orientation, the fixed
        frames' north): robot k is the k-th, or a mapping from ids to robots (the robots of a
        fleet driven here, when others are driven elsewhere: ``AgentFleet``'s one robot; a
        mission run on a RobotFleet itself needs ids 0..N-1). Each must have what the fleet
        calls of the :class:`fleetform.robot.Robot` protocol (``ROBOT_MEMBERS``), or the fleet
        refuses them at once (``InputError`` naming, per robot, what it lacks). An ordinary
        exception a robot's call raises ends the mission as a failure naming the robot and the
        call (:class:`RobotFailed`), every robot told to stop.
    search_params, control : the search's and the kinematic control's parameters.
    sensing_range : detections measured beyond 1.1 x this are dropped (the D-base's range ends
        there; beyond, the distance model extrapolates).
    truth, clock : hooks of a simulated world (true poses, (N, 3) x, y metres and theta radians,
        one row per robot of the world: anything else at the start is an InputError, later it is
        logged and taken as none; robot k's simulated
        clock). Only recorded, never used to decide. Without a clock, time is wall time.
    body_radius : a robot's body radius, metres (to name the robot a blocked walk touched).
    frames_per_robot : pictures of the first search kept (those with detections).
    recognizer : how the robots recognise each other in their pictures (default
        ``fleetform.vision.Recognizer()``: NAO's orange head and shoulders, the shipped M-base
        and D-base, for NAO's 60.9 deg camera); one built from other bases (``fleetform vision
        mbase`` and ``dbase``) for robots that look otherwise.
    """

    #: How far the robots' cameras recognise each other, metres: ``run_mission`` refuses a
    #: profile whose sensing range is longer.
    camera_range: float = CAMERA_RANGE_M

    def __init__(
        self,
        robots: Sequence[Robot] | Mapping[int, Robot],
        *,
        search_params: SearchParams | None = None,
        control: ControlParams | None = None,
        sensing_range: float = CAMERA_RANGE_M,
        truth: Truth | None = None,
        clock: Clock | None = None,
        body_radius: float = BODY_RADIUS_M,
        frames_per_robot: int = 8,
        recognizer: Recognizer | None = None,
    ) -> None:
        from fleetform.vision import Recognizer, SearchParams

        self.robots: dict[int, Robot] = (
            {int(k): r for k, r in robots.items()}
            if isinstance(robots, Mapping)
            else dict(enumerate(robots))
        )
        check_robots(self.robots)
        # what vision and control call: each robot's own failure named (``_Answerable``)
        self._answerable: dict[int, Robot] = {i: _Answerable(i, r) for i, r in self.robots.items()}
        self.search_params = search_params or SearchParams()
        self.control = control or ControlParams()
        self.sensing_range = sensing_range
        self._truth = truth
        self._clock = clock
        self.body_radius = body_radius
        self.frames_per_robot = frames_per_robot
        self.recognizer = Recognizer() if recognizer is None else recognizer
        self.headings = {i: Heading(r, 0.0) for i, r in self._answerable.items()}
        self._searches = dict.fromkeys(self.robots, 0)  # searches each robot has made
        #: Per robot, the NAOs its searches recognised in their pictures (beyond the sensing
        #: range too): none at all, for every robot, is pictures or a head the recognizer cannot
        #: use, not robots standing apart.
        self.sightings = dict.fromkeys(self.robots, 0)
        self.frames: list[SavedFrame] = []
        self._t_wall0 = time.perf_counter()
        self._last_clock: dict[int, float] = {}
        #: The first robot whose clock did not answer (its connection lost), or None
        self.silent: RobotFailed | None = None
        self._paths: dict[int, list[list[float]]] | None = None
        self._world_size = max(self.robots, default=-1) + 1
        if truth is not None:
            try:
                answer = truth()
            except FleetformError:
                raise
            except Exception as exc:  # a hook of the caller's own, at the start: bad input
                raise InputError(f"truth() raised {type(exc).__name__}: {exc}") from exc
            poses = self._checked_truth(answer, first=True)
            self._world_size = max(self._world_size, len(poses))
            self._paths = {i: [[0.0, *pose_row(poses[i])]] for i in self.robots}

    @property
    def size(self) -> int:
        return len(self.robots)

    @property
    def here(self) -> list[int]:
        """The ids of the robots this fleet drives."""
        return sorted(self.robots)

    # -- hooks ------------------------------------------------------------------------------------
    def clock(self, robot: int) -> float:
        """The robot's clock; a clock that stops answering (a lost connection) keeps its last
        reading, so that a failing mission can still be timed and reported. From then on
        (``silent``: the mission ends at its next phase) no robot's clock is asked again: the
        others' keep their last readings too, rather than each waiting out its own timeout."""
        if self._clock is None:
            return time.perf_counter() - self._t_wall0
        if self.silent is None:
            try:
                self._last_clock[robot] = float(self._clock(robot))
            except FleetformError as exc:
                log.debug("clock of robot %d: %s", robot, exc)
                self.silent = RobotFailed(robot, str(exc))
            except Exception as exc:  # a hook of the caller's own: its fault, named, not a crash
                what = f"clock({robot}) raised {type(exc).__name__}: {exc}"
                log.warning("robot %d: %s", robot, what, exc_info=True)
                self.silent = RobotFailed(robot, what)
        return self._last_clock.get(robot, 0.0)

    def truth(self) -> FloatArray | None:
        """The world's true poses, or None (no world, or one that stopped answering)."""
        if self._truth is None:
            return None
        try:
            poses = self._truth()
        except FleetformError as exc:
            log.debug("ground truth: %s", exc)
            return None
        except Exception as exc:  # a hook of the caller's own: only recorded, so none
            log.warning(
                "ground truth: truth() raised %s: %s", type(exc).__name__, exc, exc_info=True
            )
            return None
        try:
            return self._checked_truth(poses)
        except InputError as exc:
            # only recorded, never used to decide: a bad answer after the start (the first is
            # checked before anything moves) is none, not the mission's end
            log.warning("ground truth: %s", exc)
            return None

    def _checked_truth(self, poses: Any, *, first: bool = False) -> FloatArray:
        """The truth hook's answer as (N, 3) float64 (x, y metres, theta radians), one row per
        robot of the world; InputError for another shape, a value not finite, or, ``first`` (the
        start), a heading beyond +-2 pi (degrees, most likely); later headings are wrapped (a
        world's may add up its turns)."""
        try:
            out = np.asarray(poses, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(
                f"truth: returned {reprlib.repr(poses)}, not (N, 3) poses "
                "(x, y metres, theta radians)"
            ) from None
        need = max(self.robots, default=-1) + 1
        if out.ndim != 2 or out.shape[1] != 3 or out.shape[0] < need:
            raise InputError(
                f"truth: returned an array of shape {out.shape}, not (N, 3) with N >= {need} "
                "(one row per robot: x, y metres, theta radians)"
            )
        if not np.isfinite(out).all():
            raise InputError("truth: returned poses that are not all finite numbers")
        theta = np.abs(out[:, 2])
        if float(theta.max(initial=0.0)) > _TRUTH_THETA_MAX:
            if first:
                # the start, before anything moved: a heading beyond a turn is degrees
                k = int(np.argmax(theta))
                raise InputError(
                    f"truth: robot {k}'s heading at the start is {out[k, 2]:g}: truth's "
                    "headings are radians (x, y metres, theta radians counter-clockwise)"
                )
            # later, a world's headings may add up turns unwrapped: wrapped, never refused
            out = out.copy()
            out[:, 2] = np.angle(np.exp(1j * out[:, 2]))
        return out

    def paths(self) -> list[list[list[float]]] | None:
        """Per robot id, its path samples (empty for a robot driven elsewhere)."""
        if self._paths is None:
            return None
        return [self._paths.get(i, []) for i in range(self._world_size)]

    def orientation_deg(self, robot: int) -> float:
        return self.headings[robot].orientation_deg

    def stop(self) -> None:
        """Tell every robot to stop, all at once: each robot's ``stop`` in its own thread, so a
        robot that does not answer delays no other's; waited for up to ``STOP_WAIT_S`` in all."""
        if len(self.robots) == 1:
            _stop_robot(*next(iter(self.robots.items())))
            return
        threads = [
            threading.Thread(target=_stop_robot, args=(i, r), name=f"stop robot {i}", daemon=True)
            for i, r in self.robots.items()
        ]
        for t in threads:
            t.start()
        deadline = time.monotonic() + STOP_WAIT_S
        for t in threads:
            t.join(max(0.0, deadline - time.monotonic()))
        late = [t.name for t in threads if t.is_alive()]
        if late:
            log.warning("no answer to the stop within %g s: %s", STOP_WAIT_S, ", ".join(late))

    def _sample(self, i: int, ctx: Context) -> None:
        if self._paths is None:
            return
        poses = self.truth()
        if poses is not None:
            self._paths[i].append([round(ctx.now(i), 3), *pose_row(poses[i])])

    # -- observing --------------------------------------------------------------------------------
    def search(self, who: Sequence[int], *, first: bool, ctx: Context) -> dict[int, Report]:
        """Scan at theta, turn 180 degrees under the compass, scan again (Section 5.2.2 (iii)).

        Each robot's searches turn the other way round from its search before: the compass's
        error on a half turn has a sign (the world's parallax, a gyro's scale), so that turns
        one way add up. Five NAOs in a row that searched four times had their headings off by 1.4
        to 7.7 degrees turning one way, by 1.1 at most turning both ways.

        The robots search one at a time, in the order of ``who`` (a robot turning in another's
        picture would change what that one sees), and so on the clock: each one waits for the
        searches before it (``ctx.wait_for_everyone``), and the phase lasts their sum.
        """
        from fleetform.localize import report_from_observations
        from fleetform.localize._report import RANGE_SLACK
        from fleetform.vision import search_neighbors

        out: dict[int, Report] = {}
        far = self.sensing_range * (1.0 + RANGE_SLACK)  # (report_from_observations' too)
        for i in who:
            ctx.wait_for_everyone([i])  # (its turn: every search before it has ended)
            params = self.search_params
            if self._searches[i] % 2:
                params = replace(params, turn_deg=-params.turn_deg)
            self._searches[i] += 1
            placed: list[tuple[dict[str, Any], int]] = []  # a kept frame's detection, sighting
            result = search_neighbors(
                self._answerable[i],
                recognizer=self.recognizer,
                params=params,
                orientation_deg=self.headings[i].orientation_deg,
                frame_sink=self._search_sink(i, placed, len(params.yaws()), first, ctx),
            )
            _mark_used(placed, result, far)
            # (detections without a distance were recognised too: not a robot that sees nothing)
            self.sightings[i] += len(result.sightings) + result.unmeasured
            unit = _turn_disagrees(result.commanded_deg, result.turn)
            if unit is not None:
                raise RobotFailed(i, unit)  # (its compass, and every turn after, would be off)
            self.headings[i].orientation_deg = result.orientation_deg
            self.headings[i].forget_picture()
            refused = sum(1 for r in result.turn if not r.accepted)
            if refused:
                flags = sorted({f for r in result.turn for f in r.flags})
                ctx.note(
                    i,
                    f"compass refused {refused} of {len(result.turn)} turn steps "
                    f"({', '.join(flags)}); the inertial unit stood in",
                )
            if result.unmeasured:
                ctx.note(
                    i,
                    f"{result.unmeasured} detection(s) left out: the D-base gives them no "
                    "distance (0 m or less at their scale, beyond its calibration)",
                )
            # Beyond the D-base's range the distance model extrapolates: not a measurement.
            out[i] = report_from_observations(
                i, result.observations, sensing_range=self.sensing_range
            )
            self._sample(i, ctx)
            if not len(out[i].neighbors):
                ctx.note(i, "sees nobody")
        return out

    def _search_sink(
        self,
        i: int,
        placed: list[tuple[dict[str, Any], int]],
        scan_frames: int,
        keep: bool,
        ctx: Context,
    ) -> Any:
        """What robot ``i``'s search calls with each picture: it samples the path on the last
        picture of the first scan (``scan_frames`` pictures) and on the first after the turn,
        so that the path has the turn where it was made (with its two ends only, a drawing
        turned the robot over the whole search); ``keep`` (the first search), it keeps the
        pictures with detections (up to ``frames_per_robot``), each detection's dict in
        ``placed`` with the index of its sighting in the search."""
        seen = [0, 0]  # the search's pictures and sightings so far: the frame's are the next

        def sink(
            image: NDArray[np.uint8],
            detections: list[Detection],
            sightings: list[Sighting],
            yaw: float,
            orientation: float,
        ) -> None:
            first = seen[1]
            seen[0] += 1
            seen[1] += len(sightings)
            if seen[0] in (scan_frames, scan_frames + 1):  # before the turn, after it
                self._sample(i, ctx)
            if not keep:
                return
            if not detections or sum(f.robot == i for f in self.frames) >= self.frames_per_robot:
                return
            dets = [
                {
                    "box": [int(v) for v in d.box],
                    "distance_m": round(s.distance_m, 3),
                    "bearing_deg": round(s.bearing_deg, 2),
                    "confidence": round(d.confidence, 3),
                }
                for d, s in zip(detections, sightings, strict=True)
            ]
            placed.extend((d, first + k) for k, d in enumerate(dets))
            self.frames.append(SavedFrame(i, yaw, orientation, image.copy(), dets))

        return sink

    def measure(
        self,
        robot: int,
        expected: FloatArray,
        gate: float,
        samples: int,
        ctx: Context,
        neighbour: int | None = None,
    ) -> Any:
        """``samples`` pictures 6 degrees apart with the head towards ``expected``; the mean of
        the detections nearest to it (one per picture), or None."""
        from fleetform.vision import look

        orientation = self.headings[robot].orientation_deg
        yaw = wrap_deg(math.degrees(heading_of(expected)) - orientation)
        if abs(yaw) > HEAD_YAW_LIMIT_DEG - 10.0:
            ctx.note(robot, f"the neighbour it measures is behind it ({yaw:+.0f} deg)")
            return None
        yaws = [yaw + 6.0 * (k - samples // 2) for k in range(samples)]
        sightings = look(
            self._answerable[robot],
            yaws,
            orientation,
            recognizer=self.recognizer,
            params=self.search_params,
        )
        self._answerable[robot].set_head_yaw(0.0)
        self.headings[robot].forget_picture()
        return _nearest(sightings, np.asarray(expected, dtype=np.float64), gate)

    # -- moving -----------------------------------------------------------------------------------
    def walk(self, trajectories: Sequence[Trajectory], ctx: Context) -> dict[int, Moved]:
        """The plan's schedule: robots that start at the same time turn to their headings and
        walk together, in the same number of steps (<= 20 cm), so they arrive together; those
        that start later (leader-first: the followers) wait until everyone before has arrived.
        A group with a walk stopped at contact ends the walking."""
        out: dict[int, Moved] = {}
        for members, k in schedule_groups(trajectories, self.control.walk_step_m):
            ctx.wait_for_everyone([int(t.robot) for t in members])
            moved = self.walk_group(members, k, ctx)
            out.update(moved)
            if any(m.blocked for m in moved.values()):
                break
        return out

    def walk_group(
        self,
        members: Sequence[Trajectory],
        steps: int,
        ctx: Context,
        on_ready: Callable[[], None] | None = None,
    ) -> dict[int, Moved]:
        """These robots turn to their headings and walk their trajectories together, each in
        ``steps`` equal steps (``on_ready`` before each step: see ``_together``)."""
        return self._together(
            {
                int(t.robot): walk_to(
                    self.headings[int(t.robot)],
                    math.degrees(float(t.heading)),
                    float(t.distance),
                    self.control,
                    steps=steps,
                )
                for t in members
            },
            ctx,
            on_ready=on_ready,
        )

    def face(self, who: Sequence[int], orientation_deg: float, ctx: Context) -> dict[int, Moved]:
        return self._together(
            {i: rotate_to(self.headings[i], orientation_deg, self.control) for i in who}, ctx
        )

    def correct(
        self, commands: dict[int, MotionCommand], face_deg: float | None, ctx: Context
    ) -> dict[int, Moved]:
        return self._together(
            {
                i: _walk_then_face(
                    self.headings[i], math.degrees(c.heading), c.walk, face_deg, self.control
                )
                for i, c in commands.items()
            },
            ctx,
        )

    def _together(
        self,
        motions: dict[int, Motion[Any]],
        ctx: Context,
        on_ready: Callable[[], None] | None = None,
    ) -> dict[int, Moved]:
        """Step the controls in turn, one motion each; those that reach a walking step wait until
        every one still moving has reached its own, then all take it together (after
        ``on_ready``: robots moving in other processes are waited for there)."""
        active = dict(motions)
        held: set[int] = set()
        out: dict[int, Moved] = {}
        refused = {i: self.headings[i].refusals for i in motions}
        try:
            for _ in range(_MAX_EVENTS):
                if not active:
                    return out
                for i in list(active):
                    if i in held:
                        continue
                    try:
                        event = next(active[i])
                    except StopIteration as stop:
                        out[i] = self._moved(i, stop.value)
                        del active[i]
                        continue
                    except RobotFailed:
                        raise  # names its robot already (a peer's, for an agent)
                    except FleetformError as exc:
                        raise RobotFailed(i, str(exc)) from exc
                    if event == "ready":
                        held.add(i)
                    else:
                        self._sample(i, ctx)
                if held and held >= set(active):
                    ctx.sync(sorted(held))  # they take the step at the same moment
                    if on_ready is not None:
                        on_ready()
                    held.clear()
            raise FleetformError("the robots' controls did not end")
        finally:
            for i, before in refused.items():
                more = self.headings[i].refusals - before
                if more:
                    ctx.note(i, f"compass refused {more} step(s); the inertial unit stood in")

    def _moved(self, i: int, outcome: Any) -> Moved:
        converged = bool(getattr(outcome, "converged", True))
        if not getattr(outcome, "blocked", False):
            return Moved(converged=converged)
        other = where = None
        poses = self.truth()
        if poses is not None:
            d = np.hypot(*(poses[:, :2] - poses[i, :2]).T)
            d[i] = np.inf
            j = int(np.argmin(d)) if len(d) > 1 else -1
            where = (round(float(poses[i, 0]), 4), round(float(poses[i, 1]), 4))
            if j >= 0 and d[j] <= 2.0 * self.body_radius + 0.01:
                other = j
        return Moved(blocked=True, converged=converged, other=other, where=where)


def _mark_used(
    placed: Sequence[tuple[dict[str, Any], int]], result: SearchResult, far: float
) -> None:
    """Say of each kept frame's detection (its dict, and its sighting's index in ``result``, a
    ``SearchResult``) whether the search used it: its sighting merged into a neighbour whose
    distance (its most central sighting's) is within ``far`` metres. One not used gets
    ``used`` False, ``range_m`` (``far``) and ``neighbour_m``, the distance that was dropped."""
    group_of = {s: g for g, members in enumerate(result.groups) for s in members}
    for det, s in placed:
        g = group_of.get(s)
        if g is None:
            continue
        d = float(result.observations[g].distance_m)
        det["used"] = d <= far
        if d > far:
            det["range_m"] = round(far, 3)
            det["neighbour_m"] = round(d, 3)


def _turn_disagrees(commanded: Sequence[float], turn: Sequence[Any]) -> str | None:
    """Why a robot's ``rotate`` or inertial unit cannot be right, or None. Over a search turn of
    at least 90 degrees (three steps or more):

    - the turn its ``imu_yaw`` read is more than twice the ``rotate`` steps it was told (a
      ``rotate`` taking radians; a robot turns less than told, if anything, never more), or of
      the other sign or under half of it while the pictures disagree with the inertial unit on
      most steps (``gyro_disagrees``: an inertial unit in radians or clockwise);
    - the inertial unit, or without one the pictures, read a turn of the other sign, under
      minus half of it, and the two agree: ``rotate`` turned the robot the other way (clockwise
      for positive). A blocked or slipping turn turns less than told, never back;
    - the inertial unit read the turn as told, but the pictures saw one of the other sign,
      disagreeing on most steps: ``rotate`` and ``imu_yaw`` both clockwise positive (or pictures
      mirrored). The half turn of a search ends where it would have, and every later turn the
      other way.

    Otherwise (the pictures agreeing with an inertial unit that read less than told) the robot
    itself turned less, which the compass follows. A NAO's gyro slips by a few percent."""
    steps = list(zip(commanded, turn, strict=False))
    pairs = [(c, r.gyro_deg) for c, r in steps if r.gyro_deg is not None]
    told = sum(c for c, _ in pairs)
    read = sum(g for _, g in pairs)
    # (turned both ways: a robot that overshoots each step is sent back and forth)
    told_abs = sum(abs(c) for c, _ in pairs)
    read_abs = sum(abs(g) for _, g in pairs)
    # the steps the pictures measured, and of those with a gyro reading the ones they disagreed on
    pictured = [(c, r.visual_deg) for c, r in steps if r.visual_deg is not None]
    both = [r for _, r in steps if r.gyro_deg is not None and r.visual_deg is not None]
    against = sum("gyro_disagrees" in r.flags for r in both)
    pictures_against = len(both) >= 3 and 2 * against > len(both)
    seen_told = sum(c for c, _ in pictured)
    seen = sum(v for _, v in pictured)
    seen_back = len(pictured) >= 3 and abs(seen_told) >= _UNIT_CHECK_DEG and seen / seen_told < -0.5
    if len(pairs) >= 3 and told_abs >= _UNIT_CHECK_DEG:
        if read_abs > 2.0 * told_abs:
            why = "more than twice, in steps either way"
            return _unit_message(read_abs, told_abs, len(pairs), why)
        if abs(told) >= _UNIT_CHECK_DEG and read / told < 0.5:
            if pictures_against:
                why = f"the pictures saw otherwise in {against} of {len(both)} steps"
                return _unit_message(read, told, len(pairs), why)
            if read / told < -0.5 and len(both) >= 3:  # (the pictures agreeing, above)
                return (
                    f"rotate(deg) turned it the other way: told to turn {told:+.0f} deg "
                    f"({len(pairs)} steps), its inertial unit read {read:+.0f} deg and its "
                    f"pictures {seen:+.0f} deg; rotate(deg) is degrees, counter-clockwise positive"
                )
            if read / told < -0.5:  # (no pictures to tell which of the two is wrong)
                why = "no pictures to tell which is wrong"
                return _unit_message(read, told, len(pairs), why)
            return None
        if abs(told) >= _UNIT_CHECK_DEG and read / told > 0.5 and pictures_against and seen_back:
            return (
                f"its pictures saw a turn of {seen:+.0f} deg while it was told to turn "
                f"{told:+.0f} deg and its inertial unit read {read:+.0f} deg (rotate, "
                f"{len(pairs)} steps; they disagreed in {against} of {len(both)}): rotate(deg) "
                "and imu_yaw() seem to take clockwise as positive, where the Robot protocol's "
                "are counter-clockwise positive (or capture() mirrors its pictures)"
            )
        return None
    if not pairs and seen_back:  # (no inertial unit: the pictures alone)
        return (
            f"rotate(deg) turned it the other way: told to turn {seen_told:+.0f} deg "
            f"({len(pictured)} steps), its pictures saw {seen:+.0f} deg (no inertial unit "
            "reading); rotate(deg) is degrees, counter-clockwise positive"
        )
    return None


def _unit_message(read: float, told: float, steps: int, why: str) -> str:
    return (
        f"its inertial unit read a turn of {read:+.0f} deg while it was told to turn "
        f"{told:+.0f} deg (rotate, {steps} steps; {why}): imu_yaw() and rotate(deg) are "
        "degrees, counter-clockwise positive"
    )


def _stop_robot(i: int, robot: Robot) -> None:
    try:
        robot.stop()
    except Exception as exc:  # noqa: BLE001 - stopping must reach every robot
        # (named once: a backend's own error may name the robot already)
        what = str(exc) if isinstance(exc, FleetformError) else f"{type(exc).__name__}: {exc}"
        log.warning("could not stop a robot: %s", RobotFailed(i, what))


def schedule_groups(
    trajectories: Sequence[Trajectory], step_m: float
) -> list[tuple[list[Trajectory], int]]:
    """The plan's schedule as groups in start order: the trajectories that start at the same time,
    and the number of steps of <= ``step_m`` their longest needs (every member takes as many)."""
    groups: dict[float, list[Trajectory]] = {}
    for t in trajectories:
        groups.setdefault(round(float(t.start_time), 6), []).append(t)
    out = []
    for start in sorted(groups):
        members = groups[start]
        longest = max(float(t.distance) for t in members)
        out.append((members, math.ceil(longest / step_m - 1e-9) if longest > 0 else 0))
    return out


def _walk_then_face(
    heading: Heading,
    heading_deg: float,
    walk_m: float,
    face_deg: float | None,
    control: ControlParams,
) -> Motion[Any]:
    outcome = yield from walk_to(heading, heading_deg, walk_m, control)
    if not outcome.blocked and face_deg is not None:
        yield from rotate_to(heading, face_deg, control)
    return outcome


def _nearest(sightings: list[Sighting], expected: FloatArray, gate: float) -> FloatArray | None:
    """The mean of the sightings nearest to ``expected`` (fixed frame), one per picture at most."""
    by_frame: dict[float, tuple[float, FloatArray]] = {}
    for s in sightings:
        p = np.array(s.p_fixed())
        d = float(np.hypot(*(p - expected)))
        if d <= gate and (s.head_yaw_deg not in by_frame or d < by_frame[s.head_yaw_deg][0]):
            by_frame[s.head_yaw_deg] = (d, p)
    if not by_frame:
        return None
    return np.mean([p for _d, p in by_frame.values()], axis=0)


def pose_row(pose: FloatArray) -> list[float]:
    """A pose (x, y metres, theta radians) as a path's sample has it: metres to 5 decimals,
    degrees within (-180, 180] to 3 (``fleet up`` draws a robot without a path with it too)."""
    # (rounded, then wrapped again: -179.9996 rounds to -180.0)
    theta = wrap_deg(round(wrap_deg(math.degrees(float(pose[2]))), 3))
    return [round(float(pose[0]), 5), round(float(pose[1]), 5), theta]
