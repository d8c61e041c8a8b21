"""``fleetform agent``: one robot's agent, its mission over Zenoh, its record."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fleetform._fields import is_real
from fleetform._text import counted
from fleetform.errors import FleetformError, InputError, interrupting_signal
from fleetform.geometry import wrap_deg
from fleetform.mission import MissionParams, Phase, interrupted_result
from fleetform.profile import FleetProfile, check_body_radius, check_camera_range
from fleetform.robot import BODY_RADIUS_M, CAMERA_RANGE_M

if TYPE_CHECKING:
    from fleetform.mission import AgentFleet, MissionResult

__all__ = ["run_agent"]

log = logging.getLogger(__name__)


def run_agent(
    *,
    me: int,
    size: int | None,
    robot_url: str,
    fleet: str,
    profile: FleetProfile,
    params: MissionParams,
    config: Any,
    discover_s: float | None = None,
    drop: float = 0.0,
    delay_s: float = 0.0,
    seed: int = 0,
    on_death: str = "stop",
    join_timeout_s: float = 60.0,
    record: Path | None = None,
    state_file: Path | None = None,
    rejoin_timeout_s: float = 60.0,
    max_attempts: int = 3,
    progress: Callable[[str, Phase], None] | None = None,
    settle_s: float | None = None,
    recognizer: Any = None,
) -> dict[str, Any]:
    """Connect robot ``robot_url`` (NAOqi: a real NAO or a virtual one), join fleet ``fleet``
    over Zenoh, wait for the roster (ids 0 .. size - 1; or, with ``discover_s``, the agents seen
    within that window), run the mission, and return its record (``mission.json``'s fields,
    this agent's view, plus ``agent``: id, messages and bytes sent by kind, drops, refusals,
    deaths seen). The record is also written to ``record`` when given; its ``bus`` and its
    ``agent`` counts are what this agent sent until its link closed (the end's barrier too).
    ``seed`` seeds the faults' draws (which messages ``drop`` loses, how long ``delay_s``
    holds each), recorded as ``agent.fault_seed``: an agent seeds no world, its ``seed`` is null.

    ``state_file`` keeps what a restarted agent needs (its robot's orientation estimate and the
    inertial yaw then, the attempt): written at every barrier; an agent started again with it
    rejoins. Under ``on_death="rejoin"`` the others stop, wait ``rejoin_timeout_s`` for it, turn
    north and begin the mission again from where they stand (at most ``max_attempts`` in all).
    ``settle_s`` is how long a picture waits after a motion (``NaoqiRobot.settle_s``: by default
    1 / fps + 0.1 s for a real NAO's streaming camera, 0 for a virtual one). ``recognizer``:
    how the robot recognises the others (``fleetform.vision.Recognizer``; by default the shipped
    M-base and D-base, the simulated NAO's).

    The order keeps a robot that another process drives unharmed by an agent that leaves
    early: the Zenoh session opens first (a --listen port in use is said before the robot is
    reached), the robot is then only connected to (read from: whether it is virtual, which NAO
    it is), the fleet gathers (an agent twice under one id, agents given one robot, other fleet
    sizes: each leaves), and only then is the robot woken and stood. An agent that leaves
    before that sends its robot nothing, not even ``stopMove``.

    Raises InputError, before the robot is reached, for a bad roster or member, a
    ``state_file`` of ``-`` (it is read back: a file), a configuration that listens nowhere and
    connects nowhere, or a profile whose radius is below a NAO's body
    (``fleetform.robot.BODY_RADIUS_M``: the plan would walk the NAOs into each other);
    FleetformError when the Zenoh session cannot open, the robot cannot be reached or the fleet
    does not gather.
    """
    from fleetform._io import write_json_atomic
    from fleetform.agent._zenoh import ZenohLink, check_reachable
    from fleetform.naoqi import NaoqiRobot, normalize_url

    check_roster(fleet, me, size, discover_s)  # before the robot is reached
    check_state_file(state_file)
    robot_url = normalize_url(robot_url)
    check_body_radius(profile, BODY_RADIUS_M)
    check_camera_range(profile, CAMERA_RANGE_M)
    check_reachable(config)
    t0 = time.time()
    roster = size if size is not None else 1000
    link = ZenohLink(fleet, me, roster, config, drop=drop, delay_s=delay_s, seed=seed)
    robot: Any = None
    try:
        try:
            robot = NaoqiRobot(robot_url, name=f"{me} ({robot_url})", stand=False)
        except FleetformError as exc:
            link.leave(str(exc))  # (the others stop waiting for this robot, and say why)
            raise
        virtual = robot.is_virtual()
        if settle_s is not None:
            robot.settle_s = float(settle_s)  # (as `mission --naoqi --settle`)
        elif virtual:
            robot.settle_s = 0.0  # a virtual camera renders on demand: no stale frames
        with link:
            link.announce_robot(robot.identity(), robot_url)
            parts = _setting_parts(profile, params, on_death)
            link.announce_settings(parts)
            size = _gather(link, fleet, size, discover_s, join_timeout_s, parts)
            robot.stand()  # the fleet is whole: the robot is this agent's
            others = [j for j in range(size) if j != me]
            attempt = 0
            restored = _read_state(state_file, fleet, me, on_death)
            if restored is not None:
                attempt = _rejoin(link, others, robot, restored, params, join_timeout_s)
            attempts = _Attempts(
                me, size, robot, link, fleet, profile, params,
                virtual=virtual, on_death=on_death, state_file=state_file, progress=progress,
                max_attempts=max_attempts, rejoin_timeout_s=rejoin_timeout_s,
                recognizer=recognizer,
            )  # fmt: skip

            def interrupted(mission: MissionResult | None) -> None:
                """Ctrl-C or a stop signal (the robot was stopped): ``mission`` as far as it
                went, this agent's record when it keeps one."""
                if mission is not None and record is not None:
                    data = mission.to_json(seed=None)
                    own = _agent_record(me, robot_url, fleet, t0, restored, seed)
                    data["agent"] = {**own, "interrupted": True}
                    _final_counts(data, link)
                    write_json_atomic(record, data)

            try:
                agent, result, attempt = attempts.run_from(attempt)
            except BaseException as exc:
                interrupted(interrupted_result(exc))
                raise
            try:
                late = agent.finish(result.failure)
            except BaseException as exc:
                # while waiting for the others' end: its own mission had ended
                interrupted(result if interrupting_signal(exc) is not None else None)
                raise
            finally:
                if state_file is not None:
                    _end_state(state_file)  # (after the end's barrier: a later run starts afresh)
            # (an agent seeds no world: ``seed`` stays null, its own seed is ``fault_seed``)
            data = result.to_json(seed=None)
            data["agent"] = {
                **_agent_record(me, robot_url, fleet, t0, restored, seed),
                "deaths": {str(k): round(v, 3) for k, v in agent.deaths.items()},
                "stopped_at": None if agent.stopped_at is None else round(agent.stopped_at, 3),
                "gone": sorted(agent.gone),
                "drop": drop,
                "not_ended": sorted(late),
                "attempt": attempt,
                "earlier_attempts": attempts.earlier,
                "interrupted": False,
            }
        # the link closed: every message counted, the end's barrier and its answers too
        _final_counts(data, link)
    finally:
        link.close(flush=False)  # (closed already, but when the robot could not be reached)
        if robot is not None:
            robot.close()  # (stops it only if this agent commanded it)
    if record is not None:
        write_json_atomic(record, data)
    return data


def _final_counts(data: dict[str, Any], link: Any) -> None:
    """The record's ``bus`` and ``agent`` counts as they stand now (the mission's result took
    them before the end's barrier): what this agent sent, by kind and in all, and when it
    ended; the counts ``_agent_record`` leaves out."""
    data["bus"] = {"messages": link.sent_messages, "bytes": link.sent_bytes}
    data["agent"]["messages"] = dict(link.sent_by_kind)
    data["agent"]["bytes"] = dict(link.bytes_by_kind)
    data["agent"]["dropped"] = link.dropped
    data["agent"]["refused"] = link.refused
    data["agent"]["ended"] = round(time.time(), 3)


def _agent_record(
    me: int, url: str, fleet: str, t0: float, restored: Any, seed: int
) -> dict[str, Any]:
    """The ``agent`` part of an agent's record known without the fleet's end (an interrupted
    agent's whole part; ``run_agent`` adds the deaths, the late agents and the attempts), but
    the counts and the end, which ``_final_counts`` adds once they stand."""
    return {
        "id": me,
        "url": url,
        "fleet": fleet,
        "fault_seed": seed,
        "started": round(t0, 3),
        "restarted": restored is not None,
    }


def check_state_file(state_file: Path | None) -> None:
    """InputError for a state file of ``-``: the state is written at every barrier and read back
    by a restarted agent, which standard output and standard input cannot do."""
    from fleetform._io import is_stdout

    if is_stdout(state_file):
        raise InputError(
            "--state -: the state is written at every barrier and read back on a restart; "
            "give a file"
        )


def check_roster(fleet: str, me: int, size: int | None, discover_s: float | None) -> None:
    """InputError for a roster given both ways (``size`` and ``discover_s``) or neither, a fleet
    name that is not one key chunk, or an id outside the roster: ``run_agent``'s first check."""
    from fleetform.agent._zenoh import check_member

    check_member(fleet, me, size)
    if discover_s is not None and not (is_real(discover_s) and 0.0 <= discover_s < math.inf):
        # (inf ended the gathering in time.sleep's OverflowError)
        raise InputError(f"--discover {discover_s}: must be a finite number of seconds >= 0")
    if size is not None and discover_s is not None:
        raise InputError(
            "--robots N and --discover S exclude each other: the roster is ids 0..N-1, or the "
            "agents seen within S seconds; give one"
        )
    if size is None and discover_s is None:
        raise InputError("give the fleet's size (--robots N) or a discovery window (--discover S)")


def _gather(
    link: Any,
    fleet: str,
    size: int | None,
    discover_s: float | None,
    join_timeout_s: float,
    parts: dict[str, Any] | None = None,
) -> int:
    """The fleet's size, once all of it has joined: ``size``, or with ``discover_s`` the number
    of agents seen within that window (then also ``link.size``). Raises InputError when another
    agent runs with this one's id, or, ``parts`` given (the mission's ``setting_parts``), when
    agents were started with other settings (found out here, before any robot searched: the
    plan phase found it only after every robot's whole search); FleetformError when the ids
    seen are not 0..N-1 or some robot does not join within ``join_timeout_s``."""
    if discover_s is not None:
        time.sleep(discover_s)
        seen = sorted(link.alive())
        _check_unique(link, fleet)
        twice = sorted(link.duplicates() | link.ever_duplicated)
        if twice:
            # (Zenoh merges the twins' alive tokens: the roster would count them as one)
            raise FleetformError(
                f"discovery: robot(s) {twice} were started in more than one agent; every agent "
                "needs its own --id"
            )
        if seen != list(range(len(seen))):
            raise FleetformError(f"discovery: the agents seen are {seen}; ids must be 0..N-1")
        size = len(seen)
        link.size = size
    assert size is not None
    link.announce_size(size)
    missing = link.wait_for(range(size), join_timeout_s, sizes=True)
    _check_unique(link, fleet)
    _check_robots(link)
    _check_sizes(link, size, discover_s is not None)
    shared = sorted(link.ever_shared)
    if shared:
        raise FleetformError(
            f"robot(s) {shared} were given one NAO: their agents leave, and fleet {fleet!r} "
            "cannot gather; give every agent its own --robot"
        )
    if missing and parts is not None:
        # an agent that found the settings differ first left at once: its settings, heard as
        # it gathered, say why better than its leaving does (or than a join that timed out)
        _check_settings(link, size, parts, wait_s=0.0)
    left = {j: why for j, why in sorted(link.left.items()) if j in missing}
    if left:
        said = "; ".join(why or f"robot {j}: no reason given" for j, why in left.items())
        raise FleetformError(
            f"robot(s) {sorted(left)} left fleet {fleet!r} before it gathered (their agents "
            f"said why): {said}"
        )
    if missing:
        twice = sorted(link.ever_duplicated)
        hint = (
            f"; robot(s) {twice} were started in more than one agent: was a missing robot's "
            "agent given another's --id?"
            if twice
            else ""
        )
        raise FleetformError(
            f"robot(s) {sorted(missing)} did not join fleet {fleet!r} within "
            f"{join_timeout_s:g} s{hint}{_reach_hint(link)}"
        )
    if parts is not None:
        _check_settings(link, size, parts)
    return size


#: How long a gathered agent waits for the others' settings (a token each, announced before
#: their size: here already, but for a network's delay); one not heard is left to the plan phase.
SETTINGS_WAIT_S = 3.0


def _check_settings(
    link: Any, size: int, parts: dict[str, Any], wait_s: float = SETTINGS_WAIT_S
) -> None:
    """InputError when agents announced other settings than ``parts`` (this agent's, which it
    announced before it gathered): every agent leaves before its robot is woken, each naming the
    others and what differs. The others are told (``leave``): one that had not yet seen this
    agent's settings, or not yet gathered, waited out its whole --join-timeout for an agent gone,
    then blamed the network."""
    from fleetform.mission._mission import settings_differ

    heard = link.settings([j for j in range(size) if j != link.me], wait_s)
    # an agent's other settings, if it ever announced any (a twin may announce the same)
    known = {j: next((v for v in got if v != parts), parts) for j, got in heard.items() if got}
    text = settings_differ(known, parts)
    if text:
        link.leave(text)
        raise InputError(text)


def _setting_parts(profile: FleetProfile, params: MissionParams, on_death: str) -> dict[str, Any]:
    """What this agent's mission will be carried out with (the plan phase's ``setting_parts``,
    with the localization the mission derives from the profile)."""
    from fleetform.mission import LocalizeSettings
    from fleetform.mission._mission import setting_parts

    return setting_parts(profile, params, LocalizeSettings.from_profile(profile), on_death)


def _reach_hint(link: Any) -> str:
    """What a failed join says of this agent's links: the peers it reached; other fleets on the
    network (a --fleet typed otherwise); and, when it reached nobody, the endpoints it was to
    connect to (a typo in one is visible there). An agent that reached its peers blamed its
    --connect endpoints all the same, when the missing agent had left at once (its NAO out of
    reach) or was never started."""
    peers = link.peers()
    seen = link.agents_seen()
    others = link.other_fleets()
    elsewhere = "".join(
        f"; agents of fleet {name!r} are on this network (robots {', '.join(map(str, ids))}): "
        "was every --fleet typed alike?"
        for name, ids in others.items()
    )
    if peers and seen:  # (agents of this fleet: not a router or another fleet's session)
        return (
            f"; this agent reached {counted(peers, 'Zenoh peer')}{elsewhere} (a missing robot's "
            "agent was not started, or left at once: its console says why, e.g. its NAO out of "
            "reach)"
        )
    if seen:
        # (twins, or agents that left for another reason: reached, but gone by now)
        reached = f"this agent had reached {counted(seen, 'other agent')}, none still connected"
    else:
        reached = "this agent reached no other agent"
    endpoints = list(getattr(link, "connect", []))
    tried = (
        f" (--connect {', '.join(endpoints)}: is each right, and does an agent listen there?)"
        if endpoints
        else " (no --connect endpoint: the others must connect to this one's --listen)"
    )
    return f"; {reached}{elsewhere}{tried}"


def _check_sizes(link: Any, size: int, discovered: bool) -> None:
    """InputError when agents announced another fleet size than this one's: each names the
    others (an agent started with another ``--robots`` waits for robots that never come, or is
    never waited for, and the others blamed robots that were only waiting)."""
    other = link.other_sizes()
    if not other:
        return
    by_size: dict[int, list[int]] = {}
    for who, sizes in other.items():
        for n in sizes:
            by_size.setdefault(n, []).append(who)
    same = sorted(j for j, v in link.sizes().items() if v == {size} and j != link.me)
    here = f"this agent (robot {link.me})" + (f" and robot(s) {same}" if same else "")
    mine = f"a fleet of {size} found by --discover" if discovered else f"--robots {size}"
    theirs = "; ".join(
        # (their announced size only: given by --robots or found by --discover)
        f"robot(s) {sorted(ids)} running a fleet of {n}"
        for n, ids in sorted(by_size.items())
    )
    raise InputError(
        f"the agents were started with different fleet sizes: {here} with {mine}, {theirs}: "
        "give every agent the same --robots"
    )


def _check_robots(link: Any) -> None:
    """InputError when another agent announced the NAO this one drives (``--robot`` given
    twice, or one NAO by two addresses): both leave, neither having woken it."""
    others = link.sharing_my_robot()
    if others:
        ids = [str(j) for j in sorted([link.me, *others])]
        both = ", ".join(ids[:-1]) + f" and {ids[-1]}"
        raise InputError(
            f"robots {both} were given one NAO (this agent, robot {link.me}, reaches it at "
            f"{link.robot_url}): give every agent its own --robot"
        )


def _check_unique(link: Any, fleet: str) -> None:
    """InputError when another agent holds this agent's id: both leave (neither is the robot's
    one agent), and a twin that finds a fleet already running leaves it unharmed (Zenoh merges
    their ``alive`` tokens: the twin's going is no death)."""
    if link.twinned() or link.held_twice():
        raise InputError(
            f"another agent runs as robot {link.me} in fleet {fleet!r} too: give every agent "
            "its own --id (an agent killed a moment ago is seen leaving within Zenoh's lease, "
            "10 s by default)"
        )


@dataclass
class _Attempts:
    """One agent's attempts at the mission: the first, and under ``on_death="rejoin"`` one more
    after each death once the dead have rejoined (at most ``max_attempts`` in all).
    ``earlier`` lists the attempts given up, with their failure."""

    me: int
    size: int
    robot: Any
    link: Any
    fleet: str
    profile: FleetProfile
    params: MissionParams
    virtual: bool
    on_death: str
    state_file: Path | None
    progress: Callable[[str, Phase], None] | None
    max_attempts: int
    rejoin_timeout_s: float
    recognizer: Any = None
    earlier: list[dict[str, Any]] = field(default_factory=list)

    def run_from(self, attempt: int) -> tuple[AgentFleet, MissionResult, int]:
        """Run from ``attempt`` on; the last attempt's agent, its result and its number."""
        from fleetform.control import Heading, rotate_to, run

        link, robot = self.link, self.robot
        while True:
            link.new_attempt(attempt)
            agent = self._agent(attempt)
            agent.barrier("start", needs_everyone=True)  # everyone stands still
            result = self._mission(agent)
            if result.success or self.on_death != "rejoin" or attempt >= self.max_attempts - 1:
                break
            link.wait(0.5)  # a death is seen by everyone within milliseconds
            if not link.ever_died:
                break  # not a death: nothing to wait for
            # Wait for the dead agent(s) to come back, then begin again from here.
            agent.waiting(result.failure)
            missing = link.wait_for(range(self.size), self.rejoin_timeout_s)
            if missing:
                break
            self.earlier.append({"attempt": attempt, "failure": result.failure})
            log.warning("robot(s) rejoined: the fleet begins again (attempt %d)", attempt + 1)
            # The stopped attempt's robot refuses to move: turn with the robot itself.
            run(rotate_to(Heading(robot, agent.orientation_deg(self.me)), 0.0, self.params.control))
            link.ever_died.clear()
            attempt += 1
        return agent, result, attempt

    def _agent(self, attempt: int) -> AgentFleet:
        """This robot's agent for one attempt, its state saved at every barrier when asked."""
        from fleetform.mission import AgentFleet

        robot, virtual, params, profile = self.robot, self.virtual, self.params, self.profile
        return AgentFleet(
            self.me,
            self.size,
            robot,
            self.link,
            on_death=self.on_death,
            radius=profile.radius,
            attempt=attempt,
            on_barrier=None if self.state_file is None else _saver(self.state_file, self.fleet),
            search_params=params.search,
            control=params.control,
            sensing_range=profile.sensing_range,
            truth=robot.fleet_true_poses if virtual else None,
            clock=(lambda _k: robot.sim_clock()) if virtual else None,
            body_radius=BODY_RADIUS_M,
            frames_per_robot=params.frames_per_robot,
            recognizer=self.recognizer,
        )

    def _mission(self, agent: AgentFleet) -> MissionResult:
        """Run the mission once with ``agent``; each phase begun is also its state's phase."""
        from fleetform.mission import run_mission

        progress = self.progress

        def show(event: str, phase: Phase, agent: AgentFleet = agent) -> None:
            if event == "begin":
                agent.set_phase(phase.name)
            if progress is not None:
                progress(event, phase)

        return run_mission(
            agent, profile=self.profile, params=self.params, bus=self.link, progress=show
        )


def _read_state(
    path: Path | None, fleet: str, me: int, on_death: str = "rejoin"
) -> dict[str, Any] | None:
    """A restarted agent's state: what it wrote before it died, if of this fleet and robot, of a
    mission that did not end, and under ``on_death="rejoin"`` (the only policy under which the
    others wait for a dead robot). A state file used again for a fresh run made every agent take
    itself for restarted, and turn its robot by an old run's estimate."""
    import json

    if path is None or not path.exists():
        return None
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        log.warning("%s: unreadable; starting afresh", path)
        return None
    if not isinstance(state, dict) or state.get("fleet") != fleet or state.get("id") != me:
        return None
    if state.get("ended"):
        log.info("%s: its mission ended; starting afresh", path)
        return None
    if on_death != "rejoin":
        log.warning(
            "%s: a state of a mission that did not end, but under --on-death %s nobody waits for "
            "a robot to rejoin; starting afresh",
            path,
            on_death,
        )
        return None
    return dict(state)


def _end_state(path: Path) -> None:
    """Mark the state file of a mission that ended (``"ended": true``): nothing to rejoin."""
    import json

    from fleetform._io import write_json_atomic

    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return
    if isinstance(state, dict):
        write_json_atomic(path, {**state, "ended": True})


def _saver(path: Path, fleet: str) -> Callable[[Any], None]:
    """Write the state a restart needs at every barrier. The inertial yaw is the one the mission
    last read (reading it again would also draw a simulated sensor's noise, and so change the
    mission)."""
    from fleetform._io import write_json_atomic

    def save(agent: Any) -> None:
        write_json_atomic(
            path,
            {
                "fleet": fleet,
                "id": agent.me,
                "attempt": agent.attempt,
                "seq": agent.seq,
                "orientation_deg": wrap_deg(agent.local.headings[agent.me].orientation_deg),
                "imu_deg": agent.guarded.last_imu_deg,
            },
        )

    return save


def _rejoin(
    link: Any,
    others: list[int],
    robot: Any,
    restored: dict[str, Any],
    params: MissionParams,
    timeout_s: float,
) -> int:
    """A restarted agent: learn from the others' states which attempt the fleet begins next,
    and turn its robot north (its orientation: the estimate it saved, plus what the inertial
    unit turned since). Returns the attempt to join."""
    from fleetform.control import Heading, rotate_to, run

    deadline = time.monotonic() + timeout_s
    states: dict[int, dict[str, Any]] = {}
    while time.monotonic() < deadline:
        link.ask(others)
        link.wait(0.25)
        states = link.states()
        if all(j in states for j in others):
            break
    attempt = int(restored.get("attempt", 0)) + 1
    for st in states.values():
        a = int(st.get("attempt", 0))
        attempt = max(attempt, a + 1 if (st.get("failed") or st.get("waiting")) else a)
    saved_imu = restored.get("imu_deg")
    # No inertial reading before its death: the robot had not moved since it was placed.
    turned = 0.0 if saved_imu is None else robot.imu_yaw() - float(saved_imu)
    orientation = wrap_deg(float(restored.get("orientation_deg", 0.0)) + turned)
    log.warning(
        "restarted: rejoining at attempt %d, orientation %.1f deg by the saved estimate",
        attempt,
        orientation,
    )
    run(rotate_to(Heading(robot, orientation), 0.0, params.control))
    return attempt
