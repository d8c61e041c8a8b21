"""Scene files: a world fixed to the millimetre, as JSON (parsed once, by pydantic).

Format (positions in metres in the world frame, x east, y north, origin at the room's centre;
``theta_deg`` counter-clockwise from north, so 0 faces +y and 90 faces west; ``head_yaw_deg``
positive to the robot's left)::

    {"robots": [{"x": 0.0, "y": 0.0, "theta_deg": 0.0, "head_yaw_deg": 0.0}, ...],
     "distractors": [{"x": 1.0, "y": 2.0, "size": 0.2}],
     "light": 1.0, "light_azimuth_deg": 30.0, "light_elevation_deg": 55.0,
     "light_tint": [1.0, 1.0, 1.0], "noise": 0.0, "blur": 0.0, "resolution": "320x240",
     "room_size": 10.0, "walk_errors": true, "seed": 7}
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    field_validator,
    model_validator,
)

from fleetform._fields import Number, WholeNumber, first_error, refuse_unknown_keys
from fleetform._io import read_json, write_json_atomic
from fleetform._rng import generator, whole_number
from fleetform.errors import InputError
from fleetform.robot import HEAD_YAW_LIMIT_DEG, RESOLUTIONS
from fleetform.sim._nao import CONTACT_SLACK_M, ROBOT_RADIUS_M

__all__ = ["DistractorSpec", "RobotSpec", "Scene", "load_scene", "random_scene", "save_scene"]

#: ``random_scene``'s least ``min_distance``, metres: two NAOs' bodies and a margin.
MIN_START_DISTANCE = 0.3


def robot_placement_problem(
    x: float,
    y: float,
    room_size: float,
    centres: NDArray[np.float64],
    radii: NDArray[np.float64],
    names: list[str],
) -> str | None:
    """Why a NAO cannot stand at (x, y) metres, or None: one rule for scene files and the world.

    Its disc (ROBOT_RADIUS_M) must lie inside the ``room_size`` room and clear of the discs
    ``centres`` (n, 2) with ``radii`` (n,), named ``names`` in the message.
    """

    def _metres(v: float) -> str:
        return f"{v:.5f}".rstrip("0").rstrip(".")  # (CONTACT_SLACK_M is 1e-5 m)

    lim = room_size / 2.0 - ROBOT_RADIUS_M
    if abs(x) > lim + CONTACT_SLACK_M or abs(y) > lim + CONTACT_SLACK_M:
        return (
            f"position ({x:g}, {y:g}) m is outside the room (a NAO's centre must stay within "
            f"+-{lim:g} m of the centre of a {room_size:g} m room)"
        )
    if len(centres):
        d = np.hypot(centres[:, 0] - x, centres[:, 1] - y)
        bad = np.flatnonzero(d < radii + ROBOT_RADIUS_M - CONTACT_SLACK_M)
        if len(bad):
            k = int(bad[0])
            return (
                # (to the slack's digits: 0.2999 m said "0.300 m apart, need 0.300 m")
                f"position ({x:g}, {y:g}) m overlaps {names[k]} ({_metres(d[k])} m apart, "
                f"need {_metres(radii[k] + ROBOT_RADIUS_M)} m)"
            )
    return None


def distractor_placement_problem(
    x: float, y: float, size: float, room_size: float, robots: NDArray[np.float64]
) -> str | None:
    """Why an orange cube of edge ``size`` cannot stand at (x, y) metres, or None: inside the
    room, clear of every NAO at ``robots`` (n, 2)."""
    half = room_size / 2.0
    r = size / math.sqrt(2.0)
    if (
        not (math.isfinite(x) and math.isfinite(y))
        or max(abs(x), abs(y)) > half - r + CONTACT_SLACK_M
    ):
        return f"distractor at ({x:g}, {y:g}) m is outside the room [-{half:g}, {half:g}]"
    if len(robots):
        d = np.hypot(robots[:, 0] - x, robots[:, 1] - y)
        bad = np.flatnonzero(d < r + ROBOT_RADIUS_M - CONTACT_SLACK_M)
        if len(bad):
            return f"distractor at ({x:g}, {y:g}) m overlaps robot {int(bad[0])}"
    return None


class RobotSpec(BaseModel):
    """One NAO: position (metres, world frame), orientation and head yaw (degrees)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x: Number = Field(allow_inf_nan=False)
    y: Number = Field(allow_inf_nan=False)
    # any turn, written as it is convenient (-90, 270, 630), but not absurd: 1e300 degrees has
    # no precision left to say which way it faces
    theta_deg: Number = Field(default=0.0, allow_inf_nan=False, ge=-3600.0, le=3600.0)
    head_yaw_deg: Number = Field(default=0.0, allow_inf_nan=False)

    @field_validator("head_yaw_deg")
    @classmethod
    def _yaw_in_range(cls, v: float) -> float:
        if abs(v) > HEAD_YAW_LIMIT_DEG:
            raise ValueError(
                f"head yaw {v:g} deg is outside [-{HEAD_YAW_LIMIT_DEG}, {HEAD_YAW_LIMIT_DEG}]"
            )
        return v


class DistractorSpec(BaseModel):
    """An orange cube on the floor: centre (metres, world frame) and edge length (metres)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x: Number = Field(allow_inf_nan=False)
    y: Number = Field(allow_inf_nan=False)
    size: Number = Field(default=0.2, ge=0.01, le=1.0)


class Scene(BaseModel):
    """Everything that fixes a world: robots, distractors, light, camera, and the noise seed."""

    model_config = ConfigDict(extra="forbid")

    robots: list[RobotSpec] = Field(default_factory=list)
    distractors: list[DistractorSpec] = Field(default_factory=list)
    light: Number = Field(default=1.0, ge=0.05, le=3.0, allow_inf_nan=False)
    light_azimuth_deg: Number = Field(default=30.0, allow_inf_nan=False)
    light_elevation_deg: Number = Field(default=55.0, ge=-90.0, le=90.0, allow_inf_nan=False)
    light_tint: tuple[Number, Number, Number] = (1.0, 1.0, 1.0)
    noise: Number = Field(default=0.0, ge=0.0, le=100.0, allow_inf_nan=False)
    blur: Number = Field(default=0.0, ge=0.0, le=20.0, allow_inf_nan=False)
    resolution: str = "320x240"
    room_size: Number = Field(default=10.0, ge=2.0, le=50.0, allow_inf_nan=False)
    walk_errors: StrictBool = True
    seed: WholeNumber | None = Field(default=None, ge=0)

    @field_validator("resolution")
    @classmethod
    def _known_resolution(cls, v: str) -> str:
        if v not in RESOLUTIONS:
            raise ValueError(f"unknown resolution {v!r}; use one of {', '.join(RESOLUTIONS)}")
        return v

    @field_validator("light_tint")
    @classmethod
    def _tint_in_range(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(0.0 < c <= 2.0 for c in v):
            raise ValueError(f"light tint {v} needs three values in (0, 2]")
        return v

    @model_validator(mode="after")
    def _placeable(self) -> Scene:
        """Every NAO and cube inside the room and clear of the others, as the world checks."""
        robots = np.array([(r.x, r.y) for r in self.robots], dtype=float).reshape(-1, 2)
        for k, d in enumerate(self.distractors):
            why = distractor_placement_problem(d.x, d.y, d.size, self.room_size, robots)
            if why:
                raise ValueError(f"distractor {k}: {why}")
        cubes = np.array([(d.x, d.y) for d in self.distractors], dtype=float).reshape(-1, 2)
        cube_r = np.array([d.size for d in self.distractors], dtype=float) / math.sqrt(2.0)
        names = [f"distractor {k}" for k in range(len(self.distractors))]
        names += [f"robot {k}" for k in range(len(self.robots))]
        for k, r in enumerate(self.robots):
            centres = np.vstack([cubes, robots[:k]])
            radii = np.concatenate([cube_r, np.full(k, ROBOT_RADIUS_M)])
            why = robot_placement_problem(r.x, r.y, self.room_size, centres, radii, names)
            if why:
                raise ValueError(f"robot {k}: {why}")
        return self

    def to_json(self) -> dict[str, Any]:
        """The scene as a JSON-ready dict (the file format above)."""
        return self.model_dump(mode="json")


def load_scene(path: str | Path) -> Scene:
    """Read and check a scene file. Raises InputError for an unreadable file or a bad value
    (naming the field), a NAO outside the room or two things overlapping (naming them)."""
    data = read_json(Path(path))
    if not isinstance(data, dict):
        raise InputError(f"{path}: a scene file holds a JSON object, not {type(data).__name__}")
    _refuse_unknown_scene_keys(data, str(path))
    try:
        return Scene.model_validate(data)
    except ValidationError as exc:
        where, msg, err = first_error(exc)
        if err["type"] == "model_type" and err["loc"][0] in _ITEM_EXAMPLES:
            # (pydantic's message names the model: "instance of RobotSpec", a class of ours)
            msg = f"{_ITEM_EXAMPLES[err['loc'][0]]}, got {_json_text(err['input'])}"
        raise InputError(f"{path}: " + (f"field '{where}': " if where else "") + msg) from None


# What an item of a scene's lists is, for a message about one that is not a JSON object.
_ITEM_EXAMPLES = {
    "robots": 'a robot is a JSON object such as {"x": 0.0, "y": 0.0}',
    "distractors": 'a distractor is a JSON object such as {"x": 1.0, "y": 2.0, "size": 0.2}',
}


def _json_text(value: Any) -> str:
    """``value`` as the JSON the file holds (3, "a", null, [1, 2]), cut to 40 characters."""
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _refuse_unknown_scene_keys(data: dict[str, Any], source: str) -> None:
    """An unknown key of the scene, a robot or a distractor is refused naming the closest known
    one (pydantic's "Extra inputs are not permitted" does not say what was meant)."""
    refuse_unknown_keys(data, Scene.model_fields, source, "a scene file")
    for name, model, what in (
        ("robots", RobotSpec, "a robot"),
        ("distractors", DistractorSpec, "a distractor"),
    ):
        items = data.get(name)
        if isinstance(items, list):
            for k, item in enumerate(items):
                if isinstance(item, dict):  # anything else pydantic refuses, naming it
                    refuse_unknown_keys(item, model.model_fields, f"{source}: {name}.{k}", what)


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` to ``path`` as JSON, atomically."""
    write_json_atomic(Path(path), scene.to_json())


def random_scene(
    n_robots: int,
    *,
    seed: int | None = None,
    min_distance: float = 0.6,
    max_distance: float = 1.2,
    room_size: float = 10.0,
    n_distractors: int = 0,
    **world: Any,
) -> Scene:
    """A fleet as the paper starts it: ``n_robots`` NAOs near the room's centre, all facing north.

    Robots are placed one by one, each between ``min_distance`` and ``max_distance`` metres from
    some robot already placed and at least ``min_distance`` from all (Section 5.3: initial distances
    within [0.6, 1.2] m). Distractors (orange cubes 0.1-0.3 m) go anywhere at least 0.5 m from every
    robot. ``world`` passes light, noise, blur, resolution, walk_errors to the scene.
    """
    n_robots = whole_number(n_robots, "n_robots")
    n_distractors = whole_number(n_distractors, "n_distractors")
    if n_robots > 60:
        raise InputError(f"number of robots {n_robots} is not in [0, 60]")
    if not (MIN_START_DISTANCE <= min_distance <= max_distance):
        raise InputError(
            f"need {MIN_START_DISTANCE:g} <= min_distance ({min_distance}) <= max_distance "
            f"({max_distance})"
        )
    if seed is not None:
        seed = whole_number(seed, "seed")  # the scene file records it: a whole number
    rng = generator(seed, "seed")
    half = room_size / 2.0 - 0.5
    pts: list[tuple[float, float]] = []
    for _ in range(n_robots):
        for _attempt in range(10_000):
            if not pts:
                p = (float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5)))
            else:
                ax, ay = pts[int(rng.integers(len(pts)))]
                r = rng.uniform(min_distance, max_distance)
                a = rng.uniform(0, 2 * math.pi)
                p = (float(ax + r * math.cos(a)), float(ay + r * math.sin(a)))
            if abs(p[0]) > half or abs(p[1]) > half:
                continue
            if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= min_distance for q in pts) and all(
                math.hypot(round(p[0], 4) - round(q[0], 4), round(p[1], 4) - round(q[1], 4))
                >= 2 * ROBOT_RADIUS_M
                for q in pts
            ):  # the file keeps 4 decimals: still apart then (bites only near 2 r)
                pts.append(p)
                break
        else:
            raise InputError(f"cannot place {n_robots} robots in a {room_size:g} m room")
    distractors: list[DistractorSpec] = []
    for _ in range(n_distractors):
        for _attempt in range(10_000):
            p = (float(rng.uniform(-half, half)), float(rng.uniform(-half, half)))
            if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= 0.5 for q in pts):
                size = float(rng.uniform(0.1, 0.3))
                distractors.append(
                    DistractorSpec(x=round(p[0], 4), y=round(p[1], 4), size=round(size, 3))
                )
                break
    robots = [RobotSpec(x=round(x, 4), y=round(y, 4)) for x, y in pts]
    return Scene(robots=robots, distractors=distractors, room_size=room_size, seed=seed, **world)
