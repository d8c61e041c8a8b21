"""Agent tests: Zenoh peers on loopback ports chosen free at run time, closed by each test."""

from __future__ import annotations

import collections.abc
import contextlib
import json

import pytest

pytest.importorskip("zenoh")

from fleetform.agent import ZenohLink, zenoh_config  # noqa: E402
from fleetform.sim._serve import free_port_block  # noqa: E402


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port_block(1)}"


@pytest.fixture
def links() -> collections.abc.Iterator[list[ZenohLink]]:
    """Links opened by a test, closed after it even when it fails."""
    opened: list[ZenohLink] = []
    yield opened
    for link in opened:
        link.close()


@contextlib.contextmanager
def raw_session(config: object) -> collections.abc.Iterator[object]:
    import zenoh

    session = zenoh.open(config)
    try:
        yield session
    finally:
        session.close()


def envelope(sender: int, kind: str, payload: dict[str, object], epoch: int = 1) -> bytes:
    return json.dumps(
        {"id": sender, "kind": kind, "epoch": epoch, "index": 0, "payload": payload}
    ).encode()


__all__ = ["endpoint", "envelope", "raw_session", "zenoh_config"]
