"""Finding and loading scenarios: names looked up in $SUPCOV_SCENARIOS and the shipped files, paths to
.toml files, the fork server's preloaded parses, and a run's overrides applied (:func:`resolve_run`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from supcov.scenario.derived import run_seed
from supcov.scenario.model import STRATEGIES, Scenario, ScenarioError
from supcov.scenario.parse import _parse_scenario


@dataclass(frozen=True)
class RunSpec:
    """What a run is made of once every override is applied: the same in sim, run, bench and every role."""

    scenario: Scenario   # with the planner override applied
    seed: int            # resolved: never None
    strategy: str

    @property
    def planner(self) -> str:
        return self.scenario.policy.planner


def resolve_run(scenario: "str | Scenario", *, seed: int | None = None, strategy: str = "supervised",
                planner: str | None = None) -> RunSpec:
    """Load ``scenario`` (a name, a .toml path or a Scenario) and apply the run's overrides.

    ``planner`` (None: the scenario's ``policy.planner``) replaces the policy's planner; ``seed``
    (None: the scenario's ``run.seed``) seeds the drawn start poses.  Raises ScenarioError naming
    the bad value.
    """
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if strategy not in STRATEGIES:
        raise ScenarioError(f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    sc = sc.with_planner(planner)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ScenarioError(f"seed must be an integer ≥ 0, got {seed!r}")
    return RunSpec(scenario=sc, seed=run_seed(sc, seed), strategy=strategy)


# The shipped scenarios are package data (supcov/scenarios/*.toml; deploy/scenarios in a checkout
# links to them), found through importlib.resources so an installed wheel has them wherever it runs.
SCENARIO_ENV = "SUPCOV_SCENARIOS"


@dataclass(frozen=True)
class ScenarioFile:
    """One scenario a name can stand for: its name, where it is, and whether a name finds it."""

    name: str
    location: str          # a file system path (or the resource's description inside an archive)
    origin: str            # "$SUPCOV_SCENARIOS" or "shipped"
    resource: Any          # an importlib.resources Traversable or a Path: has read_text()
    shadowed: bool = False  # an earlier directory has a file of the same name: the name does not find this one

    def read_text(self) -> str:
        return read_scenario_text(self.resource, self.location)


def read_scenario_text(resource: Any, origin: str) -> str:
    """The text of a scenario file; ScenarioError naming ``origin`` if it cannot be read as UTF-8 text.

    A binary file, a file in another encoding or one the user may not read would otherwise end every
    command that takes a scenario (sim, run, view, certs, acl, ...) in a traceback.
    """
    try:
        return resource.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{origin}: not a text file in UTF-8 (byte {exc.start} is 0x{exc.object[exc.start]:02x}); "
                            "a scenario is a TOML text file") from None
    except OSError as exc:
        raise ScenarioError(f"{origin}: cannot be read: {exc.strerror or exc}") from None


def scenario_dirs() -> list[Path]:
    """The directories of $SUPCOV_SCENARIOS (os.pathsep-separated), looked up before the shipped ones."""
    value = os.environ.get(SCENARIO_ENV, "")
    return [Path(d) for d in value.split(os.pathsep) if d]


def _shipped() -> list[Any]:
    from importlib.resources import files

    root = files("supcov") / "scenarios"
    return sorted((r for r in root.iterdir() if r.name.endswith(".toml")), key=lambda r: r.name)


def scenario_files() -> list[ScenarioFile]:
    """Every scenario file a name can find, in lookup order; later ones of a name are ``shadowed``."""
    found: list[ScenarioFile] = []
    seen: set[str] = set()

    def add(resource: Any, origin: str) -> None:
        name = resource.name[: -len(".toml")]
        found.append(ScenarioFile(name, str(resource), origin, resource, shadowed=name in seen))
        seen.add(name)

    for d in scenario_dirs():
        for path in sorted(d.glob("*.toml")) if d.is_dir() else []:
            add(path, f"${SCENARIO_ENV}")
    for resource in _shipped():
        add(resource, "shipped")
    return found


def scenario_names() -> list[str]:
    """The names ``load_scenario`` knows, in lookup order (each once)."""
    return [f.name for f in scenario_files() if not f.shadowed]


def find_scenario(name: str) -> ScenarioFile:
    """The file a scenario name stands for (the first in lookup order); ScenarioError if none."""
    for f in scenario_files():
        if f.name == name:
            return f
    known = scenario_names()
    raise ScenarioError(f"no scenario named {name!r}; known: {', '.join(known) or 'none found'} "
                        "(`supcov scenarios` lists them; a path to a .toml file works too)")


def _is_path(name_or_path: str) -> bool:
    return name_or_path.endswith(".toml") or os.sep in name_or_path or (os.altsep or os.sep) in name_or_path


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path to a .toml file, or a scenario name such as ``default``, as a file system path."""
    if _is_path(name_or_path):
        p = Path(name_or_path)
        if not p.is_file():
            what = "is not a file" if p.exists() else "does not exist"
            raise ScenarioError(f"scenario file {name_or_path} {what}")
        return p
    return Path(find_scenario(name_or_path).location)


def load_scenario(name_or_path: str = "default") -> Scenario:
    """A scenario by name (see :func:`scenario_files`) or by path to a .toml file."""
    if _is_path(name_or_path):
        path = resolve_scenario_path(name_or_path)
        return parse_scenario(read_scenario_text(path, str(path)), origin=str(path))
    f = find_scenario(name_or_path)
    return parse_scenario(f.read_text(), origin=f.location)


# Scenarios parsed ahead of use, by (text, origin).  The launcher's fork server (supcov.app.forkserver)
# parses the run's scenario once before it forks the run's processes, each of which would otherwise parse
# and validate the same file again: about 0.1-0.2 s of CPU each at 100 agents on a 200 m field (the
# feasibility check and the drawn start poses), times every process.  Empty in every other process.
# Scenarios are frozen, so one parsed object serves every caller.
_PRELOADED: dict[tuple[str, str], "Scenario"] = {}


def preload_scenario(name_or_path: str) -> Scenario:
    """Parse a scenario (as :func:`load_scenario`) and keep it: a later parse of the same text and origin
    returns it without parsing again."""
    _PRELOADING.append(True)
    try:
        return load_scenario(name_or_path)
    finally:
        _PRELOADING.pop()


_PRELOADING: list[bool] = []


def parse_scenario(text: str, origin: str = "<string>") -> Scenario:
    hit = _PRELOADED.get((text, origin))
    if hit is not None:
        return hit
    sc = _parse_scenario(text, origin)
    if _PRELOADING:
        _PRELOADED[(text, origin)] = sc
    return sc
