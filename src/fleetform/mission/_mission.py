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

The mission decides; a :class:`fleetform.mission.Fleet` carries each step out in its world: robots
with cameras on the Robot protocol (:class:`RobotFleet`: simulated NAOs, real NAOs), or the 2D disc
world of the Monte-Carlo study with the paper's noise. A walk blocked at contact is counted, every
robot is stopped, and the fleet observes again and replans from where it stands. Any other failure
ends the mission safely: every robot is told to stop and the result says which phase and which
robot.

Ground truth and the simulated clock are optional hooks of a world; the mission never uses them to
decide anything, only to record the paths and measure the errors. Without them (real robots) the
errors are not measured and time is wall time.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
import reprlib
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fleetform._fields import check_fields, is_real
from fleetform._text import counted, listed
from fleetform.control import ControlParams, correction_command, displacement, heading_of
from fleetform.errors import FleetformError, InputError, interrupting_signal
from fleetform.geometry import rot2, wrap_angle
from fleetform.mission._bus import PLANS, REPORTS, RESCANS, Bus, InProcessBus, Message
from fleetform.mission._fleet import (
    Clock,
    Context,
    Fleet,
    Moved,
    RobotFailed,
    RobotFleet,
    SavedFrame,
    Truth,
)
from fleetform.profile import FleetProfile, check_body_radius, check_camera_range, get_profile
from fleetform.robot import BODY_RADIUS_M, CAMERA_NEAR_M, CAMERA_RANGE_M

if TYPE_CHECKING:
    from fleetform.localize import Localization, NoiseBounds, Report
    from fleetform.plan import Plan, Schedule, Strategy
    from fleetform.robot import Robot
    from fleetform.vision import Recognizer, SearchParams

__all__ = [
    "LocalizeSettings",
    "MissionFailed",
    "MissionParams",
    "MissionResult",
    "Phase",
    "interrupted_result",
    "run_mission",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
#: Progress: ("begin", the phase with what it is about to do as its summary) as a phase begins,
#: ("end", the phase as it happened) as it ends.
Progress = Callable[[str, "Phase"], None]

_WHAT = {REPORTS: "report", RESCANS: "search made again", PLANS: "plan digest"}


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
    leader_first_fallback : a leader-first plan that comes closer than 2 x radius is walked
        synchronized when that keeps clear (a note says so); False walks it as planned (the 2D
        study, which compares the schedules).
    closed_loop : each follower finds its parent with the camera and corrects once (default).
    strategy : the planner's assignment strategy.
    rescan_rounds : rounds of searching again from the same spot while the fleet is not ready.
    steps_aside : times one robot steps aside and the whole fleet searches again, after those,
        per observation (a row of n evenly spaced robots needs about n / 3: each step settles the twins of three
        inner robots).
    step_aside_m : length of a step aside, metres (None: half of d_e).
    replans : times the fleet observes again and replans after a walk blocked at contact.
    correction_samples : measurements a follower averages of its parent (with a camera: pictures
        at head yaws a few degrees apart).
    correction_gain : fraction of the measured offset walked (1: all of it).
    correction_rounds : rounds of corrections, each layer by layer from the front.
    correction_gain_decay : after each round the gain becomes k / (1 + k) (the next round's
        Kalman gain when this round's was the prior's, ``MissionConfig`` of the 2D study).
    correction_deadband_m : offsets shorter than this are not walked.
    parent_gate_m : a detection this close to where the parent should be is the parent (None:
        0.4 d_e).
    tolerance_m : a follower within this of where the pattern puts it, relative to its parent,
        is in place (None: d_e / 8, the paper's +-0.1 m at d_e = 0.8 m).
    control : the kinematic control's gains and steps.
    search : the neighbour search's parameters (None: the defaults).
    frames_per_robot : pictures of the first search kept for the output (those with detections).
    """

    schedule: Schedule = "synchronized"
    leader_first_fallback: bool = True
    closed_loop: bool = True
    strategy: Strategy = "auto"
    rescan_rounds: int = 2
    steps_aside: int = 3
    step_aside_m: float | None = None
    replans: int = 1
    correction_samples: int = 3
    correction_gain: float = 1.0
    correction_rounds: int = 1
    correction_gain_decay: bool = False
    correction_deadband_m: float = 0.02
    parent_gate_m: float | None = None
    tolerance_m: float | None = None
    control: ControlParams = field(default_factory=ControlParams)
    search: SearchParams | None = None
    frames_per_robot: int = 8

    def __post_init__(self) -> None:
        from fleetform.plan import SCHEDULES, STRATEGIES

        for name, value, allowed in (
            ("schedule", self.schedule, SCHEDULES),
            ("strategy", self.strategy, STRATEGIES),
        ):
            if value not in allowed:
                raise InputError(f"{name}: must be one of {', '.join(allowed)}, got {value!r}")
        check_fields(
            "mission",
            self,
            flags=("leader_first_fallback", "closed_loop", "correction_gain_decay"),
            counts=(
                "rescan_rounds",
                "steps_aside",
                "replans",
                "correction_samples",
                "correction_rounds",
                "frames_per_robot",
            ),  # fmt: skip
            kinds={"control": ControlParams},
        )
        if self.search is not None:
            from fleetform.vision import SearchParams

            check_fields("mission", self, kinds={"search": SearchParams})
        if not is_real(self.correction_gain):
            raise InputError(
                f"mission: correction_gain must be a number, got {self.correction_gain!r}"
            )
        for name in ("rescan_rounds", "steps_aside", "replans", "frames_per_robot"):
            if getattr(self, name) < 0:
                raise InputError(f"mission: {name} must be >= 0")
        if self.correction_samples < 1 or self.correction_rounds < 1:
            raise InputError("mission: correction_samples and correction_rounds must be >= 1")
        if not 0.0 <= self.correction_gain <= 1.0:  # (NaN fails both)
            raise InputError("mission: correction_gain must be within [0, 1]")
        # Lengths: a NaN tolerance was taken, then the mission's end found no follower beyond it
        # and none within it (IndexError).
        for name, low, positive in (
            ("step_aside_m", 0.0, True),
            ("parent_gate_m", 0.0, True),
            ("tolerance_m", 0.0, True),
            ("correction_deadband_m", 0.0, False),
        ):
            value = getattr(self, name)
            if value is None and name != "correction_deadband_m":
                continue
            if not is_real(value):
                raise InputError(f"mission: {name} must be a number of metres, got {value!r}")
            if not math.isfinite(value) or value < low or (positive and value == low):
                bound = "> 0" if positive else ">= 0"
                raise InputError(f"mission: {name} must be finite and {bound} m, got {value!r}")
            object.__setattr__(self, name, float(value))  # (frozen) a float in mission.json

    def tolerance(self, profile: FleetProfile) -> float:
        return profile.spacing / 8.0 if self.tolerance_m is None else self.tolerance_m

    def to_json(self) -> dict[str, Any]:
        return {
            "schedule": self.schedule,
            "leader_first_fallback": self.leader_first_fallback,
            "closed_loop": self.closed_loop,
            "strategy": self.strategy,
            "rescan_rounds": self.rescan_rounds,
            "steps_aside": self.steps_aside,
            "replans": self.replans,
            "correction_samples": self.correction_samples,
            "correction_gain": self.correction_gain,
            "correction_rounds": self.correction_rounds,
            "correction_gain_decay": self.correction_gain_decay,
            "correction_deadband_m": self.correction_deadband_m,
            "parent_gate_m": self.parent_gate_m,
            "step_aside_m": self.step_aside_m,
            "tolerance_m": self.tolerance_m,
            "control": asdict(self.control),
        }


@dataclass
class Phase:
    """One phase as it happened: simulated (or wall) seconds, what happened, and its notes: per
    robot (or None, the fleet) what did not go as planned, a failure or not (a compass refusal the
    inertial unit stood in for, a robot that must search again, a blocked walk, a follower off its
    place); the mission's ``failure`` says what ended it."""

    name: str
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    summary: str = ""
    notes: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "sim_seconds": round(self.sim_seconds, 3),
            "wall_seconds": round(self.wall_seconds, 3),
            "summary": self.summary,
            "notes": self.notes,
        }


@dataclass(frozen=True, slots=True)
class LocalizeSettings:
    """How every robot localizes the fleet (``fleetform.localize.localize``'s parameters).

    ``from_profile`` derives them from a fleet profile; a world whose robots see everyone (the 2D
    study) gives its own.
    """

    epsilon: float
    sensing_range: float | None
    noise: NoiseBounds | None
    method: str = "lsq"
    identification: str = "auto"

    def __post_init__(self) -> None:
        from fleetform.localize import IDENTIFICATIONS, METHODS

        for name, value, known in (
            ("method", self.method, METHODS),
            ("identification", self.identification, IDENTIFICATIONS),
        ):
            if value not in known:
                raise InputError(
                    f"LocalizeSettings: {name} must be one of {', '.join(known)}, got {value!r}"
                )

    @classmethod
    def from_profile(cls, profile: FleetProfile) -> LocalizeSettings:
        """The profile's epsilon, range and noise bounds, and the common frame by the robust
        method (``localize(method="robust")``): a camera's gross error (a box that took in
        another NAO's orange) moves the map little, where least squares put the leader 0.35 m
        off its place and the followers could not find it."""
        return cls(profile.epsilon, profile.sensing_range, profile.noise_bounds(), method="robust")


@dataclass
class MissionResult:
    """Everything one mission produced.

    Attributes
    ----------
    success : the mission ended with every follower within the tolerance, no contact, no failure.
    failure : None, or why it ended early ("phase: robot k: what").
    shortfall : None, or why a mission that ran to its end is no success ("phase: robot k:
        what", with the numbers): a contact, or a follower beyond the tolerance. The record's
        ``failure`` is ``failure`` or this (``reason``).
    phases : the phases in order.
    reports : the last observation's reports (``fleetform.localize.Report``); rescans : every
        search made again since (a robot may have several).
    localization, plan : what the robots agreed on (None if they never got there).
    errors : one per follower: robot, parent, error_m (metres; needs ground truth).
    contacts : walks stopped at contact: robot, other (or None), phase, t, x, y.
    paths : per robot, [t, x, y, theta_deg] samples of its true path (needs ground truth).
    common_to_world : the common frame's pose in the world, [x, y (metres), theta_deg]:
        ``p_world = R(theta) p_common + (x, y)`` (needs ground truth; None before localizing).
    frames : pictures of the first search with detections.
    fleet : the fleet that ran the mission (its robots; left out of the repr, of comparisons,
        copies and pickles).
    interrupted : None, or how Ctrl-C or a stop signal ended the mission: ``signal`` ("SIGINT",
        "SIGTERM", "SIGHUP") and ``phase`` (the phase under way; None between two phases, then
        ``after`` names the one that had ended).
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
    frames: list[SavedFrame] = field(repr=False)  # (pictures: a repr of 20 KB)
    sim_seconds: float
    wall_seconds: float
    bus_bytes: int = 0
    bus_messages: int = 0
    # the fleet that ran it (its robots, a simulated world): not part of the result's value,
    # its copy or its pickle (a closed world's module state cannot be pickled)
    fleet: Any = field(default=None, repr=False, compare=False)
    shortfall: str | None = None
    interrupted: dict[str, Any] | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "fleet": None}

    @property
    def reason(self) -> str | None:
        """Why the mission is no success: ``failure``, else ``shortfall``; None for a success."""
        return self.failure or self.shortfall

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
                # A robot driven in another process has no path here.
                "start": [p[0][1:] if p else None for p in self.paths],
                "final": [p[-1][1:] if p else None for p in self.paths],
                "paths": self.paths,
                "common_to_world": self.common_to_world,
            }
        loc = self.localization
        plan = None if self.plan is None else plan_to_json(self.plan)
        return {
            "success": self.success,
            "failure": self.reason,
            "ran_to_end": self.failure is None,  # a shortfall, not an early end, when failed
            "robots": self.robots,
            "seed": seed,
            "profile": self.profile.to_json(),
            "mission": self.params.to_json(),
            "phases": [p.to_json() for p in self.phases],
            "reports": [r.to_json() for r in self.reports],
            "rescans": [r.to_json() for r in self.rescans],
            "common_frame_robot": None if loc is None else int(loc.common_frame_robot),
            "plan": plan,
            "errors": self.errors,
            "max_error_m": _round(self.max_error_m),
            "median_error_m": _round(self.median_error_m),
            **final_errors(truth, plan, measured=bool(self.errors)),
            "tolerance_m": self.params.tolerance(self.profile),
            "contacts": len(self.contacts),
            "contact_events": self.contacts,
            "truth": truth,
            "bus": {"messages": self.bus_messages, "bytes": self.bus_bytes},
            "sim_seconds": round(self.sim_seconds, 3),
            "wall_seconds": round(self.wall_seconds, 3),
            "interrupted": self.interrupted,
        }


def _round(value: float | None, digits: int = 4) -> float | None:
    return None if value is None else round(float(value), digits)


class _Mission:
    """The mission's state while it runs; ``run_mission`` is its front door."""

    def __init__(
        self,
        fleet: Fleet,
        profile: FleetProfile,
        params: MissionParams,
        bus: Bus,
        localize: LocalizeSettings,
        progress: Progress | None,
    ) -> None:
        self.fleet = fleet
        self.n = fleet.size
        # The robots this process drives: all of them in one process; an agent's own robot when
        # every robot runs its own copy of the mission (``fleetform.mission.AgentFleet``).
        self.here = _here(fleet)
        self._expect: dict[str, Counter[int]] = {REPORTS: Counter(), RESCANS: Counter()}
        self.profile = profile
        self.params = params
        self.bus = bus
        self.settings = localize
        self.progress = progress
        self.phases: list[Phase] = []
        self.contacts: list[dict[str, Any]] = []
        self.reports: list[Report] = []
        self.rescans: list[Report] = []
        self.localization: Localization | None = None
        self.plan: Plan | None = None
        self.t_wall0 = time.perf_counter()
        self.t_mission = 0.0
        # Ground truth (a simulated world's; never used to decide): the poses when the mission
        # began, which set every fixed frame's north, and when the fleet localized.
        self.poses_at_start: FloatArray | None = fleet.truth()
        self.poses_at_fix: FloatArray | None = None
        self._phase: Phase | None = None
        self._phase_clock0 = [0.0] * self.n
        self._waited = [0.0] * self.n
        self._phase_wall0 = 0.0
        # Robots the fleet goes on without (an agent's peer that died, ``AgentFleet.gone``): the
        # index in ``phases`` of the phase each stopped in, which its error is said in.
        self.stopped_in: dict[int, int] = {}
        self._memo: dict[str, Any] = {}
        self.interrupted: dict[str, Any] | None = None
        self._parsed: dict[str, list[Report]] = {}  # ``_received``'s parses, by what was received

    # -- bookkeeping (the Context a fleet is lent) -----------------------------------------------
    def now(self, i: int) -> float:
        """Mission time of robot i: the phase's start, plus its own clock since then, plus what it
        waited for others (a leader walking first, a layer in front correcting)."""
        return self.t_mission + self.fleet.clock(i) - self._phase_clock0[i] + self._waited[i]

    def note(self, robot: int | None, what: str) -> None:
        assert self._phase is not None
        self._phase.notes.append({"robot": robot, "what": what})

    def _note_headings(self) -> None:
        """A note when the world's truth shows robots not facing one way: the method assumes a
        common initial orientation (Section 5.2.2 (iii) step 1), and the fixed frames then do not
        share a north (real NAOs placed by hand: the errors below carry the spread)."""
        if self.poses_at_start is None or self.n < 2:
            return
        th = np.asarray(self.poses_at_start[:, 2], dtype=np.float64)
        spread = np.degrees(np.abs(wrap_angle(th - th[0])))
        if float(spread.max()) > _HEADING_SPREAD_DEG:
            worst = int(np.argmax(spread))
            self.note(
                None,
                f"the robots do not face one way (robot {worst} is {spread.max():.1f} deg off "
                f"robot 0): the method assumes they do (Section 5.2.2 (iii) step 1)",
            )

    def wait_for_everyone(self, who: Sequence[int]) -> None:
        """Robots ``who`` start what comes next when every robot has done what it was doing."""
        self._wait(who, max(self.now(k) for k in range(self.n)))

    def sync(self, who: Sequence[int]) -> None:
        """Robots ``who`` go on together: each waits until the last of them is there."""
        if who:
            self._wait(who, max(self.now(k) for k in who))

    def _wait(self, who: Sequence[int], t: float) -> None:
        for i in who:
            self._waited[i] += max(0.0, t - self.now(i))

    def begin(self, name: str, what: str) -> Phase:
        self.end()
        phase = Phase(name)
        self._phase = phase
        self._phase_clock0 = [self.fleet.clock(i) for i in range(self.n)]
        self._waited = [0.0] * self.n
        self._phase_wall0 = time.perf_counter()
        if self.progress is not None:
            self.progress("begin", Phase(name, summary=what))
        log.info("mission phase %s: %s", name, what)
        silent = getattr(self.fleet, "silent", None)
        if silent is not None:  # a robot's clock stopped answering: its connection is lost
            raise silent
        return phase

    def end(self) -> None:
        phase = self._phase
        if phase is None:
            return
        deltas = [
            self.fleet.clock(i) - self._phase_clock0[i] + self._waited[i] for i in range(self.n)
        ]
        phase.sim_seconds = max(deltas, default=0.0)
        phase.wall_seconds = time.perf_counter() - self._phase_wall0
        self.t_mission += phase.sim_seconds
        for j in sorted(self.gone() - set(self.stopped_in)):
            self.stopped_in[j] = len(self.phases)
        self.phases.append(phase)
        self._phase = None
        if self.progress is not None:
            self.progress("end", phase)

    def gone(self) -> set[int]:
        """The robots the fleet goes on without (their agents died): none in one process."""
        return {int(j) for j in getattr(self.fleet, "gone", ())}

    def interrupted_by(self, signal_name: str) -> str:
        """Ctrl-C or a stop signal ended the mission (the fleet told to stop): noted in the phase
        under way, which ends there; the failure, as the others read ("phase: what")."""
        phase = self._phase
        what = f"interrupted by {signal_name}"
        self.interrupted = {"signal": signal_name, "phase": None if phase is None else phase.name}
        if phase is None:  # one phase had ended, the next not begun
            after = self.phases[-1].name if self.phases else None
            self.interrupted["after"] = after
            return f"mission: {what}" + (f" after {after}" if after else " before it began")
        self.note(None, what)
        if not phase.summary:
            phase.summary = f"{what}: every robot told to stop"
        self.end()
        return f"{phase.name}: {what}"

    def _count_contacts(self, moved: dict[int, Moved]) -> bool:
        """Record every motion stopped at contact; True if there was one."""
        blocked = False
        for i, m in sorted(moved.items()):
            if not m.converged:
                self.note(i, "a heading correction did not converge")
            if not m.blocked:
                continue
            blocked = True
            event: dict[str, Any] = {
                "robot": i,
                "other": m.other,
                "phase": self._phase.name if self._phase else "",
                "t": round(self.now(i), 3),
            }
            if m.where is not None:
                event["x"], event["y"] = m.where
            self.contacts.append(event)
            other = f" (contact with robot {m.other})" if m.other is not None else ""
            self.note(i, f"walk blocked{other}")
        return blocked

    # -- messages -----------------------------------------------------------------------------------
    def exchange(self, topic: str, reports: dict[int, Report], who: Sequence[int]) -> None:
        """Publish the reports of the robots driven here; every robot in ``who`` sends one
        message on ``topic`` (each copy of the mission knows whose messages to wait for)."""
        for i, report in sorted(reports.items()):
            if i in self.here:
                self.bus.publish(topic, i, report.to_json())
        self._expect.setdefault(topic, Counter()).update(int(i) for i in who)

    def clear(self, *topics: str) -> None:
        for topic in topics:
            self.bus.clear(topic)
            self._expect[topic] = Counter()
        self._parsed.clear()

    def messages(self, topic: str, receiver: int) -> list[Message]:
        """Everything robot ``receiver`` got on ``topic``; a bus between processes waits for the
        messages every copy of the mission knows were sent."""
        expect = dict(self._expect.get(topic, {}))
        got = self.bus.receive(topic, receiver, expect=expect)
        count = Counter(m.sender for m in got)
        short = sorted(s for s, k in expect.items() if count[s] < k)
        if short:
            # A bus between processes gave up waiting: deciding on less would split the fleet.
            raise MissionFailed(
                "exchange", f"no {_WHAT.get(topic, topic)} from robot(s) {short}", receiver
            )
        return got

    def received(self, topic: str, receiver: int) -> list[Report]:
        """What robot ``receiver`` got on ``topic``, parsed: on the reports' topic the latest
        message of each sender (a robot that saw nobody sends a new first report), on the
        rescans' topic every message (each search made again measures once more)."""
        return self._received(topic, receiver)[0]

    def _received(self, topic: str, receiver: int) -> tuple[list[Report], str]:
        """``received``, and a key of what was received: robots that received the very same
        bytes (the bus's digests) share one parse; a bus without digests gets the reports'."""
        msgs = self.messages(topic, receiver)
        key = ""
        if msgs and all(m.digest for m in msgs):
            key = _digest(topic, [(m.sender, m.digest) for m in msgs])
            if key in self._parsed:
                return self._parsed[key], key
        reports = self._parse(topic, msgs)
        if key:
            self._parsed[key] = reports
        else:
            key = _digest(topic, [r.to_json() for r in reports])
        return reports, key

    def _parse(self, topic: str, msgs: list[Message]) -> list[Report]:
        from fleetform.localize import parse_reports

        latest: dict[int, dict[str, Any]] = {}
        every: list[tuple[int, dict[str, Any]]] = []
        for msg in msgs:
            if msg.payload.get("id") != msg.sender:
                raise MissionFailed(
                    "exchange",
                    f"a message claims to be from robot {msg.payload.get('id')}",
                    robot=msg.sender,
                )
            latest[msg.sender] = msg.payload
            every.append((msg.sender, msg.payload))
        # held to the range as localize holds them (its slack included): a report the bus took
        # and localize refused ended the mission with an input error in the localize phase
        reach = self.settings.sensing_range
        noise = self.settings.noise
        rho = 0.0 if noise is None else float(noise.position_noise)  # (past the range by rho)
        if topic == REPORTS:
            if not latest:
                return []
            return parse_reports(
                [latest[k] for k in sorted(latest)], sensing_range=reach, position_noise=rho
            )
        # Rescans repeat their robots' ids: each is parsed on its own.
        every.sort(key=lambda kp: kp[0])
        return [parse_reports([p], sensing_range=reach, position_noise=rho)[0] for _k, p in every]

    def _once(self, key: str, compute: Callable[[], Any]) -> Any:
        """Robots that received the very same messages compute the same (localize and the planner
        are deterministic): each distinct input is computed once, and robots whose inputs differ
        compute their own and are compared."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    # -- the steps ------------------------------------------------------------------------------------
    def localize_all(self) -> Localization:
        """Every robot localizes the fleet from what it received; all must agree."""
        from fleetform.localize import localize

        st = self.settings
        results: list[Localization] = []
        for i in self.here:
            reports, got_key = self._received(REPORTS, i)
            if len(reports) != self.n:
                got = sorted(r.id for r in reports)
                missing = sorted(set(range(self.n)) - set(got))
                raise MissionFailed("exchange", f"no report from robot(s) {missing}", robot=i)
            rescans, rescans_key = self._received(RESCANS, i) if self._expect[RESCANS] else ([], "")
            key = "loc:" + _digest(got_key, rescans_key)

            def compute(reports: list[Report] = reports, rescans: list[Report] = rescans) -> Any:
                return localize(
                    reports,
                    epsilon=st.epsilon,
                    sensing_range=st.sensing_range,
                    noise=st.noise,
                    method=st.method,
                    identification=st.identification,
                    rescans=rescans,
                )

            results.append(self._once(key, compute))
        first = results[0]
        key0 = _localization_key(first)
        for i, other in zip(self.here[1:], results[1:], strict=True):
            if other is not first and _localization_key(other) != key0:
                raise MissionFailed(
                    "localize", f"its identification differs from robot {self.here[0]}'s", i
                )
        return first

    def observe_until_ready(self, *, first: bool) -> Localization:
        """Search, exchange, localize; search again and step aside while the fleet is not ready
        (``rescan_rounds`` rounds per observation, ``steps_aside`` steps aside per
        observation: a replan after a blocked walk observes again)."""
        taken: list[FloatArray] = []  # this observation's steps aside, fixed frames
        while True:
            loc, step = self._observe_once(
                first=first, may_step=len(taken) < self.params.steps_aside, taken=taken
            )
            if step is None:
                return loc
            taken.append(step[1])
            first = False
            robot, vector = step
            phase = self.begin("step-aside", f"robot {robot} steps aside, everyone searches again")
            if self._count_contacts(self.fleet.correct({robot: _go(vector)}, None, self)):
                raise MissionFailed("step-aside", "walk blocked", robot)
            phase.summary = (
                f"robot {robot} stepped {np.hypot(*vector):.2f} m "
                f"(step {len(taken)} of at most {self.params.steps_aside})"
            )

    def _search_again(self, who: list[int]) -> None:
        """Robots ``who`` search again from the same spot, and the fleet hears what they saw."""
        phase = self.begin("search", f"robots {who} search again from the same spot")
        again = self.fleet.search(who, first=False, ctx=self)
        mine = [again[i] for i in sorted(again)]
        phase.summary = (
            f"{counted(sum(r.count for r in mine), 'detection')} "
            f"({', '.join(f'{r.id}: {r.count}' for r in mine)})"
        )
        # Nothing to match a rescan with: a robot that saw nobody sends a new first report.
        fresh = [i for i in who if self.reports[i].count == 0]
        more = [i for i in who if self.reports[i].count != 0]
        phase = self.begin("exchange", "reports of the searches made again")
        self.exchange(REPORTS, {i: r for i, r in again.items() if i in fresh}, fresh)
        self.exchange(RESCANS, {i: r for i, r in again.items() if i in more}, more)
        self.reports = self.received(REPORTS, self.here[0])
        self.rescans = self.received(RESCANS, self.here[0]) if self._expect[RESCANS] else []
        parts = [f"{len(fresh)} new report(s)"] if fresh else []
        parts += [f"{len(more)} rescan(s)"] if more else []
        phase.summary = ", ".join(parts) + ", one message each"

    def _observe_once(
        self, *, first: bool, may_step: bool, taken: Sequence[FloatArray] = ()
    ) -> tuple[Localization, tuple[int, FloatArray] | None]:
        """One observation of the fleet with its searches made again; the localization when
        ready, else the step aside to take (when ``may_step``), else MissionFailed."""
        from fleetform.localize import step_aside

        everyone = list(range(self.n))
        phase = self.begin("search", f"{self.n} robots observe their neighbours")
        if first:
            self._note_headings()
        mine = self.fleet.search(everyone, first=first, ctx=self)
        seen = [mine[i] for i in sorted(mine)]
        phase.summary = (
            f"{counted(sum(r.count for r in seen), 'detection')} "
            f"({', '.join(f'{r.id}: {r.count}' for r in seen)})"
        )
        phase = self.begin("exchange", "reports over the bus")
        self.clear(REPORTS, RESCANS)
        self.exchange(REPORTS, mine, everyone)
        self.reports = self.received(REPORTS, self.here[0])
        self.rescans = []
        phase.summary = f"{self.n} reports, one message each"
        for rounds in range(self.params.rescan_rounds + 1):
            phase = self.begin("localize", "neighbour-check and common frame on every robot")
            if not any(r.count for r in self.reports):  # nothing to localize: search again
                if rounds == self.params.rescan_rounds:
                    raise MissionFailed(
                        "localize",
                        f"nobody sees anybody ({self.n} robots, "
                        f"{counted(rounds + 1, 'search', 'searches')}): "
                        f"every robot has no neighbour within its range{self._blind_hint()}",
                    )
                phase.summary = "not ready (nobody sees anybody): everyone searches again"
                self._search_again(everyone)
                continue
            loc = self.localize_all()
            if loc.ready:
                self.poses_at_fix = self.fleet.truth()
                self._note_strangers(loc)
                self._note_far_off(loc)
                phase.summary = (
                    f"ready: {counted(len(loc.pairs), 'neighbour pair')}, common frame of robot "
                    f"{loc.common_frame_robot}"
                    + (f", {counted(len(self.rescans), 'rescan')}" if self.rescans else "")
                )
                return loc, None
            # robots that see by camera (a fleet with a camera_range) cannot see each other up
            # close; the 2D study's discs can
            cameras = getattr(self.fleet, "camera_range", None) is not None
            why = _not_ready(loc, CAMERA_NEAR_M if cameras else None)
            if rounds == self.params.rescan_rounds:
                break
            for r in loc.must_search:
                self.note(int(r), f"must search again ({why})")
            who = [int(r) for r in loc.must_search]
            phase.summary = f"not ready ({why}): robots {who} search again"
            self._search_again(who)
        if may_step:
            step = step_aside(
                loc,
                self.reports,
                step=(
                    0.5 * self.profile.spacing
                    if self.params.step_aside_m is None
                    else self.params.step_aside_m
                ),
                clearance=2.0 * self.profile.radius + 0.1,
                sensing_range=self.profile.sensing_range,
                margin=0.2,
                taken=taken,
                where=loc.partial_positions(),  # a camera misses robots in range
            )
            if step is not None:
                for r in loc.must_search:
                    self.note(int(r), f"must search again ({why})")
                phase.summary = f"not ready ({why}): robot {step[0]} steps aside"
                return loc, step
        # No search comes any more: what became of the robots, not that they must search again.
        for r in loc.must_search:
            self.note(int(r), f"not localized ({why})")
        phase.summary = f"not ready: {why}"
        text = loc.not_ready_text(then=self._not_localized(loc))
        raise MissionFailed("localize", text or why)

    def _not_localized(self, loc: Localization) -> str:
        """ "robot 3 was not localized (it sees nobody)": the end of a failure that leaves the
        robots that must search again without a search."""
        who = [int(r) for r in loc.must_search]
        blind = [r for r in who if any(rep.id == r and rep.count == 0 for rep in self.reports)]
        if len(who) == 1:
            return f"robot {who[0]} was not localized" + (" (it sees nobody)" if blind else "")

        if not blind:
            return f"robots {listed(who, 10)} were not localized"
        sees = "sees" if len(blind) == 1 else "see"
        return f"robots {listed(who, 10)} were not localized ({listed(blind, 10)} {sees} nobody)"

    def _blind_hint(self) -> str:
        """What to check when robots with cameras, all driven here, recognised no NAO in any
        picture of any search: a robot of one's own whose pictures are RGB (the recognizer
        looks for NAO's orange in BGR), or whose head does not turn, sees nothing anywhere."""
        sightings = getattr(self.fleet, "sightings", None)
        if not isinstance(sightings, dict) or len(sightings) != self.n or any(sightings.values()):
            return ""
        return (
            "; no robot recognised a NAO in any picture: check that capture() gives BGR uint8 "
            "pictures (OpenCV's order, not RGB) and that the head turns with set_head_yaw"
        )

    def _note_strangers(self, loc: Localization) -> None:
        """A ready fleet whose robots saw what matched none of them: a NAO left out of the fleet
        (a forgotten address), or something taken for a NAO. Not a failure, but the plan does
        not know it is there."""
        strangers = Counter(int(r) for r, _ in loc.unidentified)
        for r in sorted(strangers):
            count = next(rep.count for rep in self.reports if rep.id == r)
            others = counted(self.n - 1, "other robot")
            beyond = f" (it saw {count}, the fleet has {others})" if count >= self.n else ""
            self.note(
                r,
                f"{counted(strangers[r], 'detection')} matched no robot of the fleet: a NAO not "
                f"in the fleet, or not a NAO{beyond}; the plan does not avoid it",
            )

    def _note_far_off(self, loc: Localization) -> None:
        """A ready fleet's measurements the map leaves beyond twice their noise bound
        (``Localization.far_off``): what the camera measured there is not what the profile's
        bounds say it measures (most often a box that took in a second NAO's orange)."""
        by_robot: dict[int, list[str]] = {}
        row = {int(r): k for k, r in enumerate(loc.ids)}
        for r, j, misfit, bound in loc.far_off:
            seen = loc.neighbor_ids[row[r]][j]
            by_robot.setdefault(r, []).append(
                f"its measurement of robot {seen} is {misfit:.2f} m off the map, beyond twice "
                f"its bound {bound:.2f} m"
            )
        for r in sorted(by_robot):
            self.note(r, "; ".join(by_robot[r]))

    def plan_all(self, loc: Localization) -> Plan:
        """Every robot plans from the common frame; the digests they publish must agree."""
        from fleetform.plan import plan_formation, plan_to_json

        phase = self.begin("plan", "every robot plans the pyramid")
        positions = loc.positions
        prof = self.profile

        def plan_with(schedule: Schedule) -> Plan:
            # The plan's own check decides (its record says safe or not): no warning needed.
            return plan_formation(
                positions,
                spacing=prof.spacing,
                angle_deg=prof.angle_deg,
                radius=prof.radius,
                strategy=self.params.strategy,
                max_speed=prof.max_speed,
                schedule=schedule,
                warn=False,
            )

        def plan_it() -> tuple[Plan, str, bool]:
            plan = plan_with(self.params.schedule)
            fallback = self.params.leader_first_fallback
            if fallback and not plan.stats.safe and plan.schedule == "leader-first":
                # The leader walks among standing followers, then they walk past it standing in
                # slot 0: 5 of 11 missions of 6 NAOs walked into each other. Everyone together,
                # when that keeps clear, instead (every copy of the mission decides the same).
                together = plan_with("synchronized")
                if together.stats.safe:
                    plan = together
            unsafe = not plan.stats.safe
            data = plan_to_json(plan)
            data.get("stats", {}).pop("plan_seconds", None)
            return plan, _digest(data), unsafe

        plans: list[Plan] = []
        unsafe = False
        self.bus.clear(PLANS)
        self._expect[PLANS] = Counter(range(self.n))
        key = "plan:" + _digest(np.round(positions, 9).tolist())
        parts = self.setting_parts()
        settings = _digest(parts)
        for i in self.here:
            try:
                plan, digest, bad = self._once(key, plan_it)
            except InputError as exc:
                raise MissionFailed("plan", str(exc), robot=i) from None
            unsafe |= bad
            self.bus.publish(
                PLANS, i, {"id": i, "digest": digest, "settings": settings, "parts": parts}
            )
            plans.append(plan)
        for i in self.here:
            got = {m.sender: m.payload for m in self.messages(PLANS, i)}
            missing = sorted(set(range(self.n)) - set(got))
            if missing:
                raise MissionFailed("plan", f"no plan digest from robot(s) {missing}", robot=i)
            other = sorted(k for k, v in got.items() if v.get("settings") != settings)
            if other:
                raise MissionFailed("plan", _other_settings(other, got, parts), i)
            digests = {k: v["digest"] for k, v in got.items()}
            if len(set(digests.values())) != 1:
                odd = sorted(k for k, v in digests.items() if v != digests.get(i))
                raise MissionFailed("plan", f"plans differ: robots {odd} planned otherwise", i)
        plan = plans[0]
        phase.summary = (
            f"{plan.strategy}, {plan.schedule}, leader robot {plan.leader}, "
            f"total {plan.stats.total_distance:.2f} m, clearance {plan.stats.min_clearance:.2f} m"
        )
        if plan.schedule != self.params.schedule:
            self.note(
                None,
                f"leader-first comes closer than 2 x radius = {2 * prof.radius:.3f} m: the robots "
                "walk synchronized instead, which keeps clear",
            )
        if unsafe:
            self.note(
                None,
                f"the plan comes closer than 2 x radius = {2 * prof.radius:.3f} m (walked anyway, "
                "watched)",
            )
        return plan

    def setting_parts(self) -> dict[str, Any]:
        """What the mission is carried out with besides the map (``setting_parts``), which the
        plan phase compares."""
        return setting_parts(
            self.profile, self.params, self.settings, getattr(self.fleet, "on_death_policy", None)
        )

    def walk(self, plan: Plan) -> bool:
        """Every robot walks its trajectory under the plan's schedule; False if one was blocked."""
        phase = self.begin("walk", f"trajectories, {plan.schedule}")
        gone = self.gone()
        blocked = self._count_contacts(self.fleet.walk(list(plan.trajectories), self))
        # (a robot whose agent died on the way stopped where it was: it did not walk its own)
        stopped = sorted((self.gone() - gone) & {int(t.robot) for t in plan.trajectories})
        walked = len(plan.trajectories) - len(stopped)
        phase.summary = counted(walked, "robot walked", "robots walked") + (
            " (blocked)" if blocked else ""
        )
        if stopped:
            who = ", ".join(map(str, stopped))
            phase.summary += (
                f"; robot {who} stopped (its agent is gone)"
                if len(stopped) == 1
                else f"; robots {who} stopped (their agents are gone)"
            )
        return not blocked

    def back_off(self, plan: Plan, since: int) -> None:
        """Every robot whose walk stopped at contact (``contacts[since:]``) walks one step back
        along its trajectory: two NAOs that touched stand 0.30 m apart, closer than a camera
        recognises a NAO (about 0.4 m), and searching again from there the pair could never see
        each other, so the fleet was never ready and the replan never came."""
        blocked = sorted({int(e["robot"]) for e in self.contacts[since:]})
        if not blocked:
            return
        step = self.params.control.walk_step_m
        phase = self.begin("back-off", "the robots stopped at contact step back")
        phase.summary = f"robot(s) {', '.join(map(str, blocked))} step back {step:g} m"
        heading = {t.robot: t.heading for t in plan.trajectories}
        commands = {i: _go(displacement(heading[i], -step)) for i in blocked}
        self._count_contacts(self.fleet.correct(commands, None, self))

    def turn(self, plan: Plan) -> None:
        phase = self.begin("turn", "every robot turns to the pyramid's orientation")
        target = pyramid_orientation_deg(plan)
        # (the common frame's degrees: from the way the fleet faced at the start, counter-
        # clockwise; a fleet that started facing west was told 29.3 where it ended at 119)
        phase.summary = f"to {target:.1f} deg from the start's heading (the pyramid's orientation)"
        self._count_contacts(self.fleet.face(range(self.n), target, self))

    def correct(self, plan: Plan) -> None:
        phase = self.begin("correct", "followers find their parents and correct once")
        found, walked = correct_followers(
            self.fleet,
            self,
            np.asarray(plan.slots, dtype=np.float64),
            np.asarray(plan.assignment, dtype=np.int64),
            np.asarray(plan.parent, dtype=np.int64),
            self.params,
            gate=(
                0.4 * self.profile.spacing
                if self.params.parent_gate_m is None
                else self.params.parent_gate_m
            ),
            face_deg=pyramid_orientation_deg(plan),
            on_moved=self._count_contacts,
        )
        rounds = self.params.correction_rounds
        phase.summary = (
            f"{counted(found, 'parent found', 'parents found')}, "
            f"{counted(walked, 'correction walked', 'corrections walked')}"
        ) + (f" ({rounds} rounds)" if rounds > 1 else "")

    def common_to_world(self) -> tuple[FloatArray, float] | None:
        """The common frame in the world (ground truth): its origin, (2,) metres, and its
        rotation, radians counter-clockwise, so that ``p_world = R(theta) p_common + origin``;
        None without ground truth or before the fleet localized.

        The common frame is the fixed frame of robot c (Section 4.1.3), and a fixed frame's
        north is the way its robot faced when the mission began (Section 4.1.1), whichever way
        that was in the world: the rotation is c's true heading then, the origin is where the
        world had c when the fleet localized, less c's own common-frame position."""
        loc = self.localization
        if self.poses_at_start is None or self.poses_at_fix is None or loc is None:
            return None
        c = int(loc.common_frame_robot)
        theta = float(self.poses_at_start[c, 2])
        p_common_c = loc.partial_positions()[[int(v) for v in loc.ids].index(c)]
        origin = self.poses_at_fix[c, :2] - rot2(theta) @ p_common_c
        return origin, theta

    def errors(self, plan: Plan) -> list[dict[str, Any]]:
        """Each follower's error: how far it ended from where the pattern puts it relative to
        its parent, both in the world (the plan's offsets turned by the common frame's true
        rotation, ``common_to_world``), metres (``error_m``); and the paper's relative errors
        (Section 5.1.1), ``distance_error_m`` e_d = d_ij - d_e and ``angle_error_deg`` e_phi =
        phi_ij - phi_e, with d_e and phi_e those of the follower's planned offset."""
        poses = self.fleet.truth()
        frame = self.common_to_world()
        if poses is None or frame is None:
            return []
        final = poses[:, :2]
        # only offsets between slots are compared: the rotation alone takes them to the world
        slots = np.asarray(plan.slots, dtype=np.float64) @ rot2(frame[1]).T
        # world offsets to the pyramid frame: the common frame's rotation, then Eq. (13)'s
        to_pyramid = plan.frame.rotation.T @ rot2(frame[1]).T
        pattern = np.asarray(plan.slots_pyramid, dtype=np.float64)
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
            e_d, e_phi = _relative_errors(to_pyramid @ (final[i] - final[j]), pattern, s, parent)
            out.append(
                {
                    "robot": i,
                    "parent": j,
                    "error_m": round(float(np.hypot(*offset)), 4),
                    "distance_error_m": round(e_d, 4),
                    "angle_error_deg": round(math.degrees(e_phi), 2),
                }
            )
        return out


def _relative_errors(
    actual: FloatArray, pattern: FloatArray, slot: int, parent: int
) -> tuple[float, float]:
    """The paper's e_d and e_phi (radians) of a follower in ``slot`` whose offset from its
    parent is ``actual`` (pyramid frame, metres): its distance and its angle from the pyramid's
    backward axis, opening to the follower's side of the pattern, less the planned offset's
    (d_e and phi_e; Section 5.1.1, as the 2D study measures them)."""
    planned = pattern[slot] - pattern[parent]
    side = 1.0 if planned[0] >= 0.0 else -1.0

    def angle(v: FloatArray) -> float:
        return math.atan2(side * float(v[0]), -float(v[1]))

    e_d = float(np.hypot(*actual)) - float(np.hypot(*planned))
    return e_d, angle(actual) - angle(planned)


# A note when robots' true start headings differ by more than this (a compass's worst error is
# a degree: a robot set down by hand a few degrees off is still "facing one way").
_HEADING_SPREAD_DEG = 5.0


def final_errors(
    truth: Mapping[str, Any] | None, plan: Mapping[str, Any] | None, measured: bool
) -> dict[str, Any]:
    """``mission.json``'s ``leader_error_m``, ``heading_errors_deg`` and
    ``max_heading_error_deg``, from a record's ``truth`` (its final poses and
    ``common_to_world``) and ``plan`` (PLAN.json): how far the leader ended from its planned place
    in the world (the plan's goal taken to the world by ``common_to_world``), and how far each
    robot ended turned from the pyramid's orientation in the world (degrees, counter-clockwise
    positive; null for a robot without a final pose). Nulls unless ``measured`` (the mission ran
    to its end and its followers were measured) and the truth and the plan are there."""
    out: dict[str, Any] = {
        "leader_error_m": None,
        "heading_errors_deg": None,
        "max_heading_error_deg": None,
    }
    frame = None if truth is None else truth.get("common_to_world")
    if not measured or truth is None or plan is None or frame is None:
        return out
    final = truth.get("final") or []
    x0, y0, theta_deg = (float(v) for v in frame)
    # the orientation the turn phase gives (pyramid_orientation_deg), in the world
    facing = _facing_deg(math.radians(float(plan["pyramid_frame"]["beta_deg"]))) + theta_deg
    headings: list[float | None] = []
    for pose in final:
        if pose is None:
            headings.append(None)
            continue
        error = math.degrees(float(wrap_angle(math.radians(float(pose[2]) - facing))))
        headings.append(round(error, 2))
    out["heading_errors_deg"] = headings
    known = [abs(h) for h in headings if h is not None]
    out["max_heading_error_deg"] = round(max(known), 2) if known else None
    leader = int(plan["leader"])
    goal = next((t["goal"] for t in plan["trajectories"] if int(t["robot"]) == leader), None)
    if goal is not None and leader < len(final) and final[leader] is not None:
        world = rot2(math.radians(theta_deg)) @ np.asarray(goal, dtype=np.float64)
        off = np.asarray(final[leader][:2], dtype=np.float64) - (world + np.array([x0, y0]))
        out["leader_error_m"] = round(float(np.hypot(*off)), 4)
    return out


def pyramid_orientation_deg(plan: Plan) -> float:
    """The orientation facing the pyramid's +y (its narrow end), degrees from north."""
    return _facing_deg(float(plan.frame.beta))


def _facing_deg(beta: float) -> float:
    """The orientation, degrees from north, facing along a pyramid frame's +y at ``beta``
    radians in the common frame."""
    return math.degrees(heading_of(np.array([math.cos(beta), math.sin(beta)])))


def layers(slot_of_robot: NDArray[np.int64], parent_slot: NDArray[np.int64]) -> list[list[int]]:
    """Followers by depth in the pattern (robots in increasing order within a layer): the order
    in which they correct, each after its parent."""
    depth = np.zeros(parent_slot.size, dtype=np.int64)
    for s in range(parent_slot.size):
        d, p = 0, s
        while parent_slot[p] >= 0:
            p = int(parent_slot[p])
            d += 1
        depth[s] = d
    mine = depth[slot_of_robot]
    return [
        [int(i) for i in np.flatnonzero(mine == layer)]
        for layer in range(1, int(mine.max(initial=0)) + 1)
    ]


def correct_followers(
    fleet: Fleet,
    ctx: Context,
    slots: FloatArray,
    slot_of_robot: NDArray[np.int64],
    parent_slot: NDArray[np.int64],
    params: MissionParams,
    *,
    gate: float,
    face_deg: float | None,
    on_moved: Callable[[dict[int, Moved]], Any],
) -> tuple[int, int]:
    """Beyond the paper: every follower measures its parent where the pattern puts it and walks
    once by the measured offset (``correction_command``), layer by layer from the front, so each
    parent has finished its own correction before its children measure it; ``correction_rounds``
    times. Returns (measurements that found the parent, corrections walked).

    ``slots`` (S, 2) common frame, ``slot_of_robot`` (N,), ``parent_slot`` (S,) (-1 for the leader's).
    """
    robot_in_slot = {int(s): i for i, s in enumerate(slot_of_robot)}
    here = set(_here(fleet))
    # Robots driven elsewhere correct in their own process; every process steps layer by layer.
    elsewhere = len(here) < fleet.size
    gain = params.correction_gain
    found = walked = 0
    for _round in range(params.correction_rounds):
        for layer in layers(slot_of_robot, parent_slot):
            ctx.wait_for_everyone(layer)
            commands = {}
            for i in layer:
                if i not in here:
                    continue
                s = int(slot_of_robot[i])
                parent = int(parent_slot[s])
                j = robot_in_slot.get(parent)
                if j is None:
                    continue  # an obstacle holds the parent slot
                desired = slots[parent] - slots[s]
                measured = fleet.measure(
                    i, desired, gate, params.correction_samples, ctx, neighbour=j
                )
                if measured is None:
                    ctx.note(i, f"cannot find its parent {j}: not corrected")
                    continue
                found += 1
                cmd = correction_command(
                    measured,
                    desired,
                    math.radians(fleet.orientation_deg(i)),
                    deadband=params.correction_deadband_m,
                    gain=gain,
                )
                if cmd is not None:
                    commands[i] = cmd
            if commands or elsewhere:
                walked += len(commands)
                on_moved(fleet.correct(commands, face_deg, ctx))
        if params.correction_gain_decay:
            gain = gain / (1.0 + gain)
    return found, walked


def _go(vector: FloatArray) -> Any:
    from fleetform.control import go_to

    return go_to(np.zeros(2), vector)


def _here(fleet: Fleet) -> list[int]:
    """The robots a fleet drives in this process (its optional ``here``; all by default)."""
    here = getattr(fleet, "here", None)
    return list(range(fleet.size)) if here is None else sorted(int(i) for i in here)


# The mission's settings by part (``_Mission.setting_parts``) as a failure names them, and how a
# user makes them the same where an option sets them.
_SETTING_NAMES = {
    "profile": ("profile", "give every robot the same --profile"),
    "strategy": ("assignment strategy", None),
    "schedule": ("schedule", "give every robot the same --schedule"),
    "closed_loop": ("closed/open loop", "give --open-loop to every robot or to none"),
    "mission": ("mission parameters", None),
    "localize": ("localization settings", None),
    "on_death": ("--on-death policy", "give every robot the same --on-death"),
}


def setting_parts(
    profile: FleetProfile,
    params: MissionParams,
    settings: LocalizeSettings,
    on_death: str | None = None,
) -> dict[str, Any]:
    """What a mission is carried out with besides the map, by part (a digest, or the value
    itself where it is short): robots given other options (a profile's numbers, not its name;
    the schedule; closed or open loop; every other mission parameter; how they localize; an
    agent fleet's policy on a death) would plan, walk, correct or go on after a death otherwise,
    so the plan phase compares them (and agents do as they gather: ``settings_differ``)."""
    mission = params.to_json()
    short = {k: mission.pop(k) for k in ("strategy", "schedule", "closed_loop")}
    search = params.search
    return {
        "profile": _digest({k: v for k, v in profile.to_json().items() if k != "name"}),
        **short,
        "mission": _digest(mission, None if search is None else asdict(search)),
        "localize": _digest(asdict(settings)),
        "on_death": on_death,
    }


def settings_differ(others: dict[int, dict[str, Any] | None], parts: dict[str, Any]) -> str:
    """The robots of ``others`` (id -> their ``setting_parts``; None: not known which) whose
    settings differ from ``parts`` (this robot's), each named with the settings it differs in
    (robots that differ the same way together), and how to make them the same, as agents say it
    when they gather ("settings differ: robot(s) [1] started with another closed/open loop than
    this robot's: give --open-loop to every robot or to none"); "" when none differs."""
    other = sorted(k for k, v in others.items() if v != parts)
    if not other:
        return ""
    got = {k: {"parts": others[k]} for k in other}
    return _other_settings(other, got, parts, lead="started ", head="settings differ")


def _other_settings(
    other: list[int],
    got: dict[int, dict[str, Any]],
    parts: dict[str, Any],
    lead: str = "planned ",
    head: str = "plans differ",
) -> str:
    """The plan phase's failure when robots ``other`` carry out the mission with other settings
    than ``parts`` (this robot's): each robot named with the settings it differs in (robots that
    differ the same way together), and how to make them the same."""
    groups: dict[tuple[str, ...], list[int]] = {}
    for k in other:
        theirs = got[k].get("parts")
        differ = tuple(
            name
            for name in _SETTING_NAMES
            if isinstance(theirs, dict) and theirs.get(name) != parts[name]
        )
        groups.setdefault(differ, []).append(k)
    said: list[str] = []
    for differ, robots in groups.items():
        # (a sender that did not say which: any of them)
        names = [_SETTING_NAMES[d][0] for d in differ or _SETTING_NAMES]
        word = " and " if differ else " or "
        what = names[0] if len(names) == 1 else ", ".join(names[:-1]) + word + names[-1]
        said.append(f"robot(s) {robots} {lead if not said else ''}with another {what}")
    every = [d for differ in groups for d in differ or _SETTING_NAMES]
    fixes = [f for d in _SETTING_NAMES if d in every if (f := _SETTING_NAMES[d][1]) is not None]
    fix = "; ".join(fixes) if fixes else "give every robot the same mission settings"
    who = said[0] if len(said) == 1 else ", ".join(said[:-1]) + " and " + said[-1]
    return f"{head}: {who} than this robot's: {fix}"


def _digest(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _localization_key(loc: Localization) -> tuple[Any, ...]:
    return (
        tuple(int(v) for v in loc.ids),
        loc.neighbor_ids,
        int(loc.common_frame_robot),
        np.round(loc.partial_positions(), 6).tobytes(),
        loc.ready,
    )


def _not_ready(loc: Localization, near_m: float | None = None) -> str:
    if loc.disagreements:
        return (
            f"the identification disagrees with its map in {loc.disagreements} place(s)"
            f"{loc.unseen_text(near_m=near_m)}"
        )
    if loc.unexplained:
        return loc.unexplained_text()
    if loc.ambiguous:  # first: a symmetric layout leaves every robot without a neighbour
        return f"{len(loc.ambiguous)} detection(s) fit two identifications"
    lonely = [c[0] for c in loc.components if len(c) == 1]
    if lonely:
        return f"robot(s) {lonely} have no identified neighbour"
    if len(loc.components) > 1:
        pieces = " ".join("{" + ",".join(map(str, c)) + "}" for c in loc.components)
        return f"the fleet is in {len(loc.components)} pieces {pieces}"
    return "robots must search again"


def _robots_by_id(robots: Sequence[Robot] | Mapping[int, Robot]) -> list[Robot]:
    """Robot k first, the k-th: a sequence as it is, a mapping by its ids, which must be 0..N-1
    (the mission names robots by their index; InputError otherwise)."""
    if isinstance(robots, Mapping):
        ids = list(robots)
        if set(ids) != set(range(len(ids))):
            raise InputError(
                f"robots given as a mapping with ids {ids}: a mission's robots have ids "
                f"0..N-1 (robot k is the k-th); give a list, or ids 0..{len(ids) - 1}"
            )
        return [robots[k] for k in range(len(ids))]
    if isinstance(robots, str | bytes) or not isinstance(robots, Iterable):
        raise InputError(
            f"run_mission: a Fleet or a sequence of robots, got {type(robots).__name__}"
        )
    return list(robots)


def run_mission(
    fleet: Fleet | Sequence[Robot] | Mapping[int, Robot],
    *,
    profile: FleetProfile | str = "nao",
    params: MissionParams | None = None,
    bus: Bus | None = None,
    localize: LocalizeSettings | None = None,
    truth: Truth | None = None,
    clock: Clock | None = None,
    progress: Progress | None = None,
    body_radius: float = BODY_RADIUS_M,
    recognizer: Recognizer | None = None,
) -> MissionResult:
    """Run the whole mission with a fleet (robot k has id k), all robots facing the same way.

    Parameters
    ----------
    fleet : Fleet, or a sequence of Robot (at least two, standing where they start and all
        facing the same way, their common initial orientation and the fixed frames' north,
        Section 5.2.2 (iii) step 1), or a mapping from ids 0..N-1 to them, which become a
        ``RobotFleet`` with ``truth``, ``clock`` and ``body_radius``. They find each other
        with the NAO recognizer (``docs/mission.md``); an ordinary exception one of them
        raises ends the mission as a failure naming it and the call, every robot told to stop.
    profile : FleetProfile or a built-in profile's name.
    params : MissionParams (defaults: synchronized schedule, closed loop).
    bus : the message bus (default: a new in-process bus).
    localize : how the robots localize (default: from the profile).
    truth, clock : hooks of a simulated world for a sequence of robots: true poses, (N, 3) metres
        and radians, and robot k's simulated clock in seconds. Only recorded, never used to decide.
    progress : called with ("begin", phase) as each phase begins (its summary says what it is
        about to do) and ("end", phase) as it ends.
    body_radius : a robot's body radius, metres (to name the robot a blocked walk touched), for a
        sequence of robots; a fleet's own is its ``body_radius`` when it has one (``RobotFleet``,
        ``AgentFleet``; a fleet without, such as the 2D study's discs, has the profile's radius).
    recognizer : for a sequence of robots, how they recognise each other (``RobotFleet``'s; by
        default the shipped M-base and D-base, the simulated NAO's): one built from a real NAO's
        own bases (``Recognizer(load_mbase(...), dbase=load_dbase(...))``).

    Returns
    -------
    MissionResult; a failed mission returns one too, with ``failure`` set, after every robot was
    told to stop. Programming errors and Ctrl-C still propagate, after the stop; Ctrl-C's
    KeyboardInterrupt, and a stop signal's SystemExit (``fleetform._io.exit_on_signals``), carry
    the mission as far as it went: ``interrupted_result(exc)``.

    Raises
    ------
    fleetform.errors.InputError
        Before any robot moves: fewer than two robots, a profile whose ``radius`` is below the
        robots' body radius (the planner would plan their bodies into each other; the message
        names the profile, its file when read from one, the field and the minimum), or, for
        robots with cameras (a sequence of robots, or a fleet with a ``camera_range``), a profile
        whose ``sensing_range`` is beyond what the cameras recognise (``CAMERA_RANGE_M``),
        robots lacking members of the Robot protocol (named per robot), robots given by a
        mapping or a RobotFleet whose ids are not 0..N-1, or a ``truth`` whose poses are not
        (N, 3) finite numbers with headings in radians.

    Examples
    --------
    Three simulated NAOs (any ``fleetform.robot.Robot`` will do: real NAOs through
    ``fleetform.naoqi``):

    >>> from fleetform.mission import run_mission
    >>> from fleetform.sim import World, random_scene
    >>> with World.from_scene(random_scene(3, seed=1)) as world:
    ...     bots = world.robots
    ...     run = run_mission(bots, truth=world.true_poses, clock=lambda k: bots[k].clock_s)
    >>> run.success, [phase.name for phase in run.phases]
    (True, ['search', 'exchange', 'localize', 'plan', 'walk', 'turn', 'correct'])
    """
    if not isinstance(profile, str | FleetProfile):
        raise InputError(
            f"run_mission: profile is {reprlib.repr(profile)}, not a FleetProfile or a built-in "
            "profile's name ('nao', 'paper-sim')"
        )
    if params is not None and not isinstance(params, MissionParams):
        raise InputError(
            f"run_mission: params is {reprlib.repr(params)}, not a MissionParams "
            "(MissionParams(schedule=..., closed_loop=...))"
        )
    if not (is_real(body_radius) and math.isfinite(body_radius) and body_radius > 0):
        raise InputError(f"run_mission: body_radius must be positive metres, got {body_radius!r}")
    for name, hook in (("truth", truth), ("clock", clock), ("progress", progress)):
        if hook is not None and not callable(hook):
            raise InputError(f"run_mission: {name} must be callable, got {reprlib.repr(hook)}")
    prof = get_profile(profile) if isinstance(profile, str) else profile
    p = params or MissionParams()
    body = getattr(fleet, "body_radius", None) if hasattr(fleet, "search") else body_radius
    if body is not None:
        check_body_radius(prof, body)
    # robots that find each other by camera (a fleet says so by its camera_range)
    camera = getattr(fleet, "camera_range", None) if hasattr(fleet, "search") else CAMERA_RANGE_M
    if camera is not None:
        check_camera_range(prof, camera)
        if localize is not None and localize.identification == "given":
            raise InputError(
                "run_mission: identification 'given' needs reports that name the robots seen "
                "(Report.neighbor_ids), and robots that find each other by camera send none "
                "(NAOs look alike)"
            )
    if not hasattr(fleet, "search"):
        robots = _robots_by_id(fleet)
        fleet = RobotFleet(
            robots,
            search_params=p.search,
            control=p.control,
            sensing_range=prof.sensing_range,
            truth=truth,
            clock=clock,
            body_radius=body_radius,
            frames_per_robot=p.frames_per_robot,
            recognizer=recognizer,
        )
    assert not isinstance(fleet, Sequence | Mapping)
    if isinstance(fleet, RobotFleet) and fleet.here != list(range(fleet.size)):
        # (a RobotFleet of some robots of a fleet is an AgentFleet's part, not a fleet)
        raise InputError(
            f"a RobotFleet of robots {fleet.here}: a mission's robots have ids 0..N-1 "
            "(robot k is the k-th); give RobotFleet a list"
        )
    if fleet.size < 2:
        raise InputError(f"a mission needs at least 2 robots, got {fleet.size}")
    m = _Mission(
        fleet,
        prof,
        p,
        bus or InProcessBus(),
        localize or LocalizeSettings.from_profile(prof),
        progress,
    )
    try:
        failure = _carry_out(m, fleet, p)
    except BaseException as exc:
        signal_name = interrupting_signal(exc)
        if signal_name is not None and not getattr(exc, _AGAIN, False):
            # every robot was told to stop: record where it ended
            failure = m.interrupted_by(signal_name)
            setattr(exc, _RESULT, _result(m, fleet, prof, p, failure))  # noqa: B010
        raise
    return _result(m, fleet, prof, p, failure)


_RESULT = "fleetform_mission_result"


def interrupted_result(exc: BaseException) -> MissionResult | None:
    """The mission that Ctrl-C or a stop signal (``exc``, as ``run_mission`` raised it) ended,
    as far as it went: failed, ``interrupted`` saying by which signal and in which phase; None
    when ``exc`` carries no mission."""
    result = getattr(exc, _RESULT, None)
    return result if isinstance(result, MissionResult) else None


def _carry_out(m: _Mission, fleet: Fleet, p: MissionParams) -> str | None:
    """The mission's phases (Section 4): observe until ready, plan, walk (replanning after a
    blocked walk), turn, correct. Returns None, or why it failed (the fleet told to stop)."""
    failure: str | None = None
    try:
        for attempt in range(p.replans + 1):
            m.localization = m.observe_until_ready(first=attempt == 0)
            m.plan = m.plan_all(m.localization)
            since = len(m.contacts)
            if m.walk(m.plan):
                break
            fleet.stop()
            if attempt == p.replans:
                last = m.contacts[-1]
                raise MissionFailed(
                    "walk",
                    f"{_blocked_text(last, len(m.contacts))}, and no replan left",
                    robot=last["robot"],
                )
            m.back_off(m.plan, since)
        assert m.plan is not None
        m.turn(m.plan)
        if p.closed_loop:
            m.correct(m.plan)
        m.end()
    except FleetformError as exc:
        fleet.stop()
        if isinstance(exc, MissionFailed):
            failure, robot, what = str(exc), exc.robot, exc.what
        else:
            robot = exc.robot if isinstance(exc, RobotFailed) else None
            what = str(exc)
            if robot is not None:  # (the note names the robot: not twice, nor its address)
                what = re.sub(rf"^robot {robot}( \([^)]*\))?: ", "", what)
            phase = m._phase.name if m._phase else "mission"
            failure = f"{phase}: {exc}"
        if m._phase is not None:
            m.note(robot, what)
            if not m._phase.summary:  # (its notes say why)
                m._phase.summary = "failed: every robot told to stop"
        m.end()
    except BaseException:
        try:
            fleet.stop()
        except BaseException as again:
            # a second Ctrl-C (or stop signal) while the robots are told to stop: it ends the
            # command at once, with no record (``run_mission`` attaches none)
            if interrupting_signal(again) is not None:
                setattr(again, _AGAIN, True)  # noqa: B010
            raise
        raise
    return failure


_AGAIN = "fleetform_interrupted_again"


def _result(
    m: _Mission, fleet: Fleet, prof: FleetProfile, p: MissionParams, failure: str | None
) -> MissionResult:
    """What the mission did; a success when nothing failed or touched and (with the world's
    truth) every robot ended within the profile's tolerance."""
    errors = m.errors(m.plan) if (m.plan is not None and failure is None) else []
    tol = p.tolerance(prof)
    has_truth = m.poses_at_fix is not None
    success = (
        failure is None
        and not m.contacts
        and (not has_truth or (bool(errors) and all(e["error_m"] <= tol for e in errors)))
    )
    shortfall = None if success or failure is not None else _shortfall(m, errors, tol)
    common_to_world = None
    frame = m.common_to_world()
    if frame is not None:
        origin, theta = frame
        common_to_world = [
            *(round(float(v), 5) for v in origin),
            round(math.degrees(math.atan2(math.sin(theta), math.cos(theta))), 4),
        ]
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
        paths=fleet.paths(),
        common_to_world=common_to_world,
        frames=list(getattr(fleet, "frames", [])),
        sim_seconds=m.t_mission,
        wall_seconds=time.perf_counter() - m.t_wall0,
        bus_bytes=int(getattr(m.bus, "sent_bytes", 0)),
        bus_messages=int(getattr(m.bus, "sent_messages", 0)),
        fleet=fleet,
        shortfall=shortfall,
        interrupted=m.interrupted,
    )


def _blocked_text(event: dict[str, Any], n: int) -> str:
    """A contact event as a failure says it: with whom (a robot; else, where the world's truth
    puts the robot, a wall or an obstacle), when, and how many contacts there were."""
    if event.get("other") is not None:
        what = f" with robot {event['other']} at"
    elif "x" in event:
        what = f" with a wall or an obstacle at ({event['x']:.2f}, {event['y']:.2f}),"
    else:
        what = " at"
    return f"walk blocked at contact{what} t = {event['t']:.1f} s ({counted(n, 'contact')} in all)"


def _shortfall(m: _Mission, errors: list[dict[str, Any]], tol: float) -> str:
    """Why a mission that ran to its end is no success, as a failure reads ("phase: robot k:
    what"): its first contact, else its worst follower beyond the tolerance (each such follower
    is also noted in the last phase, naming it)."""
    if m.contacts:
        first = m.contacts[0]
        return (
            f"{first['phase'] or 'mission'}: robot {first['robot']}: "
            f"{_blocked_text(first, len(m.contacts))}"
        )
    last = m.phases[-1] if m.phases else Phase("mission")
    if not errors:
        return f"{last.name}: no follower's place could be measured"
    off = sorted((e for e in errors if e["error_m"] > tol), key=lambda e: -e["error_m"])

    def where(e: dict[str, Any]) -> Phase:
        # a robot whose agent died stopped in that phase: the later ones were not its own
        k = m.stopped_in.get(int(e["robot"]))
        return last if k is None else m.phases[k]

    for e in off:
        where(e).notes.append({"robot": e["robot"], "what": _off_by(e, tol, m.stopped_in)})
    worst = off[0]
    more = f"; {len(off) - 1} more follower(s) beyond it" if len(off) > 1 else ""
    return f"{where(worst).name}: robot {worst['robot']}: {_off_by(worst, tol, m.stopped_in)}{more}"


def _off_by(error: dict[str, Any], tol: float, stopped_in: Mapping[int, int]) -> str:
    """How far a follower ended from its place; one whose agent died, where it stopped."""
    ended = "its agent gone, it stopped" if int(error["robot"]) in stopped_in else "ended"
    return (
        f"{ended} {error['error_m'] * 100:.1f} cm from its place relative to its parent robot "
        f"{error['parent']} (tolerance {tol * 100:.0f} cm)"
    )
