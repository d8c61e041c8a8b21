"""``fleetform agent``: one robot's agent, its mission over Zenoh, its record."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fleetform.errors import FleetformError, InputError
from fleetform.mission import MissionParams, Phase
from fleetform.profile import FleetProfile

__all__ = ["run_agent"]

log = logging.getLogger(__name__)


def run_agent(
    *,
    me: int,
    size: int | None,
    robot_url: str,
    fleet: str,
    profile: FleetProfile,
    params: MissionParams,
    config: Any,
    discover_s: float | None = None,
    drop: float = 0.0,
    delay_s: float = 0.0,
    seed: int = 0,
    on_death: str = "stop",
    join_timeout_s: float = 60.0,
    record: Path | None = None,
    progress: Callable[[str, Phase], None] | None = None,
) -> dict[str, Any]:
    """Connect robot ``robot_url`` (NAOqi: a real NAO or a virtual one), join fleet ``fleet``
    over Zenoh, wait for the roster (ids 0 .. size - 1; or, with ``discover_s``, the agents seen
    within that window), run the mission, and return its record (``mission.json``'s fields,
    this agent's view, plus ``agent``: id, messages and bytes sent by kind, drops, refusals,
    deaths seen). The record is also written to ``record`` when given.

    Raises FleetformError when the robot cannot be reached or the fleet does not gather.
    """
    from fleetform._io import write_json_atomic
    from fleetform.agent._zenoh import ZenohLink
    from fleetform.mission import AgentFleet, run_mission
    from fleetform.naoqi import NaoqiRobot

    if (size is None) == (discover_s is None):
        raise InputError("give the fleet's size (--robots N) or a discovery window (--discover S)")
    t0 = time.time()
    robot = NaoqiRobot(robot_url, name=f"{me} ({robot_url})")
    try:
        virtual = robot.is_virtual()
        if virtual:
            robot.settle_s = 0.0  # a virtual camera renders on demand: no stale frames
        roster = size if size is not None else 1000
        with ZenohLink(fleet, me, roster, config, drop=drop, delay_s=delay_s, seed=seed) as link:
            if discover_s is not None:
                time.sleep(discover_s)
                seen = sorted(link.alive())
                if seen != list(range(len(seen))):
                    raise FleetformError(
                        f"discovery: the agents seen are {seen}; ids must be 0..N-1"
                    )
                size = len(seen)
                link.size = size
            assert size is not None
            missing = link.wait_for(range(size), join_timeout_s)
            if missing:
                raise FleetformError(
                    f"robot(s) {sorted(missing)} did not join fleet {fleet!r} within "
                    f"{join_timeout_s:g} s"
                )
            agent = AgentFleet(
                me,
                size,
                robot,
                link,
                on_death=on_death,
                radius=profile.radius,
                search_params=params.search,
                control=params.control,
                sensing_range=profile.sensing_range,
                truth=robot.fleet_true_poses if virtual else None,
                clock=(lambda _k: robot.sim_clock()) if virtual else None,
                frames_per_robot=params.frames_per_robot,
            )

            def show(event: str, phase: Phase) -> None:
                if event == "begin":
                    agent.set_phase(phase.name)
                if progress is not None:
                    progress(event, phase)

            result = run_mission(agent, profile=profile, params=params, bus=link, progress=show)
            late = agent.finish(result.failure)
            data = result.to_json(seed=seed)
            data["agent"] = {
                "id": me,
                "url": robot_url,
                "fleet": fleet,
                "started": round(t0, 3),
                "ended": round(time.time(), 3),
                "messages": dict(link.sent_by_kind),
                "bytes": dict(link.bytes_by_kind),
                "dropped": link.dropped,
                "refused": link.refused,
                "deaths": {str(k): round(v, 3) for k, v in agent.deaths.items()},
                "stopped_at": None if agent.stopped_at is None else round(agent.stopped_at, 3),
                "gone": sorted(agent.gone),
                "drop": drop,
                "not_ended": sorted(late),
            }
    finally:
        robot.close()
    if record is not None:
        write_json_atomic(record, data)
    return data
