"""Many missions at once: the paper's Monte-Carlo study of Section 5.1 and its figures.

A 2D world of disc robots runs the whole method without cameras (observations with noise, reports,
localization, planning, noisy execution under the plan's schedule, the static-obstacle procedure,
optionally a closed-loop correction), checks every contact during the motion and measures the
paper's formation errors r_d and r_phi.
"""

from typing import Any

from fleetform.experiments._config import (
    PAPER_METHODS,
    PAPER_SETTINGS,
    FleetSpec,
    MissionConfig,
    NoiseModel,
    ObstacleProcedure,
    paper_configs,
    paper_noise,
)
from fleetform.experiments._execute import WalkNoise, noisy_walk
from fleetform.experiments._figures import plot_errors, plot_examples, plot_obstacle_run
from fleetform.experiments._formation import FormationErrors, formation_errors
from fleetform.experiments._mission import MissionResult, random_distribution, simulate_mission
from fleetform.experiments._obstacles import ObstacleOutcome, classify_areas, shortest_path
from fleetform.experiments._sim_mission import (
    check_fleet_size,
    check_one_heading,
    mission_scene,
    seeded_scene,
    simulate_nao_mission,
)
from fleetform.experiments._study import PAPER_ENVELOPES, RunRecord, StudyResult, run_study
from fleetform.experiments._world import Contact, FleetPath, Move, closest_approach, contact_report

__all__ = [
    "PAPER_ENVELOPES",
    "PAPER_METHODS",
    "PAPER_SETTINGS",
    "Contact",
    "FleetPath",
    "FleetSpec",
    "FormationErrors",
    "MissionConfig",
    "MissionResult",
    "Move",
    "NoiseModel",
    "ObstacleOutcome",
    "ObstacleProcedure",
    "RunRecord",
    "StudyResult",
    "WalkNoise",
    "build_dbase",
    "build_mbase",
    "dbase_from_pictures",
    "check_fleet_size",
    "check_one_heading",
    "classify_areas",
    "closest_approach",
    "contact_report",
    "formation_errors",
    "load_pictures",
    "mbase_from_pictures",
    "mission_scene",
    "noisy_walk",
    "paper_configs",
    "paper_noise",
    "plot_errors",
    "plot_examples",
    "plot_obstacle_run",
    "random_distribution",
    "run_study",
    "seeded_scene",
    "shortest_path",
    "simulate_mission",
    "simulate_nao_mission",
]


def __getattr__(name: str) -> Any:
    # The calibrations render the simulated world (or read a NAO's pictures) and recognise NAOs
    # in it: imported (with OpenCV and PyBullet) only when asked for, so that importing the study
    # stays light.
    if name in ("build_mbase", "build_dbase"):
        from fleetform.experiments import _calibrate

        return getattr(_calibrate, name)
    if name in ("load_pictures", "mbase_from_pictures", "dbase_from_pictures"):
        from fleetform.experiments import _pictures

        return getattr(_pictures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
