"""One fleet configuration shared by every stage: the pattern, the sensing, the noise bounds.

The paper works at two scales. Its simulations (Section 5.1) use d_e = 2 m with a relative position
noise of 0.1 d_e; its real experiment (Section 5.2.2) uses three NAOs with d_e = 0.8 m whose forehead
cameras recognise a neighbour between 0.5 and 1.45 m (the D-base's range). A stage that takes its
defaults from one scale and is fed data from the other refuses good fleets (held-out NAO fleets
localized with the paper-simulation defaults were refused in 101 of 120 cases). A
:class:`FleetProfile` holds every number that the stages must agree on, so that vision, localize,
plan and control read the same values:

* ``"nao"``: NAOs as the paper's real experiment (d_e 0.8 m, phi_e 30 degrees), sensing range the
  D-base's far end (1.45 m), position noise bound the paper's +-0.1 m on real NAOs (fleetform's
  vision measures p95 0.044 m of distance error), compass bound 2 degrees (the visual compass ends
  the search's 180 degree turn within about 1.5 degrees), disc radius 0.2 m (a NAO's 0.15 m body
  plus 5 cm of walking error);
* ``"paper-sim"``: the paper's simulation (d_e 2 m, 0.2 m and 1 degree, sensing range 3.625 m,
  disc radius 0.2 m): today's defaults of ``fleetform.localize`` and ``fleetform.plan``.

A profile file (JSON) names a base profile and overrides fields:
``{"base": "nao", "spacing": 0.9, "sensing_range": 1.4}``. In Python:
``plan_formation(positions, **profile.plan_kwargs())``,
``localize(reports, **profile.localize_kwargs())``; on the command line, ``--profile``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from fleetform._fields import Flag, Number, first_error, refuse_unknown_keys
from fleetform.errors import InputError

__all__ = [
    "PROFILES",
    "FleetProfile",
    "check_body_radius",
    "check_camera_range",
    "get_profile",
    "load_profile",
]


@dataclass(frozen=True, slots=True)
class FleetProfile:
    """Every number the stages of one fleet must agree on.

    Attributes
    ----------
    name : str
    spacing : float, metres
        d_e, the pattern's parent-to-child distance.
    angle_deg : float, degrees
        phi_e, the child's angle from its parent's backward axis.
    radius : float, metres
        Disc radius the planner keeps robots apart by (two discs touch at 2 x radius).
    sensing_range : float, metres
        Range within which a robot recognises its neighbours.
    position_noise : float, metres
        Bound of a relative position's error (the radius of its error disc).
    orientation_noise_deg : float, degrees
        Bound of a robot's compass error over one search.
    sharp_range : bool
        True when a robot sees every robot within the range and none beyond (the 2D simulation);
        False for cameras, which miss occluded robots.
    max_speed : float, m/s
        Walking speed, for the plan's schedule (NAO: about 0.1 m/s).
    start_min_m, start_max_m : float, metres
        Random fleets: every robot within [start_min, start_max] of some robot and at least
        start_min from all (Section 5.3: NAOs start 0.6-1.2 m apart).
    source : str or None
        The profile file it was read from (``load_profile``), for the messages about it (they
        name the file, whatever the profile's ``name``); None for a built-in profile or one made
        in Python. Not one of the fleet's numbers: not compared, not in ``to_json``.
    """

    name: str
    spacing: float
    angle_deg: float
    radius: float
    sensing_range: float
    position_noise: float
    orientation_noise_deg: float
    sharp_range: bool
    max_speed: float
    start_min_m: float
    start_max_m: float
    source: str | None = field(default=None, compare=False, repr=False)

    @property
    def label(self) -> str:
        """How a message names this profile: its file's path, or "profile NAME"."""
        return self.source if self.source is not None else f"profile {self.name}"

    def __post_init__(self) -> None:
        positive = ("spacing", "sensing_range", "max_speed", "start_min_m", "start_max_m")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InputError(f"{self.label}: {name} must be positive, got {value}")
        for name in ("radius", "position_noise", "orientation_noise_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputError(f"{self.label}: {name} must be >= 0, got {value}")
        if not 0.0 < self.angle_deg < 90.0:
            raise InputError(
                f"{self.label}: angle_deg must be within (0, 90), got {self.angle_deg}"
            )
        if self.start_min_m > self.start_max_m:
            raise InputError(
                f"{self.label}: start_min_m {self.start_min_m} > start_max_m {self.start_max_m}"
            )
        # the bounds the 2D study holds its noise to (a fraction of d_e; degrees)
        if self.position_noise > 0.5 * self.spacing:
            raise InputError(
                f"{self.label}: position_noise must be at most 0.5 x spacing "
                f"({0.5 * self.spacing:g} m), got {self.position_noise:g}"
            )
        if self.orientation_noise_deg > 30.0:
            raise InputError(
                f"{self.label}: orientation_noise_deg must be within [0, 30], "
                f"got {self.orientation_noise_deg:g}"
            )

    @property
    def epsilon(self) -> float:
        """Eq. (9)'s threshold, metres, from the noise bounds.

        The two opposite measurements of a pair each err by at most ``position_noise``, and a
        compass error of theta turns a vector of length r by at most 2 r sin(theta / 2), r up to
        the range plus its slack; 5 % over that keeps every true pair.
        """
        from fleetform.localize import eq9_bound

        reach = self.sensing_range * 1.1
        return eq9_bound(self.position_noise, self.orientation_noise_deg, reach) * 1.05

    def noise_bounds(self) -> Any:
        """The bounds as ``fleetform.localize.NoiseBounds``."""
        from fleetform.localize import NoiseBounds

        return NoiseBounds(
            position_noise=self.position_noise,
            orientation_noise_deg=self.orientation_noise_deg,
            sharp_range=self.sharp_range,
            # a camera does not see through a robot: the body (the plan's radius) hides it
            occluder_radius=0.0 if self.sharp_range else self.radius,
        )

    def plan_kwargs(self) -> dict[str, float]:
        """The planner's parameters: ``plan_formation(positions, **profile.plan_kwargs())``."""
        return {
            "spacing": self.spacing,
            "angle_deg": self.angle_deg,
            "radius": self.radius,
            "max_speed": self.max_speed,
        }

    def localize_kwargs(self) -> dict[str, Any]:
        """Localization's parameters: ``localize(reports, **profile.localize_kwargs())``."""
        return {
            "epsilon": self.epsilon,
            "sensing_range": self.sensing_range,
            "noise": self.noise_bounds(),
        }

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        del out["source"]
        out["epsilon"] = round(self.epsilon, 6)
        return out


#: The built-in profiles.
PROFILES: dict[str, FleetProfile] = {
    "nao": FleetProfile(
        name="nao",
        spacing=0.8,
        angle_deg=30.0,
        radius=0.2,
        sensing_range=1.45,
        position_noise=0.1,
        orientation_noise_deg=2.0,
        sharp_range=False,
        max_speed=0.1,
        start_min_m=0.6,
        start_max_m=1.2,
    ),
    "paper-sim": FleetProfile(
        name="paper-sim",
        spacing=2.0,
        angle_deg=30.0,
        radius=0.2,
        sensing_range=3.625,  # 1.45 m scaled by 2.0 / 0.8 (localize.DEFAULT_SENSING_RANGE)
        position_noise=0.2,
        orientation_noise_deg=1.0,
        sharp_range=True,
        max_speed=0.1,
        start_min_m=1.0,
        start_max_m=2.5,
    ),
}


class _ProfileFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    base: str = "nao"
    name: str | None = None
    spacing: Number | None = Field(default=None, allow_inf_nan=False)
    angle_deg: Number | None = Field(default=None, allow_inf_nan=False)
    radius: Number | None = Field(default=None, allow_inf_nan=False)
    sensing_range: Number | None = Field(default=None, allow_inf_nan=False)
    position_noise: Number | None = Field(default=None, allow_inf_nan=False)
    orientation_noise_deg: Number | None = Field(default=None, allow_inf_nan=False)
    sharp_range: Flag | None = None
    max_speed: Number | None = Field(default=None, allow_inf_nan=False)
    start_min_m: Number | None = Field(default=None, allow_inf_nan=False)
    start_max_m: Number | None = Field(default=None, allow_inf_nan=False)
    # derived from the noise bounds and the range (FleetProfile.epsilon), written by to_json
    # (mission.json's profile): taken when it is what the profile derives, so that such a
    # profile can be read back, refused otherwise
    epsilon: Number | None = Field(default=None, allow_inf_nan=False)


# to_json rounds epsilon to 6 decimals
_EPSILON_TOLERANCE = 1e-6


def get_profile(name: str) -> FleetProfile:
    """The built-in profile ``name`` ("nao" or "paper-sim")."""
    if name not in PROFILES:
        raise InputError(f"unknown profile {name!r}; use one of {', '.join(PROFILES)} or a file")
    return PROFILES[name]


def load_profile(
    name_or_path: str | Path,
    *,
    body_radius: float | None = None,
    camera_range: float | None = None,
) -> FleetProfile:
    """A built-in profile by name, or a profile file (JSON: a base and the fields it changes).

    Parameters
    ----------
    name_or_path : a built-in profile's name or a profile file's path
    body_radius : float, metres, optional
        The radius of the robots' bodies, for a fleet whose robots have one (a NAO's,
        ``fleetform.robot.BODY_RADIUS_M``): a ``radius`` below it is refused, since the planner
        keeps discs of ``radius`` apart, not the bodies. Without it any ``radius`` >= 0 is taken
        (the planner plans point robots too).
    camera_range : float, metres, optional
        How far the robots' cameras recognise each other (a NAO's, ``fleetform.robot.CAMERA_RANGE_M``):
        a ``sensing_range`` beyond it is refused (``check_camera_range``).

    Raises
    ------
    fleetform.errors.InputError
        Unknown name, unreadable or malformed file (naming the field), values out of range, a
        pattern the planner would refuse (slots closer than two discs, a spacing past its bound),
        a radius below ``body_radius``, or a sensing range beyond ``camera_range``.
    """
    text = str(name_or_path)
    path = Path(text)
    # ("-" is standard input, a file like the others, not a profile's name)
    if text != "-" and (text in PROFILES or (not path.suffix and not path.exists())):
        profile = get_profile(text)
    else:
        profile = _load_profile_file(path)
    if body_radius is not None:
        check_body_radius(profile, body_radius)
    if camera_range is not None:
        check_camera_range(profile, camera_range)
    return profile


def check_camera_range(profile: FleetProfile, camera_range: float) -> None:
    """Refuse ``profile`` for robots that find each other by camera out to ``camera_range``
    (metres; a NAO's is ``fleetform.robot.CAMERA_RANGE_M``, Section 3.1.2) when its
    ``sensing_range`` is longer. Localization takes the sensing range as a bound: every robot
    within it is seen, within ``position_noise``. A camera that recognises NAOs out to 1.45 m
    breaks both beyond it (a NAO 2.37 m away was measured at 2.90 m), and the identification
    fails or, worse, errs. The check of the commands and the mission entry points that run NAOs.

    Raises
    ------
    fleetform.errors.InputError
        In one line naming the profile (its file's path when read from one), the field and the
        maximum.
    """
    if profile.sensing_range > camera_range:
        hint = (
            " (paper-sim is the paper's 2D simulation: montecarlo, obstacles, localize, plan)"
            if profile.name == "paper-sim"
            else ""
        )
        raise InputError(
            f"{profile.label}: field 'sensing_range': must be at most {camera_range:g} m, the "
            f"range a NAO's camera recognises NAOs at, got {profile.sensing_range:g}{hint}"
        )


def check_body_radius(profile: FleetProfile, body_radius: float) -> None:
    """Refuse ``profile`` for robots with a body of radius ``body_radius`` (metres; a NAO's is
    ``fleetform.robot.BODY_RADIUS_M``) when its ``radius`` is smaller: the planner keeps discs of
    ``radius`` apart, and would plan the bodies into each other. The one check of the commands
    and the mission entry points that run NAOs.

    Raises
    ------
    fleetform.errors.InputError
        In one line naming the profile (its file's path when read from one), the field and the
        minimum.
    """
    if profile.radius < body_radius:
        raise InputError(
            f"{profile.label}: field 'radius': must be at least {body_radius:g} m, the robots' body "
            f"radius, got {profile.radius:g} (the plan would walk their bodies into each other)"
        )


def _load_profile_file(path: Path) -> FleetProfile:
    """The profile of a profile file: its base with the fields it changes, checked; every error
    names the file."""
    from fleetform._io import read_json

    data = read_json(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}: a profile file holds a JSON object")
    refuse_unknown_keys(data, _ProfileFile.model_fields, str(path), "a profile file")
    try:
        model = _ProfileFile.model_validate(data)
    except ValidationError as exc:
        where, msg, _ = first_error(exc)
        raise InputError(f"{path}: field '{where}': {msg}") from None
    if model.base not in PROFILES:
        raise InputError(
            f"{path}: field 'base': unknown profile {model.base!r}; use one of {', '.join(PROFILES)}"
        )
    base = PROFILES[model.base]
    changes = {
        k: v
        for k, v in model.model_dump().items()
        if k not in ("base", "name", "epsilon") and v is not None
    }
    name = model.name or f"{base.name} ({path.name})"
    profile = replace(base, name=name, source=str(path), **changes)
    from fleetform.plan._plan import check_pattern_options  # (the planner loads slowly)

    try:  # what the planner would refuse after the search, refused before it
        check_pattern_options(profile.spacing, profile.angle_deg, profile.radius, profile.max_speed)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    if model.epsilon is not None and abs(model.epsilon - profile.epsilon) > _EPSILON_TOLERANCE:
        raise InputError(
            f"{path}: field 'epsilon': {model.epsilon:g} m is not what the profile derives, "
            f"{profile.epsilon:.6f} m (Eq. (9)'s threshold follows from position_noise, "
            "orientation_noise_deg and sensing_range; change those, or leave epsilon out)"
        )
    return profile
