"""The mission's boundary with robots of someone else's making: what a Robot must be, what it may
answer, and how its failures end a mission."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest

from fleetform.control import MotionCommand
from fleetform.errors import InputError
from fleetform.mission import MissionParams, RobotFailed, RobotFleet, run_mission
from fleetform.robot import CameraSpec, WalkResult
from fleetform.sim import World, random_scene

pytestmark = pytest.mark.sim


class _Still:
    """A robot with every member a mission calls, that sees a grey wall and never moves; it
    counts what it is asked."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self._yaw = 0.0

    @property
    def camera(self) -> CameraSpec:
        return CameraSpec()

    @property
    def head_yaw(self) -> float:
        return self._yaw

    def capture(self) -> Any:
        self.calls.append("capture")
        return np.full((240, 320, 3), 128, np.uint8)

    def set_head_yaw(self, deg: float, *, strict: bool = False) -> None:
        self.calls.append("set_head_yaw")
        self._yaw = deg

    def rotate(self, deg: float) -> None:
        self.calls.append("rotate")

    def walk(self, m: float) -> Any:
        self.calls.append("walk")
        return WalkResult(commanded_m=m, walked_m=m, blocked=False)

    def imu_yaw(self) -> float:
        return 0.0

    def stop(self) -> None:
        self.calls.append("stop")

    def close(self) -> None:
        pass


class _Ctx:
    def __init__(self) -> None:
        self.notes: list[tuple[int | None, str]] = []

    def note(self, robot: int | None, what: str) -> None:
        self.notes.append((robot, what))

    def now(self, robot: int) -> float:
        return 0.0

    def sync(self, robots: Any) -> None:
        return None

    def wait_for_everyone(self, robots: Any) -> None:
        return None


class _Failing:
    """A simulated NAO whose ``walk`` raises ``error`` from its ``after``-th walk on, and that
    remembers being told to stop."""

    def __init__(self, robot: Any, error: BaseException | None = None, after: int = 2) -> None:
        self._robot, self._error, self._after = robot, error, after
        self.walks = self.stops = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def walk(self, m: float) -> Any:
        self.walks += 1
        if self._error is not None and self.walks >= self._after:
            raise self._error
        return self._robot.walk(m)

    def stop(self) -> None:
        self.stops += 1
        self._robot.stop()


@pytest.mark.parametrize(
    ("error", "words"),
    [
        (RuntimeError("motor driver overheated"), "RuntimeError: motor driver overheated"),
        (
            ConnectionResetError(104, "Connection reset by peer"),
            "ConnectionResetError: [Errno 104]",
        ),
    ],
)
def test_a_robot_whose_walk_raises_ends_the_mission_named_with_its_phases_kept(error, words):
    """An ordinary exception from a robot's own call is a failed mission naming the robot and
    the call, every robot told to stop, the phases so far in the record (it was a traceback,
    and the record lost)."""
    with World.from_scene(random_scene(3, seed=1)) as world:
        bots = [_Failing(r, error if k == 1 else None) for k, r in enumerate(world.robots)]
        result = run_mission(bots, truth=world.true_poses)
    assert not result.success
    assert result.failure.startswith("walk: robot 1: walk(")
    assert f") raised {words}" in result.failure
    assert [p.name for p in result.phases][:5] == ["search", "exchange", "localize", "plan", "walk"]
    assert all(b.stops >= 1 for b in bots)
    notes = [n for p in result.phases for n in p.notes]
    assert any(n["robot"] == 1 and n["what"].startswith("walk(") for n in notes)


def test_only_a_robots_ordinary_exceptions_become_failures_not_fleetforms_nor_ctrl_c(monkeypatch):
    """Ctrl-C (a BaseException) from a robot's call goes on as it was; a bug in fleetform's own
    code still raises, it is no robot's failure."""

    class Interrupting(_Still):
        def rotate(self, deg: float) -> None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        RobotFleet([Interrupting(), _Still()]).face([0, 1], 90.0, _Ctx())

    class Raising(_Still):
        def rotate(self, deg: float) -> None:
            raise OSError("bus error")

    with pytest.raises(RobotFailed, match=r"^robot 1: rotate\(15.0\) raised OSError: bus error$"):
        RobotFleet([_Still(), Raising()]).face([0, 1], 90.0, _Ctx())

    import fleetform.vision

    def buggy(*_args: Any, **_kw: Any) -> Any:
        raise ZeroDivisionError("fleetform's own bug")

    monkeypatch.setattr(fleetform.vision, "search_neighbors", buggy)
    robots = [_Still(), _Still()]
    with pytest.raises(ZeroDivisionError):
        run_mission(robots)
    assert all("stop" in r.calls for r in robots)


def test_a_fleetform_error_a_robots_own_code_raises_names_the_robot_and_the_call():
    """An InputError raised in a robot's own method (through ``check_head_yaw``, or its own)
    ended the mission as 'search: exposure out of range', no robot named; one that names the
    robot already (a NaoqiRobot's) is left as it was."""
    from fleetform.errors import FleetformError
    from fleetform.robot import check_head_yaw

    class Checking(_Still):
        def rotate(self, deg: float) -> None:
            check_head_yaw(deg * 10.0, strict=True)

    with pytest.raises(
        RobotFailed,
        match=r"^robot 1: rotate\(15.0\) raised InputError: head yaw 150 deg is outside NAO's",
    ) as caught:
        RobotFleet([_Still(), Checking()]).face([0, 1], 90.0, _Ctx())
    assert caught.value.robot == 1

    class Named(_Still):
        def rotate(self, deg: float) -> None:
            raise FleetformError("robot 1 (tcp://nao:9559): ALMotion.moveTo: lost")

    with pytest.raises(FleetformError, match=r"^robot 1 \(tcp://nao:9559\): ALMotion.moveTo"):
        RobotFleet([_Still(), Named()]).face([0, 1], 90.0, _Ctx())


@pytest.mark.parametrize("lacks", [("imu_yaw",), ("stop",), ("camera", "head_yaw", "capture")])
def test_robots_lacking_protocol_members_are_refused_at_once_each_named(lacks):
    """A robot lacking a member the mission calls was a bare AttributeError deep in vision (or
    'could not stop a robot' naming none): refused before any robot is asked anything, with what
    each robot lacks."""
    Lacking = type("Lacking", (), {k: v for k, v in vars(_Still).items() if k not in lacks})
    whole, lacking = _Still(), Lacking()
    lacking.calls, lacking._yaw = [], 0.0
    with pytest.raises(InputError) as caught:
        run_mission([whole, lacking, Lacking()])
    message = str(caught.value)
    assert "Robot protocol" in message and "robot 0" not in message
    assert f"robot 1: {', '.join(lacks)}; robot 2: {', '.join(lacks)}" in message
    assert "\n" not in message and whole.calls == [] and lacking.calls == []


def test_one_robot_object_given_twice_is_refused_naming_both_ids():
    """``[bot, bot, other]`` (or ``[LabBot(r)] * 3``) ran a whole mission, the one robot
    searching as two: refused before any robot is asked anything."""
    bot, other = _Still(), _Still()
    with pytest.raises(InputError, match=r"^robots 0 and 1 are the same robot object \(_Still\)"):
        run_mission([bot, bot, other])
    with pytest.raises(InputError, match=r"^robots 1 and 2 are the same robot object"):
        RobotFleet({0: other, 2: bot, 1: bot})
    assert bot.calls == [] and other.calls == []


def test_robot_methods_that_cannot_take_the_protocols_arguments_are_refused_before_any_moves():
    """``walk(self)`` without the distance failed only at the first walk, after every robot had
    searched (turning 360 degrees); methods whose signature cannot be read (builtins) are taken."""

    class NoDistance(_Still):
        def walk(self) -> Any:  # type: ignore[override]
            return WalkResult(0.0, 0.0, False)

        def stop(self, now: bool) -> None:  # type: ignore[override]
            pass

    class Unreadable:
        """A method whose signature inspect cannot read, as a C extension's may be."""

        @property
        def __signature__(self) -> Any:
            raise ValueError("no signature found")

        def __call__(self) -> None:
            pass

    class Builtins(_Still):
        stop = Unreadable()  # type: ignore[assignment]

    good, bad = _Still(), NoDistance()
    with pytest.raises(InputError) as caught:
        run_mission([good, bad, Builtins()])
    assert str(caught.value) == (
        "robots' methods do not take what the mission passes (fleetform.robot.Robot): "
        "robot 1: walk() cannot be called as walk(m): too many positional arguments; "
        "robot 1: stop(now) cannot be called as stop(): missing a required argument: 'now'"
    )
    assert good.calls == [] and bad.calls == []
    RobotFleet([_Still(), Builtins()])  # (a set_head_yaw(deg) without strict is taken: above)


def test_a_wrapper_robot_delegating_by_getattr_is_taken_and_one_missing_a_method_refused():
    class Wrapper:
        def __init__(self, robot: Any) -> None:
            self._robot = robot

        def __getattr__(self, name: str) -> Any:
            return getattr(self._robot, name)

    NoWalk = type("NoWalk", (), {k: v for k, v in vars(_Still).items() if k != "walk"})
    RobotFleet([Wrapper(_Still()), Wrapper(_Still())])
    with pytest.raises(InputError, match=r"\): robot 1: walk$"):
        RobotFleet([Wrapper(_Still()), Wrapper(NoWalk())])


@pytest.mark.parametrize("answer", [None, 0.2])
def test_a_walk_that_answers_no_walk_result_is_named_with_what_it_returned(answer):
    class Answering(_Still):
        def walk(self, m: float) -> Any:
            return answer

    ctx = _Ctx()
    with pytest.raises(RobotFailed) as caught:
        RobotFleet([_Still(), Answering()]).correct({1: MotionCommand(0.0, 0.0, 0.2)}, None, ctx)
    assert str(caught.value) == (
        f"robot 1: walk(0.200) returned {answer!r}, not a fleetform.robot.WalkResult"
    )


def test_robots_given_by_ids_must_be_0_to_n_minus_1_and_then_are_taken_by_id():
    """A mapping's keys were iterated as robots ('int' object has no attribute 'camera'); a
    RobotFleet of ids 5, 7, 9 (an agent's part of a fleet) failed with KeyError: 0."""
    robots = {5: _Still(), 7: _Still(), 9: _Still()}
    with pytest.raises(InputError, match=r"ids \[5, 7, 9\].*0\.\.N-1"):
        run_mission(robots)
    with pytest.raises(InputError, match=r"RobotFleet of robots \[5, 7, 9\].*0\.\.N-1"):
        run_mission(RobotFleet(robots))
    assert all(r.calls == [] for r in robots.values())
    with World.from_scene(random_scene(3, seed=1)) as world:
        bots = world.robots
        by_id = {2: bots[2], 0: bots[0], 1: bots[1]}
        result = run_mission(by_id, truth=world.true_poses, clock=lambda k: bots[k].clock_s)
    assert result.success, result.reason


def test_truth_must_be_poses_in_radians_and_may_be_a_list():
    """Headings in degrees were taken silently (and the verdict wrong); a list of rows crashed
    the mission ('list indices must be integers or slices, not tuple')."""
    poses = [[0.0, 0.0, math.radians(30.0)], [0.8, 0.0, math.radians(30.0)]]
    fleet = RobotFleet([_Still(), _Still()], truth=lambda: poses)
    got = fleet.truth()
    assert isinstance(got, np.ndarray) and got.dtype == np.float64 and got.shape == (2, 3)
    degrees = [[x, y, 30.0] for x, y, _ in poses]
    with pytest.raises(
        InputError, match="robot 0's heading at the start is 30: truth's headings are radians"
    ):
        run_mission([_Still(), _Still()], truth=lambda: degrees)
    for bad, words in [
        ([[0.0, 0.0], [1.0, 0.0]], r"shape \(2, 2\)"),
        ([[0.0, 0.0, 0.0]], r"shape \(1, 3\), not \(N, 3\) with N >= 2"),
        ([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]], "not all finite"),
        ("poses", "not \\(N, 3\\) poses"),
    ]:
        with pytest.raises(InputError, match=words):
            RobotFleet([_Still(), _Still()], truth=lambda bad=bad: bad)
    # a world that does not wrap its headings: after the start, turns and more are radians,
    # wrapped (a robot told rotate(15) in radians ran up 30 rad, and was told it was degrees)
    answers = iter([poses, [[0.0, 0.0, 7.0], [0.8, 0.0, -30.0]]])
    fleet = RobotFleet([_Still(), _Still()], truth=lambda: next(answers))
    got = fleet.truth()
    assert got is not None
    assert got[:, 2] == pytest.approx([7.0 - 2 * math.pi, -30.0 + 10 * math.pi])


def test_the_fleet_recognizes_robots_with_the_recognizer_it_is_given():
    from fleetform.vision import Recognizer

    class Counting(Recognizer):
        pictures = 0

        def recognize(self, image: Any, method: Any = None) -> Any:
            self.pictures += 1
            return []  # it knows no robot

    recognizer = Counting()
    with World.from_scene(random_scene(2, seed=1)) as world:
        fleet = RobotFleet(world.robots, recognizer=recognizer)
        ctx = _Ctx()
        reports = fleet.search([0], first=False, ctx=ctx)
    assert recognizer.pictures > 0 and reports[0].count == 0
    assert (0, "sees nobody") in ctx.notes


def test_detections_the_d_base_gives_no_distance_are_noted_not_dropped_silently():
    """A D-base of one's own (b < 0) read beyond its calibration gives 0 m or less: the search
    leaves such a detection out, and the mission said only "sees nobody" (and, had every robot
    been so, that no robot recognised a NAO in any picture)."""
    import dataclasses

    from fleetform.vision import Recognizer, default_dbase

    shipped, db = Recognizer(), default_dbase()
    broken = Recognizer(shipped.mbase, shipped.params, dataclasses.replace(db, b=db.b - 10.0))
    with World.from_scene(random_scene(3, seed=4)) as world:
        fleet = RobotFleet(world.robots, recognizer=broken)
        ctx = _Ctx()
        reports = fleet.search([0], first=False, ctx=ctx)
    assert reports[0].count == 0 and (0, "sees nobody") in ctx.notes
    said = [what for robot, what in ctx.notes if robot == 0 and "left out" in what]
    assert len(said) == 1 and re.fullmatch(
        r"\d+ detection\(s\) left out: the D-base gives them no distance \(0 m or less at their "
        r"scale, beyond its calibration\)",
        said[0],
    ), ctx.notes
    assert fleet.sightings[0] == int(said[0].split()[0])  # recognised: not a blind robot


def test_a_robot_that_cannot_stop_is_named(caplog):
    class Stuck(_Still):
        def stop(self) -> None:
            raise RuntimeError("brake jammed")

    RobotFleet([_Still(), Stuck()]).stop()
    assert "could not stop a robot: robot 1: RuntimeError: brake jammed" in caplog.text


_UNIT = "imu_yaw() and rotate(deg) are degrees, counter-clockwise positive"
_OTHER_WAY = "rotate(deg) turned it the other way: told to turn +180 deg (12 steps)"


@pytest.mark.parametrize(
    ("gyro", "visual", "words"),
    [
        (15.0, 15.0, None),  # as told
        (15.0 * 0.9, 15.0 * 0.9, None),  # a NAO's gyro slips by a few percent (10 % here)
        (0.0, 0.0, None),  # a blocked turn (an arm against a wall): the pictures agree
        (5.0, 5.0, None),  # a slipping turn, a third of what it was told: the compass follows
        (None, 15.0, None),  # no inertial unit, the pictures as told
        (math.radians(15.0), 15.0, _UNIT),  # imu_yaw in radians: the search turned 30 steps on
        (-15.0, 15.0, _UNIT),  # imu_yaw clockwise positive
        (139.4, None, _UNIT),  # rotate(deg) taking radians: 15 rad is 859 deg, read as +139
        (-15.0, None, "(rotate, 12 steps; no pictures to tell which is wrong): " + _UNIT),
        # rotate(deg) clockwise positive, taken for a slipping turn: the robot spun 450 deg
        (-15.0, -15.0, _OTHER_WAY + ", its inertial unit read -180 deg and its pictures -180"),
        (None, -15.0, _OTHER_WAY + ", its pictures saw -180 deg (no inertial unit reading)"),
        # rotate(deg) and imu_yaw() both clockwise positive: the half turn ends where it would
        (15.0, -15.0, "rotate(deg) and imu_yaw() seem to take clockwise as positive"),
    ],
)
def test_a_turn_in_other_units_or_the_other_way_ends_the_search_at_once(gyro, visual, words):
    """An imu_yaw in radians or clockwise, or a rotate taking radians, walked the robot off and
    failed only at the end ('correct: robot 2: ended 112.8 cm from its place'); a rotate turning
    clockwise was taken for a slipping turn (1.7 m off, with notes of headings that did not
    converge); a robot that turned less than told, its pictures agreeing with its inertial unit,
    is not blamed."""
    from types import SimpleNamespace

    from fleetform.mission._fleet import _turn_disagrees

    off = gyro is not None and visual is not None and abs(visual - gyro) > 2.0
    flags = ("gyro_disagrees",) if off else ()
    turn = [SimpleNamespace(gyro_deg=gyro, visual_deg=visual, flags=flags)] * 12
    why = _turn_disagrees([15.0] * 12, turn)
    assert (why is None) == (words is None), why
    if words is not None:
        assert why is not None and words in why, why
    # too short a turn to judge: nothing said
    assert _turn_disagrees([15.0] * 4, turn[:4]) is None


def test_the_first_searchs_frames_say_which_detections_the_search_dropped_as_out_of_range():
    """A NAO measured beyond 1.1 x the sensing range is dropped from the report; its boxes in the
    kept frames say so (``used`` False, the range and the distance dropped), the near one's not."""
    from fleetform.sim import RobotSpec, Scene

    scene = Scene(
        robots=[RobotSpec(x=0.0, y=0.0), RobotSpec(x=-0.3, y=0.7), RobotSpec(x=0.4, y=1.25)]
    )
    with World.from_scene(scene, rng=0) as world:
        fleet = RobotFleet(world.robots, sensing_range=1.0)  # far: 1.1 m
        reports = fleet.search([0], first=True, ctx=_Ctx())
    assert reports[0].count == 1
    dets = [d for f in fleet.frames for d in f.detections]
    near = [d for d in dets if d["used"]]
    far = [d for d in dets if not d["used"]]
    assert near and far
    assert all(d["distance_m"] < 1.0 for d in near)
    for d in far:
        assert d["range_m"] == pytest.approx(1.1) and d["neighbour_m"] > 1.1, d
        assert d["distance_m"] > 1.0, d  # this robot's own views: each measured it far


def test_a_search_samples_the_path_before_and_after_its_turn():
    """The path has the turn where it was made: with only the search's two ends a drawing turned
    the robot slowly over the whole search."""
    with World.from_scene(random_scene(2, seed=1), rng=0) as world:
        fleet = RobotFleet(world.robots, truth=world.true_poses)
        fleet.search([0], first=False, ctx=_Ctx())
        paths = fleet.paths()
    assert paths is not None
    theta = [row[3] for row in paths[0]]
    assert len(theta) == 4  # the start, before the turn, after it, the end of the search
    turned = (theta[2] - theta[0]) % 360.0
    assert abs(theta[1] - theta[0]) < 2.0 and abs(turned - 180.0) < 5.0, theta
    assert abs(theta[3] - theta[2]) < 2.0 and paths[1] == paths[1][:1], paths


def test_a_saved_frames_label_gives_the_head_yaw_it_had_and_its_name_the_rounded_one():
    """The scan's yaws are -119.5, -95.6, ...: the label said 'yaw +120', past the head's limit."""
    from fleetform.mission import SavedFrame

    image = np.zeros((2, 2, 3), np.uint8)
    assert SavedFrame(2, 119.5, 0.0, image, []).caption == "robot 2, theta 0, yaw +119.5"
    frame = SavedFrame(2, -47.8, 179.6, image, [])
    assert frame.caption == "robot 2, theta 180, yaw -47.8"
    assert frame.name == "robot2_theta180_yaw-048"


def test_a_frames_theta_is_the_robots_own_and_the_docs_say_so():
    """frames/robotN_thetaTTT_...: TTT is the robot's compass estimate in its own fixed frame
    (000 before the half turn, 180 after it, whichever way it faced in the world), and
    docs/mission.md never said what TTT was."""
    from pathlib import Path

    from fleetform.mission import SavedFrame
    from fleetform.sim import RobotSpec, Scene

    # facing west in the world: its own north is the way it faced at the start
    scene = Scene(
        robots=[RobotSpec(x=0.0, y=0.0, theta_deg=90.0), RobotSpec(x=0.6, y=0.3, theta_deg=90.0)]
    )
    with World.from_scene(scene, rng=0) as world:
        fleet = RobotFleet(world.robots, frames_per_robot=30)
        fleet.search([0], first=True, ctx=_Ctx())
    assert fleet.frames
    assert {f.name.split("_")[1] for f in fleet.frames} <= {"theta000", "theta359", "theta180"}
    frame = SavedFrame(2, -47.8, -179.8, np.zeros((2, 2, 3), np.uint8), [])
    assert frame.name.startswith("robot2_theta180_") and "theta -180" in frame.caption
    docs = (Path(__file__).parents[2] / "docs" / "mission.md").read_text()
    row = next(line for line in docs.splitlines() if line.startswith("| `frames/robotK_theta"))
    assert "`TTT` its orientation" in row and "in its own fixed frame, not the world's" in row


def test_a_robot_whose_set_head_yaw_takes_no_strict_serves_the_mission():
    """The fleet passed strict=False to every set_head_yaw, and a robot written as
    set_head_yaw(self, deg) failed its first search; strict is passed only when asked for."""
    from fleetform.mission._fleet import _Answerable

    class Plain:
        def __init__(self) -> None:
            self.yaws: list[float] = []

        def set_head_yaw(self, deg):
            self.yaws.append(deg)

        @property
        def head_yaw(self) -> float:
            return self.yaws[-1]

    plain = Plain()
    _Answerable(0, plain).set_head_yaw(10.0)  # type: ignore[arg-type]
    assert plain.yaws == [10.0]


@pytest.mark.parametrize(
    ("head", "told", "words"),
    [
        (lambda deg: deg, 130.0, None),  # a head that turns beyond the limit, as told
        (lambda deg: max(-119.5, min(119.5, deg)), 130.0, None),  # clamped, as the protocol says
        (lambda deg: deg - 3.0, 60.0, None),  # a real NAO's settles within 3 degrees
        (lambda deg: 0.0, 119.5, "set_head_yaw(119.5) left head_yaw at 0.0, more than 5 deg"),
        (
            math.radians,
            130.0,
            "set_head_yaw(130.0) left head_yaw at 2.3, more than 5 deg from 119.5",
        ),
    ],
)
def test_a_head_that_does_not_go_where_it_is_told_is_named(head, told, words):
    """A head that ignored set_head_yaw, or took radians, gave 'nobody sees anybody' or a map
    that disagreed with itself: the head's yaw is read back after each set_head_yaw."""
    from fleetform.mission._fleet import _Answerable

    class Head(_Still):
        def set_head_yaw(self, deg: float, *, strict: bool = False) -> None:
            self._yaw = head(deg)

    robot = _Answerable(1, Head())  # type: ignore[arg-type]
    if words is None:
        robot.set_head_yaw(told)
    else:
        with pytest.raises(InputError, match="^robot 1: " + re.escape(words)):
            robot.set_head_yaw(told)


def test_a_bad_truth_after_the_start_is_no_truth_not_a_failure():
    """Truth is only recorded: one bad answer mid-mission ended it ('walk: truth: ...')."""
    answers = iter([[[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]], [[0.0, 0.0, np.nan], [0.8, 0.0, 0.0]]])
    fleet = RobotFleet([_Still(), _Still()], truth=lambda: next(answers))
    assert fleet.truth() is None


def test_an_agents_fleet_recognizes_robots_with_the_recognizer_it_is_given():
    from fleetform.mission import AgentFleet
    from fleetform.vision import Recognizer

    class NoPeers:
        def on_death(self, callback: Any) -> None:
            pass

    recognizer = Recognizer()
    fleet = AgentFleet(0, 2, _Still(), NoPeers(), recognizer=recognizer)  # type: ignore[arg-type]
    assert fleet.local.recognizer is recognizer


def test_a_truth_or_clock_hook_that_raises_is_named_not_a_crash(caplog):
    """The hooks are the caller's own code: truth's exception made the mission a traceback, for
    a record-only answer; a clock's ended it with no robot named."""
    answers = iter([[[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]]])

    def truth() -> Any:
        return next(answers)  # StopIteration after the start's answer

    fleet = RobotFleet([_Still(), _Still()], truth=truth)
    assert fleet.truth() is None
    assert "ground truth: truth() raised StopIteration" in caplog.text
    with pytest.raises(InputError, match="truth\\(\\) raised ZeroDivisionError"):
        RobotFleet([_Still(), _Still()], truth=lambda: 1 / 0)  # at the start: before anything

    def clock(k: int) -> float:
        if k == 1:
            raise RuntimeError("no time")
        return 1.0

    fleet = RobotFleet([_Still(), _Still()], clock=clock)
    assert fleet.clock(0) == 1.0 and fleet.clock(1) == 0.0
    assert fleet.silent is not None
    assert str(fleet.silent) == "robot 1: clock(1) raised RuntimeError: no time"


def test_a_mission_of_robots_recognizes_with_the_recognizer_it_is_given():
    """``run_mission(robots, recognizer=...)``: a real NAO's own M-base and D-base reach the
    search (mission --naoqi --mbase/--dbase; there was no way to give them)."""
    from fleetform.mission import run_mission
    from fleetform.vision import Recognizer

    class Counting(Recognizer):
        pictures = 0

        def recognize(self, image: Any, method: Any = None) -> Any:
            self.pictures += 1
            return []

    recognizer = Counting()
    with World.from_scene(random_scene(2, seed=1)) as world:
        result = run_mission(world.robots, recognizer=recognizer)
    assert recognizer.pictures > 0 and not result.success
    assert "nobody sees anybody" in (result.failure or "")
    # nothing recognised in any picture: what to check (RGB pictures found nobody, no hint)
    assert (result.failure or "").endswith(
        "; no robot recognised a NAO in any picture: check that capture() gives BGR uint8 "
        "pictures (OpenCV's order, not RGB) and that the head turns with set_head_yaw"
    )


def test_robots_that_saw_each_other_only_beyond_the_range_get_no_hint_about_pictures():
    from fleetform.sim import RobotSpec, Scene

    scene = Scene(robots=[RobotSpec(x=0.0, y=0.0), RobotSpec(x=0.0, y=1.3)])
    with World.from_scene(scene, rng=0) as world:
        fleet = RobotFleet(world.robots, sensing_range=1.0)  # dropped beyond 1.1 m
        result = run_mission(fleet, params=MissionParams(rescan_rounds=0))
    assert "nobody sees anybody" in (result.failure or ""), result.failure
    assert "capture()" not in (result.failure or "") and all(fleet.sightings.values())


def test_mission_bases_are_for_naoqi_and_bad_files_are_refused_before_anything(tmp_path, capsys):
    from importlib import resources

    from fleetform._cli.mission import bases_recognizer
    from fleetform.cli import main

    shipped = resources.files("fleetform.vision").joinpath("data/dbase.json").read_text()
    dbase = tmp_path / "dbase.json"
    dbase.write_text(shipped)
    assert bases_recognizer(None, None) is None
    assert bases_recognizer(None, dbase).dbase is not None
    out = tmp_path / "m"
    for args, words in (
        (["--robots", "3", "--dbase", str(dbase)], "--mbase and --dbase go with --naoqi"),
        (["--naoqi", "127.0.0.1:1,127.0.0.1:2", "--dbase", str(tmp_path / "no.json")], "no.json"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(["mission", *args, "--out", str(out)])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and words in err, err
        assert not out.exists()


def test_a_missions_result_pickles_copies_and_prints_short():
    """``pickle.dumps(run)`` and ``copy.deepcopy(run)`` failed ("cannot pickle 'module'
    object": the result held the fleet and its closed world), and its repr printed every
    picture (20 KB)."""
    import copy
    import pickle

    from fleetform.mission import run_mission

    with World.from_scene(random_scene(3, seed=1)) as world:
        bots = world.robots
        run = run_mission(bots, truth=world.true_poses, clock=lambda k: bots[k].clock_s)
    assert run.success and run.frames and run.fleet is not None
    again = pickle.loads(pickle.dumps(run))
    assert again.to_json(seed=1) == run.to_json(seed=1) and again.fleet is None
    assert copy.deepcopy(run).to_json(seed=1) == run.to_json(seed=1)
    assert "SavedFrame" not in repr(run) and "fleet=" not in repr(run)


@pytest.mark.parametrize(
    ("member", "answer", "words"),
    [
        ("capture", np.zeros((240, 320, 3)), "capture() returned a float64 array of shape"),
        ("camera", (320, 240), "camera returned (320, 240), not a fleetform.robot.CameraSpec"),
        ("imu_yaw", None, "imu_yaw() returned None, not a finite number of degrees"),
        ("head_yaw", float("nan"), "head_yaw returned nan, not a finite number of degrees"),
        (
            "camera",
            CameraSpec(width=640, height=480),
            "capture() returned a 320 x 240 picture, not the 640 x 480 its camera (CameraSpec) says",
        ),
    ],
)
def test_a_robots_answer_of_the_wrong_kind_is_named(member, answer, words):
    """A float picture ended the search with "image: expected dtype uint8" and no robot named;
    a tuple for a camera, and None for the inertial yaw, were raw tracebacks from deep inside; a
    picture of another size than the camera says was taken, every bearing off by the ratio."""
    from fleetform.mission import run_mission

    class Odd(_Still):
        pass

    if member in ("camera", "head_yaw"):
        setattr(Odd, member, property(lambda self: answer))
    else:
        setattr(Odd, member, lambda self: answer)
    try:
        result = run_mission([_Still(), Odd()])
        text = result.failure or ""
    except InputError as exc:
        text = str(exc)
    assert f"robot 1: {words}" in text, text


@pytest.mark.parametrize(
    ("kw", "words"),
    [
        ({"profile": 3}, "profile is 3, not a FleetProfile"),
        ({"params": {"schedule": "x"}}, "params is {'schedule': 'x'}, not a MissionParams"),
        ({"body_radius": "0.15"}, "body_radius must be positive metres, got '0.15'"),
        ({"clock": 5}, "clock must be callable, got 5"),
    ],
)
def test_run_missions_arguments_of_the_wrong_kind_are_refused_before_anything(kw, words):
    """They were raw AttributeErrors and TypeErrors (a clock of 5 failed mid-search, blaming
    robot 0)."""
    from fleetform.mission import run_mission

    robots = [_Still(), _Still()]
    with pytest.raises(InputError, match=re.escape(words)):
        run_mission(robots, **kw)
    assert all(r.calls == [] for r in robots)


class _Clocked(_Still):
    """A still robot on a clock of its own: 0.1 s per picture, a turn at 30 deg/s; its inertial
    unit follows its turns. Its pictures take a little wall time too (a search is not instant)."""

    def __init__(self) -> None:
        super().__init__()
        self.t = 0.0
        self._body = 0.0

    def capture(self) -> Any:
        import time

        time.sleep(0.002)
        self.t += 0.1
        return super().capture()

    def rotate(self, deg: float) -> None:
        self.t += abs(deg) / 30.0
        self._body += deg
        super().rotate(deg)

    def imu_yaw(self) -> float:
        return self._body


def _mission_of(fleet: Any) -> Any:
    from fleetform.mission import InProcessBus
    from fleetform.mission import _mission as mission_module

    profile = mission_module.get_profile("nao")
    return mission_module._Mission(
        fleet,
        profile,
        MissionParams(),
        InProcessBus(),
        mission_module.LocalizeSettings.from_profile(profile),
        None,
    )


def _one_search_s() -> float:
    bot = _Clocked()
    RobotFleet([bot], clock=lambda _k: bot.t).search([0], first=False, ctx=_Ctx())
    return bot.t


def test_robots_that_search_in_turns_search_in_turns_on_the_clock():
    """The robots search one after the other (none turns in another's pictures), but the clock
    had them search together: a 5-robot scene's search said 19.4 s, one robot's search."""
    bots = [_Clocked() for _ in range(3)]
    fleet = RobotFleet(bots, clock=lambda k: bots[k].t)
    m = _mission_of(fleet)
    m.begin("search", "in turns")
    fleet.search([0, 1, 2], first=False, ctx=m)
    ends = [m.now(i) for i in range(3)]
    m.end()
    one = _one_search_s()
    assert m.phases[-1].sim_seconds == pytest.approx(3 * one)
    assert ends == pytest.approx([one, 2 * one, 3 * one])  # each after the one before


def test_agents_that_search_in_turns_count_the_turns_on_every_agents_clock():
    """fleet up: every agent's search phase lasted one search, as in one process."""
    import threading

    from fleetform.mission import AgentFleet

    class Hub:
        """Three agents' states, in memory: every agent always alive."""

        def __init__(self) -> None:
            self.states: dict[int, dict[str, Any]] = {}
            self.cond = threading.Condition()

    class Peers:
        def __init__(self, hub: Hub, me: int) -> None:
            self.hub, self.me = hub, me

        def set_state(self, state: dict[str, Any]) -> None:
            with self.hub.cond:
                self.hub.states[self.me] = dict(state)
                self.hub.cond.notify_all()

        def states(self) -> dict[int, dict[str, Any]]:
            with self.hub.cond:
                return {j: dict(s) for j, s in self.hub.states.items() if j != self.me}

        def alive(self) -> set[int]:
            return {0, 1, 2}

        def ask(self, ids: Any) -> None:
            pass

        def wait(self, timeout_s: float) -> None:
            with self.hub.cond:
                self.hub.cond.wait(timeout_s)

        def on_death(self, callback: Any) -> None:
            pass

    hub = Hub()
    bots = [_Clocked() for _ in range(3)]
    took: dict[int, Any] = {}

    def agent(i: int) -> None:
        fleet = AgentFleet(
            i, 3, bots[i], Peers(hub, i), clock=lambda _k: bots[i].t, barrier_timeout_s=20.0
        )
        m = _mission_of(fleet)
        try:
            fleet.barrier("start")
            m.begin("search", "in turns")
            fleet.search([0, 1, 2], first=False, ctx=m)
            m.end()
            took[i] = m.phases[-1].sim_seconds
        except Exception as exc:  # noqa: BLE001 - the test reads it
            took[i] = exc

    threads = [threading.Thread(target=agent, args=(i,), daemon=True) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60.0)
    assert not any(t.is_alive() for t in threads)
    assert took == {i: pytest.approx(3 * _one_search_s()) for i in range(3)}
