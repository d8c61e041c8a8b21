"""The paper's kinematic control on the Robot protocol (Section 4.2 end, Section 5.2.2).

* **Rotation control**: a PID on the visual compass's estimate of the robot's orientation,
  kP = 1, kI = 0, kD = 0.2, turning in steps of at most 15 degrees (theta_stp = min{15, theta -
  theta_hat}) until the error is within a tolerance. Every step is measured by the compass from the
  forehead camera's picture before and after it (head at yaw 0), fused with the inertial unit.
* **Distance control**: the distance walked open loop in steps of at most 20 cm; after each step
  the heading is corrected by the rotation control (kD = 0 there, as the paper says).

The heading change *during* a walking step comes from the inertial unit, not from the pictures: the
visual compass models a turn in place, and a 20 cm step forward shifts a wall feature 5 m away and
30 degrees off the axis by about 1 degree, which it would read as a turn. The paper relies on the
inertial unit for the same reason ("the feedback of the inertial unit is accurate").

The controls are generators: each ``yield`` follows one motion of the robot (one turn step or one
walking step) or comes just before a walking step, so that a mission can interleave the steps of
all moving robots on one clock (robots that move at the same time are seen, by the contact check,
where they are at the same moment) and let robots that walk together take their steps together.
``run(generator)`` drives one to its end.

Angles are degrees at this interface (as at the Robot protocol), counter-clockwise positive; the
orientation is the robot's, in its fixed frame (parallel to the common frame), measured from north.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from fleetform._fields import is_real
from fleetform.errors import FleetformError, InputError
from fleetform.robot import compass_yaw

if TYPE_CHECKING:
    from fleetform.robot import Robot, WalkResult
    from fleetform.vision import CompassParams, CompassReading, VisualCompass

__all__ = [
    "CompassRefusedError",
    "ControlParams",
    "Heading",
    "RotateOutcome",
    "WalkOutcome",
    "rotate_to",
    "run",
    "walk_to",
]

T = TypeVar("T")
#: A control in progress: yields "turn" after a turn step, "walk" after a walking step, and
#: "ready" just before a walking step (no motion: robots walking together wait there for each other).
Motion = Generator[str, None, T]


class CompassRefusedError(FleetformError):
    """The visual compass refused too many steps in a row (and no inertial unit filled in)."""


@dataclass(frozen=True, slots=True)
class ControlParams:
    """Gains and steps of the kinematic control (Section 5.2.2, (1) and (2)).

    Attributes
    ----------
    kp, ki, kd : PID gains of the rotation control (1.0, 0.0, 0.2).
    kd_walking : kD of the heading correction after each walking step (the paper: 0).
    turn_step_deg : largest turn step (15 degrees; the compass fails at 40).
    turn_tol_deg : the rotation stops when the estimated error is within this.
    max_turn_steps : a rotation gives up after this many steps (it then reports not converged).
    walk_step_m : longest walking step (20 cm: longer steps leave the straight line, Table 2).
    """

    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.2
    kd_walking: float = 0.0
    turn_step_deg: float = 15.0
    turn_tol_deg: float = 1.0
    max_turn_steps: int = 40
    walk_step_m: float = 0.2

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "kd_walking"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value)):
                raise InputError(f"control: {name} must be a finite number, got {value!r}")
        for name in ("turn_step_deg", "turn_tol_deg", "walk_step_m"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and value > 0.0):
                raise InputError(f"control: {name} must be positive, got {value!r}")
        if isinstance(self.max_turn_steps, bool) or not isinstance(
            self.max_turn_steps, int | np.integer
        ):
            raise InputError(
                f"control: max_turn_steps must be a whole number, got {self.max_turn_steps!r}"
            )
        if self.turn_step_deg > 40.0:
            raise InputError("control: turn_step_deg above 40 defeats the visual compass (Fig. 22)")
        if self.max_turn_steps < 1:
            raise InputError("control: max_turn_steps must be at least 1")


@dataclass
class Heading:
    """One robot's own estimate of its orientation: the visual compass, Eq. (2), and its gyro.

    Attributes
    ----------
    robot : Robot
    orientation_deg : float
        Current estimate, degrees, fixed frame (0 = the robot's orientation at the start, north).
    compass_params : CompassParams or None
    readings : list of CompassReading, every compass step taken.
    refusals : int, compass steps refused (gyro used instead).
    """

    robot: Robot
    orientation_deg: float = 0.0
    compass_params: CompassParams | None = None
    readings: list[CompassReading] = field(default_factory=list)
    refusals: int = 0
    _compass: VisualCompass | None = field(default=None, repr=False)

    def measure_turn(self, turn_deg: float) -> Motion[float]:
        """Turn the robot by ``turn_deg`` and measure the turn with the compass; returns it.

        The compass compares the picture after the turn with the one before (head at yaw 0);
        the picture after a turn serves as the next turn's first, until the robot walks.
        """
        from fleetform.vision import VisualCompass

        robot = self.robot
        if abs(robot.head_yaw) > 0.5:  # a real joint sensor is never exactly 0
            robot.set_head_yaw(0.0)
            self._compass = None
        if self._compass is None:
            self._compass = VisualCompass(focal_px=robot.camera.focal_px, params=self._params())
            self._compass.reset(robot.capture(), compass_yaw(robot), 0.0)
        robot.rotate(turn_deg)
        yield "turn"
        reading = self._compass.update(robot.capture(), compass_yaw(robot))
        self.readings.append(reading)
        if not reading.accepted:
            self.refusals += 1
        if math.isnan(reading.delta_deg):
            raise CompassRefusedError(
                f"compass refused ({', '.join(reading.flags) or 'no estimate'}) "
                "and no inertial reading"
            )
        self.orientation_deg += reading.delta_deg  # Eq. (2)
        return reading.delta_deg

    def walk_step(self, m: float) -> Motion[WalkResult]:
        """Walk one step of ``m`` metres; the heading change on the way from the inertial unit."""
        robot = self.robot
        self._compass = None  # the robot moves: the last picture no longer matches
        before = robot.imu_yaw()
        result = robot.walk(m)
        yield "walk"
        after = robot.imu_yaw()
        if math.isfinite(after - before):
            self.orientation_deg += (after - before + 180.0) % 360.0 - 180.0
        # else an inertial unit that answers NaN (the mission allows one: it has no reading)
        # says nothing of the walk, and the heading is kept: NaN made every search after refused
        return result

    def forget_picture(self) -> None:
        """The robot's view changed (its head turned, it moved): the next turn takes a new one."""
        self._compass = None

    def _params(self) -> CompassParams:
        from fleetform.vision import CompassParams

        return self.compass_params or CompassParams()


@dataclass(frozen=True, slots=True)
class RotateOutcome:
    """What a rotation control did: converged within tolerance, its steps, the final error."""

    converged: bool
    steps: int
    error_deg: float


@dataclass(frozen=True, slots=True)
class WalkOutcome:
    """What a distance control did.

    Attributes
    ----------
    commanded_m, walked_m : the distance asked for and walked (as the robot believes), metres.
    steps : walking steps made; blocked : a step stopped at contact (the walk ended there).
    rotations : the heading corrections' outcomes.
    """

    commanded_m: float
    walked_m: float
    steps: int
    blocked: bool
    rotations: tuple[RotateOutcome, ...]

    @property
    def converged(self) -> bool:
        return all(r.converged for r in self.rotations)


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def rotate_to(
    heading: Heading,
    target_deg: float,
    params: ControlParams | None = None,
    *,
    kd: float | None = None,
) -> Motion[RotateOutcome]:
    """Rotation control: turn until the compass says the orientation is ``target_deg``.

    PID on the error e = target - theta_hat (wrapped to [-180, 180)): u = kP e + kI sum(e) +
    kD (e - e_prev), each step clamped to +-``turn_step_deg``.
    """
    p = params or ControlParams()
    kd = p.kd if kd is None else kd
    if not math.isfinite(target_deg):
        raise InputError(f"rotate_to: target {target_deg!r} is not a finite number of degrees")
    e_prev: float | None = None
    integral = 0.0
    for step in range(p.max_turn_steps):
        e = _wrap(target_deg - heading.orientation_deg)
        if abs(e) <= p.turn_tol_deg:
            return RotateOutcome(True, step, e)
        integral += e
        u = p.kp * e + p.ki * integral + (kd * (e - e_prev) if e_prev is not None else 0.0)
        u = max(-p.turn_step_deg, min(p.turn_step_deg, u))
        if abs(u) < 0.5 * p.turn_tol_deg:
            u = math.copysign(0.5 * p.turn_tol_deg, e)
        e_prev = e
        yield from heading.measure_turn(u)
    e = _wrap(target_deg - heading.orientation_deg)
    return RotateOutcome(abs(e) <= p.turn_tol_deg, p.max_turn_steps, e)


def walk_to(
    heading: Heading,
    heading_deg: float,
    distance_m: float,
    params: ControlParams | None = None,
    *,
    steps: int | None = None,
) -> Motion[WalkOutcome]:
    """Distance control: face ``heading_deg``, then walk ``distance_m`` in steps of <= 20 cm.

    After every step the rotation control turns the robot back to ``heading_deg`` (kD =
    ``kd_walking``). ``steps`` asks for that many equal steps (at least the 20 cm steps need), so
    that robots walking together arrive together. The walk ends early at contact (``blocked``).
    """
    p = params or ControlParams()
    if not (math.isfinite(distance_m) and distance_m >= 0.0):
        raise InputError(f"walk_to: distance {distance_m!r} is not a non-negative number of metres")
    rotations = [(yield from rotate_to(heading, heading_deg, p))]
    need = math.ceil(distance_m / p.walk_step_m - 1e-9) if distance_m > 0 else 0
    n = max(need, steps or 0) if distance_m > 0 else 0
    walked = 0.0
    blocked = False
    for k in range(n):
        yield "ready"
        result = yield from heading.walk_step(distance_m / n)
        walked += result.walked_m
        if result.blocked:
            blocked = True
            n = k + 1
            break
        rotations.append((yield from rotate_to(heading, heading_deg, p, kd=p.kd_walking)))
    return WalkOutcome(distance_m, walked, n, blocked, tuple(rotations))


def run(motion: Motion[T]) -> T:
    """Drive one control to its end (no interleaving) and return its outcome."""
    while True:
        try:
            next(motion)
        except StopIteration as stop:
            return stop.value
