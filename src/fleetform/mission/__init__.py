"""The whole mission, end to end: robots that see each other, agree on one map, plan and walk.

``run_mission`` strings the stages together over the :class:`fleetform.robot.Robot` protocol and a
message bus (:class:`Bus`; :class:`InProcessBus` keeps every robot in one process), written once for
every world: the simulated NAOs of ``fleetform.sim`` today, real NAOs through NAOqi later. See
``fleetform.mission._mission`` for the phases.
"""

from fleetform.mission._bus import Bus, InProcessBus, Message
from fleetform.mission._mission import (
    MissionFailed,
    MissionParams,
    MissionResult,
    Phase,
    Progress,
    SavedFrame,
    run_mission,
)

__all__ = [
    "Bus",
    "InProcessBus",
    "Message",
    "MissionFailed",
    "MissionParams",
    "MissionResult",
    "Phase",
    "Progress",
    "SavedFrame",
    "run_mission",
]
