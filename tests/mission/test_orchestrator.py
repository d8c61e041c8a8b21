"""The mission's decisions, on a scripted fleet (no simulator): bounds, failures, messages."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from fleetform.control import displacement
from fleetform.errors import InputError
from fleetform.localize import Report
from fleetform.mission import InProcessBus, MissionParams, Moved, run_mission
from fleetform.mission import _mission as mission_module
from fleetform.mission._bus import RESCANS
from fleetform.profile import PROFILES, load_profile


class ScriptedFleet:
    """Robots that see exactly, walk exactly and may be told to be blocked."""

    def __init__(self, positions: Any, *, blocked: int | None = None) -> None:
        self.p = np.asarray(positions, dtype=np.float64).copy()
        self.blocked = blocked
        self.stops = 0
        self.steps_aside = 0
        self.t = 0.0

    @property
    def size(self) -> int:
        return len(self.p)

    def search(self, who, *, first, ctx):
        out = {}
        for i in who:
            rel = self.p - self.p[i]
            near = [j for j in range(self.size) if j != i and np.hypot(*rel[j]) <= 1.45]
            out[i] = Report(id=i, neighbors=rel[near])
        self.t += 10.0
        return out

    def walk(self, trajectories, ctx):
        out = {}
        for t in trajectories:
            i = int(t.robot)
            if i == self.blocked:  # by a wall, where the robot stands
                out[i] = Moved(blocked=True, other=None, where=(self.p[i, 0], self.p[i, 1]))
                continue
            self.p[i] += displacement(float(t.heading), float(t.distance))
            out[i] = Moved()
        self.t += 10.0
        return out

    def face(self, who, orientation_deg, ctx):
        return {}

    def orientation_deg(self, robot):
        return 0.0

    def measure(self, robot, expected, gate, samples, ctx, neighbour=None):
        return self.p[neighbour] - self.p[robot]

    def correct(self, commands, face_deg, ctx):
        for i, c in commands.items():
            self.p[i] += displacement(c.heading, c.walk)
        if face_deg is None:
            self.steps_aside += 1
        return {i: Moved() for i in commands}

    def clock(self, robot):
        return self.t

    def truth(self):
        return np.column_stack([self.p, np.zeros(self.size)])

    def paths(self):
        return None

    def stop(self):
        self.stops += 1


TRIANGLE = [(0.0, 0.0), (0.8, 0.1), (0.2, 0.9)]


def test_a_scripted_fleet_builds_the_pyramid_exactly():
    fleet = ScriptedFleet(TRIANGLE)
    result = run_mission(fleet)
    assert result.success and result.failure is None
    assert result.max_error_m < 1e-6
    assert result.bus_messages == 3 + 3  # one report and one plan digest per robot


def test_a_walk_blocked_again_after_the_replan_ends_the_mission_naming_the_robot():
    fleet = ScriptedFleet(TRIANGLE, blocked=1)
    result = run_mission(fleet)
    assert not result.success
    x, y = fleet.p[1]  # it says what it touched, where, and how often
    assert result.failure.startswith(
        f"walk: robot 1: walk blocked at contact with a wall or an obstacle at ({x:.2f}, {y:.2f}),"
    )
    assert result.failure.endswith("(2 contacts in all), and no replan left")
    names = [p.name for p in result.phases]
    assert names.count("walk") == 2 and names.count("search") == 2  # observed again, replanned
    assert len(result.contacts) == 2 and fleet.stops >= 2


class NaoFleet(ScriptedFleet):
    """The scripted robots with a NAO's body, as ``RobotFleet`` and ``AgentFleet`` have."""

    body_radius = 0.15


class Untouchable:
    """A robot nothing may be asked of."""

    def __getattr__(self, name: str) -> Any:
        raise AssertionError(f"the robot was asked for {name}")


# a radius the planner takes (it plans point robots too), smaller than a NAO
POINTS = dataclasses.replace(PROFILES["nao"], name="points", radius=0.1)
TOO_SMALL = (
    "field 'radius': must be at least 0.15 m, the robots' body radius, got 0.1 (the plan would "
    "walk their bodies into each other)"
)


def test_a_profile_radius_below_the_robots_bodies_is_refused_before_anything_moves(tmp_path):
    """The library refuses what ``fleetform mission --profile`` refuses, in the same words: a
    plan for discs smaller than the bodies would walk the NAOs into each other."""
    fleet = NaoFleet(TRIANGLE)
    with pytest.raises(InputError) as exc:
        run_mission(fleet, profile=POINTS)
    assert str(exc.value) == f"profile points: {TOO_SMALL}"
    assert fleet.t == 0.0 and fleet.stops == 0  # nobody searched
    np.testing.assert_array_equal(fleet.p, TRIANGLE)
    # read from a file, the profile is named by the file to edit
    path = tmp_path / "points.json"
    path.write_text('{"base": "nao", "name": "points", "radius": 0.1}')
    with pytest.raises(InputError) as exc:
        run_mission(NaoFleet(TRIANGLE), profile=load_profile(path))
    assert str(exc.value) == f"{path}: {TOO_SMALL}"
    # robots on the Robot protocol are NAOs unless ``body_radius`` says otherwise
    with pytest.raises(InputError, match="at least 0.15 m"):
        run_mission([Untouchable(), Untouchable(), Untouchable()], profile=POINTS)


def test_a_fleet_without_bodies_or_with_smaller_ones_takes_a_smaller_radius():
    """The 2D study's disc robots (a fleet with no ``body_radius``) plan with any radius the
    planner takes; so do robots with bodies no larger than the discs."""
    assert run_mission(ScriptedFleet(TRIANGLE), profile=POINTS).success
    small = NaoFleet(TRIANGLE)
    small.body_radius = 0.1
    assert run_mission(small, profile=POINTS).success


class _AmbiguousForever:
    ready = False
    must_search = (0,)
    ambiguous = ((0, 0),)
    disagreements = 0
    unexplained = False
    components = ((0, 1, 2),)
    ids = np.arange(3)
    neighbor_ids = ((1,), (0,), (0,))
    common_frame_robot = 0
    pairs = ()

    def partial_positions(self):
        return np.zeros((3, 2))

    def not_ready_text(self, then=None):
        return f"1 detection(s) fit two identifications: {then or 'robots 0 must search again'}"

    @property
    def positions(self):
        from fleetform.errors import DisconnectedFleetError

        raise DisconnectedFleetError(
            "1 detection(s) fit two identifications", components=[[0, 1, 2]], must_search=[0]
        )


def test_steps_aside_are_bounded_and_the_failure_says_why(monkeypatch):
    import fleetform.localize as localize

    monkeypatch.setattr(mission_module._Mission, "localize_all", lambda self: _AmbiguousForever())
    monkeypatch.setattr(localize, "step_aside", lambda loc, reports, **kw: (0, np.array([0.1, 0])))
    fleet = ScriptedFleet(TRIANGLE)
    result = run_mission(fleet, params=MissionParams(steps_aside=2, rescan_rounds=1))
    assert fleet.steps_aside == 2
    names = [p.name for p in result.phases]
    assert names.count("step-aside") == 2
    # each observation searched again once from the same spot: 3 observations x (1 + 1)
    assert names.count("search") == 6
    assert result.failure.startswith("localize") and "fit two identifications" in result.failure
    assert fleet.stops >= 1


def _scripted_mission(fleet: ScriptedFleet, bus: InProcessBus | None = None) -> Any:
    """A mission of the NAO profile over ``fleet``, its steps called one by one."""
    profile = mission_module.get_profile("nao")
    return mission_module._Mission(
        fleet,
        profile,
        MissionParams(),
        InProcessBus() if bus is None else bus,
        mission_module.LocalizeSettings.from_profile(profile),
        None,
    )


def test_every_search_made_again_reaches_the_others():
    fleet = ScriptedFleet(TRIANGLE)
    bus = InProcessBus()
    m = _scripted_mission(fleet, bus)
    again = fleet.search([1], first=False, ctx=m)[1]
    m.exchange(RESCANS, {1: again}, [1])
    m.exchange(RESCANS, {1: again}, [1])
    got = m.received(RESCANS, 0)
    assert [r.id for r in got] == [1, 1]


def test_robots_that_wait_for_each_other_wait_on_the_clock():
    fleet = ScriptedFleet(TRIANGLE)
    m = _scripted_mission(fleet)
    m.begin("walk", "test")
    m._waited = [0.0, 2.0, 5.0]
    m.sync([0, 1])
    assert m.now(0) == pytest.approx(m.now(1))
    m.wait_for_everyone([0, 1])
    assert m.now(0) == pytest.approx(m.now(2)) == pytest.approx(m.now(1))
    m.end()
    assert m.phases[-1].sim_seconds == pytest.approx(5.0)


def test_robots_that_received_the_same_bytes_share_one_parse(monkeypatch):
    """In one process every robot receives every report: the in-process bus decodes each
    message once and robots that got the very same bytes parse them once (the 2D study's 300
    robots spent 100 of 116 s parsing the same reports 300 times)."""
    import fleetform.localize as localize

    calls = []
    real = localize.parse_reports
    monkeypatch.setattr(
        localize, "parse_reports", lambda *a, **kw: calls.append(1) or real(*a, **kw)
    )
    fleet = ScriptedFleet(TRIANGLE)
    m = _scripted_mission(fleet)
    m.exchange(mission_module.REPORTS, fleet.search([0, 1, 2], first=True, ctx=m), [0, 1, 2])
    got = [m.received(mission_module.REPORTS, i) for i in range(3)]
    assert len(calls) == 1 and got[0] is got[1] is got[2]
    assert [r.id for r in got[0]] == [0, 1, 2]
    # a robot that hears something else parses its own
    m.exchange(mission_module.REPORTS, {1: Report(id=1, neighbors=np.zeros((0, 2)))}, [1])
    assert [r.count for r in m.received(mission_module.REPORTS, 0)] == [2, 0, 2]
    assert len(calls) == 2


def _turn(theta_deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(theta_deg)), np.sin(np.radians(theta_deg))
    return np.array([[c, -s], [s, c]])


class TurnedFleet(ScriptedFleet):
    """The scripted robots, all facing ``heading_deg`` in the world when the mission begins: each
    sees and walks in its own fixed frame, whose north is where it faces, and the world's truth
    is that frame turned by ``heading_deg`` and placed at ``origin``. ``drift`` (robot, (dx, dy)
    in its fixed frame) is added to that robot's walk: it ends where it was not sent."""

    ORIGIN = np.array([1.5, -0.7])

    def __init__(self, world_positions: Any, heading_deg: float, drift=None) -> None:
        self.R = _turn(heading_deg)
        self.theta = np.radians(heading_deg)
        super().__init__((np.asarray(world_positions) - self.ORIGIN) @ self.R)  # R^T p
        self.drift = drift

    def walk(self, trajectories, ctx):
        out = super().walk(trajectories, ctx)
        if self.drift is not None:
            self.p[self.drift[0]] += self.drift[1]
        return out

    def truth(self):
        world = self.p @ self.R.T + self.ORIGIN
        return np.column_stack([world, np.full(self.size, self.theta)])


HEADINGS = [0.0, 90.0, -136.0, 180.0]


@pytest.mark.parametrize("heading", HEADINGS)
def test_a_right_pyramid_is_judged_right_whichever_way_the_fleet_faced(heading):
    """The fleet's common frame is a robot's fixed frame, turned against the world as the robots
    faced at the start: the errors compare the pattern with what was built in that frame (at
    90 deg a correct pyramid was judged 1.1 m off before)."""
    fleet = TurnedFleet(TRIANGLE, heading)
    result = run_mission(fleet)
    assert result.success and result.reason is None
    assert result.max_error_m < 1e-6
    # the record places the planned slots in the world where the robots stand
    x, y, theta_deg = result.common_to_world
    assert theta_deg == pytest.approx(heading)
    slots = np.asarray(result.plan.slots) @ _turn(theta_deg).T + (x, y)
    np.testing.assert_allclose(slots[result.plan.assignment], fleet.truth()[:, :2], atol=1e-9)


@pytest.mark.parametrize("heading", HEADINGS)
def test_the_record_gives_the_papers_relative_errors_of_each_follower(heading):
    """Section 5.1.1's e_d = d_ij - d_e and e_phi = phi_ij - phi_e, as the paper's real
    experiment reports them: a follower left 5 cm further from its parent along their line has
    e_d = +5 cm and e_phi = 0; one left 5 cm across it has e_d of a fraction of a millimetre and
    e_phi = atan(5 / 80), positive when it is to the outside, at every heading of the fleet."""
    exact = run_mission(TurnedFleet(TRIANGLE, heading))
    plan = exact.plan
    assert all(e["distance_error_m"] == 0 and e["angle_error_deg"] == 0 for e in exact.errors)
    follower = next(i for i in range(3) if plan.parent[plan.assignment[i]] >= 0)
    parent = [
        k for k, s in enumerate(plan.assignment) if s == plan.parent[plan.assignment[follower]]
    ]
    slots = np.asarray(plan.slots)  # the common frame: the fleet's fixed frames, where it drifts
    along = slots[plan.assignment[follower]] - slots[plan.assignment[parent[0]]]
    along /= np.hypot(*along)
    across = np.array([-along[1], along[0]])
    for drift, e_d, e_phi in ((0.05 * along, 0.05, 0.0), (0.05 * across, None, 3.58)):
        fleet = TurnedFleet(TRIANGLE, heading, drift=(follower, drift))
        got = run_mission(fleet, params=MissionParams(closed_loop=False)).to_json()["errors"]
        error = next(e for e in got if e["robot"] == follower)
        assert error["parent"] == parent[0]
        if e_d is not None:
            assert error["distance_error_m"] == pytest.approx(e_d, abs=1e-4)
        else:
            assert 0 < error["distance_error_m"] < 0.002
        # wider (positive) when the drift takes it away from the pyramid's axis, to its side
        planned = np.subtract(
            *plan.slots_pyramid[[plan.assignment[follower], plan.assignment[parent[0]]]]
        )
        outward = np.sign(planned[0]) * (plan.frame.rotation.T @ drift)[0]
        assert error["angle_error_deg"] == pytest.approx(np.sign(outward) * e_phi, abs=0.01)
        assert error["error_m"] == pytest.approx(0.05, abs=1e-4)


@pytest.mark.parametrize("heading", HEADINGS)
def test_a_follower_left_off_its_place_fails_the_mission_naming_it(heading):
    """A follower that ends 30 cm from where the pattern puts it (open loop: nothing corrects
    it) fails the mission at every heading, by those 30 cm; the record says which robot, by how
    much, and in which phase, and so does the figure's title."""
    from fleetform.mission import plot_mission

    leader = run_mission(TurnedFleet(TRIANGLE, heading)).plan.leader
    follower = (leader + 1) % 3
    fleet = TurnedFleet(TRIANGLE, heading, drift=(follower, np.array([0.18, -0.24])))
    result = run_mission(fleet, params=MissionParams(closed_loop=False))
    assert not result.success and result.failure is None  # it ran to its end
    by_robot = {e["robot"]: e["error_m"] for e in result.errors}
    assert by_robot[follower] == pytest.approx(0.30, abs=1e-4)
    assert max(v for k, v in by_robot.items() if k != follower) < 1e-6
    record = result.to_json()
    why = f"turn: robot {follower}: ended 30.0 cm from its place relative to its parent robot"
    assert record["failure"].startswith(why) and "(tolerance 10 cm)" in record["failure"]
    noted = record["phases"][-1]["notes"]
    assert {"robot": follower, "what": record["failure"].split(": ", 2)[2]} in noted
    title = plot_mission(record).axes[0].get_title().replace("\n", " ")
    assert f"FAILED: turn: robot {follower}: ended 30.0 cm" in title


class OneTurnedAway(TurnedFleet):
    """The world's truth has robot 1 facing ``off`` degrees away from the others at the start."""

    def __init__(self, world_positions: Any, heading_deg: float, off: float) -> None:
        super().__init__(world_positions, heading_deg)
        self.off = off

    def truth(self):
        poses = super().truth()
        poses[1, 2] += np.radians(self.off)
        return poses


@pytest.mark.parametrize(("off", "noted"), [(0.0, False), (4.0, False), (-20.0, True)])
def test_robots_that_do_not_face_one_way_are_noted_in_the_first_search(off, noted):
    """The method assumes one initial orientation; with a world's truth to show otherwise (a
    NAO set down 20 degrees off), the record says so instead of only larger errors."""
    result = run_mission(OneTurnedAway(TRIANGLE, 90.0, off))
    search = result.phases[0]
    assert search.name == "search"
    notes = [f["what"] for f in search.notes if f["robot"] is None]
    assert bool(notes) == noted
    if noted:
        assert notes[0].startswith("the robots do not face one way (robot 1 is 20.0 deg off")


class BlockedOnce(ScriptedFleet):
    """Robot ``blocked``'s first walk is stopped at contact with robot ``other``; then it walks."""

    def __init__(self, positions: Any, blocked: int, other: int) -> None:
        super().__init__(positions)
        self.victim, self.other = blocked, other

    def walk(self, trajectories, ctx):
        if self.victim is None:
            return super().walk(trajectories, ctx)
        out = super().walk([t for t in trajectories if int(t.robot) != self.victim], ctx)
        out[self.victim] = Moved(blocked=True, other=self.other, where=(0.5, 0.5))
        self.victim = None
        return out


def test_a_contact_fails_a_mission_that_went_on_and_the_record_names_it():
    """The walk was blocked once, the fleet replanned and built the pyramid: still no success
    (a contact), and the record says which robot touched which, when, and in which phase."""
    result = run_mission(BlockedOnce(TRIANGLE, blocked=1, other=2))
    assert result.max_error_m < 1e-6 and len(result.contacts) == 1
    assert not result.success and result.failure is None
    record = result.to_json()
    assert record["failure"].startswith("walk: robot 1: walk blocked at contact with robot 2 at t")
    assert record["failure"].endswith("(1 contact in all)")


def test_a_robot_blocked_at_contact_steps_back_before_the_fleet_searches_again():
    """Two NAOs that touched stand 0.30 m apart, closer than a camera recognises a NAO: the
    search again never saw the pair, the fleet was never ready and the replan never came."""
    moves: list[tuple[int, np.ndarray]] = []

    class Recorded(BlockedOnce):
        def correct(self, commands, face_deg, ctx):
            moves.extend((i, displacement(c.heading, c.walk)) for i, c in commands.items())
            return super().correct(commands, face_deg, ctx)

    fleet = Recorded(TRIANGLE, blocked=1, other=2)
    heading = {}
    original_walk = fleet.walk

    def walk(trajectories, ctx):
        heading.setdefault(1, [t for t in trajectories if int(t.robot) == 1][0].heading)
        return original_walk(trajectories, ctx)

    fleet.walk = walk  # type: ignore[method-assign]
    result = run_mission(fleet)
    names = [p.name for p in result.phases]
    back = names.index("back-off")
    assert names[back - 1] == "walk" and names[back + 1] == "search"
    assert result.phases[back].summary == "robot(s) 1 step back 0.2 m"
    robot, step = moves[0]  # robot 1 alone, 0.2 m back along the trajectory it was given
    assert robot == 1 and len([m for m in moves if m[0] == 1]) >= 1
    np.testing.assert_allclose(step, -displacement(heading[1], 0.2), atol=1e-9)
    assert result.max_error_m < 1e-6 and names.count("walk") == 2


def test_a_fleet_where_nobody_sees_anybody_searches_again_then_says_so():
    """Every robot out of everyone's range: the mission ended at once on localize's
    "nobody saw anybody"; like a robot that sees nobody, the fleet now searches again (2 rounds)
    and then ends saying so."""
    fleet = ScriptedFleet([(0.0, 0.0), (5.0, 0.0), (10.0, 0.0)])
    result = run_mission(fleet)
    assert not result.success and result.plan is None
    assert result.failure == (
        "localize: nobody sees anybody (3 robots, 3 searches): every robot has no neighbour "
        "within its range"
    )
    names = [p.name for p in result.phases]
    assert names.count("search") == 3 and names.count("exchange") == 3
    assert all(p.summary for p in result.phases if p.name in ("search", "exchange"))


def test_a_robot_that_still_sees_nobody_is_said_not_localized_not_sent_to_search_again():
    """A robot far from the others searched twice more, then the mission ended with "...; robots
    3 must search again", a search that never came."""
    fleet = ScriptedFleet([*TRIANGLE, (5.0, 5.0)])
    result = run_mission(fleet)
    assert not result.success and result.plan is None
    assert result.failure.startswith("localize: the fleet is not connected: robot(s) 3 have no ")
    assert result.failure.endswith("; robot 3 was not localized (it sees nobody)")
    assert "must search again" not in result.failure
    names = [p.name for p in result.phases]
    assert names.count("search") == 3  # the first, and 2 rounds again
    last = result.phases[-1]
    noted = {"robot": 3, "what": "not localized (robot(s) [3] have no identified neighbour)"}
    assert last.name == "localize" and noted in last.notes
    assert not [n for n in last.notes if "must search again" in n["what"]]


def test_a_fleet_whose_every_detection_is_ambiguous_is_said_to_be_ambiguous():
    """Four NAOs in a row: every detection fit two identifications, so no robot had an
    identified neighbour, and the mission said only "robot(s) [0, 1, 2, 3] have no identified
    neighbour"."""

    class EveryDetectionAmbiguous(_AmbiguousForever):
        components = ((0,), (1,), (2,))
        ambiguous = ((0, 0), (1, 0), (2, 0))

    why = mission_module._not_ready(EveryDetectionAmbiguous())  # type: ignore[arg-type]
    assert why == "3 detection(s) fit two identifications"


class DiesInWalk(ScriptedFleet):
    """An agent's view: robot ``dead``'s agent dies as the walk begins (``AgentFleet.gone``),
    the others walk on without it; nobody measures or moves it after."""

    def __init__(self, positions: Any, dead: int) -> None:
        super().__init__(positions)
        self.dead = dead
        self.gone: set[int] = set()

    def walk(self, trajectories, ctx):
        self.gone.add(self.dead)
        return super().walk([t for t in trajectories if int(t.robot) != self.dead], ctx)

    def measure(self, robot, expected, gate, samples, ctx, neighbour=None):
        if robot in self.gone or neighbour in self.gone:
            return None
        return super().measure(robot, expected, gate, samples, ctx, neighbour)

    def correct(self, commands, face_deg, ctx):
        return super().correct(
            {i: c for i, c in commands.items() if i not in self.gone}, face_deg, ctx
        )


def test_a_robot_whose_agent_died_in_the_walk_is_not_said_to_have_walked_nor_corrected():
    """fleet up --robots 3 --seed 4 --kill 2@walk --on-death continue: the walk said "3 robots
    walked" though robot 2 never left its start, and the failure "correct: robot 2: ended 47.6 cm
    from its place", a phase robot 2 never reached."""
    plan = run_mission(ScriptedFleet(TRIANGLE)).plan
    followers = [t for t in plan.trajectories if t.robot != plan.leader]
    dead = int(max(followers, key=lambda t: t.distance).robot)  # (18 cm from its place)
    result = run_mission(DiesInWalk(TRIANGLE, dead))
    assert not result.success
    walk = next(p for p in result.phases if p.name == "walk")
    assert walk.summary == f"2 robots walked; robot {dead} stopped (its agent is gone)"
    failure = result.to_json()["failure"]
    assert failure.startswith(f"walk: robot {dead}: its agent gone, it stopped "), failure
    assert " cm from its place relative to its parent robot " in failure
    # noted in the walk, where it stopped, not in the correction it had no part in
    assert walk.notes == [{"robot": dead, "what": failure.split(": ", 2)[2]}]
    assert not [n for n in result.phases[-1].notes if "from its place" in n["what"]]
