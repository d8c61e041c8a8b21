"""Virtual NAOs on loopback, on free ports, stopped after each test module."""

from __future__ import annotations

import platform

import pytest

#: PyPI's qi has wheels for Linux x86_64 only: skip there and only there.
HAVE_QI_WHEEL = platform.system() == "Linux" and platform.machine() == "x86_64"

if not HAVE_QI_WHEEL:  # pragma: no cover - not this machine
    collect_ignore_glob = ["test_*.py"]


@pytest.fixture(scope="module")
def virtual():
    """A 3-NAO world (seed 1) served as three NAOqi endpoints: (world, served)."""
    from fleetform.experiments._sim_mission import mission_scene
    from fleetform.sim import World
    from fleetform.sim._serve import serve_world

    scene = mission_scene(3, seed=1)
    with World.from_scene(scene) as world, serve_world(world, base_port=0) as served:
        yield world, served


@pytest.fixture
def spawned():
    """``spawned(robots, seed, **kw)``: ``spawn_server``'s (process, URLs); every server it
    started is killed (if still running) and reaped when the test ends, even when it fails."""
    from fleetform.sim._serve import spawn_server

    procs = []

    def start(robots, seed, **kw):
        proc, urls = spawn_server(robots, seed, **kw)
        procs.append(proc)
        return proc, urls

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        if proc.stdout:
            proc.stdout.close()


@pytest.fixture
def mission_argv():
    """``mission_argv(urls, out, *options)``: the command line of ``fleetform mission`` over
    NAOqi on these robots, writing ``out``, as JSON, without the GIF."""
    import sys

    def argv(urls, out, *options):
        return [sys.executable, "-m", "fleetform.cli", "mission", "--naoqi", ",".join(urls)] + [
            "--out",
            str(out),
            "--no-gif",
            "--json",
            *options,
        ]

    return argv
