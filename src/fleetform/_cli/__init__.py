"""Command modules of the ``fleetform`` CLI, one per stage; each exposes ``register(app)``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from fleetform.plan import Schedule


#: ``--out``'s help, for every command writing a folder (``atomic_dir`` replaces it whole)
OUT_HELP = "Output folder: new, empty, or one fleetform wrote (replaced whole at the end)."


def progress_bar(*columns: Any) -> Any:
    """A transient rich progress bar on stderr, shown only when stderr is a terminal (piped or
    captured, a bar that clears itself leaves blank lines behind)."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    return Progress(*columns, transient=True, console=console, disable=not console.is_terminal)


def schedule_option(text: str) -> Schedule:
    """``--schedule`` as the planner's ``Schedule`` (InputError, one line, when it is not one)."""
    from fleetform.errors import InputError
    from fleetform.plan import SCHEDULES

    if text not in SCHEDULES:
        raise InputError(f"schedule: must be one of {', '.join(SCHEDULES)}, got {text!r}")
    return cast("Schedule", text)
