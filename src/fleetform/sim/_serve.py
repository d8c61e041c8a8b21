"""Virtual NAOs: one simulated world, each of its NAOs served as its own NAOqi endpoint (``qi``).

Robot k listens on ``tcp://HOST:BASE_PORT + k`` (port 0: a free port each), like a fleet of real
NAOs each on port 9559 at its own address, and offers the NAOqi services and signatures that
``fleetform.naoqi.NaoqiRobot`` calls, backed by the simulated robot:

* ALMotion: ``wakeUp``, ``rest``, ``moveInit``, ``moveTo(x, y, theta)`` (returns False when the walk
  stopped at contact), ``setAngles``, ``getAngles``, ``getRobotPosition`` (odometry: what the robot
  believes it did), ``stopMove``;
* ALVideoDevice: ``subscribeCamera``, ``getImageRemote`` (width, height, 3, kBGR, seconds,
  microseconds, the bytes, camera 0, angles), ``releaseImage``, ``unsubscribe``;
* ALMemory: ``getData`` of the inertial yaw; ALRobotPosture: ``goToPosture``;
* ALSystem: ``robotName``, ``systemVersion``; ALBattery: ``getBatteryCharge``;
* ``FleetformTruth`` (not a NAO's): ``truePose`` (x, y metres, theta radians, world frame) and
  ``clock`` (the robot's simulated seconds), for tests and figures only.

Calls arrive on qi's threads; one lock serialises everything that touches the world.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from fleetform._parallel import child_env
from fleetform.errors import FleetformError, InputError

if TYPE_CHECKING:
    from pathlib import Path

    from fleetform.sim._world import SimRobot, World

__all__ = ["VirtualNaos", "check_host", "free_port_block", "serve_world", "spawn_server"]

log = logging.getLogger(__name__)

IMU_YAW_KEY = "Device/SubDeviceList/InertialSensor/AngleZ/Sensor/Value"
K_BGR = 13
_RESOLUTIONS = {1: (320, 240), 2: (640, 480)}
VERSION = "2.8.6 (fleetform virtual NAO)"


def _signature(text: str) -> Any:
    from qi._type import _Signature

    class Sig(_Signature):
        def __init__(self) -> None:
            self.signature = text

    return Sig()


def _services(
    robot: SimRobot,
    world: World,
    lock: threading.Lock,
    name: str,
    counts: dict[str, int] | None = None,
    die_after_moves: int | None = None,
) -> dict[str, Any]:
    """The service objects of one virtual NAO. ``counts`` (shared by the fleet) counts the
    ``moveTo`` and ``stopMove`` calls; with ``die_after_moves`` the process exits abruptly on
    the fleet's that-many-th ``moveTo``, as a server killed in the middle of a walk (tests)."""
    state: dict[str, Any] = {"odo": [0.0, 0.0, 0.0], "handles": set(), "counter": 0}
    tally: dict[str, int] = counts if counts is not None else {"moveTo": 0, "stopMove": 0}
    locked = _locked(lock)
    services = {
        "ALMotion": _motion(robot, lock, locked, state, tally, die_after_moves),
        "ALVideoDevice": _video_device(robot, locked, state),
        "ALMemory": _memory(robot, locked),
        **_fixed_answers(name, tally),
        "FleetformTruth": _truth(robot, world, lock, tally),
    }
    return services


def _locked(lock: threading.Lock) -> Callable[[Any], Any]:
    """A wrapper that runs a function under the world's ``lock``, a FleetformError turned into
    the RuntimeError qi passes on to the caller."""

    def locked(fn: Any) -> Any:
        def call(*args: Any) -> Any:
            with lock:
                try:
                    return fn(*args)
                except FleetformError as exc:
                    raise RuntimeError(str(exc)) from None

        return call

    return locked


def _motion(
    robot: SimRobot,
    lock: threading.Lock,
    locked: Callable[[Any], Any],
    state: dict[str, Any],
    tally: dict[str, int],
    die_after_moves: int | None,
) -> Any:
    """ALMotion: walks and turns the simulated robot, keeps its odometry in ``state["odo"]``,
    counts ``moveTo`` and ``stopMove`` in ``tally`` (see ``_services`` for ``die_after_moves``)."""
    import os

    import qi

    legs = _Legs(robot, state["odo"])

    class ALMotion:
        def wakeUp(self) -> None:  # noqa: N802 - NAOqi's names
            return None

        def rest(self) -> None:
            return None

        def moveInit(self) -> None:  # noqa: N802
            return None

        def stopMove(self) -> None:  # noqa: N802
            with lock:
                tally["stopMove"] += 1

        @qi.bind(qi.Void, (qi.Dynamic, qi.Float))
        def setStiffnesses(self, names: Any, stiffness: float) -> None:  # noqa: N802
            return None

        @qi.bind(qi.Bool, (qi.Float, qi.Float, qi.Float))
        def moveTo(self, x: float, y: float, theta: float) -> bool:  # noqa: N802
            with lock:
                tally["moveTo"] += 1
                if die_after_moves is not None and tally["moveTo"] >= die_after_moves:
                    os._exit(3)  # as if killed: no goodbye to anyone
            return bool(locked(legs.move_to)(x, y, theta))

        @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Float))
        def setAngles(self, names: Any, angles: Any, speed: float) -> None:  # noqa: N802
            locked(legs.set_angles)(names, angles)

        @qi.bind(qi.List(qi.Float), (qi.Dynamic, qi.Bool))
        def getAngles(self, names: Any, use_sensors: bool) -> list[float]:  # noqa: N802
            return [math.radians(locked(lambda: robot.head_yaw)())]

        @qi.bind(qi.List(qi.Float), (qi.Bool,))
        def getRobotPosition(self, use_sensors: bool) -> list[float]:  # noqa: N802
            return [float(v) for v in state["odo"]]

        @qi.bind(qi.Void, (qi.String, qi.Bool))
        def setBreathEnabled(self, chain: str, enabled: bool) -> None:  # noqa: N802
            if not enabled:
                with lock:
                    tally["breath_off"] = tally.get("breath_off", 0) + 1

    return ALMotion()


@dataclass
class _Legs:
    """What ALMotion's calls do to the simulated ``robot``: walk, turn (``odo``, its odometry:
    x, y metres and theta radians from where it started, updated in place) and move its head.
    Called under the world's lock."""

    robot: SimRobot
    odo: list[float]

    def move_to(self, x: float, y: float, theta: float) -> bool:
        done = True
        if abs(y) > 1e-9:  # face the target, walk, then turn the rest of theta
            heading = math.atan2(y, x)
            self.turn(heading)
            done = self.walk(math.hypot(x, y))
            if done:
                self.turn(theta - heading)
        else:
            if abs(x) > 0.0:
                done = self.walk(x)
            if abs(theta) > 0.0 and done:
                self.turn(theta)
        return done

    def turn(self, angle: float) -> None:
        self.robot.rotate(math.degrees(angle))
        self.odo[2] += angle

    def walk(self, m: float) -> bool:
        result = self.robot.walk(m)
        th = self.odo[2]
        # NAO's odometry frame: x forward at start; ours is counted the same way.
        self.odo[0] += result.walked_m * math.cos(th)
        self.odo[1] += result.walked_m * math.sin(th)
        return not result.blocked

    def set_angles(self, names: Any, angles: Any) -> None:
        joint = names[0] if isinstance(names, list | tuple) else names
        value = angles[0] if isinstance(angles, list | tuple) else angles
        if joint != "HeadYaw":
            raise RuntimeError(f"virtual NAO: only HeadYaw moves, not {joint!r}")
        self.robot.set_head_yaw(math.degrees(float(value)))


def _video_device(robot: SimRobot, locked: Callable[[Any], Any], state: dict[str, Any]) -> Any:
    """ALVideoDevice: the top camera's images, its subscriptions in ``state["handles"]``."""
    import qi

    class ALVideoDevice:
        @qi.bind(qi.String, (qi.String, qi.Int32, qi.Int32, qi.Int32, qi.Int32))
        def subscribeCamera(  # noqa: N802
            self, client: str, camera: int, resolution: int, space: int, fps: int
        ) -> str:
            if camera != 0:
                raise RuntimeError("virtual NAO: only the top camera (0) is simulated")
            size = _RESOLUTIONS.get(int(resolution))
            if size is None or size != (robot.camera.width, robot.camera.height):
                raise RuntimeError(
                    f"virtual NAO: resolution {resolution} is not the world's "
                    f"{robot.camera.width}x{robot.camera.height}"
                )
            if space != K_BGR:
                raise RuntimeError("virtual NAO: only kBGR (13) is served")
            state["counter"] += 1
            handle = f"{client}_{state['counter']}"
            state["handles"].add(handle)
            return handle

        @qi.bind(_signature("(iiiiiiriffff)"), (qi.String,))
        def getImageRemote(self, handle: str) -> tuple[Any, ...]:  # noqa: N802
            if handle not in state["handles"]:
                raise RuntimeError(f"virtual NAO: no camera subscription {handle!r}")
            image = locked(robot.capture)()
            now = time.time()
            h, w = image.shape[:2]
            # items 8-11 as a NAO gives them: the image's left, top, right and bottom angles
            cam = robot.camera
            half_h, half_v = math.radians(cam.hfov_deg) / 2.0, math.radians(cam.vfov_deg) / 2.0
            return (
                w,
                h,
                3,
                K_BGR,
                int(now),
                int((now % 1.0) * 1e6),
                image.tobytes(),
                0,
                half_h,
                half_v,
                -half_h,
                -half_v,
            )

        @qi.bind(qi.Bool, (qi.String,))
        def releaseImage(self, handle: str) -> bool:  # noqa: N802
            return handle in state["handles"]

        @qi.bind(qi.Bool, (qi.String,))
        def unsubscribe(self, handle: str) -> bool:
            had = handle in state["handles"]
            state["handles"].discard(handle)
            return had

    return ALVideoDevice()


def _memory(robot: SimRobot, locked: Callable[[Any], Any]) -> Any:
    """ALMemory: the inertial yaw, radians."""
    import qi

    class ALMemory:
        @qi.bind(qi.Float, (qi.String,))
        def getData(self, key: str) -> float:  # noqa: N802
            if key != IMU_YAW_KEY:
                raise RuntimeError(f"virtual NAO: no memory key {key!r}")
            return math.radians(locked(robot.imu_yaw)())

    return ALMemory()


def _fixed_answers(name: str, tally: dict[str, int] | None = None) -> dict[str, Any]:
    """ALRobotPosture, ALSystem, ALBattery and ALAutonomousLife: what a standing, charged NAO
    called ``name`` answers (the autonomous abilities switched off are counted in ``tally``,
    "abilities_off": a simulated NAO has none to move its head)."""
    import qi

    counted = tally if tally is not None else {}

    class ALAutonomousLife:
        @qi.bind(qi.Void, (qi.String, qi.Bool))
        def setAutonomousAbilityEnabled(self, ability: str, enabled: bool) -> None:  # noqa: N802
            if not enabled:
                counted["abilities_off"] = counted.get("abilities_off", 0) + 1

    class ALRobotPosture:
        @qi.bind(qi.Bool, (qi.String, qi.Float))
        def goToPosture(self, posture: str, speed: float) -> bool:  # noqa: N802
            return posture in ("StandInit", "Stand", "StandZero")

    class ALSystem:
        @qi.bind(qi.String)
        def robotName(self) -> str:  # noqa: N802
            return name

        @qi.bind(qi.String)
        def systemVersion(self) -> str:  # noqa: N802
            return VERSION

    class ALBattery:
        @qi.bind(qi.Int32)
        def getBatteryCharge(self) -> int:  # noqa: N802
            return 100

    return {
        "ALRobotPosture": ALRobotPosture(),
        "ALSystem": ALSystem(),
        "ALBattery": ALBattery(),
        "ALAutonomousLife": ALAutonomousLife(),
    }


def _truth(robot: SimRobot, world: World, lock: threading.Lock, tally: dict[str, int]) -> Any:
    """FleetformTruth (not a NAO's): true poses, the simulated clock, the fleet's stopMove
    count; for tests and figures only."""
    import qi

    class FleetformTruth:
        @qi.bind(qi.Int32)
        def stops(self) -> int:
            """How many stopMove calls the fleet's virtual NAOs received."""
            with lock:
                return int(tally["stopMove"])

        @qi.bind(qi.List(qi.Float))
        def truePose(self) -> list[float]:  # noqa: N802
            with lock:
                pose = world.true_poses()[robot.index]
            return [float(v) for v in pose]

        @qi.bind(qi.List(qi.Float))
        def fleetPoses(self) -> list[float]:  # noqa: N802
            """Every robot's true pose of the world, x, y, theta per robot, flattened."""
            with lock:
                poses = world.true_poses()
            return [float(v) for v in poses.reshape(-1)]

        @qi.bind(qi.Double)
        def clock(self) -> float:
            with lock:
                return float(robot.clock_s)

    return FleetformTruth()


@dataclass
class VirtualNaos:
    """The running endpoints of a served world: ``urls[k]`` is robot k's. ``close()`` stops them.

    ``released`` says whether libqi let go of every service object when they were closed (see
    ``close``)."""

    world: World
    urls: list[str]
    counts: dict[str, int] = field(default_factory=lambda: {"moveTo": 0, "stopMove": 0})
    released: bool = True
    _sessions: list[Any] = field(default_factory=list, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _services: list[weakref.ref[Any]] = field(default_factory=list, repr=False)

    def close(self, release_timeout_s: float = 5.0) -> bool:
        """Stop serving, and wait (up to ``release_timeout_s``) until libqi has dropped every
        service object; whether it did (also in ``released``).

        A session lets go of its services when it is destroyed, and libqi may do so on its own
        threads, each drop taking the GIL. Should Python be finalizing by then, such a thread
        is ended where it stands, inside a C++ destructor, and the whole process aborts
        ("terminate called without an active exception", exit 134): ``fleetform sim serve``
        did so on about one Ctrl-C in four after a mission (its last session was still named
        here and destroyed on the way out). Waiting here leaves nothing for those threads.
        """
        sessions, self._sessions = self._sessions, []
        while sessions:
            # no name may keep a session: its destructor is what lets go of its services
            _close_session(sessions.pop())
        with self._lock:  # a call still in flight finishes before the world may close
            pass
        deadline = time.monotonic() + release_timeout_s
        while any(ref() is not None for ref in self._services):
            if time.monotonic() >= deadline:
                left = sum(ref() is not None for ref in self._services)
                log.warning("libqi still holds %d virtual-NAO service object(s)", left)
                self.released = False
                return False
            time.sleep(0.005)  # libqi's threads take the GIL to drop them
        self._services = []
        return True

    def __enter__(self) -> VirtualNaos:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _close_session(session: Any) -> None:
    try:
        session.close()
    except Exception:  # noqa: BLE001 - closing what may already be gone
        pass


def check_host(host: str) -> None:
    """InputError for a ``host`` that names no address: libqi listened on loopback for an empty
    one but gave the endpoint ``tcp://:PORT``, which no client (``mission --naoqi``, ``nao
    check``) takes."""
    if not str(host).strip():
        raise InputError(
            f"--host {host!r}: give an address to listen on (127.0.0.1, the default: this "
            "machine only; 0.0.0.0: every interface)"
        )


def serve_world(
    world: World,
    *,
    host: str = "127.0.0.1",
    base_port: int = 9559,
    truth: bool = True,
    die_after_moves: int | None = None,
) -> VirtualNaos:
    """Serve every NAO of ``world`` as its own NAOqi endpoint; robot k on ``base_port + k``
    (``base_port`` 0: each on a free port). Returns the endpoints; close them when done.

    ``truth=False`` leaves the ground-truth service out (the NAOs then look like real ones);
    ``die_after_moves`` ends the process abruptly on the fleet's that-many-th ``moveTo`` (tests).

    Raises InputError for a port already in use or a host that cannot be listened on (an empty
    one among them).
    """
    from fleetform.naoqi._robot import _quiet_qi

    check_host(host)
    qi = _quiet_qi()
    if not 0 <= base_port <= 65536 - len(world.robots):
        raise InputError(f"--base-port {base_port}: the ports must fit in 1-65535")
    served = VirtualNaos(world, [])
    lock = served._lock
    try:
        for k, robot in enumerate(world.robots):
            session = qi.Session()
            port = 0 if base_port == 0 else base_port + k
            try:
                session.listenStandalone(f"tcp://{host}:{port}")
            except RuntimeError as exc:
                why = str(exc).split(" [")[0].strip()  # qi appends its source file
                raise InputError(f"cannot listen on {host}:{port} for robot {k}: {why}") from None
            served._sessions.append(session)
            services = _services(
                robot, world, lock, f"nao-{k}", served.counts, die_after_moves=die_after_moves
            )
            if not truth:
                services.pop("FleetformTruth")
            for service, obj in services.items():
                session.registerService(service, obj)
                served._services.append(weakref.ref(obj))
            del services, obj  # libqi holds them now, and close() waits until it lets go
            url = next((u for u in session.endpoints() if u.startswith("tcp://")), None)
            if url is None:  # pragma: no cover - listenStandalone on tcp gives a tcp endpoint
                raise InputError(f"robot {k}: no tcp endpoint")
            served.urls.append(url)
    except BaseException:
        served.close()
        raise
    log.info("virtual NAOs at %s", ", ".join(served.urls))
    return served


def free_port_block(n: int, host: str = "127.0.0.1", tries: int = 100) -> int:
    """A base port with ``n`` free ports after it on ``host`` (free when checked; the server
    binds them next).

    Raises
    ------
    fleetform.errors.FleetformError
        No such block was found in ``tries`` tries.
    """
    import socket

    for _ in range(tries):
        with socket.socket() as s:
            s.bind((host, 0))
            base = int(s.getsockname()[1])
        if base + n > 65535:
            continue
        socks = []
        try:
            for k in range(n):
                t = socket.socket()
                socks.append(t)
                t.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise FleetformError(f"no {n} free ports in a row on {host}")


def spawn_server(
    robots: int,
    seed: int,
    *,
    scene: Path | None = None,
    host: str = "127.0.0.1",
    seconds: float = 300.0,
    extra: tuple[str, ...] = (),
    timeout_s: float = 60.0,
) -> tuple[Any, list[str]]:
    """Start ``fleetform sim serve`` as its own process on free loopback ports; (the process, the
    robots' URLs). ``scene`` serves that scene file (of ``robots`` robots) instead of a random
    fleet. The caller stops the process. A server that does not print its URLs within
    ``timeout_s`` is killed and FleetformError raised."""
    import queue
    import subprocess
    import sys

    base = free_port_block(robots, host)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleetform.cli",
            "sim",
            "serve",
            *(("--scene", str(scene)) if scene is not None else ("--robots", str(robots))),
            "--seed",
            str(seed),
            "--host",
            host,
            "--base-port",
            str(base),
            "--seconds",
            str(seconds),
            *extra,
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=child_env(PYTHONUNBUFFERED="1"),
    )
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    try:
        return proc, _served_urls(proc, lines, robots, timeout_s)
    except BaseException:  # Ctrl-C while it starts too: the caller has no handle to stop it yet
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
        raise


def _served_urls(proc: Any, lines: Any, robots: int, timeout_s: float) -> list[str]:
    """The robots' URLs as the starting server prints them (FleetformError when it ends first or
    does not print them within ``timeout_s``)."""
    import queue
    import re

    urls: list[str] = []
    deadline = time.monotonic() + timeout_s
    while len(urls) < robots:
        left = deadline - time.monotonic()
        try:
            line = lines.get(timeout=min(max(left, 0.0), 0.2)) if left > 0 else None
        except queue.Empty:
            if proc.poll() is None and time.monotonic() < deadline:
                continue  # still starting
            line = None
        if line is None:
            ended = proc.poll()
            if ended is not None:
                raise FleetformError(
                    f"the virtual-NAO server ended (exit code {ended}) before it served its robots"
                )
            raise FleetformError(f"the virtual-NAO server did not start within {timeout_s:g} s")
        m = re.match(r"robot (\d+): (tcp://\S+)", line.strip())
        if m:
            urls.append(m.group(2))
    return urls
