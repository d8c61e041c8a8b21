"""``fleetform agent`` end to end: virtual NAOs and one agent process per robot, each started
and stopped here by its handle (loopback, ports chosen free at run time)."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from .conftest import endpoint

pytest.importorskip("qi")

pytestmark = [pytest.mark.agent, pytest.mark.slow, pytest.mark.naoqi, pytest.mark.sim]


@dataclass
class Ended:
    """One agent's end: its exit code, what it printed, its record (None without)."""

    code: int
    out: str
    record: dict | None


@contextlib.contextmanager
def _fleet(
    tmp_path: Path, args: list[list[str]], *, scene: Path | None = None, split: bool = False
) -> Iterator[list[subprocess.Popen[bytes]]]:
    """A virtual-NAO server and one agent per entry of ``args`` (its own options), each
    listening on a free loopback port and connecting to the earlier ones; every process is
    stopped on the way out, even on a failure. Agent i prints to agent-i.out (with ``split``,
    its stderr to agent-i.err) and records to agent-i.json unless its options give --record."""
    from fleetform._parallel import child_env
    from fleetform.sim._serve import spawn_server

    n = len(args)
    server, urls = spawn_server(n, 0, scene=scene, seconds=240.0)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        eps: list[str] = []
        env = child_env(PYTHONPATH=os.pathsep.join(sys.path))  # (this checkout's fleetform)
        for i, own in enumerate(args):
            eps.append(endpoint())
            argv = [
                sys.executable, "-m", "fleetform.cli", "agent", "--id", str(i), "--fleet", "t",
                "--robot", urls[i], "--listen", eps[-1],
                *(a for ep in eps[:-1] for a in ("--connect", ep)),
                "--join-timeout", "60", *own,
            ]  # fmt: skip
            if "--record" not in own:
                argv += ["--record", str(tmp_path / f"agent-{i}.json")]
            if "--robots" not in own:
                argv += ["--robots", str(n)]
            with contextlib.ExitStack() as files:
                out = files.enter_context((tmp_path / f"agent-{i}.out").open("wb"))
                err = (
                    files.enter_context((tmp_path / f"agent-{i}.err").open("wb"))
                    if split
                    else subprocess.STDOUT
                )
                procs.append(subprocess.Popen(argv, stdout=out, stderr=err, env=env))
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)
        server.terminate()
        try:
            server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=15)
        if server.stdout is not None:
            server.stdout.close()


def _run(tmp_path: Path, args: list[list[str]], **kw: object) -> list[Ended]:
    """Run the fleet to its end (at most 200 s); each agent's end."""
    with _fleet(tmp_path, args, **kw) as procs:  # type: ignore[arg-type]
        for p in procs:
            p.wait(timeout=200)
    ended = []
    for i, p in enumerate(procs):
        rec = tmp_path / f"agent-{i}.json"
        ended.append(
            Ended(
                code=int(p.returncode),
                out=(tmp_path / f"agent-{i}.out").read_text(),
                record=json.loads(rec.read_text()) if rec.exists() else None,
            )
        )
    return ended


@pytest.mark.parametrize(
    ("option", "what", "fix"),
    [
        # both walked; then robot 0 waited at 'correct' for a robot 1 that had ended (open
        # loop), and robot 1 reported the pyramid built
        (["--open-loop"], "closed/open loop", "give --open-loop to every robot or to none"),
        # at a death one would have stopped every robot, the other gone on
        (["--on-death", "continue"], "--on-death policy", "give every robot the same --on-death"),
    ],
)
def test_agents_started_with_other_mission_settings_refuse_to_walk_naming_them(
    tmp_path, option, what, fix
):
    """Found out as they gather, before any robot is woken (it was at the plan phase, after
    every robot's whole search, with exit code 1)."""
    ended = _run(tmp_path, [[], option])
    for other, e in ((1, ended[0]), (0, ended[1])):
        assert e.code == 2, e.out
        assert e.record is None  # (no mission began)
        said = f"settings differ: robot(s) [{other}] started with another {what} than this robot's"
        assert f"{said}: {fix}" in e.out, e.out
        assert " search " not in e.out, e.out  # no phase ran


def _sent(out: str) -> tuple[int, int]:
    """The messages and bytes an agent's last line says it sent."""
    import re

    found = re.search(r"sent (\d+) messages, (\d+) bytes", out.strip().splitlines()[-1])
    assert found, out
    return int(found.group(1)), int(found.group(2))


def test_an_agents_record_counts_what_it_printed_and_names_its_seed_for_what_it_is(tmp_path):
    """Each agent printed "sent 37 messages, 4992 bytes" while its record's bus said 34 and 4679
    (taken before the end's barrier), and its record said seed 0 whatever world it drove."""
    args = [["--seed", "5", "--state", str(tmp_path / f"state-{i}.json")] for i in range(2)]
    ended = _run(tmp_path, args)
    for i, e in enumerate(ended):
        assert e.code == 0, e.out
        assert e.record is not None
        messages, size = _sent(e.out)
        assert e.record["bus"] == {"messages": messages, "bytes": size}
        assert sum(e.record["agent"]["messages"].values()) == messages
        assert sum(e.record["agent"]["bytes"].values()) == size
        assert e.record["seed"] is None and e.record["agent"]["fault_seed"] == 5
        state = json.loads((tmp_path / f"state-{i}.json").read_text())
        assert -180.0 < state["orientation_deg"] <= 180.0
        assert state["ended"] is True  # its mission ended: a later run with it starts afresh


def test_an_agent_given_record_dash_writes_its_record_alone_on_standard_output(tmp_path):
    """``--record -`` put the agent's lines, then the record, then "robot 0: pyramid built;
    sent 28 messages, ..." all on stdout: no JSON a program could read."""
    with _fleet(tmp_path, [["--record", "-"], []], split=True) as procs:
        for p in procs:
            p.wait(timeout=200)
    out = (tmp_path / "agent-0.out").read_text()
    err = (tmp_path / "agent-0.err").read_text()
    assert procs[0].returncode == 0, err
    record = json.loads(out)  # the record alone
    assert record["success"] is True and record["agent"]["id"] == 0
    assert not (tmp_path / "agent-0.json").exists()
    lines = err.splitlines()
    assert "waiting up to 60 s for robot(s) 1 to join fleet 't'" in lines[0], err
    assert any(x.startswith("robot 0:       walk") for x in lines), err
    assert lines[-1].startswith("robot 0: pyramid built; sent "), err


def test_a_state_file_is_read_only_to_rejoin_a_mission_that_did_not_end(tmp_path, caplog):
    """The same --state files given to a fresh run made every agent take itself for restarted
    ("rejoining at attempt 1") and turn its robot by the old run's estimate."""
    from fleetform.agent._run import _end_state, _read_state

    path = tmp_path / "state.json"
    path.write_text(json.dumps({"fleet": "lab", "id": 1, "attempt": 0, "orientation_deg": 93.7}))
    assert _read_state(path, "lab", 1, "rejoin")["orientation_deg"] == 93.7
    assert _read_state(path, "lab", 2, "rejoin") is None  # another robot's
    assert _read_state(path, "lab", 1, "stop") is None  # nobody waits for it to rejoin
    assert "nobody waits for a robot to rejoin" in caplog.text
    _end_state(path)
    assert _read_state(path, "lab", 1, "rejoin") is None
    assert json.loads(path.read_text())["orientation_deg"] == 93.7  # (kept, marked ended)


def test_an_agent_gone_mid_mission_is_said_on_the_phase_line_with_its_notes(tmp_path):
    """The walk phase a lost agent ended had an empty summary, and the agent's console dropped
    the phase's notes (``fleetform mission`` prints them on the phase line)."""
    import time

    with _fleet(tmp_path, [[], []]) as procs:
        out1 = tmp_path / "agent-1.out"
        deadline = time.monotonic() + 120.0
        while "      plan " not in out1.read_text() and time.monotonic() < deadline:
            assert procs[1].poll() is None, out1.read_text()
            time.sleep(0.05)
        procs[1].kill()
        procs[0].wait(timeout=120)
    out = (tmp_path / "agent-0.out").read_text()
    record = json.loads((tmp_path / "agent-0.json").read_text())
    assert procs[0].returncode == 1, out
    assert record["failure"].startswith("walk: robot 1: its agent is gone"), record["failure"]
    walk = [p for p in record["phases"] if p["name"] == "walk"][-1]
    assert walk["summary"] == "failed: every robot told to stop"
    line = next(x for x in out.splitlines() if x.startswith("robot 0:       walk"))
    assert line.endswith("failed: every robot told to stop  (robot 1: its agent is gone (its "
                         "liveliness ended))"), line  # fmt: skip


@pytest.mark.parametrize("fleet_seen", ["nobody there", "a twin"])
def test_an_agent_that_leaves_before_its_fleet_gathers_sends_its_robot_nothing(fleet_seen):
    """An agent with a wrong fleet name (or a twin of a running one) woke and stood its NAO and
    sent it stopMove on the way out: a walk another agent ran on that NAO was interrupted
    (the virtual NAOs' stop count went 18 -> 19)."""
    from fleetform.agent import ZenohLink, run_agent, zenoh_config
    from fleetform.errors import FleetformError
    from fleetform.experiments._sim_mission import mission_scene
    from fleetform.mission import MissionParams
    from fleetform.naoqi import NaoqiRobot
    from fleetform.profile import load_profile
    from fleetform.sim import World
    from fleetform.sim._serve import serve_world

    stood: list[str] = []
    real_stand = NaoqiRobot.stand

    def stand(self: NaoqiRobot) -> None:
        stood.append(self.url)
        real_stand(self)

    ep = endpoint()
    with (
        World.from_scene(mission_scene(2, seed=1)) as world,
        serve_world(world, base_port=0) as served,
        pytest.MonkeyPatch.context() as mp,
        contextlib.ExitStack() as stack,
    ):
        mp.setattr(NaoqiRobot, "stand", stand)
        if fleet_seen == "a twin":  # robot 1's agent, running: this one is given its id too
            running = ZenohLink("t", 1, 2, zenoh_config(listen=[ep]), wait_s=10.0)
            stack.callback(running.close)
            running.announce_robot("another NAO", "tcp://elsewhere:9559")
            running.announce_size(2)
        with pytest.raises(FleetformError, match="another agent runs as robot 1|did not join"):
            run_agent(
                me=1,
                size=2,
                robot_url=served.urls[1],
                fleet="t",
                profile=load_profile("nao"),
                params=MissionParams(frames_per_robot=0),
                config=zenoh_config(connect=[ep]),
                join_timeout_s=0.5,
            )
        assert stood == [] and served.counts["stopMove"] == 0
