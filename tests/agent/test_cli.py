"""``fleetform agent`` and ``fleetform fleet up``: bad input gets one line and exit code 2, before
any process starts or any robot is contacted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fleetform.cli import main
from fleetform.errors import InputError

pytestmark = pytest.mark.agent


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--on-death", "later"], "--on-death"),
        (["--schedule", "sometimes"], "schedule"),
        (["--kill", "x@walk"], "--kill"),
        (["--kill", "7@walk"], "--kill"),
        (["--kill", "1@lunch"], "--kill"),
        (["--delay", "1e9"], "--delay"),  # the agents never ended: fleet up hung to --timeout
    ],
)
def test_fleet_up_refuses_bad_input_before_starting_anything(tmp_path, capsys, argv, words):
    out = tmp_path / "up"
    code, _text, err = run(["fleet", "up", "--robots", "3", "--out", str(out), *argv], capsys)
    assert code == 2
    assert words in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("robots", [[], [{"x": 0, "y": 0}]])
def test_fleet_up_names_a_scene_with_too_few_robots(tmp_path, capsys, robots):
    """ "the scene has 0 robot(s); a mission needs 2 or more" did not say which scene."""
    path = tmp_path / "few.json"
    path.write_text(json.dumps({"robots": robots}))
    out = tmp_path / "up"
    code, _text, err = run(["fleet", "up", "--scene", str(path), "--out", str(out)], capsys)
    assert code == 2 and not out.exists()
    assert err.splitlines() == [
        f"fleetform: error: {path}: the scene has {len(robots)} robot(s); a mission needs 2 or more"
    ]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--id", "5", "--robots", "2"], "roster is 0..1"),
        (["--id", "0", "--robots", "2", "--fleet", "a/b"], "--fleet"),
        (["--id", "0", "--robots", "2", "--on-death", "later"], "--on-death"),
        (["--id", "0"], "--robots N"),
        (["--id", "0", "--robots", "2", "--delay", "6"], "--delay"),
        # Zenoh's own words, without its wrapping and the paths of its Rust sources
        (["--id", "0", "--robots", "2", "--listen", "foo"], "--listen foo: Endpoints must be of"),
        # Zenoh took these and the agent waited its whole --join-timeout for nobody
        (
            ["--id", "0", "--robots", "2", "--connect", "tcp/127.0.0.1:99999"],
            "--connect tcp/127.0.0.1:99999: port '99999' is not within 1..65535",
        ),
        (["--id", "0", "--robots", "2", "--connect", "tcp/127.0.0.1"], "tcp/127.0.0.1: no port"),
        (["--id", "0", "--robots", "2", "--connect", "tcp/:7447"], "tcp/:7447: no host"),
        (["--id", "0", "--robots", "2", "--listen", "tcp/0.0.0.0:x"], "port 'x' is not within"),
        # NAOqi's form: Zenoh failed only after the robot was reached, naming its cargo paths
        (
            ["--id", "0", "--robots", "2", "--connect", "tcp://127.0.0.1:7447"],
            "--connect tcp://127.0.0.1:7447: Zenoh's form is PROTOCOL/HOST:PORT, without '//' "
            "(tcp/127.0.0.1:7447;",
        ),
        # listening nowhere, connecting nowhere: it waited its whole --join-timeout
        (["--id", "0", "--robots", "2"], "give --listen ENDPOINT or --connect ENDPOINT"),
        # taken, and waited for (a fuzzing review)
        (["--id", "0", "--robots", str(10**20)], "at most 10,000 agents"),
        # time.sleep's OverflowError, a traceback
        (["--id", "0", "--robots", "2", "--settle", "inf"], "--settle"),
        (["--id", "0", "--discover", "inf"], "--discover"),
    ],
)
def test_an_agent_refuses_bad_input_before_reaching_its_robot(capsys, argv, words):
    base = ["agent", "--robot", "tcp://127.0.0.1:1"]
    if "--fleet" not in argv:
        base += ["--fleet", "lab"]
    code, text, err = run([*base, *argv], capsys)
    assert code == 2
    assert words in err and "Connection refused" not in err
    assert ".cargo" not in err and "Json5Err" not in err
    assert "connecting to" not in text + err  # refused before its banner names whom it waits for


def test_an_agent_refuses_a_state_file_on_standard_output(capsys):
    """``--state -`` wrote the state to stdout at every barrier, amid the agent's lines, and a
    restart looked for a file named ``-``: one line, exit code 2, before the robot is reached;
    the library refuses it too."""
    from fleetform.agent import run_agent
    from fleetform.mission import MissionParams
    from fleetform.profile import load_profile

    argv = ["agent", "--robot", "tcp://127.0.0.1:1", "--fleet", "lab", "--id", "0"]
    code, text, err = run([*argv, "--robots", "2", "--state", "-"], capsys)
    assert code == 2 and text == ""
    assert err.splitlines() == [
        "fleetform: error: --state -: the state is written at every barrier and read back on a "
        "restart; give a file"
    ]
    with pytest.raises(InputError, match="--state -"):
        run_agent(
            me=0, size=2, robot_url="tcp://127.0.0.1:1", fleet="lab",
            profile=load_profile("nao"), params=MissionParams(), config=None, state_file=Path("-"),
        )  # fmt: skip


def test_an_agent_refuses_a_zenoh_configuration_nested_too_deeply(tmp_path, capsys):
    """Zenoh's JSON5 parser recursed without a limit: 100,000 nested lists crashed the agent
    with SIGSEGV. Brackets inside strings and comments do not count."""
    deep = tmp_path / "deep.json5"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    argv = ["agent", "--robot", "tcp://127.0.0.1:1", "--fleet", "lab", "--id", "0"]
    code, _, err = run([*argv, "--robots", "2", "--zenoh", str(deep)], capsys)
    assert code == 2 and "nested 100000 levels deep, more than 64" in err
    from fleetform.agent import zenoh_config

    fine = tmp_path / "z.json5"
    fine.write_text('{mode: "peer", /* [[[[ */ listen: {endpoints: ["tcp/127.0.0.1:0"]}} // ]]')
    zenoh_config(fine)  # (taken)


# Profiles NAOs cannot hold: discs smaller than their bodies, a range beyond their cameras.
_NAO_BAD = [
    ({"radius": 0.1}, "field 'radius'", "at least 0.15 m"),
    ({"sensing_range": 2.0}, "field 'sensing_range'", "at most 1.45 m"),
]


@pytest.mark.parametrize(("bad", "field", "bound"), _NAO_BAD)
@pytest.mark.parametrize(
    "argv",
    [
        ["fleet", "up", "--robots", "3"],
        ["agent", "--id", "0", "--robots", "2", "--fleet", "lab", "--robot", "tcp://127.0.0.1:1"],
    ],
)
def test_agents_refuse_a_profile_naos_cannot_hold(tmp_path, capsys, argv, bad, field, bound):
    """The planner takes a radius of 0.1 m (point robots are fine for it), but NAOs of 0.15 m
    would be planned into each other; localization takes a 2 m range, but a NAO's camera
    recognises NAOs out to 1.45 m: refused in one line naming the file, the field and the
    bound, before any process starts or the robot is contacted."""
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"base": "nao", **bad}))
    out = tmp_path / "up"
    if argv[0] == "fleet":
        argv = [*argv, "--out", str(out)]
    code, _text, err = run([*argv, "--profile", str(path)], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert str(path) in err and field in err and bound in err
    assert not out.exists()


@pytest.mark.parametrize(("bad", "field", "bound"), _NAO_BAD)
def test_the_agents_api_refuses_a_profile_naos_cannot_hold(tmp_path, bad, field, bound):
    """``run_agent`` and ``fleet_up`` refuse what their commands refuse, in the same words,
    before the robot is contacted (nothing listens on its port) or any process starts."""
    from fleetform.agent import fleet_up, run_agent
    from fleetform.experiments import mission_scene
    from fleetform.mission import MissionParams
    from fleetform.profile import load_profile

    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"base": "nao", "name": "bad", **bad}))
    with pytest.raises(InputError) as exc:
        run_agent(
            me=0, size=2, robot_url="tcp://127.0.0.1:1", fleet="lab",
            profile=load_profile(path), params=MissionParams(), config=None,
        )  # fmt: skip
    assert str(exc.value).startswith(f"{path}: {field}: must be ")
    assert bound in str(exc.value)
    out = tmp_path / "up"
    with pytest.raises(InputError) as exc:
        fleet_up(mission_scene(3, seed=0), seed=0, folder=out, profile=str(path))
    assert str(exc.value).startswith(f"{path}: {field}: must be ")
    assert not out.exists()


def test_a_virtual_nao_server_that_ends_at_once_is_reported_as_such():
    from fleetform.errors import FleetformError
    from fleetform.sim._serve import spawn_server

    with pytest.raises(FleetformError, match=r"ended \(exit code 2\) before it served"):
        spawn_server(2, 0, extra=("--no-such-option",), timeout_s=60.0)


def test_an_agent_given_a_file_that_is_not_a_zenoh_configuration_says_so(tmp_path, capsys):
    bad = tmp_path / "zenoh.json5"
    bad.write_text("not json")
    code, _text, err = run(
        [
            "agent",
            "--id",
            "0",
            "--robots",
            "2",
            "--fleet",
            "lab",
            "--robot",
            "tcp://127.0.0.1:1",
            "--zenoh",
            str(bad),
        ],  # fmt: skip
        capsys,
    )
    assert code == 2
    assert "not a Zenoh configuration" in err and ".rs:" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("survivor", "finished"),
    [
        ({"failure": None}, True),  # a record from before ran_to_end
        ({"failure": None, "ran_to_end": True}, True),
        ({"failure": "turn: robot 2: ended 40.0 cm from ...", "ran_to_end": True}, True),
        ({"failure": "localize: the fleet is not connected", "ran_to_end": False}, False),
    ],
)
def test_a_killed_agent_is_said_to_be_finished_without_when_the_others_ran_to_the_end(
    survivor, finished
):
    """A survivor whose mission ran to its end with a follower beyond the tolerance now has a
    failure text: the note "the others finished without it" was lost with it."""
    from fleetform.agent._up import _agent_outcomes

    records = {0: {"agent": {"id": 0}, "success": False, **survivor}}
    agents = _agent_outcomes(records, 2, {0: 0, 1: -9}, killed=1)
    assert agents[1]["failure"].startswith("robot 1's agent ended without a record (killed)")
    assert agents[1]["failure"].endswith("the others finished without it") == finished


def test_fleet_ups_clean_up_stops_the_server_even_when_a_session_will_not_close():
    """Closing the observer's Zenoh session raised: the truth session and the virtual NAO
    server were never closed (the server held its ports for minutes)."""
    import subprocess
    import sys

    from fleetform.agent._up import _Started

    class Broken:
        def close(self):
            raise RuntimeError("zenoh: session already closed")

    server = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        started = _Started(server=server, observer=Broken())
        with pytest.raises(RuntimeError, match="zenoh"):
            started.close()
        assert server.poll() is not None  # stopped, not left running
    finally:
        if server.poll() is None:
            server.kill()
        server.wait(timeout=10)


def test_ctrl_c_while_the_virtual_nao_server_starts_stops_it(monkeypatch):
    """The caller has no handle on the server until it has printed its addresses: Ctrl-C then
    left it running for seconds after fleet up exited."""
    from fleetform.sim import _serve

    seen = []

    def interrupted(proc, lines, robots, timeout_s):
        seen.append(proc)
        raise KeyboardInterrupt

    monkeypatch.setattr(_serve, "_served_urls", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _serve.spawn_server(2, 0, timeout_s=60.0)
    assert len(seen) == 1 and seen[0].poll() is not None


def test_a_delay_beyond_what_the_agents_wait_for_each_other_is_refused_by_the_library_too():
    from fleetform.agent import MAX_DELAY_S, ZenohLink, check_faults
    from fleetform.errors import InputError

    check_faults(3, None, None, "stop", MAX_DELAY_S)
    with pytest.raises(InputError, match="--delay"):
        check_faults(3, None, None, "stop", MAX_DELAY_S + 1)
    with pytest.raises(InputError, match="delay within"):
        ZenohLink("lab", 0, 2, None, delay_s=1e9)


def test_a_starting_agent_says_what_it_waits_for_and_how_long(capsys):
    """A lone agent printed nothing for 60 s, then "robot(s) [1] did not join"."""
    pytest.importorskip("qi")
    from .conftest import endpoint

    argv = ["agent", "--id", "0", "--robots", "3", "--fleet", "lab", "--robot", "tcp://127.0.0.1:1"]
    code, out, _err = run([*argv, "--join-timeout", "7", "--listen", endpoint()], capsys)
    assert code == 2  # nothing listens there: the robot cannot be reached
    assert "waiting up to 7 s for robot(s) 1, 2 to join fleet 'lab'" in out.splitlines()[0]


def test_the_robots_an_agent_waits_for_are_said_in_runs():
    """An agent of a fleet of 10,000 printed each of the 9,999 others' ids: a line of 59 KB."""
    from fleetform._cli.agent import _joining_line

    line = _joining_line(1, "lab", "tcp://127.0.0.1:9559", 10_000, None, 60.0)
    assert "robot(s) 0, 2-9999 to join fleet 'lab'" in line and len(line) < 200
    assert "robot(s) 0, 1, 3-7 to join" in _joining_line(2, "lab", "r", 8, None, 60.0)


@pytest.mark.parametrize(
    ("survivor", "killed_first"),
    [
        # --on-death continue: the others finished, a follower of the dead robot is off its place
        ({"failure": "correct: robot 0: ended 48.7 cm from ... parent robot 2", "ran_to_end": True},
         True),
        # --on-death stop: the survivor's failure already names the death
        ({"failure": "walk: robot 2's agent is gone", "ran_to_end": False}, False),
    ],
)  # fmt: skip
def test_a_mission_failed_by_a_kill_names_the_killed_robot_first(survivor, killed_first):
    """The failure named a follower's error; the cause was its parent, killed."""
    from fleetform.agent._up import _agent_outcomes, _fleet_failure

    records = {i: {"agent": {"id": i}, "success": False, **survivor} for i in (0, 1)}
    agents = _agent_outcomes(records, 3, {0: 1, 1: 1, 2: -9}, killed=2)
    failure = _fleet_failure(agents, records, killed=2)
    assert failure is not None and survivor["failure"] in failure
    assert failure.startswith("robot 2's agent ended without a record (killed)") == killed_first


def test_a_fleet_that_left_no_record_still_gets_a_failed_mission_record_and_figure(tmp_path):
    """A fleet stopped at its --timeout before any agent wrote its record: fleet up exited 2 and
    wrote nothing, the agents' logs went with the temporary folder."""
    import numpy as np

    from fleetform.agent._up import merge_records
    from fleetform.mission import plot_mission

    start = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    final = start + [0.1, 0.0, 0.0]
    record = merge_records(
        tmp_path, 2, {0: -15, 1: -15}, final, start, None, 4,
        failure="the fleet did not end within 5 s", stopped=True,
    )  # fmt: skip
    assert not record["success"] and record["failure"] == "the fleet did not end within 5 s"
    assert record["seed"] == 4 and record["robots"] == 2
    assert [a["failure"] for a in record["agents"]] == [
        f"robot {i}'s agent ended without a record (stopped at the timeout)" for i in (0, 1)
    ]
    np.testing.assert_allclose(record["truth"]["final"], [[0.1, 0.0, 0.0], [1.1, 0.0, 0.0]])
    plot_mission(record)  # mission.png can be drawn from it


@pytest.mark.parametrize(
    ("summaries", "merged"),
    [
        # fleet up --robots 6 --seed 3: robot 0's own "1 parent found" was taken for the fleet's
        (
            ["1 parent found, 0 corrections walked", "1 parent found, 1 correction walked",
             "1 parent found, 1 correction walked", "0 parents found, 0 corrections walked",
             "1 parent found, 1 correction walked", "1 parent found, 1 correction walked"],
            "5 parents found, 4 corrections walked",
        ),
        (["0 parents found, 0 corrections walked (2 rounds)",
          "1 parent found, 1 correction walked (2 rounds)"],
         "1 parent found, 1 correction walked (2 rounds)"),
    ],
)  # fmt: skip
def test_the_merged_correction_summary_counts_every_agents_robot(summaries, merged):
    from fleetform.agent._up import _merge_phases

    def record(summary: str) -> dict:
        return {
            "phases": [{"name": "correct", "sim_seconds": 1.0, "notes": [], "summary": summary}]
        }

    records = {i: record(s) for i, s in enumerate(summaries)}
    phases = [dict(records[0]["phases"][0])]
    _merge_phases(phases, records)
    assert phases[0]["summary"] == merged


@pytest.mark.parametrize("first_noted", [True, False])
def test_the_merged_notes_keep_those_about_a_robot_whose_agent_left_no_record(first_noted):
    """fleet up --robots 3 --seed 4 --kill 2@walk --on-death continue: agents 0 and 1 both noted
    robot 2's distance from its place in the walk, but the merged walk had no notes (only the
    lowest id's notes about itself and each agent's about its own robot were kept)."""
    from fleetform.agent._up import _merge_phases

    dead = {"robot": 2, "what": "its agent gone, it stopped 47.6 cm from its place"}
    fleet = {"robot": None, "what": "the fleet's own"}

    def record(i: int, notes: list[dict]) -> dict:
        own = {"robot": i, "what": f"robot {i}'s own"}
        phase = {"name": "walk", "sim_seconds": 7.0, "notes": [fleet, own, *notes], "summary": ""}
        return {"phases": [phase]}

    records = {0: record(0, [dead] if first_noted else []), 1: record(1, [dead])}
    phases = [dict(records[0]["phases"][0])]
    _merge_phases(phases, records, n=3)
    assert phases[0]["notes"] == [
        fleet, {"robot": 0, "what": "robot 0's own"}, *([dead] if first_noted else []),
        {"robot": 1, "what": "robot 1's own"}, *([] if first_noted else [dead]),
    ]  # fmt: skip


def _ended_record(i: int, success: bool = True) -> dict:
    """An agent's record written at fleet up's SIGTERM while it waited for the others' end: its
    mission had ended (no ``interrupted``), its ``agent`` part only what a signal leaves."""
    return {
        "success": success,
        "failure": None if success else "correct: robot 1: ended 12.0 cm from its place",
        "ran_to_end": True,
        "interrupted": None,
        "phases": [],
        "truth": {"start": [], "final": [], "paths": [[], []], "common_to_world": None},
        "sim_seconds": 30.0,
        "agent": {"id": i, "messages": {"state": 3}, "bytes": {"state": 300}, "interrupted": True},
    }


def test_a_fleet_that_had_ended_its_mission_at_the_timeout_keeps_its_outcome(tmp_path):
    """``--timeout 12`` came while every agent lingered at the end barrier: their records said
    success, the mission said "did not end within 12 s; robot 0 in ended at 'end', ..."."""
    import numpy as np

    from fleetform.agent._up import _record_interruptions, _timeout_failure, merge_records

    for i in range(2):
        (tmp_path / f"agent-{i}.json").write_text(json.dumps(_ended_record(i)))
    states = {i: {"phase": "ended", "what": "end", "seq": 20} for i in range(2)}
    failure = _timeout_failure(12.0, 2, states, _record_interruptions(tmp_path, 2))
    assert failure is None
    poses = np.zeros((2, 3))
    record = merge_records(
        tmp_path, 2, {0: 143, 1: 143}, poses, poses, None, 0, failure=failure, stopped=True,
        signalled=True,
    )  # fmt: skip
    assert record["success"] and record["failure"] is None
    # one that had not ended: the mission failed, saying where each agent was, in plain words
    (tmp_path / "agent-1.json").unlink()
    states[1] = {"phase": "correct", "what": "correct 1", "seq": 18}
    failure = _timeout_failure(12.0, 2, states, _record_interruptions(tmp_path, 2))
    assert failure is not None and "robot 0 had ended its mission, waiting for the" in failure
    assert "robot 1 in correct at 'correct 1'" in failure and " in ended" not in failure


def test_every_agent_entry_has_the_fields_the_readme_lists(tmp_path):
    """A killed agent's entry had only id, exit_code, success and failure; one whose record was
    written at a signal lacked deaths, stopped_at, attempt, ...: KeyErrors for scripts."""
    import numpy as np

    from fleetform.agent._up import merge_records

    readme = (
        "id exit_code success failure messages bytes dropped refused deaths stopped_at attempt "
        "earlier_attempts restarted"
    ).split()
    (tmp_path / "agent-0.json").write_text(json.dumps(_ended_record(0, success=False)))
    heard = {1: ({"reports": 1, "plan-digest": 1, "state": 4}, {"reports": 130, "state": 500})}
    start = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    final = np.array([[0.0, 0.0, 0.0], [-0.793, 0.25, 0.5]], dtype=np.float32)
    record = merge_records(
        tmp_path, 2, {0: 1, 1: -9}, final, start, 1, 0, heard=heard
    )  # fmt: skip
    for a in record["agents"]:
        assert set(readme) <= set(a), a
    assert record["agents"][0]["record"] and record["agents"][0]["deaths"] is None
    dead = record["agents"][1]
    assert not dead["record"] and dead["messages"] == {"reports": 1, "plan-digest": 1, "state": 4}
    assert record["bus"] == {"messages": 3 + 6, "bytes": 300 + 630}
    # the killed robot's final pose as every other's: rounded (not -0.7929999828338623)
    assert record["truth"]["final"][1] == [
        -0.793,
        0.25,
        round(float(np.degrees(np.float32(0.5))), 3),
    ]


def test_an_agent_checks_its_robots_url_before_saying_whom_it_connects_to(capsys):
    argv = ["agent", "--id", "0", "--robots", "2", "--fleet", "lab"]
    code, out, err = run([*argv, "--robot", "127.0.0.1:197510"], capsys)
    assert code == 2 and "connecting to" not in out + err
    assert "robot URL '127.0.0.1:197510'" in err and "port in 1-65535" in err


def test_an_agents_seed_says_what_it_seeds(capsys):
    """--seed said "Seed of the random fleet and every noise": an agent has no fleet."""
    code, out, _err = run(["agent", "--help"], capsys)
    assert code == 0
    text = " ".join(out.split())
    assert "random fleet" not in text
    assert "which messages --drop loses and how long --delay holds each" in text


def test_an_agents_phase_line_carries_the_phases_notes():
    from fleetform._cli.agent import _phase_line
    from fleetform.mission import Phase

    phase = Phase("search", 19.0, summary="2 detections (0: 1, 1: 1)")
    phase.notes.append({"robot": None, "what": "the robots do not face one way"})
    phase.notes.append({"robot": 1, "what": "must search again"})
    assert _phase_line(0, phase) == (
        "robot 0:     search   19.0 s  2 detections (0: 1, 1: 1)  (the robots do not face one "
        "way; robot 1: must search again)"
    )


def test_a_restarts_saved_orientation_is_within_a_half_turn(tmp_path):
    """The state file said orientation_deg 451.8."""
    from types import SimpleNamespace

    from fleetform.agent._run import _saver

    path = tmp_path / "state.json"
    for raw, wrapped in ((451.8, 91.8), (-190.0, 170.0), (180.0, 180.0), (-45.0, -45.0)):
        heading = SimpleNamespace(orientation_deg=raw)
        agent = SimpleNamespace(
            me=0, attempt=0, seq=3, local=SimpleNamespace(headings={0: heading}),
            guarded=SimpleNamespace(last_imu_deg=12.0),
        )  # fmt: skip
        _saver(path, "lab")(agent)
        assert json.loads(path.read_text())["orientation_deg"] == pytest.approx(wrapped)


def test_agents_are_killed_even_when_the_wait_for_their_stop_is_interrupted():
    """A third Ctrl-C during fleet up's close() came while it waited for the SIGTERM'd agents:
    it left them running (the kill that follows the wait was never reached)."""
    import subprocess
    import sys

    from fleetform.agent._up import _stop

    class Interrupted(subprocess.Popen):
        """A process whose first wait for its stop is interrupted by Ctrl-C."""

        interrupt = True

        def wait(self, timeout=None):
            if Interrupted.interrupt and timeout is not None:
                Interrupted.interrupt = False
                raise KeyboardInterrupt
            return super().wait(timeout)

    deaf = (
        "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
        "print('ready', flush=True); time.sleep(60)"
    )
    procs = [Interrupted([sys.executable, "-c", deaf], stdout=subprocess.PIPE) for _ in range(2)]
    try:
        for p in procs:
            assert p.stdout is not None and p.stdout.readline() == b"ready\n"
        with pytest.raises(KeyboardInterrupt):
            _stop(procs)
        for p in procs:
            assert p.wait(timeout=10) == -9  # killed, not left running
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
            if p.stdout is not None:
                p.stdout.close()


def test_where_an_agent_was_names_no_barrier_of_another_phase():
    """An agent whose record put it in walk, its last state heard at the plan's barrier, was
    said to be "in walk at 'plan 3'": a barrier walk does not have."""
    from fleetform.agent._up import _where

    states = {
        0: {"phase": "plan", "what": "plan 3"},
        1: {"phase": "walk", "what": "walk 2 step 1"},
        2: {"phase": "ended", "what": "end"},
    }
    where = _where(4, states, {0: "walk", 1: "walk", 2: "correct", 3: "plan"})
    assert where.startswith(
        "robot 0 in walk (its record), robot 1 in walk at 'walk 2 step 1', "
        "robot 2 had ended its mission, waiting for the others' end, "
        "robot 3 in plan (its record; no state heard)"
    )
    assert "plan 3" not in where


def test_every_agent_entry_has_the_same_fields_null_where_unknown():
    """``fault_seed`` was missing from the entries of agents without a record, and
    ``interrupted`` was only in those of agents a signal had interrupted."""
    from fleetform.agent._up import _agent_outcomes

    interrupted = {"id": 0, "fault_seed": 7, "interrupted": True, "messages": {}, "bytes": {}}
    ended = {"id": 1, "fault_seed": 7, "interrupted": False, "messages": {}, "bytes": {}}
    records = {
        0: {"agent": interrupted, "success": False, "failure": "walk: interrupted"},
        1: {"agent": ended, "success": True, "failure": None},
    }
    agents = _agent_outcomes(records, 3, {0: 130, 1: 0, 2: -9}, killed=2)
    assert len({frozenset(a) for a in agents}) == 1
    assert [a["interrupted"] for a in agents] == [True, False, None]
    assert [a["fault_seed"] for a in agents] == [7, 7, None]


@pytest.mark.parametrize(("argv", "settle"), [([], None), (["--settle", "0.4"], 0.4)])
def test_agent_passes_settle_to_its_naoqi_robot(monkeypatch, capsys, argv, settle):
    """A real NAO's streaming camera needs its pictures to wait after a motion: `mission --naoqi`
    took --settle, an agent (one per real NAO) had no way to say it."""
    import fleetform.agent

    seen = {}

    def fake_run_agent(**kwargs):
        seen.update(kwargs)
        return {"success": True, "failure": None, "agent": {"messages": {}, "bytes": {}}}

    monkeypatch.setattr(fleetform.agent, "run_agent", fake_run_agent)
    base = ["agent", "--id", "0", "--fleet", "f", "--robot", "tcp://127.0.0.1:9559"]
    code, text, _ = run([*base, "--robots", "2", "--connect", "tcp/127.0.0.1:7447", *argv], capsys)
    assert code == 0 and "pyramid built" in text
    assert seen["settle_s"] == settle


def _console():
    import io

    from rich.console import Console

    return Console(file=io.StringIO(), highlight=False, soft_wrap=True, width=100)


def test_fleet_ups_console_shows_the_merged_phases_as_mission_prints_them(tmp_path):
    """fleet up's console said only "robot 3: search", "robot 0: search", ... (32 lines for 4
    robots) and never a phase's summary or notes, which were only in mission.json and the
    agents' logs. After the fleet's end it prints the merged record's phases with mission's own
    line (``phase_line``: its notes after it), and says that OUT holds agents/."""
    from fleetform._cli.agent import _report_up
    from fleetform._cli.mission import _Display
    from fleetform.mission import Phase

    phases = [
        Phase("search", 18.8, summary="10 detections (0: 3, 1: 2, 2: 3, 3: 2)"),
        Phase("plan", 0.0, summary="min-squared, synchronized, leader robot 3, total 1.39 m"),
        Phase("correct", 9.5, summary="3 parents found, 3 corrections walked"),
    ]
    phases[2].notes += [
        {"robot": 2, "what": "compass refused 1 step(s); the inertial unit stood in"},
        {"robot": 1, "what": "compass refused 1 step(s); the inertial unit stood in"},
    ]
    entry = {"id": 0, "exit_code": 0, "messages": {"state": 3}, "dropped": 0, "failure": None}
    record = {
        "success": True, "failure": None, "max_error_m": None, "errors": [], "contacts": 0,
        "truth": None, "sim_seconds": 28.3, "wall_seconds": 17.2, "interrupted": None,
        "bus": {"messages": 3, "bytes": 300}, "phases": [p.to_json() for p in phases],
        "agents": [entry],
    }  # fmt: skip
    out = tmp_path / "up"
    (out / "agents").mkdir(parents=True)
    console = _console()
    _report_up(record, out, console, as_json=False)
    lines = console.file.getvalue().splitlines()
    # mission's display, for the same phases
    display = _Display(False, "")
    display.console = _console()
    for p in phases:
        display("end", p)
    assert lines[:3] == display.console.file.getvalue().splitlines()
    assert lines[0] == "    search   18.8 s  10 detections (0: 3, 1: 2, 2: 3, 3: 2)"
    assert lines[2] == (
        "   correct    9.5 s  3 parents found, 3 corrections walked  (robots 2, 1: compass "
        "refused 1 step(s); the inertial unit stood in)"
    )
    assert lines[3].startswith("pyramid built: every phase done")
    assert lines[5].endswith("agents/ (each agent's record, state and log)"), lines
    assert lines[6] == "  robot 0: exit 0, 3 messages (state 3), 0 dropped"


def test_fleet_ups_live_lines_say_each_phase_of_the_fleet_once():
    """A line per robot and phase: "robot 3: search", "robot 0: search", ... Now one as the
    first agent comes to a phase, again for a later attempt, and one once every agent ended."""
    from fleetform._cli.agent import _fleet_lines

    said: set[tuple[int, str]] = set()

    def at(*phases: str, attempt: int = 0) -> list[str]:
        states = {i: {"phase": ph, "attempt": attempt, "seq": 1} for i, ph in enumerate(phases)}
        return _fleet_lines({i: s for i, s in states.items() if s["phase"]}, 3, said)

    assert at("", "search", "") == ["fleet: search"]
    assert at("search", "search", "search") == []
    assert at("exchange", "search", "search") == ["fleet: exchange"]
    assert at("exchange", "exchange", "exchange") == []
    # a first state heard with agents a phase apart: both, in the order they came
    assert at("plan", "localize", "plan") == ["fleet: localize", "fleet: plan"]
    assert at("waiting", "plan", "waiting") == ["fleet: waiting for a dead robot to rejoin"]
    assert at("search", "search", "search", attempt=1) == ["fleet: search (attempt 1)"]
    assert at("ended", "ended", "correct", attempt=1) == ["fleet: correct (attempt 1)"]
    assert at("ended", "ended", "ended", attempt=1) == ["fleet: every agent ended"]
    assert at("ended", "ended", "ended", attempt=1) == []


def test_fleet_ups_live_lines_end_when_every_agent_but_the_killed_one_ended():
    """A killed agent (not started again) never says it ended: the line used never to come."""
    from fleetform._cli.agent import _fleet_lines

    said: set[tuple[int, str]] = set()
    states = {0: {"phase": "ended", "seq": 2}, 1: {"phase": "walk", "seq": 1}}
    states[2] = {"phase": "walk", "seq": 1}
    assert _fleet_lines(states, 3, said, {1}) == ["fleet: walk"]  # robot 2 has not ended yet
    states[2] = {"phase": "ended", "seq": 2}
    assert _fleet_lines(states, 3, said) == []  # (robot 1 alive, still in walk)
    assert _fleet_lines(states, 3, said, {1}) == ["fleet: every agent ended (robot 1 killed)"]


def test_the_merged_search_counts_every_agents_detections_one_or_more():
    """An agent whose robot saw one NAO says "1 detection (1: 1)": the merge took only the plural,
    so fleet up printed robot 0's "2 detections (0: 2)" as the fleet's search."""
    from fleetform.agent._up import _merged_summary

    got = _merged_summary("2 detections (0: 2)", ["1 detection (1: 1)", "1 detection (2: 1)"])
    assert got == "4 detections (0: 2, 1: 1, 2: 1)"
    assert _merged_summary("1 detection (0: 1)", ["0 detections (1: 0)"]) == (
        "1 detection (0: 1, 1: 0)"
    )


def _searched_record(i: int, count: int, *, again: bool = False) -> dict:
    """Agent i's record of a mission whose robot i saw ``count`` NAOs in the first search (and,
    ``again``, searched again with robot 2, which had seen nobody)."""
    phases = [
        {"name": "search", "summary": f"{count} detections ({i}: {count})"},
        {"name": "exchange", "summary": "3 reports, one message each"},
        {"name": "localize", "summary": "ready: 3 neighbour pairs, common frame of robot 0"},
    ]
    if again:
        phases[2:2] = [
            {"name": "localize", "summary": "not ready (...): robots [1, 2] search again"},
            {"name": "search", "summary": f"1 detection ({i}: 1)"},
            {"name": "exchange", "summary": "1 new report(s), 1 rescan(s), one message each"},
        ]
    for p in phases:
        p.update(sim_seconds=1.0, notes=[])
    return {
        **_ended_record(i, success=False),
        "ran_to_end": False,
        "phases": phases,
        "reports": [
            {"id": 0, "count": 2, "neighbors": [[1.0, 0.5], [0.2, -0.7]]},
            {"id": 1, "count": 2, "neighbors": [[-1.0, -0.5], [-0.7, -1.3]]},
            {"id": 2, "count": 0 if again else 2, "neighbors": [] if again else [[0.1, 0.7]] * 2},
        ],
    }


@pytest.mark.parametrize(
    ("again", "merged"),
    [
        (False, "6 detections (0: 2, 1: 2, 2: 2)"),
        # robot 2 saw nobody in every search: none in the first either
        (True, "4 detections (0: 2, 1: 2, 2: 0)"),
    ],
)
def test_the_merged_search_counts_a_killed_robot_from_its_report(tmp_path, again, merged):
    """fleet up --robots 3 --seed 4 --kill 2@walk --on-death continue: the search said
    "4 detections (0: 2, 1: 2)", robot 2 (killed, no record) left out, though the mission's
    reports had its 2 detections."""
    import numpy as np

    from fleetform.agent._up import merge_records

    for i in (0, 1):
        (tmp_path / f"agent-{i}.json").write_text(json.dumps(_searched_record(i, 2, again=again)))
    poses = np.zeros((3, 3))
    record = merge_records(tmp_path, 3, {0: 1, 1: 1, 2: -9}, poses, poses, 2, 4)
    assert record["phases"][0]["summary"] == merged
    if again:  # the searches again: robot 2's own is not known, nothing made up
        assert record["phases"][3]["summary"] == "2 detections (0: 1, 1: 1)"


def test_the_merged_walk_says_the_robot_fleet_up_killed_was_killed(tmp_path):
    """The agents saw robot 2's agent gone; fleet up, which killed it, says so."""
    import numpy as np

    from fleetform.agent._up import merge_records

    for i in (0, 1):
        rec = _searched_record(i, 2)
        rec["phases"].append(
            {"name": "walk", "sim_seconds": 7.0, "notes": [],
             "summary": "2 robots walked; robot 2 stopped (its agent is gone)"}
        )  # fmt: skip
        (tmp_path / f"agent-{i}.json").write_text(json.dumps(rec))
    poses = np.zeros((3, 3))
    record = merge_records(tmp_path, 3, {0: 1, 1: 1, 2: -9}, poses, poses, 2, 4)
    assert record["phases"][-1]["summary"] == "2 robots walked; robot 2 stopped (killed)"


def test_an_agents_record_gives_its_own_robots_heading_error_and_the_docs_say_so():
    """An agent's record held max_heading_error_deg, named as the fleet's largest, for its own
    robot only (the others have no final pose in it); docs/formats.md did not say so."""
    from pathlib import Path

    from fleetform.mission._mission import final_errors

    plan = {"leader": 0, "pyramid_frame": {"beta_deg": 0.0}, "trajectories": []}
    truth = {"final": [None, [1.0, 0.5, 3.0], None], "common_to_world": [0.0, 0.0, 0.0]}
    got = final_errors(truth, plan, measured=True)
    assert got["heading_errors_deg"][0] is None and got["heading_errors_deg"][2] is None
    assert got["max_heading_error_deg"] == abs(got["heading_errors_deg"][1])
    assert got["leader_error_m"] is None  # (robot 0 leads: not this agent's)
    formats = (Path(__file__).parents[2] / "docs" / "formats.md").read_text()
    section = formats[formats.index("### fleetform agent --record") :]
    section = " ".join(section[: section.index("\n## ")].split())
    assert "`max_heading_error_deg` is its own robot's, not the fleet's largest" in section
    assert "`leader_error_m` is null unless it drives the leader" in section


@pytest.mark.parametrize("bad", [float("inf"), float("nan"), -1.0])
def test_the_library_refuses_waits_that_never_end(bad):
    """--settle inf and --discover inf ended in time.sleep's OverflowError (a traceback); the
    library's own entry points refuse them too, before any robot is reached."""
    from fleetform.agent._run import check_roster
    from fleetform.errors import InputError
    from fleetform.naoqi import NaoqiRobot

    with pytest.raises(InputError, match="--discover"):
        check_roster("lab", 0, None, bad)
    with pytest.raises(InputError, match="settle: must be 0 to 10 seconds"):
        NaoqiRobot("tcp://127.0.0.1:1", settle_s=bad)


@pytest.mark.parametrize(
    ("phase", "what", "when", "due"),
    [
        ("search", "search 1", "search", True),
        # fleet up --kill 1@search: the observer had not heard robot 1 in its search; its next
        # states were past it, and the kill never came (exit 0, faults.kill null, nothing said)
        ("exchange", "reports", "search", True),
        ("plan", "plan", "search", True),
        ("correct", "correct 1", "search", True),
        ("search", "search 0", "localize", False),
        ("localize", "localize", "plan", False),
        ("walk", "walk 0 start", "walk", False),
        ("walk", "walk 0 step 1", "walk", True),
        ("back-off", "back-off", "walk", True),
        ("turn", "turn", "walk", True),
        ("turn", "turn", "correct", False),
        ("ended", "end", "search", False),  # its mission is over: nothing left to kill it in
        (None, None, "search", False),
    ],
)  # fmt: skip
def test_a_kill_is_due_at_its_phase_or_the_first_state_heard_past_it(phase, what, when, due):
    from fleetform.agent._up import _kill_due

    st = {} if phase is None else {"attempt": 0, "phase": phase, "what": what}
    assert _kill_due(st, when) is due


class _FakeAgent:
    """An agent process that runs for ``polls`` polls (a Popen's poll, kill and wait)."""

    def __init__(self, polls: int) -> None:
        self.left, self.returncode = polls, None

    def poll(self):
        if self.returncode is None:
            self.left -= 1
            if self.left <= 0:
                self.returncode = 0
        return self.returncode

    def kill(self):
        self.returncode = -9

    def wait(self, timeout=None):
        return self.returncode


def _watched(states_seen: list[dict], kill: tuple[int, str]):
    """``_watch`` over two fake agents whose states the observer hears one poll at a time."""
    from types import SimpleNamespace

    import numpy as np

    from fleetform.agent._up import FleetRun, _faults_record, _watch

    heard = iter(states_seen)
    last: list[dict] = [{}]

    def states():
        last[0] = next(heard, last[0])
        return last[0]

    started = SimpleNamespace(
        agents={0: _FakeAgent(len(states_seen)), 1: _FakeAgent(len(states_seen))},
        observer=SimpleNamespace(states=states, wait=lambda _s: None),
        server=SimpleNamespace(poll=lambda: None),
        poses=lambda: np.zeros((2, 3)),
    )
    run, events = FleetRun(record={}, exit_codes={}), []
    _watch(
        started, {0: [], 1: []}, Path("."), run, kill=kill, restart_after_s=None,
        deadline=float("inf"), on_state=None, on_event=events.append,
    )  # fmt: skip
    return run, events, _faults_record(run, 0.0, 0.0, "continue", kill)


def test_a_kill_whose_phase_was_not_heard_comes_at_the_next_state():
    run, events, faults = _watched(
        [{1: {"phase": "exchange", "what": "reports"}}] * 3, kill=(1, "search")
    )
    assert run.killed == 1 and [e.kind for e in events] == ["killed"]
    assert events[0].startswith("robot 1: killed (--kill 1@search) ") and "in exchange" in events[0]
    assert faults["kill"]["robot"] == 1 and faults["kill_not_done"] is None


def test_a_kill_the_fleet_ended_before_is_said_and_recorded():
    ended = {0: {"phase": "ended", "what": "end"}, 1: {"phase": "ended", "what": "end"}}
    run, events, faults = _watched([ended] * 3, kill=(1, "search"))
    assert run.killed is None and faults["kill"] is None
    assert [(e.kind, e.robot) for e in events] == [("not killed", 1)]
    assert events[0] == (
        "robot 1: not killed (--kill 1@search): its agent ended its mission before fleet up "
        "heard it at search or later; its agent exited with code 0"
    )
    assert faults["kill_not_done"] == {
        "robot": 1, "when": "search", "why": events[0].split(": ", 2)[2],
    }  # fmt: skip
