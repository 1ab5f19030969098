"""Scenarios: every parameter of a run, with its unit, in frozen dataclasses.

A scenario is a TOML file (shipped ones in ``supcov/scenarios/*.toml``); :func:`load_scenario`
reads and validates it and raises :class:`ScenarioError` naming the first bad
key and the reason.  The dataclass defaults below are the one place where the
project's default constants live (method §12 values, tuned where noted in
docs/choices.md).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from supcov.field import CoverageParams, sensing_mass
from supcov.grid import Grid, distance_to_polyline, points_in_polygon
from supcov.transition import RAMP_SHAPES

from supcov.planners import NAMES as PLANNERS  # noqa: E402  (the registry's names, re-exported)
from supcov.strategy import STRATEGIES  # noqa: E402,F401  (re-exported)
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


# ---------------------------------------------------------------------------
# Derived quantities every process needs, built once from the scenario.

def make_grid(sc: Scenario) -> Grid:
    x0, y0, x1, y1 = sc.domain.bounds
    return Grid(x0, y0, x1, y1, sc.domain.cell)


# Rows of cells per block in the grid-wide computations below.  Every process builds φ and checks the
# scenario when it starts: done on the whole grid at once, the (ny, nx, 2) centres and their temporaries
# were about 90 MB at a 200 m × 200 m field of 0.25 m cells, a peak each of 100 agent processes paid and
# kept (freed heap that the allocator does not return).  Block by block the same element-wise operations
# give the same values to the bit, in a few MB.
_ROWS = 32


def _row_blocks(grid: Grid):
    """(i0, i1, centres of rows i0..i1−1 as an (i1−i0, nx, 2) array, m), block after block."""
    for i0 in range(0, grid.ny, _ROWS):
        i1 = min(grid.ny, i0 + _ROWS)
        xx, yy = np.meshgrid(grid.xc, grid.yc[i0:i1])
        yield i0, i1, np.stack([xx, yy], axis=-1)


def _importance_rows(sc: Scenario, c: np.ndarray) -> np.ndarray:
    """φ at the cell centres ``c`` (..., 2): zero outside the polygon and in holes, capped at 1."""
    phi = np.full(c.shape[:-1], sc.domain.importance_base)
    for b in sc.domain.bumps:
        d2 = ((c - np.asarray(b.center)) ** 2).sum(axis=-1)
        phi += b.weight * np.exp(-d2 / (2.0 * b.sigma ** 2))
    np.minimum(phi, 1.0, out=phi)
    if sc.domain.polygon:
        phi[~points_in_polygon(c, np.asarray(sc.domain.polygon))] = 0.0
    for hole in sc.domain.holes:
        phi[points_in_polygon(c, np.asarray(hole))] = 0.0
    return phi


def make_importance(sc: Scenario, grid: Grid) -> np.ndarray:
    """φ on the grid: zero outside the polygon and in holes, capped at 1 (built in blocks of rows)."""
    phi = np.empty(grid.shape)
    for i0, i1, c in _row_blocks(grid):
        phi[i0:i1] = _importance_rows(sc, c)
    return phi


def sensing_masses(sc: Scenario) -> list[float]:
    return [sensing_mass(sc.sensor.M, sc.sensor.R)] * sc.n_agents


def run_seed(sc: Scenario, seed: int | None = None) -> int:
    """The seed of a run: ``seed`` if given, else the scenario's ``run.seed`` (the one place this is decided)."""
    return sc.run.seed if seed is None else int(seed)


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


def initial_poses(sc: Scenario, seed: int | None = None) -> np.ndarray:
    """(N, 3) body states in the global agent order; drawn poses use ``seed`` (default run.seed)."""
    rng = np.random.default_rng(run_seed(sc, seed))
    out = []
    for t in sc.teams:
        if t.start.poses:
            out.extend(t.start.poses)
        else:
            out.extend(_draw_poses(t, sc, rng, out))
    return np.asarray(out, dtype=float).reshape(-1, 3)


def _draw_poses(team: Team, sc: Scenario, rng: np.random.Generator, placed: list) -> list:
    from supcov.unicycle import control_point

    st = team.start
    pts = [control_point(np.asarray(p, dtype=float), sc.robot.look_ahead) for p in placed]
    pts += [np.asarray(t.supervisor.path[0]) for t in sc.teams if t.supervisor.physical]
    poses = []
    for _ in range(200 * st.count):
        if len(poses) == st.count:
            break
        rad = st.radius * math.sqrt(rng.random())
        ang = 2.0 * math.pi * rng.random()
        theta = 2.0 * math.pi * rng.random() - math.pi
        pose = np.array([st.center[0] + rad * math.cos(ang), st.center[1] + rad * math.sin(ang), theta])
        cp = control_point(pose, sc.robot.look_ahead)
        if all(np.hypot(*(cp - q)) >= st.min_spacing for q in pts):
            poses.append(tuple(pose))
            pts.append(cp)
    if len(poses) < st.count:
        raise ScenarioError(f"[teams.{team.name}.start]: cannot place {st.count} agents "
                            f"{st.min_spacing} m apart in a disk of radius {st.radius} m")
    return poses


# ---------------------------------------------------------------------------
# Loading and validation.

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


def _parse_scenario(text: str, origin: str) -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{origin}: not valid TOML: {exc}") from None
    if not raw:  # nothing but white space and comments
        raise ScenarioError(f"{origin}: the file is empty (see `supcov scenarios` for complete examples)") from None
    try:
        sc = _build(raw, text)
        validate(sc)
    except ScenarioError as exc:
        raise ScenarioError(f"{origin}: {exc}") from None
    return sc


class _Table:
    """Reads one TOML table, checking types; leftover keys are errors."""

    def __init__(self, data: Any, where: str):
        if not isinstance(data, dict):
            raise ScenarioError(f"[{where}] must be a table")
        self.data, self.where, self.used = data, where, set()

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def err(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(f"[{self.where}] {key}: {reason}")

    def number(self, key: str, default: float) -> float:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"must be a number, got {v!r}")
        if not math.isfinite(v):
            raise self.err(key, "must be finite")
        return float(v)

    def integer(self, key: str, default: int) -> int:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}")
        return v

    def text(self, key: str, default: str) -> str:
        v = self._get(key, default)
        if not isinstance(v, str):
            raise self.err(key, f"must be a string, got {v!r}")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"must be true or false, got {v!r}")
        return v

    def vector(self, key: str, default: Any, size: int) -> tuple[float, ...]:
        v = self._get(key, default)
        return _vec(v, size, lambda r: self.err(key, r))

    def points(self, key: str, default: Any, size: int = 2, minimum: int = 0) -> tuple:
        v = self._get(key, default)
        if not isinstance(v, (list, tuple)):
            raise self.err(key, f"must be a list of [{', '.join('xyθ'[:size])}] points")
        pts = tuple(_vec(p, size, lambda r, i=i: self.err(key, f"point {i}: {r}")) for i, p in enumerate(v))
        if len(pts) < minimum:
            raise self.err(key, f"needs at least {minimum} points, got {len(pts)}")
        return pts

    def table(self, key: str) -> "_Table":
        return _Table(self._get(key, {}), f"{self.where}.{key}" if self.where else key)

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise ScenarioError(f"[{self.where or 'top level'}] unknown key {extra[0]!r}")


def _vec(v: Any, size: int, err) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != size:
        raise err(f"must be a list of {size} numbers, got {v!r}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise err(f"must be a list of {size} finite numbers, got {v!r}")
    return tuple(float(x) for x in v)


def _section(top: _Table, key: str, cls: type) -> Any:
    """Read a flat table of numbers/strings into dataclass ``cls`` using its defaults."""
    tab = top.table(key)
    values = {}
    for f in fields(cls):
        default = f.default
        if isinstance(default, bool):
            values[f.name] = tab.boolean(f.name, default)
        elif isinstance(default, int) and not isinstance(default, bool) and f.type in ("int", int):
            values[f.name] = tab.integer(f.name, default)
        elif isinstance(default, (int, float)):
            values[f.name] = tab.number(f.name, default)
        else:
            values[f.name] = tab.text(f.name, default)
    tab.done()
    return cls(**values)


def _build(raw: dict, text: str) -> Scenario:
    top = _Table(raw, "")
    name = top.text("name", "")
    description = top.text("description", "")
    run = _section(top, "run", Run)
    dom = top.table("domain")
    imp = dom.table("importance")
    bumps = []
    for i, b in enumerate(_list(imp, "bumps")):
        bt = _Table(b, f"domain.importance.bumps[{i}]")
        bumps.append(Bump(center=bt.vector("center", None, 2), sigma=bt.number("sigma", 1.0),
                          weight=bt.number("weight", 0.0)))
        bt.done()
    domain = Domain(bounds=dom.vector("bounds", Domain.bounds, 4), cell=dom.number("cell", Domain.cell),
                    polygon=dom.points("polygon", ()), importance_base=imp.number("base", 1.0),
                    holes=tuple(_Table({"hole": h}, f"domain.holes[{i}]").points("hole", h, minimum=3)
                                for i, h in enumerate(_list(dom, "holes"))),
                    bumps=tuple(bumps))
    imp.done()
    dom.done()
    teams = []
    for i, t in enumerate(_list(top, "teams")):
        tt = _Table(t, f"teams[{i}]")
        tname = tt.text("name", f"t{i}")
        tt.where = f"teams.{tname}"
        st = tt.table("start")
        start = Start(poses=st.points("poses", (), size=3), count=st.integer("count", 0),
                      center=st.vector("center", (0.0, 0.0), 2), radius=st.number("radius", 0.0),
                      min_spacing=st.number("min_spacing", Start.min_spacing))
        st.done()
        sv = tt.table("supervisor")
        sup = SupervisorSpec(path=sv.points("path", SupervisorSpec.path, minimum=1),
                             speed=sv.number("speed", 0.0), physical=sv.boolean("physical", False))
        sv.done()
        tt.done()
        teams.append(Team(name=tname, supervisor=sup, start=start))
    sc = Scenario(name=name, description=description, run=run, domain=domain,
                  sensor=_section(top, "sensor", Sensor), coverage=_section(top, "coverage", CoverageParams),
                  robot=_section(top, "robot", Robot), gains=_section(top, "gains", Gains),
                  avoidance=_section(top, "avoidance", Avoidance), proximity=_section(top, "proximity", Proximity),
                  transition=_section(top, "transition", Transition), policy=_section(top, "policy", Policy),
                  teams=tuple(teams), source=text)
    top.done()
    return sc


def _list(tab: _Table, key: str) -> list:
    v = tab._get(key, [])
    if not isinstance(v, list):
        raise tab.err(key, "must be a list")
    return v


def _check(cond: bool, where: str, reason: str) -> None:
    if not cond:
        raise ScenarioError(f"[{where}]: {reason}")


def validate(sc: Scenario) -> None:
    """Every range, relation and precondition the method relies on; raises ScenarioError."""
    _check(bool(_NAME.match(sc.name)), "top level", f"name {sc.name!r} must match {_NAME.pattern}")
    r = sc.run
    _check(r.dt > 0, "run", "dt must be > 0 s")
    _check(r.t_max > r.dt, "run", "t_max must exceed dt")
    _check(0 < r.goal <= 1, "run", f"goal must be in (0, 1], got {r.goal}")
    _check(r.e_goal >= 0, "run", "e_goal must be ≥ 0")
    _check(r.seed >= 0, "run", f"seed must be an integer ≥ 0, got {r.seed}")
    d = sc.domain
    x0, y0, x1, y1 = d.bounds
    _check(x1 > x0 and y1 > y0, "domain", "bounds must be [xmin, ymin, xmax, ymax] with xmax > xmin, ymax > ymin")
    _check(d.cell > 0, "domain", "cell must be > 0 m")
    cells = ((x1 - x0) / d.cell) * ((y1 - y0) / d.cell)
    _check(cells <= MAX_CELLS, "domain", f"bounds/cell make {cells:.4g} grid cells; at most {MAX_CELLS:,} are "
           "supported (a coarser cell or a smaller domain)")
    try:
        make_grid(sc)
    except ValueError as exc:
        raise ScenarioError(f"[domain] bounds/cell: {exc}") from None
    _check(0 <= d.importance_base <= 1, "domain.importance", "base must be in [0, 1]")
    for i, b in enumerate(d.bumps):
        _check(b.sigma > 0, f"domain.importance.bumps[{i}]", "sigma must be > 0 m")
    _check(not d.polygon or len(d.polygon) >= 3, "domain", "polygon needs at least 3 points")
    _check(sc.sensor.M > 0 and sc.sensor.R > 0, "sensor", "M and R must be > 0")
    cp = sc.coverage
    _check(cp.k_star > 0, "coverage", "k_star must be > 0")
    _check(0 < cp.c_star < cp.c_max, "coverage", f"need 0 < c_star < c_max, got {cp.c_star} and {cp.c_max}")
    rb = sc.robot
    _check(rb.look_ahead > 0 and rb.v_max > 0 and rb.omega_max > 0, "robot", "look_ahead, v_max, omega_max must be > 0")
    _check(math.isfinite(rb.cmd_timeout) and rb.cmd_timeout >= r.dt, "robot",
           f"cmd_timeout must be a time in s of at least one tick (run.dt = {r.dt:g} s), got {rb.cmd_timeout!r}")
    g = sc.gains
    for key in ("k_c", "k_t", "k_a", "k_p"):
        _check(getattr(g, key) >= 0, "gains", f"{key} must be ≥ 0, got {getattr(g, key)}")
    _check(g.k_t > 0, "gains", "k_t must be > 0 (tracking must converge)")
    av, px = sc.avoidance, sc.proximity
    _check(0 < av.r_a < av.R_a, "avoidance", f"need 0 < r_a < R_a, got {av.r_a} and {av.R_a}")
    _check(av.r_a >= rb.body_diameter + 2 * rb.look_ahead - 1e-12, "avoidance",
           f"r_a = {av.r_a:g} m must be ≥ body_diameter + 2·look_ahead = {rb.body_diameter + 2 * rb.look_ahead:g} m")
    _check(0 < px.r_p < px.R_p, "proximity", f"need 0 < r_p < R_p, got {px.r_p} and {px.R_p}")
    tr = sc.transition
    _check(tr.tau_gamma > 0, "transition", "tau_gamma must be > 0 s")
    _check(tr.shape in RAMP_SHAPES, "transition", f"shape must be one of {RAMP_SHAPES}, got {tr.shape!r}")
    po = sc.policy
    _check(po.planner in PLANNERS, "policy", f"planner must be one of {PLANNERS}, got {po.planner!r}")
    _check(0 < po.eps_stuck < 1, "policy", "eps_stuck must be in (0, 1)")
    for key in ("tau_stuck", "v_ref", "t_min", "delta", "timeout", "patch_period"):
        _check(getattr(po, key) > 0, "policy", f"{key} must be > 0")
    _check(po.patch_margin >= 0, "policy", "patch_margin must be ≥ 0 m")
    _check(po.patch_period >= r.dt, "policy", "patch_period must be ≥ run.dt")
    _check(len(sc.teams) >= 1, "teams", "at least one [[teams]] entry is needed")
    names = [t.name for t in sc.teams]
    for t in sc.teams:
        w = f"teams.{t.name}"
        _check(bool(_NAME.match(t.name)), w, f"team name must match {_NAME.pattern}")
        _check(names.count(t.name) == 1, w, "team names must be unique")
        st = t.start
        _check(bool(st.poses) != (st.count > 0), f"{w}.start", "give either poses or count > 0 (not both)")
        if st.count:
            _check(st.radius > 0, f"{w}.start", "radius must be > 0 m when drawing poses")
            _check(st.count <= MAX_AGENTS_PER_TEAM, f"{w}.start", f"count must be ≤ {MAX_AGENTS_PER_TEAM}")
        sv = t.supervisor
        _check(sv.speed >= 0, f"{w}.supervisor", "speed must be ≥ 0 m/s")
        _check(len(sv.path) == 1 or sv.speed > 0, f"{w}.supervisor", "a path of several points needs speed > 0")
        _check(sv.speed < 0.5 * rb.v_max, f"{w}.supervisor",
               f"speed must be < v_max/2 = {0.5 * rb.v_max} m/s so agents can keep up")
    _check_importance(sc)
    _check_feasible(sc)
    check_initial_poses(sc, initial_poses(sc))


def _check_importance(sc: Scenario) -> None:
    """φ must stay in [0, 1]: a negative bump may lower the base, never below zero (ℓ̂ and e assume φ ≥ 0)."""
    grid = make_grid(sc)
    # Per bump, the lowest φ after it and its first cell in row-major order, over all blocks of rows.
    low = [(math.inf, (0, 0))] * len(sc.domain.bumps)
    for i0, _, c in _row_blocks(grid):
        phi = np.full(c.shape[:-1], sc.domain.importance_base)
        for i, b in enumerate(sc.domain.bumps):
            phi += b.weight * np.exp(-((c - np.asarray(b.center)) ** 2).sum(axis=-1) / (2.0 * b.sigma ** 2))
            if b.weight < 0:
                n = np.unravel_index(np.argmin(phi), phi.shape)
                if phi[n] < low[i][0]:
                    low[i] = (float(phi[n]), (i0 + int(n[0]), int(n[1])))
    for i, b in enumerate(sc.domain.bumps):
        if b.weight < 0 and low[i][0] < 0:
            i_row, j_col = low[i][1]
            x, y = grid.xc[j_col], grid.yc[i_row]
            raise ScenarioError(f"[domain.importance.bumps[{i}]] weight: {b.weight:g} makes φ = {low[i][0]:.3g} < 0 "
                                f"at ({x:g}, {y:g}) m; φ must stay ≥ 0")


def _outside_domain(sc: Scenario, xy: np.ndarray) -> str | None:
    """Why the point ``xy`` (m) is not on the ground to cover, or None if it is."""
    x0, y0, x1, y1 = sc.domain.bounds
    if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1):
        return f"outside the domain bounds [{x0:g}, {y0:g}, {x1:g}, {y1:g}] m"
    if sc.domain.polygon and not points_in_polygon(xy, np.asarray(sc.domain.polygon)):
        return "outside the domain polygon"
    for h, hole in enumerate(sc.domain.holes):
        if points_in_polygon(xy, np.asarray(hole)):
            return f"inside hole {h} of the domain"
    return None


def _check_feasible(sc: Scenario) -> None:
    """method §5: every cell with φ > 0 lies within r_p + R/2 of a position the supervisor takes."""
    grid = make_grid(sc)
    reach = sc.proximity.r_p + sc.sensor.R / 2
    important = bad = 0
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for _, _, c in _row_blocks(grid):
        phi = _importance_rows(sc, c)
        important += int((phi > 0).sum())
        best = np.full(c.shape[:-1], np.inf)
        for t in sc.teams:
            best = np.minimum(best, distance_to_polyline(c, np.asarray(t.supervisor.path)))
        out = (phi > 0) & (best > reach)
        if out.any():
            pts = c[out]
            bad += len(pts)
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
    if not important:
        raise ScenarioError("[domain]: no cell has importance > 0")
    if bad:
        raise ScenarioError(
            f"[proximity] r_p: {bad} cells with φ > 0 lie farther than r_p + R/2 = {reach:g} m from "
            f"every supervisor position, in x ∈ [{lo[0]:g}, {hi[0]:g}] m, y ∈ [{lo[1]:g}, {hi[1]:g}] m")


def check_initial_poses(sc: Scenario, poses: np.ndarray) -> None:
    """Avoidance (d > r_a) and proximity (d < R_p to the own supervisor) must hold at t = 0."""
    from supcov.unicycle import control_point

    cps = control_point(poses, sc.robot.look_ahead)
    ids = sc.agent_ids()
    for a in range(len(cps)):
        for b in range(a + 1, len(cps)):
            d = float(np.hypot(*(cps[a] - cps[b])))
            if d <= sc.avoidance.r_a:
                raise ScenarioError(f"[teams] start: agents {ids[a][0]}/{ids[a][1]} and {ids[b][0]}/{ids[b][1]} "
                                    f"start {d:.3f} m apart, not more than r_a = {sc.avoidance.r_a} m")
    for a, (team, idx) in enumerate(ids):
        ps = np.asarray(sc.team(team).supervisor.path[0])
        d = float(np.hypot(*(cps[a] - ps)))
        if d >= sc.proximity.R_p:
            raise ScenarioError(f"[teams.{team}.start]: agent {idx} starts {d:.2f} m from its supervisor, "
                                f"not less than R_p = {sc.proximity.R_p} m")
        if sc.team(team).supervisor.physical and d <= sc.avoidance.r_a:
            raise ScenarioError(f"[teams.{team}.start]: agent {idx} starts {d:.3f} m from its supervisor "
                                f"vehicle, not more than r_a = {sc.avoidance.r_a} m")
    for a, (team, idx) in enumerate(ids):
        why = _outside_domain(sc, poses[a, :2])
        if why:
            x, y = poses[a, :2]
            raise ScenarioError(f"[teams.{team}.start]: agent {idx} starts at ({x:g}, {y:g}) m, {why}")
