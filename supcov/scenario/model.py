"""The scenario itself: every parameter of a run, with its unit, in frozen dataclasses, and the limits a
scenario must keep.  The dataclass defaults below are the one place where the project's default constants
live (method §12 values, tuned where noted in docs/choices.md)."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, replace
from typing import Any

from supcov.field import CoverageParams
from supcov.planners import NAMES as PLANNERS  # the registry's names, re-exported
from supcov.strategy import STRATEGIES  # noqa: F401  (re-exported)


MAX_AGENTS_PER_TEAM = 1024  # drawing start poses is O(count²)
# Cells of the grid: 2048² (32 MiB per float64 field; every process holds several, and a whole-grid
# patch must stay under the wire's 64 MiB payload limit).  The shipped scenarios have under 40,000.
# A scenario beyond it, e.g. in a crafted recording's metadata, is refused before anything is allocated.
MAX_CELLS = 2 ** 22
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,31}$")


class ScenarioError(ValueError):
    """A scenario file or override that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Bump:
    center: tuple[float, float]  # m
    sigma: float                 # m, Gaussian width
    weight: float                # added importance at the centre (-)


@dataclass(frozen=True)
class Domain:
    bounds: tuple[float, float, float, float] = (0.0, 0.0, 40.0, 40.0)  # m: xmin, ymin, xmax, ymax
    cell: float = 0.25                                               # m, cell side h
    polygon: tuple[tuple[float, float], ...] = ()                    # m, outer boundary; () = the box
    holes: tuple[tuple[tuple[float, float], ...], ...] = ()          # m, holes in the domain
    importance_base: float = 1.0                                     # φ away from bumps, (0, 1]
    bumps: tuple[Bump, ...] = ()                                     # φ = min(1, base + Σ bumps)


@dataclass(frozen=True)
class Sensor:
    M: float = 1.0  # maximum sensing level (sensing level, dimensionless)
    R: float = 4.0  # sensing radius, m


@dataclass(frozen=True)
class Robot:
    look_ahead: float = 0.3     # L, m
    v_max: float = 1.0          # m/s
    omega_max: float = 4.0      # rad/s
    body_diameter: float = 0.3  # m
    # s of simulated time: the world brakes a robot to v = ω = 0 when its last accepted command is
    # older than this (a frozen or silenced agent); never fires in lockstep, which waits for every command.
    cmd_timeout: float = 0.25


@dataclass(frozen=True)
class Gains:
    k_c: float = 2.0  # coverage law gain (dimensionless: m/s per unit of ∇ℓ)
    k_t: float = 1.0  # tracking gain, 1/s
    k_a: float = 0.5  # avoidance gain, m²/s
    k_p: float = 1.0  # proximity gain, m²/s


@dataclass(frozen=True)
class Avoidance:
    r_a: float = 0.9  # avoidance radius, m
    R_a: float = 2.5  # detection radius, m


@dataclass(frozen=True)
class Proximity:
    r_p: float = 26.5  # radius inside which the supervisor does not pull, m
    R_p: float = 30.0  # radius never to be reached, m


@dataclass(frozen=True)
class Transition:
    tau_gamma: float = 1.0      # duration of a γ ramp, s
    shape: str = "smoothstep"   # "smoothstep" (C¹) or "quintic" (C²)


@dataclass(frozen=True)
class Policy:
    planner: str = "nearest"     # deployment planner: a name of supcov.planners.REGISTRY ("nearest" is the faithful one)
    eps_stuck: float = 0.01      # ℓ̂ below this counts as "nothing left to sense here" (-)
    tau_stuck: float = 0.5       # ℓ̂ must stay below eps_stuck this long, s
    v_ref: float = 0.8           # peak speed of deployment references, m/s
    t_min: float = 2.0           # shortest deployment duration T_min, s
    delta: float = 0.5           # arrival tolerance, m
    timeout: float = 5.0         # give up tracking this long after the reference ends, s
    patch_period: float = 0.05   # how often a supervisor sends each agent its coverage patch, s
    patch_margin: float = 0.25   # patch radius beyond R + v_max·patch_period, m


@dataclass(frozen=True)
class Run:
    dt: float = 0.05        # control and integration step, s
    t_max: float = 3000.0   # give up after this much simulated time, s
    goal: float = 0.999     # covered fraction (φ-weighted) that ends the task, (0, 1]
    e_goal: float = 0.0     # coverage error that also ends it; 0 disables
    seed: int = 0           # default seed for drawn initial poses


@dataclass(frozen=True)
class Start:
    """Initial poses: explicit ``poses`` or ``count`` poses drawn in a disk with the run seed."""

    poses: tuple[tuple[float, float, float], ...] = ()  # (x, y, θ): m, m, rad (body centre)
    count: int = 0
    center: tuple[float, float] = (0.0, 0.0)  # m
    radius: float = 0.0                        # m
    min_spacing: float = 1.5                   # m between drawn control points


@dataclass(frozen=True)
class SupervisorSpec:
    path: tuple[tuple[float, float], ...] = ((20.0, 20.0),)  # waypoints, m; one point = fixed
    speed: float = 0.0       # travel speed along the path, m/s
    physical: bool = False   # a vehicle its own agents must avoid


@dataclass(frozen=True)
class Team:
    name: str
    supervisor: SupervisorSpec
    start: Start

    @property
    def size(self) -> int:
        return len(self.start.poses) if self.start.poses else self.start.count


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    run: Run
    domain: Domain
    sensor: Sensor
    coverage: CoverageParams
    robot: Robot
    gains: Gains
    avoidance: Avoidance
    proximity: Proximity
    transition: Transition
    policy: Policy
    teams: tuple[Team, ...]
    source: str = ""  # the TOML text it was read from (recorded as MCAP metadata)

    @property
    def n_agents(self) -> int:
        return sum(t.size for t in self.teams)

    def agent_ids(self) -> list[tuple[str, int]]:
        """(team name, index in team) for every agent in the global stacking order."""
        return [(t.name, i) for t in self.teams for i in range(t.size)]

    def team(self, name: str) -> Team:
        for t in self.teams:
            if t.name == name:
                return t
        raise KeyError(name)

    def digest(self) -> str:
        """Short hash that identifies the scenario's content (all processes must agree)."""
        return hashlib.sha256(self.source.encode()).hexdigest()[:16]

    def with_policy(self, **changes: Any) -> "Scenario":
        return replace(self, policy=replace(self.policy, **changes))

    def with_planner(self, planner: str | None) -> "Scenario":
        """This scenario with ``policy.planner`` overridden (``None``/empty: unchanged).

        The one place a planner override (``--planner``, a recording's metadata, a bench row) is
        applied; an unknown name is a :class:`ScenarioError` naming the choices.
        """
        if not planner or planner == self.policy.planner:
            return self
        if planner not in PLANNERS:
            raise ScenarioError(f"planner must be one of {', '.join(PLANNERS)}, got {planner!r}")
        return self.with_policy(planner=planner)
