"""Scenarios: every parameter of a run, with its unit, in frozen dataclasses.

A scenario is a TOML file (shipped ones in ``supcov/scenarios/*.toml``); :func:`load_scenario`
reads and validates it and raises :class:`ScenarioError` naming the first bad
key and the reason.

The package, one concern a module:

* :mod:`~supcov.scenario.model`: the dataclasses, their defaults (the project's default constants) and limits;
* :mod:`~supcov.scenario.derived`: the grid, the importance φ, sensing masses, the seed and the start poses;
* :mod:`~supcov.scenario.loading`: scenario names and files, loading, preloading, a run's overrides;
* :mod:`~supcov.scenario.parse`: TOML text to a scenario; :mod:`~supcov.scenario.checks`: its checks (:func:`validate`).
"""

from __future__ import annotations

from supcov.scenario.derived import initial_poses, make_grid, make_importance, run_seed, sensing_masses
from supcov.scenario.loading import (SCENARIO_ENV, RunSpec, ScenarioFile, find_scenario, load_scenario,
                                     parse_scenario, preload_scenario, read_scenario_text, resolve_run,
                                     resolve_scenario_path, scenario_dirs, scenario_files, scenario_names)
from supcov.scenario.model import (MAX_AGENTS_PER_TEAM, MAX_CELLS, PLANNERS, STRATEGIES, Avoidance, Bump, Domain,
                                   Gains, Policy, Proximity, Robot, Run, Scenario, ScenarioError, Sensor, Start,
                                   SupervisorSpec, Team, Transition)
from supcov.scenario.checks import check_initial_poses, validate

__all__ = [
    "MAX_AGENTS_PER_TEAM", "MAX_CELLS", "PLANNERS", "SCENARIO_ENV", "STRATEGIES", "Avoidance", "Bump", "Domain",
    "Gains", "Policy", "Proximity", "Robot", "Run", "RunSpec", "Scenario", "ScenarioError", "ScenarioFile", "Sensor",
    "Start", "SupervisorSpec", "Team", "Transition", "check_initial_poses", "find_scenario", "initial_poses",
    "load_scenario", "make_grid", "make_importance", "parse_scenario", "preload_scenario", "read_scenario_text",
    "resolve_run", "resolve_scenario_path", "run_seed", "scenario_dirs", "scenario_files", "scenario_names",
    "sensing_masses", "validate",
]
