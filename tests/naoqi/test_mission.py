"""The mission through virtual NAOs over NAOqi, and a server that dies in the middle of it."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fleetform.experiments._sim_mission import mission_scene, simulate_nao_mission
from fleetform.mission import run_mission
from fleetform.naoqi import NaoqiRobot
from fleetform.sim import World
from fleetform.sim._serve import serve_world

pytestmark = [pytest.mark.naoqi, pytest.mark.sim]


def test_three_naos_over_naoqi_build_the_pyramid_like_in_process():
    scene = mission_scene(3, seed=0)
    reference, _ = simulate_nao_mission(scene=scene, seed=0)
    with World.from_scene(scene) as world, serve_world(world, base_port=0) as served:
        robots = [NaoqiRobot(u, name=str(k), settle_s=0.0) for k, u in enumerate(served.urls)]
        try:
            assert all(r.is_virtual() for r in robots)
            result = run_mission(
                robots,
                truth=lambda: np.array([r.true_pose() for r in robots]),
                clock=lambda k: robots[k].sim_clock(),
            )
        finally:
            for r in robots:
                r.close()
    assert reference.success and result.success, result.failure
    assert [p.name for p in result.phases] == [p.name for p in reference.phases]
    assert result.max_error_m <= 0.1 and not result.contacts
    assert result.plan.leader == reference.plan.leader


def test_a_server_that_dies_in_the_middle_of_the_mission_is_named(tmp_path, spawned, mission_argv):
    """The server exits abruptly (as if killed) on the fleet's 60th moveTo: a turn or a walk."""
    proc, urls = spawned(3, 0, seconds=120, extra=("--die-after-moves", "60"))
    mission = None
    try:
        out = tmp_path / "m"
        mission = subprocess.Popen(
            mission_argv(urls, out),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _stdout, stderr = mission.communicate(timeout=120)
        assert proc.wait(timeout=30) == 3  # it died on the 60th moveTo
        assert mission.returncode == 1, stderr
        record = json.loads((out / "mission.json").read_text())
        assert not record["success"]
        # the lost robot is named, with the call that failed
        assert re.search(r"robot \d+ \(tcp://127\.0\.0\.1:\d+\): AL\w+\.\w+", record["failure"])
    finally:
        if mission is not None and mission.poll() is None:
            mission.kill()
            mission.wait(timeout=10)


def test_sigterm_tells_every_robot_to_stop_and_the_record_says_where_it_ended(tmp_path):
    scene = mission_scene(3, seed=2)
    with World.from_scene(scene) as world, serve_world(world, base_port=0) as served:
        mission = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fleetform.cli",
                "mission",
                "--naoqi",
                ",".join(served.urls),
                "--out",
                str(tmp_path / "m"),
                "--no-gif",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + 60
            while served.counts["moveTo"] < 20 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert served.counts["stopMove"] == 0
            mission.send_signal(signal.SIGTERM)
            assert mission.wait(timeout=30) == 128 + signal.SIGTERM
            assert served.counts["stopMove"] >= 3  # every robot, on the way out
            record = json.loads((tmp_path / "m" / "mission.json").read_text())
            stopped = record["interrupted"]
            assert stopped["signal"] == "SIGTERM"
            assert stopped["phase"] == record["phases"][-1]["name"]  # the one it was in
            assert {"robot": None, "what": "interrupted by SIGTERM"} in record["phases"][-1][
                "notes"
            ]
            assert not record["success"] and not record["ran_to_end"]
            assert record["failure"] == f"{stopped['phase']}: interrupted by SIGTERM"
            assert (tmp_path / "m" / "mission.png").exists()
            assert not (tmp_path / "m" / "frames").exists()  # the slow extras are skipped
        finally:
            if mission.poll() is None:
                mission.kill()
                mission.wait(timeout=10)


def test_a_mission_without_ground_truth_succeeds_on_its_own_word(tmp_path, capsys):
    from fleetform.cli import main

    scene = mission_scene(3, seed=0)
    with World.from_scene(scene) as world, serve_world(world, base_port=0, truth=False) as s:
        with pytest.raises(SystemExit) as exc:
            main(
                [
                    "mission",
                    "--naoqi",
                    ",".join(s.urls),
                    "--out",
                    str(tmp_path / "m"),
                    "--no-gif",
                    "--settle",
                    "0",
                ]
            )
    err = capsys.readouterr().err
    assert exc.value.code in (None, 0), err
    assert "no ground truth" in err
    record = json.loads((tmp_path / "m" / "mission.json").read_text())
    assert record["success"] and record["truth"] is None and record["errors"] == []


def test_nao_check_passes_on_a_virtual_nao_and_fails_on_a_dead_one(tmp_path, capsys):
    from fleetform.cli import main

    with World.from_scene(mission_scene(2, seed=3)) as world, serve_world(world, base_port=0) as s:
        with pytest.raises(SystemExit) as exc:
            main(["nao", "check", s.urls[0], "-o", str(tmp_path / "c.png")])
        text = capsys.readouterr().out
        assert exc.value.code is None or exc.value.code == 0, text
        assert "nao-0" in text and "all checks passed" in text
        assert (tmp_path / "c.png").stat().st_size > 1000
        dead = s.urls[1]
    with pytest.raises(SystemExit) as exc:
        main(["nao", "check", dead, "-o", str(tmp_path / "d.png"), "--timeout", "1"])
    assert exc.value.code == 1
    assert "connect: FAILED" in capsys.readouterr().out
    assert not (tmp_path / "d.png").exists()


def test_a_server_that_stops_answering_ends_the_mission_soon_and_names_the_robot(
    tmp_path, spawned, mission_argv, stderr_until
):
    """The server is frozen (SIGSTOP) after the first search: the first call that gets no
    answer (5 s) ends the mission, naming the robot and the call; every robot is told to stop
    once, and not waited for again, one call after another (that took about 47 s)."""
    proc, urls = spawned(3, 1, seconds=300)
    out = tmp_path / "m"
    argv = [a for a in mission_argv(urls, out) if a != "--json"]  # the phases shown on stderr
    mission = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, bufsize=0)
    try:
        seen = stderr_until(mission, b" search ")
        assert b" search " in seen, seen  # the first search done, over NAOqi
        proc.send_signal(signal.SIGSTOP)
        _o, rest = mission.communicate(timeout=120)
        err = (seen + rest).decode(errors="replace")
        assert mission.returncode == 1
        record = json.loads((out / "mission.json").read_text())
        assert re.search(r"robot \d \(tcp://127\.0\.0\.1:\d+\): \w+\.\w+: no answer within 5 s",
                         record["failure"])  # fmt: skip
        # the failing robot's note names it once (it read "robot 0 (tcp://...): ..." beside
        # the note's own robot 0)
        notes = [n for phase in record["phases"] for n in phase["notes"]]
        assert notes and not any(n["what"].startswith("robot ") for n in notes), notes
        # each robot told to stop once, all at once (RobotFleet.stop's own test shows them
        # concurrent), and not asked again after: no timeout waited out one after another
        for url in urls:
            assert err.count(f"could not stop a robot: robot {urls.index(url)} ({url})") == 1, err
    finally:
        proc.send_signal(signal.SIGCONT)
        if mission.poll() is None:
            mission.kill()
        mission.wait(timeout=10)
        mission.stderr.close()
