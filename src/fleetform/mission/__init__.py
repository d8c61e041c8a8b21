"""The whole mission, end to end: robots that see each other, agree on one map, plan and walk.

``run_mission`` strings the stages together over a message bus (:class:`Bus`; :class:`InProcessBus`
keeps every robot in one process), written once for every world: a :class:`Fleet` carries each
step out, :class:`RobotFleet` with robots on the :class:`fleetform.robot.Robot` protocol (the
simulated NAOs of ``fleetform.sim``, real NAOs), and the 2D disc world of the Monte-Carlo study
(``fleetform.experiments``). See ``fleetform.mission._mission`` for the phases. With one process
per robot, every agent runs the same mission with an :class:`AgentFleet` (its own robot here, the
others over the network: ``fleetform.agent``). ``plot_mission``, ``animate_mission`` and
``draw_detections`` draw a mission record and its camera frames.
"""

from fleetform.mission._agent import (
    DEATH_POLICIES,
    AgentFleet,
    AgentGone,
    Peers,
    check_death_policy,
)
from fleetform.mission._bus import Bus, InProcessBus, Message
from fleetform.mission._figures import animate_mission, draw_detections, plot_mission
from fleetform.mission._fleet import Context, Fleet, Moved, RobotFailed, RobotFleet, SavedFrame
from fleetform.mission._mission import (
    LocalizeSettings,
    MissionFailed,
    MissionParams,
    MissionResult,
    Phase,
    Progress,
    correct_followers,
    interrupted_result,
    layers,
    pyramid_orientation_deg,
    run_mission,
)

__all__ = [
    "DEATH_POLICIES",
    "AgentFleet",
    "AgentGone",
    "Bus",
    "Context",
    "Fleet",
    "InProcessBus",
    "LocalizeSettings",
    "Message",
    "MissionFailed",
    "MissionParams",
    "MissionResult",
    "Moved",
    "Peers",
    "Phase",
    "Progress",
    "RobotFailed",
    "RobotFleet",
    "SavedFrame",
    "animate_mission",
    "draw_detections",
    "plot_mission",
    "correct_followers",
    "interrupted_result",
    "layers",
    "pyramid_orientation_deg",
    "check_death_policy",
    "run_mission",
]
