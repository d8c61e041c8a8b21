"""The fleet's message bus: what one robot tells the others (Section 4.1.2, "one small message each").

An interface with one in-process implementation here; the same messages go over the network
elsewhere. A message is a topic, its sender's id and a JSON object; it crosses the bus as bytes
(UTF-8 JSON), so nothing but what a network would carry reaches the receiver.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from fleetform.errors import InputError

__all__ = ["Bus", "InProcessBus", "Message"]

#: Topics of the mission.
REPORTS = "fleetform/reports"
RESCANS = "fleetform/rescans"
PLANS = "fleetform/plan-digest"


@dataclass(frozen=True, slots=True)
class Message:
    """One message as received: its topic, its sender's robot id, its JSON payload; ``digest``
    the SHA-256 of the bytes it crossed the bus as, when the bus gives it ("" when not), so that
    robots that received the very same bytes need not compare payloads. Payloads handed to
    several receivers are shared: read them, never change them."""

    topic: str
    sender: int
    payload: dict[str, Any]
    digest: str = ""


class Bus(Protocol):
    """Publish a JSON object on a topic; read everything published on a topic so far.

    ``receive``'s ``expect`` says how many messages each sender published on the topic since it
    was last cleared (every copy of the mission knows): a bus between processes waits for them,
    within its own deadline, and returns what it has then; the in-process bus has them already.
    """

    def publish(self, topic: str, sender: int, payload: dict[str, Any]) -> None: ...

    def receive(
        self, topic: str, receiver: int, *, expect: Mapping[int, int] | None = None
    ) -> list[Message]: ...

    def clear(self, topic: str) -> None: ...


class InProcessBus:
    """Every robot in one process: messages are kept as bytes per topic, in publishing order.

    Attributes
    ----------
    sent_bytes : int, bytes published so far (what the fleet's WiFi would carry once).
    """

    def __init__(self) -> None:
        self._topics: dict[str, list[tuple[int, bytes]]] = {}
        # each topic's messages decoded once for every receiver (dropped when the topic changes)
        self._decoded: dict[str, list[Message]] = {}
        self.sent_bytes = 0
        self.sent_messages = 0

    def publish(self, topic: str, sender: int, payload: dict[str, Any]) -> None:
        try:
            data = json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"bus: robot {sender}'s message on {topic} is not JSON: {exc}"
            ) from None
        self._topics.setdefault(topic, []).append((int(sender), data))
        self._decoded.pop(topic, None)
        self.sent_bytes += len(data)
        self.sent_messages += 1

    def receive(
        self, topic: str, receiver: int, *, expect: Mapping[int, int] | None = None
    ) -> list[Message]:
        if topic not in self._decoded:
            self._decoded[topic] = [
                Message(topic, sender, json.loads(data), hashlib.sha256(data).hexdigest())
                for sender, data in self._topics.get(topic, [])
            ]
        return list(self._decoded[topic])

    def clear(self, topic: str) -> None:
        self._topics.pop(topic, None)
        self._decoded.pop(topic, None)
