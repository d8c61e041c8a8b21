"""Parameters of a simulated mission and of the Monte-Carlo study, with the paper's defaults."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from fleetform._fields import check_fields, is_real
from fleetform.errors import InputError

if TYPE_CHECKING:
    from fleetform.plan import Schedule, Strategy

__all__ = [
    "PAPER_METHODS",
    "PAPER_SETTINGS",
    "paper_configs",
    "paper_noise",
    "FleetSpec",
    "MissionConfig",
    "NoiseModel",
    "ObstacleProcedure",
]

#: How a relative position error is drawn in its disc (see ``NoiseModel.distance_draw``).
DISTANCE_DRAWS = ("magnitude", "area")

#: Robots plus obstacles one simulated mission may hold.
MAX_MEMBERS = 1000
#: Obstacles one simulated mission may hold: the procedure's shortest paths search a visibility
#: graph of 10 points around every obstacle, whose work grows as K^2.3 (one run of 6 robots:
#: 20 s with 50 obstacles, 100 s with 100; 500 would take hours). The paper's runs have up to 7.
MAX_OBSTACLES = 100


@dataclass(frozen=True, slots=True)
class NoiseModel:
    """How every noise of Section 5.1 is drawn. Levels are fractions of d_e or theta_e.

    Attributes
    ----------
    distance : float
        delta_d_ij: relative position error of every observation, at most ``distance * d_e``
        metres (footnote 2: relative angle errors unlimited, so the relative distance bound
        +-0.1 d_e becomes a disc of radius 0.1 d_e). Default 0.1.
    distance_draw : str
        How the error is drawn in that disc. ``"magnitude"`` (default): the relative distance
        error delta_d_ij is uniform in +-``distance * d_e`` (as the paper states every noise) and
        its direction uniform (angle unlimited), so the error's length is uniform in [0, radius].
        ``"area"``: uniform over the disc's area (more large errors: the mean squared length is
        r^2 / 2 instead of r^2 / 3).
    trajectory : float
        delta_d_i: error of the walked distance, uniform in +-``trajectory * d_e`` metres, one draw
        per planned walk. Default 0.1 (the paper's setting 2; setting 1 has 0).
    heading : float
        delta_eta_i: error of the heading a robot walks at, uniform in +-``heading * theta_e``
        radians, one draw per straight walk. Default 0.05 = 0.5 x 0.1 (setting 2; setting 1: 0).
    theta_e : float or None
        The paper's reference angle theta_e, radians. The paper never defines it; it states every
        noise as a fraction of an expected value of the pattern (d_e for distances) and judges
        angles against the expected angle phi_e (r_phi = e_phi / phi_e), so fleetform reads it
        as **phi_e** (None, the default: 30 degrees, +-0.05 theta_e = +-1.5 degrees). Give a
        number (e.g. 1.0 for one radian) to try another reading.
    translation_distance, translation_heading : float
        delta_d_ti, delta_eta_ti of the obstacle procedure's translation walks (Section 5.1.2
        Remarks): uniform +-0.05 d_e and +-0.05 theta_e by default.
    orientation_deg : float
        Compass error of each observing robot, uniform in +-degrees (one draw per robot and
        observation round). The paper's simulation folds angle errors into the disc: 0.
    """

    distance: float = 0.1
    trajectory: float = 0.1
    heading: float = 0.05
    theta_e: float | None = None
    translation_distance: float = 0.05
    translation_heading: float = 0.05
    orientation_deg: float = 0.0
    distance_draw: str = "magnitude"

    def __post_init__(self) -> None:
        for name, limit in (
            ("distance", 0.5),
            ("trajectory", 0.5),
            ("heading", 1.0),
            ("translation_distance", 0.5),
            ("translation_heading", 1.0),
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0 or value > limit:
                raise InputError(
                    f"noise {name.replace('_', '-')}: must be within [0, {limit}] "
                    f"(a fraction of d_e or theta_e), got {value}"
                )
        if self.theta_e is not None and (
            not math.isfinite(self.theta_e) or not 0.0 < self.theta_e <= 2.0 * math.pi
        ):
            raise InputError(f"theta_e: must be within (0, 2 pi] radians, got {self.theta_e}")
        if self.distance_draw not in DISTANCE_DRAWS:
            raise InputError(
                f"distance draw: must be one of {', '.join(DISTANCE_DRAWS)}, "
                f"got {self.distance_draw!r}"
            )
        if not math.isfinite(self.orientation_deg) or not 0.0 <= self.orientation_deg <= 30.0:
            raise InputError(
                f"noise orientation: must be within [0, 30] degrees, got {self.orientation_deg}"
            )


#: The paper's two noise settings (Section 5.1.1): observation noise only, and with walking noise.
PAPER_SETTINGS = {
    "setting1": NoiseModel(distance=0.1, trajectory=0.0, heading=0.0),
    "setting2": NoiseModel(distance=0.1, trajectory=0.1, heading=0.05),
}

#: The methods the study compares (``MissionConfig`` fields, every one the comparison fixes):
#: the paper's (Algorithm 2, chain localization, the Section 4.2 assignment, open loop), the
#: paper's as its simulation states it (the same with the common frame given: "we assume that a
#: common frame has been constructed", Section 5.1; the members' ids known, identification
#: "given"), the chain with the planner's proven-safe default assignment (open loop, as in the paper),
#: fleetform's localization and planning open loop, and fleetform's defaults (closed loop). All
#: under the synchronized schedule (everyone starts together and arrives together: CAPT's
#: execution, under which the default assignment's clearance is proven). The paper does not say
#: how its simulation times the walks; its real experiment sends the leader first (Section 5.2.2,
#: step (7)), fleetform's "leader-first".
PAPER_METHODS: dict[str, dict[str, Any]] = {
    "paper": {
        "method": "chain",
        "identification": "paper",
        "strategy": "paper",
        "schedule": "synchronized",
        "closed_loop": False,
    },
    "paper-frame": {
        "method": "chain",
        "identification": "given",
        "strategy": "paper",
        "schedule": "synchronized",
        "closed_loop": False,
    },
    "chain-auto": {
        "method": "chain",
        "identification": "auto",
        "strategy": "auto",
        "schedule": "synchronized",
        "closed_loop": False,
    },
    "fleetform-open-loop": {
        "method": "lsq",
        "identification": "auto",
        "strategy": "auto",
        "schedule": "synchronized",
        "closed_loop": False,
    },
    "fleetform": {
        "method": "lsq",
        "identification": "auto",
        "strategy": "auto",
        "schedule": "synchronized",
        "closed_loop": True,
    },
}


@dataclass(frozen=True, slots=True)
class FleetSpec:
    """Random initial distributions "in a limited range" (Section 5.1).

    Robots (and obstacles, which are drawn the same way) are placed uniformly in a square of side
    ``side_factor * d_e * sqrt(N + K)`` metres centred on the origin, every pair at least
    ``min_separation`` metres apart (rejection sampling), all facing north.
    """

    side_factor: float = 1.0
    min_separation: float = 1.0

    def side(self, members: int, spacing: float) -> float:
        return self.side_factor * spacing * math.sqrt(max(members, 1))


@dataclass(frozen=True, slots=True)
class ObstacleProcedure:
    """Knobs of the static-obstacle procedure (Section 5.1.2), metres.

    Attributes
    ----------
    obstacle_margin : float
        Extra clearance beyond 2 r the translation paths keep from every (estimated) obstacle.
    robot_margin : float
        Extra clearance beyond 2 r a translating robot keeps from the robots standing still.
    area_margin : float
        Extra clearance beyond 2 r between every slot of the moved pattern and every obstacle: the
        new area is "without obstacles" in this sense.
    guard : bool
        Model the NAO's sonar/bumpers (Section 5.3): a walk stops short when the robot is about to
        touch an obstacle, ``guard_gap`` metres before contact. Stops are counted in every result.
    guard_gap : float
    refill_noise : str
        Which walking errors the refill walks of step (4) get: ``"trajectory"`` (delta_d_i,
        delta_eta_i, the default: they are planned trajectories) or ``"translation"``
        (delta_d_ti, delta_eta_ti; the paper does not say).
    relocalize : bool
        Steps (3) and (4) plan new trajectories, and the method plans only from local positions
        (Section 4: only "in obstacle-free environment" are trajectories not updated). With
        ``True`` (fleetform's default) the fleet observes everyone again (same observation noise,
        obstacles as robots) and localizes before it plans the translation and again before the
        refill, so each of those walks starts from where the robot is seen to stand. ``False``:
        the robots plan from where they believe they stand after their previous walks (dead
        reckoning, no new observation), so every walk's error carries into the final pattern.
    """

    obstacle_margin: float = 0.5
    robot_margin: float = 0.3
    area_margin: float = 0.8
    guard: bool = True
    guard_gap: float = 0.02
    refill_noise: str = "trajectory"
    relocalize: bool = True

    def __post_init__(self) -> None:
        check_fields("obstacle procedure", self, flags=("guard", "relocalize"))
        if self.refill_noise not in ("trajectory", "translation"):
            raise InputError(
                f"refill noise: must be 'trajectory' or 'translation', got {self.refill_noise!r}"
            )


@dataclass(frozen=True, slots=True)
class MissionConfig:
    """Everything one simulated mission needs besides its random initial distribution.

    Attributes
    ----------
    robots : int
        Fleet size N, 2..1000 (1 only with obstacles: the obstacle-free mission needs a pair).
    obstacles : int
        Number K of static obstacles (discs of the robots' radius), 0..100 and at most 1000 - N.
    spacing, angle_deg, radius : float
        d_e (m), phi_e (degrees), disc radius r (m). Paper: 2.0, 30, 0.2.
    noise : NoiseModel
    method : str
        Localization method (``fleetform.localize.METHODS``): ``"lsq"`` (fleetform's default),
        ``"robust"`` (least squares that give way to a gross error; the study's noise has none,
        and it costs a little accuracy there) or ``"chain"`` (the paper's).
    identification : str
        Neighbour identification (``fleetform.localize.IDENTIFICATIONS``), passed to
        ``fleetform.localize.localize`` with noise bounds from ``noise``: ``"auto"`` (the
        library's default) or ``"paper"`` (Algorithm 2 and its re-check pass), or any other.
    strategy, schedule : str
        Passed to ``fleetform.plan.plan_formation`` (``STRATEGIES``, ``SCHEDULES``).
    max_speed : float
        Walking speed, m/s (only the order of events depends on it).
    closed_loop : bool
        Beyond the paper: after arriving, each follower measures its parent again and corrects.
        On by default (fleetform's method); off reproduces the paper's open-loop execution
        (``fleetform montecarlo --paper`` turns it off for the paper's method).
    correction_rounds : int
        How many measure-and-correct rounds (layer by layer, front to back, in each round).
    correction_samples : int
        Measurements of the parent averaged before each correction (independent draws of the
        observation noise, e.g. several frames at different head angles).
    correction_gain : float or None
        Fraction of the measured offset a follower walks, in [0, 1]. None (default): the Kalman
        gain ``P / (P + R)`` of the averaged measurement, from the noise model
        (``resolved_correction_gain``), so that a precise walk is not spoilt by a noisier
        measurement; 1.0 walks the whole measured offset.
    fleet : FleetSpec
    procedure : ObstacleProcedure
    success_threshold : float
        A run succeeds when every |r_d| and |r_phi| is at most this (paper: 30 %) and nothing
        collided.
    sensing_range : float or None
        Beyond the paper: each member observes only the members within this many metres (true
        distance), and localization uses it as a sharp range. None (default, the paper's
        setting): every member observes every other one.
    """

    robots: int = 10
    obstacles: int = 0
    spacing: float = 2.0
    angle_deg: float = 30.0
    radius: float = 0.2
    noise: NoiseModel = field(default_factory=NoiseModel)
    method: str = "lsq"
    identification: str = "auto"
    strategy: Strategy = "auto"
    schedule: Schedule = "synchronized"
    max_speed: float = 0.1
    closed_loop: bool = True
    correction_rounds: int = 1
    correction_samples: int = 5
    correction_gain: float | None = None
    fleet: FleetSpec = field(default_factory=FleetSpec)
    procedure: ObstacleProcedure = field(default_factory=ObstacleProcedure)
    success_threshold: float = 0.30
    sensing_range: float | None = None

    def __post_init__(self) -> None:
        if self.sensing_range is not None and not (
            math.isfinite(self.sensing_range) and 0 < self.sensing_range <= 1e6
        ):
            raise InputError(
                f"sensing range: must be within 0..1e6 metres (above 0), got {self.sensing_range}"
            )
        for name in ("robots", "obstacles", "correction_rounds", "correction_samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise InputError(f"{name}: a whole number, got {value!r}")
        check_fields(
            "mission config",
            self,
            flags=("closed_loop",),
            kinds={"noise": NoiseModel, "fleet": FleetSpec, "procedure": ObstacleProcedure},
        )
        # the obstacle-free mission needs a pair (simulate_mission refused 1 only once it ran);
        # one robot among obstacles still runs
        if not (1 if self.obstacles > 0 else 2) <= self.robots <= MAX_MEMBERS:
            raise InputError(
                f"robots: must be within 2..{MAX_MEMBERS} (1 only among obstacles), "
                f"got {self.robots}"
            )
        # the range named is the real one: -1 was told "within 0..990" with 10 robots
        most = min(MAX_OBSTACLES, MAX_MEMBERS - self.robots)
        if not 0 <= self.obstacles <= most:
            why = (
                f"the obstacle procedure's path search grows as K^2.3: {MAX_OBSTACLES} obstacles "
                "take about 100 s a run"
                if most == MAX_OBSTACLES
                else f"with {self.robots} robots: the simulated area holds at most "
                f"{MAX_MEMBERS} members"
            )
            raise InputError(f"obstacles: must be within 0..{most} ({why}), got {self.obstacles}")
        _ = self.pattern  # d_e and phi_e, validated by the planner's PyramidSpec
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise InputError(f"radius: must be positive, got {self.radius}")
        from fleetform.localize import IDENTIFICATIONS, METHODS
        from fleetform.plan import SCHEDULES, STRATEGIES

        for name, value, allowed in (
            ("method", self.method, METHODS),
            ("identification", self.identification, IDENTIFICATIONS),
            ("strategy", self.strategy, STRATEGIES),
            ("schedule", self.schedule, SCHEDULES),
        ):
            if value not in allowed:
                raise InputError(f"{name}: must be one of {', '.join(allowed)}, got {value!r}")
        if self.correction_gain is not None and not (
            math.isfinite(self.correction_gain) and 0.0 <= self.correction_gain <= 1.0
        ):
            raise InputError(f"correction gain: must be within [0, 1], got {self.correction_gain}")
        if not (
            is_real(self.success_threshold)
            and math.isfinite(self.success_threshold)
            and self.success_threshold >= 0
        ):
            raise InputError(
                f"success_threshold: must be a finite fraction >= 0, got {self.success_threshold!r}"
            )
        if self.correction_rounds < 1 or self.correction_samples < 1:
            raise InputError("correction rounds and samples: must be >= 1")
        if not (math.isfinite(self.max_speed) and self.max_speed > 0):
            raise InputError(f"max speed: must be positive, got {self.max_speed}")
        members = self.robots + self.obstacles
        side = self.fleet.side(members, self.spacing)
        # Random sequential adsorption jams at about 55 % of the area covered by the discs of
        # radius min_separation / 2; ask for at most 45 % so dart throwing finds a distribution.
        disc = math.pi * (self.fleet.min_separation / 2.0) ** 2
        capacity = int(0.45 * side * side / disc)
        if members > capacity:
            raise InputError(
                f"{self.robots} robots and {self.obstacles} obstacles do not fit a {side:.1f} m "
                f"square at least {self.fleet.min_separation} m apart (at most {capacity})"
            )
        if self.fleet.min_separation < 2.0 * self.radius:
            raise InputError("min separation: must be at least 2 x radius")

    @property
    def pattern(self) -> Any:
        """The pyramid's parameters as ``fleetform.plan.PyramidSpec`` (which validates them)."""
        from fleetform.plan import PyramidSpec

        return PyramidSpec(spacing=self.spacing, angle_deg=self.angle_deg)

    @property
    def theta_e(self) -> float:
        """The heading noises' reference angle, radians: ``noise.theta_e``, or phi_e when None."""
        if self.noise.theta_e is None:
            return math.radians(self.angle_deg)
        return float(self.noise.theta_e)

    def resolved_correction_gain(self) -> float:
        """The closed-loop correction's gain in its first round: ``correction_gain``, or when None
        the Kalman gain ``P / (P + R)`` of one averaged measurement (per axis, isotropic):

        * R, the averaged measurement's variance: one observation error has the mean square
          ``r^2 / 3`` (magnitude draw; ``r^2 / 2`` for the area draw) with r = distance noise x
          d_e, half of it per axis, divided by ``correction_samples``; plus the compass error's
          sideways share at d_e;
        * P, what the follower expects its offset from its parent to be off by before correcting:
          two walks' errors (distance uniform in +-trajectory x d_e, heading uniform in +-heading x
          theta_e over a walk of d_e: mean square a^2 / 3 each, half per axis; among obstacles
          the larger of that and the translation walks' noise) plus the
          localization's share of the pair's relative position (least squares over the complete
          pair graph of M members: the per-axis observation variance / M; the chain: two
          measurements, twice it).

        Later rounds use ``P <- (1 - k) P``. The walks' real lengths and directions are not used:
        with walking noise P is ten times R and the gain near 0.9; without it the gain falls to
        about a third (least squares, 10 robots), which keeps the correction from adding the
        measurement's noise to a walk that was already precise.
        """
        if self.correction_gain is not None:
            return float(self.correction_gain)
        noise = self.noise
        d_e = self.spacing
        r = noise.distance * d_e
        mean_sq = r * r / (3.0 if noise.distance_draw == "magnitude" else 2.0)
        compass = d_e * math.sin(math.radians(noise.orientation_deg))
        per_axis = mean_sq / 2.0 + compass * compass / 6.0
        R = per_axis / self.correction_samples

        def walk_var(distance: float, heading: float) -> float:
            # A walk of d_e: distance error uniform in +-distance x d_e, sideways error from a
            # heading error uniform in +-heading x theta_e; mean square a^2 / 3, half per axis.
            a = distance * d_e
            h = d_e * math.sin(heading * self.theta_e)
            return (a * a + h * h) / 6.0

        walk = walk_var(noise.trajectory, noise.heading)
        if self.obstacles:
            # Among obstacles a robot's last walk may be its translation walk.
            walk = max(walk, walk_var(noise.translation_distance, noise.translation_heading))
        members = self.robots + self.obstacles
        # (the robust map: nearly least squares' under the study's noise)
        loc = per_axis / members if self.method in ("lsq", "robust") else 2.0 * per_axis
        P = 2.0 * walk + loc
        return P / (P + R) if P + R > 0.0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-ready parameters (recorded in every summary, theta_e and the correction
        gain resolved)."""
        out = asdict(self)
        out["theta_e_rad"] = self.theta_e
        out["correction_gain_resolved"] = self.resolved_correction_gain()
        return out


def paper_noise(noise: NoiseModel, setting: str) -> NoiseModel:
    """``noise`` with the levels of the paper's ``setting`` (``PAPER_SETTINGS``: delta_d_ij,
    delta_d_i, delta_eta_i); its other fields (theta_e, the draw, ...) as they are."""
    if setting not in PAPER_SETTINGS:
        raise InputError(
            f"paper setting: must be one of {', '.join(PAPER_SETTINGS)}, got {setting!r}"
        )
    levels = PAPER_SETTINGS[setting]
    return replace(
        noise, distance=levels.distance, trajectory=levels.trajectory, heading=levels.heading
    )


def paper_configs(base: MissionConfig) -> Iterator[tuple[str, str, MissionConfig]]:
    """The paper's comparison (``fleetform montecarlo --paper``): ``(setting, method, config)``
    for every setting of ``PAPER_SETTINGS`` and method of ``PAPER_METHODS``. The setting fixes
    the three noise levels and the method its fields (localization, identification, strategy,
    schedule, loop); the rest of each config (fleet size, obstacles, theta_e, the draw, the
    correction, the obstacle procedure) comes from ``base``."""
    for setting in PAPER_SETTINGS:
        noise = paper_noise(base.noise, setting)
        for label, how in PAPER_METHODS.items():
            yield setting, label, replace(base, noise=noise, **how)
