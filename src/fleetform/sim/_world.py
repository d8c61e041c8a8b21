"""The simulated world: a PyBullet client (DIRECT mode) holding a room, NAOs and orange distractors.

Frames: world x east, y north, z up, metres, origin at the room's centre. A robot's pose is
(x, y, theta) with theta counter-clockwise from north (theta = 0 faces +y), as in
:mod:`fleetform.types`. Every PyBullet call passes this world's client id, so worlds run side by
side; PyBullet is imported only in this subpackage.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from fleetform._fields import check_fields, is_real
from fleetform._io import write_bytes_atomic
from fleetform._rng import generator
from fleetform.errors import FleetformError, InputError
from fleetform.robot import CameraSpec, WalkResult, camera_spec, check_head_yaw
from fleetform.sim import _nao
from fleetform.sim._motion import MotionErrorModel, arc_path, first_contact
from fleetform.sim._room import RoomRenderer, room_textures
from fleetform.sim._scene import distractor_placement_problem, robot_placement_problem

if TYPE_CHECKING:
    from fleetform.sim._scene import Scene

__all__ = ["SimRobot", "World", "WorldConfig"]

log = logging.getLogger(__name__)

_NEAR_M = 0.01
_FAR_M = 40.0
# TinyRenderer leaves 0.99999994 where it drew nothing; a point 40 m away has depth 0.99975
_EMPTY_DEPTH = 0.99999
# a NAO in StandZero fits in this sphere (0.574 m tall, hands 0.226 m ahead of the neck)
_BODY_SPHERE_Z_M = 0.29
_BODY_SPHERE_R_M = 0.40


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """Parameters of a simulated world.

    Attributes
    ----------
    room_size : float
        Side of the square room, metres (walls at +-room_size/2 in x and y).
    light : float
        Light intensity, 1.0 the default lab light; 0.5 is dim, 1.3 bright.
    noise : float
        Standard deviation of the camera's additive Gaussian pixel noise, grey levels (0-255).
    blur : float
        Standard deviation of the camera's Gaussian blur, pixels (0 for none).
    resolution : str
        "320x240" (NAO's kQVGA, the default) or "640x480" (kVGA).
    walk_errors : bool
        Walking, turning and the inertial unit err like a real NAO's (False: they are exact).
    light_azimuth_deg, light_elevation_deg : float
        Where the light comes from: azimuth counter-clockwise from north, elevation above the floor.
    light_tint : (r, g, b)
        Colour of the light's diffuse part, each in (0, 2]; (1, 1, 1) is white.
    texture_seed : int
        Seed of the room's procedural textures (the same seed, the same room).
    motion : MotionErrorModel
        The walking and turning error model used when ``walk_errors``.
    imu_drift_deg_per_s : float
        Scale of each robot's gyro bias (drawn once per robot, N(0, this)) when ``walk_errors``.
    imu_scale_sd : float
        Scale of each robot's gyro scale-factor error (drawn once per robot) when ``walk_errors``.
    """

    room_size: float = 10.0
    light: float = 1.0
    noise: float = 0.0
    blur: float = 0.0
    resolution: str = "320x240"
    walk_errors: bool = True
    light_azimuth_deg: float = 30.0
    light_elevation_deg: float = 55.0
    light_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    texture_seed: int = 0
    motion: MotionErrorModel = field(default_factory=MotionErrorModel)
    imu_drift_deg_per_s: float = 0.02
    imu_scale_sd: float = 0.005

    def check(self) -> None:
        """Raise InputError naming the first unusable value."""
        camera_spec(self.resolution)
        check_fields(
            "world config",
            self,
            flags=("walk_errors",),
            counts=("texture_seed",),
            kinds={"motion": MotionErrorModel},
        )
        for name in (
            "room_size", "light", "noise", "blur", "light_azimuth_deg", "light_elevation_deg",
            "imu_drift_deg_per_s", "imu_scale_sd",
        ):  # fmt: skip
            if not is_real(getattr(self, name)):
                raise InputError(
                    f"world config: {name} must be a number, got {getattr(self, name)!r}"
                )
        checks = [
            ("room_size", self.room_size, 2.0 <= self.room_size <= 50.0, "in [2, 50] metres"),
            ("light", self.light, 0.05 <= self.light <= 3.0, "in [0.05, 3]"),
            ("noise", self.noise, 0.0 <= self.noise <= 100.0, "in [0, 100] grey levels"),
            ("blur", self.blur, 0.0 <= self.blur <= 20.0, "in [0, 20] pixels"),
            (
                "light_elevation_deg",
                self.light_elevation_deg,
                -90.0 <= self.light_elevation_deg <= 90.0,
                "in [-90, 90]",
            ),
            (
                "imu_drift_deg_per_s",
                self.imu_drift_deg_per_s,
                self.imu_drift_deg_per_s >= 0,
                ">= 0",
            ),
        ]
        for name, value, ok, want in checks:
            if not (math.isfinite(float(value)) and ok):
                raise InputError(f"world config: {name}={value!r} is not {want}")
        if len(self.light_tint) != 3 or not all(0.0 < c <= 2.0 for c in self.light_tint):
            raise InputError(
                f"world config: light_tint={self.light_tint!r} needs 3 values in (0, 2]"
            )


@functools.lru_cache(maxsize=8)
def _room_renderer(
    room_size: float,
    texture_seed: int,
    ambient: float,
    diffuse: float,
    light_dir: tuple[float, ...],
    tint: tuple[float, ...],
) -> RoomRenderer:
    """The lit room, shared by worlds with the same room and light (it is read-only)."""
    return RoomRenderer(
        room_textures(room_size, texture_seed),
        ambient=ambient,
        diffuse=diffuse,
        light_dir=np.array(light_dir),
        tint=(tint[0], tint[1], tint[2]),
    )


@dataclass(frozen=True, slots=True)
class _Assets:
    """Mesh files of the NAO parts, one per colour in drawing order: (colour, path) pairs."""

    body: tuple[tuple[str, str], ...]
    head: tuple[tuple[str, str], ...]
    cube: str


@functools.cache
def _assets() -> _Assets:
    """Write the NAO meshes once per process and version of the geometry.

    The folder's name carries a hash of the files (PyBullet caches meshes by file name).
    """
    files: dict[str, bytes] = {}
    parts: dict[str, list[tuple[str, str]]] = {"body": [], "head": []}
    for part, boxes in (("body", _nao.body_boxes()), ("head", _nao.head_boxes())):
        for color in _nao.COLOR_ORDER:
            mine = [b for b in boxes if b.color == color]
            if mine:
                name = f"{part}_{color}.obj"
                files[name] = _nao.boxes_to_obj(mine, occluders=boxes).encode()
                parts[part].append((color, name))
    cube = [_nao.Box((0.0, 0.0, 0.5), (0.5, 0.5, 0.5), "orange")]
    files["cube.obj"] = _nao.boxes_to_obj(cube).encode()
    digest = hashlib.sha1(b"".join(k.encode() + files[k] for k in sorted(files))).hexdigest()
    folder = Path(tempfile.gettempdir()) / f"fleetform-sim-{digest[:12]}"
    folder.mkdir(exist_ok=True)
    for name, data in files.items():
        path = folder / name
        if not path.exists() or path.stat().st_size != len(data):
            write_bytes_atomic(path, data)
    return _Assets(
        body=tuple((c, str(folder / n)) for c, n in parts["body"]),
        head=tuple((c, str(folder / n)) for c, n in parts["head"]),
        cube=str(folder / "cube.obj"),
    )


def _yaw_quaternion(theta: float) -> list[float]:
    """PyBullet's (x, y, z, w) quaternion of a turn by ``theta`` radians about +z."""
    return [0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0)]


def _rgba(color: str, alpha: float = 1.0) -> list[float]:
    r, g, b = _nao.PALETTE_RGB[color]
    return [r / 255.0, g / 255.0, b / 255.0, alpha]


class SimRobot:
    """One simulated NAO V4 in a :class:`World`; implements :class:`fleetform.robot.Robot`.

    It knows what a real NAO knows: its head yaw, its inertial yaw reading, its camera's pictures,
    and whether a walk was blocked; its true pose is only available from the world.
    """

    def __init__(self, world: World, index: int, rng: np.random.Generator) -> None:
        self._world = world
        self._index = index
        self._rng = rng
        self._closed = False
        cfg = world.config
        m = cfg.motion
        # per-robot systematic errors: its own walking curve and its gyro's bias and scale
        self._curve = float(m.drift_rad * rng.uniform(0.6, 1.4) * rng.choice([-1.0, 1.0]))
        self._gyro_bias = math.radians(rng.normal(0.0, cfg.imu_drift_deg_per_s))
        self._gyro_scale = float(rng.normal(0.0, cfg.imu_scale_sd))
        self._clock_s = 0.0
        self._turned = 0.0  # true rotation since start-up, unwrapped, radians

    # -- Robot protocol -------------------------------------------------------------------------
    @property
    def camera(self) -> CameraSpec:
        """The forehead camera's intrinsics."""
        return self._world.camera

    @property
    def index(self) -> int:
        """This robot's index in its world (``World.robots[index]``)."""
        return self._index

    @property
    def head_yaw(self) -> float:
        """Current HeadYaw, degrees, positive to the left."""
        self._check_open()
        return math.degrees(self._world._head[self._index])

    @property
    def clock_s(self) -> float:
        """Seconds this robot has spent moving and looking, on the simulated clock.

        Turning and walking take their time at the motion model's rates, a head turn at
        ``head_rate_rad_s``, a picture ``frame_s``; the inertial unit's drift runs on this clock.
        """
        return self._clock_s

    def capture(self) -> NDArray[np.uint8]:
        """One picture from the forehead camera: (H, W, 3) uint8 BGR, with noise and blur."""
        self._check_open()
        self._advance_clock(self._world.config.motion.frame_s)
        return self._world._capture(self._index, self._rng)

    def set_head_yaw(self, deg: float, *, strict: bool = False) -> None:
        """Turn the head to ``deg`` degrees (left positive), clamped to [-119.5, 119.5].

        Raises
        ------
        fleetform.errors.InputError
            ``deg`` is not finite, or outside the range with ``strict=True``.
        """
        self._check_open()
        yaw = _check_head_yaw(deg, strict=strict)
        turn = abs(math.radians(yaw) - self._world._head[self._index])
        self._advance_clock(turn / self._world.config.motion.head_rate_rad_s)
        self._world._set_head(self._index, math.radians(yaw))

    def rotate(self, deg: float) -> None:
        """Turn in place by ``deg`` degrees (positive counter-clockwise), with turning errors."""
        self._check_open()
        if not math.isfinite(deg):
            raise InputError(f"rotate: angle {deg!r} is not a finite number of degrees")
        cfg = self._world.config
        angle = math.radians(deg)
        actual = cfg.motion.turn_error(angle, self._rng) if cfg.walk_errors else angle
        self._advance_clock(abs(angle) / cfg.motion.turn_rate_rad_s)
        self._turned += actual
        self._world._turn(self._index, actual)

    def walk(self, m: float) -> WalkResult:
        """Walk ``m`` metres straight ahead (negative backwards); stops at contact and says so."""
        self._check_open()
        if not math.isfinite(m):
            raise InputError(f"walk: distance {m!r} is not a finite number of metres")
        if m == 0.0:
            return WalkResult(commanded_m=0.0, walked_m=0.0, blocked=False)
        cfg = self._world.config
        longest = math.sqrt(2.0) * cfg.room_size
        if abs(m) > longest:
            # (a walk of 1e9 m tried to allocate 1.5 TiB of steps; the walking errors' model,
            # fitted to walks of 0.2-1 m, turned a 10 km walk into circles)
            raise InputError(
                f"walk: {m:g} m is longer than the room's diagonal ({longest:.2f} m); a NAO "
                "walks a plan's legs, a few metres at most"
            )
        if cfg.walk_errors:
            dtheta = cfg.motion.walk_heading_error(m, self._curve, self._rng)
            length = m * max(0.0, 1.0 + self._rng.normal(0.0, cfg.motion.distance_sd))
        else:
            dtheta, length = 0.0, m
        done, blocked, turned = self._world._walk(self._index, length, dtheta)
        self._turned += turned
        self._advance_clock(abs(done) / cfg.motion.speed_m_s)
        believed = m * (done / length) if length != 0.0 else 0.0
        return WalkResult(commanded_m=float(m), walked_m=float(believed), blocked=blocked)

    def imu_yaw(self) -> float:
        """Inertial yaw, degrees counter-clockwise since the robot was placed (drifts slowly)."""
        self._check_open()
        yaw = self._turned
        if self._world.config.walk_errors:
            yaw = yaw * (1.0 + self._gyro_scale) + self._gyro_bias * self._clock_s
            yaw += float(self._rng.normal(0.0, math.radians(0.05)))
        return math.degrees(math.atan2(math.sin(yaw), math.cos(yaw)))

    def stop(self) -> None:
        """Motions finish before they return, so there is nothing to stop."""
        self._check_open()

    def close(self) -> None:
        """Take this robot out of its world (it is no longer drawn and no longer blocks)."""
        if not self._closed:
            self._closed = True
            self._world._remove(self._index)

    def __enter__(self) -> SimRobot:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- helpers --------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise FleetformError(f"robot {self._index} was closed")
        self._world._check_open()

    def _advance_clock(self, seconds: float) -> None:
        self._clock_s += seconds

    def _teleported(self, dtheta: float) -> None:
        self._turned += dtheta

    def __repr__(self) -> str:
        return f"SimRobot(index={self._index}, closed={self._closed})"


def _import_pybullet() -> Any:
    """Import pybullet without its build-time banner (it would spoil the CLI's output)."""
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
    except (OSError, ValueError):  # no real file descriptors (some IDEs)
        import pybullet

        return pybullet
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            import pybullet
    finally:
        for fd, old in zip((1, 2), saved, strict=True):
            os.dup2(old, fd)
            os.close(old)
    return pybullet


def _check_head_yaw(deg: float, *, strict: bool) -> float:
    return check_head_yaw(deg, strict=strict)


class World:
    """A simulated room with NAOs in it, rendered by PyBullet's TinyRenderer (DIRECT mode).

    Parameters
    ----------
    config : WorldConfig or None
        The world's parameters (defaults: 10 m room, default light, no camera noise).
    rng : numpy Generator, int or None
        Seeds every robot's walking errors and camera noise; the same seed and the same calls give
        the same images and the same paths.

    Use as a context manager, or call :meth:`close`, to release the PyBullet client.

    Examples
    --------
    >>> from fleetform.sim import World, random_scene
    >>> with World.from_scene(random_scene(3, seed=1)) as world:
    ...     picture = world.robots[0].capture()  # the forehead camera, BGR
    ...     poses = world.true_poses()  # (N, 3): x, y metres, theta radians
    >>> picture.shape, poses.shape
    ((240, 320, 3), (3, 3))
    """

    def __init__(
        self, config: WorldConfig | None = None, *, rng: np.random.Generator | int | None = None
    ) -> None:
        if config is not None and not isinstance(config, WorldConfig):
            raise InputError(
                f"world: config must be a WorldConfig or None, got {type(config).__name__} "
                f"{config!r:.80}"
            )
        pb = _import_pybullet()
        self.config = config if config is not None else WorldConfig()
        self.config.check()
        self._rng = generator(rng, "world: rng")
        self.camera = camera_spec(self.config.resolution)
        self._pb: Any = pb
        self._client: int | None = pb.connect(pb.DIRECT)
        if self._client < 0:  # pragma: no cover - DIRECT mode always connects
            raise FleetformError("PyBullet could not start a DIRECT client")
        try:
            self._setup()
        except BaseException:
            self.close()
            raise
        log.debug("world on PyBullet client %d: %s", self._client, self.config)

    def _setup(self) -> None:
        cfg = self.config
        self._assets = _assets()
        az, el = math.radians(cfg.light_azimuth_deg), math.radians(cfg.light_elevation_deg)
        self._light_dir = np.array(
            [-math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)]
        )
        self._ambient = 0.6 * cfg.light
        self._diffuse = 0.4 * cfg.light
        self._room = _room_renderer(
            float(cfg.room_size),
            int(cfg.texture_seed),
            self._ambient,
            self._diffuse,
            tuple(float(v) for v in self._light_dir),
            tuple(float(v) for v in cfg.light_tint),
        )
        self.robots: list[SimRobot] = []
        self._bodies: list[int] = []
        self._pose = np.zeros((0, 3))  # x, y, theta (radians) per robot
        self._head = np.zeros(0)  # head yaw, radians
        self._alive = np.zeros(0, bool)
        self._distractors = np.zeros((0, 3))  # x, y, size
        self._distractor_bodies: list[int] = []
        self._shown: dict[int, bool] = {}  # body id -> drawn (alpha 1) or hidden (alpha 0)
        self._shapes: dict[int, list[tuple[int, int, str]]] = {}  # body -> (link, shape, colour)

    # -- building -------------------------------------------------------------------------------
    @classmethod
    def from_scene(cls, scene: Scene, *, rng: np.random.Generator | int | None = None) -> World:
        """A world exactly as ``scene`` describes it (``rng`` defaults to the scene's seed)."""
        cfg = WorldConfig(
            room_size=scene.room_size,
            light=scene.light,
            light_azimuth_deg=scene.light_azimuth_deg,
            light_elevation_deg=scene.light_elevation_deg,
            light_tint=scene.light_tint,
            noise=scene.noise,
            blur=scene.blur,
            resolution=scene.resolution,
            walk_errors=scene.walk_errors,
        )
        world = cls(cfg, rng=scene.seed if rng is None else rng)
        try:
            for d in scene.distractors:
                world.add_distractor(d.x, d.y, d.size)
            for r in scene.robots:
                world.add_robot(r.x, r.y, r.theta_deg, r.head_yaw_deg)
        except BaseException:
            world.close()
            raise
        return world

    def add_robot(
        self, x: float, y: float, theta_deg: float = 0.0, head_yaw_deg: float = 0.0
    ) -> SimRobot:
        """Stand a NAO at (x, y) metres facing ``theta_deg`` (CCW from north), head at the yaw.

        Raises
        ------
        fleetform.errors.InputError
            A pose outside the room, overlapping another robot or a distractor, or a head yaw
            outside [-119.5, 119.5] degrees (the message names the value).
        """
        self._check_open()
        index = len(self.robots)
        x, y, theta = self._check_pose(index, x, y, theta_deg, what=f"robot {index}")
        yaw = math.radians(_check_head_yaw(head_yaw_deg, strict=True))
        pb, cid = self._pb, self._client
        assets = self._assets
        body_vs, head_vs = (
            pb.createVisualShapeArray(
                shapeTypes=[pb.GEOM_MESH] * len(files),
                fileNames=[path for _c, path in files],
                physicsClientId=cid,
            )
            for files in (assets.body, assets.head)
        )
        body = pb.createMultiBody(
            baseMass=0,
            baseVisualShapeIndex=body_vs,
            basePosition=[x, y, 0.0],
            baseOrientation=_yaw_quaternion(theta),
            linkMasses=[0],
            linkCollisionShapeIndices=[-1],
            linkVisualShapeIndices=[head_vs],
            linkPositions=[[0, 0, _nao.NECK_Z_M]],
            linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0],
            linkJointTypes=[pb.JOINT_REVOLUTE],
            linkJointAxis=[[0, 0, 1]],
            physicsClientId=cid,
        )
        shapes = [(-1, k, c) for k, (c, _p) in enumerate(assets.body)]
        shapes += [(0, k, c) for k, (c, _p) in enumerate(assets.head)]
        self._shapes[body] = shapes
        self._set_alpha(body, 1.0)
        pb.resetJointState(body, 0, yaw, physicsClientId=cid)
        self._bodies.append(body)
        self._shown[body] = True  # PyBullet may reuse a removed body's id
        self._pose = np.vstack([self._pose, [x, y, theta]])
        self._head = np.append(self._head, yaw)
        self._alive = np.append(self._alive, True)
        robot = SimRobot(self, index, np.random.default_rng(self._rng.integers(2**63)))
        self.robots.append(robot)
        return robot

    def add_distractor(self, x: float, y: float, size: float) -> int:
        """Put an orange cube of edge ``size`` metres on the floor at (x, y); returns its index.

        The paper's trouble with "objects with the same or similar color" as the NAOs.
        """
        self._check_open()
        if not (math.isfinite(size) and 0.01 <= size <= 1.0):
            raise InputError(f"distractor size {size!r} is not in [0.01, 1.0] metres")
        robots = np.where(self._alive[:, None], self._pose[:, :2], np.inf)
        why = distractor_placement_problem(x, y, size, self.config.room_size, robots)
        if why:
            raise InputError(why)
        pb, cid = self._pb, self._client
        vs = pb.createVisualShape(
            pb.GEOM_MESH,
            fileName=self._assets.cube,
            meshScale=[size, size, size],
            physicsClientId=cid,
        )
        body = pb.createMultiBody(
            baseMass=0, baseVisualShapeIndex=vs, basePosition=[x, y, 0.0], physicsClientId=cid
        )
        self._shapes[body] = [(-1, -1, "orange")]
        self._set_alpha(body, 1.0)
        self._distractor_bodies.append(body)
        self._shown[body] = True
        self._distractors = np.vstack([self._distractors, [x, y, size]])
        return len(self._distractor_bodies) - 1

    # -- ground truth ---------------------------------------------------------------------------
    def set_pose(self, index: int, x: float, y: float, theta_deg: float) -> None:
        """Teleport robot ``index`` to (x, y) metres facing ``theta_deg`` (calibration, tests).

        Raises InputError for a pose outside the room or overlapping another robot.
        """
        self._check_open()
        self._check_index(index)
        x, y, theta = self._check_pose(index, x, y, theta_deg, what=f"robot {index}")
        old = self._pose[index, 2]
        self._place(index, x, y, theta)
        self.robots[index]._teleported(math.atan2(math.sin(theta - old), math.cos(theta - old)))

    def true_pose(self, index: int) -> tuple[float, float, float]:
        """Robot ``index``'s true pose: x, y metres (world frame), theta degrees CCW from north."""
        self._check_open()
        self._check_index(index)
        x, y, theta = self._pose[index]
        return float(x), float(y), float(math.degrees(math.atan2(math.sin(theta), math.cos(theta))))

    def true_poses(self) -> NDArray[np.float64]:
        """All robots' true poses, (N, 3): x, y metres, theta radians in [-pi, pi)."""
        out = self._pose.copy()
        out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return out

    @property
    def distractors(self) -> NDArray[np.float64]:
        """The distractors, (K, 3): x, y, edge size, metres."""
        return self._distractors.copy()

    @property
    def client_id(self) -> int:
        """This world's PyBullet client id."""
        self._check_open()
        assert self._client is not None
        return self._client

    def to_scene(self) -> Scene:
        """The scene that rebuilds this world as it is now (poses, head yaws, distractors)."""
        from fleetform.sim._scene import DistractorSpec, RobotSpec, Scene

        robots = []
        for k in range(len(self.robots)):
            if not self._alive[k]:
                continue
            x, y, th = self.true_pose(k)
            yaw = math.degrees(self._head[k])
            robots.append(
                RobotSpec(
                    x=round(x, 6), y=round(y, 6), theta_deg=round(th, 6), head_yaw_deg=round(yaw, 6)
                )
            )
        cfg = self.config
        return Scene(
            robots=robots,
            distractors=[DistractorSpec(x=d[0], y=d[1], size=d[2]) for d in self._distractors],
            light=cfg.light,
            light_azimuth_deg=cfg.light_azimuth_deg,
            light_elevation_deg=cfg.light_elevation_deg,
            light_tint=cfg.light_tint,
            noise=cfg.noise,
            blur=cfg.blur,
            resolution=cfg.resolution,
            room_size=cfg.room_size,
            walk_errors=cfg.walk_errors,
        )

    # -- rendering ------------------------------------------------------------------------------
    def camera_pose(self, index: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Forehead camera of robot ``index``: its centre (3,) and R_world_from_cam (3, 3).

        R's columns are the camera's x (image right), y (image down) and z (optical axis) in the
        world frame.
        """
        x, y, theta = self._pose[index]
        a = theta + self._head[index]
        fwd = np.array([-math.sin(a), math.cos(a), 0.0])
        right = np.array([math.cos(a), math.sin(a), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        eye = np.array([x, y, _nao.NECK_Z_M]) + _nao.CAMERA_FORWARD_M * fwd
        eye = eye + _nao.CAMERA_UP_M * up
        t = _nao.CAMERA_TILT_RAD
        z_axis = math.cos(t) * fwd - math.sin(t) * up
        y_axis = -(math.cos(t) * up + math.sin(t) * fwd)
        return eye, np.stack([right, y_axis, z_axis], axis=1)

    def render(self, index: int) -> NDArray[np.uint8]:
        """What robot ``index``'s forehead camera sees, noise-free: (H, W, 3) uint8 BGR."""
        self._check_open()
        self._check_index(index)
        pb, cid, cam = self._pb, self._client, self.camera
        eye, R = self.camera_pose(index)
        w, h, f = cam.width, cam.height, cam.focal_px
        vfov = math.degrees(2.0 * math.atan((h / 2.0) / f))
        view = pb.computeViewMatrix(
            cameraEyePosition=eye.tolist(),
            cameraTargetPosition=(eye + R[:, 2]).tolist(),
            cameraUpVector=(-R[:, 1]).tolist(),
            physicsClientId=cid,
        )
        proj = pb.computeProjectionMatrixFOV(vfov, w / h, _NEAR_M, _FAR_M, physicsClientId=cid)
        self._show_only_visible(index, eye, R, f)
        _, _, rgba, depth, _ = pb.getCameraImage(
            w,
            h,
            view,
            proj,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            flags=pb.ER_NO_SEGMENTATION_MASK,
            lightDirection=self._light_dir.tolist(),
            lightColor=list(self.config.light_tint),
            lightAmbientCoeff=self._ambient,
            lightDiffuseCoeff=self._diffuse,
            lightSpecularCoeff=0.0,
            physicsClientId=cid,
        )
        out = np.empty((h, w, 3), np.uint8)
        self._room.render(out, eye, R, f, near=_NEAR_M)
        bgr = cv2.cvtColor(np.asarray(rgba, np.uint8).reshape(h, w, 4), cv2.COLOR_RGBA2BGR)
        drawn = (np.asarray(depth, np.float32).reshape(h, w) < _EMPTY_DEPTH).view(np.uint8)
        cv2.copyTo(bgr, drawn, out)
        return out

    def _show_only_visible(
        self, index: int, eye: NDArray[np.float64], R: NDArray[np.float64], focal_px: float
    ) -> None:
        """Hide what robot ``index``'s camera cannot see; TinyRenderer then skips it entirely.

        The camera is inside the robot's own head, and in StandZero its hands reach into the
        corners of the view at large head yaws: a robot never sees itself (so none of its own parts
        can look, to a visual compass, like a feature that turns with it). Other bodies are hidden
        when their bounding sphere lies wholly outside the view frustum.
        """
        cam = self.camera
        half_w = math.atan((cam.width / 2.0) / focal_px)
        half_h = math.atan((cam.height / 2.0) / focal_px)
        planes = np.array(
            [
                [-math.cos(half_w), 0.0, math.sin(half_w)],
                [math.cos(half_w), 0.0, math.sin(half_w)],
                [0.0, -math.cos(half_h), math.sin(half_h)],
                [0.0, math.cos(half_h), math.sin(half_h)],
                [0.0, 0.0, 1.0],
            ]
        )
        n_r = len(self._bodies)
        centres = np.zeros((n_r + len(self._distractor_bodies), 3))
        radii = np.empty(len(centres))
        centres[:n_r, :2] = self._pose[:, :2]
        centres[:n_r, 2] = _BODY_SPHERE_Z_M
        radii[:n_r] = _BODY_SPHERE_R_M
        sizes = self._distractors[:, 2]
        centres[n_r:, :2] = self._distractors[:, :2]
        centres[n_r:, 2] = sizes / 2.0
        radii[n_r:] = sizes * math.sqrt(3.0) / 2.0
        dist = ((centres - eye) @ R) @ planes.T
        visible = np.all(dist > -radii[:, None], axis=1)
        visible[:n_r] &= self._alive
        visible[index] = False
        for k, (body, show) in enumerate(
            zip(self._bodies + self._distractor_bodies, visible.tolist(), strict=True)
        ):
            if k < n_r and not self._alive[k]:
                continue  # removed (its id may now belong to another body)
            if self._shown.get(body, True) == show:
                continue
            self._shown[body] = show
            self._set_alpha(body, 1.0 if show else 0.0)

    def _set_alpha(self, body: int, alpha: float) -> None:
        """Show (1) or hide (0) a body; TinyRenderer skips shapes with alpha 0."""
        for link, shape, color in self._shapes[body]:
            self._pb.changeVisualShape(
                body,
                link,
                shapeIndex=shape,
                rgbaColor=_rgba(color, alpha),
                specularColor=[0, 0, 0],
                physicsClientId=self._client,
            )

    def _capture(self, index: int, rng: np.random.Generator) -> NDArray[np.uint8]:
        img = self.render(index)
        cfg = self.config
        if cfg.blur > 0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), cfg.blur), np.uint8)
        if cfg.noise > 0:
            noisy = img.astype(np.float32) + rng.normal(0.0, cfg.noise, img.shape).astype(
                np.float32
            )
            img = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return img

    # -- motion ---------------------------------------------------------------------------------
    def _set_head(self, index: int, yaw: float) -> None:
        self._head[index] = yaw
        self._pb.resetJointState(self._bodies[index], 0, yaw, physicsClientId=self._client)

    def _turn(self, index: int, angle: float) -> None:
        x, y, theta = self._pose[index]
        self._place(index, x, y, theta + angle)

    def _walk(self, index: int, length: float, dtheta: float) -> tuple[float, bool, float]:
        """Move robot ``index`` along its arc; returns (signed distance done, blocked, turned)."""
        x, y, theta = self._pose[index]
        total = abs(length)
        n = max(2, int(math.ceil(total / 0.005)) + 1)
        s = np.linspace(0.0, total, n)
        xy, th = arc_path(x, y, theta, length, dtheta, s)
        others, radii = self._obstacles(exclude=index)
        half = self.config.room_size / 2.0
        hit = first_contact(xy, _nao.ROBOT_RADIUS_M, half, others, radii)
        if hit >= n:
            s_done, blocked = total, False
        else:
            # refine the contact between the last free sample and the first blocked one
            lo, hi = (s[hit - 1], s[hit]) if hit > 0 else (0.0, 0.0)
            for _ in range(20 if hit > 0 else 0):
                mid = 0.5 * (lo + hi)
                pm, _ = arc_path(x, y, theta, length, dtheta, np.array([mid]))
                if first_contact(pm, _nao.ROBOT_RADIUS_M, half, others, radii, xy[0]) == 0:
                    hi = mid
                else:
                    lo = mid
            s_done, blocked = float(lo), True
        pe, te = arc_path(x, y, theta, length, dtheta, np.array([s_done]))
        self._place(index, float(pe[0, 0]), float(pe[0, 1]), float(te[0]))
        turned = float(te[0] - theta)
        return math.copysign(s_done, length), blocked, turned

    def _obstacles(self, exclude: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        keep = self._alive.copy()
        if 0 <= exclude < len(keep):
            keep[exclude] = False
        centres = [self._pose[keep, :2], self._distractors[:, :2]]
        radii = [
            np.full(int(keep.sum()), _nao.ROBOT_RADIUS_M),
            self._distractors[:, 2] / math.sqrt(2.0),
        ]
        return np.concatenate(centres), np.concatenate(radii)

    def _place(self, index: int, x: float, y: float, theta: float) -> None:
        self._pose[index] = (x, y, theta)
        pb = self._pb
        pb.resetBasePositionAndOrientation(
            self._bodies[index],
            [x, y, 0.0],
            _yaw_quaternion(theta),
            physicsClientId=self._client,
        )

    def _remove(self, index: int) -> None:
        if self._client is None or not self._alive[index]:
            return
        self._alive[index] = False
        self._pb.removeBody(self._bodies[index], physicsClientId=self._client)

    # -- checks ---------------------------------------------------------------------------------
    def _check_pose(
        self, index: int, x: float, y: float, theta_deg: float, *, what: str
    ) -> tuple[float, float, float]:
        try:
            x, y, theta_deg = float(x), float(y), float(theta_deg)
        except (TypeError, ValueError):
            raise InputError(f"{what}: pose ({x!r}, {y!r}, {theta_deg!r}) is not numbers") from None
        if not all(math.isfinite(v) for v in (x, y, theta_deg)):
            raise InputError(f"{what}: pose ({x}, {y}, {theta_deg}) is not finite")
        others, radii = self._obstacles(exclude=index)
        alive = [i for i in range(len(self._alive)) if self._alive[i] and i != index]
        names = [f"robot {i}" for i in alive]
        names += [f"distractor {k}" for k in range(len(self._distractors))]
        why = robot_placement_problem(x, y, self.config.room_size, others, radii, names)
        if why:
            raise InputError(f"{what}: {why}")
        return x, y, math.radians(theta_deg)

    def _check_index(self, index: int) -> None:
        if not (0 <= index < len(self.robots)) or not self._alive[index]:
            raise InputError(f"no robot with index {index} in this world")

    def _check_open(self) -> None:
        if self._client is None:
            raise FleetformError("this world was closed")

    # -- lifetime -------------------------------------------------------------------------------
    def close(self) -> None:
        """Release the PyBullet client (idempotent)."""
        if self._client is not None:
            try:
                self._pb.disconnect(physicsClientId=self._client)
            finally:
                self._client = None

    def __enter__(self) -> World:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass
