"""The whole mission on simulated NAOs: it builds the pyramid, and its faults are named and safe."""

from __future__ import annotations

import dataclasses
import inspect
import json
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from fleetform.errors import InputError
from fleetform.experiments._sim_mission import seeded_scene, simulate_nao_mission
from fleetform.mission import AgentFleet, InProcessBus, MissionParams, RobotFleet, run_mission
from fleetform.mission._bus import PLANS, REPORTS
from fleetform.sim import ROBOT_RADIUS_M, RobotSpec, Scene, World

pytestmark = pytest.mark.sim

PHASES = ["search", "exchange", "localize", "plan", "walk", "turn", "correct"]


@pytest.fixture(scope="module")
def three() -> Any:
    result, scene = simulate_nao_mission(3, seed=0)
    return result, scene


def test_the_mission_takes_the_simulated_naos_body_without_importing_the_simulator():
    """A blocked walk names the robot within two bodies of it and mission.gif draws the robots as
    bodies: the mission's body radius is the simulated NAO's, one constant
    (``fleetform.robot.BODY_RADIUS_M``), which the mission reads without loading the simulator
    (an agent driving a real NAO needs no PyBullet)."""
    from fleetform.mission import _figures
    from fleetform.robot import BODY_RADIUS_M

    assert ROBOT_RADIUS_M == BODY_RADIUS_M == _figures.BODY_RADIUS_M == 0.15
    for entry in (run_mission, RobotFleet, AgentFleet):
        assert inspect.signature(entry).parameters["body_radius"].default == ROBOT_RADIUS_M
    code = "import sys, fleetform.mission; print(sorted(m.split('.')[0] for m in sys.modules))"
    code += "; print('fleetform.sim' in sys.modules)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded, sim = run.stdout.splitlines()
    assert sim == "False" and "pybullet" not in loaded


def test_three_naos_build_the_pyramid(three):
    result, _scene = three
    assert result.failure is None and result.success
    assert [p.name for p in result.phases] == PHASES
    assert len(result.errors) == 2  # two followers, each measured against its parent
    assert all(e["error_m"] <= 0.1 for e in result.errors)
    assert not result.contacts
    # every robot walked: its recorded path leaves where it started
    assert all(len(p) > 3 for p in result.paths)
    assert result.sim_seconds > 0 and result.wall_seconds > 0
    assert result.localization.ready and result.plan is not None


def test_the_record_is_json_and_says_what_happened(three):
    result, _scene = three
    record = json.loads(json.dumps(result.to_json(seed=0)))
    for key in (
        "success",
        "robots",
        "profile",
        "phases",
        "reports",
        "plan",
        "errors",
        "max_error_m",
        "contacts",
        "sim_seconds",
        "wall_seconds",
        "truth",
    ):
        assert key in record
    assert record["profile"]["name"] == "nao" and record["profile"]["spacing"] == 0.8
    assert record["max_error_m"] == max(e["error_m"] for e in record["errors"])
    assert {"robot", "parent", "error_m"} <= set(record["errors"][0])
    assert sum(p["sim_seconds"] for p in record["phases"]) == pytest.approx(
        record["sim_seconds"], abs=0.01
    )
    assert len(record["reports"]) == 3 and record["reports"][0]["id"] == 0


def test_the_followers_end_where_the_pattern_puts_them(three):
    """The error is measured from the ground truth: follower minus parent against the slots."""
    result, _scene = three
    plan = result.plan
    final = np.array([p[-1][1:3] for p in result.paths])
    for e in result.errors:
        i, j = e["robot"], e["parent"]
        si, sj = plan.assignment[i], plan.assignment[j]
        assert plan.parent[si] == sj
        offset = (final[i] - final[j]) - (plan.slots[si] - plan.slots[sj])
        assert np.hypot(*offset) == pytest.approx(e["error_m"], abs=1e-3)


def test_the_same_seed_gives_the_same_mission(three):
    result, _scene = three
    again, _ = simulate_nao_mission(3, seed=0)
    assert again.errors == result.errors
    assert again.paths == result.paths


class _Spy:
    """A robot that remembers being told to stop."""

    def __init__(self, robot: Any) -> None:
        self._robot = robot
        self.stops = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def stop(self) -> None:
        self.stops += 1
        self._robot.stop()


def _scene(points: list[tuple[float, float]], **kw: Any) -> Scene:
    return Scene(robots=[RobotSpec(x=x, y=y, **kw) for x, y in points], seed=3)


def test_a_robot_that_sees_nobody_is_named_and_everyone_stops():
    scene = _scene([(0.0, 0.0), (0.8, 0.1), (-3.5, 0.0)])
    with World.from_scene(scene) as world:
        spies = [_Spy(r) for r in world.robots]
        result = run_mission(spies, truth=world.true_poses)
    assert not result.success
    assert result.failure.startswith("localize")
    assert "robot(s) 2 have no identified neighbour" in result.failure
    assert all(s.stops >= 1 for s in spies)
    notes = [f for p in result.phases for f in p.notes]
    assert {"robot": 2, "what": "sees nobody"} in notes
    # it searched again (the paper's step (2)) before giving up
    assert [p.name for p in result.phases].count("search") == 3
    assert result.plan is None


class _TamperingBus(InProcessBus):
    """Robot ``victim`` hears another plan digest (``forged``: its fields; or no report) from
    robot 1."""

    def __init__(self, victim: int, topic: str, forged: dict[str, str] | None = None) -> None:
        super().__init__()
        self.victim, self.topic = victim, topic
        self.forged = forged or {"digest": "0" * 64}

    def receive(self, topic: str, receiver: int, **kw: Any) -> list[Any]:
        msgs = super().receive(topic, receiver, **kw)
        if topic != self.topic or receiver != self.victim:
            return msgs
        if topic == PLANS:
            # a new message (payloads are shared between receivers; its bytes are not the sent)
            return [
                dataclasses.replace(m, payload={**m.payload, **self.forged}, digest="")
                if m.sender == 1
                else m
                for m in msgs
            ]
        return [m for m in msgs if m.sender != 1]


@pytest.mark.parametrize(
    ("topic", "forged", "phase", "words"),
    [
        (PLANS, None, "plan", "plans differ: robots [1] planned otherwise"),
        # robot 1 given another --profile or --schedule (agents each take their own options)
        (PLANS, {"settings": "1" * 64}, "plan", "robot(s) [1] planned with another profile"),
        (REPORTS, None, "exchange", "no report from robot(s) [1]"),
    ],
)
def test_disagreeing_robots_end_the_mission_before_anyone_walks(topic, forged, phase, words):
    scene = _scene([(0.0, 0.0), (0.8, 0.1), (0.2, 0.9)])
    with World.from_scene(scene) as world:
        spies = [_Spy(r) for r in world.robots]
        start = world.true_poses()
        bus = _TamperingBus(2, topic, forged)
        result = run_mission(spies, bus=bus, truth=world.true_poses)
        moved = np.hypot(*(world.true_poses()[:, :2] - start[:, :2]).T)
    assert not result.success
    assert result.failure.startswith(phase) and words in result.failure
    assert "robot 2" in result.failure
    assert all(s.stops >= 1 for s in spies)
    assert moved.max() < 1e-9  # a turn in place during the search, no step


class _OtherSettingsBus(InProcessBus):
    """Robot 0 hears robots 1 and 2 say they plan with the settings' parts ``theirs`` (an agent
    started with another --open-loop or --profile)."""

    def __init__(self, theirs: dict[int, dict[str, Any]]) -> None:
        super().__init__()
        self.theirs = theirs

    def receive(self, topic: str, receiver: int, **kw: Any) -> list[Any]:
        msgs = super().receive(topic, receiver, **kw)
        if topic != PLANS or receiver != 0:
            return msgs
        out = []
        for m in msgs:
            if m.sender in self.theirs:
                parts = {**m.payload["parts"], **self.theirs[m.sender]}
                forged = {**m.payload, "parts": parts, "settings": str(m.sender) * 64}
                m = dataclasses.replace(m, payload=forged, digest="")
            out.append(m)
        return out


@pytest.mark.parametrize(
    ("theirs", "words"),
    [
        # every robot said "robot(s) [1, 2] planned with another profile or closed/open loop"
        (
            {1: {"closed_loop": False}, 2: {"profile": "0" * 64}},
            "robot(s) [1] planned with another closed/open loop and robot(s) [2] with another "
            "profile than this robot's: give every robot the same --profile; give --open-loop "
            "to every robot or to none",
        ),
        (
            {1: {"closed_loop": False}, 2: {"closed_loop": False}},
            "robot(s) [1, 2] planned with another closed/open loop than this robot's: give "
            "--open-loop to every robot or to none",
        ),
    ],
)
def test_robots_planning_with_other_settings_are_each_named_with_what_differs(theirs, words):
    scene = _scene([(0.0, 0.0), (0.8, 0.1), (0.2, 0.9)])
    with World.from_scene(scene) as world:
        result = run_mission(world.robots, bus=_OtherSettingsBus(theirs), truth=world.true_poses)
    assert not result.success
    assert result.failure == f"plan: robot 0: plans differ: {words}"


def test_leader_first_walks_the_leader_alone_first():
    scene = _scene([(0.0, 0.0), (0.8, 0.1), (0.2, 0.9)])
    result, _ = simulate_nao_mission(
        scene=scene, params=MissionParams(schedule="leader-first", closed_loop=False)
    )
    assert result.failure is None
    assert "correct" not in [p.name for p in result.phases]
    plan = result.plan
    assert plan.schedule == "leader-first"

    def moving(k: int) -> list[float]:
        """Times at which robot k's recorded position changed."""
        path = np.array(result.paths[k])
        step = np.hypot(*np.diff(path[:, 1:3], axis=0).T)
        return path[1:, 0][step > 1e-6].tolist()

    leader = moving(plan.leader)
    followers = [t for k in range(3) if k != plan.leader for t in moving(k)]
    assert leader and followers
    assert max(leader) <= min(followers) + 1e-6


def test_scenes_the_mission_cannot_start_from_are_refused():
    with pytest.raises(InputError, match="different ways"):
        simulate_nao_mission(
            scene=_scene([(0, 0), (0.8, 0)]).model_copy(
                update={"robots": [RobotSpec(x=0, y=0), RobotSpec(x=0.8, y=0, theta_deg=90)]}
            )
        )
    for points, why in (
        ([(0, 0), (0.1, 0)], "overlaps"),
        ([(0, 0), (4.99, 0)], "outside the room"),
    ):
        with pytest.raises(ValidationError, match=why):  # such a scene cannot even be made
            _scene(points)
        # and one made without checks (model_copy) is refused by the world
        unchecked = _scene([(0, 0), (1, 0)]).model_copy(
            update={"robots": [RobotSpec(x=x, y=y) for x, y in points]}
        )
        with pytest.raises(InputError, match=why):
            simulate_nao_mission(scene=unchecked)
    with pytest.raises(InputError, match="needs 2"):
        simulate_nao_mission(scene=_scene([(0, 0)]))


def test_a_simulated_mission_refuses_a_profile_radius_below_a_naos_body(monkeypatch):
    """As ``fleetform mission`` does: the planner takes discs of 0.1 m (point robots too), the
    simulated NAOs are 0.15 m and would be planned into each other; refused before the world is
    built."""
    from fleetform.profile import PROFILES

    def no_world(*_args: Any, **_kw: Any) -> None:
        raise AssertionError("a world was built")

    monkeypatch.setattr(World, "from_scene", no_world)
    points = dataclasses.replace(PROFILES["nao"], name="points", radius=0.1)
    for where in ({"robots": 3}, {"scene": _scene([(0, 0), (1, 0)])}):
        with pytest.raises(InputError) as exc:
            simulate_nao_mission(**where, profile=points)
        assert str(exc.value).startswith("profile points: field 'radius': must be at least ")
        assert f"{ROBOT_RADIUS_M:g} m, the robots' body radius, got 0.1" in str(exc.value)


def test_a_mission_of_robots_with_cameras_refuses_a_range_beyond_them(monkeypatch):
    """A NAO's camera recognises NAOs out to 1.45 m (``CAMERA_RANGE_M``): paper-sim's 3.625 m
    is refused by the simulated mission before the world is built, and by ``run_mission`` for
    robots with cameras before any is asked anything; the 2D study's discs (a fleet without a
    camera_range) keep taking it."""
    from fleetform.robot import CAMERA_RANGE_M

    def no_world(*_args: Any, **_kw: Any) -> None:
        raise AssertionError("a world was built")

    monkeypatch.setattr(World, "from_scene", no_world)
    words = f"profile paper-sim: field 'sensing_range': must be at most {CAMERA_RANGE_M:g} m"
    with pytest.raises(InputError, match=words):
        simulate_nao_mission(robots=3, profile="paper-sim")
    with pytest.raises(InputError, match=words):
        run_mission([object(), object()], profile="paper-sim")  # never touched: refused first
    assert RobotFleet.camera_range == CAMERA_RANGE_M


class _Ctx:
    def __init__(self) -> None:
        self.notes: list[tuple[int | None, str]] = []
        self.syncs: list[list[int]] = []

    def note(self, robot, what):
        self.notes.append((robot, what))

    def now(self, robot):
        return 0.0

    def sync(self, robots):
        self.syncs.append(list(robots))

    def wait_for_everyone(self, robots):
        return None


class _Blind:
    """A robot whose camera sees a blank wall (and, optionally, whose inertial unit is dead)."""

    def __init__(self, robot: Any, *, imu: bool = True) -> None:
        self._robot, self._imu = robot, imu

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def capture(self):
        return np.full((240, 320, 3), 128, np.uint8)

    def imu_yaw(self):
        return self._robot.imu_yaw() if self._imu else float("nan")


def test_a_compass_that_refuses_while_turning_is_noted_and_a_dead_one_named():
    from fleetform.mission import RobotFailed, RobotFleet

    with World(rng=2) as world:
        a = world.add_robot(0.0, 0.0)
        b = world.add_robot(0.8, 0.0)
        ctx = _Ctx()
        RobotFleet([_Blind(a), b]).face([0, 1], 60.0, ctx)
        assert any(r == 0 and "compass refused" in w for r, w in ctx.notes)
        assert not any(r == 1 and "compass refused" in w for r, w in ctx.notes)
        with pytest.raises(RobotFailed) as caught:
            RobotFleet([b, _Blind(a, imu=False)]).face([0, 1], 45.0, _Ctx())
        assert caught.value.robot == 1 and "compass refused" in str(caught.value)


def test_a_nao_left_out_of_the_fleet_is_noted_by_the_robots_that_see_it():
    """``mission --naoqi`` given two of three standing NAOs built the pyramid without a word
    about the third, which its plan does not avoid."""
    scene = _scene([(0.0, 0.0), (0.8, 0.1), (-0.6, 0.7)])
    with World.from_scene(scene, rng=1) as world:
        bots = world.robots[:2]  # the third stands among them, not in the fleet
        result = run_mission(
            bots,
            truth=lambda: world.true_poses()[:2],
            clock=lambda k: bots[k].clock_s,
            body_radius=ROBOT_RADIUS_M,
        )
    notes = [n for p in result.phases if p.name == "localize" for n in p.notes]
    assert sorted(n["robot"] for n in notes) == [0, 1]
    assert all(
        "1 detection matched no robot of the fleet" in n["what"]
        and "(it saw 2, the fleet has 1 other robot)" in n["what"]
        for n in notes
    )


@pytest.mark.slow
def test_a_pair_measured_short_both_ways_is_noted_and_the_pyramid_still_stands():
    """Seed 103's 6 NAOs: robot 3 (the leader) and robot 1 measured each other 0.6 m short (a
    box that took in robot 2's orange); least squares put the leader 0.35 m off and three
    followers could not find their parents. The robust common frame leaves that pair off."""
    result, _ = simulate_nao_mission(6, seed=103)
    assert result.success, result.failure
    notes = {n["robot"]: n["what"] for p in result.phases if p.name == "localize" for n in p.notes}
    assert "its measurement of robot 1 is " in notes[3] and "beyond twice its bound" in notes[3]
    assert "its measurement of robot 3 is " in notes[1]


def test_robots_walking_together_take_every_step_together():
    from fleetform.mission import RobotFleet

    scene = _scene([(0.0, 0.0), (0.8, 0.1), (0.2, 0.9)])
    with World.from_scene(scene) as world:
        fleet = RobotFleet(world.robots, truth=world.true_poses)
        plan = _plan_for(world)
        ctx = _Ctx()
        moved = fleet.walk(list(plan.trajectories), ctx)
    assert not any(m.blocked for m in moved.values())
    walkers = sorted(int(t.robot) for t in plan.trajectories if t.distance > 0)
    steps = int(np.ceil(max(plan.distances) / 0.2 - 1e-9))
    assert len(ctx.syncs) == steps and all(s == walkers for s in ctx.syncs)


def test_each_search_turns_the_other_way_round_so_that_compass_errors_do_not_add_up():
    """The compass's error on a half turn has a sign: five NAOs in a row that searched four times
    (a search, two searches made again, one after a step aside), always turning left, had their
    headings off by up to 7.7 degrees, and the follower 8 degrees off ended 11.5 cm from its
    place. Each search now turns the other way round from the one before."""
    from fleetform.mission import RobotFleet

    class Turns:
        def __init__(self, robot: Any) -> None:
            self._robot, self.turned = robot, 0.0

        def __getattr__(self, name: str) -> Any:
            return getattr(self._robot, name)

        def rotate(self, deg: float) -> None:
            self.turned += deg
            self._robot.rotate(deg)

    with World.from_scene(_scene([(0.0, 0.0), (0.8, 0.1)])) as world:
        bots = [Turns(r) for r in world.robots]
        fleet = RobotFleet(bots, truth=world.true_poses)
        seen = []
        for _ in range(3):
            fleet.search([0, 1], first=False, ctx=_Ctx())
            seen.append([b.turned for b in bots])
            for b in bots:
                b.turned = 0.0
    for turned in seen:  # (commanded turns: the compass makes up for the turning errors)
        assert all(150.0 < abs(t) < 210.0 for t in turned)
    assert [np.sign(t[0]) for t in seen] == [1.0, -1.0, 1.0]
    assert [np.sign(t[1]) for t in seen] == [1.0, -1.0, 1.0]


def _plan_for(world: World) -> Any:
    from fleetform.plan import plan_formation
    from fleetform.profile import PROFILES

    p = world.true_poses()[:, :2]
    return plan_formation(p - p[0], **PROFILES["nao"].plan_kwargs())


def test_naos_that_all_face_west_build_the_pyramid_and_it_is_judged_so():
    """Every fixed frame's north is where its robot faced at the start, here the world's west:
    the errors compare the pattern in that frame (this scene was refused, and over NAOqi the
    pyramid it built was judged 1.1 m off)."""
    result, _ = simulate_nao_mission(
        scene=_scene([(0.0, 0.0), (0.9, 0.0), (0.4, 0.8)], theta_deg=90.0), seed=0
    )
    assert result.success and result.reason is None, result.reason
    assert result.max_error_m <= 0.1
    assert result.common_to_world[2] == pytest.approx(90.0)


def test_the_fleet_tells_every_robot_to_stop_at_once_not_one_after_another():
    """A robot slow to answer its stop (a NAO that does not answer: 5 s) holds up no other:
    every stop has started before any has ended (called one after another, the first would wait
    at the barrier for the others alone, and break it)."""
    import threading

    everyone = threading.Barrier(3, timeout=10.0)
    passed = []

    class SlowToStop:
        # (what else a fleet's robot has: never asked, these robots are only stopped)
        camera = head_yaw = capture = set_head_yaw = rotate = walk = imu_yaw = None

        def stop(self):
            everyone.wait()  # until all three stops are under way
            passed.append(1)

    RobotFleet([SlowToStop(), SlowToStop(), SlowToStop()]).stop()
    assert len(passed) == 3 and not everyone.broken


def test_the_seed_a_mission_runs_is_the_one_given_and_the_one_its_scene_carries(monkeypatch):
    """With a scene, the seed given was ignored (the scene's own ran) yet recorded; a scene
    with a null seed ran seed 0 while its saved copy kept null, and did not run the same again."""
    seen = []

    def world_seed(scene: Any, rng: Any = None) -> None:
        seen.append(rng)
        raise InputError("stop here")  # the world is all this test needs to see

    monkeypatch.setattr(World, "from_scene", world_seed)
    own = _scene([(0, 0), (1, 0)]).model_copy(update={"seed": 4})
    for given, used in ((7, 7), (None, 4)):
        with pytest.raises(InputError, match="stop here"):
            simulate_nao_mission(scene=own, seed=given)
        assert seen.pop() == used
    assert seeded_scene(own, 7).seed == 7 and seeded_scene(own, None) is own
    assert seeded_scene(own.model_copy(update={"seed": None}), None).seed == 0
    for bad in (-5, 2.5, True, "3"):
        with pytest.raises(InputError, match="seed: a whole number >= 0"):
            simulate_nao_mission(3, seed=bad)
    with pytest.raises(InputError, match="not both"):
        simulate_nao_mission(3, scene=own)
    assert not seen  # refused before any world was built


def test_final_errors_take_the_leaders_goal_and_the_pyramids_orientation_to_the_world():
    """The common frame is turned 90 degrees and shifted in the world: the leader's goal (1, 0)
    is (3, 2) there, and the pyramid's orientation, 0 degrees in the common frame (beta 90:
    facing +y), is 90 degrees in the world."""
    from fleetform.mission._mission import final_errors

    plan = {
        "leader": 1,
        "pyramid_frame": {"origin": [0.0, 0.0], "beta_deg": 90.0},
        "trajectories": [{"robot": 0, "goal": [0.0, 0.0]}, {"robot": 1, "goal": [1.0, 0.0]}],
    }
    truth = {"final": [[0.0, 0.0, 93.0], [3.03, 2.04, -268.0]], "common_to_world": [3, 1, 90]}
    got = final_errors(truth, plan, measured=True)
    assert got["leader_error_m"] == pytest.approx(0.05)
    assert got["heading_errors_deg"] == pytest.approx([3.0, 2.0])  # (-268 is 92, wrapped)
    assert got["max_heading_error_deg"] == pytest.approx(3.0)
    truth["final"][0] = None  # a robot with no final pose (driven elsewhere, no record)
    assert final_errors(truth, plan, measured=True)["heading_errors_deg"][0] is None
    assert set(final_errors(truth, plan, measured=False).values()) == {None}
    assert set(final_errors(None, plan, measured=True).values()) == {None}
