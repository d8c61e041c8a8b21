"""Command modules of the ``fleetform`` CLI, one per stage; each exposes ``register(app)``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from fleetform.plan import Schedule
    from fleetform.profile import FleetProfile


#: ``--out``'s help, for every command writing a folder (``atomic_dir`` replaces it whole)
OUT_HELP = (
    "Output folder: new, empty, or one fleetform wrote and you added nothing to (replaced whole at "
    "the end)."
)


def progress_bar(*columns: Any) -> Any:
    """A transient rich progress bar on stderr, shown only when stderr is a terminal (piped or
    captured, a bar that clears itself leaves blank lines behind)."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    return Progress(*columns, transient=True, console=console, disable=not console.is_terminal)


#: The simulated noise levels' bounds, as ``fleetform.experiments.NoiseModel`` checks its fields:
#: fractions of d_e (an observation's or a walk's distance error), of theta_e (a heading's error),
#: and the compass's error in degrees. ``montecarlo``, ``obstacles`` and ``localize --simulate``
#: check their options against them, with the same words.
NOISE_OF_D_E = 0.5
NOISE_OF_THETA_E = 1.0
NOISE_COMPASS_DEG = 30.0


def check_noise(option: str, value: float, limit: float, unit: str) -> None:
    """InputError (one line, naming ``option``) unless ``value`` is within [0, ``limit``];
    ``unit`` says of what: "a fraction of d_e", "degrees"."""
    import math

    from fleetform.errors import InputError

    if not (math.isfinite(value) and 0.0 <= value <= limit):
        raise InputError(f"{option}: must be within [0, {limit:g}] ({unit}), got {value}")


def profile_file(profile: str | None) -> Path | None:
    """The file a ``--profile`` names, an input like the others (None: not given, or a built-in
    profile's name)."""
    from fleetform.profile import PROFILES

    return None if profile is None or profile in PROFILES else Path(profile)


def schedule_option(text: str) -> Schedule:
    """``--schedule`` as the planner's ``Schedule`` (InputError, one line, when it is not one)."""
    from fleetform.errors import InputError
    from fleetform.plan import SCHEDULES

    if text not in SCHEDULES:
        raise InputError(f"schedule: must be one of {', '.join(SCHEDULES)}, got {text!r}")
    return cast("Schedule", text)


def load_nao_profile(text: str) -> FleetProfile:
    """``--profile`` of a command that runs NAOs (``mission``, ``agent``, ``fleet up``): as
    ``load_profile``, and a radius below a NAO's body (``fleetform.robot.BODY_RADIUS_M``) is refused
    (one line naming the file, the field and the minimum), since the planner allows point robots
    but would plan NAOs into each other; so is a sensing range beyond what a NAO's camera
    recognises (``fleetform.robot.CAMERA_RANGE_M``). The mission entry points' own checks
    (``fleetform.profile.check_body_radius``, ``check_camera_range``), made before a world is
    built or a robot contacted."""
    from fleetform.profile import load_profile
    from fleetform.robot import BODY_RADIUS_M, CAMERA_RANGE_M

    return load_profile(text, body_radius=BODY_RADIUS_M, camera_range=CAMERA_RANGE_M)
