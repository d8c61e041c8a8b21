"""The simulated NAO world on PyBullet (DIRECT mode, TinyRenderer; no display, no GPU).

A :class:`World` holds a textured 10 m x 10 m room, any number of NAO V4 robots (:class:`SimRobot`,
implementing :class:`fleetform.robot.Robot`) and optional orange distractors. Ground truth comes
from the world (:meth:`World.true_pose`), never from a robot. Scenes (:class:`Scene`) fix a world
exactly and round-trip through JSON.

Frames: world x east, y north, z up, metres, origin at the room's centre; orientation theta
counter-clockwise from north (theta = 0 faces +y); head yaw positive to the robot's left.
"""

from fleetform.sim._motion import MotionErrorModel
from fleetform.sim._nao import HEIGHT_M, NECK_Z_M, ROBOT_RADIUS_M
from fleetform.sim._plot import plot_scene
from fleetform.sim._room import WALL_HEIGHT_M
from fleetform.sim._scene import (
    DistractorSpec,
    RobotSpec,
    Scene,
    load_scene,
    random_scene,
    save_scene,
)
from fleetform.sim._world import SimRobot, World, WorldConfig

__all__ = [
    "HEIGHT_M",
    "NECK_Z_M",
    "ROBOT_RADIUS_M",
    "WALL_HEIGHT_M",
    "DistractorSpec",
    "MotionErrorModel",
    "RobotSpec",
    "Scene",
    "SimRobot",
    "World",
    "WorldConfig",
    "load_scene",
    "plot_scene",
    "random_scene",
    "save_scene",
]
