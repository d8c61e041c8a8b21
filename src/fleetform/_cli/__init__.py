"""Command modules of the ``fleetform`` CLI, one per stage; each exposes ``register(app)``."""

from __future__ import annotations

from typing import Any


def progress_bar(*columns: Any) -> Any:
    """A transient rich progress bar on stderr, shown only when stderr is a terminal (piped or
    captured, a bar that clears itself leaves blank lines behind)."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    return Progress(*columns, transient=True, console=console, disable=not console.is_terminal)
