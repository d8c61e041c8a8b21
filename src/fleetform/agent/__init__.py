"""One process per robot: each robot's agent runs the mission and talks to the others over Zenoh.

``fleetform agent`` (:func:`run_agent`) drives one robot (a real NAO or a virtual one over NAOqi)
and exchanges the mission's messages through a :class:`ZenohLink`; ``fleetform fleet up``
(:func:`fleet_up`) starts a virtual-NAO server and one agent process per robot on loopback and
collects their records into one ``mission.json``. Network code lives here, at the edge:
``fleetform.mission`` only sees the Bus and Peers protocols.
"""

from fleetform.agent._run import run_agent
from fleetform.agent._up import FleetEvent, FleetRun, check_faults, fleet_up, interrupted_run
from fleetform.agent._zenoh import MAX_DELAY_S, ZenohLink, zenoh_config

__all__ = [
    "MAX_DELAY_S",
    "FleetEvent",
    "FleetRun",
    "ZenohLink",
    "check_faults",
    "fleet_up",
    "interrupted_run",
    "run_agent",
    "zenoh_config",
]
