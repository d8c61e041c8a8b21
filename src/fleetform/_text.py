"""Small pieces of the text fleetform prints."""

from __future__ import annotations

__all__ = ["counted"]


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and the noun, singular for one: "1 follower", "3 followers", "1 parent found"
    (``counted(1, "parent found", "parents found")``)."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"
