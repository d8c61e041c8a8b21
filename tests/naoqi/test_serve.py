"""Virtual NAOs stop cleanly: ``fleetform sim serve`` exits 0 on Ctrl-C or SIGTERM after clients
came and went, and closing them leaves nothing for libqi's threads to drop as Python exits."""

from __future__ import annotations

import gc
import signal
import weakref

import pytest

from fleetform.experiments._sim_mission import mission_scene
from fleetform.naoqi import NaoqiRobot
from fleetform.sim import World
from fleetform.sim._serve import serve_world, spawn_server

pytestmark = [pytest.mark.naoqi, pytest.mark.sim]


def _service_objects() -> list[weakref.ref]:
    """The virtual NAOs' service objects alive now (ALMotion, ALVideoDevice, ...)."""
    return [
        weakref.ref(o)
        for o in gc.get_objects()
        if type(o).__module__ == "fleetform.sim._serve" and "<locals>" in type(o).__qualname__
    ]


def test_closing_the_virtual_naos_waits_until_libqi_let_go_of_every_service():
    """libqi drops the services of a closed session on its own threads, taking the GIL; one
    still to drop when Python finalizes aborts the process (exit 134). Once ``close`` returns,
    none is left, also after a client came and went."""
    before = {id(r()) for r in _service_objects()}
    with World.from_scene(mission_scene(2, seed=0)) as world:
        served = serve_world(world, base_port=0)
        mine = [r for r in _service_objects() if id(r()) not in before]
        assert len(mine) == 2 * 7
        robots = [NaoqiRobot(u, settle_s=0.0) for u in served.urls]
        for r in robots:
            r.imu_yaw()
            r.capture()
            r.rotate(10.0)
            r.close()
        served.close()
        assert [r for r in mine if r() is not None] == []
        assert served.released


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sim_serve_stops_on_a_signal_with_exit_code_0_after_clients(sig):
    proc, urls = spawn_server(2, 0, seconds=120)
    try:
        for url in urls:
            with NaoqiRobot(url, settle_s=0.0) as robot:
                robot.capture()
                robot.rotate(10.0)
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
