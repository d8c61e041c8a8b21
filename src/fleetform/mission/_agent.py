"""One robot's agent: the whole mission in every robot's own process (Section 4.1.2).

Every agent runs the same mission (``run_mission``) with an :class:`AgentFleet`: its own robot
here, the others through the network. Each copy decides the same, since localize and the planner
are deterministic and every copy reads the same messages; the agents keep in step with one small
state each (:class:`Peers`): how far it has come (a count of barriers passed, the same sequence in
every copy), its clock, and how its last motions ended. An agent goes past a barrier only when
every live agent has reached it:

    search     one robot at a time, in id order (a robot turning in another's picture would
               change what that one sees), as the in-process mission does
    walk       together: every step of a group starts when every walker is ready for it
               (synchronized: one start; leader-first: the followers start when the leader's
               "arrived" is in)
    turn, correct   each after everyone's previous motion, layer by layer

A peer whose liveliness ends (its process died, its link broke) is a death. ``on_death="stop"``
(the default) stops this robot at once and ends the mission naming it; ``"continue"`` lets the
others finish when the plan allows: its whole trajectory keeps clear of every other robot's
(it may stand anywhere on it), and it died after the plan was agreed. Otherwise the mission ends
naming it too. ``"rejoin"`` stops and ends this attempt as "stop" does; the agent
(``fleetform.agent.run_agent``) then waits for the dead one to come back and the fleet begins
the mission again (``attempt`` + 1) from where it stands. No robot takes a step while a live peer has not confirmed the one before.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Collection, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from fleetform.control import ControlParams
from fleetform.errors import FleetformError, InputError
from fleetform.mission._fleet import (
    Clock,
    Context,
    Moved,
    RobotFailed,
    RobotFleet,
    Truth,
    schedule_groups,
)
from fleetform.robot import BODY_RADIUS_M, CAMERA_RANGE_M

if TYPE_CHECKING:
    from fleetform.control import MotionCommand
    from fleetform.localize import Report
    from fleetform.plan import Trajectory
    from fleetform.robot import Robot
    from fleetform.vision import Recognizer, SearchParams

__all__ = ["DEATH_POLICIES", "AgentFleet", "AgentGone", "Peers", "check_death_policy"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
DEATH_POLICIES = ("stop", "continue", "rejoin")
# How many of its last motions' outcomes an agent's state carries (a peer is at most one barrier
# ahead of any other, so two would do).
_HISTORY = 8
# A peer that has not come to a barrier is asked for its state after 0.25 s, then every 0.5 s,
# then every 1 s (it may only be busy: a search takes seconds).
_ASK_FIRST_S = 0.25
_ASK_MAX_S = 1.0


def check_death_policy(on_death: str) -> None:
    """InputError unless ``on_death`` is one of DEATH_POLICIES."""
    if on_death not in DEATH_POLICIES:
        raise InputError(f"--on-death: one of {', '.join(DEATH_POLICIES)}, got {on_death!r}")


class AgentGone(RobotFailed):
    """A peer's agent died (its liveliness ended) or stopped answering: names its robot."""


class Peers(Protocol):
    """What an agent needs of the network beyond the bus: one latest state per agent, who is
    alive, and a wake-up when something arrives."""

    me: int

    def set_state(self, state: dict[str, Any]) -> None:
        """Publish this agent's latest state (and answer queries for it)."""

    def states(self) -> dict[int, dict[str, Any]]:
        """The latest state received of every other agent."""

    def alive(self) -> set[int]:
        """The agents whose liveliness stands now (this one included)."""

    def ask(self, ids: Collection[int]) -> None:
        """Query these agents' states again (a message may have been lost)."""

    def wait(self, timeout_s: float) -> None:
        """Return when something arrived, or after ``timeout_s``."""

    def on_death(self, callback: Callable[[int], None]) -> None:
        """Call ``callback(id)`` (from the network's thread) when an agent's liveliness ends."""


class _Guarded:
    """This agent's robot, refusing every turn and walk once a peer's death stopped it (the
    mission notices at its next barrier; the robot must not move meanwhile)."""

    def __init__(self, robot: Robot, agent: AgentFleet) -> None:
        self._robot = robot
        self._agent = agent
        #: The inertial yaw last read by the mission (degrees), taken with its orientation
        #: estimate: what a restart needs, without reading the sensor once more.
        self.last_imu_deg: float | None = None

    def imu_yaw(self) -> float:
        self.last_imu_deg = float(self._robot.imu_yaw())
        return self.last_imu_deg

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def _check(self) -> None:
        dead = self._agent._stopped_for
        if dead is not None:
            raise AgentGone(dead, "its agent is gone (its liveliness ended)")

    def rotate(self, deg: float) -> Any:
        self._check()
        return self._robot.rotate(deg)

    def walk(self, m: float) -> Any:
        self._check()
        return self._robot.walk(m)


class AgentFleet:
    """The fleet as one agent sees it: robot ``me`` driven here (a :class:`RobotFleet` of one),
    the others through ``peers``. Implements :class:`fleetform.mission.Fleet`.

    Parameters
    ----------
    me, size : this robot's id; the fleet's size (ids 0 .. size - 1).
    robot : this agent's robot (facing the fleet's common initial orientation, its north).
    peers : the other agents' states and liveliness.
    on_death : "stop", "continue" or "rejoin" (module docstring).
    attempt : which time the fleet begins the mission (0 first; more after a rejoin).
    on_barrier : called with this fleet at every barrier (the agent saves its state there).
    radius : a robot's disc radius, metres (whether the plan allows going on without a robot).
    barrier_timeout_s : an agent that is alive but has not come to a barrier in this long is
        taken as stuck: the mission ends naming it.
    truth, clock, body_radius, search_params, control, sensing_range, frames_per_robot,
        recognizer : as :class:`RobotFleet`'s (``truth`` gives every robot's pose, for the record
        only).
    """

    def __init__(
        self,
        me: int,
        size: int,
        robot: Robot,
        peers: Peers,
        *,
        on_death: str = "stop",
        radius: float = 0.2,
        barrier_timeout_s: float = 120.0,
        attempt: int = 0,
        on_barrier: Callable[[AgentFleet], None] | None = None,
        search_params: SearchParams | None = None,
        control: ControlParams | None = None,
        sensing_range: float = CAMERA_RANGE_M,
        truth: Truth | None = None,
        clock: Clock | None = None,
        body_radius: float = BODY_RADIUS_M,
        frames_per_robot: int = 8,
        recognizer: Recognizer | None = None,
    ) -> None:
        if not 0 <= me < size:
            raise InputError(f"agent id {me}: must be within 0..{size - 1}")
        check_death_policy(on_death)
        self.me = me
        self._size = size
        self.peers = peers
        self.on_death_policy = on_death
        self.radius = radius
        self.barrier_timeout_s = barrier_timeout_s
        self.attempt = int(attempt)
        self.on_barrier = on_barrier
        self.guarded = _Guarded(robot, self)
        self.local = RobotFleet(
            {me: self.guarded},
            search_params=search_params,
            control=control,
            sensing_range=sensing_range,
            truth=truth,
            clock=clock,
            body_radius=body_radius,
            frames_per_robot=frames_per_robot,
            recognizer=recognizer,
        )
        self.frames = self.local.frames
        self.seq = 0
        self.label = "start"
        self.phase = ""
        self.gone: set[int] = set()  # dead peers the fleet goes on without
        self.deaths: dict[int, float] = {}  # peer -> wall time its death was seen
        self.trajectories: dict[int, Trajectory] = {}
        self._history: dict[int, dict[str, Any] | None] = {}
        self._plan_active = False
        self._stopped_for: int | None = None
        self.stopped_at: float | None = None
        self._lock = threading.Lock()
        self._finished = False
        self._failed: str | None = None
        peers.on_death(self._died)

    # -- the Fleet protocol -------------------------------------------------------------------
    @property
    def size(self) -> int:
        return self._size

    @property
    def body_radius(self) -> float:
        """A robot's body radius, metres (the mission refuses a profile radius below it)."""
        return self.local.body_radius

    @property
    def camera_range(self) -> float:
        """How far the robots' cameras recognise each other, metres (the mission refuses a
        profile sensing range beyond it)."""
        return self.local.camera_range

    @property
    def here(self) -> list[int]:
        return [self.me]

    def clock(self, robot: int) -> float:
        if robot == self.me:
            return self.local.clock(robot)
        return float(self.peers.states().get(robot, {}).get("clock", 0.0))

    def truth(self) -> FloatArray | None:
        return self.local.truth()

    def paths(self) -> list[list[list[float]]] | None:
        return self.local.paths()

    def orientation_deg(self, robot: int) -> float:
        return self.local.orientation_deg(robot)

    def stop(self) -> None:
        self.local.stop()

    def search(self, who: Sequence[int], *, first: bool, ctx: Context) -> dict[int, Report]:
        """The robots in ``who`` search one at a time, in that order; this robot's report.

        On the clock too, as in one process: robot j's turn begins when the searches before it
        have ended, by the clocks their states gave at the barrier before j's turn (j's own
        still from before its search, which comes after that barrier)."""
        out: dict[int, Report] = {}
        for j in who:
            if j == self.me:
                out.update(self.local.search([j], first=first, ctx=ctx))  # (waits its turn)
            else:
                ctx.wait_for_everyone([j])
            self.barrier(f"search {j}", needs_everyone=True)
        return out

    def measure(
        self,
        robot: int,
        expected: FloatArray,
        gate: float,
        samples: int,
        ctx: Context,
        neighbour: int | None = None,
    ) -> Any:
        if robot != self.me:
            return None  # measured in its own process
        if neighbour is not None and neighbour in self.gone:
            ctx.note(robot, f"its parent {neighbour}'s agent is gone: not corrected")
            return None
        return self.local.measure(robot, expected, gate, samples, ctx, neighbour)

    def walk(self, trajectories: Sequence[Trajectory], ctx: Context) -> dict[int, Moved]:
        """The plan's schedule, as :meth:`RobotFleet.walk`, every step of a group started
        together over the network."""
        self.trajectories = {int(t.robot): t for t in trajectories}
        self._plan_active = True
        out: dict[int, Moved] = {}
        for g, (members, k) in enumerate(
            schedule_groups(trajectories, self.local.control.walk_step_m)
        ):
            self.barrier(f"walk {g} start")
            ctx.wait_for_everyone([int(t.robot) for t in members])
            end = self.seq + k + 1
            mine = [t for t in members if int(t.robot) == self.me]
            moved: Moved | None = None
            if mine:
                done = [0]

                def ready(g: int = g, done: list[int] = done, end: int = end) -> None:
                    done[0] += 1
                    if self.seq + 1 >= end:  # pragma: no cover - walk_to takes exactly k steps
                        raise FleetformError("a walk took more steps than its group's")
                    self.barrier(f"walk {g} step {done[0]}")

                moved = self.local.walk_group(mine, k, ctx, on_ready=ready)[self.me]
            self.seq = end - 1  # a walk that ended early (blocked) goes straight to the end
            outcomes = self.barrier(f"walk {g} end", moved=moved)
            out.update(outcomes)
            if any(m.blocked for m in outcomes.values()):
                self._plan_active = False  # the fleet observes again and replans
                break
        return out

    def face(self, who: Sequence[int], orientation_deg: float, ctx: Context) -> dict[int, Moved]:
        moved = None
        if self.me in who:
            moved = self.local.face([self.me], orientation_deg, ctx)[self.me]
        return self.barrier("turn", moved=moved)

    def correct(
        self, commands: dict[int, MotionCommand], face_deg: float | None, ctx: Context
    ) -> dict[int, Moved]:
        moved = None
        mine = {i: c for i, c in commands.items() if i == self.me}
        if mine:
            moved = self.local.correct(mine, face_deg, ctx)[self.me]
        return self.barrier("correct", moved=moved)

    # -- keeping in step ------------------------------------------------------------------------
    def set_phase(self, phase: str) -> None:
        """The mission's phase as others see it (live display)."""
        self.phase = phase
        self._publish()

    def finish(self, failure: str | None, timeout_s: float = 10.0) -> set[int]:
        """The mission ended here: tell the others (with why, if it failed) and wait, within
        ``timeout_s``, until every live agent has ended too, so that none is left asking for
        this one's messages. Returns the peers that did not end in time or died meanwhile."""
        self._failed = failure
        self.phase = "ended"
        self.seq += 1
        self.label = "end"
        s = self.seq
        self._publish()
        deadline = time.monotonic() + timeout_s
        asked = 0.0
        while True:
            alive = self.peers.alive()
            states = self.peers.states()
            waiting = {
                j
                for j in range(self._size)
                if j != self.me and j in alive and j not in self.gone
                if not states.get(j, {}).get("failed") and _at(states.get(j)) < (self.attempt, s)
            }
            if not waiting or time.monotonic() > deadline:
                self._finished = True
                # Answer the others' last questions for a moment more (a peer still at a barrier
                # asks at most 1 s apart, one finishing every 0.25 s).
                time.sleep(1.0)
                return waiting
            now = time.monotonic()
            if now - asked > 0.25:
                self.peers.ask(sorted(waiting))
                asked = now
            self.peers.wait(0.05)

    def waiting(self, failure: str | None) -> None:
        """This attempt ended (a robot died) and the agent waits for it to come back."""
        self._failed = failure
        self.phase = "waiting"
        self._publish({"waiting": True})

    def _publish(self, extra: dict[str, Any] | None = None) -> None:
        state: dict[str, Any] = {
            "id": self.me,
            "attempt": self.attempt,
            "seq": self.seq,
            "what": self.label,
            "phase": self.phase,
            "clock": round(self.local.clock(self.me), 4),
            "moved": {str(s): m for s, m in self._history.items() if m is not None},
        }
        if self._failed is not None:
            state["failed"] = self._failed
        if extra:
            state.update(extra)
        self.peers.set_state(state)

    def barrier(
        self, label: str, *, moved: Moved | None = None, needs_everyone: bool = False
    ) -> dict[int, Moved]:
        """Come to the next barrier with how this robot's motion ended; return when every live
        agent has come to it, with how theirs ended (those that moved).

        Raises AgentGone naming a dead peer (unless the fleet may go on without it) or one that
        did not come within ``barrier_timeout_s``; FleetformError when a peer's barrier of the
        same count is another one (the copies of the mission disagree)."""
        self.seq += 1
        self.label = label
        s = self.seq
        self._history[s] = None if moved is None else _moved_json(moved)
        for old in [k for k in self._history if k <= s - _HISTORY]:
            del self._history[old]
        self._publish()
        if self.on_barrier is not None:
            self.on_barrier(self)
        here = (self.attempt, s)
        t0 = time.monotonic()
        asked, every = t0, _ASK_FIRST_S
        progress: dict[int, tuple[int, int]] = {}
        while True:
            self._check_deaths(needs_everyone)
            states = self.peers.states()
            behind = []
            for j in range(self._size):
                if j == self.me or j in self.gone:
                    continue
                st = states.get(j)
                at = _at(st)
                if st is not None and st.get("failed") and at[0] == self.attempt:
                    raise AgentGone(j, f"its mission ended: {st['failed']}")
                if at < here:
                    behind.append(j)
                elif at == here and st is not None and st.get("what") != label:
                    raise FleetformError(
                        f"robot {j}'s agent is at '{st.get('what')}' where this one is at "
                        f"'{label}': the copies of the mission disagree"
                    )
            if not behind:
                break
            now = time.monotonic()
            seen = {j: _at(states.get(j)) for j in behind}
            if seen != progress:  # a peer still moving on (a long walk) is not stuck
                progress, t0 = seen, now
            if now - t0 > self.barrier_timeout_s:
                raise AgentGone(
                    behind[0],
                    f"its agent did not come to '{label}' within {self.barrier_timeout_s:g} s",
                )
            if now - asked > every:
                # Its state may have been lost (or it is still busy): ask, less and less often.
                self.peers.ask(behind)
                asked, every = now, min(2.0 * every, _ASK_MAX_S)
            self.peers.wait(0.05)
        out: dict[int, Moved] = {}
        if moved is not None:
            out[self.me] = moved
        states = self.peers.states()
        for j in range(self._size):
            if j == self.me or j in self.gone:
                continue
            st = states.get(j, {})
            if _at(st)[0] != self.attempt:
                continue
            entry = st.get("moved", {}).get(str(s))
            if entry is not None:
                out[j] = _moved_from_json(entry)
        return out

    def _died(self, j: int) -> None:
        """The network's thread: peer j's liveliness ended. Under "stop" this robot is stopped
        now, not at its next barrier."""
        if j == self.me or j in self.deaths or self._finished:
            return
        last = self.peers.states().get(j, {})
        if last.get("what") == "end" and _at(last)[0] == self.attempt:
            return  # it ended its mission and left
        self.deaths[j] = time.time()
        log.warning("robot %d's agent is gone", j)
        if self.on_death_policy != "continue" or not self._may_go_on(j):
            with self._lock:
                if self._stopped_for is None:
                    self._stopped_for = j  # from now on the robot refuses to move
                    # stopMove interrupts a walk under way; not on the network's thread.
                    threading.Thread(target=self._stop_now, daemon=True).start()

    def _stop_now(self) -> None:
        try:
            self.local.stop()
        except Exception as exc:  # noqa: BLE001 - the main thread stops it again
            log.warning("could not stop robot %d: %s", self.me, exc)
        self.stopped_at = time.time()

    def _check_deaths(self, needs_everyone: bool) -> None:
        alive = self.peers.alive()
        for j in range(self._size):
            if j == self.me or j in self.gone:
                continue
            if j not in alive and j not in self.deaths:
                self._died(j)
        for j in sorted(self.deaths):
            if j in self.gone:
                continue
            if needs_everyone or self._stopped_for is not None or not self._may_go_on(j):
                raise AgentGone(j, "its agent is gone (its liveliness ended)")
            self.gone.add(j)
            log.warning("going on without robot %d: its trajectory keeps clear", j)

    def _may_go_on(self, j: int) -> bool:
        """Under "continue": the plan is agreed and robot j, standing anywhere on its trajectory,
        keeps 2 radii clear of every other robot's trajectory."""
        if self.on_death_policy != "continue" or not self._plan_active or not self.trajectories:
            return False
        dead = self.trajectories.get(j)
        if dead is None:
            return False
        a0, a1 = _segment(dead)
        for i, t in self.trajectories.items():
            if i == j or i in self.gone:
                continue
            b0, b1 = _segment(t)
            if _segment_distance(a0, a1, b0, b1) < 2.0 * self.radius:
                return False
        return True


def _at(state: dict[str, Any] | None) -> tuple[int, int]:
    """How far a peer has come: (attempt, barriers passed); (-1, 0) before its first state."""
    if state is None:
        return (-1, 0)
    return int(state.get("attempt", 0)), int(state.get("seq", 0))


def _segment(t: Trajectory) -> tuple[FloatArray, FloatArray]:
    return np.asarray(t.start, dtype=np.float64), np.asarray(t.goal, dtype=np.float64)


def _segment_distance(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> float:
    """The shortest distance between segments a0-a1 and b0-b1 (metres)."""

    def point(p: FloatArray, q0: FloatArray, q1: FloatArray) -> float:
        d = q1 - q0
        L = float(d @ d)
        u = 0.0 if L == 0.0 else min(1.0, max(0.0, float((p - q0) @ d) / L))
        return float(np.hypot(*(q0 + u * d - p)))

    def cross(o: FloatArray, p: FloatArray, q: FloatArray) -> float:
        return float((p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0]))

    d1, d2 = cross(b0, b1, a0), cross(b0, b1, a1)
    d3, d4 = cross(a0, a1, b0), cross(a0, a1, b1)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(point(a0, b0, b1), point(a1, b0, b1), point(b0, a0, a1), point(b1, a0, a1))


def _moved_json(m: Moved) -> dict[str, Any]:
    return {
        "blocked": m.blocked,
        "converged": m.converged,
        "other": m.other,
        "where": None if m.where is None else list(m.where),
    }


def _moved_from_json(d: dict[str, Any]) -> Moved:
    where = d.get("where")
    return Moved(
        blocked=bool(d.get("blocked", False)),
        converged=bool(d.get("converged", True)),
        other=None if d.get("other") is None else int(d["other"]),
        where=None if where is None else (float(where[0]), float(where[1])),
    )
