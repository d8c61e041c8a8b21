"""Small pieces of the text fleetform prints."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["counted", "first_few", "id_runs", "install_hint", "listed"]


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and the noun, singular for one: "1 follower", "3 followers", "1 parent found"
    (``counted(1, "parent found", "parents found")``)."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


def first_few(names: list[str], most: int = 3) -> str:
    """The first ``most`` of ``names``, comma-separated, and how many more: "a, b, c and 2
    more"."""
    more = len(names) - most
    return ", ".join(names[:most]) + (f" and {more} more" if more > 0 else "")


def listed(ids: Sequence[int], limit: int = 40) -> str:
    """Ids for a message: all of them up to ``limit``, else the first ones and how many in all
    ("0, 1, 2, ... (60 in all)")."""
    ids = list(ids)
    shown = ", ".join(map(str, ids[:limit]))
    return shown if len(ids) <= limit else f"{shown}, ... ({len(ids)} in all)"


def id_runs(ids: list[int]) -> str:
    """Sorted whole numbers, comma-separated, each run of three or more as its ends: "0, 2-9999"
    (an agent of 10,000 robots printed every other id, a line of 59 KB), "1, 2"."""
    parts: list[str] = []
    i = 0
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        if j - i >= 2:
            parts.append(f"{ids[i]}-{ids[j]}")
        else:
            parts.extend(str(v) for v in ids[i : j + 1])
        i = j + 1
    return ", ".join(parts)


def install_hint(extra: str) -> str:
    """How to install one of fleetform's extras, as the README does: fleetform is installed from
    its source folder, not from PyPI (``pip install 'fleetform[naoqi]'`` would fetch nothing or
    someone else's)."""
    return f"pip install -e '.[{extra}]' in fleetform's source folder"
