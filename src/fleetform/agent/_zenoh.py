"""The fleet's messages over Zenoh: one agent's bus, its peers' states and their liveliness.

Key expressions, under ``fleetform/<fleet>/``:

    reports/<id>, rescans/<id>, plan-digest/<id>   the mission's bus topics (``fleetform.mission``):
                                    a robot's report, its searches made again, its plan's digest
    state/<id>                      how far the agent has come (``fleetform.mission.AgentFleet``)
    alive/<id>                      its liveliness token: present while the agent lives
    member/<id>/<zid>               a second token, naming the agent's Zenoh session: two agents
                                    started with the same id see each other (Zenoh merges
                                    their ``alive/<id>``) and leave, naming the id
    roster/<id>/<size>              a third, once the agent knows the fleet's size (its
                                    ``--robots``, or what its ``--discover`` found): agents
                                    started with different sizes name each other and leave
    robot/<id>/<digest>             a fourth, before it: a digest of the identity of the NAO
                                    the agent drives (``NaoqiRobot.identity``): agents given
                                    one NAO name each other and leave

Every message is UTF-8 JSON: ``{"id", "kind", "epoch", "index", "payload"}`` for the bus (the
``epoch`` counts the topic's clears, from ``attempt`` x 10,000 when the fleet begins its mission
again after a robot rejoined, ``index`` the sender's messages since: duplicates and
reordering are harmless), ``{"id", "kind": "state", "state"}`` for a state. Each agent answers
queries on its own keys with what it published, so a message lost (or published before a late
agent listened) is fetched again: a receiver that waits asks the missing senders after 0.25 s,
then every 0.5 s, then every 1 s.
A message from an id outside the roster, or whose ``id`` is not its key's, is refused and logged.

Faults for tests and demos: ``drop`` loses that fraction of outgoing messages (puts and query
replies), ``delay_s`` delays each put by up to that long (so they also arrive out of order), at
most ``MAX_DELAY_S``. A delayed put is no lost message (an agent that waits asks for it again),
but a closing agent sends its delayed puts first, and the agents wait only 10 s for each other at
the mission's end.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections import Counter
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from fleetform._io import DuplicateKeyError, unique_keys
from fleetform._text import install_hint
from fleetform.errors import FleetformError, InputError
from fleetform.mission import Message

__all__ = [
    "MAX_DELAY_S",
    "ZenohLink",
    "check_endpoint",
    "check_member",
    "check_reachable",
    "zenoh_config",
]

log = logging.getLogger(__name__)

#: The longest ``delay_s`` (seconds, ``--delay``'s bound): well within the 10 s the agents wait
#: for each other at the end (an ending agent sends its delayed puts first: it leaves up to this
#: much later).
MAX_DELAY_S = 5.0

_ASK_EVERY_S = 0.25


def require_zenoh() -> Any:
    """``zenoh`` (eclipse-zenoh), or InputError saying how to install it."""
    try:
        import zenoh
    except ImportError:
        raise InputError(
            "the agents need eclipse-zenoh (and qi for their robots): " + install_hint("agent")
        ) from None
    return zenoh


#: The largest fleet of agents: the localization is measured up to 10,000 robots (issue 17).
MAX_ROSTER = 10_000


def check_member(fleet: str, me: int | None, size: int | None) -> None:
    """InputError for a fleet name that is not one key chunk (letters, digits, '-', '_') or an
    id outside the roster 0 .. size - 1 (``size`` None: not known yet)."""
    if not fleet or not all(c.isalnum() or c in "-_" for c in fleet):
        raise InputError(f"--fleet {fleet!r}: letters, digits, '-' and '_' only")
    if size is not None and size > MAX_ROSTER:
        # (10**20 was taken, and the agent waited its whole --join-timeout for them)
        raise InputError(
            f"--robots {size}: at most {MAX_ROSTER:,} agents (the sound identification's "
            "measured reach)"
        )
    if size is not None and (size < 1 or (me is not None and not 0 <= me < size)):
        raise InputError(f"--id {me}: the roster is 0..{size - 1}")


def _zenoh_why(exc: Exception) -> str:
    """Zenoh's error without its wrapping (``Json5Err(Message { msg: "..." ...})``) and without
    where in its own sources it failed (`` at /root/.cargo/....rs:61.``, nested too): what the
    user can act on."""
    text = str(exc)
    found = re.search(r'msg: "(.*?)"', text)
    why = found.group(1) if found else text
    why = re.sub(r"\s+at /\S+?\.rs:\d+(:\d+)?\.?", "", why)
    return " ".join(why.split())


# Zenoh's link protocols whose address is HOST:PORT (the others, a Unix socket or a serial
# line, are left to Zenoh).
_HOST_PORT = ("tcp", "udp", "tls", "quic", "ws")


def check_endpoint(option: str, endpoint: str) -> None:
    """InputError for a ``--listen`` or ``--connect`` endpoint Zenoh would take and never reach:
    a tcp, udp, tls, quic or ws endpoint without a host, without a port, or with a port outside
    1..65535 (0, any free port, only to listen on). Zenoh itself refuses what is not
    PROTOCOL/ADDRESS at all. A URL (``tcp://HOST:PORT``, NAOqi's form) is refused too: Zenoh
    would fail on it only once the session opens."""
    scheme, url, after = endpoint.partition("://")
    if url:
        raise InputError(
            f"{option} {endpoint}: Zenoh's form is PROTOCOL/HOST:PORT, without '//' "
            f"({scheme}/{after}; tcp://HOST:PORT is a NAOqi --robot's form)"
        )
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in _HOST_PORT:
        return
    address = rest.split("?", 1)[0].split("#", 1)[0]
    form = f"an endpoint is {proto}/HOST:PORT, e.g. {proto}/192.168.1.21:7447"
    if address.startswith("["):  # [IPv6]:PORT
        host, _, tail = address[1:].partition("]")
        port = tail[1:] if tail.startswith(":") else None
    else:
        host, colon, port_text = address.rpartition(":")
        port = port_text if colon else None
        if not colon:
            host = address
    if not host:
        raise InputError(f"{option} {endpoint}: no host ({form})")
    if port is None or port == "":
        raise InputError(f"{option} {endpoint}: no port ({form})")
    low = 0 if option == "--listen" else 1
    if not port.isdigit() or not low <= int(port) <= 65535:
        raise InputError(f"{option} {endpoint}: port {port!r} is not within {low}..65535 ({form})")


def check_reachable(config: Any) -> None:
    """InputError for a configuration that listens nowhere, connects nowhere and does not
    scout (multicast scouting is off unless a ``--zenoh`` file turns it on): such an agent
    would wait its whole join timeout for agents it cannot meet."""
    if _endpoints(config, "listen") or _endpoints(config, "connect"):
        return
    try:
        scouting = json.loads(config.get_json("scouting/multicast/enabled"))
    except Exception:  # noqa: BLE001 - not a Zenoh configuration: nothing to say
        return
    if scouting is False:
        raise InputError(
            "give --listen ENDPOINT or --connect ENDPOINT (or a --zenoh file with endpoints or "
            "scouting): this agent would listen nowhere and connect nowhere, and meet no other"
        )


def zenoh_config(
    path: Path | None = None,
    *,
    listen: Collection[str] = (),
    connect: Collection[str] = (),
) -> Any:
    """A Zenoh configuration: the file's (JSON5; TLS, access control, routers), else a peer with
    multicast scouting off; ``listen`` and ``connect`` endpoints replace the file's when given.

    Raises InputError for a file that cannot be read or is not a Zenoh configuration, or when
    eclipse-zenoh is not installed.
    """
    zenoh = require_zenoh()

    if path is not None:
        _check_nesting(Path(path))
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError
            raise InputError(f"{path}: not a Zenoh configuration: {_zenoh_why(exc)}") from None
    else:
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", "[]")
    for option, key, endpoints in (
        ("--listen", "listen", listen),
        ("--connect", "connect", connect),
    ):
        if not endpoints:
            continue
        for ep in endpoints:
            check_endpoint(option, ep)
        try:
            config.insert_json5(f"{key}/endpoints", json.dumps(list(endpoints)))
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError
            shown = ", ".join(endpoints)
            raise InputError(f"{option} {shown}: {_zenoh_why(exc)}") from None
    return config


#: A Zenoh configuration nested deeper than this is refused before Zenoh reads it: its JSON5
#: parser recurses without a limit, and 100,000 nested lists crashed the agent (SIGSEGV, a Rust
#: stack overflow) where every other fleetform file is refused in one line. Zenoh's own
#: configurations nest 5-6 levels.
MAX_CONFIG_DEPTH = 64


def _check_nesting(path: Path) -> None:
    """InputError when the JSON5 text of ``path`` nests brackets deeper than MAX_CONFIG_DEPTH
    (strings and comments skipped); a file that cannot be read is left to Zenoh's message."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return
    # strings and comments out, then the running count of the brackets left
    bare = _JSON5_NOISE.sub("", text)
    steps = np.frombuffer(bare.encode("ascii", "replace"), dtype=np.uint8)
    opens = np.isin(steps, np.frombuffer(b"[{", dtype=np.uint8)).astype(np.int64)
    closes = np.isin(steps, np.frombuffer(b"]}", dtype=np.uint8)).astype(np.int64)
    deepest = int(np.cumsum(opens - closes).max(initial=0))
    if deepest > MAX_CONFIG_DEPTH:
        raise InputError(
            f"{path}: not a Zenoh configuration: nested {deepest} levels deep, more than "
            f"{MAX_CONFIG_DEPTH} (Zenoh's own nest 5-6)"
        )


#: JSON5's strings (either quote, escapes inside) and comments, which may hold brackets.
_JSON5_NOISE = re.compile(r'"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'|//[^\n]*|/\*.*?\*/', re.S)


class ZenohLink:
    """One agent's side of the fleet over a Zenoh session: a ``fleetform.mission.Bus`` and the
    ``Peers`` of ``fleetform.mission.AgentFleet``.

    Parameters
    ----------
    fleet : the fleet's name (a key expression chunk: letters, digits, '-', '_').
    me : this agent's id; None for an observer (``fleetform fleet up``'s display), which
        publishes nothing.
    size : the roster: ids 0 .. size - 1.
    config : a Zenoh configuration (``zenoh_config``).
    drop, delay_s, seed : faults (module docstring); the seed makes the drops repeatable;
        ``delay_s`` at most ``MAX_DELAY_S``.
    wait_s : how long ``receive`` waits for the messages it expects.

    Attributes
    ----------
    sent_by_kind : Counter of messages sent per kind (what reached the network: drops
        excluded); ``bytes_by_kind`` the same in bytes; ``sent_messages`` and ``sent_bytes`` their
        totals; ``dropped`` messages lost on purpose; ``refused`` messages refused (outside the
        roster, or a wrong id).
    """

    def __init__(
        self,
        fleet: str,
        me: int | None,
        size: int,
        config: Any,
        *,
        drop: float = 0.0,
        delay_s: float = 0.0,
        seed: int = 0,
        wait_s: float = 60.0,
    ) -> None:
        import zenoh

        check_member(fleet, me, size)
        if not 0.0 <= drop < 1.0 or not 0.0 <= delay_s <= MAX_DELAY_S:
            raise InputError(f"drop must be within [0, 1) and delay within [0, {MAX_DELAY_S:g}] s")
        self.fleet = fleet
        self.me = -1 if me is None else int(me)
        self.size = int(size)
        self.prefix = f"fleetform/{fleet}"
        self.drop = float(drop)
        self.delay_s = float(delay_s)
        self.wait_s = float(wait_s)
        # Puts (the main thread) and replies (Zenoh's threads) draw from their own generators, so
        # that a seed repeats the puts' drops whatever the threads' timing.
        self._rng = np.random.default_rng([seed, 0 if me is None else me + 1])
        self._reply_rng = np.random.default_rng([seed, 0 if me is None else me + 1, 1])
        self._cond = threading.Condition()
        # (kind, sender) -> {(epoch, index): payload}
        self._inbox: dict[tuple[str, int], dict[tuple[int, int], dict[str, Any]]] = {}
        self._epoch: Counter[str] = Counter()
        self._epoch_base = 0
        self.attempt = 0
        self.ever_died: set[int] = set()
        self._mine: dict[str, list[tuple[int, int, bytes]]] = {}  # kind -> (epoch, index, data)
        self._state: bytes | None = None
        self._states: dict[int, dict[str, Any]] = {}
        self._alive: set[int] = set()
        self._members: dict[int, set[str]] = {}  # id -> the Zenoh sessions with its token
        self._sizes: dict[int, set[int]] = {}  # id -> the fleet sizes its agent(s) announced
        self._size_token: Any = None
        # id -> every settings its agent(s) announced, encoded, gone since or not
        self._settings_ever: dict[int, set[str]] = {}
        self.left: dict[int, str] = {}  # id -> why its agent left before the fleet gathered
        self._settings_token: Any = None
        self._robots: dict[int, set[str]] = {}  # id -> the robot digests its agent(s) announced
        self._robot_token: Any = None
        self.robot_url: str | None = None
        self.ever_shared: set[int] = set()  # ids seen driving a robot another id drives
        self._robots_ever: dict[int, set[str]] = {}  # the robot digests each id ever announced
        self._sessions_seen: set[str] = set()  # the other agents' Zenoh sessions ever seen
        self.ever_duplicated: set[int] = set()
        self._death_callbacks: list[Callable[[int], None]] = []
        self.sent_by_kind: Counter[str] = Counter()
        self.bytes_by_kind: Counter[str] = Counter()
        self.dropped = 0
        self.refused = 0
        self._timers: list[threading.Timer] = []
        self._closed = False
        self.connect = _endpoints(config, "connect")
        try:
            self.session = zenoh.open(config)
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError
            listen = _endpoints(config, "listen")
            where = f" (--listen {', '.join(listen)})" if listen else ""
            raise FleetformError(
                f"zenoh: cannot open a session{where}: {_zenoh_why(exc)}"
            ) from None
        try:
            self._zid = str(self.session.info.zid())
            self._sub = self.session.declare_subscriber(f"{self.prefix}/**", self._on_sample)
            self._live_sub = self.session.liveliness().declare_subscriber(
                f"{self.prefix}/alive/*", self._on_liveliness, history=True
            )
            self._member_sub = self.session.liveliness().declare_subscriber(
                f"{self.prefix}/member/*/*", self._on_member, history=True
            )
            self._roster_sub = self.session.liveliness().declare_subscriber(
                f"{self.prefix}/roster/*/*", self._on_roster, history=True
            )
            self._robot_sub = self.session.liveliness().declare_subscriber(
                f"{self.prefix}/robot/*/*", self._on_robot, history=True
            )
            self._settings_sub = self.session.liveliness().declare_subscriber(
                f"{self.prefix}/settings/*/*", self._on_settings, history=True
            )
            self._token = None
            self._queryable = None
            if me is not None:
                self._queryable = self.session.declare_queryable(
                    f"{self.prefix}/*/{self.me}", self._on_query
                )
                zid = self._zid
                self._member_token = self.session.liveliness().declare_token(
                    f"{self.prefix}/member/{self.me}/{zid}"
                )
                self._token = self.session.liveliness().declare_token(
                    f"{self.prefix}/alive/{self.me}"
                )
                with self._cond:
                    self._alive.add(self.me)
                    self._members.setdefault(self.me, set()).add(zid)
        except BaseException:
            self.session.close()
            raise

    def agents_seen(self) -> int:
        """How many other agents' Zenoh sessions this one has seen (their ``member`` tokens), now
        or earlier: a twin that left was reached all the same."""
        with self._cond:
            return len(self._sessions_seen)

    def peers(self) -> int:
        """How many Zenoh peers (and routers) this session is connected to now."""
        try:
            info = self.session.info
            return len(list(info.peers_zid())) + len(list(info.routers_zid()))
        except Exception as exc:  # noqa: BLE001 - a session closing
            log.debug("zenoh info: %s", exc)
            return 0

    @property
    def sent_messages(self) -> int:
        return sum(self.sent_by_kind.values())

    @property
    def sent_bytes(self) -> int:
        return sum(self.bytes_by_kind.values())

    # -- sending --------------------------------------------------------------------------------
    def _count(self, kind: str, size: int, *, dropped: bool = False) -> None:
        with self._cond:
            if dropped:
                self.dropped += 1
            else:
                self.sent_by_kind[kind] += 1
                self.bytes_by_kind[kind] += size

    def _send(self, kind: str, key: str, data: bytes) -> None:
        if self.drop and self._rng.random() < self.drop:
            self._count(kind, 0, dropped=True)
            return
        self._count(kind, len(data))
        if self.delay_s > 0.0:
            timer = threading.Timer(
                float(self._rng.uniform(0.0, self.delay_s)), self._put, (key, data)
            )
            timer.daemon = True
            self._timers = [t for t in self._timers if t.is_alive()] + [timer]
            timer.start()
        else:
            self._put(key, data)

    def _put(self, key: str, data: bytes) -> None:
        if self._closed:
            return
        try:
            self.session.put(key, data)
        except Exception as exc:  # noqa: BLE001 - a session closing under a delayed put
            log.debug("put %s: %s", key, exc)

    # -- the Bus --------------------------------------------------------------------------------
    @staticmethod
    def _kind(topic: str) -> str:
        return topic.rsplit("/", 1)[-1]

    def publish(self, topic: str, sender: int, payload: dict[str, Any]) -> None:
        if sender != self.me:
            raise InputError(f"bus: agent {self.me} cannot publish for robot {sender}")
        kind = self._kind(topic)
        epoch = self._current(kind)
        with self._cond:
            mine = self._mine.setdefault(kind, [])
            index = sum(1 for e, _i, _d in mine if e == epoch)
            try:
                data = json.dumps(
                    {
                        "id": self.me,
                        "kind": kind,
                        "epoch": epoch,
                        "index": index,
                        "payload": payload,
                    },
                    separators=(",", ":"),
                    allow_nan=False,
                ).encode()
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"bus: robot {sender}'s message on {topic} is not JSON: {exc}"
                ) from None
            mine.append((epoch, index, data))
            # Older epochs are not asked for any more.
            self._mine[kind] = [m for m in mine if m[0] >= epoch - 1]
            self._inbox.setdefault((kind, self.me), {})[(epoch, index)] = payload
            self._cond.notify_all()
        self._send(kind, f"{self.prefix}/{kind}/{self.me}", data)

    def receive(
        self, topic: str, receiver: int, *, expect: Mapping[int, int] | None = None
    ) -> list[Message]:
        """Every message of the topic's current epoch, by sender then in order; with ``expect``,
        waits (asking again every 0.25 s) until they are all in, their senders died, or
        ``wait_s`` passed."""
        kind = self._kind(topic)
        epoch = self._current(kind)
        deadline = time.monotonic() + self.wait_s
        asked, every = time.monotonic(), _ASK_EVERY_S
        while True:
            with self._cond:
                missing = [
                    s
                    for s, n in (expect or {}).items()
                    if s in self._alive or s == self.me
                    if sum(1 for e, _i in self._inbox.get((kind, s), {}) if e == epoch) < n
                ]
                if not missing or time.monotonic() > deadline:
                    out = []
                    for (k, s), msgs in sorted(self._inbox.items()):
                        if k != kind:
                            continue
                        for (e, _i), payload in sorted(msgs.items()):
                            if e == epoch:
                                out.append(Message(topic, s, payload))
                    return out
            now = time.monotonic()
            if now - asked > every:
                self._ask(kind, [s for s in missing if s != self.me])
                asked, every = now, min(2.0 * every, 1.0)
            self.wait(0.05)

    def clear(self, topic: str) -> None:
        """Begin the topic's next epoch (the messages before are not the current ones)."""
        with self._cond:
            self._epoch[self._kind(topic)] += 1

    def _current(self, kind: str) -> int:
        with self._cond:
            return self._epoch_base + self._epoch[kind]

    def new_attempt(self, attempt: int) -> None:
        """The fleet begins its mission again (a robot rejoined): every topic's epochs start
        anew from ``attempt`` x 10,000, so that nothing of an earlier attempt counts."""
        with self._cond:
            self.attempt = int(attempt)
            self._epoch_base = 10_000 * self.attempt
            self._epoch = Counter()

    # -- Peers ----------------------------------------------------------------------------------
    def set_state(self, state: dict[str, Any]) -> None:
        data = json.dumps(
            {"id": self.me, "kind": "state", "state": state}, separators=(",", ":")
        ).encode()
        with self._cond:
            self._state = data
        self._send("state", f"{self.prefix}/state/{self.me}", data)

    def states(self) -> dict[int, dict[str, Any]]:
        with self._cond:
            return dict(self._states)

    def alive(self) -> set[int]:
        with self._cond:
            return set(self._alive)

    def ask(self, ids: Collection[int]) -> None:
        self._ask("state", ids)

    def wait(self, timeout_s: float) -> None:
        with self._cond:
            self._cond.wait(timeout_s)

    def on_death(self, callback: Callable[[int], None]) -> None:
        self._death_callbacks.append(callback)

    def _ask(self, kind: str, ids: Collection[int]) -> None:
        import zenoh

        for j in ids:
            try:
                # Every reply carries the same key: consolidation would keep only the last.
                replies = self.session.get(
                    f"{self.prefix}/{kind}/{j}",
                    self._on_reply,
                    timeout=1.0,
                    consolidation=zenoh.ConsolidationMode.NONE,
                )
            except Exception as exc:  # noqa: BLE001 - a session closing
                log.debug("get %s/%s: %s", kind, j, exc)
                continue
            del replies
            self._count("query", 0)

    # -- receiving (Zenoh's threads) --------------------------------------------------------------
    def _on_reply(self, reply: Any) -> None:
        ok = getattr(reply, "ok", None)
        if ok is not None:
            self._take(str(ok.key_expr), ok.payload.to_bytes())

    def _on_sample(self, sample: Any) -> None:
        self._take(str(sample.key_expr), sample.payload.to_bytes())

    def _take(self, key: str, data: bytes) -> None:
        parts = key.split("/")
        if len(parts) != 4 or parts[2] == "alive":
            return
        kind, who = parts[2], parts[3]
        try:
            sender = int(who)
            msg = json.loads(data, object_pairs_hook=unique_keys)
        except DuplicateKeyError as exc:  # (JSON would keep the last: which one was meant?)
            self._refuse(key, str(exc))
            return
        except (ValueError, RecursionError):  # (a message nested 100,000 deep: RecursionError)
            self._refuse(key, "not a robot id or not JSON")
            return
        if not 0 <= sender < self.size:
            self._refuse(key, f"robot {sender} is not in the roster 0..{self.size - 1}")
            return
        if not isinstance(msg, dict) or msg.get("id") != sender or msg.get("kind") != kind:
            self._refuse(key, "its id or kind is not its key's")
            return
        if sender == self.me:
            return
        with self._cond:
            if kind == "left":
                self.left[sender] = str(msg.get("why", ""))[:500]
            elif kind == "state":
                state = msg.get("state")
                if isinstance(state, dict):
                    try:  # (every state kept has an order: the one kept compares below)
                        order = _order(state)
                    except (TypeError, ValueError, OverflowError):
                        self._refuse(key, "its state's attempt or seq is not a whole number")
                        return
                    old = self._states.get(sender)
                    if old is None or order >= _order(old):
                        self._states[sender] = state
            else:
                # (a KeyError or an OverflowError here ended in a traceback in Zenoh's callback,
                # and the message was not counted as refused)
                try:
                    at = (int(msg["epoch"]), int(msg["index"]))
                    payload = msg["payload"]
                except (KeyError, TypeError, ValueError, OverflowError):
                    self._refuse(key, "no epoch, index or payload")
                    return
                self._inbox.setdefault((kind, sender), {})[at] = payload
            self._cond.notify_all()

    def _refuse(self, key: str, why: str) -> None:
        self.refused += 1
        log.warning("refused a message on %s: %s", key, why)

    def _on_query(self, query: Any) -> None:
        kind = str(query.key_expr).split("/")[2]
        with self._cond:
            if kind == "state":
                answers = [] if self._state is None else [self._state]
            else:
                epoch = self._epoch_base + self._epoch[kind]
                answers = [d for e, _i, d in self._mine.get(kind, []) if e >= epoch - 1]
        key = f"{self.prefix}/{kind}/{self.me}"
        for data in answers:
            if self.drop and self._reply_rng.random() < self.drop:
                self._count("reply", 0, dropped=True)
                continue
            try:
                query.reply(key, data)
            except Exception as exc:  # noqa: BLE001 - the asker went away
                log.debug("reply %s: %s", key, exc)
                return
            self._count("reply", len(data))

    def _on_liveliness(self, sample: Any) -> None:
        import zenoh

        try:
            who = int(str(sample.key_expr).rsplit("/", 1)[-1])
        except ValueError:
            return
        if not 0 <= who < self.size:
            self._refuse(str(sample.key_expr), "a liveliness token outside the roster")
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(who)
                dead = False
            else:
                dead = who in self._alive
                self._alive.discard(who)
                if dead:
                    self.ever_died.add(who)
            self._cond.notify_all()
        if dead:
            for callback in self._death_callbacks:
                try:
                    callback(who)
                except Exception:  # noqa: BLE001 - a callback's fault is not the network's
                    log.exception("death callback")

    def _on_member(self, sample: Any) -> None:
        token = _token(sample, str)
        if token is not None:
            with self._cond:
                if token[2] and token[1] != self._zid:
                    self._sessions_seen.add(token[1])
                sessions = _tally(self._members, *token)
                if len(sessions) > 1:
                    self.ever_duplicated.add(token[0])
                self._cond.notify_all()

    def _on_robot(self, sample: Any) -> None:
        token = _token(sample, str)
        if token is not None:
            with self._cond:
                _tally(self._robots, *token)
                if token[2]:
                    self._robots_ever.setdefault(token[0], set()).add(token[1])
                for ids in self._sharing().values():
                    self.ever_shared |= ids
                self._cond.notify_all()

    def _sharing(self) -> dict[str, set[int]]:
        """The robot digests more than one id announced now, and those ids (under the lock)."""
        by_robot: dict[str, set[int]] = {}
        for who, digests in self._robots.items():
            for digest in digests:
                by_robot.setdefault(digest, set()).add(who)
        return {d: ids for d, ids in by_robot.items() if len(ids) > 1}

    def _on_roster(self, sample: Any) -> None:
        token = _token(sample, int)
        if token is not None:
            with self._cond:
                _tally(self._sizes, *token)
                self._cond.notify_all()

    def _on_settings(self, sample: Any) -> None:
        token = _token(sample, str)
        if token is not None and token[2]:  # (one that went is kept: see ``settings``)
            with self._cond:
                self._settings_ever.setdefault(token[0], set()).add(token[1])
                self._cond.notify_all()

    # -- membership -----------------------------------------------------------------------------
    def announce_settings(self, parts: dict[str, Any]) -> None:
        """Tell the others the settings this agent carries out the mission with (the mission's
        ``setting_parts``, in a liveliness token's key), so that agents started with other
        options find out as they gather, before any robot searches."""
        if self.me < 0 or self._settings_token is not None:
            return
        code = _encode(parts)
        with self._cond:
            self._settings_ever.setdefault(self.me, set()).add(code)
        self._settings_token = self.session.liveliness().declare_token(
            f"{self.prefix}/settings/{self.me}/{code}"
        )

    def settings(
        self, ids: Collection[int], wait_s: float
    ) -> dict[int, list[dict[str, Any] | None]]:
        """Every settings the agents ``ids`` announced since this link opened
        (``announce_settings``), those whose agents left since too (an agent that found out
        first and left took its token along: the one that had not yet looked then woke its
        robot and failed later); waited for ``wait_s`` seconds at most until each id has one;
        an empty list for an agent not heard."""
        deadline = time.monotonic() + wait_s
        with self._cond:
            while time.monotonic() < deadline and any(not self._settings_ever.get(j) for j in ids):
                self._cond.wait(max(0.0, min(0.05, deadline - time.monotonic())))
            codes = {j: sorted(self._settings_ever.get(j, ())) for j in ids}
        return {j: [_decode(c) for c in got] for j, got in codes.items()}

    def announce_size(self, size: int) -> None:
        """Tell the others the fleet's size this agent runs with (a liveliness token, gone with
        the agent), so that agents started with different sizes find each other out."""
        if self.me < 0 or self._size_token is not None:
            return
        with self._cond:
            self._sizes.setdefault(self.me, set()).add(int(size))
        self._size_token = self.session.liveliness().declare_token(
            f"{self.prefix}/roster/{self.me}/{int(size)}"
        )

    def announce_robot(self, identity: str, url: str) -> None:
        """Tell the others which NAO this agent drives (a liveliness token naming a digest of
        ``identity``, ``NaoqiRobot.identity``), so that agents given one robot find each other
        out; ``url`` is how this agent reached it (``robot_url``, for the message)."""
        import hashlib

        if self.me < 0 or self._robot_token is not None:
            return
        digest = hashlib.sha256(identity.encode()).hexdigest()[:32]
        self.robot_url = url
        with self._cond:
            self._robots.setdefault(self.me, set()).add(digest)
        self._robot_token = self.session.liveliness().declare_token(
            f"{self.prefix}/robot/{self.me}/{digest}"
        )

    def sharing_my_robot(self) -> list[int]:
        """The other ids whose agents announced the robot this agent drives, sorted: now or
        before (the first of two twins to find it out leaves, and its token with it)."""
        with self._cond:
            mine = set(self._robots.get(self.me, set()))
            return sorted(
                who
                for who, digests in self._robots_ever.items()
                if who != self.me and digests & mine
            )

    def sizes(self) -> dict[int, set[int]]:
        """The fleet sizes announced so far, by agent id (every id seen, in the roster or not)."""
        with self._cond:
            return {who: set(v) for who, v in self._sizes.items() if v}

    def duplicates(self) -> set[int]:
        """The ids that more than one agent holds now (each agent's ``member`` token names its
        Zenoh session)."""
        with self._cond:
            return {who for who, sessions in self._members.items() if len(sessions) > 1}

    def twinned(self) -> bool:
        """True when another agent holds this one's id now, or held it at any time since this
        link opened (a twin that found out first and left: its token went, and this one, which
        waited on, was left thinking it was the robot's one agent)."""
        with self._cond:
            return self.me in self.ever_duplicated or len(self._members.get(self.me, ())) > 1

    def _live_keys(self, expr: str) -> list[str]:
        """The keys of the liveliness tokens matching ``expr`` that every reachable session
        holds now (Zenoh's liveliness query, 2 s at most); none when the session is closing."""
        keys: list[str] = []
        try:
            for reply in self.session.liveliness().get(expr, timeout=2.0):
                ok = getattr(reply, "ok", None)
                if ok is not None:
                    keys.append(str(ok.key_expr))
        except Exception as exc:  # noqa: BLE001 - a session closing
            log.debug("liveliness get: %s", exc)
        return keys

    def other_fleets(self) -> dict[str, list[int]]:
        """The other fleets whose agents are on this Zenoh network now, and their robots
        (``_live_keys``). A --fleet typed otherwise ('Lab' for 'lab') left each half waiting for
        the other, with no word of it."""
        out: dict[str, set[int]] = {}
        for key in self._live_keys("fleetform/*/alive/*"):
            parts = key.split("/")
            if len(parts) == 4 and parts[1] != self.fleet and parts[3].isdigit():
                out.setdefault(parts[1], set()).add(int(parts[3]))
        return {name: sorted(ids) for name, ids in sorted(out.items())}

    def held_twice(self) -> bool:
        """True when another agent holds this one's id: asked of every session reachable now
        (Zenoh's liveliness query, 2 s at most), not only the tokens seen so far."""
        if self.me < 0:
            return False
        zids = {k.rsplit("/", 1)[-1] for k in self._live_keys(f"{self.prefix}/member/{self.me}/*")}
        with self._cond:
            zids |= self._members.get(self.me, set())
            if len(zids) > 1:
                self.ever_duplicated.add(self.me)
        return len(zids) > 1

    def wait_for(self, ids: Collection[int], timeout_s: float, *, sizes: bool = False) -> set[int]:
        """Wait until these agents are alive (with ``sizes``, and have announced the fleet's
        size: ``announce_size``); the ones still missing after ``timeout_s``, or at once when
        another agent holds this one's id or held it (``twinned``) or, with ``sizes``, when an
        agent announced another size than this one's (``other_sizes``) or when agents announced one
        robot, now or before (``ever_shared``; once this agent announced its robot, every agent's
        robot is waited for too)."""
        deadline = time.monotonic() + timeout_s
        mismatch_seen: float | None = None
        while True:
            alive = self.alive()
            missing = set(ids) - alive
            if sizes:
                known = self.sizes()
                missing |= {j for j in ids if j not in known}
                if self._robot_token is not None:
                    # (an agent announces its robot before its size: both are in)
                    with self._cond:
                        missing |= {j for j in ids if not self._robots.get(j)}
                    with self._cond:
                        if self.ever_shared:
                            # (those agents leave, the first to find out at once: the fleet
                            # cannot gather, and one that left is not waited for)
                            return missing
                if self.other_sizes():
                    # every live agent's size in (1 s at most), so that all of them are named
                    now = time.monotonic()
                    mismatch_seen = now if mismatch_seen is None else mismatch_seen
                    if alive <= set(known) or now > min(deadline, mismatch_seen + 1.0):
                        return missing
                    self.wait(0.05)
                    continue
            with self._cond:
                gone = bool(missing & set(self.left))  # (it said why it left: not coming)
            if not missing or time.monotonic() > deadline or self.twinned() or gone:
                return missing
            self.wait(0.05)

    def other_sizes(self) -> dict[int, set[int]]:
        """The agents that announced another fleet size than this one's, and those sizes."""
        known = self.sizes()
        mine = known.get(self.me, set())
        return {who: v for who, v in known.items() if who != self.me and mine and v != mine}

    def leave(self, why: str, linger_s: float = 3.0) -> None:
        """Tell the others why this agent leaves before its fleet gathered (its NAO out of
        reach, say): they stop waiting for it and say why, where they waited out their whole
        --join-timeout and then blamed the network. An agent that fails at once may not be
        connected yet, nor its puts routed to the others' subscriptions: the message goes out
        every half second for up to ``linger_s``, until every other agent of the roster has
        been seen and had half a second more. A peer that comes later still waits for it."""
        if self._closed or self.me < 0:
            return
        data = json.dumps({"id": self.me, "kind": "left", "why": why}).encode()
        others = set(range(self.size)) - {self.me}
        deadline = time.monotonic() + linger_s
        everyone_at: float | None = None
        while time.monotonic() < deadline:
            self._count("left", len(data))
            self._put(f"{self.prefix}/left/{self.me}", data)
            now = time.monotonic()
            if everyone_at is None and others <= self.alive():
                everyone_at = now
            if everyone_at is not None and now - everyone_at >= 0.5:
                break
            time.sleep(0.5)

    def close(self, *, flush: bool = True) -> None:
        """Undeclare the liveliness token (the others see this agent leave) and close; with
        ``flush``, after the delayed puts still due (within ``delay_s``)."""
        if self._closed:
            return
        deadline = time.monotonic() + self.delay_s + 0.5
        for timer in self._timers if flush else ():
            timer.join(timeout=max(0.0, deadline - time.monotonic()))
        self._closed = True
        try:
            self.session.close()
        except Exception as exc:  # noqa: BLE001
            log.debug("zenoh close: %s", exc)

    def __enter__(self) -> ZenohLink:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        # Leaving on an error or a stop (SIGTERM, Ctrl-C): the delayed puts are not waited for.
        self.close(flush=exc_type is None)


def _endpoints(config: Any, key: str) -> list[str]:
    """A Zenoh configuration's ``listen`` or ``connect`` endpoints (none when it cannot say)."""
    try:
        found = json.loads(config.get_json(f"{key}/endpoints"))
    except Exception:  # noqa: BLE001 - no such key, or not a Zenoh configuration (tests' None)
        return []
    if isinstance(found, dict):  # per mode: {"peer": [...], "router": [...]}
        found = [e for v in found.values() if isinstance(v, list) for e in v]
    return [str(e) for e in found] if isinstance(found, list) else []


def _order(state: dict[str, Any]) -> tuple[int, int]:
    """States compare by attempt, then by barriers passed."""
    return int(state.get("attempt", 0)), int(state.get("seq", 0))


_V = TypeVar("_V")


def _token(sample: Any, parse: Callable[[str], _V]) -> tuple[int, _V, bool] | None:
    """A liveliness token ``.../<id>/<value>``: the robot id, its value, and whether it came
    (a put) or went; None when the key is not one."""
    import zenoh

    parts = str(sample.key_expr).rsplit("/", 2)
    try:
        return int(parts[-2]), parse(parts[-1]), sample.kind == zenoh.SampleKind.PUT
    except (ValueError, IndexError):
        return None


def _encode(parts: dict[str, Any]) -> str:
    """A JSON document as a key expression's last chunk (URL-safe base64, no padding: no '/',
    '*', '$' or '#')."""
    import base64

    raw = json.dumps(parts, sort_keys=True, separators=(",", ":")).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _decode(code: str) -> dict[str, Any] | None:
    import base64

    try:
        out = json.loads(
            base64.urlsafe_b64decode(code + "=" * (-len(code) % 4)), object_pairs_hook=unique_keys
        )
    except (ValueError, TypeError, RecursionError):  # (a key given twice: a ValueError)
        return None
    return out if isinstance(out, dict) else None


def _tally(table: dict[int, set[_V]], who: int, value: _V, came: bool) -> set[_V]:
    """Robot ``who``'s values in ``table``, ``value`` added (came) or taken away (went)."""
    values = table.setdefault(who, set())
    if came:
        values.add(value)
    else:
        values.discard(value)
    return values
