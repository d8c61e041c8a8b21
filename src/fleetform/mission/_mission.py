"""The whole mission on real or simulated NAOs (Sections 4 and 5.2.2 (iii), Fig. 24).

Written once, on the :class:`fleetform.robot.Robot` protocol and a message bus, for every world::

    search      every robot scans with its forehead camera at theta = 0, turns 180 degrees under the
                visual compass and scans again (``fleetform.vision.search_neighbors``)
    exchange    every robot's report goes over the bus (one small message each, Section 4.1.2)
    localize    every robot runs the neighbour-check and the common frame on the messages it received
                (``fleetform.localize.localize``); all must agree. Robots in ``must_search`` search
                again from the same spot (their reports come back as rescans), then one steps aside
                and the whole fleet searches again, a bounded number of times
    plan        every robot plans the pyramid on its own (``fleetform.plan.plan_formation``) and
                publishes a digest of its plan; all digests must agree
    walk        every robot turns to its trajectory's heading and walks it in steps of <= 20 cm
                with the compass keeping it straight (``fleetform.control``), under the plan's
                schedule: synchronized (everyone together, equal step counts) or leader-first
    turn        every robot turns to the pyramid's orientation
    correct     beyond the paper (on by default): layer by layer from the front, each follower
                finds its parent with the camera where the pattern puts it, and walks once by the
                measured offset (``fleetform.control.correction_command``)

Robots that move at the same time move together: their controls are generators stepped in turn, one
motion each (a turn of <= 15 degrees or a step of <= 20 cm), so the world sees them where they are
at the same moment. A walk blocked at contact is counted, every robot is stopped, and the fleet
observes again and replans once from where it stands. Any other failure ends the mission safely:
every robot is told to stop and the result says which phase and which robot.

Ground truth (``truth``) and the simulated clock (``clock``) are optional hooks from the world; the
mission itself never uses them to decide anything, only to record the paths and measure the
errors. Without them (real robots) the errors are not measured and time is wall time.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fleetform.control import (
    ControlParams,
    Heading,
    correction_command,
    heading_of,
    rotate_to,
    walk_to,
)
from fleetform.errors import FleetformError, InputError
from fleetform.mission._bus import PLANS, REPORTS, RESCANS, Bus, InProcessBus
from fleetform.profile import FleetProfile, get_profile
from fleetform.robot import HEAD_YAW_LIMIT_DEG

if TYPE_CHECKING:
    from fleetform.control._kinematic import Motion
    from fleetform.localize import Localization, Report
    from fleetform.plan import Plan
    from fleetform.robot import Robot
    from fleetform.vision import Detection, Recognizer, SearchParams, Sighting

__all__ = [
    "MissionFailed",
    "MissionParams",
    "MissionResult",
    "Phase",
    "SavedFrame",
    "run_mission",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
#: (N, 3) true poses: x, y metres (world frame), theta radians counter-clockwise from north.
Truth = Callable[[], FloatArray]
#: Seconds on robot k's clock.
Clock = Callable[[int], float]
#: Progress: ("begin", the phase with what it is about to do as its summary) as a phase begins,
#: ("end", the phase as it happened) as it ends.
Progress = Callable[[str, "Phase"], None]

SCHEDULES = ("synchronized", "leader-first")
# Events one interleaved group of controls may take in all (a bound, never reached in practice:
# a rotation takes at most ControlParams.max_turn_steps turns).
_MAX_EVENTS = 200_000


class MissionFailed(FleetformError):
    """A mission that could not go on: names the phase and, where one is to blame, the robot."""

    def __init__(self, phase: str, message: str, robot: int | None = None) -> None:
        who = f"robot {robot}: " if robot is not None else ""
        super().__init__(f"{phase}: {who}{message}")
        self.phase = phase
        self.robot = robot
        self.what = message


@dataclass(frozen=True, slots=True)
class MissionParams:
    """How the mission runs (the fleet's numbers are in its ``FleetProfile``).

    Attributes
    ----------
    schedule : "synchronized" (fleetform's default) or "leader-first" (the paper's).
    closed_loop : each follower finds its parent with the camera and corrects once (default).
    strategy : the planner's assignment strategy.
    rescan_rounds : rounds of searching again from the same spot while the fleet is not ready.
    steps_aside : times one robot steps aside and the whole fleet searches again, after those.
    step_aside_m : length of a step aside, metres (None: half of d_e).
    replans : times the fleet observes again and replans after a walk blocked at contact.
    correction_samples : pictures a follower takes of its parent (head yaws a few degrees apart).
    correction_gain : fraction of the measured offset walked (1: all of it).
    correction_deadband_m : offsets shorter than this are not walked.
    parent_gate_m : a detection this close to where the parent should be is the parent (None:
        0.4 d_e).
    tolerance_m : a follower within this of where the pattern puts it, relative to its parent,
        is in place (None: d_e / 8, the paper's +-0.1 m at d_e = 0.8 m).
    control : the kinematic control's gains and steps.
    search : the neighbour search's parameters (None: the defaults).
    frames_per_robot : pictures of the first search kept for the output (those with detections).
    """

    schedule: str = "synchronized"
    closed_loop: bool = True
    strategy: str = "auto"
    rescan_rounds: int = 2
    steps_aside: int = 1
    step_aside_m: float | None = None
    replans: int = 1
    correction_samples: int = 3
    correction_gain: float = 1.0
    correction_deadband_m: float = 0.02
    parent_gate_m: float | None = None
    tolerance_m: float | None = None
    control: ControlParams = field(default_factory=ControlParams)
    search: SearchParams | None = None
    frames_per_robot: int = 8

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise InputError(
                f"schedule: must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}"
            )
        for name in ("rescan_rounds", "steps_aside", "replans", "frames_per_robot"):
            if getattr(self, name) < 0:
                raise InputError(f"mission: {name} must be >= 0")
        if self.correction_samples < 1:
            raise InputError("mission: correction_samples must be at least 1")
        if not 0.0 <= self.correction_gain <= 1.0:
            raise InputError("mission: correction_gain must be within [0, 1]")

    def tolerance(self, profile: FleetProfile) -> float:
        return profile.spacing / 8.0 if self.tolerance_m is None else self.tolerance_m

    def to_json(self) -> dict[str, Any]:
        return {
            "schedule": self.schedule,
            "closed_loop": self.closed_loop,
            "strategy": self.strategy,
            "rescan_rounds": self.rescan_rounds,
            "steps_aside": self.steps_aside,
            "replans": self.replans,
            "correction_samples": self.correction_samples,
            "correction_gain": self.correction_gain,
        }


@dataclass
class Phase:
    """One phase as it happened: simulated (or wall) seconds, what happened, what failed."""

    name: str
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    summary: str = ""
    failures: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "sim_seconds": round(self.sim_seconds, 3),
            "wall_seconds": round(self.wall_seconds, 3),
            "summary": self.summary,
            "failures": self.failures,
        }


@dataclass(frozen=True)
class SavedFrame:
    """One picture of the first search: whose, at which head yaw and orientation, what was seen."""

    robot: int
    head_yaw_deg: float
    orientation_deg: float
    image: NDArray[np.uint8]
    detections: list[dict[str, Any]]

    @property
    def name(self) -> str:
        return (
            f"robot{self.robot}_theta{round(self.orientation_deg) % 360:03d}"
            f"_yaw{self.head_yaw_deg:+04.0f}"
        )


@dataclass
class MissionResult:
    """Everything one mission produced.

    Attributes
    ----------
    success : the mission ended with every follower within the tolerance, no contact, no failure.
    failure : None, or why it ended ("phase: robot k: what").
    phases : the phases in order.
    reports, rescans : the last round's messages (``fleetform.localize.Report``).
    localization, plan : what the robots agreed on (None if they never got there).
    errors : one per follower: robot, parent, error_m (metres; needs ground truth).
    contacts : walks stopped at contact: robot, other (or None), phase, t, x, y.
    paths : per robot, [t, x, y, theta_deg] samples of its true path (needs ground truth).
    frames : pictures of the first search with detections.
    """

    success: bool
    failure: str | None
    robots: int
    profile: FleetProfile
    params: MissionParams
    phases: list[Phase]
    reports: list[Report]
    rescans: list[Report]
    localization: Localization | None
    plan: Plan | None
    errors: list[dict[str, Any]]
    contacts: list[dict[str, Any]]
    paths: list[list[list[float]]] | None
    common_to_world: list[float] | None
    frames: list[SavedFrame]
    sim_seconds: float
    wall_seconds: float
    bus_bytes: int = 0
    bus_messages: int = 0

    @property
    def max_error_m(self) -> float | None:
        return max((e["error_m"] for e in self.errors), default=None)

    @property
    def median_error_m(self) -> float | None:
        if not self.errors:
            return None
        return float(np.median([e["error_m"] for e in self.errors]))

    def to_json(self, *, seed: int | None = None) -> dict[str, Any]:
        """The mission record (``mission.json``)."""
        from fleetform.plan import plan_to_json

        truth = None
        if self.paths is not None:
            truth = {
                "start": [p[0][1:] for p in self.paths],
                "final": [p[-1][1:] for p in self.paths],
                "paths": self.paths,
                "common_to_world": self.common_to_world,
            }
        loc = self.localization
        return {
            "success": self.success,
            "failure": self.failure,
            "robots": self.robots,
            "seed": seed,
            "profile": self.profile.to_json(),
            "mission": self.params.to_json(),
            "phases": [p.to_json() for p in self.phases],
            "reports": [r.to_json() for r in self.reports],
            "rescans": [r.to_json() for r in self.rescans],
            "common_frame_robot": None if loc is None else int(loc.common_frame_robot),
            "plan": None if self.plan is None else plan_to_json(self.plan),
            "errors": self.errors,
            "max_error_m": _round(self.max_error_m),
            "median_error_m": _round(self.median_error_m),
            "tolerance_m": self.params.tolerance(self.profile),
            "contacts": len(self.contacts),
            "contact_events": self.contacts,
            "truth": truth,
            "bus": {"messages": self.bus_messages, "bytes": self.bus_bytes},
            "sim_seconds": round(self.sim_seconds, 3),
            "wall_seconds": round(self.wall_seconds, 3),
        }


def _round(value: float | None, digits: int = 4) -> float | None:
    return None if value is None else round(float(value), digits)


def _wrap_deg(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


class _Mission:
    """The mission's state while it runs; ``run_mission`` is its front door."""

    def __init__(
        self,
        robots: Sequence[Robot],
        profile: FleetProfile,
        params: MissionParams,
        bus: Bus,
        truth: Truth | None,
        clock: Clock | None,
        progress: Progress | None,
        body_radius: float,
    ) -> None:
        from fleetform.vision import Recognizer, SearchParams

        self.robots = list(robots)
        self.n = len(self.robots)
        self.profile = profile
        self.params = params
        self.bus = bus
        self.truth = truth
        self.clock = clock
        self.progress = progress
        self.body_radius = body_radius
        self.search_params = params.search or SearchParams()
        self.recognizer: Recognizer = Recognizer()
        self.headings = [Heading(r, 0.0) for r in self.robots]
        self.phases: list[Phase] = []
        self.contacts: list[dict[str, Any]] = []
        self.frames: list[SavedFrame] = []
        self.reports: list[Report] = []
        self.rescans: list[Report] = []
        self.localization: Localization | None = None
        self.plan: Plan | None = None
        self.t_wall0 = time.perf_counter()
        self.t_mission = 0.0
        self.paths: list[list[list[float]]] | None = None
        if truth is not None:
            poses = truth()
            self.paths = [[[0.0, *self._pose_row(poses[i])]] for i in range(self.n)]
        self.poses_at_fix: FloatArray | None = None
        self._phase: Phase | None = None
        self._phase_clock0 = [0.0] * self.n
        self._waited = [0.0] * self.n
        self._phase_wall0 = 0.0

    # -- bookkeeping ----------------------------------------------------------------------------
    @staticmethod
    def _pose_row(pose: FloatArray) -> list[float]:
        return [
            round(float(pose[0]), 5),
            round(float(pose[1]), 5),
            round(math.degrees(math.atan2(math.sin(pose[2]), math.cos(pose[2]))), 3),
        ]

    def _robot_clock(self, i: int) -> float:
        if self.clock is not None:
            return self.clock(i)
        return time.perf_counter() - self.t_wall0

    def _now(self, i: int) -> float:
        """Mission time of robot i: the phase's start, plus its own clock since then, plus what it
        waited for others (a leader walking first, a layer in front correcting)."""
        return self.t_mission + self._robot_clock(i) - self._phase_clock0[i] + self._waited[i]

    def wait_for_everyone(self, who: Sequence[int]) -> None:
        """Robots ``who`` start what comes next when every robot has done what it was doing."""
        t = max(self._now(k) for k in range(self.n))
        for i in who:
            self._waited[i] += t - self._now(i)

    def begin(self, name: str, what: str) -> Phase:
        self.end()
        phase = Phase(name)
        self._phase = phase
        self._phase_clock0 = [self._robot_clock(i) for i in range(self.n)]
        self._waited = [0.0] * self.n
        self._phase_wall0 = time.perf_counter()
        if self.progress is not None:
            self.progress("begin", Phase(name, summary=what))
        log.info("mission phase %s: %s", name, what)
        return phase

    def end(self) -> None:
        phase = self._phase
        if phase is None:
            return
        deltas = [
            self._robot_clock(i) - self._phase_clock0[i] + self._waited[i] for i in range(self.n)
        ]
        phase.sim_seconds = max(deltas, default=0.0)
        phase.wall_seconds = time.perf_counter() - self._phase_wall0
        self.t_mission += phase.sim_seconds
        self.phases.append(phase)
        self._phase = None
        if self.progress is not None:
            self.progress("end", phase)

    def note(self, robot: int | None, what: str) -> None:
        assert self._phase is not None
        self._phase.failures.append({"robot": robot, "what": what})

    def sample(self, i: int) -> None:
        if self.truth is None or self.paths is None:
            return
        pose = self.truth()[i]
        self.paths[i].append([round(self._now(i), 3), *self._pose_row(pose)])

    # -- running controls together --------------------------------------------------------------
    def together(self, motions: dict[int, Motion[Any]]) -> dict[int, Any]:
        """Step the controls in turn, one motion each; those that reach a walking step wait until
        every one still moving has reached its own, then all take it together."""
        active = dict(motions)
        held: set[int] = set()
        out: dict[int, Any] = {}
        for _ in range(_MAX_EVENTS):
            if not active:
                return out
            for i in list(active):
                if i in held:
                    continue
                try:
                    event = next(active[i])
                except StopIteration as stop:
                    out[i] = stop.value
                    del active[i]
                    continue
                if event == "ready":
                    held.add(i)
                else:
                    self.sample(i)
            if held and held >= set(active):
                held.clear()
        raise MissionFailed(self._phase.name if self._phase else "?", "controls did not end")

    def _blocked(self, i: int, outcome: Any) -> bool:
        if not getattr(outcome, "blocked", False):
            return False
        event: dict[str, Any] = {
            "robot": i,
            "other": None,
            "phase": self._phase.name if self._phase else "",
            "t": round(self._now(i), 3),
        }
        if self.truth is not None:
            poses = self.truth()
            d = np.hypot(*(poses[:, :2] - poses[i, :2]).T)
            d[i] = np.inf
            j = int(np.argmin(d)) if self.n > 1 else -1
            event["x"], event["y"] = round(float(poses[i, 0]), 4), round(float(poses[i, 1]), 4)
            if j >= 0 and d[j] <= 2.0 * self.body_radius + 0.01:
                event["other"] = j
        self.contacts.append(event)
        other = f" (contact with robot {event['other']})" if event["other"] is not None else ""
        self.note(i, f"walk blocked{other}")
        return True

    def stop_all(self) -> None:
        for robot in self.robots:
            try:
                robot.stop()
            except Exception as exc:  # noqa: BLE001 - stopping must reach every robot
                log.warning("could not stop a robot: %s", exc)

    # -- the steps ------------------------------------------------------------------------------
    def search(self, who: Sequence[int], *, first: bool) -> dict[int, list[Any]]:
        """Each robot in ``who`` searches from where it stands; returns its observations."""
        from fleetform.vision import search_neighbors

        out: dict[int, list[Any]] = {}
        far = self.profile.sensing_range * 1.1
        for i in who:
            sink = self._frame_sink(i) if first else None
            result = search_neighbors(
                self.robots[i],
                recognizer=self.recognizer,
                params=self.search_params,
                orientation_deg=self.headings[i].orientation_deg,
                frame_sink=sink,
            )
            self.headings[i].orientation_deg = result.orientation_deg
            self.headings[i].forget_picture()
            refused = sum(1 for r in result.turn if not r.accepted)
            if refused:
                flags = sorted({f for r in result.turn for f in r.flags})
                self.note(
                    i,
                    f"compass refused {refused} of {len(result.turn)} turn steps "
                    f"({', '.join(flags)}); the inertial unit stood in",
                )
            # Beyond the D-base's range the distance model extrapolates: not a measurement.
            kept = [o for o in result.observations if o.distance_m <= far]
            out[i] = kept
            self.sample(i)
            if not kept:
                self.note(i, "sees nobody")
        return out

    def _frame_sink(self, i: int) -> Any:
        cap = self.params.frames_per_robot

        def sink(
            image: NDArray[np.uint8],
            detections: list[Detection],
            sightings: list[Sighting],
            yaw: float,
            orientation: float,
        ) -> None:
            if not detections or sum(f.robot == i for f in self.frames) >= cap:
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
            self.frames.append(SavedFrame(i, yaw, orientation, image.copy(), dets))

        return sink

    def exchange(self, topic: str, reports: dict[int, Report]) -> None:
        for i, report in sorted(reports.items()):
            self.bus.publish(topic, i, report.to_json())

    def received(self, topic: str, receiver: int) -> list[Report]:
        """What robot ``receiver`` got on ``topic``: the latest message of each sender, parsed."""
        from fleetform.localize import parse_reports

        latest: dict[int, dict[str, Any]] = {}
        for msg in self.bus.receive(topic, receiver):
            if msg.payload.get("id") != msg.sender:
                raise MissionFailed(
                    "exchange",
                    f"a message claims to be from robot {msg.payload.get('id')}",
                    robot=msg.sender,
                )
            latest[msg.sender] = msg.payload
        if not latest:
            return []
        return parse_reports(
            [latest[k] for k in sorted(latest)], sensing_range=self.profile.sensing_range * 1.2
        )

    def localize_all(self) -> Localization:
        """Every robot localizes the fleet from what it received; all must agree."""
        from fleetform.localize import localize

        results: list[Localization] = []
        for i in range(self.n):
            reports = self.received(REPORTS, i)
            if len(reports) != self.n:
                got = sorted(r.id for r in reports)
                missing = sorted(set(range(self.n)) - set(got))
                raise MissionFailed("exchange", f"no report from robot(s) {missing}", robot=i)
            rescans = self.received(RESCANS, i) if self.rescans else []
            results.append(
                localize(
                    reports,
                    epsilon=self.profile.epsilon,
                    sensing_range=self.profile.sensing_range,
                    noise=self.profile.noise_bounds(),
                    rescans=rescans,
                )
            )
        first = results[0]
        key = _localization_key(first)
        for i, other in enumerate(results[1:], start=1):
            if _localization_key(other) != key:
                raise MissionFailed("localize", "its identification differs from robot 0's", i)
        return first

    def observe_until_ready(self, *, first: bool) -> Localization:
        """Search, exchange, localize; search again and step aside while the fleet is not ready."""
        from fleetform.localize import report_from_observations, step_aside

        phase = self.begin("search", f"{self.n} robots scan with their cameras")
        observations = self.search(range(self.n), first=first)
        phase.summary = (
            f"{sum(len(v) for v in observations.values())} detections "
            f"({', '.join(f'{i}: {len(v)}' for i, v in sorted(observations.items()))})"
        )
        phase = self.begin("exchange", "reports over the bus")
        self.bus.clear(REPORTS)
        self.bus.clear(RESCANS)
        self.reports = [report_from_observations(i, observations[i]) for i in range(self.n)]
        self.rescans = []
        self.exchange(REPORTS, {r.id: r for r in self.reports})
        phase.summary = f"{self.n} reports, one message each"
        rounds = steps = 0
        while True:
            phase = self.begin("localize", "neighbour-check and common frame on every robot")
            loc = self.localize_all()
            if loc.ready:
                if self.truth is not None:
                    self.poses_at_fix = self.truth()
                phase.summary = (
                    f"ready: {len(loc.pairs)} neighbour pairs, common frame of robot "
                    f"{loc.common_frame_robot}"
                    + (f", {len(self.rescans)} rescans" if self.rescans else "")
                )
                return loc
            why = _not_ready(loc)
            for r in loc.must_search:
                self.note(int(r), f"must search again ({why})")
            if rounds < self.params.rescan_rounds:
                rounds += 1
                who = [int(r) for r in loc.must_search]
                phase.summary = f"not ready ({why}): robots {who} search again"
                self.begin("search", f"robots {who} search again from the same spot")
                again = self.search(who, first=False)
                fresh: dict[int, Report] = {}
                more: dict[int, Report] = {}
                for i in who:
                    report = report_from_observations(i, again[i])
                    if self.reports[i].count == 0:
                        # Nothing to match a rescan with: the new search is its first report.
                        self.reports[i] = report
                        fresh[i] = report
                    else:
                        self.rescans.append(report)
                        more[i] = report
                self.begin("exchange", "reports of the searches made again")
                self.exchange(REPORTS, fresh)
                self.exchange(RESCANS, more)
                continue
            if steps < self.params.steps_aside:
                step = step_aside(
                    loc,
                    self.reports,
                    step=self.params.step_aside_m or 0.5 * self.profile.spacing,
                    clearance=2.0 * self.profile.radius + 0.1,
                    sensing_range=self.profile.sensing_range,
                    margin=0.2,
                )
                if step is not None:
                    steps += 1
                    robot, vector = step
                    phase.summary = f"not ready ({why}): robot {robot} steps aside"
                    self.begin("step-aside", f"robot {robot} steps aside, everyone searches again")
                    outcome = self.together(
                        {
                            robot: walk_to(
                                self.headings[robot],
                                math.degrees(heading_of(vector)),
                                float(np.hypot(*vector)),
                                self.params.control,
                            )
                        }
                    )
                    if self._blocked(robot, outcome[robot]):
                        raise MissionFailed("step-aside", "walk blocked", robot)
                    return self.observe_until_ready(first=False)
            phase.summary = f"not ready: {why}"
            try:
                loc.positions  # noqa: B018 - raises the localization's own explanation
            except FleetformError as exc:
                raise MissionFailed("localize", str(exc)) from None
            raise MissionFailed("localize", why)

    def plan_all(self, loc: Localization) -> Plan:
        """Every robot plans from the common frame; the digests they publish must agree."""
        from fleetform.plan import PlanSafetyWarning, plan_formation, plan_to_json

        phase = self.begin("plan", "every robot plans the pyramid")
        positions = loc.positions
        plans: list[Plan] = []
        unsafe = False
        self.bus.clear(PLANS)
        for i in range(self.n):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", PlanSafetyWarning)
                try:
                    plan = plan_formation(
                        positions,
                        spacing=self.profile.spacing,
                        angle_deg=self.profile.angle_deg,
                        radius=self.profile.radius,
                        strategy=self.params.strategy,
                        max_speed=self.profile.max_speed,
                        schedule=self.params.schedule,
                    )
                except InputError as exc:
                    raise MissionFailed("plan", str(exc), robot=i) from None
            unsafe |= any(issubclass(w.category, PlanSafetyWarning) for w in caught)
            data = plan_to_json(plan)
            data.get("stats", {}).pop("plan_seconds", None)
            digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
            self.bus.publish(PLANS, i, {"id": i, "digest": digest})
            plans.append(plan)
        for i in range(self.n):
            digests = {m.sender: m.payload["digest"] for m in self.bus.receive(PLANS, i)}
            if len(set(digests.values())) != 1:
                odd = sorted(k for k, v in digests.items() if v != digests.get(i))
                raise MissionFailed("plan", f"plans differ: robots {odd} planned otherwise", i)
        plan = plans[0]
        phase.summary = (
            f"{plan.strategy}, {plan.schedule}, leader robot {plan.leader}, "
            f"total {plan.stats.total_distance:.2f} m, clearance {plan.stats.min_clearance:.2f} m"
        )
        if unsafe:
            self.note(None, "the plan comes closer than 2 x radius (walked anyway, watched)")
        return plan

    def walk(self, plan: Plan) -> bool:
        """Every robot walks its trajectory under the plan's schedule; False if one was blocked."""
        phase = self.begin("walk", f"trajectories, {plan.schedule}")
        trajectories = {int(t.robot): t for t in plan.trajectories}
        groups: dict[float, list[int]] = {}
        for i, t in trajectories.items():
            groups.setdefault(round(float(t.start_time), 6), []).append(i)
        step = self.params.control.walk_step_m
        blocked = False
        for start in sorted(groups):
            members = groups[start]
            self.wait_for_everyone(members)
            longest = max(float(trajectories[i].distance) for i in members)
            k = math.ceil(longest / step - 1e-9) if longest > 0 else 0
            outcomes = self.together(
                {
                    i: walk_to(
                        self.headings[i],
                        math.degrees(float(trajectories[i].heading)),
                        float(trajectories[i].distance),
                        self.params.control,
                        steps=k,
                    )
                    for i in members
                }
            )
            for i, outcome in sorted(outcomes.items()):
                blocked |= self._blocked(i, outcome)
                if not outcome.converged:
                    self.note(i, "a heading correction did not converge")
            if blocked:
                break
        phase.summary = f"{len(trajectories)} robots walked" + (" (blocked)" if blocked else "")
        return not blocked

    def turn(self, plan: Plan) -> None:
        phase = self.begin("turn", "every robot turns to the pyramid's orientation")
        target = self.pyramid_deg(plan)
        phase.summary = f"to {target:.1f} deg (the pyramid's orientation)"
        outcomes = self.together(
            {i: rotate_to(self.headings[i], target, self.params.control) for i in range(self.n)}
        )
        for i, outcome in sorted(outcomes.items()):
            if not outcome.converged:
                self.note(i, f"turn ended {outcome.error_deg:+.1f} deg off")

    @staticmethod
    def pyramid_deg(plan: Plan) -> float:
        beta = float(plan.frame.beta)
        return math.degrees(heading_of(np.array([math.cos(beta), math.sin(beta)])))

    def correct(self, plan: Plan) -> None:
        """Layer by layer, each follower measures its parent and walks once by the offset."""
        from fleetform.vision import look

        phase = self.begin("correct", "followers find their parents and correct once")
        slots = np.asarray(plan.slots, dtype=np.float64)
        assignment = np.asarray(plan.assignment, dtype=np.int64)
        robot_in_slot = {int(s): i for i, s in enumerate(assignment)}
        layer = np.asarray(plan.layer, dtype=np.int64)
        gate = self.params.parent_gate_m or 0.4 * self.profile.spacing
        target = self.pyramid_deg(plan)
        walked = found = 0
        half = self.params.correction_samples // 2
        for depth in range(1, int(layer.max(initial=0)) + 1):
            self.wait_for_everyone([i for i in range(self.n) if layer[int(assignment[i])] == depth])
            motions: dict[int, Motion[Any]] = {}
            for i in range(self.n):
                s = int(assignment[i])
                if layer[s] != depth:
                    continue
                parent = int(plan.parent[s])
                j = robot_in_slot.get(parent)
                if j is None:
                    continue
                desired = slots[parent] - slots[s]
                orientation = self.headings[i].orientation_deg
                yaw = _wrap_deg(math.degrees(heading_of(desired)) - orientation)
                if abs(yaw) > HEAD_YAW_LIMIT_DEG - 10.0:
                    self.note(i, f"its parent {j} is behind it ({yaw:+.0f} deg): not corrected")
                    continue
                yaws = [yaw + 6.0 * (k - half) for k in range(self.params.correction_samples)]
                sightings = look(
                    self.robots[i],
                    yaws,
                    orientation,
                    recognizer=self.recognizer,
                    params=self.search_params,
                )
                self.robots[i].set_head_yaw(0.0)
                self.headings[i].forget_picture()
                measured = _nearest(sightings, desired, gate, len(yaws))
                if measured is None:
                    self.note(i, f"cannot find its parent {j} with the camera: not corrected")
                    continue
                found += 1
                cmd = correction_command(
                    measured,
                    desired,
                    math.radians(orientation),
                    deadband=self.params.correction_deadband_m,
                    gain=self.params.correction_gain,
                )
                if cmd is None:
                    continue
                motions[i] = _walk_then_turn(
                    self.headings[i], math.degrees(cmd.heading), cmd.walk, target, self.params
                )
            outcomes = self.together(motions)
            for i, outcome in sorted(outcomes.items()):
                walked += 1
                self._blocked(i, outcome)
        phase.summary = f"{found} followers found their parents, {walked} corrected"

    def errors(self, plan: Plan) -> list[dict[str, Any]]:
        if self.truth is None:
            return []
        final = self.truth()[:, :2]
        slots = np.asarray(plan.slots, dtype=np.float64)
        assignment = np.asarray(plan.assignment, dtype=np.int64)
        robot_in_slot = {int(s): i for i, s in enumerate(assignment)}
        out = []
        for i in range(self.n):
            s = int(assignment[i])
            parent = int(plan.parent[s])
            j = robot_in_slot.get(parent)
            if j is None:
                continue
            offset = (final[i] - final[j]) - (slots[s] - slots[parent])
            out.append({"robot": i, "parent": j, "error_m": round(float(np.hypot(*offset)), 4)})
        return out


def _walk_then_turn(
    heading: Heading, heading_deg: float, walk_m: float, target_deg: float, params: MissionParams
) -> Motion[Any]:
    outcome = yield from walk_to(heading, heading_deg, walk_m, params.control)
    if not outcome.blocked:
        yield from rotate_to(heading, target_deg, params.control)
    return outcome


def _nearest(
    sightings: list[Sighting], desired: FloatArray, gate: float, frames: int
) -> FloatArray | None:
    """The mean of the sightings nearest to ``desired`` (fixed frame), one per picture at most."""
    by_frame: dict[float, tuple[float, FloatArray]] = {}
    for s in sightings:
        p = np.array(s.p_fixed())
        d = float(np.hypot(*(p - desired)))
        if d <= gate and (s.head_yaw_deg not in by_frame or d < by_frame[s.head_yaw_deg][0]):
            by_frame[s.head_yaw_deg] = (d, p)
    if not by_frame:
        return None
    return np.mean([p for _d, p in by_frame.values()], axis=0)


def _localization_key(loc: Localization) -> tuple[Any, ...]:
    return (
        tuple(int(v) for v in loc.ids),
        loc.neighbor_ids,
        int(loc.common_frame_robot),
        np.round(loc.partial_positions(), 6).tobytes(),
        loc.ready,
    )


def _not_ready(loc: Localization) -> str:
    if loc.disagreements:
        return f"the identification disagrees with its map in {loc.disagreements} place(s)"
    lonely = [c[0] for c in loc.components if len(c) == 1]
    if lonely:
        return f"robot(s) {lonely} have no identified neighbour"
    if len(loc.components) > 1:
        pieces = " ".join("{" + ",".join(map(str, c)) + "}" for c in loc.components)
        return f"the fleet is in {len(loc.components)} pieces {pieces}"
    if loc.ambiguous:
        return f"{len(loc.ambiguous)} detection(s) fit two identifications"
    return "robots must search again"


def run_mission(
    robots: Sequence[Robot],
    *,
    profile: FleetProfile | str = "nao",
    params: MissionParams | None = None,
    bus: Bus | None = None,
    truth: Truth | None = None,
    clock: Clock | None = None,
    progress: Progress | None = None,
    body_radius: float = 0.15,
) -> MissionResult:
    """Run the whole mission with ``robots`` (robot k has id k), all facing the same way.

    Parameters
    ----------
    robots : sequence of Robot, at least two, standing where they start and facing north (their
        common initial orientation, Section 5.2.2 (iii) step 1).
    profile : FleetProfile or a built-in profile's name.
    params : MissionParams (defaults: synchronized schedule, closed loop).
    bus : the message bus (default: a new in-process bus).
    truth, clock : hooks of a simulated world: true poses, (N, 3) metres and radians, and robot
        k's simulated clock in seconds. Only recorded, never used to decide.
    progress : called with ("begin", phase) as each phase begins (its summary says what it is
        about to do) and ("end", phase) as it ends.
    body_radius : a robot's body radius, metres (to name the robot a blocked walk touched).

    Returns
    -------
    MissionResult; a failed mission returns one too, with ``failure`` set, after every robot was
    told to stop. Programming errors and Ctrl-C still propagate, after the stop.
    """
    prof = get_profile(profile) if isinstance(profile, str) else profile
    p = params or MissionParams()
    if len(robots) < 2:
        raise InputError(f"a mission needs at least 2 robots, got {len(robots)}")
    m = _Mission(robots, prof, p, bus or InProcessBus(), truth, clock, progress, body_radius)
    failure: str | None = None
    try:
        for attempt in range(p.replans + 1):
            m.localization = m.observe_until_ready(first=attempt == 0)
            m.plan = m.plan_all(m.localization)
            if m.walk(m.plan):
                break
            m.stop_all()
            if attempt == p.replans:
                raise MissionFailed("walk", "walks blocked at contact and no replan left")
        assert m.plan is not None
        m.turn(m.plan)
        if p.closed_loop:
            m.correct(m.plan)
        m.end()
    except MissionFailed as exc:
        failure = str(exc)
        if m._phase is not None:
            m.note(exc.robot, exc.what)
        m.end()
        m.stop_all()
    except FleetformError as exc:
        phase = m._phase.name if m._phase else "mission"
        failure = f"{phase}: {exc}"
        if m._phase is not None:
            m.note(None, str(exc))
        m.end()
        m.stop_all()
    except BaseException:
        m.stop_all()
        raise
    errors = m.errors(m.plan) if (m.plan is not None and failure is None) else []
    tol = p.tolerance(prof)
    success = (
        failure is None
        and not m.contacts
        and (m.truth is None or (bool(errors) and all(e["error_m"] <= tol for e in errors)))
    )
    common_to_world = None
    if m.poses_at_fix is not None and m.localization is not None:
        c = int(m.localization.common_frame_robot)
        rows = [int(v) for v in m.localization.ids]
        at = m.poses_at_fix[c, :2] - m.localization.partial_positions()[rows.index(c)]
        common_to_world = [round(float(v), 5) for v in at]
    bus_obj = m.bus
    return MissionResult(
        success=success,
        failure=failure,
        robots=m.n,
        profile=prof,
        params=p,
        phases=m.phases,
        reports=m.reports,
        rescans=m.rescans,
        localization=m.localization,
        plan=m.plan,
        errors=errors,
        contacts=m.contacts,
        paths=m.paths,
        common_to_world=common_to_world,
        frames=m.frames,
        sim_seconds=m.t_mission,
        wall_seconds=time.perf_counter() - m.t_wall0,
        bus_bytes=int(getattr(bus_obj, "sent_bytes", 0)),
        bus_messages=int(getattr(bus_obj, "sent_messages", 0)),
    )
