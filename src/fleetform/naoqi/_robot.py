"""A NAO over NAOqi (libqi's Python 3 bindings, ``qi``): the :class:`fleetform.robot.Robot` protocol.

The calls, as NAOqi 2.x documents them for NAO:

* ALVideoDevice: ``subscribeCamera(name, 0 (top camera), resolution (kQVGA 1, kVGA 2), colour space
  (kBGR 13), fps)``, ``getImageRemote(handle)`` (width, height, layers, colour space, seconds,
  microseconds, the bytes, camera id, angles), ``releaseImage``, ``unsubscribe``;
* ALMotion: ``wakeUp``, ``moveInit``, ``moveTo(x, y, theta)`` (turns and 20 cm steps),
  ``setAngles("HeadYaw", radians, speed)``, ``getAngles("HeadYaw", True)``, ``getRobotPosition``
  (odometry, for the distance a stopped walk covered), ``stopMove``, ``rest``;
* ALRobotPosture: ``goToPosture("StandInit", speed)``;
* ALMemory: ``getData("Device/SubDeviceList/InertialSensor/AngleZ/Sensor/Value")``, the inertial
  yaw (radians).

Every call has a timeout; a call that fails or does not return in time raises
:class:`NaoqiError` naming the robot and the call. A call that only reads, or sets the head to an
angle (``_ASKED_AGAIN``: asking twice does what asking once does), is asked once more when its
first answer does not come in time, with a warning: a Wi-Fi hiccup does not end a mission. A robot
that let a call go unanswered (a read asked twice, a walk or turn once) is taken as lost: every later call fails at once, naming that call (a mission then ends, and stops and
closes the others, without waiting out one timeout after another), but for one ``stopMove``,
still sent, since a robot that stalled may be walking yet. Every robot a process has commanded
(woken, stood, walked, turned, its head or stiffness set: ``_COMMANDS``) is told ``stopMove``
when the process exits (``atexit``) and when the robot is closed; a robot only connected to and
read from is left as it was (an agent that leaves before it joined its fleet does not stop a
walk another process runs on that NAO).
"""

from __future__ import annotations

import atexit
import dataclasses
import logging
import math
import threading
import time
import weakref
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleetform._fields import is_real
from fleetform._text import install_hint
from fleetform.errors import FleetformError, InputError
from fleetform.robot import MAX_SETTLE_S, CameraSpec, WalkResult, camera_spec, check_head_yaw

__all__ = ["DEFAULT_PORT", "NaoqiError", "NaoqiRobot", "normalize_url", "stop_all"]

log = logging.getLogger(__name__)

#: NAOqi's port on a real robot.
DEFAULT_PORT = 9559
#: ALVideoDevice constants.
TOP_CAMERA = 0
K_QVGA = 1
K_VGA = 2
K_BGR = 13
_RESOLUTION_ID = {"320x240": K_QVGA, "640x480": K_VGA}
#: A head that stopped moving this close to the yaw asked for is there (``set_head_yaw``).
_HEAD_SETTLED_DEG = 3.0
IMU_YAW_KEY = "Device/SubDeviceList/InertialSensor/AngleZ/Sensor/Value"

#: Calls asked once more when they time out: a read, or the head set to an angle (never a walk,
#: a turn, or anything else that would be done twice).
_ASKED_AGAIN = frozenset(
    {
        ("ALMotion", "getAngles"),
        ("ALMotion", "setAngles"),
        ("ALMotion", "getRobotPosition"),
        ("ALVideoDevice", "getImageRemote"),
        ("ALVideoDevice", "releaseImage"),  # (releasing twice releases once)
        ("ALMemory", "getData"),
    }
)

#: Calls that change what the robot does: once one was sent, closing the robot stops it.
_COMMANDS = frozenset(
    {
        ("ALMotion", "wakeUp"),
        ("ALMotion", "moveInit"),
        ("ALMotion", "moveTo"),
        ("ALMotion", "setAngles"),
        ("ALMotion", "setStiffnesses"),
        ("ALMotion", "rest"),
        ("ALRobotPosture", "goToPosture"),
    }
)

_OPEN: weakref.WeakSet[NaoqiRobot] = weakref.WeakSet()
_OPEN_LOCK = threading.Lock()


class NaoqiError(FleetformError):
    """A NAOqi call failed: names the robot and the call (a refused connection, a missing
    service, a call that timed out, a connection lost in the middle of a walk)."""

    def __init__(self, robot: str, call: str, why: str) -> None:
        super().__init__(f"robot {robot}: {call}: {why}")
        self.robot = robot
        self.call = call
        self.why = why


def normalize_url(url: str) -> str:
    """``tcp://host:port`` from a URL or a plain host name (port 9559 by default).

    Raises InputError for what is not a host or a tcp URL.
    """
    text = str(url).strip()
    if not text:
        raise InputError("robot URL: empty")
    if "://" not in text:
        text = f"tcp://{text}"
    scheme, rest = text.split("://", 1)
    if scheme != "tcp" or not rest or "/" in rest:
        raise InputError(f"robot URL {url!r}: expected tcp://HOST[:PORT] or a host name")
    if rest.startswith("[") or rest.count(":") > 1:
        # libqi connects to none: "Host not found" for tcp://[::1]:9559, "invalid URL" bare
        raise InputError(
            f"robot URL {url!r}: an IPv6 address, which libqi does not connect to: give the "
            "NAO's IPv4 address or its host name"
        )
    host, sep, port = rest.rpartition(":")
    if not sep:
        host, port = rest, str(DEFAULT_PORT)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"robot URL {url!r}: expected tcp://HOST[:PORT] with a port in 1-65535")
    return f"{scheme}://{host}:{int(port)}"


def _quiet_qi() -> Any:
    """``qi``, its own log turned down to errors (it logs every service registration)."""
    try:
        import qi
    except ImportError:
        raise InputError(
            f"the NAOqi backend needs qi, libqi's Python bindings: {install_hint('naoqi')} "
            "(PyPI has qi wheels for Linux x86_64 only)"
        ) from None

    try:
        qi.logging.setLevel(qi.logging.ERROR)
    except Exception:  # noqa: BLE001 - only the log level; older bindings lack it
        pass
    return qi


class NaoqiRobot:
    """One NAO over NAOqi; implements :class:`fleetform.robot.Robot`.

    Parameters
    ----------
    url : "tcp://HOST:PORT" or a host name (port 9559).
    name : how messages name the robot (default: the URL).
    timeout_s : every call's timeout, seconds (walks get ``walk_timeout_s`` per metre more).
    resolution : "320x240" (kQVGA, the default) or "640x480" (kVGA).
    head_speed : fraction of the head's maximum speed for ``setAngles``.
    stand : wake the robot and stand it in StandInit, ready to walk (``moveInit``); without,
        the robot is only connected to (``stand()`` does it later).

    Raises
    ------
    NaoqiError
        The connection is refused or times out, or a service is missing.
    """

    def __init__(
        self,
        url: str,
        *,
        name: str | None = None,
        timeout_s: float = 5.0,
        walk_timeout_s: float = 30.0,
        resolution: str = "320x240",
        head_speed: float = 0.3,
        stand: bool = True,
        fps: int = 5,
        settle_s: float | None = None,
        services: tuple[str, ...] = ("ALMotion", "ALVideoDevice", "ALMemory", "ALRobotPosture"),
    ) -> None:
        self.url = normalize_url(url)
        self.name = name or self.url
        self.camera_spec = camera_spec(resolution)
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise InputError(f"timeout: must be positive seconds, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self.walk_timeout_s = float(walk_timeout_s)
        self.head_speed = float(head_speed)
        # A real camera streams at ``fps``: the frame served just after a motion may be older than
        # the motion's end. Pictures wait this long after a motion (0 for a virtual NAO, whose
        # camera renders on demand).
        if settle_s is not None and not (
            is_real(settle_s) and 0.0 <= settle_s <= MAX_SETTLE_S  # (NaN fails)
        ):
            # inf ended the first picture in an OverflowError's traceback (time.sleep)
            raise InputError(
                f"settle: must be 0 to {MAX_SETTLE_S:g} seconds after a motion, got {settle_s!r}"
            )
        self.settle_s = 1.0 / max(int(fps), 1) + 0.1 if settle_s is None else float(settle_s)
        self._moved_at = 0.0
        self._closed = False
        self._silent: str | None = None  # the call it did not answer, once it did not
        self._stop_sent = False  # ... and whether a stop was sent since
        self._commanded = False  # whether a call of ``_COMMANDS`` was sent
        self._handle: str | None = None
        self._services: dict[str, Any] = {}
        qi = _quiet_qi()
        self._qi = qi
        self._session = qi.Session()
        try:
            try:
                self._wait(self._session.connect(self.url, _async=True), "connect", self.timeout_s)
            except NaoqiError as exc:
                # libqi's own words ("Connect error: 111: Connection refused"), and what to check
                raise NaoqiError(
                    self.name,
                    "connect",
                    f"{exc.why} (is the NAO on, and NAOqi running there on port "
                    f"{self.url.rsplit(':', 1)[-1]}?)",
                ) from None
            for service in services:
                self._services[service] = self._wait(
                    self._session.service(service, _async=True), f"service {service}"
                )
            if stand:
                self.stand()
            self._handle = self._call(
                "ALVideoDevice",
                "subscribeCamera",
                "fleetform",
                TOP_CAMERA,
                _RESOLUTION_ID[resolution],
                K_BGR,
                int(fps),
            )
            if not self._handle:  # ("an empty string if an error occurred": six at most)
                raise NaoqiError(
                    self.name,
                    "ALVideoDevice.subscribeCamera",
                    "refused (the camera has too many subscribers: restart NAOqi)",
                )
            self._adopt_camera()
        except BaseException:
            if self._commanded:
                self._stop_on_the_way_out()
            self._disconnect()
            raise
        with _OPEN_LOCK:
            _OPEN.add(self)

    def stand(self) -> None:
        """Wake the robot and stand it in StandInit, ready to walk (``moveInit``), its
        autonomous head movements off first (``quiet_autonomy``)."""
        self.quiet_autonomy()
        self._call("ALMotion", "wakeUp", timeout_s=30.0)
        stood = self._call("ALRobotPosture", "goToPosture", "StandInit", 0.5, timeout_s=30.0)
        if stood is False:
            raise NaoqiError(self.name, "ALRobotPosture.goToPosture", "StandInit not reached")
        self._call("ALMotion", "moveInit", timeout_s=30.0)

    def identity(self) -> str:
        """What names this NAO whatever address reached it: its ALMotion service's machine,
        process and session as NAOqi's service directory lists them (an IP address and a host
        name of one NAO give the same; two virtual NAOs of one server differ by their session),
        else, when the directory does not say, the address as the network resolves it. A read:
        the robot is not commanded."""
        try:
            infos = self._wait(self._session.services(_async=True), "services")
        except NaoqiError as exc:
            log.debug("%s", exc)
            infos = []
        for info in infos or []:
            try:
                if info["name"] == "ALMotion" and info["machineId"]:
                    return f"naoqi {info['machineId']} {info['processId']} {info['sessionId']}"
            except (KeyError, TypeError):
                continue
        host, port = resolve_url(self.url)
        return f"address {host} {port}"

    # -- calls ----------------------------------------------------------------------------------
    def _wait(self, future: Any, call: str, timeout_s: float | None = None) -> Any:
        """The future's value within the timeout, waited for in 0.1 s slices so that Ctrl-C
        (and a signal turned into SystemExit) interrupts it; a call given up is cancelled."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        try:
            return wait_future(self._qi, future, timeout)
        except TimeoutError:
            why = f"no answer within {timeout:g} s"
            if self._silent is None:  # (the first call left unanswered is named)
                self._silent = f"{call}: {why}"
            if call == "ALMotion.stopMove":
                self._stop_sent = True  # a stop it did not answer is the one stop
            raise NaoqiError(self.name, call, why) from None
        except RuntimeError as exc:
            raise NaoqiError(self.name, call, str(exc).strip() or "failed") from None

    def _call(self, service: str, method: str, *args: Any, timeout_s: float | None = None) -> Any:
        """``service.method(*args)`` with the timeout; NaoqiError on any failure."""
        if self._closed:
            raise NaoqiError(self.name, f"{service}.{method}", "the robot was closed")
        if self._silent is not None:
            # one stop is still sent: a robot that stalled may be walking yet
            if (service, method) != ("ALMotion", "stopMove") or self._stop_sent:
                raise NaoqiError(
                    self.name, f"{service}.{method}", f"not answering ({self._silent})"
                )
            self._stop_sent = True
        svc = self._services.get(service)
        if svc is None:
            svc = self._wait(self._session.service(service, _async=True), f"service {service}")
            self._services[service] = svc
        if (service, method) in _COMMANDS:
            self._commanded = True  # (before the call: one that times out may still be done)
        call = f"{service}.{method}"
        for last in ((service, method) not in _ASKED_AGAIN, True):
            try:
                future = getattr(svc, method)(*args, _async=True)
            except (AttributeError, RuntimeError) as exc:
                raise NaoqiError(self.name, call, str(exc) or "failed") from None
            try:
                return self._wait(future, call, timeout_s)
            except NaoqiError as exc:
                if last or self._silent != f"{call}: {exc.why}":
                    raise  # an answer that was an error, or the second time without one
                log.warning("%s; asking once more", exc)
                self._silent = None
        raise AssertionError("unreachable")  # the second time returns or raises

    # -- Robot protocol -------------------------------------------------------------------------
    @property
    def camera(self) -> CameraSpec:
        return self.camera_spec

    @property
    def head_yaw(self) -> float:
        """HeadYaw from the joint's sensor, degrees, positive to the left."""
        angles = self._call("ALMotion", "getAngles", "HeadYaw", True)
        return math.degrees(float(angles[0]))

    def quiet_autonomy(self) -> None:
        """Switch off what moves a NAO's head by itself: Autonomous Life's BasicAwareness (it
        tracks faces and sounds with the head) and BackgroundMovement, and the body's breathing
        (up to 5 degrees on the head). On, they turned the head between ``setAngles`` and the
        picture, and every bearing and compass picture taken then was off. Best effort: a robot
        without ALAutonomousLife (NAOqi 1.x) is left as it is, and a call that fails is a
        warning, not the mission's end."""
        try:  # (kept for the calls below, as the services asked for at connection are)
            self._services["ALAutonomousLife"] = self._wait(
                self._session.service("ALAutonomousLife", _async=True), "service ALAutonomousLife"
            )
        except NaoqiError as exc:
            log.info("robot %s: no ALAutonomousLife (%s): nothing to switch off", self.name, exc)
            return
        calls = [
            ("ALAutonomousLife", "setAutonomousAbilityEnabled", ability, False)
            for ability in ("BasicAwareness", "BackgroundMovement")
        ]
        for service, method, *args in [*calls, ("ALMotion", "setBreathEnabled", "Body", False)]:
            try:
                self._call(service, method, *args)
            except NaoqiError as exc:
                log.warning("robot %s: could not switch it off: %s", self.name, exc)

    def _adopt_camera(self) -> None:
        """Take the camera's field of view from its first picture (``getImageRemote``'s angles,
        items 8-11): a camera of another field of view than the 60.9 degrees across the bases
        were made with (NAO V6's is documented at 56.3) put every rotation the compass measured,
        and every bearing, 10 % off. A picture
        without the angles (or with angles no camera has) leaves ``camera_spec`` as it is."""
        image = self._frame()
        if image is None:
            return
        spec = camera_from_image(image, self.camera_spec)
        if spec != self.camera_spec:
            log.warning(
                "robot %s: its camera sees %.1f x %.1f degrees, not the %.1f x %.1f assumed "
                "before its first picture: bearings and the compass use its own; distances are "
                "taken to the camera the M-base was made with by the ratio of the focal lengths "
                "(bases made with this camera, --mbase and --dbase, are better)",
                self.name,
                spec.hfov_deg,
                spec.vfov_deg,
                self.camera_spec.hfov_deg,
                self.camera_spec.vfov_deg,
            )
            self.camera_spec = spec

    def capture(self) -> NDArray[np.uint8]:
        """One picture from the top camera: (H, W, 3) uint8 BGR (kBGR)."""
        wait = self._moved_at + self.settle_s - time.monotonic()
        if wait > 0.0:
            time.sleep(wait)
        return _image_from_naoqi(self._frame(), self.name, self.camera_spec)

    def _frame(self) -> Any:
        """``getImageRemote``'s answer, asked again while there is no frame yet (just after
        subscribing) for up to the timeout, then released; None if none came."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            image = self._call("ALVideoDevice", "getImageRemote", self._handle)
            if image is not None or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        self._call("ALVideoDevice", "releaseImage", self._handle)
        return image

    def set_head_yaw(self, deg: float, *, strict: bool = False) -> None:
        """Turn the head to ``deg`` (clamped to +-119.5 unless ``strict``) and wait until it is
        there (``setAngles`` does not wait): within 1 degree, or the timeout."""
        yaw = check_head_yaw(deg, strict=strict)
        self._call("ALMotion", "setAngles", "HeadYaw", math.radians(yaw), self.head_speed)
        deadline = time.monotonic() + self.timeout_s
        last, still_since = self.head_yaw, time.monotonic()
        while abs(last - yaw) > 1.0:
            # A joint may settle a little short (at its mechanical stop, +-119.5 degrees, or by
            # its controller's steady error): a head that stopped within _HEAD_SETTLED_DEG is
            # there, and the bearings use the yaw it reads, not the one asked for.
            if abs(last - yaw) <= _HEAD_SETTLED_DEG and time.monotonic() - still_since >= 0.3:
                log.debug("robot %s: head at %+.2f deg for %+.1f", self.name, last, yaw)
                break
            if time.monotonic() > deadline:
                raise NaoqiError(
                    self.name,
                    "ALMotion.setAngles",
                    f"the head did not reach {yaw:+.1f} deg within {self.timeout_s:g} s "
                    f"(it is at {last:+.1f})",
                )
            time.sleep(0.02)
            now = self.head_yaw
            if abs(now - last) > 0.05:
                still_since = time.monotonic()
            last = now
        self._moved_at = time.monotonic()

    def rotate(self, deg: float) -> None:
        """Turn in place by ``deg`` (``moveTo(0, 0, theta)``, which returns when done)."""
        if not math.isfinite(deg):
            raise InputError(f"rotate: angle {deg!r} is not a finite number of degrees")
        try:
            done = self._call(
                "ALMotion", "moveTo", 0.0, 0.0, math.radians(deg), timeout_s=self.walk_timeout_s
            )
        finally:
            self._moved_at = time.monotonic()
        if done is False:  # (NAOqi 2.5 and later: refused or interrupted; earlier ones say None)
            raise NaoqiError(
                self.name,
                "ALMotion.moveTo",
                f"the turn by {deg:+.1f} deg was refused or interrupted (NAOqi's walk protection: "
                "is the robot standing, its stiffness on, its feet on the floor?)",
            )

    def walk(self, m: float) -> WalkResult:
        """Walk ``m`` metres straight ahead (``moveTo(m, 0, 0)``). The odometry
        (``getRobotPosition(True)``) before and after says how far it went: a move NAOqi
        reports as not done (False, NAOqi 2.5 and later), or one that fell short by more than
        ``walk_tolerance`` (NAOqi 2.1's moveTo returns nothing), was stopped."""
        if not math.isfinite(m):
            raise InputError(f"walk: distance {m!r} is not a finite number of metres")
        if m == 0.0:
            return WalkResult(commanded_m=0.0, walked_m=0.0, blocked=False)
        before = self._call("ALMotion", "getRobotPosition", True)
        try:
            done = self._call(
                "ALMotion",
                "moveTo",
                float(m),
                0.0,
                0.0,
                timeout_s=self.timeout_s + self.walk_timeout_s * abs(m),
            )
        finally:
            self._moved_at = time.monotonic()
        after = self._call("ALMotion", "getRobotPosition", True)
        walked = math.hypot(float(after[0]) - float(before[0]), float(after[1]) - float(before[1]))
        short = walked < abs(m) - max(0.05, 0.25 * abs(m))
        blocked = done is False or short
        return WalkResult(
            commanded_m=float(m),
            walked_m=math.copysign(walked if blocked else abs(m), m),
            blocked=blocked,
        )

    def imu_yaw(self) -> float:
        """The inertial unit's yaw (ALMemory AngleZ), degrees counter-clockwise."""
        return math.degrees(float(self._call("ALMemory", "getData", IMU_YAW_KEY)))

    def is_virtual(self) -> bool:
        """True for a virtual NAO (it offers ``FleetformTruth``, which a real NAO has not)."""
        try:
            self._call("FleetformTruth", "clock")
        except NaoqiError:
            return False
        return True

    def true_pose(self) -> list[float]:
        """A virtual NAO's true pose: x, y metres (world frame), theta radians. Tests and
        figures only; NaoqiError on a real NAO."""
        return [float(v) for v in self._call("FleetformTruth", "truePose")]

    def fleet_true_poses(self) -> NDArray[np.float64]:
        """A virtual NAO's world: every robot's true pose, (N, 3) x, y metres and theta radians
        (robot k of the world in row k). Tests and figures only; NaoqiError on a real NAO."""
        flat = np.asarray(self._call("FleetformTruth", "fleetPoses"), dtype=np.float64)
        return flat.reshape(-1, 3)

    def sim_clock(self) -> float:
        """A virtual NAO's simulated clock, seconds (NaoqiError on a real NAO)."""
        return float(self._call("FleetformTruth", "clock"))

    def stop(self) -> None:
        """Stop walking (``stopMove``)."""
        self._call("ALMotion", "stopMove")

    def rest(self) -> None:
        """Sit down and relax the motors (``rest``)."""
        self._call("ALMotion", "rest", timeout_s=30.0)

    @property
    def commanded(self) -> bool:
        """True once this connection sent the robot a command (``_COMMANDS``): closing it stops
        the robot then, and only then."""
        return self._commanded

    def close(self) -> None:
        """Stop walking (when this connection commanded the robot), release the camera and the
        connection (idempotent; never raises)."""
        if self._closed:
            return
        if self._commanded:
            self._stop_on_the_way_out()
        if self._handle is not None:
            try:
                self._call(
                    "ALVideoDevice", "unsubscribe", self._handle, timeout_s=min(self.timeout_s, 2.0)
                )
            except FleetformError as exc:
                log.debug("%s", exc)
        self._disconnect()

    def _stop_on_the_way_out(self) -> None:
        try:
            self._call("ALMotion", "stopMove", timeout_s=min(self.timeout_s, 2.0))
        except FleetformError as exc:
            log.debug("%s", exc)  # a lost robot: the mission has said so already

    def _disconnect(self) -> None:
        self._closed = True
        with _OPEN_LOCK:
            _OPEN.discard(self)
        try:
            self._session.close()
        except Exception:  # noqa: BLE001 - closing a dead connection
            pass

    def __enter__(self) -> NaoqiRobot:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"NaoqiRobot({self.url!r}, closed={self._closed})"


def wait_future(qi: Any, future: Any, timeout_s: float) -> Any:
    """A qi future's value within ``timeout_s``, waited for in 0.1 s slices so that Ctrl-C (and
    a signal turned into SystemExit) interrupts it. TimeoutError when it does not come in time,
    qi's RuntimeError when the call failed; a call given up on is cancelled."""
    deadline = time.monotonic() + timeout_s
    running = qi.FutureState.Running
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise TimeoutError(f"no answer within {timeout_s:g} s")
            if future.wait(max(1, int(min(left, 0.1) * 1000))) != running:
                return future.value()
    except BaseException:
        _cancel(future)
        raise


def _cancel(future: Any) -> None:
    try:
        future.cancel()
    except Exception:  # noqa: BLE001 - a future that cannot be cancelled any more
        pass


def camera_from_image(image: Any, spec: CameraSpec) -> CameraSpec:
    """``spec`` with the fields of view a ``getImageRemote`` answer gives (items 8-11: the
    image's left, top, right and bottom angles, radians), when they differ from its own by more
    than a tenth of a degree; ``spec`` itself when the answer has no such angles, or angles no
    NAO camera has (a field of view outside 20-120 degrees across)."""
    if not isinstance(image, list | tuple) or len(image) < 12:
        return spec
    try:
        left, top, right, bottom = (float(v) for v in image[8:12])
    except (TypeError, ValueError):
        return spec
    hfov, vfov = math.degrees(abs(left - right)), math.degrees(abs(top - bottom))
    if not (20.0 <= hfov <= 120.0 and 15.0 <= vfov <= 100.0):
        return spec
    if abs(hfov - spec.hfov_deg) <= 0.1 and abs(vfov - spec.vfov_deg) <= 0.1:
        return spec
    return dataclasses.replace(spec, hfov_deg=round(hfov, 3), vfov_deg=round(vfov, 3))


def _image_from_naoqi(image: Any, robot: str, spec: CameraSpec) -> NDArray[np.uint8]:
    """getImageRemote's list (width, height, layers, colour space, s, us, bytes, ...) as BGR."""
    call = "ALVideoDevice.getImageRemote"
    if not isinstance(image, list | tuple) or len(image) < 7:
        raise NaoqiError(robot, call, "no image (the camera returned nothing)")
    width, height, layers, space, data = image[0], image[1], image[2], image[3], image[6]
    if isinstance(data, str):
        raise NaoqiError(robot, call, "the image came as text, not bytes")
    buf = bytes(data)
    if (int(width), int(height)) != (spec.width, spec.height) or int(layers) != 3:
        raise NaoqiError(
            robot, call, f"{width}x{height}x{layers} image, expected {spec.width}x{spec.height}x3"
        )
    if int(space) != K_BGR:
        raise NaoqiError(robot, call, f"colour space {space}, expected kBGR ({K_BGR})")
    if len(buf) != spec.width * spec.height * 3:
        raise NaoqiError(robot, call, f"{len(buf)} bytes for a {width}x{height}x3 image")
    return np.frombuffer(buf, dtype=np.uint8).reshape(spec.height, spec.width, 3).copy()


def resolve_url(url: str) -> tuple[str, int]:
    """``tcp://HOST:PORT``'s address as the network reaches it (``localhost`` and
    ``127.0.0.1`` are one robot), or the host as written when it does not resolve."""
    import socket

    rest = normalize_url(url).split("://", 1)[1]
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    try:
        infos = socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM)
    except (OSError, UnicodeError):
        return host, int(port)
    return sorted(str(info[4][0]) for info in infos)[0], int(port)


def stop_all() -> int:
    """Tell every NAO this process commanded (and holds still) to stop walking; returns how
    many were reached."""
    with _OPEN_LOCK:
        robots = [r for r in _OPEN if r.commanded]
    reached = 0
    for robot in robots:
        try:
            robot._call("ALMotion", "stopMove", timeout_s=1.0)
            reached += 1
        except FleetformError as exc:
            log.warning("%s", exc)
    return reached


atexit.register(stop_all)
