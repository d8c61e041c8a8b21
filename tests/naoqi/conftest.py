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
