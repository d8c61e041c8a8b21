"""Real NAOs through NAOqi: :class:`NaoqiRobot` implements :class:`fleetform.robot.Robot` with the
NAOqi 2.x API (ALVideoDevice, ALMotion, ALRobotPosture, ALMemory) over libqi's Python 3 bindings
(``qi``, imported only here). Tested against virtual NAOs (``fleetform sim serve``), which serve
simulated NAOs on the same protocol.
"""

from fleetform.naoqi._robot import DEFAULT_PORT, NaoqiError, NaoqiRobot, normalize_url, stop_all

__all__ = ["DEFAULT_PORT", "NaoqiError", "NaoqiRobot", "normalize_url", "stop_all"]
