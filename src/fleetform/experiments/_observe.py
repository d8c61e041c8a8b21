"""Observation and localization in the 2D study of Section 5.1, from ground truth with noise.

Every member observes every other one with the configured noise (``disc_error``, ``noisy_reports``)
and ``observe_and_localize`` localizes them all in one common frame. The mission uses them (step
(1), and ``disc_error`` for the closed-loop correction's measurements), and so does the obstacle
procedure (``relocalize``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleetform.experiments._config import MissionConfig
from fleetform.geometry import distances, rot2

__all__ = [
    "disc_error",
    "noisy_reports",
    "observe_and_localize",
    "study_localize_settings",
    "study_reports",
]

FloatArray = NDArray[np.float64]


def _epsilon(position_noise: float, orientation_deg: float, reach: float) -> float:
    """Eq. (9)'s threshold for the study: the bound on a true pair's error, 5 % and 1 mm above
    it, so that a pair whose errors are all at their bounds passes despite rounding."""
    from fleetform.localize import eq9_bound

    return eq9_bound(position_noise, orientation_deg, reach) * 1.05 + 1e-3


def observe_and_localize(
    config: MissionConfig, everyone: FloatArray, rng: np.random.Generator
) -> tuple[FloatArray, int]:
    """One round of observations, reports and localization of every member (robots first).

    everyone : (M, 2) array, metres, world frame: where the members truly stand (all facing
    north). Every member observes every other one with the configured noise
    (``noisy_reports``), and ``config.method`` / ``config.identification`` localize them.

    Returns
    -------
    p_common : (M, 2) array, metres, common frame (the fixed frame of the robot ``c``).
    c : int, the member whose fixed frame is the common frame.

    Raises
    ------
    FleetformError
        When localization fails (e.g. the identification leaves a member out).
    """
    from fleetform.localize import localize

    settings = study_localize_settings(config, everyone)
    reports = study_reports(config, everyone, settings.sensing_range or 0.0, rng)
    loc = localize(
        reports,
        epsilon=settings.epsilon,
        method=settings.method,
        identification=settings.identification,
        sensing_range=settings.sensing_range,
        noise=settings.noise,
    )
    p_common = np.zeros_like(everyone)
    p_common[np.asarray(loc.ids, dtype=np.int64)] = loc.positions
    return p_common, int(loc.common_frame_robot)


def study_localize_settings(config: MissionConfig, everyone: FloatArray) -> Any:
    """How the 2D study localizes (``fleetform.mission.LocalizeSettings``): every member sees
    every other one (the sensing range covers the whole distribution), or those within
    ``config.sensing_range``; epsilon and the noise bounds from the observation noise
    (``config.noise``)."""
    from fleetform.localize import NoiseBounds
    from fleetform.mission import LocalizeSettings

    noise = config.noise
    position_noise = noise.distance * config.spacing
    if config.sensing_range is not None:
        reach = sensing_range = float(config.sensing_range)
    else:
        reach = float(np.ptp(everyone, axis=0).max()) * math.sqrt(2.0) + 1.0
        sensing_range = reach + 2.0 * position_noise
    return LocalizeSettings(
        epsilon=_epsilon(position_noise, noise.orientation_deg, reach),
        sensing_range=sensing_range,
        noise=NoiseBounds(
            position_noise=position_noise,
            orientation_noise_deg=noise.orientation_deg,
            sharp_range=True,
        ),
        method=config.method,
        identification=config.identification,
    )


def study_reports(
    config: MissionConfig, everyone: FloatArray, sensing_range: float, rng: np.random.Generator
) -> list[Any]:
    """Every member's report, with the configured observation noise (``noisy_reports``); with
    identification ``"given"`` (the paper's simulation: the common frame given, Section 5.1)
    each names the members it saw."""
    noise = config.noise
    return noisy_reports(
        everyone,
        sensing_range=sensing_range,
        position_noise=noise.distance * config.spacing,
        orientation_noise_deg=noise.orientation_deg,
        draw=noise.distance_draw,
        rng=rng,
        with_ids=config.identification == "given",
    )


def disc_error(rng: np.random.Generator, radius: float, draw: str = "magnitude") -> FloatArray:
    """One relative position error (2,), metres, within a disc of ``radius`` metres.

    ``draw="magnitude"``: the length is uniform in [0, radius] (the relative distance error
    delta_d_ij uniform in +-radius, its direction unlimited); ``"area"``: uniform over the disc
    (length = radius * sqrt(u)). The direction is uniform either way.
    """
    u = rng.uniform()
    r = radius * (u if draw == "magnitude" else math.sqrt(u))
    a = rng.uniform(0.0, 2.0 * math.pi)
    return np.array([r * math.cos(a), r * math.sin(a)])


def noisy_reports(
    everyone: FloatArray,
    *,
    sensing_range: float,
    position_noise: float,
    orientation_noise_deg: float,
    draw: str,
    rng: np.random.Generator,
    with_ids: bool = False,
) -> list[Any]:
    """Every member's report (``fleetform.localize.Report``, ids 0..M-1) from ground truth
    (``with_ids``: naming the members each saw, ``Report.neighbor_ids``).

    everyone : (M, 2) array, metres, world frame; every member sees every other one within
    ``sensing_range`` (true distance). Each relative position gets an error within a disc of
    radius ``position_noise`` (drawn as ``disc_error`` says), then the observer's compass error
    (uniform +-``orientation_noise_deg``, one per observer) turns all its observations (Eq. 8).
    With ``draw="area"`` this is exactly ``fleetform.localize.simulate_reports``.
    """
    from fleetform.localize import Report, simulate_reports

    if draw == "area":
        return simulate_reports(
            everyone,
            sensing_range=sensing_range,
            position_noise=position_noise,
            orientation_noise_deg=orientation_noise_deg,
            rng=rng,
            with_ids=with_ids,
        )
    p = np.asarray(everyone, dtype=np.float64)
    m = p.shape[0]
    compass = np.deg2rad(rng.uniform(-orientation_noise_deg, orientation_noise_deg, m))
    d = distances(p, p)
    reports = []
    for i in range(m):
        js = np.flatnonzero((d[i] <= sensing_range) & (np.arange(m) != i))
        length = position_noise * rng.uniform(0.0, 1.0, js.size)  # |delta_d_ij| uniform
        angle = rng.uniform(0.0, 2.0 * np.pi, js.size)
        noisy = p[js] - p[i] + np.column_stack([length * np.cos(angle), length * np.sin(angle)])
        turned = noisy @ rot2(compass[i]).T  # rows turned by +compass[i] (Eq. 8)
        reports.append(
            Report(
                id=i,
                neighbors=turned.reshape(-1, 2),
                neighbor_ids=[int(j) for j in js] if with_ids else None,
            )
        )
    return reports
