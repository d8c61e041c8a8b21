"""Small pieces of the text fleetform prints."""

from __future__ import annotations

__all__ = ["counted", "first_few", "install_hint"]


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and the noun, singular for one: "1 follower", "3 followers", "1 parent found"
    (``counted(1, "parent found", "parents found")``)."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


def first_few(names: list[str], most: int = 3) -> str:
    """The first ``most`` of ``names``, comma-separated, and how many more: "a, b, c and 2
    more"."""
    more = len(names) - most
    return ", ".join(names[:most]) + (f" and {more} more" if more > 0 else "")


def install_hint(extra: str) -> str:
    """How to install one of fleetform's extras, as the README does: fleetform is installed from
    its source folder, not from PyPI (``pip install 'fleetform[naoqi]'`` would fetch nothing or
    someone else's)."""
    return f"pip install -e '.[{extra}]' in fleetform's source folder"
