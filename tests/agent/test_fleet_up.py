"""One process per robot, end to end: ``fleetform fleet up`` with lost messages and a death."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("qi")

pytestmark = [pytest.mark.agent, pytest.mark.slow, pytest.mark.naoqi, pytest.mark.sim]


#: What docs/formats.md says every entry of a merged mission.json's ``agents`` has.
README_AGENT_FIELDS = (
    "id", "exit_code", "success", "failure", "messages", "bytes", "dropped", "refused", "deaths",
    "stopped_at", "attempt", "earlier_attempts", "restarted", "fault_seed", "interrupted",
)  # fmt: skip


def _up(tmp_path, *args: str) -> tuple[int, dict, str]:
    """``fleet up`` into ``tmp_path / "up"``: its exit code, mission.json and console (stderr)."""
    out = tmp_path / "up"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "fleetform.cli",
            "fleet",
            "up",
            "--out",
            str(out),
            "--no-gif",
            "--timeout",
            "240",
            *args,
        ],  # fmt: skip
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc.returncode, json.loads((out / "mission.json").read_text()), proc.stderr


def test_agents_that_lose_a_fifth_of_their_messages_agree_and_build_the_pyramid(tmp_path):
    from fleetform.experiments._sim_mission import simulate_nao_mission

    code, record, err = _up(tmp_path, "--robots", "3", "--seed", "0", "--drop", "0.2")
    assert code == 0, record["failure"]
    lines = err.splitlines()
    # the header says the loop as `mission`'s does, the files OUT holds agents/
    assert lines[0].endswith("profile nao, synchronized, closed loop, 20% of messages dropped"), (
        lines[0]
    )
    wrote = next(line for line in lines if line.startswith("wrote "))
    assert wrote.endswith(", agents/ (each agent's record, state and log)"), wrote
    # One live line per phase of the fleet, not one per robot and phase; then the merged
    # record's phases as `mission` prints them, summaries and notes (they were only in
    # mission.json and the agents' logs).
    live = [line.strip() for line in lines if line.startswith("  fleet: ")]
    assert live[0] == "fleet: search" and live[-1] == "fleet: every agent ended", err
    assert len(live) == len(set(live)) and "fleet: walk" in live, err
    assert not [line for line in lines if line.strip().startswith("robot 0: search")], err
    from fleetform._cli.agent import _phase_of
    from fleetform._cli.mission import phase_line

    shown = [phase_line(_phase_of(p), markup=False) for p in record["phases"]]
    at = lines.index(shown[0])
    assert lines[at : at + len(shown)] == shown, err
    assert lines[at + len(shown)].startswith("pyramid built: 2 followers"), err
    assert shown[0].startswith("    search ") and " detections (" in shown[0], shown
    assert record["success"] and record["contacts"] == 0
    # the leader and the headings measured from the fleet's own final poses, every robot's
    assert record["leader_error_m"] is not None and record["leader_error_m"] <= 0.1
    assert len(record["heading_errors_deg"]) == 3 and None not in record["heading_errors_deg"]
    assert record["naoqi"] == [a["url"] for a in record["agents"]] and None not in record["naoqi"]
    assert all(a["exit_code"] == 0 for a in record["agents"])
    assert sum(a["dropped"] for a in record["agents"]) > 0
    # Every agent planned what the in-process mission plans from the same start.
    alone, _ = simulate_nao_mission(3, seed=0)
    assert alone.plan is not None
    assert record["plan"]["assignment"] == [int(v) for v in alone.plan.assignment]
    assert record["common_frame_robot"] == int(alone.localization.common_frame_robot)
    assert max(e["error_m"] for e in record["errors"]) <= record["tolerance_m"]
    # the room the virtual NAOs stood in, for the pictures' walls and distractors
    assert record["truth"]["room"] == {"size": 10.0, "distractors": []}
    # Each agent's log held its outcome line alone (fleet up started them --quiet): now what its
    # console shows, the roster it waited for and each phase's line too.
    for i in range(3):
        log = (tmp_path / "up" / "agents" / f"agent-{i}.log").read_text().splitlines()
        assert log[0].startswith(f"robot {i}: connecting to tcp://127.0.0.1:"), log
        phases = [line.split()[2] for line in log[1:-1] if line.startswith(f"robot {i}: ")]
        assert {"search", "exchange", "localize", "plan", "walk"} <= set(phases), log
        assert log[-1].startswith(f"robot {i}: pyramid built; sent "), log


def test_an_agent_killed_mid_walk_stops_the_others_and_is_named(tmp_path):
    code, record, err = _up(tmp_path, "--robots", "3", "--seed", "0", "--kill", "1@walk")
    assert code == 1
    # The console said nothing of the kill: only mission.json did.
    said = [line.strip() for line in err.splitlines() if "killed (--kill" in line]
    assert len(said) == 1 and said[0].startswith("robot 1: killed (--kill 1@walk) "), err
    assert " s after the start, in walk at 'walk" in said[0]
    assert said[0].endswith("attempt 0; the others stop (--on-death stop)")
    # ... and the fleet's end is said, the killed one counted (it never says it ended)
    assert "  fleet: every agent ended (robot 1 killed)" in err.splitlines(), err
    assert "robot 1" in record["failure"] and "gone" in record["failure"]
    kill = record["faults"]["kill"]
    assert kill["robot"] == 1
    for a in record["agents"]:
        if a["id"] == 1:
            assert a["exit_code"] != 0
            continue
        assert a["deaths"]["1"] - kill["at"] < 2.0
        assert a["stopped_at"] is not None and a["stopped_at"] - kill["at"] < 2.0
        # Nobody walked on: where each stood 2 s after the death is where it stands at the end.
        assert kill["others_moved_after_2s_m"][str(a["id"])] < 1e-3
    # The killed agent's entry had only id, exit code, success and failure (a KeyError for
    # scripts), and "0 messages" although it had sent its report and plan digest.
    dead = record["agents"][1]
    assert not dead["record"] and set(README_AGENT_FIELDS) <= set(dead)
    assert len({frozenset(a) for a in record["agents"]}) == 1  # the same fields in every entry
    assert dead["fault_seed"] is None and dead["interrupted"] is None
    assert not record["agents"][0]["interrupted"] and record["agents"][0]["fault_seed"] == 0
    assert dead["messages"]["reports"] == 1 and dead["messages"]["plan-digest"] == 1
    assert dead["bytes"]["reports"] > 0
    # The lowest id's own "agent" view is not copied as if it were the fleet's.
    assert "agent" not in record
    # The bus is what every agent sent, as the per-agent lines add up to.
    assert record["bus"]["messages"] == sum(sum(a["messages"].values()) for a in record["agents"])
    assert record["bus"]["bytes"] == sum(sum(a["bytes"].values()) for a in record["agents"])
    # Its final pose was drawn from the float32s NAOqi carries: -0.7929999828338623
    x, y, theta = record["truth"]["final"][1]
    assert (x, y, theta) == (round(x, 5), round(y, 5), round(theta, 3))


def test_a_killed_agent_started_again_rejoins_and_the_fleet_begins_again(tmp_path):
    code, record, err = _up(
        tmp_path, "--robots", "3", "--seed", "0", "--kill", "1@walk", "--restart", "3",
        "--on-death", "rejoin",
    )  # fmt: skip
    assert code == 0, record["failure"]
    assert record["success"]
    by_id = {a["id"]: a for a in record["agents"]}
    assert by_id[1]["restarted"] and by_id[1]["attempt"] == 1
    for i in (0, 2):
        assert by_id[i]["attempt"] == 1
        assert "robot 1" in by_id[i]["earlier_attempts"][0]["failure"]
    # The console said "pyramid built" and "robot 0: waiting", nothing of the kill, the
    # restart or the attempt: one line each, in that order.
    lines = [line.strip() for line in err.splitlines()]
    said = [
        next(k for k, line in enumerate(lines) if line.startswith(start))
        for start in (
            "robot 1: killed (--kill 1@walk) ",
            "robot 1: started again (--restart 3), ",
            "robot 1: rejoined ",
        )
    ]
    assert said == sorted(said), err
    assert sum(line.startswith("robot 1: rejoined ") for line in lines) == 1, err
    assert any(line.startswith("fleet: ") and line.endswith(" (attempt 1)") for line in lines)
    killed, _, rejoined = (lines[k] for k in said)
    assert killed.endswith(
        "attempt 0; the others stop and wait for it (--on-death rejoin); started again in 3 s "
        "(--restart)"
    )
    assert rejoined.endswith("s after its death; the fleet begins again at attempt 1")
    # The others stood still from 2 s after the death until robot 1 was back: it read 0.29 m,
    # measured to the end of the run, after the fleet had walked again.
    moved = record["faults"]["kill"]["others_moved_after_2s_m"]
    assert set(moved) == {"0", "2"} and max(moved.values()) < 1e-3, moved


def test_a_fleet_that_does_not_end_in_time_is_stopped_and_its_folder_written(
    tmp_path, stopped_at_end
):
    """At --timeout fleet up exited 2 (bad input) and wrote nothing: the agents' logs, the only
    clue to why the fleet hung, went with the temporary folder."""
    out = tmp_path / "up"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleetform.cli",
            "fleet",
            "up",
            "--robots",
            "3",
            "--seed",
            "0",
            "--out",
            str(out),
            "--no-gif",
            "--timeout",
            "6",
            "--delay",
            "0.5",
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    stopped_at_end(proc)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err  # the mission failed
    record = json.loads((out / "mission.json").read_text())
    assert not record["success"]
    assert record["failure"].startswith("the fleet did not end within 6 s (--timeout)")
    # the agents had fleet up's SIGTERM: the fleet itself was not interrupted
    assert record["interrupted"] is None
    assert not [line for line in err.splitlines() if line.startswith("interrupted by")]
    assert "did not end within 6 s" in err
    assert "messages delayed by up to 0.5 s" in err.splitlines()[0]  # the header names the fault
    assert (out / "mission.png").exists()
    for i in range(3):
        assert (out / "agents" / f"agent-{i}.log").exists()
        assert f"robot {i}" in record["failure"]  # where each agent was
    # Everything fleet up started has stopped: no agent of its fleet is left running.
    fleet = f"up{proc.pid}x0"
    left = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if fleet.encode() in cmdline.read_bytes():
                left.append(cmdline.parent.name)
        except OSError:
            continue
    assert not left


def _fleet_at_work(
    out,
    stopped_at_end,
    stderr_until,
    phase: bytes | tuple[bytes, ...] = (b": exchange", b": localize", b": plan", b": walk"),
) -> subprocess.Popen[bytes]:
    """``fleet up`` of 3 robots into ``out``, in its own process group (as a terminal runs it),
    once its agents are at work (an agent at ``phase``, or any of a tuple of phases: by default
    the exchange, the localization, the plan or the walk; fleet up's display polls the agents'
    latest states, and on a loaded machine it may hear none of the short phases between the
    search and the walk, which last a fraction of a second together)."""
    argv = [sys.executable, "-m", "fleetform.cli", "fleet", "up", "--robots", "3", "--seed", "1"]
    proc = subprocess.Popen(
        [*argv, "--out", str(out), "--no-gif", "--timeout", "180"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    stopped_at_end(proc)
    seen = stderr_until(proc, phase)
    assert any(m in seen for m in (phase if isinstance(phase, tuple) else (phase,))), seen
    return proc


def test_a_sigterm_to_fleet_up_alone_stops_its_agents_at_once(
    tmp_path, stopped_at_end, stderr_until
):
    """A supervisor's SIGTERM reaches fleet up only. Waiting for the agents to end by
    themselves (as after a terminal's Ctrl-C) let them finish the mission, and the record said
    success."""
    out = tmp_path / "up"
    proc = _fleet_at_work(out, stopped_at_end, stderr_until)
    os.kill(proc.pid, signal.SIGTERM)  # fleet up alone, not its process group
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    record = json.loads((out / "mission.json").read_text())
    assert not record["success"] and record["interrupted"]["signal"] == "SIGTERM"
    assert record["failure"].startswith("interrupted by SIGTERM, its agents were stopped")
    assert "correct" not in [p["name"] for p in record["phases"]]  # stopped, not finished


def test_ctrl_c_stops_the_fleet_and_still_writes_its_folder(tmp_path, stopped_at_end, stderr_until):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it: fleet up, its agents
    and the virtual NAOs) wrote nothing: the agents' records and logs went with the temporary
    folder. Now OUT holds mission.json, failed, saying which signal ended it and where each
    agent was, the agents' own records of how far they went, their logs and mission.png; the
    exit code is still Ctrl-C's."""
    out = tmp_path / "up"
    proc = _fleet_at_work(out, stopped_at_end, stderr_until)
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    record = json.loads((out / "mission.json").read_text())
    assert not record["success"] and record["interrupted"]["signal"] == "SIGINT"
    assert record["failure"].startswith("interrupted by SIGINT, its agents were stopped; robot 0")
    assert (out / "mission.png").exists() and (out / "scene.json").exists()
    for i in range(3):
        assert (out / "agents" / f"agent-{i}.log").exists()
        own = json.loads((out / "agents" / f"agent-{i}.json").read_text())
        assert own["interrupted"]["signal"] == "SIGINT" and not own["success"]
    # The agents had the signal too and ended by themselves: their exit codes said -15 (fleet
    # up's SIGTERM 0.5 s later), and the fleet's interruption named no phase.
    assert [a["exit_code"] for a in record["agents"]] == [130, 130, 130]
    assert record["interrupted"]["phase"] in {"exchange", "localize", "plan", "walk", "search"}


def _children(pid: int) -> dict[int, bytes]:
    """The processes whose parent is ``pid``: their command lines, by pid."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                found[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
    return found


def test_a_sigint_to_fleet_up_alone_is_passed_on_to_its_agents_at_once(
    tmp_path, stopped_at_end, stderr_until
):
    """``kill -INT`` to fleet up alone (a supervisor's, subprocess's send_signal) let the agents
    walk on for the 3 s they are given and finish: "pyramid built", success, and
    ``interrupted.phase`` "correct" for a signal that came during the walk."""
    out = tmp_path / "up"
    proc = _fleet_at_work(out, stopped_at_end, stderr_until, b": walk")
    os.kill(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    record = json.loads((out / "mission.json").read_text())
    assert not record["success"] and b"pyramid built" not in err
    assert record["interrupted"] == {"signal": "SIGINT", "phase": "walk"}
    assert "correct" not in [p["name"] for p in record["phases"]]
    # each agent had the signal and stopped itself (one may still have been at the plan's end)
    assert [a["exit_code"] for a in record["agents"]] == [130, 130, 130]
    for i in range(3):
        own = json.loads((out / "agents" / f"agent-{i}.json").read_text())
        assert own["interrupted"]["signal"] == "SIGINT"
        assert own["interrupted"]["phase"] in {"plan", "walk"}


def test_a_virtual_nao_server_killed_mid_walk_fails_the_mission_and_keeps_the_folder(
    tmp_path, stopped_at_end, stderr_until
):
    """The server's death (SIGKILL during the walk) ended fleet up with exit code 2, "stopped
    answering as the fleet ended", and no OUT: the agents' records and logs were deleted."""
    out = tmp_path / "up"
    proc = _fleet_at_work(out, stopped_at_end, stderr_until, b": walk")
    servers = [pid for pid, cmd in _children(proc.pid).items() if b"\0serve\0" in cmd]
    assert len(servers) == 1
    os.kill(servers[0], signal.SIGKILL)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err  # a failed mission, as for a lost NAO
    assert b"as the fleet ended" not in err
    record = json.loads((out / "mission.json").read_text())
    assert not record["success"]
    assert record["server_died"] == {"phase": "walk", "exit_code": -signal.SIGKILL}
    assert record["failure"].startswith(
        "the virtual NAOs' server died during walk (killed by SIGKILL); walk: robot"
    )
    assert (out / "mission.png").exists()
    for i in range(3):
        assert (out / "agents" / f"agent-{i}.log").exists()
        assert not json.loads((out / "agents" / f"agent-{i}.json").read_text())["success"]


def test_the_true_poses_are_given_up_on_when_the_server_hangs_without_dying():
    """fleet up read the true poses every second with a qi call without a timeout: a server
    stopped (SIGSTOP), not dead, held its loop there (no deadline, no display, no Ctrl-C)."""
    import threading

    from fleetform.agent._up import _stop, _truth_reader
    from fleetform.sim._serve import spawn_server

    server, urls = spawn_server(2, 0, seconds=120.0)
    poses = None
    asking = None
    outcome: list[object] = []

    def ask() -> None:
        assert poses is not None
        try:
            outcome.append(poses())
        except RuntimeError as exc:
            outcome.append(exc)

    try:
        poses = _truth_reader(urls[0], timeout_s=0.5)
        assert poses().shape == (2, 3)
        os.kill(server.pid, signal.SIGSTOP)
        asking = threading.Thread(target=ask, daemon=True)
        asking.start()
        asking.join(timeout=20.0)
        assert outcome, "still waiting for the stopped server"
        assert isinstance(outcome[0], RuntimeError)
        assert "no answer within 0.5 s" in str(outcome[0])
    finally:
        if server.poll() is None:
            os.kill(server.pid, signal.SIGCONT)
        if asking is not None:
            asking.join(timeout=10.0)
        if poses is not None:
            poses.session.close()
        _stop([server])
        if server.stdout is not None:
            server.stdout.close()


def test_the_phase_a_fleet_is_in_is_its_furthest_agents():
    """An agent starts a phase before its next barrier: robot 2 at the walk and robot 0 still at
    the plan had passed as many barriers, and the lower id's plan was taken for the fleet's (a
    server killed during the walk was said to have died during the plan)."""
    from fleetform.agent._up import _working_phase

    states = {
        0: {"attempt": 0, "seq": 5, "phase": "plan"},
        2: {"attempt": 0, "seq": 5, "phase": "walk"},
    }
    assert _working_phase(states, 3) == "walk"
    states[0] = {"attempt": 0, "seq": 6, "phase": "walk"}
    states[2] = {"attempt": 0, "seq": 6, "phase": "turn"}
    assert _working_phase(states, 3) == "turn"
    assert _working_phase({0: {"phase": "ended"}}, 1) is None


@pytest.mark.parametrize(
    ("on_death", "restart", "then"),
    [
        ("continue", None, "the others go on without it where its path keeps clear of theirs, "
         "else stop (--on-death continue)"),
        ("rejoin", None, "the others stop and wait for it (--on-death rejoin); nothing starts it "
         "again (no --restart)"),
    ],
)  # fmt: skip
def test_a_kill_is_said_with_what_the_others_do(on_death, restart, then):
    """Under --on-death continue (and rejoin) the console said only the phases: nothing that a
    robot had been killed, when, or what the others would do."""
    from fleetform.agent._up import _kill_line

    st = {"attempt": 1, "phase": "walk", "what": "walk 0 step 2"}
    assert _kill_line(2, "walk", st, 12.34, on_death, restart) == (
        f"robot 2: killed (--kill 2@walk) 12.3 s after the start, in walk at 'walk 0 step 2', "
        f"attempt 1; {then}"
    )


def test_a_restarted_agent_is_back_when_the_fleet_is_at_its_next_attempt():
    """The others' movement after a kill was measured to the end of the run, after the fleet
    had walked again. It ends at the rejoin: the killed agent's token seen again, or, as the
    observer's own connection to it may come seconds after the others', any agent's state at a
    later attempt than the one it was killed in."""
    from types import SimpleNamespace

    from fleetform.agent._up import _begun_again, _next_attempt, _rejoined

    gone = SimpleNamespace(ever_died={1}, alive=lambda: {0, 2})
    waiting = {0: {"attempt": 0, "waiting": True}, 1: {"attempt": 0}, 2: {"attempt": 0}}
    assert not _rejoined(gone, waiting, 1, 0)
    assert _next_attempt(waiting) == 1
    assert _rejoined(SimpleNamespace(ever_died={1}, alive=lambda: {0, 1, 2}), waiting, 1, 0)
    begun = {**waiting, 2: {"attempt": 1, "phase": "search"}}
    assert _rejoined(gone, begun, 1, 0) and _next_attempt(begun) == 1
    # the console says "rejoined" only once the fleet is at its next attempt: a token back on
    # the bus may belong to an agent that then fails (its robot out of reach)
    assert not _begun_again(waiting, 0) and _begun_again(begun, 0)


def test_the_python_block_of_the_agents_page_runs_as_shown(capsys):
    """docs/agents.md's fleet_up example, copied: three agents build the pyramid and print what
    its comments say (the API had no example; the CLI's tests run it through the command)."""
    import re

    text = (Path(__file__).parents[2] / "docs" / "agents.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], "docs/agents.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    said = [
        line.split("# ")[1].split(" (")[0] for line in blocks[0].splitlines() if "print(" in line
    ]
    assert printed == said


def test_the_run_agent_sketch_of_the_agents_page_fits_run_agents_signature(monkeypatch):
    """The page's run_agent sketch (real NAOs: not run) calls run_agent with arguments it takes
    and builds its Zenoh configuration and parameters as they are built."""
    import inspect
    import re

    import fleetform.agent

    text = (Path(__file__).parents[2] / "docs" / "agents.md").read_text()
    sketch = re.search(r"A sketch for robot 0.*?\n```\n(.*?)```", text, flags=re.S)
    assert sketch is not None
    real = inspect.signature(fleetform.agent.run_agent)
    calls = []
    monkeypatch.setattr(fleetform.agent, "run_agent", lambda **kw: calls.append(real.bind(**kw)))
    exec(compile(sketch.group(1), "docs/agents.md", "exec"), {})
    assert len(calls) == 1
